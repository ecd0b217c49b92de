//! `canetwin calibrate`: a designed set of DEM seed-filling runs (chain angles × chain speeds × seeds, in
//! parallel), the surrogate fill model fitted to their fill events, and its held-out validation.

use crate::fill::{load_config, run_into, sha256_hex};
use crate::output::{ensure_dir, write_atomic, write_json};
use crate::progress;
use anyhow::{Context, Result, bail};
use canetwin_meter::config::SeedFillingConfig;
use canetwin_meter::stats::chi_square_sf;
use canetwin_meter::surrogate::{
    BarForceModel, CALIBRATED_FEATURES, CATEGORIES, DesignPoint, FORMAT, FillInputs, FillModel, FitReport,
    LoadFluctuation, SurrogateFile,
};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Arguments of `canetwin calibrate`.
#[derive(clap::Args)]
pub struct Args {
    /// Seed-filling configuration of the DEM runs; default: the embedded config/seed_filling.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The calibrated surrogate file to write (TOML).
    #[arg(long, default_value = "runs/calibrate/surrogate.toml")]
    out: PathBuf,
    /// Chain angles of the design (degrees).
    #[arg(long, value_delimiter = ',', default_value = "97,107,117,127")]
    angles: Vec<f64>,
    /// Chain speeds of the design (drive-wheel rpm; chain speed = rpm/60 · teeth · pitch).
    #[arg(long, value_delimiter = ',', default_value = "60,90,120")]
    rpm: Vec<f64>,
    /// Seeds per design point (seed k = first seed + k).
    #[arg(long, default_value_t = 2)]
    repeats: u32,
    /// First seed (default 1000: apart from the seeds other runs use).
    #[arg(long, default_value_t = 1000)]
    seed: u64,
    /// Runs at a time (each gets cores / jobs threads); default: the number of cores.
    #[arg(long)]
    jobs: Option<usize>,
    /// Billets per run; overrides [billets] count (smaller designs for tests).
    #[arg(long)]
    billets: Option<u32>,
    /// Simulated time per run (s); overrides [simulation] end_time_s (runs stop when the box is empty).
    #[arg(long = "end-time")]
    end_time: Option<f64>,
    /// Folder for the runs' trial folders.
    #[arg(long = "runs-dir", default_value = "runs/calibrate/runs")]
    runs_dir: PathBuf,
    /// Only validate an existing surrogate file (`--out`) against `--validate` folders; no DEM runs.
    #[arg(long = "validate-only")]
    validate_only: bool,
    /// Held-out DEM runs to validate against: trial folders, or folders whose `runs/` (or any
    /// subfolder) holds trial folders; grouped by chain angle and speed.
    #[arg(long)]
    validate: Vec<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Calibrate the effects of the fill-related model extensions (`[extensions.*]`) into the surrogate file
    /// `--out`, which must already hold the base model: DEM runs with each extension on at
    /// `--extension-angles`, 90 rpm, `--extension-seeds` seeds from `--seed`, the base model held fixed.
    #[arg(long)]
    extensions: bool,
    /// Chain angles of the extension runs (degrees).
    #[arg(long = "extension-angles", value_delimiter = ',', default_value = "107,127")]
    extension_angles: Vec<f64>,
    /// Seeds per extension and angle.
    #[arg(long = "extension-seeds", default_value_t = 2)]
    extension_seeds: u32,
}

/// A run's bars with their inputs, and its load samples (billets in the box, mean bar force (N)).
type RunData = (Vec<(FillInputs, u32)>, Vec<(f64, f64)>);

/// The bars' load samples of a calibration run (billets in the box, mean force (N) over 0.1 s, while the
/// chain runs), written beside its trial folder so that the run can be reused.
const BAR_FORCE_CSV: &str = "bar_force.csv";

/// A finished calibration run in `dir` for this design point (its trial reads back, same angle, chain
/// speed and seed): its bars and load samples, so that an interrupted or extended calibration does not
/// run it again. `None` when it has to be run.
fn reuse(dir: &Path, angle: f64, rpm: f64, seed: u64, cfg: &SeedFillingConfig) -> Result<Option<RunData>> {
    let Ok(t) = canetwin_trial::Trial::read(dir) else { return Ok(None) };
    let same_seed = t.meta.provenance.as_ref().and_then(|p| p.seed) == Some(seed);
    let same_speed = t.fills.iter().all(|f| f.chain_speed_mps.is_some_and(|v| (rpm_of(cfg, v) - rpm).abs() < 1e-6));
    if t.meta.device.chain_angle_deg != angle || !same_seed || !same_speed || t.fills.is_empty() {
        return Ok(None);
    }
    let data = run_data(angle, rpm, t.fills.iter().map(|f| (f.count, f.box_remaining.unwrap_or(0))));
    let mut force = Vec::new();
    if let Ok(text) = std::fs::read_to_string(dir.join(BAR_FORCE_CSV)) {
        for (k, line) in text.lines().enumerate().skip(1) {
            let mut it = line.split(',').map(str::parse::<f64>);
            match (it.next(), it.next()) {
                (Some(Ok(n)), Some(Ok(f))) => force.push((n, f)),
                _ => bail!("{}:{}: not `box_remaining,bar_force_n`", dir.join(BAR_FORCE_CSV).display(), k + 1),
            }
        }
    }
    Ok(Some((data, force)))
}

/// One bar of a run, with what the model conditions on.
fn run_data(angle: f64, rpm: f64, rows: impl Iterator<Item = (u32, u32)>) -> Vec<(FillInputs, u32)> {
    let mut prev = None;
    rows.map(|(count, box_remaining)| {
        let x = FillInputs { angle_deg: angle, rpm, box_remaining: box_remaining as f64, prev_count: prev };
        prev = Some(count);
        (x, count)
    })
    .collect()
}

/// The configuration of one design run: `base` at chain angle `angle` (degrees), drive-wheel speed `rpm`
/// and `seed`, stopping when the counting window closes.
pub fn design_run(
    base: &canetwin_meter::config::Loaded<SeedFillingConfig>,
    angle: f64,
    rpm: f64,
    seed: u64,
) -> canetwin_meter::config::Loaded<SeedFillingConfig> {
    let mut l = base.clone();
    let c = &mut l.config;
    c.chain.angle_deg = angle;
    c.chain.speed_mps = rpm / 60.0 * c.chain.sprocket_teeth as f64 * c.chain.pitch_m;
    c.simulation.seed = seed;
    c.counting.stop_at_window_end = true;
    l
}

/// Drive-wheel rpm of a chain speed (m/s).
fn rpm_of(cfg: &SeedFillingConfig, speed_mps: f64) -> f64 {
    speed_mps * 60.0 / (cfg.chain.sprocket_teeth as f64 * cfg.chain.pitch_m)
}

/// Runs the verb.
pub fn run(a: Args) -> Result<()> {
    let base = load_config(a.config.as_deref(), None, a.billets, Some(a.seed), a.end_time)?;
    if a.extensions {
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        return crate::calibrate_ext::calibrate_extensions(
            &base,
            &a.out,
            &a.runs_dir.join("extensions"),
            &a.extension_angles,
            a.extension_seeds,
            a.seed,
            a.jobs.unwrap_or(cores).max(1),
            a.quiet,
        );
    }
    if !a.validate_only {
        calibrate(&a, &base)?;
    }
    if !a.validate.is_empty() {
        let text = std::fs::read_to_string(&a.out).with_context(|| format!("cannot read {}", a.out.display()))?;
        let file = SurrogateFile::parse(&a.out.display().to_string(), &text).map_err(anyhow::Error::msg)?;
        let report = validate(&file, &base.config, &a.validate)?;
        let path = a.out.with_extension("validation.json");
        write_json(&path, &report)?;
        println!("{}", validation_table(&report));
        println!("validation written to {}", path.display());
    }
    Ok(())
}

fn calibrate(a: &Args, base: &canetwin_meter::config::Loaded<SeedFillingConfig>) -> Result<()> {
    if a.angles.is_empty() || a.rpm.is_empty() || a.repeats == 0 {
        bail!("the design needs at least one angle, one speed and one repeat");
    }
    for &ang in &a.angles {
        if !(90.0..=135.0).contains(&ang) {
            bail!("--angles: {ang} is outside [90, 135] degrees");
        }
    }
    for &r in &a.rpm {
        if !(r.is_finite() && r > 0.0 && r <= 300.0) {
            bail!("--rpm: {r} is outside (0, 300]");
        }
    }
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let jobs = a.jobs.unwrap_or(cores).max(1);
    let threads = (cores / jobs).max(1);
    let mut work = Vec::new();
    for &angle in &a.angles {
        for &rpm in &a.rpm {
            for k in 0..a.repeats {
                work.push((angle, rpm, a.seed + k as u64));
            }
        }
    }
    ensure_dir(&a.runs_dir)?;
    progress::install_stop_handler();
    let pb = progress::bar(work.len() as u64, a.quiet, "calibrate", "runs");
    let t0 = std::time::Instant::now();
    let results = crate::pool::run_parallel(work.clone(), jobs, &pb, |(angle, rpm, seed)| {
        let l = design_run(base, angle, rpm, seed);
        let dir = a.runs_dir.join(format!("{angle}deg_{rpm}rpm_s{seed}"));
        if let Some(reused) = reuse(&dir, angle, rpm, seed, &l.config)? {
            return Ok(Some(((angle, rpm, seed), reused.0, reused.1)));
        }
        let r = run_into(&l, &dir, Some(threads), None, None, true)
            .map_err(|e| e.context(format!("run {angle} deg, {rpm} rpm, seed {seed}")))?;
        if r.interrupted {
            return Ok(None);
        }
        let start = l.config.chain.start_s + 1.0;
        let force: Vec<(f64, f64)> = r
            .outcome
            .bar_force_series
            .iter()
            .filter(|(t, n, _)| *t > start && *n > 0)
            .map(|&(_, n, f)| (n as f64, f))
            .collect();
        let mut csv = String::from("box_remaining,bar_force_n\n");
        for (n, f) in &force {
            csv.push_str(&format!("{n},{f}\n"));
        }
        write_atomic(&dir.join(BAR_FORCE_CSV), csv.as_bytes())?;
        let data = run_data(angle, rpm, r.outcome.events.iter().map(|e| (e.count, e.box_remaining)));
        Ok(Some(((angle, rpm, seed), data, force)))
    })?;
    pb.finish_and_clear();
    if progress::interrupted() {
        bail!("interrupted: {} of {} calibration runs finished; nothing written", results.len(), work.len());
    }
    let mut results = results;
    results.sort_by(|x, y| x.0.0.total_cmp(&y.0.0).then(x.0.1.total_cmp(&y.0.1)).then(x.0.2.cmp(&y.0.2)));
    let data: Vec<(FillInputs, u32)> = results.iter().flat_map(|r| r.1.iter().copied()).collect();
    let force: Vec<(f64, f64)> = results.iter().flat_map(|r| r.2.iter().copied()).collect();
    if force.is_empty() {
        bail!("no run has the bars' load (bar_force.csv): run at least one design point afresh");
    }
    let (model, iterations) = FillModel::fit(&CALIBRATED_FEATURES, &data).map_err(anyhow::Error::msg)?;
    let without: Vec<&str> = CALIBRATED_FEATURES.iter().copied().filter(|f| !f.starts_with("prev")).collect();
    let (m0, _) = FillModel::fit(&without, &data).map_err(anyhow::Error::msg)?;
    let tail: Vec<f64> = data.iter().filter(|d| d.1 >= 4).map(|d| (d.1 - 4) as f64).collect();
    let tail_mean = if tail.is_empty() { 0.0 } else { tail.iter().sum::<f64>() / tail.len() as f64 };
    // The load's mean by box level, and its fluctuation about that mean from each run's own series.
    let mut bar_force = BarForceModel::fit(&force);
    let residuals: Vec<Vec<f64>> =
        results.iter().map(|r| r.2.iter().map(|&(n, f)| f - bar_force.force_n(n)).collect()).collect();
    bar_force.fluctuation = LoadFluctuation::fit(&residuals, canetwin_meter::filling::SERIES_EVERY_S);
    let mut design: Vec<DesignPoint> = Vec::new();
    for r in &results {
        let (angle, rpm, seed) = r.0;
        match design.iter_mut().find(|d| d.angle_deg == angle && d.rpm == rpm) {
            Some(d) => {
                d.seeds.push(seed);
                d.bars += r.1.len();
            }
            None => design.push(DesignPoint { angle_deg: angle, rpm, seeds: vec![seed], bars: r.1.len() }),
        }
    }
    let file = SurrogateFile {
        format: FORMAT.into(),
        config_sha256: sha256_hex(&base.source.text),
        version: env!("CARGO_PKG_VERSION").into(),
        billets: base.config.billets.count,
        tail_mean,
        fit: FitReport {
            bars: data.len(),
            log_likelihood: model.log_likelihood(&data),
            log_likelihood_without_prev: m0.log_likelihood(&data),
            iterations,
        },
        model,
        bar_force,
        design,
        extensions: Default::default(),
    };
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        ensure_dir(dir)?;
    }
    let header = format!(
        "# canetwin surrogate fill model, calibrated by `canetwin calibrate` from {} DEM runs ({} bars) of {}\n\
         # in {:.0} s. Regenerate it when the seed-filling configuration changes (its SHA-256 is below).\n",
        results.len(),
        data.len(),
        base.source.path,
        t0.elapsed().as_secs_f64()
    );
    write_atomic(&a.out, format!("{header}{}", file.to_toml()).as_bytes())?;
    let lr = 2.0 * (file.fit.log_likelihood - file.fit.log_likelihood_without_prev);
    let df = CALIBRATED_FEATURES.iter().filter(|f| f.starts_with("prev")).count() as u32;
    println!(
        "calibrated from {} runs, {} bars in {:.0} s: log-likelihood {:.1}; the previous bar's count adds {:.1} \
         (likelihood-ratio χ² = {lr:.1}, {df} df, p = {:.2e}); the bars' load fluctuates by {:.2} N over {:.1} s \
         plus {:.4} N²·s white; written to {}",
        results.len(),
        data.len(),
        t0.elapsed().as_secs_f64(),
        file.fit.log_likelihood,
        file.fit.log_likelihood - file.fit.log_likelihood_without_prev,
        chi_square_sf(lr.max(0.0), df),
        file.bar_force.fluctuation.sd_n,
        file.bar_force.fluctuation.tau_s,
        file.bar_force.fluctuation.white_n2_s,
        a.out.display()
    );
    Ok(())
}

/// Trial folders under `dirs` (a trial folder itself, or any folder below).
fn trial_dirs(dirs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    fn walk(p: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
        if p.join("trial.toml").is_file() {
            out.push(p.to_path_buf());
            return Ok(());
        }
        let mut entries: Vec<PathBuf> = std::fs::read_dir(p)
            .with_context(|| format!("cannot read {}", p.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_dir())
            .collect();
        entries.sort();
        for e in entries {
            walk(&e, out)?;
        }
        Ok(())
    }
    let mut out = Vec::new();
    for d in dirs {
        walk(d, &mut out)?;
    }
    if out.is_empty() {
        bail!(
            "no trial folders (with trial.toml) under {}",
            dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", ")
        );
    }
    Ok(out)
}

/// Held-out validation: per condition (angle, rpm), the DEM's pooled Sq, Se, Sm and count histogram
/// against the surrogate's, each bar predicted from its own inputs (box level, previous count).
pub fn validate(file: &SurrogateFile, cfg: &SeedFillingConfig, dirs: &[PathBuf]) -> Result<Value> {
    // (angle, rpm), the bars, the runs.
    type Group = ((f64, f64), Vec<(FillInputs, u32)>, usize);
    let mut groups: Vec<Group> = Vec::new();
    for dir in trial_dirs(dirs)? {
        let t = canetwin_trial::Trial::read(&dir)?;
        let speeds: Vec<f64> = t.fills.iter().filter_map(|f| f.chain_speed_mps).collect();
        if speeds.is_empty() || t.fills.iter().any(|f| f.box_remaining.is_none()) {
            bail!("{}: validation needs fills.csv with chain_speed_mps and box_remaining", dir.display());
        }
        let rpm = (rpm_of(cfg, speeds.iter().sum::<f64>() / speeds.len() as f64) * 10.0).round() / 10.0;
        let angle = t.meta.device.chain_angle_deg;
        let data = run_data(angle, rpm, t.fills.iter().map(|f| (f.count, f.box_remaining.unwrap_or(0))));
        match groups.iter_mut().find(|g| g.0 == (angle, rpm)) {
            Some(g) => {
                g.1.extend(data);
                g.2 += 1;
            }
            None => groups.push(((angle, rpm), data, 1)),
        }
    }
    groups.sort_by(|a, b| a.0.0.total_cmp(&b.0.0).then(a.0.1.total_cmp(&b.0.1)));
    let mut rows = Vec::new();
    for ((angle, rpm), data, runs) in &groups {
        let n = data.len() as f64;
        let mut obs = [0.0f64; CATEGORIES];
        let mut exp = [0.0f64; CATEGORIES];
        for (x, c) in data {
            obs[(*c).min(4) as usize] += 1.0;
            let p = file.model.probabilities(x);
            for k in 0..CATEGORIES {
                exp[k] += p[k];
            }
        }
        let rate = |h: &[f64; CATEGORIES], ks: &[usize]| ks.iter().map(|&k| h[k]).sum::<f64>() / n;
        let (sq_d, se_d, sm_d) = (rate(&obs, &[1, 2]), rate(&obs, &[0]), rate(&obs, &[3, 4]));
        let (sq_s, se_s, sm_s) = (rate(&exp, &[1, 2]), rate(&exp, &[0]), rate(&exp, &[3, 4]));
        let tol = |p: f64| (0.03f64).max(2.0 * (p * (1.0 - p) / n).sqrt());
        let ok = |d: f64, s: f64| (d - s).abs() <= tol(s);
        // χ² over the categories, neighbours merged until every expected count is at least 5.
        let (mut chi2, mut bins, mut acc_o, mut acc_e) = (0.0, 0u32, 0.0, 0.0);
        for k in 0..CATEGORIES {
            acc_o += obs[k];
            acc_e += exp[k];
            let rest: f64 = exp[k + 1..].iter().sum();
            if acc_e >= 5.0 && (rest >= 5.0 || k == CATEGORIES - 1) {
                chi2 += (acc_o - acc_e) * (acc_o - acc_e) / acc_e;
                bins += 1;
                acc_o = 0.0;
                acc_e = 0.0;
            }
        }
        if acc_e > 0.0 {
            chi2 += (acc_o - acc_e) * (acc_o - acc_e) / acc_e;
            bins += 1;
        }
        let df = bins.saturating_sub(1).max(1);
        let p_value = chi_square_sf(chi2, df);
        rows.push(json!({
            "angle_deg": angle, "rpm": rpm, "runs": runs, "bars": data.len(),
            "dem": {"sq": sq_d, "se": se_d, "sm": sm_d, "histogram": obs},
            "surrogate": {"sq": sq_s, "se": se_s, "sm": sm_s, "histogram": exp},
            "tolerance": {"sq": tol(sq_s), "se": tol(se_s), "sm": tol(sm_s)},
            "rates_agree": ok(sq_d, sq_s) && ok(se_d, se_s) && ok(sm_d, sm_s),
            "chi_square": chi2, "chi_square_df": df, "chi_square_p": p_value,
            "histogram_passes": p_value >= 0.05,
            "pooled_enough": data.len() >= 1000,
        }));
    }
    Ok(json!({
        "surrogate_config_sha256": file.config_sha256,
        "criteria": "rates within max(3 points, 2 standard errors); histogram chi-square p >= 0.05 (bins merged to expected >= 5); at least 1000 bars per condition",
        "conditions": rows,
    }))
}

fn validation_table(v: &Value) -> String {
    let mut s =
        String::from("angle  rpm   bars   Sq DEM/sur     Se DEM/sur     Sm DEM/sur     chi2 (df) p      verdict\n");
    for r in v["conditions"].as_array().into_iter().flatten() {
        let f = |k: &str, m: &str| r[k][m].as_f64().unwrap_or(f64::NAN) * 100.0;
        s.push_str(&format!(
            "{:5.1} {:5.1} {:6}   {:5.1}/{:5.1}    {:5.1}/{:5.1}    {:5.1}/{:5.1}    {:6.2} ({}) {:.3}  {}\n",
            r["angle_deg"].as_f64().unwrap_or(0.0),
            r["rpm"].as_f64().unwrap_or(0.0),
            r["bars"],
            f("dem", "sq"),
            f("surrogate", "sq"),
            f("dem", "se"),
            f("surrogate", "se"),
            f("dem", "sm"),
            f("surrogate", "sm"),
            r["chi_square"].as_f64().unwrap_or(0.0),
            r["chi_square_df"],
            r["chi_square_p"].as_f64().unwrap_or(0.0),
            match (r["rates_agree"].as_bool(), r["histogram_passes"].as_bool(), r["pooled_enough"].as_bool()) {
                (Some(true), Some(true), Some(true)) => "pass",
                (Some(true), Some(true), _) => "pass (under 1000 bars)",
                _ => "FAIL",
            }
        ));
    }
    s
}
