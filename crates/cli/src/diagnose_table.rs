//! `canetwin diagnose --table`: a condition table (Sq per angle, as the paper gives it) against the twin, with
//! the surrogate or with DEM seed-filling runs for the final numbers (`spec/diagnosis.md`, "The paper's data").

use crate::output::{write_atomic, write_json};
use crate::progress;
use anyhow::{Context, Result};
use canetwin_diagnose::sim::SimSetup;
use canetwin_diagnose::table::{SimSq, TableDiagnosis, diagnose_table, families};
use canetwin_diagnose::{DiagnoseError, Verdict};
use canetwin_meter::counter::Rates;
use canetwin_meter::extensions::Extensions;
use canetwin_meter::surrogate::SurrogateFile;
use canetwin_plot::{Chart, Series, SeriesKind, write_png, write_svg};
use canetwin_twin::config::Fidelity;
use canetwin_twin::cosim::{ChainMode, NoSink};
use canetwin_twin::setup::Prepared;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

/// Surrogate runs per angle and evaluation.
const SURROGATE_RUNS: u64 = 24;
/// DEM runs per angle and evaluation.
const DEM_RUNS: u64 = 3;

/// The paper's condition: 200 billets, the chain at the uniform speed, the box emptying (no feed).
fn surrogate_sq(s: &SimSetup, surrogate: &SurrogateFile, angle: f64, ext: &Extensions) -> Result<SimSq, DiagnoseError> {
    let (mut sq, mut bars) = (0.0, 0usize);
    for seed in 1..=SURROGATE_RUNS {
        let mut twin = s.twin.clone();
        twin.config.twin.fidelity = Fidelity::Surrogate;
        twin.config.twin.mode = ChainMode::Imposed;
        twin.config.twin.duration_s = s.meter.config.simulation.end_time_s;
        let mut meter = s.meter.clone();
        meter.config.chain.angle_deg = angle;
        meter.config.simulation.seed = 5000 + seed;
        meter.config.extensions = ext.clone();
        let _ = surrogate;
        let p = Prepared::new(twin, meter, None).map_err(|e| DiagnoseError::Simulation(e.to_string()))?;
        let mut c = p.builtin_controller();
        let o = p.run(&mut c, &mut NoSink).map_err(|e| DiagnoseError::Simulation(e.to_string()))?;
        if o.fills.is_empty() {
            return Err(DiagnoseError::Simulation(format!("no bar was counted at {angle}°, seed {}", 5000 + seed)));
        }
        // Sq as the paper and the device define it: bars with 1 or 2 billets over bars counted.
        sq += Rates::from_counts(o.fills.iter().map(|f| f.count)).sq.value;
        bars += o.fills.len();
    }
    // The mean of the runs' Sq, as the paper's Sq is each experiment's rate averaged over its repeats.
    Ok(SimSq { sq: sq / SURROGATE_RUNS as f64, bars_per_run: bars as f64 / SURROGATE_RUNS as f64 })
}

fn dem_sq(s: &SimSetup, angle: f64, ext: &Extensions) -> Result<SimSq, DiagnoseError> {
    let seeds: Vec<u64> = (1..=DEM_RUNS).collect();
    let out: Vec<Result<(f64, usize), String>> = std::thread::scope(|sc| {
        let hs: Vec<_> = seeds
            .iter()
            .map(|&seed| {
                sc.spawn(move || {
                    let mut c = s.meter.config.clone();
                    c.chain.angle_deg = angle;
                    c.simulation.seed = seed;
                    c.extensions = ext.clone();
                    // The counts are complete when the window closes; no need to simulate the empty box.
                    c.counting.stop_at_window_end = true;
                    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().map_err(|e| e.to_string())?;
                    let o = pool
                        .install(|| canetwin_meter::run_seed_filling(&c, &mut canetwin_meter::NoHooks))
                        .map_err(|e| e.to_string())?;
                    if o.events.is_empty() {
                        return Err(format!("no bar was counted at {angle}°, seed {seed}"));
                    }
                    Ok((o.rates.sq.value, o.events.len()))
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap_or_else(|_| Err("a DEM run panicked".into()))).collect()
    });
    let (mut sq, mut bars) = (0.0, 0);
    for r in out {
        let (a, b) = r.map_err(DiagnoseError::Simulation)?;
        sq += a;
        bars += b;
    }
    // The mean of the runs' Sq (each run one experiment, as the paper's repeats).
    Ok(SimSq { sq: sq / DEM_RUNS as f64, bars_per_run: bars as f64 / DEM_RUNS as f64 })
}

fn cached<'a>(
    cache: &'a mut HashMap<(u64, String), SimSq>,
    f: &'a mut dyn FnMut(f64, &Extensions) -> Result<SimSq, DiagnoseError>,
) -> impl FnMut(f64, &Extensions) -> Result<SimSq, DiagnoseError> + 'a {
    move |a, e| {
        let key = (a.to_bits(), e.to_toml());
        if let Some(v) = cache.get(&key) {
            return Ok(*v);
        }
        let v = f(a, e)?;
        cache.insert(key, v);
        Ok(v)
    }
}

/// The rows with an Sq are compared with runs of the model's own condition at their angle (its billets,
/// its chain speed), so a row of another condition would be compared with the wrong runs: refused, with
/// what to change. An empty cell is taken to be the model's condition.
fn same_conditions(rows: &[canetwin_trial::ConditionRow], s: &SimSetup) -> Result<()> {
    let m = &s.meter.config;
    let rpm = m.chain.paper_rpm();
    for r in rows.iter().filter(|r| r.sq.is_some()) {
        let at = format!("the row of source `{}` at {}°", r.source, r.angle_deg);
        if !(90.0..=135.0).contains(&r.angle_deg) {
            anyhow::bail!("{at}: the device's chain runs at 90–135°");
        }
        if let Some(b) = r.billets.filter(|&b| b != m.billets.count) {
            anyhow::bail!(
                "{at}: {b} billets, but the model loads {} ([billets] count of the meter's configuration)",
                m.billets.count
            );
        }
        if let Some(v) = r.rpm.filter(|&v| (v - rpm).abs() > 0.05) {
            anyhow::bail!(
                "{at}: {v} rpm, but the model's chain runs at {rpm:.2} rpm ([chain] speed_mps of the meter's configuration)"
            );
        }
    }
    Ok(())
}

/// Runs the table diagnosis and writes diagnosis.json, report.md, sq_vs_angle.svg/png, extension.toml.
pub fn run(
    table: &Path,
    s: &SimSetup,
    surrogate: &SurrogateFile,
    fidelity: &str,
    quiet: bool,
    out: &Path,
) -> Result<()> {
    // `wang2022` (when no such file exists): the paper's values, compiled in.
    let rows = if table == Path::new("wang2022") && !table.exists() {
        canetwin_trial::reference::wang2022_conditions()
    } else {
        canetwin_trial::read_conditions(table).with_context(|| format!("reading {}", table.display()))?
    };
    let m = &s.meter.config;
    same_conditions(&rows, s)?;
    let fams = families(m.chain.bar_height_m, m.billets.length_m);
    let pb = progress::spinner(quiet, "table diagnosis");
    let mut say = |what: &str| pb.set_message(what.to_string());
    let t0 = std::time::Instant::now();
    let mut cache = HashMap::new();
    let mut sur = |a: f64, e: &Extensions| surrogate_sq(s, surrogate, a, e);
    let mut sim = cached(&mut cache, &mut sur);
    let screen = diagnose_table(&rows, &fams, SURROGATE_RUNS as usize, "surrogate", &mut sim, &mut say)?;
    let d = if fidelity == "dem" {
        // The DEM for the final numbers: its own short grids of the fill families (the surrogate's screening
        // is reported beside it).
        let picked = canetwin_diagnose::table::dem_families(m.billets.length_m);
        let mut dem_cache = HashMap::new();
        let mut dem = |a: f64, e: &Extensions| dem_sq(s, a, e);
        let mut sim = cached(&mut dem_cache, &mut dem);
        diagnose_table(&rows, &picked, DEM_RUNS as usize, "dem", &mut sim, &mut say)?
    } else {
        screen.clone()
    };
    pb.finish_and_clear();
    let json = serde_json::json!({
        "verdict": d.verdict,
        "discrepancies": [d.discrepancy],
        "table": d,
        "screening": (fidelity == "dem").then_some(&screen),
        "extension": (matches!(d.verdict, Verdict::CauseFound | Verdict::Ambiguous)).then_some("extension.toml"),
        "wall_time_s": t0.elapsed().as_secs_f64(),
    });
    if let (true, Some(c)) = (matches!(d.verdict, Verdict::CauseFound | Verdict::Ambiguous), d.candidates.first()) {
        let f = fams.iter().find(|f| f.variant == c.variant).expect("a candidate comes from a family's variant");
        write_atomic(&out.join("extension.toml"), (f.make)(c.parameter.1).to_toml().as_bytes())?;
    }
    write_json(&out.join("diagnosis.json"), &json)?;
    let chart = sq_chart(&d);
    write_svg(&chart, &out.join("sq_vs_angle.svg"))?;
    write_png(&chart, &out.join("sq_vs_angle.png"))?;
    write_atomic(&out.join("report.md"), table_report(&d, &table.display().to_string()).as_bytes())?;
    println!(
        "verdict: {} — baseline RMSE {:.1} points{}",
        serde_json::to_value(d.verdict)?.as_str().unwrap_or("?"),
        100.0 * d.baseline_rmse,
        d.candidates.first().map_or(String::new(), |c| format!(
            ", best {} ({} = {:.3}) leave-one-angle-out RMSE {:.1} points",
            c.mechanism,
            c.parameter.0,
            c.parameter.1,
            100.0 * c.loao_rmse
        ))
    );
    println!("written to {} ({:.0} s)", out.display(), t0.elapsed().as_secs_f64());
    Ok(())
}

fn sq_chart(d: &TableDiagnosis) -> Chart {
    let mut c = Chart::new("Sq against the chain angle", "chain angle (°)", "Sq (%)");
    let pts = |f: &dyn Fn(usize) -> f64| {
        d.rows.iter().enumerate().map(|(i, r)| (r.angle_deg, 100.0 * f(i))).collect::<Vec<_>>()
    };
    c.series.push(Series::new(
        format!("{} (measured)", d.source),
        SeriesKind::LinePoints,
        pts(&|i| d.rows[i].sq_measured),
    ));
    c.series.push(Series::new("baseline twin", SeriesKind::LinePoints, pts(&|i| d.rows[i].sq_baseline)));
    if let Some(b) = d.candidates.first() {
        c.series.push(Series::new(format!("{} fitted", b.mechanism), SeriesKind::LinePoints, pts(&|i| b.sq[i])));
        c.series.push(Series::new(
            format!("{} leave-one-angle-out", b.mechanism),
            SeriesKind::Points,
            pts(&|i| b.sq_left_out[i]),
        ));
    }
    if d.rows.iter().all(|r| r.sq_other.is_some()) {
        let name = d.other_source.clone().unwrap_or_default();
        c.series.push(Series::new(name, SeriesKind::LinePoints, pts(&|i| d.rows[i].sq_other.unwrap_or(f64::NAN))));
    }
    c
}

fn table_report(d: &TableDiagnosis, name: &str) -> String {
    let mut s = String::new();
    let v = serde_json::to_value(d.verdict).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default();
    let _ =
        writeln!(s, "# Diagnosis of the condition table `{name}`\n\n**Verdict: `{v}`** (fidelity: {})\n", d.fidelity);
    let _ = writeln!(
        s,
        "Sq only. Each measured Sq of `{}` is treated as a binomial rate over an assumed number of bars: what the \
         simulation counts at that angle per run times the table's repeats (an assumption: the paper does not give \
         its bar counts). {} runs per angle and evaluation.\n",
        d.source, d.runs
    );
    let _ = writeln!(
        s,
        "| angle | measured Sq | bars assumed | baseline Sq | baseline error | {} error |\n|---|---|---|---|---|---|",
        d.other_source.as_deref().unwrap_or("other")
    );
    for r in &d.rows {
        let _ = writeln!(
            s,
            "| {:.0}° | {:.1} % | {:.0} | {:.1} % | {:+.1} | {} |",
            r.angle_deg,
            100.0 * r.sq_measured,
            r.bars_assumed,
            100.0 * r.sq_baseline,
            100.0 * (r.sq_baseline - r.sq_measured),
            r.sq_other.map_or("–".into(), |o| format!("{:+.1}", 100.0 * (o - r.sq_measured)))
        );
    }
    let _ = writeln!(
        s,
        "\nRMSE: baseline {:.1} points{}. `conditions` test: X² = {:.1}, df {}, p = {:.2e}.\n",
        100.0 * d.baseline_rmse,
        d.other_rmse.map_or(String::new(), |o| format!(
            ", {} {:.1} points",
            d.other_source.as_deref().unwrap_or("other"),
            100.0 * o
        )),
        d.discrepancy.statistic,
        d.discrepancy.df,
        d.discrepancy.p_value
    );
    let _ = writeln!(
        s,
        "## Candidates\n\n| mechanism | variant | parameter | ΔBIC | Sq per angle (%) | leave-one-angle-out Sq (%) | LOAO RMSE |\n|---|---|---|---|---|---|---|"
    );
    for c in &d.candidates {
        let f = |v: &[f64]| v.iter().map(|x| format!("{:.1}", 100.0 * x)).collect::<Vec<_>>().join(" / ");
        let _ = writeln!(
            s,
            "| `{}` | {} | {} = {:.3} | {:.1} | {} | {} | {:.1} |",
            c.mechanism,
            c.variant,
            c.parameter.0,
            c.parameter.1,
            c.score,
            f(&c.sq),
            f(&c.sq_left_out),
            100.0 * c.loao_rmse
        );
    }
    if let Some(b) = d.candidates.first() {
        let _ = writeln!(
            s,
            "\nLeave-one-angle-out RMSE: baseline {:.1} points, `{}` {:.1} points ({:+.1}).\n",
            100.0 * d.baseline_rmse,
            b.mechanism,
            100.0 * b.loao_rmse,
            100.0 * (b.loao_rmse - d.baseline_rmse)
        );
        if let Some(second) = d.candidates.iter().find(|c| c.mechanism != b.mechanism) {
            let _ = writeln!(
                s,
                "Runner-up: `{}` ({}) at ΔBIC {:.1} ({:+.1} from the best). {}\n",
                second.mechanism,
                second.variant,
                second.score,
                second.score - b.score,
                if d.verdict == Verdict::Ambiguous {
                    format!(
                        "Within 2: ambiguous. What would separate them: {}.",
                        canetwin_diagnose::report::separating_data(b.mechanism, second.mechanism)
                    )
                } else {
                    String::new()
                }
            );
        }
    }
    let _ = writeln!(s, "![Sq against the angle](sq_vs_angle.svg)");
    s
}
