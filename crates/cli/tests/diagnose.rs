//! `canetwin diagnose` end to end: a simulated trial in, diagnosis.json with the spec's keys, report.md and the
//! plots out; bad trial folders and flags give a clear error and a non-zero exit.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_canetwin"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("canetwin-diagnose-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn twin_trial(dir: &Path, extra: &[&str]) {
    let duration = if extra.contains(&"--duration") { &[][..] } else { &["--duration", "90"][..] };
    let o = bin()
        .args(["twin", "--fidelity", "surrogate", "--feed-level", "150", "--quiet", "--trial-out"])
        .arg(dir)
        .args(duration)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn diagnose(trial: &Path, out: &Path) -> std::process::Output {
    bin().args(["diagnose", "--quiet", "--trial"]).arg(trial).arg("--out").arg(out).output().unwrap()
}

#[test]
fn a_twin_trial_with_a_missing_magnet_is_diagnosed_and_the_overlay_round_trips() {
    let d = tmp("magnet");
    let overlay = d.join("hidden.toml");
    std::fs::write(&overlay, "[hall_missing_magnet]\nmagnet_index = 3\n").unwrap();
    twin_trial(&d.join("trial"), &["--overlay", overlay.to_str().unwrap()]);
    let out = d.join("diag");
    let o = diagnose(&d.join("trial"), &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("diagnosis.json")).unwrap()).unwrap();
    for k in ["verdict", "discrepancies", "cause", "candidates", "extension", "gain"] {
        assert!(j.get(k).is_some(), "diagnosis.json lacks `{k}`");
    }
    assert_eq!(j["verdict"], "cause_found", "{j:#}");
    assert_eq!(j["cause"]["mechanism"], "hall_missing_magnet");
    assert_eq!(j["cause"]["parameters"]["magnet_index"], 3.0);
    let dims: Vec<&str> =
        j["discrepancies"].as_array().unwrap().iter().map(|d| d["dimension"].as_str().unwrap()).collect();
    for dim in ["totals", "bar_index", "time", "sprocket_phase", "hall_intervals", "drive_spectrum", "speed_vs_load"] {
        assert!(dims.contains(&dim), "no `{dim}` test: {dims:?}");
    }
    for g in ["metric", "baseline", "extended", "sq_abs_error_baseline", "sq_abs_error_extended"] {
        assert!(j["gain"].get(g).is_some(), "gain lacks `{g}`");
    }
    assert!(std::fs::read_to_string(out.join("report.md")).unwrap().contains("hall_missing_magnet"));
    assert!(out.join("hall_intervals.svg").exists() && out.join("bar_index.svg").exists());
    // The written overlay is accepted by the twin.
    let ext = out.join("extension.toml");
    assert!(std::fs::read_to_string(&ext).unwrap().contains("[hall_missing_magnet]"));
    twin_trial(&d.join("again"), &["--overlay", ext.to_str().unwrap(), "--duration", "10"]);
}

#[test]
fn bad_trial_folders_and_flags_fail_cleanly() {
    let d = tmp("bad");
    // No folder.
    let o = diagnose(&d.join("missing"), &d.join("o1"));
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("trial.toml"), "{}", String::from_utf8_lossy(&o.stderr));
    // A good trial, then broken copies of it.
    let good = d.join("good");
    twin_trial(&good, &["--duration", "30"]);
    let copy = |name: &str| {
        let c = d.join(name);
        std::fs::create_dir_all(&c).unwrap();
        for f in std::fs::read_dir(&good).unwrap() {
            let f = f.unwrap();
            std::fs::copy(f.path(), c.join(f.file_name())).unwrap();
        }
        c
    };
    let cases: Vec<(PathBuf, &str)> = vec![
        {
            let c = copy("nofills");
            std::fs::remove_file(c.join("fills.csv")).unwrap();
            (c, "fills.csv")
        },
        {
            let c = copy("badrow");
            let t = std::fs::read_to_string(c.join("fills.csv")).unwrap();
            let mut lines: Vec<String> = t.lines().map(String::from).collect();
            lines[3] = lines[3].replacen(',', ",x", 1);
            std::fs::write(c.join("fills.csv"), lines.join("\n")).unwrap();
            (c, "fills.csv")
        },
        {
            let c = copy("unknownkey");
            let t = std::fs::read_to_string(c.join("trial.toml")).unwrap();
            std::fs::write(c.join("trial.toml"), t.replace("[device]", "[device]\nchain_angel_deg = 117.0")).unwrap();
            (c, "chain_angel_deg")
        },
        {
            let c = copy("units");
            let t = std::fs::read_to_string(c.join("drive.csv")).unwrap();
            std::fs::write(c.join("drive.csv"), t.replacen("pressure_pa", "pressure_bar", 1)).unwrap();
            (c, "pressure_bar")
        },
        {
            // Another device than the model's (its references would run the wrong chain).
            let c = copy("otherdevice");
            let t = std::fs::read_to_string(c.join("trial.toml")).unwrap();
            std::fs::write(c.join("trial.toml"), t.replace("rake_bars_on_chain = 10", "rake_bars_on_chain = 12"))
                .unwrap();
            (c, "rake_bars_on_chain = 12 against the model's 10")
        },
        {
            // Clocks that disagree (a reference would run from the stated start: 10⁹ s).
            let c = copy("clocks");
            let t = std::fs::read_to_string(c.join("trial.toml")).unwrap();
            std::fs::write(c.join("trial.toml"), t.replace("chain_start_s = 4.0", "chain_start_s = 1e9")).unwrap();
            (c, "before the chain started")
        },
        {
            // A gap in the drive log (its spectra read it as evenly sampled).
            let c = copy("gap");
            let t = std::fs::read_to_string(c.join("drive.csv")).unwrap();
            let lines: Vec<&str> = t.lines().collect();
            let kept: Vec<&str> = lines[..200].iter().chain(&lines[260..]).copied().collect();
            std::fs::write(c.join("drive.csv"), kept.join("\n") + "\n").unwrap();
            (c, "evenly sampled")
        },
        {
            // A stray Hall edge long after the run (the references would be simulated up to it).
            let c = copy("late");
            let t = std::fs::read_to_string(c.join("hall.csv")).unwrap();
            std::fs::write(c.join("hall.csv"), t + "10000\n").unwrap();
            (c, "after the drive log's end")
        },
    ];
    for (dir, needle) in cases {
        let o = diagnose(&dir, &d.join("out"));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{} passed", dir.display());
        assert!(err.contains(needle), "{}: {err}", dir.display());
        assert!(!err.contains("panicked"), "{err}");
    }
    let o = bin().args(["diagnose", "--out"]).arg(d.join("o")).output().unwrap();
    assert!(!o.status.success(), "neither --trial nor --table");
    // A condition table of another condition than the model's (its runs load 200 billets at 90 rpm).
    let table = d.join("other.csv");
    std::fs::write(
        &table,
        "source,angle_deg,billets,rpm,sq,se,sm,bars,repeats\np,97,200,90,0.43,,,,3\np,117,400,90,0.76,,,,3\n",
    )
    .unwrap();
    let o = bin().args(["diagnose", "--quiet", "--table"]).arg(&table).arg("--out").arg(d.join("ot")).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("at 117°: 400 billets, but the model loads 200"), "{err}");
    // Rows at one angle only: leave-one-angle-out has nothing to hold out.
    std::fs::write(
        &table,
        "source,angle_deg,billets,rpm,sq,se,sm,bars,repeats\np,97,200,90,0.43,,,,3\np,97,200,90,0.45,,,,3\n",
    )
    .unwrap();
    let o = bin().args(["diagnose", "--quiet", "--table"]).arg(&table).arg("--out").arg(d.join("ot")).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("two rows with an Sq at 97°"), "{err}");
    for flag in ["--runs", "--check-runs"] {
        let o = bin()
            .args(["diagnose", "--trial"])
            .arg(&good)
            .args([flag, "0", "--out"])
            .arg(d.join("o"))
            .output()
            .unwrap();
        assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains(flag), "{flag} 0 passed");
    }
}

/// Changes one CSV row in place, given the header.
type RowEdit<'a> = &'a dyn Fn(&[&str], &mut Vec<String>);

/// Keeps the rows of a CSV file whose first column (time, s) is below `t_s`, or changes them with `edit`.
fn edit_csv(path: &Path, t_s: f64, edit: Option<RowEdit<'_>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let mut out = vec![header.join(",")];
    for l in lines {
        let mut cells: Vec<String> = l.split(',').map(str::to_string).collect();
        if cells[0].parse::<f64>().unwrap() < t_s {
            out.push(l.to_string());
        } else if let Some(e) = edit {
            e(&header, &mut cells);
            out.push(cells.join(","));
        }
    }
    std::fs::write(path, out.join("\n") + "\n").unwrap();
}

#[test]
fn a_stalled_chain_is_reported_and_only_the_running_part_diagnosed() {
    let d = tmp("stall");
    let trial = d.join("trial");
    twin_trial(&trial, &["--duration", "60"]);
    // The chain stops for good at 40 s while the drive log runs on: no bars, no Hall edges after it.
    edit_csv(&trial.join("fills.csv"), 40.0, None);
    edit_csv(&trial.join("hall.csv"), 40.0, None);
    let stop = |h: &[&str], c: &mut Vec<String>| {
        for (i, name) in h.iter().enumerate() {
            if ["estimated_rpm", "true_rpm", "pressure_pa", "valve_command", "chain_speed_mps"].contains(name) {
                c[i] = "0".into();
            }
        }
    };
    edit_csv(&trial.join("drive.csv"), 40.0, Some(&stop));
    let out = d.join("diag");
    let o = diagnose(&trial, &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("diagnosis.json")).unwrap()).unwrap();
    let t = j["chain_stopped_at_s"].as_f64().unwrap_or_else(|| panic!("no stall found: {j:#}"));
    assert!((39.9..40.2).contains(&t), "stopped at {t}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("stopped for good"));
    assert!(std::fs::read_to_string(out.join("report.md")).unwrap().contains("The chain stopped for good"));
    // The unchanged trial has no stall.
    let clean = d.join("clean");
    twin_trial(&clean, &["--duration", "30"]);
    let o = diagnose(&clean, &d.join("diag2"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("diag2").join("diagnosis.json")).unwrap()).unwrap();
    assert!(j["chain_stopped_at_s"].is_null(), "{}", j["chain_stopped_at_s"]);
}

/// `diagnose --table wang2022` with the surrogate: the paper's three physical Sq against the baseline, the
/// files written, and the baseline's Sq being the device's Sq (bars with 1 or 2 billets). At 117° and 90 rpm
/// with 200 billets emptying, the condition the surrogate was calibrated and validated at, the DEM's pooled Sq
/// over 15 held-out seeds (1116 bars) is 27.1 % (README, held-out validation): the baseline must be within
/// 5 points (the DEM's standard error 1.3, the surrogate's mean over its 24 runs about 2, and the surrogate's
/// validated error at that point under 3). Counting only single billets would give about half.
#[test]
fn the_paper_table_is_diagnosed_against_the_device_sq() {
    let d = tmp("table");
    let o = bin().args(["diagnose", "--table", "wang2022", "--quiet", "--out"]).arg(&d).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["diagnosis.json", "report.md", "sq_vs_angle.svg", "sq_vs_angle.png"] {
        assert!(d.join(f).is_file(), "{f} missing");
    }
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("diagnosis.json")).unwrap()).unwrap();
    let rows = j["table"]["rows"].as_array().unwrap();
    let angles: Vec<f64> = rows.iter().map(|r| r["angle_deg"].as_f64().unwrap()).collect();
    assert_eq!(angles, [97.0, 117.0, 127.0]);
    let sq117 = rows[1]["sq_baseline"].as_f64().unwrap();
    assert!((sq117 - 0.271).abs() < 0.05, "baseline Sq at 117°: {sq117}");
    assert!((rows[1]["sq_measured"].as_f64().unwrap() - 0.764).abs() < 1e-9);
    assert!(j["table"]["baseline_rmse"].as_f64().unwrap() > 0.0);
    assert!(std::fs::read_to_string(d.join("report.md")).unwrap().contains("wang2022_edem"));
}

/// `calibrate --box-ripple` on surrogate twin trials recovers the surrogate's own ripple: a shaken box at
/// 2 mm and 20 Hz and at 1.5 mm and 12 Hz (300 s each: their lines stand 5–8 times above the lock-in's
/// noise, so the force per millimetre comes back to about ±15 %, tolerance 25 %, and the frequency
/// exponent from two frequencies to about ±0.4, tolerance 0.8), beside a trial without a box vibration,
/// which is reported and not fitted. The twin writes overlay.toml only where extensions were on.
#[test]
fn calibrate_box_ripple_recovers_the_surrogates_own_ripple() {
    let d = tmp("ripple");
    let mut trials = Vec::new();
    for (name, overlay) in [
        ("a", Some("[box_vibration]\namplitude_m = 0.002\nfrequency_hz = 20.0\n")),
        ("b", Some("[box_vibration]\namplitude_m = 0.0015\nfrequency_hz = 12.0\n")),
        ("none", None),
    ] {
        let dir = d.join(name);
        let mut extra = vec!["--duration".to_string(), "300".into(), "--angle".into(), "117".into()];
        if let Some(text) = overlay {
            let path = d.join(format!("{name}.toml"));
            std::fs::write(&path, text).unwrap();
            extra.extend(["--overlay".to_string(), path.display().to_string()]);
        }
        twin_trial(&dir, &extra.iter().map(String::as_str).collect::<Vec<_>>());
        assert_eq!(dir.join("overlay.toml").exists(), overlay.is_some(), "{name}");
        trials.push(dir);
    }
    let embedded =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/surrogate.toml")).unwrap();
    let truth = canetwin_meter::surrogate::SurrogateFile::parse("embedded", &embedded).unwrap();
    let r0 = truth.extensions.box_vibration.as_ref().and_then(|b| b.ripple).expect("the embedded file has a ripple");
    let out = d.join("surrogate.toml");
    std::fs::write(&out, &embedded).unwrap();
    let o = bin().args(["calibrate", "--out"]).arg(&out).arg("--box-ripple").args(&trials).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}{stdout}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("| none |"), "the trial without a box vibration is reported: {stdout}");
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.starts_with('#'), "the header comments stay");
    let fitted = canetwin_meter::surrogate::SurrogateFile::parse("fitted", &text).unwrap();
    let r = fitted.extensions.box_vibration.as_ref().and_then(|b| b.ripple).expect("a ripple");
    assert_eq!(r.runs, 2);
    assert!((r.force_n_per_mm / r0.force_n_per_mm - 1.0).abs() < 0.25, "{r:?} against {r0:?}\n{stdout}");
    assert!((r.frequency_exponent - r0.frequency_exponent).abs() < 0.8, "{r:?} against {r0:?}\n{stdout}");
    // Nothing to fit to: a clear error, the file left alone.
    std::fs::write(&out, &embedded).unwrap();
    let o = bin().args(["calibrate", "--out"]).arg(&out).arg("--box-ripple").arg(&trials[2]).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no trial folder with a box vibration"));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), embedded);
}

/// `calibrate --repose`: repose output folders (summary.json's `angle_deg`, overlay.toml's billets) with
/// angles laid exactly on θ₀ + c_bb ln f_bb + c_L ΔL/cm give θ₀ and the coefficients back; the two
/// baseline runs' difference is the only spread; the rolling friction and the steel friction, not
/// varied, stay uncalibrated. A folder whose overlay does not change the billets, or without a summary,
/// is an error that leaves the file untouched.
#[test]
fn calibrate_repose_fits_the_design() {
    let d = tmp("repose-cal");
    let (t0, c_bb, c_l) = (26.0, 6.0, 2.5);
    let mut dirs = Vec::new();
    let runs: [(&str, Option<&str>, f64); 6] = [
        ("base1", None, t0 - 0.5),
        ("base2", None, t0 + 0.5),
        ("bb070", Some("[material_parameters]\nbillet_billet_friction_factor = 0.7\n"), t0 + c_bb * 0.7f64.ln()),
        ("bb140", Some("[material_parameters]\nbillet_billet_friction_factor = 1.4\n"), t0 + c_bb * 1.4f64.ln()),
        ("len040", Some("[billet_shape]\nlength_m = 0.040\n"), t0 - c_l),
        ("len060", Some("[billet_shape]\nlength_m = 0.060\n"), t0 + c_l),
    ];
    for (name, overlay, angle) in runs {
        let dir = d.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("summary.json"), format!("{{\"angle_deg\": {angle}, \"pile_height_m\": 0.1}}"))
            .unwrap();
        if let Some(o) = overlay {
            std::fs::write(dir.join("overlay.toml"), format!("format = \"canetwin-overlay/1\"\n{o}")).unwrap();
        }
        dirs.push(dir);
    }
    let embedded =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/surrogate.toml")).unwrap();
    let out = d.join("surrogate.toml");
    std::fs::write(&out, &embedded).unwrap();
    let o = bin().args(["calibrate", "--out"]).arg(&out).arg("--repose").args(&dirs).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}{stdout}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.starts_with('#'), "the header comments stay");
    let r = canetwin_meter::surrogate::SurrogateFile::parse("fitted", &text).unwrap().repose.expect("a repose model");
    assert!((r.angle_deg - t0).abs() < 1e-9, "{r:?}");
    assert!((r.billet_billet_friction.unwrap() - c_bb).abs() < 1e-9, "{r:?}");
    assert!((r.length_per_cm.unwrap() - c_l).abs() < 1e-9, "{r:?}");
    assert_eq!((r.billet_steel_friction, r.rolling_friction, r.runs), (None, None, 6));
    // The residuals ±0.5° on the two baseline runs: RSS 0.5 over 6 − 3 degrees of freedom.
    assert!((r.sd_deg - (0.5f64 / 3.0).sqrt()).abs() < 1e-9, "{r:?}");
    assert!(stdout.contains("not calibrated"), "{stdout}");
    // Bad folders: an error naming the folder, the file left alone.
    std::fs::write(&out, &embedded).unwrap();
    let shaken = d.join("shaken");
    std::fs::create_dir_all(&shaken).unwrap();
    std::fs::write(shaken.join("summary.json"), "{\"angle_deg\": 26.0, \"pile_height_m\": 0.1}").unwrap();
    std::fs::write(
        shaken.join("overlay.toml"),
        "format = \"canetwin-overlay/1\"\n[box_vibration]\namplitude_m = 0.001\nfrequency_hz = 20.0\n",
    )
    .unwrap();
    let empty = d.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    // A twin's or a fill's summary: its `angle_deg` is the chain's.
    let chain = d.join("chain");
    std::fs::create_dir_all(&chain).unwrap();
    std::fs::write(chain.join("summary.json"), "{\"angle_deg\": 117.0, \"sq\": 0.5}").unwrap();
    for bad in [&shaken, &empty, &chain, &dirs[0]] {
        let o = bin().args(["calibrate", "--out"]).arg(&out).arg("--repose").args(&dirs).arg(bad).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(&bad.display().to_string()), "{err}");
        assert_eq!(std::fs::read_to_string(&out).unwrap(), embedded);
    }
}
