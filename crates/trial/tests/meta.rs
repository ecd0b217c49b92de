//! trial.toml: unknown keys, wrong values, and what is accepted.

use canetwin_trial::*;
use std::fs;

const GOOD: &str = r#"format = "canetwin-trial/1"
kind = "measured"                 # or "simulated"
description = "rig test, 117 deg, 200 billets"

[device]
chain_angle_deg = 117.0
rake_bars_on_chain = 10           # bar_index runs 0 .. rake_bars_on_chain-1, in chain order
billets_loaded = 200
sprocket_teeth = 11
pitch_radius_m = 0.0902
chain_pitch_m = 0.0508
hall_magnets = 12                 # edges per revolution of the drive wheel when healthy

[run]
setpoint_rpm = 90.0               # or: profile = "profile.csv" (with ratio_rpm_per_kmh for a ground-speed profile)
chain_start_s = 4.0               # when the chain started, on the trial's clock
# ratio_rpm_per_kmh = 13.85       # ground-speed profiles: chain rpm per km/h
# active_state = "W"              # profiles with a state column: the meter runs in this state

[provenance]                      # simulated trials: what produced them
# config = "config/seed_filling.toml", config_sha256 = "...", seed = 1, version = "..."
"#;

fn parse(text: &str) -> Result<TrialMeta, TrialError> {
    TrialMeta::from_toml_str("trial.toml", text)
}

#[test]
fn the_spec_example_parses() {
    let m = parse(GOOD).unwrap();
    assert_eq!(m.format, Format::V1);
    assert_eq!(m.kind, TrialKind::Measured);
    assert_eq!(m.device.rake_bars_on_chain, 10);
    assert_eq!(m.device.hall_magnets, Some(12));
    assert_eq!(m.run.setpoint_rpm, Some(90.0));
    assert_eq!(m.run.chain_start_s, 4.0);
    assert_eq!(m.provenance, Some(Provenance::default()));
    let back = TrialMeta::from_toml_str("t.toml", &m.to_toml_string().unwrap()).unwrap();
    assert_eq!(back, m);
}

#[test]
fn unknown_key_names_the_key_and_line() {
    let t = GOOD.replace("hall_magnets = 12", "hall_magnet = 12");
    let e = parse(&t).unwrap_err();
    let m = e.to_string();
    assert!(m.starts_with("trial.toml:12:1:"), "{m}");
    assert!(m.contains("`device.hall_magnet`") && m.contains("unknown field `hall_magnet`"), "{m}");
    assert!(matches!(&e, TrialError::Toml { line: 12, key: Some(k), .. } if k == "device.hall_magnet"), "{e:?}");

    let e = parse(&format!("{GOOD}colour = \"red\"\n")).unwrap_err().to_string();
    assert!(e.starts_with("trial.toml:22:1:") && e.contains("`provenance.colour`"), "{e}");

    let e = parse(&GOOD.replace("description", "comment = 1\ndescription")).unwrap_err().to_string();
    assert!(e.starts_with("trial.toml:3:1:") && e.contains("`comment`"), "{e}");

    let e = parse(&format!("{GOOD}[extra]\na = 1\n")).unwrap_err().to_string();
    assert!(e.contains("trial.toml:22:") && e.contains("`extra`"), "{e}");
}

#[test]
fn format_must_be_v1() {
    let e = parse(&GOOD.replace("canetwin-trial/1", "canetwin-trial/2")).unwrap_err().to_string();
    assert!(e.starts_with("trial.toml:1:10: `format`:") && e.contains("canetwin-trial/2"), "{e}");
    let e = parse(&GOOD.replace("format = \"canetwin-trial/1\"\n", "")).unwrap_err().to_string();
    assert!(e.contains("`format`") && e.contains("missing field"), "{e}");
}

#[test]
fn kind_must_be_measured_or_simulated() {
    let e = parse(&GOOD.replace("\"measured\"", "\"guessed\"")).unwrap_err().to_string();
    assert!(e.starts_with("trial.toml:2:8: `kind`:") && e.contains("guessed"), "{e}");
}

#[test]
fn missing_required_key_is_named() {
    let e = parse(&GOOD.replace("chain_angle_deg = 117.0\n", "")).unwrap_err().to_string();
    assert!(e.starts_with("trial.toml:5:") && e.contains("`device.chain_angle_deg`"), "{e}");
    let e = parse(&GOOD[..GOOD.find("[device]").unwrap()]).unwrap_err().to_string();
    assert!(e.contains("`device`"), "{e}");
}

#[test]
fn wrong_type_is_located() {
    let e = parse(&GOOD.replace("rake_bars_on_chain = 10", "rake_bars_on_chain = \"ten\"")).unwrap_err().to_string();
    assert!(e.starts_with("trial.toml:7:22: `device.rake_bars_on_chain`:"), "{e}");
    let e = parse(&GOOD.replace("billets_loaded = 200", "billets_loaded = -5")).unwrap_err().to_string();
    assert!(e.starts_with("trial.toml:8:18: `device.billets_loaded`:"), "{e}");
}

#[test]
fn inadmissible_values_name_key_and_line() {
    let cases = [
        ("chain_angle_deg = 117.0", "chain_angle_deg = 190.0", 6, "device.chain_angle_deg"),
        ("chain_angle_deg = 117.0", "chain_angle_deg = nan", 6, "device.chain_angle_deg"),
        ("rake_bars_on_chain = 10", "rake_bars_on_chain = 0", 7, "device.rake_bars_on_chain"),
        ("sprocket_teeth = 11", "sprocket_teeth = 0", 9, "device.sprocket_teeth"),
        ("sprocket_teeth = 11", "sprocket_teeth = 1", 9, "device.sprocket_teeth"),
        ("pitch_radius_m = 0.0902", "pitch_radius_m = -0.0902", 10, "device.pitch_radius_m"),
        ("chain_pitch_m = 0.0508", "chain_pitch_m = 0.0", 11, "device.chain_pitch_m"),
        ("hall_magnets = 12", "hall_magnets = 0", 12, "device.hall_magnets"),
        ("setpoint_rpm = 90.0", "setpoint_rpm = -90.0", 15, "run.setpoint_rpm"),
        ("chain_start_s = 4.0", "chain_start_s = inf", 16, "run.chain_start_s"),
        ("# ratio_rpm_per_kmh = 13.85", "ratio_rpm_per_kmh = 0.0", 17, "run.ratio_rpm_per_kmh"),
        ("# active_state = \"W\"", "active_state = \"\"", 18, "run.active_state"),
        ("chain_start_s = 4.0", "chain_start_s = 4.0\nprofile = \"profile.csv\"", 17, "run.profile"),
        ("setpoint_rpm = 90.0", "profile = \"../other/profile.csv\"", 15, "run.profile"),
        ("setpoint_rpm = 90.0", "profile = \"fills.csv\"", 15, "run.profile"),
        ("# config = ", "config_sha256 = \"abc\"\n# ", 21, "provenance.config_sha256"),
    ];
    for (from, to, line, key) in cases {
        let t = GOOD.replace(from, to);
        assert_ne!(t, GOOD, "{from}");
        let e = parse(&t).unwrap_err();
        assert!(matches!(e, TrialError::InvalidMeta { .. }), "{to}: {e:?}");
        let m = e.to_string();
        assert!(m.starts_with(&format!("trial.toml:{line}:")), "{to}: {m}");
        assert!(m.contains(&format!("`{key}`")), "{to}: {m}");
    }
}

#[test]
fn optional_sections_may_be_absent() {
    let t = &GOOD[..GOOD.find("[run]").unwrap()];
    let m = parse(t).unwrap();
    assert_eq!(m.run, Run::default());
    assert_eq!(m.run.chain_start_s, 0.0);
    assert_eq!(m.run.active_state(), DEFAULT_ACTIVE_STATE);
    assert_eq!(m.run.profile_file(), "profile.csv");
    assert_eq!(m.provenance, None);
    // Integers are accepted for real-valued keys.
    let m = parse(&GOOD.replace("chain_angle_deg = 117.0", "chain_angle_deg = 117")).unwrap();
    assert_eq!(m.device.chain_angle_deg, 117.0);
}

#[test]
fn read_and_write_files() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("trial.toml");
    let e = TrialMeta::read(&p).unwrap_err();
    assert!(matches!(e, TrialError::MissingFile { .. }) && e.to_string().contains("trial.toml"), "{e:?}");
    fs::write(&p, GOOD.replace("kind", "knd")).unwrap();
    let e = TrialMeta::read(&p).unwrap_err().to_string();
    assert!(e.starts_with(&format!("{}:2:1:", p.display())) && e.contains("`knd`"), "{e}");
    let m = parse(GOOD).unwrap();
    m.write(&p).unwrap();
    assert_eq!(TrialMeta::read(&p).unwrap(), m);
    let mut bad = m.clone();
    bad.device.chain_pitch_m = Some(f64::NAN);
    let e = bad.write(&p).unwrap_err().to_string();
    assert!(e.contains("`device.chain_pitch_m`"), "{e}");
    assert_eq!(TrialMeta::read(&p).unwrap(), m, "a refused write left the old file");
}

/// `[repose]`: the billets' measured angle of repose, one value per repeat; each in (0, 90) degrees, at
/// least one, no other key.
#[test]
fn repose_section_is_read_and_checked() {
    let with = |body: &str| format!("{GOOD}\n[repose]\n{body}\n");
    let m = parse(&with("angles_deg = [27.57, 28.63, 29.41]")).unwrap();
    let r = m.repose.as_ref().unwrap();
    assert_eq!(r.angles_deg, vec![27.57, 28.63, 29.41]);
    assert!((r.mean_deg() - 28.536_666_666).abs() < 1e-6);
    let back = TrialMeta::from_toml_str("t.toml", &m.to_toml_string().unwrap()).unwrap();
    assert_eq!(back, m);
    assert_eq!(parse(GOOD).unwrap().repose, None);
    let line = GOOD.lines().count() + 3;
    for (body, key, what) in [
        ("angles_deg = []", "repose.angles_deg", "at least one"),
        ("angles_deg = [27.0, 95.0]", "repose.angles_deg", "95"),
        ("angles_deg = [-1.0]", "repose.angles_deg", "-1"),
        ("angles_deg = [nan]", "repose.angles_deg", "NaN"),
    ] {
        let e = parse(&with(body)).unwrap_err();
        let m = e.to_string();
        assert!(matches!(e, TrialError::InvalidMeta { .. }), "{body}: {e:?}");
        assert!(m.starts_with(&format!("trial.toml:{line}:")) && m.contains(&format!("`{key}`")), "{body}: {m}");
        assert!(m.contains(what), "{body}: {m}");
    }
    let e = parse(&with("angles_deg = [27.0]\nmethod = \"slice\"")).unwrap_err().to_string();
    assert!(e.contains("`repose.method`") && e.contains("unknown field"), "{e}");
    let e = parse(&with("angle_deg = 27.0")).unwrap_err().to_string();
    assert!(e.contains("repose"), "{e}");
}
