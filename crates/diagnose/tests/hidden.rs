//! Tests that hide an effect in data (`spec/diagnosis.md`): a truth twin with one catalogue mechanism on,
//! chosen and parameterised here and not passed to `diagnose`, with 1 % miscounted bars and the Hall
//! sensor's jitter; `diagnose` must name the mechanism, recover its parameters within ±25 % and show a
//! positive held-out gain. The baseline itself must give `no_significant_discrepancy`.

use canetwin_diagnose::hidden::{TruthRun, recovered, truth_trial};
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
    let name = hidden.active().first().copied().unwrap_or("none");
    let trial = truth_trial(&s, &hidden, &TruthRun { seed, ..TruthRun::for_mechanism(name) }).unwrap();
    let d = diagnose_trial(&trial, &s, &f, &Options::default()).unwrap();
    eprintln!("{:?} in {:.1} s", d.verdict, t0.elapsed().as_secs_f64());
    for x in &d.discrepancies {
        eprintln!("  {} p={:.3e} {}", x.dimension, x.p_value, x.significant);
    }
    for c in &d.candidates {
        eprintln!("  {} {} score {:.1} {:?}", c.mechanism, c.variant, c.score, c.parameters);
    }
    for x in &d.residual {
        eprintln!("  residual {} p={:.3e} {}", x.dimension, x.p_value, x.significant);
    }
    eprintln!("  cause {:?}", d.cause.as_ref().map(|c| &c.parameters));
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

/// An effect outside the catalogue: the miss rate drifts up along the trial (0 → +60 % of bars emptied).
/// `diagnose` must say `unexplained_discrepancy` along `time`, not name a catalogue cause.
#[test]
fn a_drift_outside_the_catalogue_is_unexplained() {
    use rand::{Rng, SeedableRng};
    let (s, f) = setup();
    let mut trial = truth_trial(&s, &Extensions::default(), &TruthRun { seed: 15, ..TruthRun::default() }).unwrap();
    let (t0, t1) = (trial.fills[0].t_s, trial.fills.last().unwrap().t_s);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(15);
    for r in &mut trial.fills {
        if rng.random::<f64>() < 0.6 * (r.t_s - t0) / (t1 - t0) {
            r.count = 0;
        }
    }
    let d = diagnose_trial(&trial, &s, &f, &Options::default()).unwrap();
    eprintln!("{:?} {:?} {:?}", d.verdict, d.unexplained, d.cause.as_ref().map(|c| c.mechanism));
    for x in &d.discrepancies {
        eprintln!("  {} p={:.3e} {}", x.dimension, x.p_value, x.significant);
    }
    assert_eq!(d.verdict, Verdict::UnexplainedDiscrepancy);
    assert!(d.unexplained.contains(&"time"), "{:?}", d.unexplained);
}

/// A drive that needs more pressure than the twin's for the same bars (a stiffer chain, a pressure sensor's
/// offset): 6 kPa on every pressure sample, 1.5 % of the level and 6 × the model's tolerance. No catalogue
/// mechanism moves the level without moving the counts, so `diagnose` must say `unexplained_discrepancy`
/// along `load_level`.
#[test]
fn a_pressure_offset_is_unexplained_along_load_level() {
    let (s, f) = setup();
    let mut trial = truth_trial(&s, &Extensions::default(), &TruthRun { seed: 16, ..TruthRun::default() }).unwrap();
    for r in trial.drive.as_mut().unwrap() {
        if let Some(p) = &mut r.pressure_pa
            && *p > 0.0
        {
            *p += 6e3;
        }
    }
    let d = diagnose_trial(&trial, &s, &f, &Options::default()).unwrap();
    eprintln!("{:?} {:?} {:?}", d.verdict, d.unexplained, d.cause.as_ref().map(|c| c.mechanism));
    assert_eq!(d.verdict, Verdict::UnexplainedDiscrepancy, "{:?}", d.discrepancies);
    assert_eq!(d.unexplained, vec![canetwin_diagnose::LOAD_LEVEL], "{:?}", d.discrepancies);
}

fn fill_case(hidden: Extensions, seed: u64) {
    let d = run(hidden.clone(), seed);
    let c = found(&d, hidden.active()[0]);
    let (s, _) = setup();
    assert!(recovered(&hidden, c, 0.25, s.meter.config.billets.length_m), "{:?} vs {}", c.parameters, hidden.to_toml());
}

/// The mechanisms whose DEM-calibrated effect on the counts is a shift of the count distribution and nothing
/// else at one chain angle (box vibration, billet length, a friction coefficient: `config/surrogate.toml`)
/// cannot be told apart by one trial's counts: the honest verdict is `ambiguous` among them. Required: the
/// hidden mechanism is named (the cause or one of the alternatives within ΔBIC 2), with its parameters
/// recovered within ±25 % and a positive held-out gain of the named cause.
fn shift_case(hidden: Extensions, seed: u64) {
    let d = run(hidden.clone(), seed);
    check_shift(&d, &hidden);
}

/// [`shift_case`]'s requirement on a diagnosis `d` of a trial with `hidden`.
fn check_shift(d: &Diagnosis, hidden: &Extensions) {
    let name = hidden.active()[0];
    assert!(
        matches!(d.verdict, Verdict::CauseFound | Verdict::Ambiguous),
        "verdict {:?}, unexplained along {:?}; candidates {:?}; under the best: {:?}",
        d.verdict,
        d.unexplained,
        d.candidates.iter().map(|c| (c.mechanism, c.score)).collect::<Vec<_>>(),
        d.residual.iter().map(|r| (r.dimension, r.p_value)).collect::<Vec<_>>()
    );
    let named: Vec<_> = d.cause.iter().chain(d.alternatives.iter()).collect();
    let c = named.iter().find(|c| c.mechanism == name).unwrap_or_else(|| panic!("{name} not among {named:?}"));
    let (s, _) = setup();
    assert!(recovered(hidden, c, 0.25, s.meter.config.billets.length_m), "{:?} vs {}", c.parameters, hidden.to_toml());
    let g = d.gain.as_ref().unwrap();
    assert!(g.extended > g.baseline, "held-out gain {g:?}");
}

#[test]
fn defective_rake_bar_is_found() {
    fill_case(
        Extensions {
            defective_rake_bar: Some(DefectiveRakeBar { bar_index: 7, height_loss_m: 0.012 }),
            ..Default::default()
        },
        16,
    );
}

/// A box shaken at 1.26 mm and 12.30 Hz (Γ 0.77 g), 0.03 Hz from the bars' third harmonic: its ripple's
/// tone is found once the bars' own lines are taken out in their phase (a search that left 0.05 Hz either
/// side of each harmonic alone missed it, and the verdict was `ambiguous` with a billet length first),
/// and gives the frequency.
#[test]
fn box_vibration_is_found() {
    let hidden = Extensions {
        box_vibration: Some(BoxVibration { amplitude_m: 0.00126, frequency_hz: 12.30 }),
        ..Default::default()
    };
    let d = run(hidden.clone(), 707);
    check_shift(&d, &hidden);
    let c = d.cause.as_ref().unwrap();
    assert_eq!((d.verdict, c.mechanism), (Verdict::CauseFound, "box_vibration"));
    assert!((c.parameters["frequency_hz"] - 12.30).abs() < 0.01, "{:?}", c.parameters);
}

#[test]
fn chain_vibration_is_found() {
    fill_case(
        Extensions {
            chain_vibration: Some(ChainVibration { chordal_action: false, amplitude_m: 0.0015, frequency_hz: 15.0 }),
            ..Default::default()
        },
        18,
    );
}

#[test]
fn billet_shape_is_found() {
    shift_case(
        Extensions { billet_shape: Some(BilletShape { length_m: 0.058, ..Default::default() }), ..Default::default() },
        19,
    );
}

#[test]
fn material_parameters_are_found() {
    shift_case(
        Extensions {
            material_parameters: Some(MaterialParameters { billet_steel_friction_factor: 0.7, ..Default::default() }),
            ..Default::default()
        },
        20,
    );
}

/// The friction the counts show least (−0.55 per unit of ln factor on the count's linear predictor, where
/// a billet length's 5–10 mm gives 0.5–1.1), at the spec's largest change (−40 %): the angle of repose
/// measured beside the trial (3 repeats, the paper's) tells it from a billet length, which moves the count
/// as much for a far smaller change of the pile's slope. Without the repose the same trial's friction
/// scores no better against the length.
#[test]
fn billet_billet_friction_is_told_from_a_billet_length_by_its_angle_of_repose() {
    let hidden = Extensions {
        material_parameters: Some(MaterialParameters { billet_billet_friction_factor: 0.6, ..Default::default() }),
        ..Default::default()
    };
    let (s, f) = setup();
    let run = TruthRun { seed: 21, ..TruthRun::for_mechanism("material_parameters") };
    let mut trial = truth_trial(&s, &hidden, &run).unwrap();
    assert_eq!(trial.meta.repose.as_ref().map(|r| r.angles_deg.len()), Some(3));
    let with = diagnose_trial(&trial, &s, &f, &Options::default()).unwrap();
    check_shift(&with, &hidden);
    let score = |d: &Diagnosis, m: &str| d.candidates.iter().find(|c| c.mechanism == m).map(|c| c.score).unwrap();
    trial.meta.repose = None;
    let without = diagnose_trial(&trial, &s, &f, &Options::default()).unwrap();
    let lead = |d: &Diagnosis| score(d, "billet_shape") - score(d, "material_parameters");
    eprintln!("material's lead over billet_shape: {:.2} with the repose, {:.2} without", lead(&with), lead(&without));
    assert!(lead(&with) > lead(&without) + 2.0, "{} vs {}", lead(&with), lead(&without));
}
