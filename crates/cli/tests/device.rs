//! `fill`, `sweep`, `repose` and `analyze` end to end on shortened cases (the full experiments are
//! benchmark-length runs): outputs, trial folders that read back, determinism across thread counts,
//! and clear errors.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_canetwin"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("canetwin-dev-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn short_fill(out: &Path, threads: &str, extra: &[&str]) {
    let o = bin()
        .args([
            "fill",
            "--angle",
            "117",
            "--billets",
            "40",
            "--end-time",
            "6.5",
            "--threads",
            threads,
            "--quiet",
            "--out",
        ])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn fill_writes_summary_trial_and_plot_and_is_deterministic_across_threads() {
    let (a, b) = (tmp("fill1"), tmp("fill2"));
    short_fill(&a, "1", &["--record", "0.25"]);
    short_fill(&b, "2", &["--vtk", "2.0"]);
    let s = json(&a.join("summary.json"));
    for k in [
        "angle_deg",
        "billets",
        "seed",
        "bars_counted",
        "sq",
        "se",
        "sm",
        "count_histogram",
        "sim_time_s",
        "wall_time_s",
        "real_time_factor",
        "sphere_steps_per_s",
    ] {
        assert!(!s[k].is_null(), "summary.json lacks `{k}`");
    }
    // The trial folder reads back through the trial format, and its fills give the summary's rates.
    let trial = canetwin_trial::Trial::read(&a).unwrap();
    assert_eq!(trial.meta.kind, canetwin_trial::TrialKind::Simulated);
    assert_eq!(trial.meta.device.chain_angle_deg, 117.0);
    let n = trial.fills.len() as u64;
    assert_eq!(s["bars_counted"].as_u64().unwrap(), n);
    // 2.5 s of chain at 0.848 m/s with a bar every 0.204 m: about 10 bars reach the line, minus the
    // ones that had not passed through the box since the start.
    assert!((4..=12).contains(&n), "{n} bars counted");
    let q = trial.fills.iter().filter(|f| (1..=2).contains(&f.count)).count() as f64 / n as f64;
    assert_eq!(s["sq"].as_f64().unwrap(), q);
    let hist: Vec<u64> = s["count_histogram"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
    assert_eq!(hist.iter().sum::<u64>(), n);
    // Bars come in chain order, a tenth of the pitch-line loop 2C + 2πR apart (C = 29 p / 2,
    // R = p / (2 sin(π/11)), p = 0.0508 m), at 0.848 m/s: 0.2406 s.
    let p = 0.0508_f64;
    let gap = (29.0 * p + 2.0 * std::f64::consts::PI * p / (2.0 * (std::f64::consts::PI / 11.0).sin())) / 10.0 / 0.848;
    for w in trial.fills.windows(2) {
        assert_eq!(w[1].bar_index, (w[0].bar_index + 1) % 10);
        let dt = w[1].t_s - w[0].t_s;
        assert!((dt - gap).abs() < 1e-9, "{dt} vs {gap}");
    }
    assert!(std::fs::metadata(a.join("fill.svg")).unwrap().len() > 1000);
    // VTK snapshots at t = 0, 2, 4, 6 s.
    let vtk: Vec<_> = std::fs::read_dir(b.join("vtk")).unwrap().collect();
    assert_eq!(vtk.len(), 4);
    assert!(std::fs::read_to_string(b.join("vtk/billets_00003.vtk")).unwrap().starts_with("# vtk DataFile"));
    // The pacing: the wall time at every whole simulated second, rising; the t = 4-20 s window's
    // real-time factor only for a run that got to 20 s.
    let t = json(&b.join("summary.json"));
    let paced: Vec<f64> =
        t["wall_time_at_sim_second_s"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(paced.len() as f64, t["sim_time_s"].as_f64().unwrap().floor(), "{paced:?}");
    assert!(paced.windows(2).all(|w| w[1] > w[0]) && paced[0] > 0.0, "{paced:?}");
    assert!(t["real_time_factor_4_20_s"].is_null());
    // Same seed, 1 and 2 threads: identical results but for the timing fields.
    for (k, v) in s.as_object().unwrap() {
        let timing = ["wall_time_s", "real_time_factor", "sphere_steps_per_s", "threads", "wall_time_at_sim_second_s"];
        if timing.contains(&k.as_str()) {
            continue;
        }
        assert_eq!(v, &t[k], "summary `{k}` differs between 1 and 2 threads");
    }
    assert_eq!(std::fs::read(a.join("fills.csv")).unwrap(), std::fs::read(b.join("fills.csv")).unwrap());

    // analyze on the recorded states.
    let o = bin().args(["analyze", "--run"]).arg(&a).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["velocity_field_front.svg", "velocity_field_side.svg", "trajectories.svg", "billet_velocity_force.svg"] {
        assert!(a.join("analysis").join(f).exists(), "{f}");
    }
    // Recorded states that cannot be right: an error naming the line and column, not a plot of them.
    let states = std::fs::read_to_string(a.join("states.csv")).unwrap();
    let row: Vec<&str> = states.lines().nth(1).unwrap().split(',').collect();
    let with = |k: usize, v: &str| {
        let mut r = row.clone();
        r[k] = v;
        r.join(",")
    };
    for (bad_row, column) in [(with(2, "NaN"), "x_m"), (with(1, "-1"), "id"), (with(0, "-5"), "t_s")] {
        let c = tmp(&format!("badstates-{column}"));
        std::fs::create_dir_all(&c).unwrap();
        for f in ["summary.json", "trial.toml"] {
            std::fs::copy(a.join(f), c.join(f)).unwrap();
        }
        let mut lines: Vec<String> = states.lines().take(3).map(String::from).collect();
        lines[2] = bad_row;
        std::fs::write(c.join("states.csv"), lines.join("\n") + "\n").unwrap();
        let o = bin().args(["analyze", "--run"]).arg(&c).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains("states.csv:3: column") && err.contains(column), "{err}");
    }
}

#[test]
fn sweep_writes_results_plot_and_condition_table() {
    let out = tmp("sweep");
    let o = bin()
        .args([
            "sweep",
            "--angles",
            "107,117",
            "--repeats",
            "2",
            "--billets",
            "30",
            "--end-time",
            "5.5",
            "--jobs",
            "2",
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = json(&out.join("sweep.json"));
    assert_eq!(s["runs"].as_array().unwrap().len(), 4);
    let pa = s["per_angle"].as_array().unwrap();
    assert_eq!(pa.len(), 2);
    // 117° has the paper's values beside it; 107° has none in the paper's text.
    assert_eq!(pa[1]["paper_physical_sq"].as_f64(), Some(0.764));
    assert!(pa[0]["paper_physical_sq"].is_null());
    assert!(s["rmse_sq_vs_edem_pts"].as_f64().is_some());
    let rows = canetwin_trial::read_conditions(out.join("conditions.csv")).unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[1].repeats, Some(2));
    for f in ["sq_se_vs_angle.svg", "sq_se_vs_angle.png"] {
        assert!(out.join(f).exists(), "{f}");
    }
    // Each run is a trial folder.
    let run = out.join("runs").join("117deg_s1");
    assert!(canetwin_trial::Trial::read(&run).is_ok());
}

#[test]
fn repose_on_a_small_pile_reports_both_methods() {
    let out = tmp("repose");
    let o =
        bin().args(["repose", "--billets", "150", "--threads", "2", "--quiet", "--out"]).arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = json(&out.join("summary.json"));
    for k in
        ["angle_deg", "angle_height_radius_deg", "pile_height_m", "pile_radius_m", "left_angle_deg", "right_angle_deg"]
    {
        assert!(s[k].as_f64().is_some(), "summary.json lacks `{k}`");
    }
    let (h, r) = (s["pile_height_m"].as_f64().unwrap(), s["pile_radius_m"].as_f64().unwrap());
    assert!((s["angle_height_radius_deg"].as_f64().unwrap() - (h / r).atan().to_degrees()).abs() < 1e-9);
    // 150 billets spread wider than the 0.40 m cylinder and lower than it was filled.
    assert!(r > 0.2 && h > 0.02 && h < 0.3, "H {h} R {r}");
    assert!(out.join("pile_profile.svg").exists() && out.join("pile.vtk").exists());
}

/// A pile that cannot be measured (here 40 billets, too few for a profile on every side of every
/// slice) fails with the measurement's reason and a non-zero exit, and keeps what it simulated: the pile
/// is written, and an earlier run's results in the folder, which describe another pile, are removed.
#[test]
fn repose_keeps_the_pile_it_cannot_measure() {
    let out = tmp("repose-unmeasurable");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("summary.json"), "{\"angle_deg\": 30.0}\n").unwrap();
    std::fs::write(out.join("pile_profile.svg"), "<svg/>").unwrap();
    let o = bin().args(["repose", "--billets", "40", "--threads", "2", "--quiet", "--out"]).arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "40 billets were measured: {err}");
    assert!(err.contains("slice method") && err.contains("pile.vtk") && !err.contains("panicked"), "{err}");
    let vtk = std::fs::read_to_string(out.join("pile.vtk")).unwrap();
    assert!(vtk.contains("POINTS 120 "), "40 billets of 3 spheres: {}", &vtk[..vtk.len().min(300)]);
    assert!(!out.join("summary.json").exists() && !out.join("pile_profile.svg").exists());
}

/// `repose --overlay`: the billets' friction from an overlay is the configuration's friction times the
/// factor (the same pile, bit for bit, as a configuration with that friction written in), the extensions
/// in force are written beside the results, and an overlay of a mechanism that does not change the
/// billets is an error naming the file and the key.
#[test]
fn repose_takes_an_overlay_of_the_billets() {
    let out = tmp("repose-overlay");
    std::fs::create_dir_all(&out).unwrap();
    let overlay = out.join("rough.toml");
    std::fs::write(
        &overlay,
        "format = \"canetwin-overlay/1\"\n[material_parameters]\nbillet_billet_friction_factor = 1.4\n",
    )
    .unwrap();
    let run = |extra: &[&std::ffi::OsStr], dir: &std::path::Path| {
        let o = bin()
            .args(["repose", "--billets", "150", "--threads", "2", "--quiet", "--out"])
            .arg(dir)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        json(&dir.join("summary.json"))
    };
    let with = run(&["--overlay".as_ref(), overlay.as_os_str()], &out.join("with"));
    assert_eq!(with["extensions"], serde_json::json!(["material_parameters"]));
    let written = std::fs::read_to_string(out.join("with").join("overlay.toml")).unwrap();
    assert!(written.contains("billet_billet_friction_factor = 1.4"), "{written}");
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/angle_of_repose.toml")).unwrap();
    let rough = format!("{}", 0.352 * 1.4);
    let cfg = out.join("rough_config.toml");
    let replaced = text.replacen("static_friction = 0.352", &format!("static_friction = {rough}"), 1);
    assert_ne!(replaced, text);
    std::fs::write(&cfg, replaced).unwrap();
    let direct = run(&["--config".as_ref(), cfg.as_os_str()], &out.join("direct"));
    assert_eq!(direct["extensions"], serde_json::json!([]));
    assert!(!out.join("direct").join("overlay.toml").exists());
    for k in ["angle_deg", "angle_height_radius_deg", "pile_height_m", "pile_radius_m", "steps"] {
        assert_eq!(with[k], direct[k], "{k}");
    }
    let bad = out.join("shaken.toml");
    std::fs::write(
        &bad,
        "format = \"canetwin-overlay/1\"\n[box_vibration]\namplitude_m = 0.001\nfrequency_hz = 20.0\n",
    )
    .unwrap();
    let o = bin()
        .args(["repose", "--billets", "150", "--overlay"])
        .arg(&bad)
        .arg("--out")
        .arg(out.join("bad"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("shaken.toml") && err.contains("box_vibration"), "{err}");
    assert!(!out.join("bad").join("summary.json").exists());
}

#[test]
fn bad_input_fails_clearly() {
    let out = tmp("bad");
    let o = bin().args(["fill", "--angle", "150", "--out"]).arg(&out).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--angle"));
    let cfg = out.join("bad.toml");
    std::fs::write(&cfg, "[chain]\nangel_deg = 117\n").unwrap();
    let o = bin().args(["fill", "--config"]).arg(&cfg).args(["--out"]).arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("bad.toml:2") && err.contains("angel_deg"), "{err}");
    std::fs::write(&cfg, "[counting]\nline_below_top_m = 2.0\n").unwrap();
    let o = bin().args(["fill", "--config"]).arg(&cfg).args(["--out"]).arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("bad.toml:2") && err.contains("counting.line_below_top_m"), "{err}");
    let o = bin().args(["analyze", "--run"]).arg(&out).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("summary.json"));
    let o = bin().args(["sweep", "--angles", "97,200", "--out"]).arg(&out).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("200"));
    // A sweep whose runs count no bar (no billets) ends with empty cells where the rates are unknown,
    // instead of failing to write its condition table.
    let empty = out.join("empty");
    let o = bin()
        .args(["sweep", "--angles", "117", "--repeats", "1", "--billets", "0", "--end-time", "5", "--quiet", "--out"])
        .arg(&empty)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = canetwin_trial::read_conditions(empty.join("conditions.csv")).unwrap();
    assert_eq!((rows[0].sq, rows[0].bars, rows[0].billets), (None, None, None));
    let o = bin().args(["sweep", "--angles", "117", "--jobs", "0", "--out"]).arg(&out).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--jobs"));
    // A run that ends before the factory placed every billet says how many it loaded, not how many were
    // asked for (60 a second: 30 in 0.5 s).
    let short = out.join("short");
    let o = bin()
        .args(["fill", "--billets", "100000", "--end-time", "0.5", "--quiet", "--out"])
        .arg(&short)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let meta = canetwin_trial::TrialMeta::read(short.join("trial.toml")).unwrap();
    assert!(meta.device.billets_loaded.is_some_and(|n| (25..=31).contains(&n)), "{:?}", meta.device.billets_loaded);
    // An angle twice would put two runs in one folder; seeds past 2^64 - 1 would wrap.
    let o = bin().args(["sweep", "--angles", "117,117", "--out"]).arg(&out).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("given twice"));
    let o = bin()
        .args(["sweep", "--angles", "117", "--repeats", "2", "--seed", "18446744073709551615", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("2^64"));
    // A device whose size overflows its geometry, and a time step above the Rayleigh time, are refused
    // with the key (they used to panic, and to blow the bed up).
    for (cfg_text, key) in [
        ("[chain]\npitch_m = 1e308\n", "chain.pitch_m"),
        ("[simulation]\ntime_step_s = 0.001\n", "simulation.time_step_s"),
        (
            "[materials.billet]\npoisson = -1.0\nshear_modulus_pa = 1.08e7\ndensity_kg_m3 = 244.67\n",
            "materials.billet.poisson",
        ),
    ] {
        std::fs::write(&cfg, cfg_text).unwrap();
        let o = bin().args(["fill", "--config"]).arg(&cfg).args(["--out"]).arg(&out).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains("bad.toml:2") && err.contains(key), "{cfg_text}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}
