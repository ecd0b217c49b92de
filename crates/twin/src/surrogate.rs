//! The surrogate fidelity: the calibrated fill model ([`canetwin_meter::surrogate`]) in place of the DEM.
//!
//! The chain, the bars and the counting line are the device's own geometry and the same fill counter
//! (bars armed after passing the lower tangent point, counted where their upper face crosses the line);
//! only the billets are a model. The box fills at the generation rate (60/s up to the billets loaded) as in
//! the DEM, each counted bar draws its count from the model given the chain angle, the chain speed, the
//! billets left, the previous bar's count and whether the feed tops the box up ([`FedLatch`]), and takes
//! them out of the box; they leave over the top sprocket when the bar gets there. A feed (the meter's
//! `[feed]`: rate or level) refills the box.
//!
//! The bars' load on the drive, while the chain runs, has these parts:
//! - the calibrated mean force for what the bars carry (the mean count of the last loop of counted bars,
//!   each billet weighed by its mass against the calibrated billet's), the box level, the chain's speed, the
//!   angle and the feed ([`canetwin_meter::carried_load`]; the box level alone in a file calibrated before
//!   it);
//! - times its calibrated periodic part with the bars' passing at that angle and the chain's speed
//!   ([`canetwin_meter::bar_phase`]);
//! - plus the calibrated fluctuation at that angle, scaled by the billet's mass against the calibrated
//!   billet's: a slow Ornstein–Uhlenbeck part and a fast white part, drawn from their own random stream so
//!   that the counts' draws do not depend on them. The fluctuation is not clipped at zero (that would raise
//!   the mean): a bar pushed along by the billets is a negative load for an instant;
//! - plus, with a box vibration of amplitude A at frequency f, its calibrated ripple F·sin(2π f t)
//!   ([`canetwin_meter::surrogate::RippleEffect`]): the shaken bed passes the box's motion on to the bars.

use crate::meter::{MeterEvents, MeterModel};
use canetwin_meter::bar_phase::PhaseBySpeed;
use canetwin_meter::carried_load::LoadInputs;
use canetwin_meter::chain::ChainState;
use canetwin_meter::config::{FeedMode, SeedFillingConfig};
use canetwin_meter::counter::{FillCounter, FillEvent};
use canetwin_meter::device::{Device, DeviceError};
use canetwin_meter::filling::build_device;
use canetwin_meter::surrogate::{Baseline, FedLatch, FillInputs, LoadFluctuation, SurrogateFile};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;

/// The calibrated surrogate for the default configuration (`config/surrogate.toml`).
pub const EMBEDDED: (&str, &str) = ("config/surrogate.toml", include_str!("../../../config/surrogate.toml"));

/// The fill side as the surrogate model.
pub struct SurrogateMeter {
    model: SurrogateFile,
    config: SeedFillingConfig,
    device: Device,
    counter: FillCounter,
    dt: f64,
    steps: u64,
    t: f64,
    chain: ChainState,
    generated: f64,
    box_remaining: f64,
    prev_count: Option<u32>,
    /// Whether the feed tops the box up at the current bar.
    fed: FedLatch,
    feed_tokens: f64,
    rng: ChaCha8Rng,
    /// Counted bars on their way to the top: (chain travel at which they discharge (m), billets).
    in_transit: VecDeque<(f64, u32)>,
    /// Arc from the counting line to the discharge point over the top sprocket (m).
    to_top_m: f64,
    bar_force_n: f64,
    /// The load fluctuation at the chain angle.
    fluctuation: LoadFluctuation,
    /// The load's periodic part with the bars' passing at the chain angle (none in an older file).
    phase: Option<PhaseBySpeed>,
    /// The load fluctuation's state (N) and its random stream.
    load_x: f64,
    load_rng: ChaCha8Rng,
    baseline: Baseline,
    /// Counts of the last loop of counted bars (the carried-load model's window).
    carried: VecDeque<u32>,
    /// A billet's mass over the baseline billet's.
    mass_ratio: f64,
    /// A shaken box's load ripple on the bars: force amplitude (N) and angular frequency (rad/s).
    ripple: Option<(f64, f64)>,
}

impl SurrogateMeter {
    /// A surrogate meter for `config` (geometry, billets loaded, generation rate, feed, counting window,
    /// seed) stepping at `time_step_s` (s).
    pub fn new(model: SurrogateFile, config: &SeedFillingConfig, time_step_s: f64) -> Result<Self, DeviceError> {
        model.extensions.check(&config.extensions)?;
        let (_, device, counter, _) = build_device(config)?;
        // The top of the loop: a quarter turn past the upper tangent point, where the bar tips its billets.
        let top = device.chain.centre_distance_m + 0.5 * std::f64::consts::PI * device.chain.radius_m;
        let to_top_m = top - device.counting_s_m;
        let fluctuation = model.bar_force.fluctuation_at(config.chain.angle_deg);
        let phase = PhaseBySpeed::at_angle(&model.bar_force.phase_by_design, config.chain.angle_deg);
        let ripple = match (&config.extensions.box_vibration, &model.extensions.box_vibration) {
            (Some(b), Some(e)) => e
                .ripple
                .map(|r| (r.force_n(b.amplitude_m, b.frequency_hz), std::f64::consts::TAU * b.frequency_hz))
                .filter(|r| r.0 > 0.0),
            _ => None,
        };
        let mass_ratio = {
            let mut base = config.clone();
            base.extensions = Default::default();
            config.mean_billet_mass_kg() / base.mean_billet_mass_kg()
        };
        Ok(Self {
            rng: ChaCha8Rng::seed_from_u64(config.simulation.seed ^ 0x5u64.rotate_left(60)),
            model,
            config: config.clone(),
            device,
            counter,
            dt: time_step_s,
            steps: 0,
            t: 0.0,
            chain: ChainState::default(),
            generated: 0.0,
            box_remaining: 0.0,
            prev_count: None,
            fed: FedLatch::of(&config.feed),
            fluctuation,
            phase,
            feed_tokens: 0.0,
            in_transit: VecDeque::new(),
            to_top_m,
            bar_force_n: 0.0,
            load_x: 0.0,
            load_rng: ChaCha8Rng::seed_from_u64(config.simulation.seed ^ 0x10adu64.rotate_left(48)),
            baseline: Baseline::of(config),
            carried: VecDeque::new(),
            mass_ratio,
            ripple,
        })
    }

    fn rpm(&self, speed_mps: f64) -> f64 {
        speed_mps * 60.0 / (self.config.chain.sprocket_teeth as f64 * self.config.chain.pitch_m)
    }

    fn refill(&mut self) {
        let b = &self.config.billets;
        let want = (b.rate_per_s * self.t).min(b.count as f64);
        if want > self.generated {
            self.box_remaining += want - self.generated;
            self.generated = want;
        }
        let f = &self.config.feed;
        if f.mode == FeedMode::Off || self.t < self.config.chain.start_s {
            return;
        }
        self.feed_tokens = (self.feed_tokens + f.rate_per_s * self.dt).min(f.rate_per_s.max(1.0));
        let add = match f.mode {
            FeedMode::Off => 0.0,
            FeedMode::Rate => self.feed_tokens.floor(),
            FeedMode::Level => (f.level as f64 - self.box_remaining).max(0.0).min(self.feed_tokens.floor()).floor(),
        };
        self.box_remaining += add;
        self.feed_tokens -= add;
    }
}

impl SurrogateMeter {
    /// The bars' mean load (N) now: for the mean count of the last loop of counted bars (before the first,
    /// the count the model expects of the next bar).
    fn mean_load_n(&self, speed_mps: f64) -> f64 {
        let rpm = self.rpm(speed_mps);
        let carried = if self.carried.is_empty() {
            let x = FillInputs {
                angle_deg: self.config.chain.angle_deg,
                rpm,
                box_remaining: self.box_remaining.floor(),
                prev_count: self.prev_count,
                fed: self.fed.is_on(),
            };
            let shift = self.model.extensions.shift(&self.config.extensions, 0, x.angle_deg, rpm, &self.baseline);
            self.model.model.expected_count_shifted(&x, shift, self.model.tail_mean)
        } else {
            self.carried.iter().map(|&c| f64::from(c)).sum::<f64>() / self.carried.len() as f64
        };
        self.model.bar_force.mean_n(&LoadInputs {
            angle_deg: self.config.chain.angle_deg,
            rpm,
            box_remaining: self.box_remaining,
            fed: self.fed.is_on(),
            carried,
            mass_ratio: self.mass_ratio,
        })
    }
}

impl MeterModel for SurrogateMeter {
    fn time_step_s(&self) -> f64 {
        self.dt
    }
    fn time_s(&self) -> f64 {
        self.t
    }
    fn step(&mut self, chain: ChainState, events: &mut MeterEvents) {
        events.fills.clear();
        events.discharged.clear();
        let before = self.chain;
        self.steps += 1;
        let t0 = self.t;
        self.t = self.steps as f64 * self.dt;
        self.refill();
        let angle = self.config.chain.angle_deg;
        for (bar, frac) in self.counter.crossings(&self.device, &before, &chain) {
            let x = FillInputs {
                angle_deg: angle,
                rpm: self.rpm(chain.speed_mps),
                box_remaining: self.box_remaining.floor(),
                prev_count: self.prev_count,
                fed: self.fed.update(self.box_remaining.floor()),
            };
            let shift = self.model.extensions.shift(&self.config.extensions, bar as u32, angle, x.rpm, &self.baseline);
            let (u, v): (f64, f64) = (self.rng.random(), self.rng.random());
            let count = self
                .model
                .model
                .draw_count_shifted(&x, shift, u, v, self.model.tail_mean)
                .min(self.box_remaining as u32);
            let tc = t0 + frac * self.dt;
            if let Some(e) = self.counter.record(tc, bar, count, chain.speed_mps, self.box_remaining as u32) {
                events.fills.push(e);
            }
            self.prev_count = Some(count);
            self.carried.push_back(count);
            if self.carried.len() > self.model.bar_force.carried_bars.max(1) {
                self.carried.pop_front();
            }
            self.box_remaining -= count as f64;
            let at = before.travel_m + frac * (chain.travel_m - before.travel_m) + self.to_top_m;
            self.in_transit.push_back((at, count));
        }
        while self.in_transit.front().is_some_and(|&(at, _)| at <= chain.travel_m) {
            let (at, n) = self.in_transit.pop_front().expect("checked");
            let frac = if chain.travel_m > before.travel_m {
                ((at - before.travel_m) / (chain.travel_m - before.travel_m)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            events.discharged.extend(std::iter::repeat_n(t0 + frac * self.dt, n as usize));
        }
        let all_in = self.generated >= self.config.billets.count as f64;
        if self.config.feed.mode == FeedMode::Off
            && all_in
            && self.t >= self.config.chain.start_s
            && self.box_remaining < self.config.counting.stop_remaining as f64
        {
            self.counter.close(self.t);
        }
        let fl = self.fluctuation;
        let fluctuation = if fl.is_none() {
            0.0
        } else {
            let (a, b): (f64, f64) =
                (self.load_rng.sample(rand_distr::StandardNormal), self.load_rng.sample(rand_distr::StandardNormal));
            fl.step(&mut self.load_x, self.dt, a, b)
        };
        self.bar_force_n = if chain.speed_mps > 1e-3 && self.box_remaining >= 1.0 {
            let periodic = self.phase.as_ref().map_or(1.0, |p| {
                let phi = self.device.bar_arc_m(0, chain.travel_m) / self.device.bar_spacing_m;
                p.factor(phi, self.rpm(chain.speed_mps))
            });
            // The fluctuation is of billets' forces on the bar: it scales with a billet's mass, as the DEM's
            // does (40-mm billets: its spread 0.82 of the 50-mm ones'; 60-mm: the chatter's intensity 1.6 ×).
            // A shaken box's ripple, in phase with the box's motion A·sin(2π f t).
            let ripple = self.ripple.map_or(0.0, |(f, w)| f * (w * self.t).sin());
            self.mean_load_n(chain.speed_mps) * periodic + self.mass_ratio * fluctuation + ripple
        } else {
            0.0
        };
        self.chain = chain;
    }
    fn bar_force_n(&self) -> f64 {
        self.bar_force_n
    }
    fn box_remaining(&self) -> u32 {
        self.box_remaining.max(0.0) as u32
    }
    fn counting_open(&self) -> bool {
        self.counter.is_open()
    }
    fn rake_bars(&self) -> u32 {
        self.device.bars.len() as u32
    }
}

/// Events so far (for tests).
impl SurrogateMeter {
    /// Counted bars so far.
    pub fn events(&self) -> &[FillEvent] {
        self.counter.events()
    }
}
