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
}

impl Default for TruthRun {
    fn default() -> Self {
        Self { angle_deg: 117.0, setpoint_rpm: 90.0, duration_s: 240.0, feed_level: 150, miscount: 0.01, seed: 1 }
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
    // Nor the true speed: the log has the controller's estimate.
    if let Some(d) = &mut trial.drive {
        for r in d {
            r.true_rpm = None;
        }
    }
    Ok(trial)
}
