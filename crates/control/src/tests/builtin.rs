use super::sim::Wheel;
use crate::builtin::*;
use crate::estimator::{EstimatorKind, SpeedEstimator};
use crate::pi::{PLANT_GAIN_RPM_PER_U, VALVE_TAU_S};
use crate::{Controller, SensorFrame, flags};

const P: f64 = 0.01;

/// The brief's plant (valve lag τ_v, wheel speed K × spool) driving a Hall wheel, one control period at a time.
struct Rig {
    wheel: Wheel,
    x: f64,
    u: f64,
    gain: f64,
    seq: u64,
    /// Edges are dropped (stuck sensor) while true.
    stuck: bool,
}

impl Rig {
    fn new() -> Self {
        let mut wheel = Wheel::new(12, 0.37, 17);
        wheel.jitter_s = 20e-6;
        Self { wheel, x: 0.0, u: 0.0, gain: PLANT_GAIN_RPM_PER_U, seq: 0, stuck: false }
    }
    fn speed(&self) -> f64 {
        self.gain * self.x
    }
    /// One period under the last command, then the controller's answer; returns the frame it saw.
    fn step(&mut self, c: &mut dyn Controller, edit: &dyn Fn(&mut SensorFrame)) -> SensorFrame {
        let (t0, x0, u, k) = (self.wheel.t, self.x, self.u, self.gain);
        let mut f = self.wheel.frame(self.seq, P, &|t| k * (u + (x0 - u) * libm::exp(-(t - t0) / VALVE_TAU_S)));
        self.x = u + (x0 - u) * libm::exp(-P / VALVE_TAU_S);
        if self.stuck {
            f.edge_count = 0;
        }
        edit(&mut f);
        let a = c.step(&f);
        assert_eq!(a.sensor_seq, self.seq);
        assert!((0.0..=1.0).contains(&a.valve_command));
        self.u = f64::from(a.valve_command);
        self.seq += 1;
        f
    }
}

fn fixed(rpm: f64, estimator: EstimatorKind) -> BuiltinController {
    BuiltinController::new(BuiltinConfig { setpoint: SetpointSource::Fixed(rpm), estimator, ..Default::default() })
}

/// The default controller (robust estimator) on the rig: starts 0 → 90 rpm with little overshoot and holds
/// 90 rpm within ±1 % (true and estimated speed), also with a missing magnet and with magnet spacing error.
#[test]
fn closed_loop_holds_90_rpm() {
    for fault in 0..3 {
        let mut c = fixed(90.0, EstimatorKind::Robust);
        let mut rig = Rig::new();
        match fault {
            1 => rig.wheel.missing = Some(4),
            2 => rig.wheel.spacing.iter_mut().take(12).step_by(2).for_each(|s| *s = 0.02),
            _ => {}
        }
        let mut peak = 0.0_f64;
        for k in 0..600 {
            rig.step(&mut c, &|_| {});
            peak = peak.max(rig.speed());
            let tel = c.telemetry();
            assert_eq!(tel.flags & (flags::SAFE_STATE | flags::SENSOR_FAULT), 0);
            if k > 200 {
                assert!((rig.speed() - 90.0).abs() < 0.9, "fault {fault} at {k}: {}", rig.speed());
                let est_tol = if fault == 2 { 2.5 } else { 0.9 };
                assert!((f64::from(tel.estimated_rpm) - 90.0).abs() < est_tol, "fault {fault}: {tel:?}");
                assert_eq!(tel.setpoint_rpm, 90.0);
            }
        }
        assert!(peak < 99.0, "fault {fault}: overshoot to {peak}");
        if fault == 1 {
            assert!(c.estimator().rejected_edges() >= 8);
        }
    }
}

/// A Hall sensor that sticks while the chain runs: the controller goes to the safe state about one stuck
/// timeout later, commands 0, stays there when edges come back, and runs again only after `clear_fault`.
#[test]
fn stuck_sensor_ends_in_safe_state() {
    let mut c = fixed(90.0, EstimatorKind::Robust);
    let mut rig = Rig::new();
    let mut tripped = None;
    for k in 0..1000 {
        let t = (k + 1) as f64 * P;
        rig.stuck = (3.0..6.0).contains(&t);
        rig.step(&mut c, &|_| {});
        let tel = c.telemetry();
        if tel.flags & flags::SAFE_STATE != 0 {
            assert_ne!(tel.flags & flags::SENSOR_FAULT, 0);
            assert_eq!((tel.valve_command, tel.setpoint_rpm), (0.0, 0.0));
            tripped.get_or_insert(t);
        } else if t > 2.0 {
            // The fading estimate is only a bound, not a measurement: the valve holds, the speed with it.
            assert!((rig.speed() - 90.0).abs() < 0.9, "no runaway: {} at {t}", rig.speed());
        }
    }
    let tripped = tripped.expect("safe state");
    assert!((3.9..4.1).contains(&tripped), "tripped at {tripped}");
    assert!(c.in_safe_state() && rig.speed() < 1e-3);
    c.clear_fault();
    for _ in 0..300 {
        rig.step(&mut c, &|_| {});
    }
    assert!(!c.in_safe_state() && (rig.speed() - 90.0).abs() < 0.9, "{}", rig.speed());
}

/// No edge ever (sensor dead before the start): the valve never opens beyond the feedforward and the safe
/// state latches after the stuck timeout.
#[test]
fn dead_sensor_at_start_never_runs_away() {
    for kind in [EstimatorKind::T, EstimatorKind::M, EstimatorKind::Mt, EstimatorKind::Robust] {
        let mut c = fixed(90.0, kind);
        let mut rig = Rig::new();
        rig.stuck = true;
        for k in 0..300 {
            rig.step(&mut c, &|_| {});
            let t = (k + 1) as f64 * P;
            assert!(c.telemetry().valve_command <= 0.45 + 1e-6, "{kind:?}: {:?}", c.telemetry());
            assert_eq!(c.in_safe_state(), t > 1.0 - 1e-9, "{kind:?} at {t}");
        }
        c.reset();
        assert!(!c.in_safe_state() && c.telemetry() == Default::default());
    }
}

/// A setpoint under `min_rpm` (a headland) commands 0 at once and empties the integrator; the frame's
/// setpoint is followed when the source is `Frame`.
#[test]
fn headland_stop_and_frame_setpoint() {
    let mut c = BuiltinController::new(BuiltinConfig::default());
    let mut rig = Rig::new();
    for k in 0..600 {
        let sp = if k < 300 { 90.0 } else { 1.5 };
        rig.step(&mut c, &|f| f.setpoint_rpm = sp);
        let tel = c.telemetry();
        if k < 300 && k > 200 {
            assert!((rig.speed() - 90.0).abs() < 0.9);
        }
        if k >= 300 {
            assert_eq!((tel.valve_command, tel.setpoint_rpm, c.pi().integral()), (0.0, 0.0, 0.0));
            assert!(!c.in_safe_state(), "a stop is no fault");
        }
    }
    assert!(rig.speed() < 1e-3);
}

#[test]
fn planting_rate_setpoint() {
    // 4 billets/m at 1.8 m/s, 1.3 billets per bar, 11/4 = 2.75 bars per revolution.
    let expected: f64 = 60.0 * (4.0 * 1.8 / 1.3) / 2.75;
    assert!((expected - 120.839).abs() < 1e-3);
    assert!((planting_rate_rpm(4.0, 1.8, 1.3, 2.75) - expected).abs() < 1e-12);
    let frame = SensorFrame { ground_speed_mps: 1.8, setpoint_rpm: 33.0, ..Default::default() };
    assert!((SetpointSource::planting_rate(4.0).setpoint_rpm(&frame) - expected).abs() < 1e-4);
    assert_eq!(SetpointSource::Frame.setpoint_rpm(&frame), 33.0);
    assert_eq!(SetpointSource::Fixed(f64::NAN).setpoint_rpm(&frame), 0.0);
    let reversing = SensorFrame { ground_speed_mps: -1.0, ..frame };
    assert_eq!(SetpointSource::planting_rate(4.0).setpoint_rpm(&reversing), 0.0);
    assert_eq!(planting_rate_rpm(4.0, 1.8, 0.0, 2.75), 0.0);

    // In the loop: the chain follows the ground speed.
    let cfg = BuiltinConfig { setpoint: SetpointSource::planting_rate(4.0), ..Default::default() };
    let mut c = BuiltinController::new(cfg);
    let mut rig = Rig::new();
    for _ in 0..400 {
        rig.step(&mut c, &|f| f.ground_speed_mps = 1.8);
    }
    assert!((rig.speed() - expected).abs() < 0.01 * expected, "{}", rig.speed());
}

#[test]
fn flags_for_saturation_and_rejected_edges() {
    // 300 rpm is beyond the valve (200 rpm at u = 1).
    let mut c = fixed(300.0, EstimatorKind::Robust);
    let mut rig = Rig::new();
    for _ in 0..200 {
        rig.step(&mut c, &|_| {});
    }
    assert_eq!(c.telemetry().flags, flags::SATURATED);
    assert_eq!(c.telemetry().valve_command, 1.0);

    // A double pulse, and a frame with more edges than captures.
    let mut c = fixed(90.0, EstimatorKind::Robust);
    let mut rig = Rig::new();
    rig.wheel.double_every = 25;
    rig.wheel.double_delay_s = 2e-3;
    let mut marked = 0;
    for _ in 0..500 {
        rig.step(&mut c, &|_| {});
        marked += usize::from(c.telemetry().flags & flags::EDGE_REJECTED != 0);
    }
    let rejected = c.estimator().rejected_edges() as usize;
    assert!(rejected >= 3 && marked == rejected, "{marked} flagged, {rejected} rejected");
    assert!((rig.speed() - 90.0).abs() < 0.9);
    let a = c.step(&SensorFrame { edge_count: 20, timer_hz: 1_000_000, ..Default::default() });
    assert_ne!(a.controller_flags & flags::EDGE_REJECTED, 0);
}

#[test]
fn timer_and_config_helpers() {
    assert_eq!(SensorFrame::timer_now_from_sim_time(0, 1_000_000), 0);
    assert_eq!(SensorFrame::timer_now_from_sim_time(1_234_567_891, 1_000_000), 1_234_567);
    // 4295 s at 1 MHz: 4 295 000 000 ticks, wrapped past 2^32.
    assert_eq!(SensorFrame::timer_now_from_sim_time(4_295_000_000_000, 1_000_000), 32_704);
    assert_eq!(
        SensorFrame::timer_now_from_sim_time(u64::MAX, u32::MAX),
        (u128::from(u64::MAX) * u128::from(u32::MAX) / 1_000_000_000) as u32
    );
    let cfg = BuiltinConfig::default();
    assert!((cfg.lowest_supported_rpm() - 10.0).abs() < 1e-12);
    let c = BuiltinController::new(cfg);
    assert_eq!(c.period_ns(), 10_000_000);
    let frame = SensorFrame { edge_count: 18, ..Default::default() };
    assert_eq!((frame.captured_edges().len(), frame.lost_edges()), (16, 2));
}

/// Each timing estimator holds 90 rpm on a healthy sensor; with a missing magnet the naive T-method and the
/// M/T method feed the loop a dip once per revolution and the speed swings (over ±5 rpm), the robust estimator
/// does not. (The M-method, 10 rpm steps over 0.5 s, limit-cycles in this loop: it is for display.)
#[test]
fn missing_magnet_in_the_loop() {
    for kind in [EstimatorKind::T, EstimatorKind::Mt, EstimatorKind::Robust] {
        for missing in [None, Some(3)] {
            let mut c = fixed(90.0, kind);
            let mut rig = Rig::new();
            rig.wheel.missing = missing;
            let mut dev = 0.0_f64;
            for k in 0..600 {
                rig.step(&mut c, &|_| {});
                if k > 300 {
                    dev = dev.max((rig.speed() - 90.0).abs());
                }
            }
            if missing.is_none() || kind == EstimatorKind::Robust {
                assert!(dev < 0.1, "{kind:?} {missing:?}: ±{dev}");
            } else {
                assert!(dev > 5.0, "{kind:?} {missing:?}: ±{dev}");
            }
        }
    }
}

/// A ramped start (45 rpm/s to 90 rpm) passes the low speeds without a false safe state and follows the ramp.
/// The estimate lags by one to one and a half edge periods (0.3 s at 20 rpm, 0.08 s at 60 rpm), so the chain
/// runs ahead of the ramp: up to ~13 rpm around 20–40 rpm, ~4 rpm later, none once at 90 rpm.
#[test]
fn ramped_start_follows_the_ramp() {
    let pi = crate::pi::PiConfig { ramp_rpm_per_s: 45.0, ..Default::default() };
    let mut c =
        BuiltinController::new(BuiltinConfig { setpoint: SetpointSource::Fixed(90.0), pi, ..Default::default() });
    let mut rig = Rig::new();
    for k in 0..400 {
        rig.step(&mut c, &|_| {});
        let t = (k + 1) as f64 * P;
        let ramp = (45.0 * t).min(90.0);
        assert!(!c.in_safe_state(), "tripped at {t}");
        assert!((f64::from(c.telemetry().setpoint_rpm) - ramp).abs() < 1e-3);
        let tol = if t < 1.0 {
            15.0
        } else if t < 2.5 {
            5.0
        } else {
            0.9
        };
        assert!((rig.speed() - ramp).abs() < tol, "{t}: {}", rig.speed());
    }
}

/// Why the built-in controller does not average over a revolution by default: the half-revolution delay makes
/// the default loop oscillate, while the last-period estimate holds 90 rpm (see `missing_magnet_in_the_loop`).
#[test]
fn revolution_average_in_the_loop_oscillates() {
    let cfg = BuiltinConfig { setpoint: SetpointSource::Fixed(90.0), average_revolution: true, ..Default::default() };
    let mut c = BuiltinController::new(cfg);
    let mut rig = Rig::new();
    let (mut lo, mut hi) = (f64::MAX, 0.0_f64);
    for k in 0..800 {
        rig.step(&mut c, &|_| {});
        if k > 400 {
            lo = lo.min(rig.speed());
            hi = hi.max(rig.speed());
        }
    }
    assert!(hi - lo > 6.0, "{lo}..{hi}");
}

/// A latched safe state clears when the demand goes off (the implement is lifted at a headland) and trips
/// again on the next pass if the sensor is still silent; with `rearm_when_off = false` it stays latched.
#[test]
fn safe_state_rearms_when_the_demand_goes_off() {
    for rearm in [true, false] {
        let mut c = BuiltinController::new(BuiltinConfig { rearm_when_off: rearm, ..Default::default() });
        let frame = |seq: u64, sp: f32| SensorFrame {
            seq,
            period_ns: 10_000_000,
            timer_hz: 1_000_000,
            timer_now: (seq * 10_000) as u32,
            setpoint_rpm: sp,
            ..Default::default()
        };
        // 1.5 s demanded with no edge at all: latched.
        for k in 0..150 {
            c.step(&frame(k, 90.0));
        }
        assert!(c.in_safe_state());
        // The demand goes off for a moment.
        c.step(&frame(150, 0.0));
        assert_eq!(c.in_safe_state(), !rearm);
        // The next pass: the command opens again (feed-forward), then the silent sensor trips it again.
        let u = c.step(&frame(151, 90.0)).valve_command;
        assert_eq!(u > 0.0, rearm);
        for k in 152..300 {
            c.step(&frame(k, 90.0));
        }
        assert!(c.in_safe_state());
    }
}
