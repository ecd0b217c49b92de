//! The hidden-effect sweep (`spec/diagnosis.md`): for every catalogue mechanism and the null, 10 seeds, each a
//! truth twin with the mechanism drawn from the spec's effect-size ranges; `diagnose` gets only the trial.
//! Prints per mechanism how often the cause was named with its parameters within ±25 % and a positive
//! held-out gain (hits), and for the null how often anything was claimed (false alarms).
//!
//! `cargo run --release -p canetwin-diagnose-sweep -- [-v] [--duration S] [--write DIR] [SEEDS] [MECHANISM ...]`
//!
//! `--duration S` runs every truth trial for S seconds of simulated time instead of the test's own length
//! ([`TruthRun::for_mechanism`]).

use canetwin_diagnose::hidden::{TruthRun, draw_case, recovered, truth_trial};
use canetwin_diagnose::sim::SimSetup;
use canetwin_diagnose::{Options, Verdict, diagnose_trial};
use canetwin_meter::extensions::MECHANISMS;
use clap::Parser;

/// The sweep's command line.
#[derive(Parser, Debug)]
#[command(name = "diagnose-sweep", about = "The hidden-effect sweep of spec/diagnosis.md: hit and false-alarm rates")]
struct Args {
    /// Every dimension's p-value, the residual ones and the best candidates per case (on stderr).
    #[arg(short = 'v')]
    verbose: bool,
    /// Run every truth trial for this many seconds of simulated time instead of the test's own length.
    #[arg(long, value_parser = positive_seconds)]
    duration: Option<f64>,
    /// Also write each truth trial to DIR/MECHANISM-sSEED (for a look with `canetwin diagnose`).
    #[arg(long, value_name = "DIR")]
    write: Option<std::path::PathBuf>,
    /// Seeds per mechanism (1..=SEEDS).
    #[arg(default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    seeds: u64,
    /// The mechanisms to sweep (catalogue names or `none`); default: all of them and the null.
    #[arg(value_parser = mechanism)]
    mechanisms: Vec<String>,
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(d) if d > 0.0 && d.is_finite() => Ok(d),
        _ => Err(format!("`{s}` is not a positive number of seconds")),
    }
}

fn mechanism(s: &str) -> Result<String, String> {
    if s == "none" || MECHANISMS.contains(&s) {
        Ok(s.to_string())
    } else {
        Err(format!("`{s}` is not a catalogue mechanism ({}) or `none`", MECHANISMS.join(", ")))
    }
}

fn main() {
    let Args { verbose, duration, write, seeds, mechanisms: chosen } = Args::parse();
    let mut mechs: Vec<&str> = MECHANISMS.to_vec();
    mechs.push("none");
    if !chosen.is_empty() {
        mechs.retain(|m| chosen.iter().any(|c| c == m));
    }
    let setup = match SimSetup::embedded() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let (surrogate, _) = match setup.twin.config.surrogate(&setup.twin.source) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let length = setup.meter.config.billets.length_m;
    println!(
        "| mechanism | seeds | hits (cause_found, params ±25 %, gain > 0) | named, any params | ambiguous, truth named with params ±25 % | ambiguous, truth not named | unexplained | no discrepancy | other cause |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let row = |m: &str| -> String {
        let (mut hit, mut named, mut amb_ok, mut amb, mut unex, mut none, mut other) = (0, 0, 0, 0, 0, 0, 0);
        for seed in 1..=seeds {
            let truth = draw_case(m, seed).expect("a catalogue name");
            let mut run = TruthRun { seed: 100 * seed + 7, ..TruthRun::for_mechanism(m) };
            if let Some(d) = duration {
                run.duration_s = d;
            }
            let trial = truth_trial(&setup, &truth, &run);
            if let (Some(dir), Ok(t)) = (&write, &trial)
                && let Err(e) = t.write(dir.join(format!("{m}-s{seed}")))
            {
                eprintln!("{m} seed {seed}: writing the trial: {e}");
            }
            let d = match trial.and_then(|t| diagnose_trial(&t, &setup, &surrogate, &Options::default())) {
                Ok(d) => d,
                Err(e) => {
                    eprintln!("{m} seed {seed}: {e}");
                    continue;
                }
            };
            let cause = d.cause.as_ref().map(|c| c.mechanism).unwrap_or("-");
            let significant: Vec<&str> =
                d.discrepancies.iter().filter(|x| x.significant).map(|x| x.dimension).collect();
            if verbose {
                let line = |v: &[canetwin_diagnose::Discrepancy]| {
                    v.iter()
                        .map(|x| match x.line_hz {
                            Some(f) => format!("{}={:.2e}@{f:.3}Hz", x.dimension, x.p_value),
                            None => format!("{}={:.2e}", x.dimension, x.p_value),
                        })
                        .collect::<Vec<_>>()
                        .join(" ")
                };
                eprintln!("{m} seed {seed}: p {}", line(&d.discrepancies));
                if !d.residual.is_empty() {
                    eprintln!("{m} seed {seed}: residual p {}", line(&d.residual));
                }
                let scores: Vec<String> = d
                    .candidates
                    .iter()
                    .take(4)
                    .map(|c| format!("{}/{} {:.1}", c.mechanism, c.variant, c.score))
                    .collect();
                eprintln!("{m} seed {seed}: candidates {}", scores.join(", "));
            }
            eprintln!(
                "{m} seed {seed}: {:?} {cause} {:?} significant {significant:?} unexplained {:?} (truth {})",
                d.verdict,
                d.cause.as_ref().map(|c| &c.parameters),
                d.unexplained,
                truth.to_toml().replace('\n', " ")
            );
            match d.verdict {
                Verdict::CauseFound => {
                    let c = d.cause.as_ref().expect("cause_found has a cause");
                    if m != "none" && c.mechanism == m {
                        named += 1;
                        let gain = d.gain.as_ref().is_some_and(|g| g.extended > g.baseline);
                        if gain && recovered(&truth, c, 0.25, length) {
                            hit += 1;
                        }
                    } else {
                        other += 1;
                    }
                }
                Verdict::Ambiguous => {
                    let gain = d.gain.as_ref().is_some_and(|g| g.extended > g.baseline);
                    let among = d.cause.iter().chain(d.alternatives.iter()).find(|c| c.mechanism == m);
                    if gain && among.is_some_and(|c| recovered(&truth, c, 0.25, length)) {
                        amb_ok += 1;
                    } else {
                        amb += 1;
                    }
                }
                Verdict::UnexplainedDiscrepancy => unex += 1,
                Verdict::NoSignificantDiscrepancy => none += 1,
            }
        }
        format!("| `{m}` | {seeds} | {hit} | {named} | {amb_ok} | {amb} | {unex} | {none} | {other} |")
    };
    // Two mechanisms at a time (each diagnosis is sequential), rows printed in catalogue order.
    let rows: Vec<String> = std::thread::scope(|sc| {
        let chunks: Vec<Vec<&str>> = (0..2).map(|k| mechs.iter().copied().skip(k).step_by(2).collect()).collect();
        let hs: Vec<_> = chunks
            .into_iter()
            .map(|c| sc.spawn(move || c.into_iter().map(|m| (m, row(m))).collect::<Vec<_>>()))
            .collect();
        let mut all: Vec<(&str, String)> = hs.into_iter().flat_map(|h| h.join().unwrap_or_default()).collect();
        all.sort_by_key(|(m, _)| mechs.iter().position(|x| x == m));
        all.into_iter().map(|x| x.1).collect()
    });
    for r in rows {
        println!("{r}");
    }
}
