//! The built-in controller: speed estimator + PI loop + setpoint source + safe state.

use crate::estimator::{AnyEstimator, EstimatorKind, Robust, RobustConfig, SpeedEstimator};
use crate::pi::{Pi, PiConfig};
use crate::{ActuatorFrame, Controller, SensorFrame, Telemetry, flags};

/// Default billets expected per rake bar (`spec/drive.md`, "Ground speed and the planting rate").
pub const DEFAULT_BILLETS_PER_BAR: f64 = 1.3;

/// Default rake bars per revolution of the drive sprocket: 11 teeth / 4 chain links per bar = 2.75.
pub const DEFAULT_BARS_PER_REV: f64 = 11.0 / 4.0;

/// Chain-wheel speed in rpm that meters `billets_per_m` (1/m) at `ground_speed_mps` (m/s):
/// bars per second = billets per metre × ground speed / `billets_per_bar`, rpm = 60 × bars/s / `bars_per_rev`.
/// Negative or non-finite inputs give 0 (a reversing planter does not meter).
pub fn planting_rate_rpm(billets_per_m: f64, ground_speed_mps: f64, billets_per_bar: f64, bars_per_rev: f64) -> f64 {
    let rpm = 60.0 * (billets_per_m * ground_speed_mps / billets_per_bar) / bars_per_rev;
    if rpm.is_finite() { rpm.max(0.0) } else { 0.0 }
}

/// Where the chain setpoint comes from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SetpointSource {
    /// A constant chain-wheel speed in rpm.
    Fixed(f64),
    /// [`SensorFrame::setpoint_rpm`] (rpm), from a replayed profile.
    Frame,
    /// Proportional to [`SensorFrame::ground_speed_mps`], see [`planting_rate_rpm`].
    PlantingRate {
        /// Target billets per metre of row (1/m).
        billets_per_m: f64,
        /// Billets expected per rake bar (default [`DEFAULT_BILLETS_PER_BAR`] = 1.3).
        billets_per_bar: f64,
        /// Rake bars per sprocket revolution, teeth / links per bar (default [`DEFAULT_BARS_PER_REV`] = 2.75).
        bars_per_rev: f64,
    },
}

impl Default for SetpointSource {
    /// [`SetpointSource::Frame`].
    fn default() -> Self {
        Self::Frame
    }
}

impl SetpointSource {
    /// A planting rate of `billets_per_m` (1/m) with the default billets per bar and bars per revolution.
    pub fn planting_rate(billets_per_m: f64) -> Self {
        Self::PlantingRate {
            billets_per_m,
            billets_per_bar: DEFAULT_BILLETS_PER_BAR,
            bars_per_rev: DEFAULT_BARS_PER_REV,
        }
    }

    /// The setpoint in rpm for `frame` (never negative; a non-finite value reads 0).
    pub fn setpoint_rpm(&self, frame: &SensorFrame) -> f64 {
        let rpm = match *self {
            Self::Fixed(rpm) => rpm,
            Self::Frame => f64::from(frame.setpoint_rpm),
            Self::PlantingRate { billets_per_m, billets_per_bar, bars_per_rev } => {
                planting_rate_rpm(billets_per_m, f64::from(frame.ground_speed_mps), billets_per_bar, bars_per_rev)
            }
        };
        if rpm.is_finite() { rpm.max(0.0) } else { 0.0 }
    }
}

/// Configuration of the [`BuiltinController`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BuiltinConfig {
    /// Control period in ns (default 10 ms).
    pub period_ns: u64,
    /// Magnets on the chain wheel (default 12).
    pub magnets: u32,
    /// Which speed estimator (default [`EstimatorKind::Robust`]); built with its defaults (but see
    /// `average_revolution`), or pass one of your own to [`BuiltinController::with_estimator`].
    pub estimator: EstimatorKind,
    /// [`crate::estimator::RobustConfig::average_revolution`] for the robust estimator (default **false**,
    /// unlike the estimator's own default): the one-revolution mean cancels magnet spacing error but delays
    /// the speed by half a revolution (0.33 s at 90 rpm); at the loop's crossover (≈ 6 rad/s) that is about
    /// 115° of phase, and the default PI loop then oscillates (about ±10 rpm around 90 in the unit test). Without it,
    /// a spacing error ε shows as a ripple of ±ε in the estimate at the magnet frequency, which the loop
    /// (τ ≈ 0.17 s) passes to the speed attenuated about 20 times.
    pub average_revolution: bool,
    /// The PI loop (defaults of [`PiConfig`]).
    pub pi: PiConfig,
    /// Where the setpoint comes from (default [`SetpointSource::Frame`]).
    pub setpoint: SetpointSource,
    /// Safe-state timeout in s (default 1.0 s): no edge for this long with the valve open, or a zero estimate
    /// for this long with a speed demanded, latches the safe state. It must exceed the edge period at the lowest
    /// speed run (60 / (N n) s: 1 s at 5 rpm and 12 magnets), see [`BuiltinConfig::lowest_supported_rpm`].
    pub stuck_timeout_s: f64,
    /// Valve command (fraction) above which the valve counts as open for the stuck rule (default 0.05).
    pub open_valve_threshold: f64,
    /// Setpoints under this speed in rpm stop the chain: valve 0, integrator emptied (default 2 rpm, headlands).
    pub min_rpm: f64,
    /// Leave the safe state by itself when the demand goes off (setpoint under `min_rpm`: the implement is
    /// lifted at the headland), so the next pass tries again and trips again within `stuck_timeout_s` if
    /// the sensor is still dead (default true; false: only [`BuiltinController::clear_fault`] clears it).
    pub rearm_when_off: bool,
}

impl Default for BuiltinConfig {
    fn default() -> Self {
        Self {
            period_ns: 10_000_000,
            magnets: 12,
            estimator: EstimatorKind::Robust,
            average_revolution: false,
            pi: PiConfig::default(),
            setpoint: SetpointSource::Frame,
            stuck_timeout_s: 1.0,
            open_valve_threshold: 0.05,
            min_rpm: 2.0,
            rearm_when_off: true,
        }
    }
}

impl BuiltinConfig {
    /// The lowest steady speed in rpm the controller runs without a false safe state or a reading of 0: the
    /// estimators read 0 when no edge comes for their default timeout (0.5 s: 10 rpm at 12 magnets; below it the
    /// loop runs on the feedforward alone between edges), and the stuck rule
    /// needs an edge within `stuck_timeout_s` (1 s: 5 rpm), so `60 / (N · min(0.5 s, stuck_timeout_s))`.
    /// A start from rest also needs two edges within `stuck_timeout_s` before the estimate leaves 0.
    pub fn lowest_supported_rpm(&self) -> f64 {
        60.0 / (f64::from(self.magnets) * self.stuck_timeout_s.min(crate::estimator::DEFAULT_TIMEOUT_S))
    }
}

/// Estimator + [`Pi`] + [`SetpointSource`] + safe state, as an ECU would run it.
///
/// Each [`Controller::step`]: the frame's edges go to the estimator (edges beyond the 16 captured ones are
/// reported to it as lost and flagged [`flags::EDGE_REJECTED`]), the setpoint is computed, then
/// - in the safe state the valve command is 0 until [`BuiltinController::clear_fault`] or
///   [`BuiltinController::reset`];
/// - a setpoint under `min_rpm` commands 0 and empties the integrator (the chain stops at headlands);
/// - otherwise the PI loop runs on the estimate; while there is no measurement (estimate 0 before the first
///   two edges of a start or after the estimator's timeout, or an estimate lowered by the silence since the last
///   edge, [`SpeedEstimator::bounded_by_silence`]) only the feedforward acts and the integrator holds.
///
/// The safe state ([`flags::SAFE_STATE`] | [`flags::SENSOR_FAULT`]) latches when the command was above
/// `open_valve_threshold` and no edge came for `stuck_timeout_s`, or when a speed of at least `min_rpm` was
/// demanded and the estimate stayed exactly 0 for `stuck_timeout_s`: a stuck Hall sensor never runs the
/// chain away.
#[derive(Clone, Debug)]
pub struct BuiltinController {
    cfg: BuiltinConfig,
    estimator: AnyEstimator,
    pi: Pi,
    /// Time with the valve open and no edge, ns.
    open_without_edge_ns: u64,
    /// Time with a speed demanded and a zero estimate, ns.
    demanded_at_zero_ns: u64,
    latched: bool,
    last_command: f64,
    telemetry: Telemetry,
}

impl BuiltinController {
    /// A controller with `cfg` and the default estimator of `cfg.estimator` (timer 1 MHz until a frame tells
    /// otherwise).
    pub fn new(cfg: BuiltinConfig) -> Self {
        let period_s = cfg.period_ns as f64 * 1e-9;
        let mut estimator = cfg.estimator.build(cfg.magnets, crate::estimator::DEFAULT_TIMER_HZ, period_s);
        if let AnyEstimator::Robust(r) = &mut estimator {
            *r = Robust::new(RobustConfig { average_revolution: cfg.average_revolution, ..*r.config() });
        }
        Self::with_estimator(cfg, estimator)
    }

    /// A controller with `cfg` and an estimator configured by the caller (`cfg.estimator` is then ignored).
    pub fn with_estimator(cfg: BuiltinConfig, estimator: AnyEstimator) -> Self {
        Self {
            cfg,
            estimator,
            pi: Pi::new(cfg.pi),
            open_without_edge_ns: 0,
            demanded_at_zero_ns: 0,
            latched: false,
            last_command: 0.0,
            telemetry: Telemetry::default(),
        }
    }

    /// Its configuration.
    pub fn config(&self) -> &BuiltinConfig {
        &self.cfg
    }

    /// The estimator (e.g. for its [`SpeedEstimator::rejected_edges`] count).
    pub fn estimator(&self) -> &AnyEstimator {
        &self.estimator
    }

    /// The PI loop.
    pub fn pi(&self) -> &Pi {
        &self.pi
    }

    /// Whether the safe state is latched.
    pub fn in_safe_state(&self) -> bool {
        self.latched
    }

    /// Replace the setpoint source (e.g. a new planting rate from the HMI).
    pub fn set_setpoint(&mut self, source: SetpointSource) {
        self.cfg.setpoint = source;
    }

    /// Leave the safe state explicitly (the operator has checked the sensor): the PI loop and the fault timers
    /// start afresh; the estimator keeps its state.
    pub fn clear_fault(&mut self) {
        self.latched = false;
        self.pi.reset();
        self.open_without_edge_ns = 0;
        self.demanded_at_zero_ns = 0;
        self.last_command = 0.0;
    }

    /// Back to the state after construction (estimator, PI loop, fault, telemetry).
    pub fn reset(&mut self) {
        self.estimator.reset();
        self.clear_fault();
        self.telemetry = Telemetry::default();
    }
}

impl Controller for BuiltinController {
    fn period_ns(&self) -> u64 {
        self.cfg.period_ns
    }

    fn step(&mut self, frame: &SensorFrame) -> ActuatorFrame {
        let period_ns = if frame.period_ns > 0 { frame.period_ns } else { self.cfg.period_ns };
        let dt = period_ns as f64 * 1e-9;
        if frame.timer_hz > 0 {
            self.estimator.set_timer_hz(frame.timer_hz);
        }
        let rejected_before = self.estimator.rejected_edges();
        for &tick in frame.captured_edges() {
            self.estimator.on_edge(tick);
        }
        self.estimator.on_lost_edges(frame.lost_edges());
        let estimate = self.estimator.update(frame.timer_now);
        let mut out_flags = 0;
        if frame.lost_edges() > 0 || self.estimator.rejected_edges() != rejected_before {
            out_flags |= flags::EDGE_REJECTED;
        }
        let setpoint = self.cfg.setpoint.setpoint_rpm(frame);
        let demanded = setpoint >= self.cfg.min_rpm;

        // Stuck-sensor rules, on the command that was applied during this period; times in whole ns.
        if frame.edge_count > 0 || self.last_command <= self.cfg.open_valve_threshold {
            self.open_without_edge_ns = 0;
        } else {
            self.open_without_edge_ns += period_ns;
        }
        if demanded && estimate == 0.0 && !self.latched {
            self.demanded_at_zero_ns += period_ns;
        } else {
            self.demanded_at_zero_ns = 0;
        }
        let was_latched = self.latched;
        if self.latched && !demanded && self.cfg.rearm_when_off {
            self.clear_fault();
        }
        let timeout_ns = (self.cfg.stuck_timeout_s * 1e9) as u64;
        if self.open_without_edge_ns >= timeout_ns || self.demanded_at_zero_ns >= timeout_ns {
            self.latched = true;
        }

        let command = if self.latched || !demanded {
            self.pi.reset();
            0.0
        } else {
            // No measurement (no speed yet, or only the silence bound of a late edge): feedforward only, the
            // integrator held, so that a start does not wind up before its first two edges and a silent
            // sensor cannot open the valve.
            let measured = estimate > 0.0 && !self.estimator.bounded_by_silence();
            let u = if measured {
                self.pi.step(setpoint, estimate, dt)
            } else {
                self.pi.step_without_measurement(setpoint, dt)
            };
            if self.pi.saturated() {
                out_flags |= flags::SATURATED;
            }
            u
        };
        if self.latched || was_latched {
            out_flags |= flags::SAFE_STATE | flags::SENSOR_FAULT;
        }
        self.last_command = command;
        self.telemetry = Telemetry {
            setpoint_rpm: if self.latched || !demanded { 0.0 } else { self.pi.ramped_setpoint() as f32 },
            estimated_rpm: estimate as f32,
            valve_command: command as f32,
            flags: out_flags,
        };
        ActuatorFrame { sensor_seq: frame.seq, valve_command: command as f32, controller_flags: out_flags }
    }

    fn telemetry(&self) -> Telemetry {
        self.telemetry
    }
}
