//! The hidden-effect sweep (`spec/diagnosis.md`): for every catalogue mechanism and the null, 10 seeds, each a
//! truth twin with the mechanism drawn from the spec's effect-size ranges; `diagnose` gets only the trial.
//! Prints per mechanism how often the cause was named with its parameters within ±25 % and a positive
//! held-out gain (hits), and for the null how often anything was claimed (false alarms).
//!
//! `cargo run --release -p canetwin-diagnose-sweep -- [SEEDS] [MECHANISM ...]`

use canetwin_diagnose::hidden::{TruthRun, draw_case, recovered, truth_trial};
use canetwin_diagnose::sim::SimSetup;
use canetwin_diagnose::{Options, Verdict, diagnose_trial};
use canetwin_meter::extensions::MECHANISMS;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seeds: u64 = args.first().and_then(|s| s.parse().ok()).unwrap_or(10);
    let chosen: Vec<String> = args.iter().skip(1).cloned().collect();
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
        "| mechanism | seeds | hits | named (any params) | ambiguous | unexplained | no discrepancy | other cause |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for m in mechs {
        let (mut hit, mut named, mut amb, mut unex, mut none, mut other) = (0, 0, 0, 0, 0, 0);
        for seed in 1..=seeds {
            let truth = draw_case(m, seed).expect("a catalogue name");
            let run = TruthRun { seed: 100 * seed + 7, ..TruthRun::default() };
            let d = match truth_trial(&setup, &truth, &run)
                .and_then(|t| diagnose_trial(&t, &setup, &surrogate, &Options::default()))
            {
                Ok(d) => d,
                Err(e) => {
                    eprintln!("{m} seed {seed}: {e}");
                    continue;
                }
            };
            let cause = d.cause.as_ref().map(|c| c.mechanism).unwrap_or("-");
            eprintln!(
                "{m} seed {seed}: {:?} {cause} {:?} (truth {})",
                d.verdict,
                d.cause.as_ref().map(|c| &c.parameters),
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
                Verdict::Ambiguous => amb += 1,
                Verdict::UnexplainedDiscrepancy => unex += 1,
                Verdict::NoSignificantDiscrepancy => none += 1,
            }
        }
        println!("| `{m}` | {seeds} | {hit} | {named} | {amb} | {unex} | {none} | {other} |");
    }
}
