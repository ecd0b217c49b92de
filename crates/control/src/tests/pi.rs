use crate::pi::*;

const DT: f64 = 0.01; // control period, s

/// The brief's linear plant: valve spool lag τ_v, wheel speed K × spool position; the speed is held at 0 while
/// `blocked(t)` (a jammed chain or a lost supply). Exact discretisation over each control period.
struct Plant {
    x: f64,
    gain: f64,
}

impl Plant {
    fn speed(&self) -> f64 {
        self.gain * self.x
    }
    fn advance(&mut self, u: f64, dt: f64) {
        self.x = u + (self.x - u) * libm::exp(-dt / VALVE_TAU_S);
    }
}

#[test]
fn defaults_follow_the_tuning_rule() {
    let c = PiConfig::default();
    assert!((c.ki - 0.03).abs() < 1e-12);
    assert!((c.kp - 0.03 / (2.0 * core::f64::consts::PI * 5.0)).abs() < 1e-12 && (c.kp - 0.000955).abs() < 1e-6);
    assert!((c.feedforward_per_rpm - 0.005).abs() < 1e-12);
    assert_eq!((c.u_min, c.u_max, c.ramp_rpm_per_s), (0.0, 1.0, 0.0));
    let AntiWindup::BackCalculation { tracking_gain_per_s } = c.anti_windup else { panic!() };
    assert!((tracking_gain_per_s - 1.0 / VALVE_TAU_S).abs() < 1e-9);
    assert!((predicted_first_order_tau_s(PLANT_GAIN_RPM_PER_U, &c) - 1.0 / 6.0).abs() < 1e-12);
}

/// Without feedforward the zero cancels the valve pole: the linear prediction is first order, rise 2.2 τ.
#[test]
fn prediction_is_first_order_without_feedforward() {
    let c = PiConfig { feedforward_per_rpm: 0.0, ..Default::default() };
    let tau = predicted_first_order_tau_s(PLANT_GAIN_RPM_PER_U, &c);
    let p = predicted_step_response(PLANT_GAIN_RPM_PER_U, VALVE_TAU_S, &c);
    assert!((p.rise_time_s / (tau * libm::log(9.0)) - 1.0).abs() < 1e-3, "{p:?}");
    assert!(p.overshoot < 1e-6);
    assert!((p.settling_time_s / (tau * libm::log(50.0)) - 1.0).abs() < 1e-2, "{p:?}");
    // With the feedforward the step no longer waits for the integrator.
    let ff = predicted_step_response(PLANT_GAIN_RPM_PER_U, VALVE_TAU_S, &PiConfig::default());
    assert!(ff.rise_time_s < 0.5 * p.rise_time_s, "{ff:?}");
}

/// Closed loop on the discrete plant, 0 → 90 rpm: the 10–90 % rise time matches the linear prediction within
/// 25 % (with and without feedforward), and the speed settles at 90 rpm.
#[test]
fn closed_loop_rise_time_matches_prediction() {
    for ff in [0.0, 1.0 / PLANT_GAIN_RPM_PER_U] {
        let c = PiConfig { feedforward_per_rpm: ff, ..Default::default() };
        let (mut pi, mut plant) = (Pi::new(c), Plant { x: 0.0, gain: PLANT_GAIN_RPM_PER_U });
        let (mut t10, mut t90) = (None, None);
        for k in 0..300 {
            let u = pi.step(90.0, plant.speed(), DT);
            plant.advance(u, DT);
            let (t, y) = ((k + 1) as f64 * DT, plant.speed());
            if t10.is_none() && y >= 9.0 {
                t10 = Some(t);
            }
            if t90.is_none() && y >= 81.0 {
                t90 = Some(t);
            }
        }
        let rise = t90.unwrap() - t10.unwrap();
        let predicted = predicted_step_response(PLANT_GAIN_RPM_PER_U, VALVE_TAU_S, &c).rise_time_s;
        assert!((rise / predicted - 1.0).abs() < 0.25, "ff {ff}: rise {rise} s, predicted {predicted} s");
        if ff == 0.0 {
            let first_order = 2.2 * predicted_first_order_tau_s(PLANT_GAIN_RPM_PER_U, &c);
            assert!((rise / first_order - 1.0).abs() < 0.25, "rise {rise} s vs 2.2 τ = {first_order} s");
        }
        assert!((plant.speed() - 90.0).abs() < 0.01, "{}", plant.speed());
    }
}

/// After the chain was held at 0 for 3 s with the valve saturated (a jam): the time in s the speed then spends
/// above 110 % of the 90 rpm setpoint, and the excess integrated over time (rpm·s). The peak itself is the full
/// valve flow (200 rpm) whatever the anti-windup: on this inertia-free plant the speed follows the valve in τ_v,
/// faster than any integrator can unwind.
fn overshoot_after_jam(anti_windup: AntiWindup) -> (f64, f64) {
    let mut pi = Pi::new(PiConfig { anti_windup, ..Default::default() });
    let mut plant = Plant { x: 0.0, gain: 0.0 };
    let (mut above_s, mut excess) = (0.0, 0.0);
    for k in 0..800 {
        let t = k as f64 * DT;
        plant.gain = if t < 3.0 { 0.0 } else { PLANT_GAIN_RPM_PER_U };
        let u = pi.step(90.0, plant.speed(), DT);
        assert!((0.0..=1.0).contains(&u));
        if t < 3.0 && t > 0.5 {
            assert!(pi.saturated());
        }
        plant.advance(u, DT);
        if plant.speed() > 99.0 {
            above_s += DT;
        }
        excess += (plant.speed() - 90.0).max(0.0) * DT;
    }
    assert!((plant.speed() - 90.0).abs() < 0.5, "{anti_windup:?}: {}", plant.speed());
    (above_s, excess)
}

#[test]
fn anti_windup_prevents_overshoot_after_saturation() {
    let none = overshoot_after_jam(AntiWindup::None);
    let clamp = overshoot_after_jam(AntiWindup::Clamping);
    let back = overshoot_after_jam(AntiWindup::BackCalculation { tracking_gain_per_s: 1.0 / VALVE_TAU_S });
    // Wound up, the integrator holds the valve fully open for seconds after the release.
    assert!(none.0 > 1.5, "none {none:?}");
    // With anti-windup the surge lasts a few tenths of a second (none: 2.7 s, 269 rpm·s; both schemes: 0.4 s,
    // 15–17 rpm·s).
    assert!(clamp.0 < 0.5 && back.0 < 0.5, "clamping {clamp:?}, back-calculation {back:?}");
    assert!(clamp.1 < none.1 / 10.0 && back.1 < none.1 / 10.0, "{none:?} {clamp:?} {back:?}");
}

#[test]
fn ramp_limits_the_setpoint() {
    let mut pi = Pi::new(PiConfig { ramp_rpm_per_s: 45.0, ..Default::default() });
    for k in 1..=300 {
        pi.step(90.0, 0.0, DT);
        let expected = (45.0 * k as f64 * DT).min(90.0);
        assert!((pi.ramped_setpoint() - expected).abs() < 1e-9, "{k}: {}", pi.ramped_setpoint());
    }
    // Down again at the same rate; after a reset the ramp starts from the measured speed.
    pi.step(0.0, 90.0, 1.0);
    assert!((pi.ramped_setpoint() - 45.0).abs() < 1e-9);
    pi.reset();
    pi.step(90.0, 60.0, 0.1);
    assert!((pi.ramped_setpoint() - 64.5).abs() < 1e-9);
    assert_eq!(Pi::new(PiConfig::default()).step(90.0, 0.0, DT), 0.45 + 90.0 * PiConfig::default().kp);
}

#[test]
fn output_limits_hold() {
    let mut pi = Pi::new(PiConfig { u_min: 0.1, u_max: 0.6, ..Default::default() });
    for k in 0..200 {
        let sp = if k < 100 { 500.0 } else { 0.0 };
        let u = pi.step(sp, 50.0, DT);
        assert!((0.1..=0.6).contains(&u) && pi.saturated() && pi.output() == u);
    }
}

#[test]
fn prediction_at_the_defaults() {
    let p = predicted_step_response(PLANT_GAIN_RPM_PER_U, VALVE_TAU_S, &PiConfig::default());
    assert!((p.rise_time_s - 0.045).abs() < 0.002 && (p.overshoot - 0.087).abs() < 0.005, "{p:?}");
    assert!((p.settling_time_s - 0.41).abs() < 0.01, "{p:?}");
}
