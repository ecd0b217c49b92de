//! The `canetwin` binary end to end: outputs, JSON keys, and clear errors with non-zero exits.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_canetwin"))
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("canetwin-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn impact_writes_summary_and_history() {
    let out = tmp("impact");
    let o = bin()
        .args(["impact", "--config"])
        .arg(root().join("config/impact/test2_aluminium.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for k in [
        "contact_time_s",
        "max_overlap_m",
        "max_normal_force_n",
        "restitution_normal",
        "tangential_restitution",
        "rebound_angular_velocity_radps",
        "rebound_angle_deg",
    ] {
        assert!(s.get(k).is_some(), "missing {k}");
    }
    // spec/physics.md test 2, Al alloy: t_c 731.7 µs.
    let tc = s["contact_time_s"].as_f64().unwrap();
    assert!((tc * 1e6 / 731.7 - 1.0).abs() < 0.01, "{tc}");
    let h = std::fs::read_to_string(out.join("history.csv")).unwrap();
    assert!(h.starts_with("time_s,overlap_m,normal_force_n,tangential_force_n\n"));
    assert!(h.lines().count() > 100);
    // No temporary files are left behind.
    assert!(std::fs::read_dir(&out).unwrap().all(|e| !e.unwrap().file_name().to_string_lossy().ends_with(".tmp")));
}

fn run_bad(cfg: &str) -> (i32, String) {
    let d = tmp("bad");
    let p = d.join("bad.toml");
    std::fs::write(&p, cfg).unwrap();
    let o = bin().args(["impact", "--config"]).arg(&p).arg("--out").arg(d.join("out")).output().unwrap();
    (o.status.code().unwrap_or(-1), String::from_utf8_lossy(&o.stderr).into_owned())
}

const GOOD: &str = "[impact]\nkind = \"sphere_plane\"\nradius_m = 0.01\nspeed_mps = 1.0\n[material]\nyoungs_modulus_pa = 1e9\npoisson = 0.3\ndensity_kg_m3 = 1000.0\n[contact]\nrestitution = 0.5\n";

#[test]
fn bad_configs_fail_with_file_line_and_key() {
    let (code, err) = run_bad(&GOOD.replace("speed_mps = 1.0", "speed_mps = 1.0\nspeeed = 2.0"));
    assert_ne!(code, 0);
    assert!(err.contains("bad.toml:5:") && err.contains("speeed"), "{err}");
    let (code, err) = run_bad(&GOOD.replace("radius_m = 0.01", "radius_m = -0.01"));
    assert_ne!(code, 0);
    assert!(err.contains("bad.toml:3:") && err.contains("impact.radius_m"), "{err}");
    let (code, err) = run_bad(&GOOD.replace("restitution = 0.5", "restitution = 1.5"));
    assert_ne!(code, 0);
    assert!(err.contains("bad.toml:10:") && err.contains("contact.restitution"), "{err}");
    let (code, err) = run_bad(&GOOD.replace("poisson = 0.3", "poisson = 0.5"));
    assert_ne!(code, 0);
    assert!(err.contains("bad.toml:7:") && err.contains("material.poisson"), "{err}");
    let (code, err) = run_bad(&GOOD.replace("kind = \"sphere_plane\"", "kind = \"sphere_cube\""));
    assert_ne!(code, 0);
    assert!(err.contains("bad.toml:2:") && err.contains("sphere_cube"), "{err}");
    let (code, err) = run_bad("[impact\n");
    assert_ne!(code, 0);
    assert!(err.contains("bad.toml:1:"), "{err}");
    let o = bin().args(["impact", "--config", "/nonexistent/x.toml", "--out", "/tmp/x"]).output().unwrap();
    assert_ne!(o.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/x.toml"));
    for e in ["panicked", "RUST_BACKTRACE"] {
        assert!(!err.contains(e));
    }
}

#[test]
fn bench_json_has_the_spec_fields() {
    let o = bin()
        .args(["bench", "--case", "box600", "--threads", "1", "--settle", "0", "--steps", "200", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let line = String::from_utf8(o.stdout).unwrap();
    let v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
    for k in [
        "case",
        "threads",
        "spheres",
        "steps",
        "sphere_steps_per_s",
        "contacts_per_sphere",
        "wall_s",
        "real_time_factor",
        "peak_rss_bytes",
    ] {
        assert!(v.get(k).is_some(), "missing {k}");
    }
    assert_eq!(v["spheres"], 600);
    assert_eq!(v["steps"], 200);
    assert_eq!(v["team_step_fraction"], 0.0, "one thread: no team");
    assert!(v["core_round_trip_ns"].is_null());
    // Two threads with the team kept on: every timed step ran on the team, and the cores' round trip
    // is measured.
    let o = bin()
        .args([
            "bench",
            "--case",
            "box600",
            "--threads",
            "2",
            "--settle",
            "0",
            "--steps",
            "300",
            "--json",
            "--fixed-threads",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_str(String::from_utf8(o.stdout).unwrap().trim()).unwrap();
    assert_eq!(v["team_step_fraction"], 1.0);
    assert!(v["core_round_trip_ns"].as_f64().is_some_and(|x| x > 0.0 && x < 1e6), "{v}");
    let o = bin().args(["bench", "--case", "box601"]).output().unwrap();
    assert_ne!(o.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown case `box601`"));
    let o = bin().args(["bench", "--threads", "0"]).output().unwrap();
    assert_ne!(o.status.code(), Some(0));
}

/// `bench --spheres`: the sphere case at each size asked for, one JSON line each, in order; sizes
/// outside the range and `clump200` are refused with a message, not a panic.
#[test]
fn bench_runs_the_sphere_case_at_the_sizes_asked_for() {
    let dir = tmp("bench_spheres");
    let plot = dir.join("scaling.svg");
    let o = bin()
        .args(["bench", "--spheres", "150,1000", "--spheres", "600", "--threads", "1", "--settle", "0"])
        .args(["--steps", "20", "--json", "--plot"])
        .arg(&plot)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lines: Vec<serde_json::Value> =
        String::from_utf8(o.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let sizes: Vec<u64> = lines.iter().map(|v| v["spheres"].as_u64().unwrap()).collect();
    assert_eq!(sizes, [150, 1000, 600]);
    assert_eq!(lines[2]["case"], "box600");
    assert!(lines.iter().all(|v| v["steps"] == 20 && v["sphere_steps_per_s"].as_f64().unwrap() > 0.0));
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.contains("<svg") && svg.contains("20 %"), "the plot and its box600 bound");
    assert!(plot.with_extension("png").is_file());
    for (args, msg) in [
        (&["--spheres", "99"][..], "--spheres 99: the sphere case takes 100 to 1000000 spheres"),
        (&["--spheres", "2000000"][..], "--spheres 2000000"),
        (&["--case", "clump200", "--spheres", "500"][..], "not `clump200`"),
        (&["--spheres", "500", "--plot", "/nonexistent/dir/s.svg"][..], "no directory /nonexistent/dir"),
    ] {
        let o = bin().arg("bench").args(args).output().unwrap();
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(msg) && !err.contains("panicked"), "{args:?}: {err}");
    }
}

/// `canetwin twin` on the drive alone (fidelity `empty`, fast): a trial folder that reads back, the
/// summary's keys, drive.svg; a replayed profile gives profile.csv and its gaps in the summary.
#[test]
fn twin_writes_a_trial_that_reads_back() {
    let out = tmp("twin");
    let prof = out.join("p.csv");
    std::fs::write(&prof, "t_s,rpm\n0,60\n1,60\n2,90\n6,90\n7,0\n9,0\n").unwrap();
    let o = bin()
        .args(["twin", "--fidelity", "empty", "--duration", "6", "--quiet", "--trial-out"])
        .arg(&out)
        .arg("--profile")
        .arg(&prof)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t = canetwin_trial::Trial::read(&out).unwrap();
    assert_eq!(t.meta.kind, canetwin_trial::TrialKind::Simulated);
    assert_eq!(t.meta.device.hall_magnets, Some(12));
    assert!(t.hall.as_ref().unwrap().len() > 20, "Hall edges");
    let drive = t.drive.as_ref().unwrap();
    assert_eq!(drive.len(), 600, "a drive row every 10 ms");
    let p = t.profile.as_ref().unwrap();
    assert_eq!(p.rows.first().unwrap().t_s, 4.0, "the profile on the twin's clock: it starts with the chain");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for k in
        ["sq", "se", "sm", "tracking", "row", "pacing", "torque_identity_max_err_nm", "profile", "real_time_factor"]
    {
        assert!(s.get(k).is_some(), "missing {k}");
    }
    assert_eq!(s["profile"]["gaps"], 2, "2-6 s and 7-9 s are longer than 1.5 x the median interval (1 s)");
    assert!(std::fs::read_to_string(out.join("drive.svg")).unwrap().contains("<svg"));
}

#[test]
fn twin_rejects_bad_input_clearly() {
    let out = tmp("twin-bad");
    let bad = out.join("bad.csv");
    std::fs::write(&bad, "t_s,rpm\n0,60\n1,fast\n").unwrap();
    let magnet = out.join("magnet.toml");
    std::fs::write(&magnet, "format = \"canetwin-overlay/1\"\n[hall_missing_magnet]\nmagnet_index = 99\n").unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--angle".into(), "200".into()], "--angle"),
        (vec!["--profile".into(), bad.display().to_string()], "bad.csv:3: column `rpm`"),
        (vec!["--profile".into(), out.join("none.csv").display().to_string()], "none.csv"),
        (vec!["--speed-unit".into(), "furlongs".into()], "furlongs"),
        (vec!["--duration=-1".into()], "twin.duration_s"),
        // Refused before the run, not after it when its trial could not be written.
        (vec!["--setpoint".into(), "0".into()], "twin.setpoint_rpm"),
        // Longer than a `Duration` holds (these used to panic, or wait for ever).
        (vec!["--record-every".into(), "0.015".into()], "multiple of controller.period_s"),
        (vec!["--overlay".into(), magnet.display().to_string()], "magnet.toml: hall_missing_magnet.magnet_index = 99"),
        (vec!["--wait-subscriber".into(), "1e308".into()], "--wait-subscriber"),
        (vec!["--wait-subscriber".into(), "nan".into()], "--wait-subscriber"),
        (
            vec!["--controller".into(), "external".into(), "--controller-timeout".into(), "1e308".into()],
            "--controller-timeout",
        ),
    ];
    for (args, want) in cases {
        let o = bin()
            .args(["twin", "--fidelity", "empty", "--quiet", "--trial-out"])
            .arg(&out)
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} should fail");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn calibrate_validate_only_needs_folders() {
    let o = bin().args(["calibrate", "--out", "/tmp/never-written.toml", "--validate-only"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--validate"), "{err}");
    assert!(!std::path::Path::new("/tmp/never-written.toml").exists());
}

#[test]
fn monitor_rejects_times_beyond_a_duration() {
    for flag in ["--stale-after", "--summary-every"] {
        let o = bin().args(["monitor", flag, "1e308", "--instance", "cli_test_bad_monitor"]).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(flag) && !err.contains("panicked"), "{flag}: {err}");
    }
}

/// `canetwin calibrate` on a tiny design (two short DEM runs of 60 billets, and two with the box fed to
/// 40): a surrogate file that the
/// twin reads, with the config's hash; then `--validate-only` against those runs' trial folders.
#[test]
fn calibrate_writes_a_surrogate_the_twin_can_use() {
    let out = tmp("calibrate");
    let file = out.join("s.toml");
    let o = bin()
        .args([
            "calibrate",
            "--angles",
            "117",
            "--rpm",
            "90",
            "--repeats",
            "2",
            "--billets",
            "60",
            "--end-time",
            "12",
            "--feed-levels",
            "40",
            "--fed-end-time",
            "10",
            "--quiet",
        ])
        .arg("--out")
        .arg(&file)
        .arg("--runs-dir")
        .arg(out.join("runs"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&file).unwrap();
    let f = canetwin_meter::surrogate::SurrogateFile::parse("s.toml", &text).unwrap();
    // The draining point and the fed one (a feed topping the box up to 40 billets).
    assert_eq!(f.design.len(), 2);
    assert_eq!(f.design[0].seeds, vec![1000, 1001]);
    assert_eq!((f.design[0].feed_level, f.design[1].feed_level), (None, Some(40)));
    assert!(f.model.features.iter().any(|x| x == "fed") && f.model.zero_features.iter().any(|x| x == "fed"));
    assert!(f.fit.bars >= 20, "{} bars", f.fit.bars);
    let o = bin()
        .args(["calibrate", "--validate-only", "--out"])
        .arg(&file)
        .arg("--validate")
        .arg(out.join("runs"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("s.validation.json")).unwrap()).unwrap();
    let c = &v["conditions"][0];
    assert_eq!(c["angle_deg"], 117.0);
    assert!(c["bars"].as_u64().unwrap() >= 20);
    // In-sample, the fitted model reproduces the rates closely.
    for k in ["sq", "se", "sm"] {
        let (d, s) = (c["dem"][k].as_f64().unwrap(), c["surrogate"][k].as_f64().unwrap());
        assert!((d - s).abs() < 0.1, "{k}: {d} vs {s}");
        // Two runs: a clustered standard error and both runs' spread exist.
        let r = &c["rates"][k];
        assert!(r["se_clustered"].as_f64().unwrap().is_finite(), "{r}");
        assert!(r["between_run_sd_surrogate"].as_f64().unwrap() >= 0.0, "{r}");
    }
    assert!(c["design_effect"].as_f64().unwrap() >= 1.0 && c["chi_square_rao_scott_p"].as_f64().is_some(), "{c}");
    // A bad flag is an error, not a panic.
    let o = bin().args(["calibrate", "--rpm", "0", "--out"]).arg(out.join("x.toml")).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--rpm"));
}

/// `calibrate --extensions` on a small fed design: one run per extension variant with the box fed, each
/// named for its feed level, and every fill-related effect written into the file, whose header says how.
#[test]
fn extension_calibration_runs_fed_boxes() {
    let out = tmp("calibrate-ext");
    let file = out.join("s.toml");
    std::fs::copy(root().join("config/surrogate.toml"), &file).unwrap();
    let o = bin()
        .args(["calibrate", "--extensions", "--extension-angles", "117", "--extension-seeds", "1"])
        .args(["--extension-feed-level", "30", "--billets", "40", "--fed-end-time", "7", "--quiet"])
        .arg("--out")
        .arg(&file)
        .arg("--runs-dir")
        .arg(out.join("runs"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let runs: Vec<String> = std::fs::read_dir(out.join("runs/extensions"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(runs.len(), 10, "{runs:?}");
    assert!(runs.iter().all(|r| r.contains("_117deg_feed30_s1000")), "{runs:?}");
    let text = std::fs::read_to_string(&file).unwrap();
    assert!(text.contains("the box fed to 30 billets"), "{}", &text[..600]);
    let f = canetwin_meter::surrogate::SurrogateFile::parse("s.toml", &text).unwrap();
    let e = &f.extensions;
    assert!(e.chain_vibration.is_some() && e.box_vibration.is_some() && e.defective_rake_bar.is_some());
    assert!(e.billet_shape.is_some() && e.material_parameters.is_some());
    let o =
        bin().args(["calibrate", "--extensions", "--extension-feed-level", "0", "--out"]).arg(&file).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("feed level"));
}

/// The twin (surrogate, thousands of bars) and the monitor as two real processes on a unique instance:
/// every bar with 0 billets in the twin's fills.csv is flagged `miss` exactly once, nothing else is a
/// miss, nothing is lost, and the summary's counts match the trial.
#[test]
fn twin_and_monitor_processes_flag_every_miss_exactly_once() {
    let out = tmp("e2e");
    let instance = format!("e2e-{}", std::process::id());
    let mut monitor = Command::new(env!("CARGO_BIN_EXE_canetwin"))
        .args(["monitor", "--json", "--runs", "1", "--instance", &instance])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Read the monitor's output while the twin runs: a full pipe would stall the monitor.
    let mut stdout = monitor.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut stdout, &mut s).unwrap();
        s
    });
    let o = bin()
        .args(["twin", "--fidelity", "surrogate", "--duration", "900", "--feed-level", "150", "--quiet"])
        .args(["--publish", "--wait-subscriber", "10", "--instance", &instance, "--trial-out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(monitor.wait().unwrap().success());
    let text = reader.join().unwrap();
    let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let t = canetwin_trial::Trial::read(&out).unwrap();
    assert!(t.fills.len() > 3000, "{} bars", t.fills.len());
    let zero_rows: Vec<u64> =
        t.fills.iter().enumerate().filter(|(_, f)| f.count == 0).map(|(k, _)| k as u64 + 1).collect();
    let mut misses: Vec<u64> =
        lines.iter().filter(|l| l["kind"] == "miss").map(|l| l["fill_seq"].as_u64().unwrap()).collect();
    misses.sort_unstable();
    assert!(!zero_rows.is_empty());
    assert_eq!(misses, zero_rows, "every empty bar flagged once, nothing else");
    let summary = lines.iter().rfind(|l| l["kind"] == "summary").expect("a summary");
    assert_eq!(summary["lost"], 0);
    assert_eq!(summary["bars"].as_u64().unwrap() as usize, t.fills.len());
    assert_eq!(summary["misses"].as_u64().unwrap() as usize, zero_rows.len());
    for l in lines.iter().filter(|l| l["kind"] != "summary") {
        for k in
            ["kind", "state", "seq", "run_id", "fill_seq", "bar_index", "sim_time_s", "value", "unit", "latency_us"]
        {
            assert!(l.get(k).is_some(), "alarm line without {k}: {l}");
        }
    }
}

/// `fill` and `sweep` with `--overlay`: a bad overlay file fails before any simulation, with the file, line
/// and key; a good one is applied and named in summary.json's `extensions`.
#[test]
fn fill_and_sweep_take_an_overlay_and_reject_a_bad_one() {
    let out = tmp("overlay");
    let write = |name: &str, text: &str| {
        let p = out.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let cases = [
        (write("bad_overlay.toml", "[box_vibration]\namplitude_m = 1.0\nfrequency_hz = 20.0\n"), "bad_overlay.toml:2"),
        (write("bad_bar.toml", "[defective_rake_bar]\nbar_index = 99\n"), "bad_bar.toml:2"),
        (write("bad_key.toml", "[chain_vibration]\namplitude = 0.001\n"), "bad_key.toml"),
        (out.join("missing_overlay.toml"), "missing_overlay.toml"),
    ];
    for (verb, extra) in [("fill", vec!["--billets", "5"]), ("sweep", vec!["--angles", "117", "--repeats", "1"])] {
        for (path, want) in &cases {
            let o = bin()
                .args([verb, "--end-time", "0.05", "--quiet", "--out"])
                .arg(out.join(format!("{verb}-out")))
                .args(&extra)
                .arg("--overlay")
                .arg(path)
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{verb} {}: should fail", path.display());
            assert!(err.contains(want), "{verb} {}: {err}", path.display());
            assert!(!err.contains("panicked"), "{err}");
        }
    }
    let good = write(
        "good.toml",
        "format = \"canetwin-overlay/1\"\n[defective_rake_bar]\nbar_index = 3\nheight_loss_m = 0.01\n",
    );
    let run = out.join("fill-good");
    let o = bin()
        .args(["fill", "--billets", "5", "--end-time", "0.05", "--quiet", "--out"])
        .arg(&run)
        .arg("--overlay")
        .arg(&good)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["extensions"], serde_json::json!(["defective_rake_bar"]));
}

/// Every verb's one-line description in `canetwin --help` is its own (the monitor's once sat on
/// `diagnose`, and `monitor` showed its argument struct's doc comment).
#[test]
fn each_verb_is_described_by_its_own_line() {
    let o = bin().arg("--help").output().unwrap();
    assert!(o.status.success());
    let help = String::from_utf8_lossy(&o.stdout);
    let line = |verb: &str| {
        help.lines()
            .find(|l| l.trim_start().starts_with(&format!("{verb} ")))
            .unwrap_or_else(|| panic!("no `{verb}` in {help}"))
            .to_string()
    };
    assert!(line("diagnose").contains("Diagnoses measured data") && !line("diagnose").contains("monitor"), "{help}");
    assert!(line("monitor").contains("real-time monitor process"), "{help}");
    for verb in ["impact", "bench", "fill", "sweep", "repose", "analyze", "twin", "calibrate", "diagnose", "monitor"] {
        assert!(!line(verb).contains("Arguments of"), "{}", line(verb));
    }
}
