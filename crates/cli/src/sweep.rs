//! `canetwin sweep`: the paper's experiment, seed filling at several chain angles with repeats, runs
//! in parallel; per-run and per-angle results, the comparison with the paper's Sq, the Sq/Se-versus-
//! angle plot (the paper's Figure 5) and a condition table.

use crate::fill::{apply_overlay, load_config, run_into, sha256_hex};
use crate::output::{ensure_dir, write_json};
use crate::progress;
use anyhow::{Context, Result, bail};
use canetwin_dem::math::Real;
use canetwin_meter::stats::{mean, sample_sd};
use canetwin_plot::{Chart, Series, SeriesKind};
use canetwin_trial::reference::WANG2022;
use canetwin_trial::{ConditionRow, write_conditions};
use serde_json::{Value, json};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `canetwin sweep`.
#[derive(clap::Args)]
pub struct Args {
    /// Seed-filling configuration (TOML); default: the embedded config/seed_filling.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Chain angles (degrees), comma separated.
    #[arg(long, value_delimiter = ',', default_value = "97,107,117,127")]
    angles: Vec<Real>,
    /// Repeats per angle; repeat k uses seed = first seed + k.
    #[arg(long, default_value_t = 3)]
    repeats: u32,
    /// Seed of the first repeat; default: the config's [simulation] seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Billets per run; overrides [billets] count.
    #[arg(long)]
    billets: Option<u32>,
    /// Simulated time per run (s); overrides [simulation] end_time_s.
    #[arg(long = "end-time")]
    end_time: Option<Real>,
    /// Model extensions (spec/diagnosis.md) as a TOML overlay, laid over the configuration's
    /// [extensions] for every run.
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// Runs at a time; default: the number of cores (each run then gets cores / jobs threads).
    #[arg(long)]
    jobs: Option<usize>,
    /// Output folder: sweep.json, sq_se_vs_angle.svg/.png, conditions.csv, runs/<angle>_s<seed>/.
    #[arg(long, default_value = "runs/sweep")]
    out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

struct RunResult {
    angle: Real,
    seed: u64,
    summary: Value,
}

/// Runs the verb.
pub fn run(a: Args) -> Result<()> {
    if a.angles.is_empty() {
        bail!("--angles needs at least one angle");
    }
    if a.repeats == 0 {
        bail!("--repeats must be at least 1");
    }
    if a.jobs == Some(0) {
        bail!("--jobs must be at least 1");
    }
    let base = load_config(a.config.as_deref(), None, a.billets, a.seed, a.end_time)?;
    let base = apply_overlay(base, a.overlay.as_deref())?;
    for (k, &ang) in a.angles.iter().enumerate() {
        if !(90.0..=135.0).contains(&ang) {
            bail!("--angles: {ang} is outside [90, 135] degrees");
        }
        if a.angles[..k].contains(&ang) {
            bail!("--angles: {ang} is given twice (its runs would share one folder; use --repeats for more)");
        }
    }
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let jobs = a.jobs.unwrap_or(cores).max(1);
    let threads = (cores / jobs).max(1);
    ensure_dir(&a.out)?;
    let first_seed = base.config.simulation.seed;
    if first_seed.checked_add(a.repeats as u64 - 1).is_none() {
        bail!("--seed {first_seed} with --repeats {}: the repeats' seeds would pass 2^64 - 1", a.repeats);
    }
    let mut work: Vec<(Real, u64)> = Vec::new();
    for &ang in &a.angles {
        for k in 0..a.repeats {
            work.push((ang, first_seed + k as u64));
        }
    }
    progress::install_stop_handler();
    let pb = progress::bar(work.len() as u64, a.quiet, "sweep", "runs");
    let t0 = Instant::now();
    let mut results = crate::pool::run_parallel(work.clone(), jobs, &pb, |(ang, seed)| {
        let mut l = base.clone();
        l.config.chain.angle_deg = ang;
        l.config.simulation.seed = seed;
        let dir = a.out.join("runs").join(format!("{ang}deg_s{seed}"));
        let r = run_into(&l, &dir, Some(threads), None, None, true)
            .map_err(|e| e.context(format!("run {ang} deg, seed {seed}")))?;
        if r.interrupted {
            return Ok(None);
        }
        let mut summary = crate::fill::summary_json(&l, &l.config, &r);
        summary["dir"] = json!(dir.display().to_string());
        Ok(Some(RunResult { angle: ang, seed, summary }))
    })?;
    pb.finish_and_clear();
    results.sort_by(|x, y| x.angle.total_cmp(&y.angle).then(x.seed.cmp(&y.seed)));
    let wall = t0.elapsed().as_secs_f64();
    let report = summarise(&a, &base, &results, wall, jobs, threads)?;
    write_json(&a.out.join("sweep.json"), &report)?;
    println!("{}", table(&report));
    println!(
        "{} runs in {:.1} s ({} at a time, {} threads each); results in {}",
        results.len(),
        wall,
        jobs,
        threads,
        a.out.display()
    );
    if progress::interrupted() {
        bail!(
            "interrupted: {} of {} runs finished; their results are in {}",
            results.len(),
            work.len(),
            a.out.display()
        );
    }
    Ok(())
}

fn paper_sq(angle: Real) -> (Option<Real>, Option<Real>) {
    let sf = &WANG2022.seed_filling;
    match sf.angles_deg.iter().position(|&x| (x - angle).abs() < 1e-9) {
        Some(k) => (sf.physical_sq[k], sf.edem_sq[k]),
        None => (None, None),
    }
}

fn summarise(
    a: &Args,
    base: &canetwin_meter::config::Loaded<canetwin_meter::SeedFillingConfig>,
    results: &[RunResult],
    wall: Real,
    jobs: usize,
    threads: usize,
) -> Result<Value> {
    let f = |v: &Value, k: &str| v[k].as_f64().unwrap_or(Real::NAN);
    let mut per_angle = Vec::new();
    let mut rows = Vec::new();
    let (mut err_phys, mut err_edem) = (Vec::new(), Vec::new());
    for &ang in &a.angles {
        let rs: Vec<&RunResult> = results.iter().filter(|r| r.angle == ang).collect();
        if rs.is_empty() {
            continue;
        }
        let col = |k: &str| rs.iter().map(|r| f(&r.summary, k)).collect::<Vec<_>>();
        let (sq, se, sm) = (col("sq"), col("se"), col("sm"));
        let bars: u64 = rs.iter().map(|r| r.summary["bars_counted"].as_u64().unwrap_or(0)).sum();
        let (phys, edem) = paper_sq(ang);
        let m = mean(&sq);
        let ep = phys.map(|p| 100.0 * (m - p));
        let ee = edem.map(|p| 100.0 * (m - p));
        if let Some(e) = ep {
            err_phys.push(e);
        }
        if let Some(e) = ee {
            err_edem.push(e);
        }
        per_angle.push(json!({
            "angle_deg": ang, "runs": rs.len(), "bars_total": bars,
            "sq_mean": m, "sq_sd": sample_sd(&sq), "se_mean": mean(&se), "se_sd": sample_sd(&se),
            "sm_mean": mean(&sm), "sm_sd": sample_sd(&sm),
            "paper_physical_sq": phys, "paper_edem_sq": edem,
            "sq_error_vs_physical_pts": ep, "sq_error_vs_edem_pts": ee,
        }));
        // Empty cells where unknown: no rates where a run counted no bar (their mean is not a number),
        // no bar or billet count of 0.
        let rate = |x: Real| Some(x).filter(|x| x.is_finite());
        rows.push(ConditionRow {
            source: "canetwin_dem".into(),
            angle_deg: ang,
            billets: Some(base.config.billets.count).filter(|&b| b > 0),
            rpm: Some(base.config.chain.paper_rpm()),
            sq: rate(m),
            se: rate(mean(&se)),
            sm: rate(mean(&sm)),
            bars: Some(bars as u32).filter(|&b| b > 0),
            repeats: Some(rs.len() as u32),
        });
    }
    let rmse = |v: &[Real]| {
        if v.is_empty() { None } else { Some((v.iter().map(|x| x * x).sum::<Real>() / v.len() as Real).sqrt()) }
    };
    // Shape: Sq at the best angle against every other, by more than twice the combined standard error
    // of the means; Se the opposite way.
    let best = per_angle
        .iter()
        .max_by(|x, y| f(x, "sq_mean").total_cmp(&f(y, "sq_mean")))
        .map(|b| f(b, "angle_deg"))
        .unwrap_or(Real::NAN);
    let mut comparisons = Vec::new();
    if let Some(b) = per_angle.iter().find(|p| f(p, "angle_deg") == best) {
        for p in per_angle.iter().filter(|p| f(p, "angle_deg") != best) {
            let n_b = b["runs"].as_f64().unwrap_or(1.0);
            let n_p = p["runs"].as_f64().unwrap_or(1.0);
            let cse = |k: &str| ((f(b, k).powi(2) / n_b) + (f(p, k).powi(2) / n_p)).sqrt();
            let dsq = f(b, "sq_mean") - f(p, "sq_mean");
            let dse = f(p, "se_mean") - f(b, "se_mean");
            comparisons.push(json!({
                "best_deg": best, "other_deg": f(p, "angle_deg"),
                "sq_diff": dsq, "sq_combined_se": cse("sq_sd"), "sq_holds": dsq > 2.0 * cse("sq_sd"),
                "se_diff": dse, "se_combined_se": cse("se_sd"), "se_holds": dse > 2.0 * cse("se_sd"),
            }));
        }
    }
    write_conditions(a.out.join("conditions.csv"), &rows).context("cannot write the condition table")?;
    plot(&per_angle, &a.out)?;
    let runs: Vec<Value> = results
        .iter()
        .map(|r| {
            let s = &r.summary;
            json!({
                "angle_deg": r.angle, "seed": r.seed, "bars_counted": s["bars_counted"], "sq": s["sq"], "se": s["se"],
                "sm": s["sm"], "count_histogram": s["count_histogram"], "sq_ci95": s["sq_ci95"],
                "window_closed_s": s["window_closed_s"], "box_remaining_end": s["box_remaining_end"],
                "sim_time_s": s["sim_time_s"], "wall_time_s": s["wall_time_s"], "real_time_factor": s["real_time_factor"],
                "dir": s["dir"],
            })
        })
        .collect();
    Ok(json!({
        "config": base.source.path, "config_sha256": sha256_hex(&base.source.text),
        "angles_deg": a.angles, "repeats": a.repeats, "billets": base.config.billets.count,
        "sim_time_s": base.config.simulation.end_time_s,
        "runs": runs, "per_angle": per_angle,
        "rmse_sq_vs_physical_pts": rmse(&err_phys), "rmse_sq_vs_edem_pts": rmse(&err_edem),
        "paper_edem_rmse_vs_physical_pts": 16.8,
        "shape": { "best_angle_deg": best, "paper_best_angle_deg": WANG2022.seed_filling.optimum_angle_deg, "comparisons": comparisons },
        "note": "Sq errors are ours minus the paper's, in percentage points, at the angles where the paper's text gives Sq (97, 117, 127 deg). No correlation coefficient is given: three points are not comparable to the paper's r = 0.762.",
        "reference": canetwin_trial::reference::WANG2022_CITATION,
        "wall_time_s": wall, "jobs": jobs, "threads_per_job": threads,
        "extensions": base.config.extensions.active(),
    }))
}

fn plot(per_angle: &[Value], out: &std::path::Path) -> Result<()> {
    let f = |v: &Value, k: &str| v[k].as_f64().unwrap_or(Real::NAN);
    let pts = |k: &str| per_angle.iter().map(|p| (f(p, "angle_deg"), 100.0 * f(p, k))).collect::<Vec<_>>();
    let err = |k: &str| per_angle.iter().map(|p| 100.0 * f(p, k)).collect::<Vec<_>>();
    let mut chart =
        Chart::new("Seed filling vs chain angle (cf. Wang et al. 2022, Fig. 5)", "chain angle θ (°)", "rate (%)");
    chart.series.push(
        Series::new("Sq, canetwin (mean ± sd)", SeriesKind::LinePoints, pts("sq_mean"))
            .with_y_err(err("sq_sd"))
            .with_color((31, 119, 180)),
    );
    chart.series.push(
        Series::new("Se, canetwin (mean ± sd)", SeriesKind::LinePoints, pts("se_mean"))
            .with_y_err(err("se_sd"))
            .with_color((214, 39, 40)),
    );
    let sf = &WANG2022.seed_filling;
    let paper = |v: &[Option<Real>; 4]| {
        sf.angles_deg.iter().zip(v).filter_map(|(&a, s)| s.map(|s| (a, 100.0 * s))).collect::<Vec<_>>()
    };
    chart
        .series
        .push(Series::new("Sq, paper physical", SeriesKind::Points, paper(&sf.physical_sq)).with_color((0, 0, 0)));
    chart.series.push(Series::new("Sq, paper EDEM", SeriesKind::Points, paper(&sf.edem_sq)).with_color((44, 160, 44)));
    chart.y_range = Some((0.0, 100.0));
    canetwin_plot::write_svg(&chart, &out.join("sq_se_vs_angle.svg"))?;
    canetwin_plot::write_png(&chart, &out.join("sq_se_vs_angle.png"))?;
    Ok(())
}

fn table(report: &Value) -> String {
    let mut s = String::from("angle   Sq mean ± sd     Se mean ± sd     Sm mean ± sd    paper phys  paper EDEM\n");
    let pct = |v: &Value| v.as_f64().map(|x| format!("{:5.1}", 100.0 * x)).unwrap_or_else(|| "  -  ".into());
    for p in report["per_angle"].as_array().into_iter().flatten() {
        s.push_str(&format!(
            "{:5.0}   {} ± {}    {} ± {}    {} ± {}     {}       {}\n",
            p["angle_deg"].as_f64().unwrap_or(Real::NAN),
            pct(&p["sq_mean"]),
            pct(&p["sq_sd"]),
            pct(&p["se_mean"]),
            pct(&p["se_sd"]),
            pct(&p["sm_mean"]),
            pct(&p["sm_sd"]),
            pct(&p["paper_physical_sq"]),
            pct(&p["paper_edem_sq"])
        ));
    }
    s
}
