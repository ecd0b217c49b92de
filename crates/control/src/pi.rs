//! The PI speed loop: setpoint ramp, feedforward, output limits and anti-windup.
//!
//! # Tuning of the defaults
//!
//! From valve command u to wheel speed the plant is, to first order, a gain behind the valve spool's lag:
//! `K = Q_max / D = (10 L/min) / (50 cm³/rev) = 200 rpm` per unit command ([`PLANT_GAIN_RPM_PER_U`]) and
//! `τ_v = 1 / (2π · 5 Hz) = 31.8 ms` ([`VALVE_TAU_S`]). These defaults are tuned on that first-order model
//! alone. The full plant of `spec/drive.md` also has the line's resonance (oil compressibility against the
//! reflected inertia, `sqrt(β D_r² / (V J)) ≈ 71 rad/s` = 11 Hz, damping ratio ≈ 0.15), which a setpoint step
//! through the feedforward rings hard; the twin (`config/twin.toml`) therefore ships a gentler tuning for the
//! full plant: a 200 rpm/s setpoint ramp, `ki = 0.01`, `kp = 0.0003`, tracking gain 33 /s (see
//! `canetwin_twin::linear` for the linearised model that includes the line).
//! - `kp = ki · τ_v` puts the PI zero on the valve pole, so the open loop is `K ki / s` and the closed loop is
//!   first order with `τ = 1 / (K ki)` ([`predicted_first_order_tau_s`]).
//! - `ki = 0.03 /(rpm·s)` gives `τ ≈ 0.17 s` (a 10–90 % rise of 2.2 τ ≈ 0.37 s on load and sensor changes),
//!   slow enough for the Hall estimate (an edge every 56 ms at 90 rpm) and the 10 ms period; so `kp ≈ 0.00095`.
//! - The feedforward `1/K = 0.005` per rpm sets the valve to the open-loop value at once, so a setpoint step
//!   does not wait for the integrator: the step then rises with about the valve lag
//!   ([`predicted_step_response`] gives the linear model's figures: at the defaults a 10–90 % rise of 45 ms, an
//!   overshoot of 9 % and a 2 % settling time of 0.41 s; without feedforward 0.37 s, none and 0.65 s).
//! - Back-calculation with a tracking gain `1/T_i = ki / kp = 1/τ_v ≈ 31 /s` (Åström's `T_t ≈ T_i` for a PI).

use core::f64::consts::PI;

/// Steady-state gain from valve command to wheel speed, rpm per unit command: `Q_max / D = 10 L/min / 50 cm³`.
pub const PLANT_GAIN_RPM_PER_U: f64 = 200.0;

/// Time constant of the valve spool in s: `1 / (2π · 5 Hz)` ≈ 31.8 ms.
pub const VALVE_TAU_S: f64 = 1.0 / (2.0 * PI * 5.0);

/// Anti-windup: what the integrator does while the output is at a limit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AntiWindup {
    /// Nothing: the integrator winds up (for comparison; do not use on a machine).
    None,
    /// Conditional integration: the integrator holds while the output is saturated and the error would drive
    /// it further into the limit.
    Clamping,
    /// Back-calculation: the integrator also integrates `tracking_gain_per_s · (u_limited − u_unlimited)`, which
    /// pulls it back to the limit with the time constant `1 / tracking_gain_per_s` (s).
    BackCalculation {
        /// Tracking gain in 1/s (default `1/τ_v ≈ 31 /s`).
        tracking_gain_per_s: f64,
    },
}

/// Configuration of the [`Pi`] controller; the output is a valve command (fraction of full flow).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PiConfig {
    /// Proportional gain, valve fraction per rpm (default `ki · τ_v` ≈ 0.000955).
    pub kp: f64,
    /// Integral gain, valve fraction per rpm·s (default 0.03).
    pub ki: f64,
    /// Lower output limit, valve fraction (default 0).
    pub u_min: f64,
    /// Upper output limit, valve fraction (default 1).
    pub u_max: f64,
    /// Largest setpoint change in rpm/s (0 = no limit; default 0).
    pub ramp_rpm_per_s: f64,
    /// Anti-windup scheme (default back-calculation with `1/τ_v`).
    pub anti_windup: AntiWindup,
    /// Feedforward, valve fraction per rpm of the (ramped) setpoint (default `1/K` = 0.005).
    pub feedforward_per_rpm: f64,
}

impl Default for PiConfig {
    fn default() -> Self {
        let ki = 0.03;
        let kp = ki * VALVE_TAU_S;
        Self {
            kp,
            ki,
            u_min: 0.0,
            u_max: 1.0,
            ramp_rpm_per_s: 0.0,
            anti_windup: AntiWindup::BackCalculation { tracking_gain_per_s: ki / kp },
            feedforward_per_rpm: 1.0 / PLANT_GAIN_RPM_PER_U,
        }
    }
}

/// PI speed controller with feedforward, a setpoint ramp, output limits and anti-windup (forward Euler: the
/// output uses the integrator of the previous period, then the integrator advances).
#[derive(Clone, Debug)]
pub struct Pi {
    cfg: PiConfig,
    /// Integral term, valve fraction.
    integral: f64,
    /// Setpoint after the ramp limiter in rpm; `None` after a reset (the ramp then starts at the measurement).
    ramped: Option<f64>,
    output: f64,
    saturated: bool,
}

impl Pi {
    /// A controller with `cfg`, integrator empty.
    pub fn new(cfg: PiConfig) -> Self {
        Self { cfg, integral: 0.0, ramped: None, output: 0.0, saturated: false }
    }

    /// Its configuration.
    pub fn config(&self) -> &PiConfig {
        &self.cfg
    }

    /// One control period of `dt_s` (s): setpoint and measured speed in rpm in, the valve command
    /// (fraction, within `u_min..=u_max`) out. The setpoint first passes the ramp limiter, which starts from the
    /// measured speed after a reset (bumpless start).
    pub fn step(&mut self, setpoint_rpm: f64, measured_rpm: f64, dt_s: f64) -> f64 {
        let r = self.ramp(setpoint_rpm, measured_rpm, dt_s);
        let c = self.cfg;
        let e = r - measured_rpm;
        let raw = c.feedforward_per_rpm * r + c.kp * e + self.integral;
        let u = self.limit(raw);
        self.integral += dt_s
            * match c.anti_windup {
                AntiWindup::None => c.ki * e,
                AntiWindup::Clamping if (raw > c.u_max && e > 0.0) || (raw < c.u_min && e < 0.0) => 0.0,
                AntiWindup::Clamping => c.ki * e,
                AntiWindup::BackCalculation { tracking_gain_per_s } => c.ki * e + tracking_gain_per_s * (u - raw),
            };
        u
    }

    /// One control period without a trustworthy speed measurement (no speed yet before the first two Hall
    /// edges of a start, or only an upper bound from the silence since the last edge): the output is the
    /// feedforward of the ramped setpoint plus the integral as it is, which is neither advanced nor driven by a
    /// guessed error. The ramp starts from 0 after a reset.
    pub fn step_without_measurement(&mut self, setpoint_rpm: f64, dt_s: f64) -> f64 {
        let r = self.ramp(setpoint_rpm, 0.0, dt_s);
        self.limit(self.cfg.feedforward_per_rpm * r + self.integral)
    }

    /// The setpoint after the ramp limiter, from `from_rpm` after a reset.
    fn ramp(&mut self, setpoint_rpm: f64, from_rpm: f64, dt_s: f64) -> f64 {
        let rate = self.cfg.ramp_rpm_per_s;
        let r = if rate > 0.0 {
            let prev = self.ramped.unwrap_or(from_rpm);
            prev + (setpoint_rpm - prev).clamp(-rate * dt_s, rate * dt_s)
        } else {
            setpoint_rpm
        };
        self.ramped = Some(r);
        r
    }

    /// Clamp to the output limits, record the output and whether it saturated.
    fn limit(&mut self, raw: f64) -> f64 {
        let u = raw.clamp(self.cfg.u_min, self.cfg.u_max);
        self.saturated = raw != u;
        self.output = u;
        u
    }

    /// Empty the integrator and restart the ramp from the next measurement.
    pub fn reset(&mut self) {
        *self = Self::new(self.cfg);
    }

    /// The setpoint after the ramp limiter of the last step, rpm (0 before the first).
    pub fn ramped_setpoint(&self) -> f64 {
        self.ramped.unwrap_or(0.0)
    }

    /// The integral term, valve fraction.
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// The last output, valve fraction.
    pub fn output(&self) -> f64 {
        self.output
    }

    /// Whether the last output was at a limit.
    pub fn saturated(&self) -> bool {
        self.saturated
    }
}

/// Closed-loop time constant in s of the linear loop when the PI zero cancels the valve pole (`kp = ki τ_v`):
/// the open loop is `K ki / s`, so `τ = 1 / (K ki)` for a plant of `plant_gain_rpm_per_u` rpm per unit command
/// (0.167 s at the defaults). It is the setpoint step response without feedforward and the recovery from a load
/// or sensor disturbance; infinite if `ki ≤ 0`.
pub fn predicted_first_order_tau_s(plant_gain_rpm_per_u: f64, cfg: &PiConfig) -> f64 {
    let g = plant_gain_rpm_per_u * cfg.ki;
    if g > 0.0 { 1.0 / g } else { f64::INFINITY }
}

/// Step response of the linear loop predicted by [`predicted_step_response`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepPrediction {
    /// 10 → 90 % rise time in s.
    pub rise_time_s: f64,
    /// Overshoot as a fraction of the step (0 = none).
    pub overshoot: f64,
    /// Time in s after which the response stays within ±2 % of the step.
    pub settling_time_s: f64,
}

/// Unit-step response of the continuous linear loop: PI with feedforward (`cfg`, no ramp, no limits) on a plant
/// `K / (τ_v s + 1)` with `K = plant_gain_rpm_per_u` (rpm per unit command) and `τ_v = valve_tau_s` (s, > 0).
/// Integrated with RK4 (200 000 steps over 20 times the slowest time constant); the linearised model's
/// prediction to hold a simulated or measured step response against.
pub fn predicted_step_response(plant_gain_rpm_per_u: f64, valve_tau_s: f64, cfg: &PiConfig) -> StepPrediction {
    const STEPS: usize = 200_000;
    let (k, tv) = (plant_gain_rpm_per_u, valve_tau_s.max(1e-6));
    let t_end = 20.0 * tv.max(predicted_first_order_tau_s(k, cfg).min(100.0));
    let h = t_end / STEPS as f64;
    // State: valve position x (fraction), integral i (fraction); the speed is y = K x for a unit setpoint.
    let deriv = |x: f64, i: f64| {
        let e = 1.0 - k * x;
        ((cfg.feedforward_per_rpm + cfg.kp * e + i - x) / tv, cfg.ki * e)
    };
    let (mut x, mut i, mut y_prev) = (0.0_f64, 0.0_f64, 0.0_f64);
    let (mut t10, mut t90, mut peak, mut settle) = (None, None, 0.0_f64, 0.0);
    for s in 1..=STEPS {
        let (k1x, k1i) = deriv(x, i);
        let (k2x, k2i) = deriv(x + 0.5 * h * k1x, i + 0.5 * h * k1i);
        let (k3x, k3i) = deriv(x + 0.5 * h * k2x, i + 0.5 * h * k2i);
        let (k4x, k4i) = deriv(x + h * k3x, i + h * k3i);
        x += h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
        i += h / 6.0 * (k1i + 2.0 * k2i + 2.0 * k3i + k4i);
        let (t, y) = (s as f64 * h, k * x);
        let cross = |level: f64| t - h * (y - level) / (y - y_prev);
        if t10.is_none() && y >= 0.1 {
            t10 = Some(cross(0.1));
        }
        if t90.is_none() && y >= 0.9 {
            t90 = Some(cross(0.9));
        }
        peak = peak.max(y);
        if (y - 1.0).abs() > 0.02 {
            settle = t;
        }
        y_prev = y;
    }
    StepPrediction {
        rise_time_s: match (t10, t90) {
            (Some(a), Some(b)) => b - a,
            _ => f64::INFINITY,
        },
        overshoot: (peak - 1.0).max(0.0),
        settling_time_s: settle,
    }
}
