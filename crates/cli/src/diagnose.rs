//! `canetwin diagnose`: what the twin gets wrong about measured data, the catalogue cause, the fitted
//! extension (an overlay) and its held-out gain (`spec/diagnosis.md`).

use crate::output::{ensure_dir, write_atomic, write_json};
use anyhow::{Context, Result, bail};
use canetwin_diagnose::sim::SimSetup;
use canetwin_diagnose::{Options, Verdict, diagnose_trial, report};
use canetwin_meter::config::ScenarioConfig;
use canetwin_trial::Trial;
use canetwin_twin::config::TwinConfig;
use std::path::PathBuf;

/// Arguments of `canetwin diagnose`.
#[derive(clap::Args)]
pub struct Args {
    /// A trial folder (`spec/trial-format.md`): trial.toml, fills.csv, and hall.csv / drive.csv if logged.
    #[arg(long, conflicts_with = "table", required_unless_present = "table")]
    trial: Option<PathBuf>,
    /// A condition table (CSV: source,angle_deg,billets,rpm,sq,se,sm,bars,repeats); `wang2022`: the paper's
    /// physical and EDEM Sq, compiled in. The first source's rows are diagnosed, a second is shown beside.
    #[arg(long)]
    table: Option<PathBuf>,
    /// Twin configuration (drive, Hall sensor, controller, surrogate; its meter_config names the seed
    /// meter); default: the embedded config/twin.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Fill side of the simulations: `surrogate` (default; the DEM-calibrated fill model) or `dem` (condition
    /// tables only: DEM seed-filling runs per angle and candidate).
    #[arg(long, value_parser = ["surrogate", "dem"], default_value = "surrogate")]
    fidelity: String,
    /// Baseline runs of the drive and sensor references.
    #[arg(long, default_value_t = Options::default().runs)]
    runs: usize,
    /// Runs of the extended twin for each close candidate's check against the drive and sensor data.
    #[arg(long, default_value_t = Options::default().check_runs)]
    check_runs: usize,
    /// First seed of the baseline runs (the candidates' follow them).
    #[arg(long, default_value_t = Options::default().seed)]
    seed: u64,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
    /// Output folder: diagnosis.json, report.md, extension.toml, plots.
    #[arg(long, default_value = "runs/diagnose")]
    out: PathBuf,
}

fn setup(config: Option<&std::path::Path>) -> Result<SimSetup> {
    let twin = match config {
        Some(p) => TwinConfig::load(p)?,
        None => TwinConfig::embedded(),
    };
    let meter = twin.config.meter(&twin.source)?;
    Ok(SimSetup { twin, meter })
}

/// Runs `canetwin diagnose`.
pub fn run(a: Args) -> Result<()> {
    if a.runs == 0 {
        bail!("--runs must be at least 1");
    }
    if a.check_runs == 0 {
        bail!("--check-runs must be at least 1");
    }
    let s = setup(a.config.as_deref())?;
    let (surrogate, _) = s.twin.config.surrogate(&s.twin.source)?;
    ensure_dir(&a.out)?;
    if let Some(table) = &a.table {
        return crate::diagnose_table::run(table, &s, &surrogate, &a.fidelity, a.quiet, &a.out);
    }
    let dir = a.trial.as_ref().expect("clap requires --trial or --table");
    if a.fidelity == "dem" {
        bail!("--fidelity dem diagnoses condition tables (--table); a trial folder is diagnosed with the surrogate");
    }
    let trial = Trial::read(dir).with_context(|| format!("reading the trial folder {}", dir.display()))?;
    if !a.quiet {
        eprintln!("diagnosing {} ({} bars) ...", dir.display(), trial.fills.len());
    }
    let t0 = std::time::Instant::now();
    let d = diagnose_trial(&trial, &s, &surrogate, &Options { runs: a.runs, check_runs: a.check_runs, seed: a.seed })?;
    let named = matches!(d.verdict, Verdict::CauseFound | Verdict::Ambiguous);
    let ext_file = named.then_some("extension.toml");
    if let (true, Some(c)) = (named, &d.cause) {
        write_atomic(&a.out.join("extension.toml"), c.ext.to_toml().as_bytes())?;
    }
    let plots = report::write_plots(&d, &a.out)?;
    let mut json = report::to_json(&d, ext_file);
    json["wall_time_s"] = t0.elapsed().as_secs_f64().into();
    json["trial"] = dir.display().to_string().into();
    write_json(&a.out.join("diagnosis.json"), &json)?;
    write_atomic(&a.out.join("report.md"), report::to_markdown(&d, &dir.display().to_string(), &plots).as_bytes())?;
    println!(
        "verdict: {}{}",
        json["verdict"].as_str().unwrap_or("?"),
        d.cause.as_ref().filter(|_| named).map_or(String::new(), |c| format!(" ({}: {:?})", c.mechanism, c.parameters))
    );
    if !d.unexplained.is_empty() {
        println!("unexplained along: {}", d.unexplained.join(", "));
    }
    if let Some(t) = d.observed.stopped_at_s {
        println!("the chain stopped for good at t = {t:.1} s (a stall); only the data before it were diagnosed");
    }
    println!("written to {} ({:.1} s)", a.out.display(), t0.elapsed().as_secs_f64());
    Ok(())
}
