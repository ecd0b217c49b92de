//! `canetwin calibrate --extensions`: DEM seed-filling runs with each fill-related model extension of the
//! diagnosis catalogue switched on, and the surrogate's extension effects fitted to them by maximum
//! likelihood with the baseline fill model held fixed (the surrogate issue's calibration, extended).

use crate::fill::run_into;
use crate::output::{ensure_dir, write_atomic};
use crate::progress;
use anyhow::{Context, Result, bail};
use canetwin_meter::config::{Loaded, REPOSE_MECHANISMS, SeedFillingConfig};
use canetwin_meter::extensions::{
    BilletShape, BoxVibration, ChainVibration, DefectiveRakeBar, Extensions, MaterialParameters,
};
use canetwin_meter::surrogate::{
    Baseline, DefectEffect, ExtensionEffects, FedLatch, FillInputs, MaterialEffect, ShapeEffect, SurrogateFile,
    VibrationEffect,
};
use std::path::Path;

/// A bar of an extension run: inputs, count, bar index, the run's extensions.
type Obs = (FillInputs, u32, u32, Extensions);

/// The design: (mechanism, run label, extensions) × angles × seeds.
fn design() -> Vec<(&'static str, &'static str, Extensions)> {
    let e = Extensions::default;
    vec![
        (
            "chain_vibration",
            "cv1mm20hz",
            Extensions {
                chain_vibration: Some(ChainVibration { chordal_action: false, amplitude_m: 0.001, frequency_hz: 20.0 }),
                ..e()
            },
        ),
        (
            "chain_vibration",
            "cv2mm25hz",
            Extensions {
                chain_vibration: Some(ChainVibration { chordal_action: false, amplitude_m: 0.002, frequency_hz: 25.0 }),
                ..e()
            },
        ),
        (
            "box_vibration",
            "bv1mm20hz",
            Extensions { box_vibration: Some(BoxVibration { amplitude_m: 0.001, frequency_hz: 20.0 }), ..e() },
        ),
        (
            "box_vibration",
            "bv2mm25hz",
            Extensions { box_vibration: Some(BoxVibration { amplitude_m: 0.002, frequency_hz: 25.0 }), ..e() },
        ),
        (
            "defective_rake_bar",
            "bar3h12mm",
            Extensions { defective_rake_bar: Some(DefectiveRakeBar { bar_index: 3, height_loss_m: 0.012 }), ..e() },
        ),
        (
            "billet_shape",
            "len60mm",
            Extensions { billet_shape: Some(BilletShape { length_m: 0.060, ..Default::default() }), ..e() },
        ),
        (
            "billet_shape",
            "bent50pc20deg",
            Extensions {
                billet_shape: Some(BilletShape { bent_fraction: 0.5, bend_deg: 20.0, ..Default::default() }),
                ..e()
            },
        ),
        (
            "material_parameters",
            "bb0.7",
            Extensions {
                material_parameters: Some(MaterialParameters {
                    billet_billet_friction_factor: 0.7,
                    ..Default::default()
                }),
                ..e()
            },
        ),
        (
            "material_parameters",
            "bs0.7",
            Extensions {
                material_parameters: Some(MaterialParameters {
                    billet_steel_friction_factor: 0.7,
                    ..Default::default()
                }),
                ..e()
            },
        ),
        (
            "material_parameters",
            "rf0.5",
            Extensions {
                material_parameters: Some(MaterialParameters { rolling_friction_factor: 0.5, ..Default::default() }),
                ..e()
            },
        ),
    ]
}

/// Nelder–Mead maximisation of `f` from `x0` with initial steps `step`.
fn nelder_mead(f: &dyn Fn(&[f64]) -> f64, x0: &[f64], step: f64) -> Vec<f64> {
    let n = x0.len();
    let mut pts: Vec<Vec<f64>> = vec![x0.to_vec()];
    for i in 0..n {
        let mut p = x0.to_vec();
        p[i] += step;
        pts.push(p);
    }
    let mut vals: Vec<f64> = pts.iter().map(|p| -f(p)).collect();
    for _ in 0..400 * n {
        let mut idx: Vec<usize> = (0..=n).collect();
        idx.sort_by(|&a, &b| vals[a].total_cmp(&vals[b]));
        let (best, worst, second) = (idx[0], idx[n], idx[n - 1]);
        if (vals[worst] - vals[best]).abs() < 1e-9 {
            break;
        }
        let c: Vec<f64> = (0..n).map(|k| idx[..n].iter().map(|&i| pts[i][k]).sum::<f64>() / n as f64).collect();
        let at = |t: f64| -> Vec<f64> { (0..n).map(|k| c[k] + t * (pts[worst][k] - c[k])).collect() };
        let r = at(-1.0);
        let fr = -f(&r);
        if fr < vals[best] {
            let e = at(-2.0);
            let fe = -f(&e);
            if fe < fr { (pts[worst], vals[worst]) = (e, fe) } else { (pts[worst], vals[worst]) = (r, fr) }
        } else if fr < vals[second] {
            (pts[worst], vals[worst]) = (r, fr);
        } else {
            let k = at(0.5);
            let fk = -f(&k);
            if fk < vals[worst] {
                (pts[worst], vals[worst]) = (k, fk);
            } else {
                for &i in &idx[1..] {
                    pts[i] = (0..n).map(|k| pts[best][k] + 0.5 * (pts[i][k] - pts[best][k])).collect();
                    vals[i] = -f(&pts[i]);
                }
            }
        }
    }
    let best = (0..=n).min_by(|&a, &b| vals[a].total_cmp(&vals[b])).unwrap_or(0);
    pts[best].clone()
}

fn log_lik(file: &SurrogateFile, effects: &ExtensionEffects, base: &Baseline, data: &[Obs]) -> f64 {
    data.iter()
        .map(|(x, c, bar, ext)| {
            let s = effects.shift(ext, *bar, x.angle_deg, x.rpm, base);
            file.model.probabilities_shifted(x, s)[(*c).min(4) as usize].max(1e-300).ln()
        })
        .sum()
}

/// Where and how the extension runs are made.
pub struct ExtensionDesign<'a> {
    /// Chain angles (degrees).
    pub angles: &'a [f64],
    /// Seeds per extension and angle, from `seed0`.
    pub seeds: u32,
    /// First seed.
    pub seed0: u64,
    /// `Some(level)`: a feed tops the box up to `level` billets for `fed_end_s` of simulated time (a fed
    /// box rarely jams, so a jam's empty bars do not stand in for the extension's effect); `None`: draining
    /// runs until the counting window closes.
    pub feed_level: Option<u32>,
    /// Simulated time of a fed run (s).
    pub fed_end_s: f64,
}

/// Runs the extension design and writes the surrogate file `out` (which must hold a calibrated base model)
/// with its `[extensions.*]` effects.
pub fn calibrate_extensions(
    base: &Loaded<SeedFillingConfig>,
    out: &Path,
    runs_dir: &Path,
    d: &ExtensionDesign,
    jobs: usize,
    quiet: bool,
) -> Result<()> {
    let (angles, seeds, seed0) = (d.angles, d.seeds, d.seed0);
    let text = std::fs::read_to_string(out)
        .with_context(|| format!("cannot read {} (calibrate the base model first)", out.display()))?;
    let mut file = SurrogateFile::parse(&out.display().to_string(), &text).map_err(anyhow::Error::msg)?;
    let rpm = 90.0;
    let mut work = Vec::new();
    for (mech, label, ext) in design() {
        for &angle in angles {
            for k in 0..seeds {
                work.push((mech, label, ext.clone(), angle, seed0 + u64::from(k)));
            }
        }
    }
    ensure_dir(runs_dir)?;
    progress::install_stop_handler();
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let threads = (cores / jobs.max(1)).max(1);
    let pb = progress::bar(work.len() as u64, quiet, "calibrate extensions", "runs");
    let t0 = std::time::Instant::now();
    let results = crate::pool::run_parallel(work.clone(), jobs, &pb, |(mech, label, ext, angle, seed)| {
        let (mut l, feed) = crate::calibrate::design_run_at(base, angle, rpm, seed, d.feed_level, d.fed_end_s);
        l.config.extensions = ext.clone();
        let dir = runs_dir.join(format!("{label}_{angle}deg{feed}_s{seed}"));
        let marker = dir.join("extension.toml");
        let reusable = std::fs::read_to_string(&marker).is_ok_and(|t| t == ext.to_toml());
        let rows: Vec<(u32, u32, u32)> = match canetwin_trial::Trial::read(&dir) {
            Ok(t) if reusable && !t.fills.is_empty() => {
                t.fills.iter().map(|f| (f.count, f.box_remaining.unwrap_or(0), f.bar_index)).collect()
            }
            _ => {
                let r = run_into(&l, &dir, Some(threads), None, None, true)
                    .map_err(|e| e.context(format!("run {label} at {angle} deg, seed {seed}")))?;
                if r.interrupted {
                    return Ok(None);
                }
                // The bars' load by chain phase too, for the extensions' effect on it (not fitted yet).
                crate::calibrate::write_phase_csv(&dir, &r.outcome.bar_phase_samples)?;
                write_atomic(&marker, ext.to_toml().as_bytes())?;
                r.outcome.events.iter().map(|e| (e.count, e.box_remaining, e.bar_index)).collect()
            }
        };
        let mut prev = None;
        let mut fed = FedLatch::of(&l.config.feed);
        let obs: Vec<Obs> = rows
            .into_iter()
            .map(|(count, n, bar)| {
                let n = f64::from(n);
                let x = FillInputs { angle_deg: angle, rpm, box_remaining: n, prev_count: prev, fed: fed.update(n) };
                prev = Some(count);
                (x, count, bar, ext.clone())
            })
            .collect();
        Ok(Some((mech, obs)))
    })?;
    pb.finish_and_clear();
    if progress::interrupted() {
        bail!("interrupted: {} of {} extension runs finished; nothing written", results.len(), work.len());
    }
    let basev = Baseline::of(&base.config);
    let pick =
        |m: &str| -> Vec<Obs> { results.iter().filter(|r| r.0 == m).flat_map(|r| r.1.iter().cloned()).collect() };
    let mut eff = ExtensionEffects::default();
    let mut report = Vec::new();
    let mut fit = |name: &str,
                   data: &[Obs],
                   make: &dyn Fn(&[f64]) -> ExtensionEffects,
                   dim: usize|
     -> ExtensionEffects {
        let ll0 = log_lik(&file, &make(&vec![0.0; dim]), &basev, data);
        let x = nelder_mead(&|x| log_lik(&file, &make(x), &basev, data), &vec![0.0; dim], 0.3);
        let ll = log_lik(&file, &make(&x), &basev, data);
        report.push(format!("{name}: {} bars, coefficients {x:?}, log-likelihood gain {:.1}", data.len(), ll - ll0));
        make(&x)
    };
    let cv = pick("chain_vibration");
    let bars = cv.len();
    let fitted = fit(
        "chain_vibration",
        &cv,
        &|x| ExtensionEffects {
            chain_vibration: Some(VibrationEffect {
                shift: x[0],
                shift_angle: x[1],
                log_scale: x[2],
                bars,
                ripple: None,
            }),
            ..Default::default()
        },
        3,
    );
    eff.chain_vibration = fitted.chain_vibration;
    let bv = pick("box_vibration");
    let bars = bv.len();
    let fitted = fit(
        "box_vibration",
        &bv,
        &|x| ExtensionEffects {
            box_vibration: Some(VibrationEffect {
                shift: x[0],
                shift_angle: x[1],
                log_scale: x[2],
                bars,
                ripple: None,
            }),
            ..Default::default()
        },
        3,
    );
    eff.box_vibration = fitted.box_vibration;
    // A shaken box's load ripple comes from runs of the DEM twin with the drive (`calibrate --box-ripple`):
    // these runs' bars move at their set speed, so no drive shows it. Kept as it was.
    if let Some(b) = &mut eff.box_vibration {
        b.ripple = file.extensions.box_vibration.as_ref().and_then(|v| v.ripple);
    }
    let db = pick("defective_rake_bar");
    let bars = db.iter().filter(|o| o.3.defective_rake_bar.as_ref().is_some_and(|d| d.bar_index == o.2)).count();
    let fitted = fit(
        "defective_rake_bar",
        &db,
        &|x| ExtensionEffects {
            defective_rake_bar: Some(DefectEffect { shift_per_cm: x[0], bars }),
            ..Default::default()
        },
        1,
    );
    eff.defective_rake_bar = fitted.defective_rake_bar;
    let bs = pick("billet_shape");
    let bars = bs.len();
    let fitted = fit(
        "billet_shape",
        &bs,
        &|x| ExtensionEffects {
            billet_shape: Some(ShapeEffect { length_shift: x[0], length_log_scale: x[1], bent_shift: x[2], bars }),
            ..Default::default()
        },
        3,
    );
    eff.billet_shape = fitted.billet_shape;
    let mp = pick("material_parameters");
    let bars = mp.len();
    let fitted = fit(
        "material_parameters",
        &mp,
        &|x| ExtensionEffects {
            material_parameters: Some(MaterialEffect {
                billet_billet_friction: x[0],
                billet_steel_friction: x[1],
                rolling_friction: x[2],
                restitution: 0.0,
                density: 0.0,
                bars,
            }),
            ..Default::default()
        },
        3,
    );
    eff.material_parameters = fitted.material_parameters;
    file.extensions = eff;
    let head: String = text.lines().take_while(|l| l.starts_with('#')).map(|l| format!("{l}\n")).collect();
    let boxes = d.feed_level.map_or("draining boxes".to_string(), |v| format!("the box fed to {v} billets"));
    let note = format!(
        "# Extension effects from {} DEM runs with the extensions on ({} angles × {} seeds, 90 rpm, {boxes}; runs\n\
         # found in the runs folder reused), {:.0} s.\n",
        work.len(),
        angles.len(),
        seeds,
        t0.elapsed().as_secs_f64()
    );
    let head = head
        .lines()
        .take_while(|l| !l.starts_with("# Extension effects"))
        .map(|l| format!("{l}\n"))
        .collect::<String>();
    write_atomic(out, format!("{head}{note}{}", file.to_toml()).as_bytes())?;
    for r in &report {
        println!("{r}");
    }
    println!("extension effects written to {}", out.display());
    Ok(())
}

/// One run of [`calibrate_box_ripple`]: its box vibration (amplitude (m), frequency (Hz)), the pressure's
/// line there and its noise (Pa), and the drive's pressure per newton of bar-force ripple at that frequency
/// (Pa/N).
struct RippleRun {
    name: String,
    box_vibration: Option<(f64, f64)>,
    line_pa: f64,
    noise_pa: f64,
    pa_per_n: f64,
    stalls: usize,
}

/// `canetwin calibrate --box-ripple`: the load ripple of a shaken box
/// ([`canetwin_meter::surrogate::RippleEffect`]) fitted to trial folders of the DEM twin and written into
/// the surrogate file `out`'s `[extensions.box_vibration]`. Each run's pressure line at the box's
/// frequency ([`canetwin_diagnose::signals::tone`]) is turned into a force on the bars through the drive's
/// own response: the surrogate twin at the run's conditions with a ripple of 1 N at that frequency. The
/// force F = k·(A / 1 mm)·(f / 20 Hz)^n is fitted by weighted least squares (each run by its line's
/// noise), n on a grid of 0.01. Prints each run's line, force and fit.
pub fn calibrate_box_ripple(out: &Path, trials: &[std::path::PathBuf]) -> Result<()> {
    use canetwin_diagnose::data::Observed;
    use canetwin_diagnose::signals::{hall_stats, tone};
    use canetwin_meter::surrogate::RippleEffect;
    let text = std::fs::read_to_string(out)
        .with_context(|| format!("cannot read {} (calibrate the base model first)", out.display()))?;
    let mut file = SurrogateFile::parse(&out.display().to_string(), &text).map_err(anyhow::Error::msg)?;
    if file.extensions.box_vibration.is_none() {
        bail!(
            "{}: no [extensions.box_vibration] to add the ripple to (run `canetwin calibrate --extensions`)",
            out.display()
        );
    }
    // The probe: this surrogate with a ripple of 1 N at 1 mm whatever the frequency, in a file of its own
    // beside `out` (the twin reads its surrogate from a file), removed afterwards.
    let mut probe = file.clone();
    if let Some(b) = &mut probe.extensions.box_vibration {
        b.ripple = Some(RippleEffect { force_n_per_mm: 1.0, frequency_exponent: 0.0, runs: 0 });
    }
    let probe_path = std::path::absolute(out.with_extension("ripple-probe.toml"))?;
    write_atomic(&probe_path, probe.to_toml().as_bytes())?;
    let mut setup = canetwin_diagnose::sim::SimSetup::embedded()?;
    setup.twin.config.twin.surrogate = probe_path.display().to_string();
    let (pitch, teeth, magnets) = canetwin_diagnose::sim::defaults(&setup);
    let measured: Result<Vec<Option<RippleRun>>> = trials
        .iter()
        .map(|dir| {
            let trial = canetwin_trial::Trial::read(dir).with_context(|| format!("trial folder {}", dir.display()))?;
            let overlay = dir.join(crate::twin::OVERLAY_FILE);
            let bv = if overlay.exists() {
                let src = canetwin_dem::config::Source::read(&overlay)?;
                Extensions::from_source(&src)?.box_vibration.filter(|b| b.amplitude_m > 0.0 && b.frequency_hz > 0.0)
            } else {
                None
            };
            let obs = Observed::from_trial(&trial, teeth, pitch, magnets);
            let stalls = hall_stats(&obs).stalls;
            let Some(d) = &obs.drive else {
                bail!("{}: no drive.csv (the ripple is read from its pressure)", dir.display())
            };
            let f = bv.as_ref().map_or(20.0, |b| b.frequency_hz);
            let Some((line_pa, noise_pa)) = tone(d, f, &stalls) else {
                println!("{}: left out, too little steady running (the chain stopped for good early)", dir.display());
                return Ok(None);
            };
            // The drive's response at f: the probe's line for 1 N.
            let ext = Extensions {
                box_vibration: Some(BoxVibration { amplitude_m: 0.001, frequency_hz: f }),
                ..Default::default()
            };
            let sim =
                setup.simulate(&obs, &ext, 1).map_err(|e| anyhow::anyhow!("{}: the probe: {e}", dir.display()))?;
            let sobs = Observed::from_trial(&sim, teeth, pitch, magnets);
            let pa_per_n = sobs
                .drive
                .as_ref()
                .and_then(|sd| tone(sd, f, &hall_stats(&sobs).stalls))
                .map(|x| x.0)
                .context("the probe run has no drive log")?;
            Ok(Some(RippleRun {
                name: dir.display().to_string(),
                box_vibration: bv.map(|b| (b.amplitude_m, b.frequency_hz)),
                line_pa,
                noise_pa,
                pa_per_n,
                stalls: stalls.len(),
            }))
        })
        .collect();
    let _ = std::fs::remove_file(&probe_path);
    let runs: Vec<RippleRun> = measured?.into_iter().flatten().collect();
    let shaken: Vec<&RippleRun> = runs.iter().filter(|r| r.box_vibration.is_some()).collect();
    if shaken.is_empty() {
        bail!("no trial folder with a box vibration in its overlay.toml: nothing to fit the ripple to");
    }
    // Weighted least squares of the force F_i = line_i / (Pa per N)_i, σ_i = noise_i / (Pa per N)_i.
    let fit_at = |n: f64| {
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for r in &shaken {
            let (a, f) = r.box_vibration.expect("shaken");
            let g = a / 1e-3 * (f / 20.0).powf(n);
            let (y, s) = (r.line_pa / r.pa_per_n, r.noise_pa / r.pa_per_n);
            sxy += y * g / (s * s);
            sxx += g * g / (s * s);
        }
        let k = sxy / sxx.max(1e-300);
        let chi2: f64 = shaken
            .iter()
            .map(|r| {
                let (a, f) = r.box_vibration.expect("shaken");
                let g = a / 1e-3 * (f / 20.0).powf(n);
                ((r.line_pa - k * g * r.pa_per_n) / r.noise_pa).powi(2)
            })
            .sum();
        (k, chi2)
    };
    let (n, (k, chi2)) = (-300..=300)
        .map(|i| f64::from(i) * 0.01)
        .map(|n| (n, fit_at(n)))
        .min_by(|a, b| a.1.1.total_cmp(&b.1.1))
        .expect("a grid");
    let fit = RippleEffect { force_n_per_mm: k, frequency_exponent: n, runs: shaken.len() };
    println!("run | box (mm, Hz) | line (Pa) | noise (Pa) | drive (Pa/N) | force (N) | fitted (N) | stalls");
    for r in &runs {
        let (box_text, fitted) = match r.box_vibration {
            Some((a, f)) => (format!("{:.2}, {f:.1}", 1e3 * a), format!("{:.4}", fit.force_n(a, f))),
            None => ("none".to_string(), "0".to_string()),
        };
        println!(
            "{} | {box_text} | {:.1} | {:.1} | {:.1} | {:.4} ± {:.4} | {fitted} | {}",
            r.name,
            r.line_pa,
            r.noise_pa,
            r.pa_per_n,
            r.line_pa / r.pa_per_n,
            r.noise_pa / r.pa_per_n,
            r.stalls
        );
    }
    println!(
        "ripple: {k:.4} N per mm at 20 Hz × (f / 20 Hz)^{n:.2}, χ² {chi2:.1} on {} degrees of freedom",
        shaken.len().saturating_sub(2)
    );
    if let Some(b) = &mut file.extensions.box_vibration {
        b.ripple = Some(fit);
    }
    // The file's header comments stay (the ripple's own `runs` says what it was fitted to).
    let head: String = text.lines().take_while(|l| l.starts_with('#')).map(|l| format!("{l}\n")).collect();
    write_atomic(out, format!("{head}{}", file.to_toml()).as_bytes())?;
    println!("ripple written to {}", out.display());
    Ok(())
}

/// The repose model's terms of a run's extensions ([`canetwin_meter::surrogate::repose_terms`]); an error
/// for a change the model has no term for, or a mechanism that does not change the billets.
fn repose_terms(ext: &Extensions, base_length_m: f64, dir: &Path) -> Result<[f64; 4]> {
    if let Some(other) = ext.active().into_iter().find(|m| !REPOSE_MECHANISMS.contains(m)) {
        bail!("{}: `{other}` does not change the billets", dir.display());
    }
    canetwin_meter::surrogate::repose_terms(ext, base_length_m)
        .map_err(|what| anyhow::anyhow!("{}: {what}: the repose model has no term for it", dir.display()))
}

/// `canetwin calibrate --repose`: the billets' angle of repose
/// ([`canetwin_meter::surrogate::ReposeModel`]) fitted by least squares to output folders of
/// `canetwin repose`, each its `summary.json` angle (slice method) and the extensions of its `overlay.toml`
/// (none: the baseline billets, `base_length_m` long (m)), and written into the surrogate file `out`'s
/// `[repose]`. A term the runs do not vary is left out (not calibrated). Prints each run, the fit and its
/// standard errors.
pub fn calibrate_repose(out: &Path, dirs: &[std::path::PathBuf], base_length_m: f64) -> Result<()> {
    use canetwin_meter::surrogate::ReposeModel;
    let text = std::fs::read_to_string(out)
        .with_context(|| format!("cannot read {} (calibrate the base model first)", out.display()))?;
    let mut file = SurrogateFile::parse(&out.display().to_string(), &text).map_err(anyhow::Error::msg)?;
    let mut runs: Vec<(String, [f64; 4], f64)> = Vec::new();
    let mut seen: Vec<std::path::PathBuf> = Vec::new();
    for dir in dirs {
        let real = std::fs::canonicalize(dir).with_context(|| format!("cannot open {}", dir.display()))?;
        if seen.contains(&real) {
            bail!("{}: given twice (each run counts once in the fit)", dir.display());
        }
        seen.push(real);
        let summary = dir.join("summary.json");
        let s: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(&summary).with_context(|| format!("cannot read {}", summary.display()))?,
        )
        .with_context(|| format!("{}: not JSON", summary.display()))?;
        // A repose summary has the pile's height beside its angle; a fill or twin summary's `angle_deg`
        // is the chain's.
        let Some(angle) = s
            .get("angle_deg")
            .and_then(serde_json::Value::as_f64)
            .filter(|a| a.is_finite() && s.get("pile_height_m").is_some_and(serde_json::Value::is_number))
        else {
            bail!(
                "{}: no finite `angle_deg` with a `pile_height_m` (not a `canetwin repose` summary)",
                summary.display()
            );
        };
        let overlay = dir.join(crate::twin::OVERLAY_FILE);
        let ext = if overlay.exists() {
            Extensions::from_source(&canetwin_dem::config::Source::read(&overlay)?)?
        } else {
            Extensions::default()
        };
        runs.push((dir.display().to_string(), repose_terms(&ext, base_length_m, dir)?, angle));
    }
    let names = ["billet_billet_friction", "billet_steel_friction", "rolling_friction", "length_per_cm"];
    let varied: Vec<usize> = (0..4).filter(|&k| runs.iter().any(|r| r.1[k] != 0.0)).collect();
    let p = 1 + varied.len();
    if runs.len() < p + 1 {
        bail!("{} runs for {p} coefficients: the fit needs at least {} (to know its spread)", runs.len(), p + 1);
    }
    let n = runs.len();
    let x = nalgebra::DMatrix::from_fn(n, p, |i, j| if j == 0 { 1.0 } else { runs[i].1[varied[j - 1]] });
    let y = nalgebra::DVector::from_iterator(n, runs.iter().map(|r| r.2));
    let xtx = x.transpose() * &x;
    let Some(inv) = xtx.clone().try_inverse() else {
        bail!(
            "the runs do not separate the terms {:?} (each needs runs of its own)",
            varied.iter().map(|&k| names[k]).collect::<Vec<_>>()
        );
    };
    let beta = &inv * x.transpose() * &y;
    let resid = &y - &x * &beta;
    let sd = (resid.norm_squared() / (n - p) as f64).sqrt();
    let se = |j: usize| sd * inv[(j, j)].sqrt();
    let coef = |k: usize| varied.iter().position(|&v| v == k).map(|j| beta[j + 1]);
    let model = ReposeModel {
        angle_deg: beta[0],
        sd_deg: sd,
        angle_se_deg: se(0),
        billet_billet_friction: coef(0),
        billet_steel_friction: coef(1),
        rolling_friction: coef(2),
        length_per_cm: coef(3),
        runs: n,
    };
    println!("run | ln f_bb | ln f_bs | ln f_r | ΔL (cm) | angle (°) | fitted (°)");
    for (i, r) in runs.iter().enumerate() {
        let fitted: f64 = (x.row(i) * &beta)[0];
        println!("{} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} | {fitted:.2}", r.0, r.1[0], r.1[1], r.1[2], r.1[3], r.2);
    }
    println!(
        "θ₀ = {:.2}° ± {:.2}°, one test's spread {sd:.2}° ({n} runs, {} degrees of freedom)",
        beta[0],
        se(0),
        n - p
    );
    for (j, &k) in varied.iter().enumerate() {
        let unit = if k == 3 { "per cm" } else { "per unit of ln factor" };
        println!("{}: {:.2}° ± {:.2}° {unit}", names[k], beta[j + 1], se(j + 1));
    }
    for k in (0..4).filter(|k| !varied.contains(k)) {
        println!("{}: not varied by the runs, not calibrated", names[k]);
    }
    file.repose = Some(model);
    let head: String = text.lines().take_while(|l| l.starts_with('#')).map(|l| format!("{l}\n")).collect();
    write_atomic(out, format!("{head}{}", file.to_toml()).as_bytes())?;
    println!("repose model written to {}", out.display());
    Ok(())
}
