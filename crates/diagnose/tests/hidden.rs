//! Tests that hide an effect in data (`spec/diagnosis.md`): a truth twin with one catalogue mechanism on,
//! chosen and parameterised here and not passed to `diagnose`, with 1 % miscounted bars and the Hall
//! sensor's jitter; `diagnose` must name the mechanism, recover its parameters within ±25 % and show a
//! positive held-out gain. The baseline itself must give `no_significant_discrepancy`.

use canetwin_diagnose::hidden::{TruthRun, truth_trial};
use canetwin_diagnose::sim::SimSetup;
use canetwin_diagnose::{Diagnosis, Options, Verdict, diagnose_trial};
use canetwin_meter::extensions::*;
use canetwin_meter::surrogate::SurrogateFile;

fn setup() -> (SimSetup, SurrogateFile) {
    let s = SimSetup::embedded().unwrap();
    let (file, _) = s.twin.config.surrogate(&s.twin.source).unwrap();
    (s, file)
}

fn run(hidden: Extensions, seed: u64) -> Diagnosis {
    let (s, f) = setup();
    let t0 = std::time::Instant::now();
    let trial = truth_trial(&s, &hidden, &TruthRun { seed, ..TruthRun::default() }).unwrap();
    let d = diagnose_trial(&trial, &s, &f, &Options::default()).unwrap();
    eprintln!("{:?} in {:.1} s", d.verdict, t0.elapsed().as_secs_f64());
    for x in &d.discrepancies {
        eprintln!("  {} p={:.3e} {}", x.dimension, x.p_value, x.significant);
    }
    for c in &d.candidates {
        eprintln!("  {} {} score {:.1} {:?}", c.mechanism, c.variant, c.score, c.parameters);
    }
    eprintln!("  gain {:?}", d.gain);
    d
}

fn within(x: f64, truth: f64, tol: f64) -> bool {
    (x - truth).abs() <= tol * truth.abs()
}

fn found<'a>(d: &'a Diagnosis, mechanism: &str) -> &'a canetwin_diagnose::candidates::Candidate {
    assert_eq!(d.verdict, Verdict::CauseFound, "verdict {:?}", d.verdict);
    let c = d.cause.as_ref().unwrap();
    assert_eq!(c.mechanism, mechanism);
    let g = d.gain.as_ref().unwrap();
    assert!(g.extended > g.baseline, "held-out gain {g:?}");
    c
}

#[test]
fn null_baseline_gives_no_significant_discrepancy() {
    let d = run(Extensions::default(), 11);
    assert_eq!(d.verdict, Verdict::NoSignificantDiscrepancy, "{:?}", d.discrepancies);
}

#[test]
fn hall_missing_magnet_is_found() {
    let d =
        run(Extensions { hall_missing_magnet: Some(HallMissingMagnet { magnet_index: 5 }), ..Default::default() }, 12);
    let c = found(&d, "hall_missing_magnet");
    assert_eq!(c.parameters["magnet_index"], 5.0);
}

#[test]
fn hall_double_pulse_is_found() {
    let d =
        run(Extensions { hall_double_pulse: Some(HallDoublePulse { probability: 0.03 }), ..Default::default() }, 13);
    let c = found(&d, "hall_double_pulse");
    assert!(within(c.parameters["probability"], 0.03, 0.25), "{:?}", c.parameters);
}

#[test]
fn motor_leakage_is_found() {
    let d =
        run(Extensions { motor_leakage: Some(MotorLeakage { leakage_m3_per_s_pa: 5e-11 }), ..Default::default() }, 14);
    let c = found(&d, "motor_leakage");
    assert!(within(c.parameters["leakage_m3_per_s_pa"], 5e-11, 0.25), "{:?}", c.parameters);
}

/// An effect outside the catalogue: the miss rate drifts up along the trial (0 → +30 % of bars emptied).
/// `diagnose` must say `unexplained_discrepancy` along `time`, not name a catalogue cause.
#[test]
fn a_drift_outside_the_catalogue_is_unexplained() {
    use rand::{Rng, SeedableRng};
    let (s, f) = setup();
    let mut trial = truth_trial(&s, &Extensions::default(), &TruthRun { seed: 15, ..TruthRun::default() }).unwrap();
    let (t0, t1) = (trial.fills[0].t_s, trial.fills.last().unwrap().t_s);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(15);
    for r in &mut trial.fills {
        if rng.random::<f64>() < 0.3 * (r.t_s - t0) / (t1 - t0) {
            r.count = 0;
        }
    }
    let d = diagnose_trial(&trial, &s, &f, &Options::default()).unwrap();
    eprintln!("{:?} {:?} {:?}", d.verdict, d.unexplained, d.cause.as_ref().map(|c| c.mechanism));
    assert_eq!(d.verdict, Verdict::UnexplainedDiscrepancy);
    assert!(d.unexplained.contains(&"time"), "{:?}", d.unexplained);
}
