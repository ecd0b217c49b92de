//! `canetwin calibrate --extensions`: DEM seed-filling runs with each fill-related model extension of the
//! diagnosis catalogue switched on, and the surrogate's extension effects fitted to them by maximum
//! likelihood with the baseline fill model held fixed (the surrogate issue's calibration, extended).

use crate::fill::run_into;
use crate::output::{ensure_dir, write_atomic};
use crate::progress;
use anyhow::{Context, Result, bail};
use canetwin_meter::config::{Loaded, SeedFillingConfig};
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
            chain_vibration: Some(VibrationEffect { shift: x[0], shift_angle: x[1], log_scale: x[2], bars }),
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
            box_vibration: Some(VibrationEffect { shift: x[0], shift_angle: x[1], log_scale: x[2], bars }),
            ..Default::default()
        },
        3,
    );
    eff.box_vibration = fitted.box_vibration;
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
