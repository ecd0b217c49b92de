//! The hydraulic plant: pressure-compensated proportional valve, the line between valve and motor, the
//! orbital motor with Stribeck friction and a stick state, the chain's friction and the sprocket's
//! kinematics (with optional chordal action); its faults; and the analytic steady state and linearised
//! mode used to check it.
//!
//! # Equations
//!
//! ```text
//! spool:   τ_v dq_v/dt = Q_cmd − q_v,  Q_cmd = u·Q_max (0 below the dead band; q_v frozen if stuck)
//! valve:   Q_in = q_v · clamp((p_s − p)/Δp_m, 0, 1)                (pressure compensator, margin Δp_m)
//! line:    dp/dt = (β/V)(Q_in − D_r ω − C p),  0 ≤ p ≤ p_relief     (ideal relief; tank check valve at 0)
//! wheel:   J dω/dt = D_r p − T_cm(p)·S(ω) − T_cc − (b + b_c) ω − r_eff·F
//!          T_cm(p) = T_c0 + c_f D_r p,  S(ω) = 1 + (k_b − 1) exp(−ω/ω_s)   (k_b: breakaway ratio)
//! stick:   at ω = 0 the wheel stays stuck while D_r p − r_eff F ≤ k_b T_cm(p) + T_cc; it only turns forward
//!          (ω ≥ 0): a net backward torque at rest keeps it stuck, and a backdriving load while moving
//!          decelerates it through zero into the stick state.
//! chain:   r_eff = dx/dθ = R_p cos φ (chordal action, φ = sawtooth of θ in ±π/z) or z·p/(2π) (uniform)
//! ```
//!
//! # Integrator
//!
//! Each caller step is split into `n = ⌈dt / 50 µs⌉` equal sub-steps. Per sub-step the spool lag is
//! advanced exactly (exponential), and the (p, ω) pair by the trapezoidal rule (Crank–Nicolson), solved by
//! Newton's method on the 2×2 system (exact in one iteration wherever the Stribeck term is negligible; the
//! compensator is piecewise linear in p). The constraints are enforced on the new point: a pressure above
//! the relief (or below tank) is pinned there and ω re-solved with p fixed, the excess flow going over the
//! relief; an ω that would cross zero is pinned at 0 (stick) and p re-solved. The derivative at the old
//! point is the constrained one (0 at a pinned bound), so a bound does not leak. θ advances by the
//! trapezoid of ω with compensated (Kahan) summation, so that hours at 10 rad/s keep it to ~1e-11 rad.
//!
//! The default hydraulic mode is ω_h = √(β D_r²/(V J)) = 71.2 rad/s (11.3 Hz), ζ ≈ 0.15; with
//! 50 µs sub-steps ω_h·h = 3.6e-3, so the trapezoid's phase error ((ω h)²/12 ≈ 1e-6) is negligible and,
//! being A-stable, the step stays stable for stiffer parameters too.
//!
//! Verification (tests in this module, measured values):
//! - against an explicit RK4 reference at 1 µs over 0.3 s of a 5 N·m load step (ring-down) and of a valve
//!   step 0.47 → 0.6: max |Δp| ≈ 1–2e-6 of the pressure swing, max |Δω| ≈ 2–4e-7 of ω, at caller steps of
//!   both 40 µs and 1 ms;
//! - from rest to steady state, 40 µs against 1 ms caller steps: |Δp| < 5e-6 of 0.4 MPa, |Δω| < 5e-7;
//! - the ring-down's frequency from the zero crossings of p: 11.17365 Hz against the linearised damped
//!   11.17366 Hz ([`natural_frequency_hz`]), half-period decay 0.61952 against exp(−πζ/√(1−ζ²)) = 0.61952;
//! - steady speed and pressure against [`steady_state`] (to < 1e-6), the relief stall, faults, chordal
//!   kinematics, stick and breakaway.

use crate::config::{DriveConfig, PlantFaults, PlantParams};
use std::f64::consts::PI;

/// Longest internal sub-step of [`Plant::step`] (s).
pub const MAX_SUBSTEP_S: f64 = 50e-6;

const NEWTON_MAX_ITER: usize = 30;

/// The hydraulic chain drive: valve, line, motor, chain; advanced by [`Plant::step`].
#[derive(Clone, Debug)]
pub struct Plant {
    params: PlantParams,
    faults: PlantFaults,
    /// D_r (m³/rad).
    d_r: f64,
    /// Leakage including the wear factor (m³/(s·Pa)).
    leak: f64,
    /// Spool flow q_v (m³/s).
    q_v: f64,
    /// Line pressure (Pa).
    p: f64,
    /// Wheel speed (rad/s), ≥ 0.
    omega: f64,
    /// Wheel angle (rad) and its Kahan compensation.
    theta: f64,
    theta_c: f64,
    stuck: bool,
    /// Last command (fraction of Q_max).
    u: f64,
    /// Last step's outputs.
    chain_friction: f64,
    load_torque: f64,
    relief_flow: f64,
}

/// Inputs held over one sub-step.
#[derive(Clone, Copy)]
struct Inputs {
    /// Spool flow at the end of the sub-step (m³/s).
    q: f64,
    /// Supply pressure (Pa).
    supply: f64,
    /// External torque r_eff·F (N·m).
    t_ext: f64,
}

impl Plant {
    /// A plant at rest: p = 0, ω = 0 (stuck), θ = 0, spool closed.
    pub fn new(params: PlantParams, faults: PlantFaults) -> Self {
        let d_r = params.displacement_m3_per_rad();
        let leak = params.leakage_m3_per_s_pa * faults.leakage_factor;
        Self {
            params,
            faults,
            d_r,
            leak,
            q_v: 0.0,
            p: 0.0,
            omega: 0.0,
            theta: 0.0,
            theta_c: 0.0,
            stuck: true,
            u: 0.0,
            chain_friction: 0.0,
            load_torque: 0.0,
            relief_flow: 0.0,
        }
    }

    /// A plant at rest from `[drive]`'s plant parameters and faults.
    pub fn from_config(config: &DriveConfig) -> Self {
        Self::new(config.plant.clone(), config.faults.clone())
    }

    /// Puts the plant (angle unchanged) in the analytic steady state ([`steady_state`]) for command
    /// `valve_command` (fraction of Q_max) and chain force `chain_force_n` (N) at the current lever, under
    /// the faults in effect at `t_s` (s).
    pub fn set_steady_state(&mut self, t_s: f64, valve_command: f64, chain_force_n: f64) {
        let u = self.command(valve_command);
        let eff = self.faults.effective_params(&self.params, t_s);
        let s = steady_state(&eff, u, self.lever_m() * chain_force_n);
        self.u = valve_command.clamp(0.0, 1.0);
        self.q_v = u * self.params.valve_max_flow_m3_s;
        self.p = s.pressure_pa;
        self.omega = s.omega_rad_s;
        self.stuck = s.stalled;
        self.relief_flow = s.relief_flow_m3_s;
        self.update_outputs(chain_force_n);
    }

    /// Advances the plant from `t_s` by `dt_s` (s) with valve command `valve_command` (fraction of Q_max,
    /// clamped to [0, 1]) and the chain force `chain_force_n` (N, along the chain, positive opposing the
    /// motion, e.g. the DEM's bar forces), both held over the step. Sub-steps of at most [`MAX_SUBSTEP_S`].
    pub fn step(&mut self, t_s: f64, dt_s: f64, valve_command: f64, chain_force_n: f64) {
        debug_assert!(dt_s >= 0.0 && chain_force_n.is_finite());
        self.u = valve_command.clamp(0.0, 1.0);
        let u = self.command(valve_command);
        // At rest with the valve shut, the line empty and nothing pushing: every derivative is exactly 0 and
        // the state stays as it is (a parked chain at a headland costs nothing to simulate).
        let quiescent = self.stuck
            && u == 0.0
            && self.q_v == 0.0
            && self.p == 0.0
            && !self.faults.valve_stuck(t_s)
            && chain_force_n.abs() * self.lever_m() < self.static_friction(0.0);
        if dt_s > 0.0 && !quiescent {
            let n = (dt_s / MAX_SUBSTEP_S).ceil().max(1.0);
            let h = dt_s / n;
            // The spool's decay over one sub-step, the same for all of them.
            let decay = (-h / self.params.valve_time_constant_s()).exp();
            for i in 0..n as usize {
                self.substep(t_s + i as f64 * h, h, decay, u, chain_force_n);
            }
        }
        self.update_outputs(chain_force_n);
    }

    /// The command after the spool's dead band: 0 below it, else the clamped command.
    fn command(&self, valve_command: f64) -> f64 {
        let u = valve_command.clamp(0.0, 1.0);
        if u < self.faults.valve_dead_band { 0.0 } else { u }
    }

    /// One sub-step of `h` (s); `decay` = exp(−h/τ_v), the spool's first-order lag over it.
    fn substep(&mut self, t: f64, h: f64, decay: f64, u: f64, force: f64) {
        let pr = &self.params;
        let q0 = self.q_v;
        if !self.faults.valve_stuck(t) {
            let target = u * pr.valve_max_flow_m3_s;
            self.q_v = target + (q0 - target) * decay;
            // A closing spool's exponential tail ends: below 1e-12 of the full flow it is shut.
            if target == 0.0 && self.q_v < 1e-12 * pr.valve_max_flow_m3_s {
                self.q_v = 0.0;
            }
        }
        let supply = if self.faults.supply_lost(t) { self.faults.supply_loss_pa } else { pr.supply_pa };
        let relief = pr.relief_pa;
        let t_ext = self.lever_at(self.theta + 0.5 * h * self.omega) * force;
        let inp = Inputs { q: self.q_v, supply, t_ext };
        let (p0, w0) = (self.p, self.omega);
        let mut dp0 = self.dp_dt(p0, w0, q0, supply).0;
        if (p0 >= relief && dp0 > 0.0) || (p0 <= 0.0 && dp0 < 0.0) {
            dp0 = 0.0;
        }
        let (p1, w1) = if self.stuck {
            let (p1, _) = self.solve_bounded(p0, 0.0, dp0, 0.0, h, inp, true);
            if self.d_r * p1 - t_ext > self.static_friction(p1) {
                self.stuck = false;
            }
            (p1, 0.0)
        } else {
            let dw0 = self.dw_dt(p0, w0, t_ext).0;
            let (p1, w1) = self.solve_bounded(p0, w0, dp0, dw0, h, inp, false);
            if w1 < 0.0 {
                self.stuck = true;
                (self.solve_bounded(p0, w0, dp0, dw0, h, inp, true).0, 0.0)
            } else {
                (p1, w1)
            }
        };
        self.relief_flow = if p1 >= relief {
            (self.inflow(self.q_v, supply, p1).0 - self.d_r * w1 - self.leak * p1).max(0.0)
        } else {
            0.0
        };
        // A stopped motor with a shut valve bleeds the line through the leakage exponentially (20 /s); below
        // 1 mPa (1e-10 of the working pressure) it is empty.
        self.p = if self.stuck && self.q_v == 0.0 && p1 < 1e-3 { 0.0 } else { p1 };
        self.omega = w1;
        // Kahan summation of θ.
        let y = 0.5 * h * (w0 + w1) - self.theta_c;
        let sum = self.theta + y;
        self.theta_c = (sum - self.theta) - y;
        self.theta = sum;
    }

    /// Trapezoidal step with ω pinned at 0 if `pin_w`, then with p pinned at the relief or tank if it went
    /// past one.
    fn solve_bounded(&self, p0: f64, w0: f64, dp0: f64, dw0: f64, h: f64, inp: Inputs, pin_w: bool) -> (f64, f64) {
        let (p1, w1) = self.solve(p0, w0, dp0, dw0, h, inp, None, pin_w);
        let bound = if p1 > self.params.relief_pa {
            self.params.relief_pa
        } else if p1 < 0.0 {
            0.0
        } else {
            return (p1, w1);
        };
        if pin_w { (bound, 0.0) } else { self.solve(p0, w0, dp0, dw0, h, inp, Some(bound), false) }
    }

    /// Newton on the trapezoidal residuals of (p, ω) with p optionally pinned at `pin_p` and ω at 0.
    fn solve(
        &self,
        p0: f64,
        w0: f64,
        dp0: f64,
        dw0: f64,
        h: f64,
        inp: Inputs,
        pin_p: Option<f64>,
        pin_w: bool,
    ) -> (f64, f64) {
        let mut p = pin_p.unwrap_or(p0 + h * dp0);
        let mut w = if pin_w { 0.0 } else { w0 + h * dw0 };
        if pin_p.is_some() && pin_w {
            return (p, w);
        }
        let hh = 0.5 * h;
        for _ in 0..NEWTON_MAX_ITER {
            let (fp, fpp, fpw) = self.dp_dt(p, w, inp.q, inp.supply);
            let (fw, fwp, fww) = self.dw_dt(p, w, inp.t_ext);
            let r1 = p - p0 - hh * (dp0 + fp);
            let r2 = w - w0 - hh * (dw0 + fw);
            let (a11, a12, a21, a22) = (1.0 - hh * fpp, -hh * fpw, -hh * fwp, 1.0 - hh * fww);
            let (dp, dw) = match (pin_p.is_some(), pin_w) {
                (false, false) => {
                    let det = a11 * a22 - a12 * a21;
                    ((r1 * a22 - a12 * r2) / det, (a11 * r2 - a21 * r1) / det)
                }
                (true, _) => (0.0, r2 / a22),
                (false, true) => (r1 / a11, 0.0),
            };
            p -= dp;
            w -= dw;
            if dp.abs() <= 1e-10 * p.abs().max(1e3) && dw.abs() <= 1e-12 * w.abs().max(1.0) {
                break;
            }
        }
        (p, w)
    }

    /// Valve flow Q_in(p) (m³/s) for spool flow `q` and supply `supply`, and its derivative in p.
    fn inflow(&self, q: f64, supply: f64, p: f64) -> (f64, f64) {
        let m = self.params.compensator_margin_pa;
        let x = (supply - p) / m;
        if x >= 1.0 {
            (q, 0.0)
        } else if x <= 0.0 {
            (0.0, 0.0)
        } else {
            (q * x, -q / m)
        }
    }

    /// dp/dt (Pa/s) and its partial derivatives in p and ω.
    fn dp_dt(&self, p: f64, w: f64, q: f64, supply: f64) -> (f64, f64, f64) {
        let k = self.params.bulk_modulus_pa / self.params.line_volume_m3;
        let (qin, dqin) = self.inflow(q, supply, p);
        (k * (qin - self.d_r * w - self.leak * p), k * (dqin - self.leak), -k * self.d_r)
    }

    /// dω/dt (rad/s²) of the moving wheel and its partial derivatives in p and ω. Below ω = 0 (only seen
    /// inside Newton's iterations) the friction is continued at its breakaway value.
    fn dw_dt(&self, p: f64, w: f64, t_ext: f64) -> (f64, f64, f64) {
        let pr = &self.params;
        let (s, ds) = stribeck(pr, w);
        let tcm = pr.coulomb_nm + pr.coulomb_per_pressure_nm * self.d_r * p;
        let b = pr.viscous_nms_per_rad + pr.chain_viscous_nms_per_rad;
        let net = self.d_r * p - tcm * s - pr.chain_coulomb_nm - b * w - t_ext;
        let j = pr.inertia_kgm2;
        (net / j, self.d_r * (1.0 - pr.coulomb_per_pressure_nm * s) / j, -(tcm * ds + b) / j)
    }

    /// Breakaway torque at rest at pressure p (N·m): k_b·T_cm(p) + T_cc.
    fn static_friction(&self, p: f64) -> f64 {
        let pr = &self.params;
        pr.breakaway_ratio * (pr.coulomb_nm + pr.coulomb_per_pressure_nm * self.d_r * p) + pr.chain_coulomb_nm
    }

    fn update_outputs(&mut self, force: f64) {
        let pr = &self.params;
        let lever = self.lever_m();
        self.chain_friction = if self.stuck {
            // At rest the static friction balances the net torque; the chain takes its share by Coulomb level.
            let net = self.d_r * self.p - lever * force;
            let stat = self.static_friction(self.p);
            let share = if stat > 0.0 { pr.chain_coulomb_nm / stat } else { 0.0 };
            (net * share).clamp(-pr.chain_coulomb_nm, pr.chain_coulomb_nm)
        } else {
            pr.chain_coulomb_nm + pr.chain_viscous_nms_per_rad * self.omega
        };
        self.load_torque = lever * force + self.chain_friction;
    }

    /// Sawtooth phase φ ∈ [−π/z, π/z) and tooth index k of angle θ.
    fn phase(&self, theta: f64) -> (f64, f64) {
        let z = f64::from(self.params.sprocket_teeth);
        let tooth = 2.0 * PI / z;
        let k = (theta / tooth).floor();
        (theta - k * tooth - PI / z, k)
    }

    /// Lever dx/dθ (m) at angle θ.
    fn lever_at(&self, theta: f64) -> f64 {
        if self.params.chordal_action {
            self.params.pitch_radius_m() * self.phase(theta).0.cos()
        } else {
            self.params.mean_lever_m()
        }
    }

    /// Instantaneous lever of the chain on the wheel r_eff = dx/dθ (m): R_p cos φ with chordal action,
    /// z·p/(2π) = 0.0889 without. The identity `load_torque_nm() == lever_m() * F + chain_friction_nm()`
    /// holds after every step.
    pub fn lever_m(&self) -> f64 {
        self.lever_at(self.theta)
    }

    /// Chain travel x(θ) (m), monotone: p·k + R_p (sin φ + sin(π/z)) with chordal action (exactly one pitch
    /// per tooth), θ·z·p/(2π) without; z·p per revolution either way.
    pub fn chain_travel_m(&self) -> f64 {
        let pr = &self.params;
        if pr.chordal_action {
            let (phi, k) = self.phase(self.theta);
            let half = PI / f64::from(pr.sprocket_teeth);
            pr.chain_pitch_m * k + pr.pitch_radius_m() * (phi.sin() + half.sin())
        } else {
            self.theta * pr.mean_lever_m()
        }
    }

    /// Chain speed v = ω·r_eff (m/s).
    pub fn chain_speed_mps(&self) -> f64 {
        self.omega * self.lever_m()
    }

    /// Wheel angle θ (rad), monotone from 0.
    pub fn wheel_angle_rad(&self) -> f64 {
        self.theta
    }

    /// Wheel speed ω (rad/s), ≥ 0.
    pub fn omega_rad_s(&self) -> f64 {
        self.omega
    }

    /// Wheel speed (rev/min).
    pub fn rpm(&self) -> f64 {
        self.omega * 60.0 / (2.0 * PI)
    }

    /// Line pressure p (Pa, gauge), in [0, p_relief].
    pub fn pressure_pa(&self) -> f64 {
        self.p
    }

    /// Spool flow q_v (m³/s): the valve's delivery before the compensator's limit.
    pub fn spool_flow_m3_s(&self) -> f64 {
        self.q_v
    }

    /// Last valve command u (fraction of Q_max, clamped to [0, 1]).
    pub fn valve_command(&self) -> f64 {
        self.u
    }

    /// Whether the wheel is in the stick state (ω = 0).
    pub fn is_stuck(&self) -> bool {
        self.stuck
    }

    /// Hydraulic torque of the motor D_r·p (N·m); 127.3 at the default relief.
    pub fn motor_torque_nm(&self) -> f64 {
        self.d_r * self.p
    }

    /// External load at the end of the last step T_load = r_eff·F + T_chain (N·m), chain friction included.
    pub fn load_torque_nm(&self) -> f64 {
        self.load_torque
    }

    /// Chain friction at the end of the last step (N·m): T_cc + b_c·ω when moving; at rest the chain's share
    /// (by Coulomb level) of the static friction that holds the wheel, within ±T_cc.
    pub fn chain_friction_nm(&self) -> f64 {
        self.chain_friction
    }

    /// Flow over the relief valve in the last sub-step (m³/s).
    pub fn relief_flow_m3_s(&self) -> f64 {
        self.relief_flow
    }

    /// Leakage flow of the motor C·p (m³/s), wear included.
    pub fn leakage_flow_m3_s(&self) -> f64 {
        self.leak * self.p
    }

    /// The plant's parameters.
    pub fn params(&self) -> &PlantParams {
        &self.params
    }

    /// The plant's faults.
    pub fn faults(&self) -> &PlantFaults {
        &self.faults
    }
}

/// Stribeck factor S(ω) = 1 + (k_b − 1) exp(−ω/ω_s) for ω ≥ 0 (k_b below), and dS/dω (s/rad).
fn stribeck(pr: &PlantParams, w: f64) -> (f64, f64) {
    if w <= 0.0 {
        return (pr.breakaway_ratio, 0.0);
    }
    let e = (pr.breakaway_ratio - 1.0) * (-w / pr.stribeck_speed_rad_s).exp();
    (1.0 + e, -e / pr.stribeck_speed_rad_s)
}

/// An analytic steady state of the plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SteadyState {
    /// Wheel speed ω (rad/s).
    pub omega_rad_s: f64,
    /// Line pressure p (Pa).
    pub pressure_pa: f64,
    /// Valve flow Q_in (m³/s).
    pub inflow_m3_s: f64,
    /// Flow over the relief (m³/s).
    pub relief_flow_m3_s: f64,
    /// Whether the motor stands still (ω = 0: not enough flow or torque).
    pub stalled: bool,
}

/// Steady state for valve command `valve_command` (fraction of Q_max, no dead band) and external load
/// `load_torque_nm` (N·m at the wheel, the chain's friction excluded: it comes from `params`). Moving, it
/// solves the flow balance Q_in(p) = D_r ω + C p with the torque balance
/// D_r p = (T_c0 + c_f D_r p)·S(ω) + T_cc + (b + b_c) ω + T_load, a linear 2×2 system on each piece of the
/// compensator's Q_in (the Stribeck factor S(ω) by fixed-point iteration; it is 1 to 1e-8 at ω ≫ ω_s). A
/// pressure above the relief is capped there with ω from the torque balance; without a forward solution
/// the motor stalls (ω = 0) at the pressure where Q_in = C p (capped at the relief). Leakage and supply come
/// from `params`: use [`PlantFaults::effective_params`] for a worn motor or a supply loss.
pub fn steady_state(params: &PlantParams, valve_command: f64, load_torque_nm: f64) -> SteadyState {
    let pr = params;
    let d_r = pr.displacement_m3_per_rad();
    let c = pr.leakage_m3_per_s_pa;
    let b = pr.viscous_nms_per_rad + pr.chain_viscous_nms_per_rad;
    let q = valve_command.clamp(0.0, 1.0) * pr.valve_max_flow_m3_s;
    let (m, ps) = (pr.compensator_margin_pa, pr.supply_pa);
    // Torque balance a p − b ω = r at Stribeck factor s.
    let torque = |s: f64| {
        (d_r * (1.0 - pr.coulomb_per_pressure_nm * s), pr.coulomb_nm * s + pr.chain_coulomb_nm + load_torque_nm)
    };
    // Moving solution with Q_in = q0 − q1 p.
    let moving = |q0: f64, q1: f64| {
        let (mut p, mut w, mut s) = (0.0, 0.0, 1.0);
        for _ in 0..200 {
            let (a, r) = torque(s);
            let den = (c + q1) * b + d_r * a;
            p = (q0 * b + d_r * r) / den;
            let w_new = (a * q0 - (c + q1) * r) / den;
            let done = (w_new - w).abs() <= 1e-15 * w_new.abs().max(1e-3);
            w = w_new;
            s = stribeck(pr, w).0;
            if done {
                break;
            }
        }
        (p, w)
    };
    let (mut p, mut w) = moving(q, 0.0);
    if p > ps - m {
        (p, w) = moving(q * ps / m, q / m);
    }
    if p > pr.relief_pa {
        p = pr.relief_pa;
        let mut s = 1.0;
        for _ in 0..200 {
            let (a, r) = torque(s);
            let w_new = (a * p - r) / b;
            let done = (w_new - w).abs() <= 1e-15 * w_new.abs().max(1e-3);
            w = w_new;
            s = stribeck(pr, w).0;
            if done {
                break;
            }
        }
    }
    let inflow = |p: f64| q * ((ps - p) / m).clamp(0.0, 1.0);
    let stalled = w.is_nan() || w <= 0.0;
    if stalled {
        w = 0.0;
        p = if c > 0.0 && q / c <= ps - m { q / c } else { q * ps / m / (c + q / m) };
        p = p.min(pr.relief_pa);
    }
    let qin = inflow(p);
    let relief_flow = if p >= pr.relief_pa { (qin - d_r * w - c * p).max(0.0) } else { 0.0 };
    SteadyState { omega_rad_s: w, pressure_pa: p, inflow_m3_s: qin, relief_flow_m3_s: relief_flow, stalled }
}

/// Steady wheel speed (rad/s) for `valve_command` and external load torque `load_torque_nm` (N·m): see
/// [`steady_state`].
pub fn steady_speed_rad_s(params: &PlantParams, valve_command: f64, load_torque_nm: f64) -> f64 {
    steady_state(params, valve_command, load_torque_nm).omega_rad_s
}

/// Steady line pressure (Pa) for `valve_command` and external load torque `load_torque_nm` (N·m): see
/// [`steady_state`].
pub fn steady_pressure_pa(params: &PlantParams, valve_command: f64, load_torque_nm: f64) -> f64 {
    steady_state(params, valve_command, load_torque_nm).pressure_pa
}

/// The linearised hydraulic mode of the moving plant (the pressure–speed pair).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NaturalFrequency {
    /// The pure hydraulic-spring frequency √(β D_r²/(V J))/2π (Hz); 11.33 at the defaults.
    pub hydraulic_hz: f64,
    /// Undamped natural frequency of the linearised pair ω_n/2π (Hz), with the pressure-dependent Coulomb
    /// term and the leakage–viscous coupling: ω_n² = (β/V)(D_r²(1 − c_f) + C B)/J; 11.30 at the defaults.
    pub undamped_hz: f64,
    /// Damping ratio ζ = ((β/V) C + B/J)/(2 ω_n), B = b + b_c; 0.151 at the defaults.
    pub damping_ratio: f64,
    /// Damped frequency ω_n √(1 − ζ²)/2π (Hz), 0 if overdamped; 11.17 at the defaults.
    pub damped_hz: f64,
}

/// The linearised (p, ω) mode at a moving operating point with ω ≫ ω_s (Stribeck slope neglected) and the
/// compensator not limiting: the characteristic polynomial
/// s² + ((β/V) C + B/J) s + (β/V)(D_r²(1 − c_f) + C B)/J of
/// dp/dt = (β/V)(Q − D_r ω − C p), J dω/dt = D_r (1 − c_f) p − B ω − ….
pub fn natural_frequency_hz(params: &PlantParams) -> NaturalFrequency {
    let pr = params;
    let d_r = pr.displacement_m3_per_rad();
    let k = pr.bulk_modulus_pa / pr.line_volume_m3;
    let j = pr.inertia_kgm2;
    let c = pr.leakage_m3_per_s_pa;
    let b = pr.viscous_nms_per_rad + pr.chain_viscous_nms_per_rad;
    let wh = (k * d_r * d_r / j).sqrt();
    let wn = (k * (d_r * d_r * (1.0 - pr.coulomb_per_pressure_nm) + c * b) / j).sqrt();
    let zeta = (k * c + b / j) / (2.0 * wn);
    let wd = if zeta < 1.0 { wn * (1.0 - zeta * zeta).sqrt() } else { 0.0 };
    let hz = |w: f64| w / (2.0 * PI);
    NaturalFrequency { hydraulic_hz: hz(wh), undamped_hz: hz(wn), damping_ratio: zeta, damped_hz: hz(wd) }
}

#[cfg(test)]
mod tests;
