//! The speed loop's linearised model, to hold the simulated step responses against.
//!
//! Around a running operating point the plant is linear: the spool's first-order lag, the line's
//! compressibility and leakage, the motor's inertia with viscous friction (motor + chain) and the
//! pressure-proportional share of the Coulomb friction; the constant Coulomb torques are a constant
//! load. The controller is the discrete PI with feed-forward at its period, and the speed it sees is the
//! T-method's, behind the setpoint ramp limiter: the mean speed over the last edge period, i.e. the true speed delayed by half an edge
//! period (π/(N ω)). Not in the model: stiction, the relief and the tank limit (pressure ≥ 0), the
//! estimator's start-up (no estimate before the second edge) and the edge quantisation.

use crate::config::TwinConfig;
use crate::cosim::DriveSample;
use std::f64::consts::PI;

/// Rise time, overshoot and settling time of a step response.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct StepMetrics {
    /// 10 → 90 % rise time (s).
    pub rise_time_s: f64,
    /// Overshoot beyond the new value, as a fraction of the step (0 = none).
    pub overshoot: f64,
    /// Time after the step after which the response stays within ±2 % of the step (s).
    pub settling_time_s: f64,
}

/// The metrics of `(t (s), value)` samples after a step at `t0` (s) from `from` to `to`, over samples
/// before `t_end` (s).
pub fn step_metrics(samples: &[(f64, f64)], t0: f64, t_end: f64, from: f64, to: f64) -> StepMetrics {
    let span = to - from;
    let w: Vec<(f64, f64)> =
        samples.iter().filter(|s| s.0 >= t0 && s.0 < t_end).map(|&(t, y)| (t, (y - from) / span)).collect();
    let first = |level: f64| w.iter().find(|s| s.1 >= level).map_or(f64::NAN, |s| s.0);
    let peak = w.iter().map(|s| s.1).fold(f64::MIN, f64::max);
    let settle = w.iter().rev().find(|s| (s.1 - 1.0).abs() > 0.02).map_or(t0, |s| s.0);
    StepMetrics { rise_time_s: first(0.9) - first(0.1), overshoot: (peak - 1.0).max(0.0), settling_time_s: settle - t0 }
}

/// Metrics of the true wheel speed in drive samples.
pub fn drive_step_metrics(d: &[DriveSample], t0: f64, t_end: f64, from_rpm: f64, to_rpm: f64) -> StepMetrics {
    let s: Vec<(f64, f64)> = d.iter().map(|s| (s.t_s, s.true_rpm)).collect();
    step_metrics(&s, t0, t_end, from_rpm, to_rpm)
}

/// The linearised loop's response (true wheel speed, rpm, every control period) to a setpoint step
/// from `from_rpm` to `to_rpm` (at t = 0, starting in steady state at `from_rpm`), over `duration_s` (s).
pub fn predicted_step(cfg: &TwinConfig, from_rpm: f64, to_rpm: f64, duration_s: f64) -> Vec<(f64, f64)> {
    let p = &cfg.drive.plant;
    let c = &cfg.controller;
    let dr = p.displacement_m3_per_rad();
    let (tv, qmax, cl) =
        (p.valve_time_constant_s(), p.valve_max_flow_m3_s, p.leakage_m3_per_s_pa * cfg.drive.faults.leakage_factor);
    let (k_h, j) = (p.bulk_modulus_pa / p.line_volume_m3, p.inertia_kgm2);
    let b = p.viscous_nms_per_rad + p.chain_viscous_nms_per_rad;
    let t_const = p.coulomb_nm + p.chain_coulomb_nm;
    let torque_gain = dr * (1.0 - p.coulomb_per_pressure_nm);
    let to_w = 2.0 * PI / 60.0;
    let magnets = cfg.drive.hall.magnets as f64;

    // Steady state at `from`: ω0, p0 from the torque balance, q0 from the flow balance.
    let w0 = from_rpm * to_w;
    let p0 = (t_const + b * w0) / torque_gain;
    let q0 = dr * w0 + cl * p0;
    let (mut q, mut pr, mut w) = (q0, p0, w0);
    let tc = c.period_s;
    // The PI as the controller runs it, its integrator holding the steady command at `from`.
    let mut integ = q0 / qmax - c.feedforward_per_rpm * from_rpm;
    let h = 1e-5;
    let steps_per_period = (tc / h).round() as usize;
    let n_periods = (duration_s / tc).round() as usize;
    // Measurement delay: half an edge period at the target speed.
    let delay = if to_rpm > 0.0 { PI / (magnets * to_rpm * to_w) } else { 0.0 };
    let lag_steps = (delay / h).round() as usize;
    let mut hist = std::collections::VecDeque::from(vec![w0; lag_steps + 1]);
    let mut out = Vec::with_capacity(n_periods + 1);
    out.push((0.0, from_rpm));
    let mut r = from_rpm;
    for k in 0..n_periods {
        // The setpoint ramp limiter, as in the controller.
        r = if c.ramp_rpm_per_s > 0.0 {
            let dmax = c.ramp_rpm_per_s * tc;
            r + (to_rpm - r).clamp(-dmax, dmax)
        } else {
            to_rpm
        };
        let measured = hist.front().copied().unwrap_or(w) / to_w;
        let e = r - measured;
        let u = (c.feedforward_per_rpm * r + c.kp * e + integ).clamp(0.0, 1.0);
        integ += c.ki * e * tc;
        for _ in 0..steps_per_period {
            // Semi-implicit Euler with steps far below the 11 Hz hydraulic period.
            q += h * (u * qmax - q) / tv;
            pr += h * k_h * (q - dr * w - cl * pr);
            w += h * (torque_gain * pr - b * w - t_const) / j;
            hist.push_back(w);
            hist.pop_front();
        }
        out.push(((k + 1) as f64 * tc, w / to_w));
    }
    out
}
