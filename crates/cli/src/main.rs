//! `canetwin`: the command-line face of the sugarcane billet seed-meter digital twin.

mod analyze;
mod bench;
mod calibrate;
mod calibrate_ext;
mod diagnose;
mod diagnose_table;
mod fill;
mod impact;
mod monitor;
mod output;
mod pool;
mod progress;
mod repose;
mod sweep;
mod twin;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// canetwin — digital twin of a sugarcane single-bud billet rake-bar chain seed meter.
///
/// All quantities are SI units (m, s, kg, N, Pa, rad) unless a flag's name says otherwise.
#[derive(Parser)]
#[command(name = "canetwin", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    verb: Verb,
}

#[derive(Subcommand)]
enum Verb {
    /// Single-contact verification run (Chung & Ooi 2011 tests): writes summary.json and history.csv.
    Impact(impact::Args),
    /// DEM throughput on the standard cases (spec/performance.md): sphere-steps per second.
    Bench(bench::Args),
    /// One seed-filling run (DEM): summary.json, a simulated trial folder (trial.toml, fills.csv),
    /// fill.svg, optional VTK snapshots and recorded states.
    Fill(fill::Args),
    /// The paper's seed-filling experiment: chain angles × repeats, in parallel; sweep.json, the
    /// Sq/Se-versus-angle plot with the paper's values, a condition table.
    Sweep(sweep::Args),
    /// The hollow-cylinder angle-of-repose test: both measuring methods, the pile profile plot.
    Repose(repose::Args),
    /// The paper's section 3.3 analyses of a recorded fill run: velocity fields, trajectories, one
    /// billet's velocity and force.
    Analyze(analyze::Args),
    /// The twin: the DEM seed meter, the hydraulic chain drive, the Hall sensor and the speed controller
    /// on one clock, at a setpoint or replaying a speed profile; a simulated trial folder (fills, hall,
    /// drive, row, profile), summary.json, drive.svg.
    Twin(Box<twin::Args>),
    /// Calibrates the surrogate fill model: a designed set of DEM seed-filling runs (angles × speeds ×
    /// seeds, in parallel), the ordered-logit count model and the bars' load fitted to them; with
    /// --validate, the held-out comparison per condition.
    Calibrate(calibrate::Args),
    /// Diagnoses measured data (a trial folder or a condition table): the discrepancies against the
    /// baseline twin, the catalogue cause with its fitted parameters, the extension as an overlay and its
    /// held-out gain.
    Diagnose(diagnose::Args),
    /// The real-time monitor process: a twin's fill and drive streams over iceoryx2, the alarm rules,
    /// alarms and summaries on stdout (`--json`: one JSON object per line) and on the alarm service.
    Monitor(monitor::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match cli.verb {
        Verb::Impact(a) => impact::run(a),
        Verb::Bench(a) => bench::run(a),
        Verb::Fill(a) => fill::run(a),
        Verb::Sweep(a) => sweep::run(a),
        Verb::Repose(a) => repose::run(a),
        Verb::Analyze(a) => analyze::run(a),
        Verb::Twin(a) => twin::run(*a),
        Verb::Calibrate(a) => calibrate::run(a),
        Verb::Monitor(a) => monitor::run(a),
        Verb::Diagnose(a) => diagnose::run(a),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
