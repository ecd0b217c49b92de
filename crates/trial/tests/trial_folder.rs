//! Whole trial folders: round trip, required files, cross-file checks, atomic and clean writes.

use canetwin_trial::*;
use std::fs;

fn full_trial() -> Trial {
    let meta = TrialMeta {
        format: Format::V1,
        kind: TrialKind::Simulated,
        description: "twin, 117 deg, 200 billets, \"quoted\" text".into(),
        device: Device {
            chain_angle_deg: 117.0,
            rake_bars_on_chain: 10,
            billets_loaded: Some(200),
            sprocket_teeth: Some(11),
            pitch_radius_m: Some(0.0902),
            chain_pitch_m: Some(0.0508),
            hall_magnets: Some(12),
        },
        run: Run {
            setpoint_rpm: None,
            profile: Some("profile.csv".into()),
            chain_start_s: 4.0,
            ratio_rpm_per_kmh: Some(13.85),
            active_state: Some("W".into()),
        },
        provenance: Some(Provenance {
            config: Some("config/seed_filling.toml".into()),
            config_sha256: Some("ab".repeat(32)),
            seed: Some(1),
            version: Some("0.1.0".into()),
        }),
        repose: Some(canetwin_trial::Repose { angles_deg: vec![27.57, 28.63, 29.41] }),
    };
    let fills = (0..25u32)
        .map(|i| FillRow {
            t_s: 4.0 + f64::from(i) * 0.1 + 1e-13,
            bar_index: i % 10,
            count: i % 4,
            chain_speed_mps: if i == 3 { None } else { Some(0.848 + f64::from(i) * 1e-9) },
            box_remaining: Some(200 - i),
        })
        .collect();
    let hall = Some((0..40).map(|i| HallRow { t_s: f64::from(i) / 18.0 }).collect());
    let drive = Some(
        (0..5)
            .map(|i| DriveRow {
                t_s: f64::from(i) * 0.01,
                setpoint_rpm: Some(90.0),
                estimated_rpm: if i == 0 { None } else { Some(89.99999999999999) },
                pressure_pa: Some(1.2345678901234567e7),
                valve_command: Some(-0.0),
                ..DriveRow::default()
            })
            .collect(),
    );
    let profile = Some(Profile {
        quantity: ProfileQuantity::GroundSpeedKmh,
        rows: vec![
            ProfileRow { t_s: 0.0, value: 0.0, state: Some("T".into()) },
            ProfileRow { t_s: 2.5, value: 6.5, state: Some("W".into()) },
            ProfileRow { t_s: 30.0, value: 6.5, state: None },
            ProfileRow { t_s: 31.0, value: 1.0 / 3.0, state: Some("turn, headland".into()) },
        ],
    });
    let row = Some(vec![
        LandingRow { position_m: 0.1, t_s: Some(4.5), bar_index: Some(0) },
        LandingRow { position_m: 0.05, t_s: None, bar_index: Some(9) },
        LandingRow { position_m: 0.3, t_s: Some(4.7), bar_index: None },
    ]);
    Trial { meta, fills, hall, drive, profile, row }
}

#[test]
fn full_folder_round_trips_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nested/trial-1");
    let t = full_trial();
    t.write(&path).unwrap();
    let back = Trial::read(&path).unwrap();
    assert_eq!(back, t);
    // Writing what was read gives the same bytes.
    let again = dir.path().join("again");
    back.write(&again).unwrap();
    for f in ["trial.toml", "fills.csv", "hall.csv", "drive.csv", "profile.csv", "row.csv"] {
        assert_eq!(fs::read(path.join(f)).unwrap(), fs::read(again.join(f)).unwrap(), "{f}");
    }
    // No temporary files are left behind.
    let mut names: Vec<String> =
        fs::read_dir(&path).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    assert_eq!(names, ["drive.csv", "fills.csv", "hall.csv", "profile.csv", "row.csv", "trial.toml"]);
}

#[test]
fn only_present_optional_columns_are_written() {
    let dir = tempfile::tempdir().unwrap();
    let t = full_trial();
    t.write(dir.path()).unwrap();
    let drive = fs::read_to_string(dir.path().join("drive.csv")).unwrap();
    assert_eq!(drive.lines().next().unwrap(), "t_s,setpoint_rpm,estimated_rpm,pressure_pa,valve_command");
    assert!(drive.lines().nth(1).unwrap().starts_with("0,90,,12345678.901234567,-0"), "{drive}");
    let fills = fs::read_to_string(dir.path().join("fills.csv")).unwrap();
    assert_eq!(fills.lines().next().unwrap(), "t_s,bar_index,count,chain_speed_mps,box_remaining");
    let profile = fs::read_to_string(dir.path().join("profile.csv")).unwrap();
    assert_eq!(profile.lines().next().unwrap(), "t_s,ground_speed_kmh,state");
    assert!(profile.contains("\"turn, headland\""), "{profile}");
}

#[test]
fn minimal_folder_round_trips_and_stale_optional_files_are_removed() {
    let dir = tempfile::tempdir().unwrap();
    full_trial().write(dir.path()).unwrap();
    let mut t = full_trial();
    t.hall = None;
    t.drive = None;
    t.profile = None;
    t.row = None;
    t.meta.run = Run { setpoint_rpm: Some(90.0), ..Run::default() };
    t.meta.provenance = None;
    t.fills.iter_mut().for_each(|f| {
        f.chain_speed_mps = None;
        f.box_remaining = None;
    });
    t.write(dir.path()).unwrap();
    for f in ["hall.csv", "drive.csv", "profile.csv", "row.csv"] {
        assert!(!dir.path().join(f).exists(), "{f}");
    }
    assert_eq!(fs::read_to_string(dir.path().join("fills.csv")).unwrap().lines().next(), Some("t_s,bar_index,count"));
    assert_eq!(Trial::read(dir.path()).unwrap(), t);
}

#[test]
fn optional_files_are_read_when_present_without_run_profile() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = full_trial();
    t.meta.run.profile = None;
    t.profile.as_mut().unwrap().quantity = ProfileQuantity::Rpm;
    t.write(dir.path()).unwrap();
    assert_eq!(Trial::read(dir.path()).unwrap(), t);
}

#[test]
fn a_profile_under_another_name_is_read_from_that_file() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = full_trial();
    t.meta.run.profile = Some("speed.csv".into());
    t.write(dir.path()).unwrap();
    assert!(dir.path().join("speed.csv").exists());
    assert!(!dir.path().join("profile.csv").exists());
    assert_eq!(Trial::read(dir.path()).unwrap(), t);
}

#[test]
fn missing_required_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let e = Trial::read(dir.path()).unwrap_err();
    assert!(matches!(e, TrialError::MissingFile { .. }), "{e:?}");
    assert!(e.to_string().contains("trial.toml"), "{e}");

    full_trial().write(dir.path()).unwrap();
    fs::remove_file(dir.path().join("fills.csv")).unwrap();
    let e = Trial::read(dir.path()).unwrap_err().to_string();
    assert!(e.contains("fills.csv") && e.contains("required file is missing"), "{e}");

    full_trial().write(dir.path()).unwrap();
    fs::remove_file(dir.path().join("profile.csv")).unwrap();
    let e = Trial::read(dir.path()).unwrap_err().to_string();
    assert!(e.contains("profile.csv") && e.contains("required file is missing"), "{e}");
}

#[test]
fn ground_speed_profile_needs_a_ratio() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = full_trial();
    t.write(dir.path()).unwrap();
    let toml = fs::read_to_string(dir.path().join("trial.toml")).unwrap();
    let toml: String = toml.lines().filter(|l| !l.starts_with("ratio_rpm_per_kmh")).map(|l| format!("{l}\n")).collect();
    fs::write(dir.path().join("trial.toml"), &toml).unwrap();
    let e = Trial::read(dir.path()).unwrap_err().to_string();
    assert!(e.contains("trial.toml:") && e.contains("`run.ratio_rpm_per_kmh`"), "{e}");

    // The writer refuses the same trial and writes nothing.
    t.meta.run.ratio_rpm_per_kmh = None;
    let fresh = dir.path().join("fresh");
    let e = t.write(&fresh).unwrap_err().to_string();
    assert!(e.contains("`run.ratio_rpm_per_kmh`"), "{e}");
    assert!(!fresh.exists());
}

/// A bar counted before the chain started means the files' clocks disagree; reading such a folder fails
/// at the first such row (a diagnosis would otherwise simulate from the stated start, 10⁹ s here).
#[test]
fn a_bar_counted_before_the_chain_started_is_named() {
    let dir = tempfile::tempdir().unwrap();
    full_trial().write(dir.path()).unwrap();
    let p = dir.path().join("trial.toml");
    let toml = fs::read_to_string(&p).unwrap();
    assert!(toml.contains("chain_start_s = 4.0"), "{toml}");
    fs::write(&p, toml.replace("chain_start_s = 4.0", "chain_start_s = 1e9")).unwrap();
    let e = Trial::read(dir.path()).unwrap_err().to_string();
    assert!(e.contains("fills.csv:2: column `t_s`") && e.contains("before the chain started"), "{e}");
    // A bar counted exactly at the start is not before it.
    fs::write(&p, toml.replace("chain_start_s = 4.0", "chain_start_s = 4.0000000000001")).unwrap();
    assert!(Trial::read(dir.path()).is_ok());
}

/// A change that makes a trial invalid.
type Change = Box<dyn Fn(&mut Trial)>;

#[test]
fn writer_refuses_invalid_data_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(Change, &str)> = vec![
        (Box::new(|t| t.fills[2].bar_index = 10), "fills.csv:4: column `bar_index`"),
        (Box::new(|t| t.fills[5].t_s = 0.0), "fills.csv:7: column `t_s`: time goes backwards"),
        (Box::new(|t| t.hall.as_mut().unwrap()[1].t_s = f64::NAN), "hall.csv:3: column `t_s`"),
        (Box::new(|t| t.profile = None), "`run.profile` names `profile.csv`"),
        (Box::new(|t| t.meta.device.rake_bars_on_chain = 0), "`device.rake_bars_on_chain`"),
        (Box::new(|t| t.meta.run.chain_start_s = 4.15), "fills.csv:2: column `t_s`: a bar counted at 4.0"),
        (Box::new(|t| t.profile.as_mut().unwrap().rows[0].state = Some(" W".into())), "would read back"),
    ];
    for (i, (change, expect)) in cases.iter().enumerate() {
        let mut t = full_trial();
        change(&mut t);
        let d = dir.path().join(format!("case{i}"));
        let e = t.write(&d).expect_err("invalid trial was written").to_string();
        assert!(e.contains(expect), "case {i}: {e}");
        assert!(!d.exists(), "case {i} left files");
    }
}

#[test]
fn write_atomic_replaces_and_leaves_no_temporary() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.csv");
    write_atomic(&p, b"old").unwrap();
    write_atomic(&p, b"new").unwrap();
    assert_eq!(fs::read(&p).unwrap(), b"new");
    assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    let e = write_atomic(dir.path().join("no/such/dir/x.csv"), b"x").unwrap_err();
    assert!(matches!(e, TrialError::Io { .. }), "{e:?}");
}
