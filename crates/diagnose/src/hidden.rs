//! Measured-like trials from a "truth" twin with a hidden mechanism, for the tests that hide an effect in data
//! and require `diagnose` to find it (`spec/diagnosis.md`), and for the `tools/` sweep over seeds.

use crate::DiagnoseError;
use crate::sim::SimSetup;
use canetwin_meter::config::FeedMode;
use canetwin_meter::extensions::Extensions;
use canetwin_trial::{Trial, TrialKind};
use canetwin_twin::cosim::NoSink;
use canetwin_twin::setup::{Prepared, sha256_hex};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The truth run's conditions.
#[derive(Clone, Debug, PartialEq)]
pub struct TruthRun {
    /// Chain angle (degrees).
    pub angle_deg: f64,
    /// Setpoint (rpm).
    pub setpoint_rpm: f64,
    /// Simulated time (s).
    pub duration_s: f64,
    /// The box is topped up to this level (billets) once the chain runs.
    pub feed_level: u32,
    /// Share of bars miscounted by one billet (up or down, never below 0).
    pub miscount: f64,
    /// Seed of the truth twin and of the measurement noise.
    pub seed: u64,
    /// Repeats of the angle-of-repose test measured beside the trial (0: none), each the surrogate's angle
    /// for the truth's billets plus one test's spread ([`canetwin_meter::surrogate::ReposeModel`]); none
    /// either where the surrogate file has no repose model or no angle for the truth's billets.
    pub repose_repeats: u32,
}

impl Default for TruthRun {
    /// 300 s at 117°, 90 rpm, the box topped up to 80 billets, 1 % of bars miscounted, seed 1, and the
    /// paper's three repeats of the angle-of-repose test.
    fn default() -> Self {
        Self {
            angle_deg: 117.0,
            setpoint_rpm: 90.0,
            duration_s: 300.0,
            feed_level: 80,
            miscount: 0.01,
            seed: 1,
            repose_repeats: 3,
        }
    }
}

impl TruthRun {
    /// The run a hidden `mechanism` is tested with: the default, but 600 s (about 2,400 bars) where the
    /// information is thin. A defective rake bar's is in one bar of ten: its height loss to ±25 % needs
    /// about 250 of its bars (the calibrated effect, −1.88 per cm on the count's linear predictor, gives a
    /// standard error near 0.7 mm from them). A box vibration's, a billet length's and a friction
    /// coefficient's are in how far the count distribution shifts and how much it widens, which differ
    /// between the three by a few per cent (`config/surrogate.toml`): a 300-s trial named the hidden one
    /// of them in 2, 6 and 0 of 10 seeds, a 600-s trial names it in 2, 10 and 5 (`tools/diagnose-sweep`),
    /// and in 7, 10 and 5 with the box's ripple in the pressure, which a longer record shows better too, and
    /// the angle of repose beside the trial (a 1,800-s friction trial: 6).
    pub fn for_mechanism(mechanism: &str) -> Self {
        match mechanism {
            "defective_rake_bar" | "box_vibration" | "billet_shape" | "material_parameters" => {
                Self { duration_s: 600.0, ..Self::default() }
            }
            _ => Self::default(),
        }
    }
}

/// A trial "measured" on a twin with `hidden` switched on (the surrogate fidelity, the drive, Hall sensor with
/// its jitter, the built-in controller), with miscounted bars, written as a measured trial whose
/// provenance says nothing of the mechanism.
pub fn truth_trial(setup: &SimSetup, hidden: &Extensions, run: &TruthRun) -> Result<Trial, DiagnoseError> {
    let mut twin = setup.twin.clone();
    let t = &mut twin.config.twin;
    t.fidelity = canetwin_twin::config::Fidelity::Surrogate;
    t.duration_s = run.duration_s;
    t.setpoint_rpm = run.setpoint_rpm;
    let mut meter = setup.meter.clone();
    let m = &mut meter.config;
    m.chain.angle_deg = run.angle_deg;
    m.simulation.seed = run.seed;
    m.simulation.end_time_s = run.duration_s;
    m.feed.mode = FeedMode::Level;
    m.feed.level = run.feed_level;
    m.feed.rate_per_s = m.feed.rate_per_s.max(15.0);
    m.extensions = hidden.clone();
    // Another Hall seed than the diagnosis's own runs.
    twin.config.drive.hall.seed = twin.config.drive.hall.seed.wrapping_add(run.seed.wrapping_mul(7919));
    let p = Prepared::new(twin, meter, None).map_err(|e| DiagnoseError::Simulation(e.to_string()))?;
    let mut c = p.builtin_controller();
    let o = p.run(&mut c, &mut NoSink).map_err(|e| DiagnoseError::Simulation(e.to_string()))?;
    let mut trial = p.trial(&o, &sha256_hex(&p.meter.source.text));
    trial.meta.kind = TrialKind::Measured;
    trial.meta.description = format!("truth twin, seed {}, {} s at {} rpm", run.seed, run.duration_s, run.setpoint_rpm);
    trial.meta.provenance = None;
    let mut rng = ChaCha8Rng::seed_from_u64(run.seed ^ 0xC0FFEE);
    for f in &mut trial.fills {
        if rng.random::<f64>() < run.miscount {
            f.count = if rng.random::<bool>() { f.count + 1 } else { f.count.saturating_sub(1) };
        }
    }
    // The angle-of-repose test, measured beside the trial with the same billets.
    if run.repose_repeats > 0 {
        let (file, _) =
            setup.twin.config.surrogate(&setup.twin.source).map_err(|e| DiagnoseError::Config(e.to_string()))?;
        let base_length = setup.meter.config.billets.length_m;
        if let Some((r, angle)) = file.repose.as_ref().and_then(|r| Some((r, r.angle_deg_with(hidden, base_length)?))) {
            let mut rng = ChaCha8Rng::seed_from_u64(run.seed ^ 0x2E905E);
            let angles_deg = (0..run.repose_repeats)
                .map(|_| angle + r.sd_deg * rng.sample::<f64, _>(rand_distr::StandardNormal))
                .collect();
            trial.meta.repose = Some(canetwin_trial::Repose { angles_deg });
        }
    }
    // Nor the true speed: the log has the controller's estimate.
    if let Some(d) = &mut trial.drive {
        for r in d {
            r.true_rpm = None;
        }
    }
    Ok(trial)
}

/// The default configuration's billet length (m), about which [`draw_case`] draws a hidden length.
const BASELINE_LENGTH_M: f64 = 0.050;

/// The hidden effect of a test case: `mechanism` (a catalogue name, or `none` for the null) with its size
/// drawn from `spec/diagnosis.md`'s ranges by `seed`.
pub fn draw_case(mechanism: &str, seed: u64) -> Option<Extensions> {
    use canetwin_meter::extensions::*;
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9) ^ 0xD1A6);
    let mut u = |a: f64, b: f64| a + (b - a) * rng.random::<f64>();
    let e = Extensions::default();
    Some(match mechanism {
        "none" => e,
        "defective_rake_bar" => Extensions {
            defective_rake_bar: Some(DefectiveRakeBar {
                bar_index: (u(0.0, 10.0) as u32).min(9),
                height_loss_m: u(0.008, 0.015),
            }),
            ..e
        },
        "hall_missing_magnet" => Extensions {
            hall_missing_magnet: Some(HallMissingMagnet { magnet_index: (u(0.0, 12.0) as u32).min(11) }),
            ..e
        },
        "hall_double_pulse" => {
            Extensions { hall_double_pulse: Some(HallDoublePulse { probability: u(0.01, 0.05) }), ..e }
        }
        "motor_leakage" => {
            Extensions { motor_leakage: Some(MotorLeakage { leakage_m3_per_s_pa: u(2.5e-11, 1e-10) }), ..e }
        }
        "box_vibration" => Extensions {
            box_vibration: Some(BoxVibration { amplitude_m: u(0.0005, 0.002), frequency_hz: u(10.0, 30.0) }),
            ..e
        },
        "chain_vibration" => Extensions {
            chain_vibration: Some(ChainVibration {
                chordal_action: false,
                amplitude_m: u(0.0005, 0.002),
                frequency_hz: u(10.0, 30.0),
            }),
            ..e
        },
        "billet_shape" => {
            // The spec's 40–60 mm straddles the 50-mm baseline: a draw of 49.7 mm hides no effect. So the
            // length differs from the baseline's by 5–10 mm, shorter or longer, within the spec's range.
            let d = u(0.005, 0.010);
            let length_m = if u(0.0, 1.0) < 0.5 { BASELINE_LENGTH_M - d } else { BASELINE_LENGTH_M + d };
            Extensions { billet_shape: Some(BilletShape { length_m, ..Default::default() }), ..e }
        }
        "material_parameters" => {
            let f = 1.0 + if u(0.0, 1.0) < 0.5 { -u(0.2, 0.4) } else { u(0.2, 0.4) };
            let m = if u(0.0, 1.0) < 0.5 {
                MaterialParameters { billet_billet_friction_factor: f, ..Default::default() }
            } else {
                MaterialParameters { billet_steel_friction_factor: f, ..Default::default() }
            };
            Extensions { material_parameters: Some(m), ..e }
        }
        _ => return None,
    })
}

/// Whether a named cause recovers the hidden effect: the same mechanism, and its parameters within
/// `tol` (±25 % in `spec/diagnosis.md`): indices exactly; a probability, a leakage, a height loss, a vibration's
/// amplitude and frequency (the box's peak acceleration, the only combination its data determine) relative
/// to their values; a billet length's and a material factor's change from the baseline relative to that
/// change. `baseline_length_m` is the baseline's billet length (m).
pub fn recovered(truth: &Extensions, cause: &crate::candidates::Candidate, tol: f64, baseline_length_m: f64) -> bool {
    let p = |k: &str| cause.parameters.get(k).copied().unwrap_or(f64::NAN);
    let near = |x: f64, t: f64| (x - t).abs() <= tol * t.abs();
    let Some(name) = truth.active().first().copied() else { return false };
    if cause.mechanism != name {
        return false;
    }
    match name {
        "defective_rake_bar" => {
            let d = truth.defective_rake_bar.as_ref().expect("active");
            p("bar_index") == f64::from(d.bar_index) && near(p("height_loss_m"), d.height_loss_m)
        }
        "hall_missing_magnet" => {
            p("magnet_index") == f64::from(truth.hall_missing_magnet.as_ref().expect("active").magnet_index)
        }
        "hall_double_pulse" => near(p("probability"), truth.hall_double_pulse.as_ref().expect("active").probability),
        "motor_leakage" => {
            near(p("leakage_m3_per_s_pa"), truth.motor_leakage.as_ref().expect("active").leakage_m3_per_s_pa)
        }
        "box_vibration" => near(p("acceleration_g"), truth.box_vibration.as_ref().expect("active").vibration_g()),
        "chain_vibration" => {
            let c = truth.chain_vibration.as_ref().expect("active");
            if c.chordal_action {
                cause.variant == "chordal_action"
            } else {
                near(p("amplitude_m"), c.amplitude_m) && near(p("frequency_hz"), c.frequency_hz)
            }
        }
        "billet_shape" => {
            let s = truth.billet_shape.as_ref().expect("active");
            near(p("length_m") - baseline_length_m, s.length_m - baseline_length_m)
        }
        "material_parameters" => {
            let m = truth.material_parameters.as_ref().expect("active");
            let (k, f) = if m.billet_billet_friction_factor != 1.0 {
                ("billet_billet_friction_factor", m.billet_billet_friction_factor)
            } else {
                ("billet_steel_friction_factor", m.billet_steel_friction_factor)
            };
            near(p(k) - 1.0, f - 1.0)
        }
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The supply read back from the counts: a box the bars empty faster than the supply tops it up shows
    /// its level and its rate; a box the supply keeps at its level shows the level alone.
    #[test]
    fn the_feed_is_read_back_from_the_box_levels() {
        use crate::data::Observed;
        let setup = SimSetup::embedded().unwrap();
        let (pitch, teeth, magnets) = crate::sim::defaults(&setup);
        let run = TruthRun { duration_s: 200.0, miscount: 0.0, seed: 5, ..TruthRun::default() };
        // The baseline takes about 14 billets/s at 117° and 90 rpm: a 30-billet/s supply keeps up.
        let mut fast = setup.clone();
        fast.meter.config.feed.rate_per_s = 30.0;
        let t = truth_trial(&fast, &Extensions::default(), &run).unwrap();
        let (level, rate) = Observed::from_trial(&t, teeth, pitch, magnets).feed();
        assert_eq!((level, rate), (80.0, None));
        // A shaken box fills the bars with more than the 15-billet/s supply of the hidden-effect trials gives.
        let shaken = Extensions {
            box_vibration: Some(canetwin_meter::extensions::BoxVibration { amplitude_m: 0.0015, frequency_hz: 20.0 }),
            ..Extensions::default()
        };
        assert!(setup.meter.config.feed.rate_per_s <= 15.0);
        let trial = truth_trial(&setup, &shaken, &run).unwrap();
        let obs = Observed::from_trial(&trial, teeth, pitch, magnets);
        let (level, rate) = obs.feed();
        // The box may never come back up to 80 once it sank: the level seen is the most it held since.
        assert!(level <= 80.0 && level > obs.median_box() + 5.0, "{level}, median {}", obs.median_box());
        let rate = rate.expect("the box sat below its level");
        assert!((rate - 15.0).abs() < 0.05 * 15.0, "{rate}");
    }

    /// The hidden billet length is drawn about the default configuration's length, 5–10 mm from it.
    #[test]
    fn hidden_billet_lengths_differ_from_the_baseline_by_5_to_10_mm() {
        assert_eq!(BASELINE_LENGTH_M, canetwin_meter::config::Billets::default().length_m);
        let (mut shorter, mut longer) = (0, 0);
        for seed in 1..=40 {
            let e = draw_case("billet_shape", seed).expect("a catalogue name");
            let d = e.billet_shape.expect("billet_shape on").length_m - BASELINE_LENGTH_M;
            assert!((0.005..=0.010).contains(&d.abs()), "seed {seed}: {d}");
            if d < 0.0 { shorter += 1 } else { longer += 1 }
        }
        assert!(shorter >= 10 && longer >= 10, "{shorter} shorter, {longer} longer");
    }
}
