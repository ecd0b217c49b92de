//! Tests of the plant against its analytic steady state, its linearised mode, an RK4 reference and the
//! constraints (stick, relief, faults, chain kinematics).

use super::*;

const DT_DEM: f64 = 40e-6;
const DT_SURROGATE: f64 = 1e-3;

fn params() -> PlantParams {
    PlantParams::default()
}

fn plant() -> Plant {
    Plant::new(params(), PlantFaults::default())
}

/// Runs `plant` from `t0` for `duration` at step `dt` with constant command and chain force; returns the
/// end time.
fn run(plant: &mut Plant, t0: f64, duration: f64, dt: f64, u: f64, force: f64) -> f64 {
    let n = (duration / dt).round() as usize;
    for i in 0..n {
        plant.step(t0 + i as f64 * dt, dt, u, force);
    }
    t0 + n as f64 * dt
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn defaults_give_the_specs_operating_point() {
    let pr = params();
    let d_r = pr.displacement_m3_per_rad();
    assert!((d_r - 7.957_747e-6).abs() < 1e-12);
    assert!((d_r * pr.relief_pa - 127.324).abs() < 1e-3, "stall torque D_r p_relief");
    assert!((pr.pitch_radius_m() - 0.090_16).abs() < 1e-5);
    // Independent hand solution of the 2×2 flow/torque balance at u = 0.47, no billet load (S = 1):
    // C p + D_r ω = q;  D_r (1 − c_f) p − B ω = T_c0 + T_cc.
    let (c, b, q) = (5e-12, 0.07, 0.47 * 10e-3 / 60.0);
    let (a, r) = (d_r * 0.99, 2.5);
    let det = c * -b - d_r * a;
    let p = (q * -b - d_r * r) / det;
    let w = (c * r - a * q) / det;
    let s = steady_state(&pr, 0.47, 0.0);
    assert!(rel(s.pressure_pa, p) < 1e-9 && rel(s.omega_rad_s, w) < 1e-9, "{s:?} vs p {p}, ω {w}");
    // The spec: ~90 rpm at u ≈ 0.47, the line near 0.3–0.5 MPa, torque 2–4 N·m.
    let rpm = s.omega_rad_s * 60.0 / (2.0 * PI);
    assert!((85.0..95.0).contains(&rpm), "{rpm} rpm");
    assert!((0.3e6..0.5e6).contains(&s.pressure_pa), "{} Pa", s.pressure_pa);
    assert!(!s.stalled && s.relief_flow_m3_s == 0.0);
    // Linearised mode at the defaults (hand values in the docs).
    let nf = natural_frequency_hz(&pr);
    assert!((nf.hydraulic_hz - 11.328).abs() < 1e-3, "{nf:?}");
    assert!((nf.undamped_hz - 11.302).abs() < 1e-3, "{nf:?}");
    assert!((nf.damping_ratio - 0.1507).abs() < 1e-3, "{nf:?}");
    assert!((nf.damped_hz - 11.173).abs() < 1e-3, "{nf:?}");
}

/// Open loop from rest to steady state: the speed and pressure match the flow balance with leakage. After
/// 3 s the transient (decay rate ζω_n ≈ 10.7 /s, spool lag 32 ms) is below 1e-9, so 0.1 % is a loose bound
/// covering only the integrator.
#[test]
fn open_loop_steady_speed_matches_flow_balance() {
    for (u, load, dt) in
        [(0.47, 0.3, DT_DEM), (0.47, 0.3, DT_SURROGATE), (0.3, 5.0, DT_SURROGATE), (0.9, 40.0, DT_SURROGATE)]
    {
        let mut pl = plant();
        let force = load / pl.lever_m();
        run(&mut pl, 0.0, 3.0, dt, u, force);
        let s = steady_state(&params(), u, load);
        assert!(rel(pl.omega_rad_s(), s.omega_rad_s) < 1e-3, "u {u} load {load}: {} vs {s:?}", pl.omega_rad_s());
        assert!(rel(pl.pressure_pa(), s.pressure_pa) < 1e-3, "u {u} load {load}: {} vs {s:?}", pl.pressure_pa());
        // Leakage: the volumetric efficiency is 1 − C p / Q.
        let q = u * params().valve_max_flow_m3_s;
        let eta = pl.omega_rad_s() * params().displacement_m3_per_rad() / q;
        assert!((eta - (1.0 - 5e-12 * pl.pressure_pa() / q)).abs() < 1e-3, "η_v {eta}");
    }
}

/// Steady pressure for a load: the torque balance D_r p (1 − c_f) = T_c0 + T_cc + B ω + T_L on the simulated
/// state, and against the analytic helper.
#[test]
fn steady_pressure_carries_the_load_torque() {
    for load in [0.0, 10.0, 50.0, 100.0] {
        let mut pl = plant();
        let force = load / pl.lever_m();
        run(&mut pl, 0.0, 3.0, DT_SURROGATE, 0.47, force);
        let w = pl.omega_rad_s();
        // At 100 N·m the leakage leaves ω ≈ 1.6 rad/s, where the Stribeck term still counts.
        let s = 1.0 + 0.3 * (-w / 0.5).exp();
        let p_balance = (1.5 * s + 1.0 + 0.07 * w + load) / (params().displacement_m3_per_rad() * (1.0 - 0.01 * s));
        assert!(rel(pl.pressure_pa(), p_balance) < 1e-6, "load {load}: {} vs {p_balance}", pl.pressure_pa());
        assert!(rel(pl.pressure_pa(), steady_pressure_pa(&params(), 0.47, load)) < 1e-3);
        assert!(rel(pl.load_torque_nm(), load + 1.0 + 0.02 * w) < 1e-9, "T_load = r F + T_chain");
    }
}

/// p(t) − p_ss after a load step, sampled every `dt`.
fn ring_down(dt: f64, duration: f64, load_step: f64) -> (Vec<f64>, f64) {
    let mut pl = plant();
    pl.set_steady_state(0.0, 0.47, 0.0);
    let force = load_step / pl.lever_m();
    let p_ss = steady_pressure_pa(&params(), 0.47, load_step);
    let n = (duration / dt).round() as usize;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        pl.step(i as f64 * dt, dt, 0.47, force);
        out.push(pl.pressure_pa() - p_ss);
    }
    (out, p_ss)
}

/// Ring-down after a 5 N·m load step: the oscillation of p has the linearised damped frequency (zero
/// crossings over 6 half-periods) and decay (successive extrema). The linearisation is exact here (the
/// Stribeck slope is 1e-8 at 9.4 rad/s, the compensator does not limit), so 5 % is the brief's bound;
/// the measured error is ~1e-4 (printed).
#[test]
fn ring_down_has_the_linearised_frequency_and_damping() {
    let (dev, _) = ring_down(DT_DEM, 0.6, 5.0);
    let t = |i: usize| (i + 1) as f64 * DT_DEM;
    let mut crossings = Vec::new();
    for i in 1..dev.len() {
        if dev[i - 1].signum() != dev[i].signum() {
            crossings.push(t(i - 1) + dev[i - 1] / (dev[i - 1] - dev[i]) * DT_DEM);
        }
    }
    assert!(crossings.len() >= 8, "{} zero crossings", crossings.len());
    let c = &crossings[..7];
    let f = 3.0 / (c[6] - c[0]);
    let nf = natural_frequency_hz(&params());
    println!("ring-down: measured {f:.5} Hz, predicted damped {:.5} Hz (ζ {:.4})", nf.damped_hz, nf.damping_ratio);
    assert!(rel(f, nf.damped_hz) < 0.05, "{f} Hz vs {nf:?}");
    assert!(rel(f, nf.damped_hz) < 1e-3, "the linearisation is exact here: {f} Hz vs {nf:?}");
    // Extrema between crossings: |x_{k+1}/x_k| = exp(−π ζ/√(1 − ζ²)).
    let peaks: Vec<f64> = crossings
        .windows(2)
        .take(5)
        .map(|w| {
            let (a, b) = (((w[0] / DT_DEM) as usize), ((w[1] / DT_DEM) as usize));
            dev[a..b].iter().fold(0.0_f64, |m, x| m.max(x.abs()))
        })
        .collect();
    let ratio = (peaks[4] / peaks[0]).powf(0.25);
    let z = nf.damping_ratio;
    let predicted = (-PI * z / (1.0 - z * z).sqrt()).exp();
    println!("ring-down: half-period decay {ratio:.5}, predicted {predicted:.5}");
    assert!(rel(ratio, predicted) < 0.01, "decay {ratio} vs {predicted}");
}

/// Explicit RK4 on the smooth (moving, unconstrained) equations with 1 µs steps, the reference for the
/// trapezoidal sub-steps. State (q_v, p, ω, θ); the force and command are held constant.
fn rk4_reference(pl: &Plant, u: f64, force: f64, duration: f64, sample: f64) -> Vec<(f64, f64)> {
    let h = 1e-6;
    let pr = pl.params.clone();
    let tau = pr.valve_time_constant_s();
    let target = u * pr.valve_max_flow_m3_s;
    let f = |x: [f64; 4]| {
        let t_ext = pl.lever_at(x[3]) * force;
        [(target - x[0]) / tau, pl.dp_dt(x[1], x[2], x[0], pr.supply_pa).0, pl.dw_dt(x[1], x[2], t_ext).0, x[2]]
    };
    let add = |x: [f64; 4], k: [f64; 4], s: f64| std::array::from_fn::<f64, 4, _>(|i| x[i] + s * k[i]);
    let mut x = [pl.q_v, pl.p, pl.omega, pl.theta];
    let per = (sample / h).round() as usize;
    let mut out = Vec::new();
    for i in 0..(duration / h).round() as usize {
        let k1 = f(x);
        let k2 = f(add(x, k1, h / 2.0));
        let k3 = f(add(x, k2, h / 2.0));
        let k4 = f(add(x, k3, h));
        x = std::array::from_fn(|j| x[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]));
        if (i + 1) % per == 0 {
            out.push((x[1], x[2]));
        }
    }
    out
}

/// The trapezoidal plant at caller steps of 40 µs and 1 ms against RK4 at 1 µs, over 0.3 s of a 5 N·m load
/// step (ring-down) and of a valve step 0.47 → 0.6 (through the spool lag). Errors are relative to the
/// peak-to-peak swing of p and to the steady ω; measured ~1e-6 (printed), bound 1e-4.
#[test]
fn trapezoid_matches_rk4_reference() {
    for (name, u1, load) in [("load step", 0.47, 5.0), ("valve step", 0.6, 0.0)] {
        let mut start = plant();
        start.set_steady_state(0.0, 0.47, 0.0);
        let force = load / start.lever_m();
        let sample = 1e-3;
        let reference = rk4_reference(&start, u1, force, 0.3, sample);
        let (pmin, pmax) = reference.iter().fold((f64::MAX, f64::MIN), |(a, b), &(p, _)| (a.min(p), b.max(p)));
        let w_ref = reference.last().unwrap().1;
        for dt in [DT_DEM, DT_SURROGATE] {
            let mut pl = start.clone();
            let per = (sample / dt).round() as usize;
            let (mut ep, mut ew) = (0.0_f64, 0.0_f64);
            for (k, &(p, w)) in reference.iter().enumerate() {
                for i in 0..per {
                    pl.step((k * per + i) as f64 * dt, dt, u1, force);
                }
                ep = ep.max((pl.pressure_pa() - p).abs() / (pmax - pmin));
                ew = ew.max((pl.omega_rad_s() - w).abs() / w_ref);
            }
            println!("{name}, dt {dt:e} s: max |Δp|/swing {ep:.2e}, max |Δω|/ω {ew:.2e}");
            assert!(ep < 1e-4 && ew < 1e-4, "{name}, dt {dt}: {ep:e} {ew:e}");
        }
    }
}

/// From rest (breakaway, valve lag, ring-up) to steady state, caller steps of 40 µs and 1 ms agree: the
/// breakaway instant is resolved to a sub-step (40 vs 50 µs), which shifts the transient by < 50 µs.
#[test]
fn caller_step_does_not_change_the_result() {
    let (mut a, mut b) = (plant(), plant());
    let force = 0.3 / a.lever_m();
    let (mut ep, mut ew) = (0.0_f64, 0.0_f64);
    let mut t = 0.0;
    for k in 1..=100 {
        run(&mut a, t, 0.01, DT_DEM, 0.47, force);
        t = run(&mut b, t, 0.01, DT_SURROGATE, 0.47, force);
        ep = ep.max((a.pressure_pa() - b.pressure_pa()).abs() / 0.4e6);
        ew = ew.max((a.omega_rad_s() - b.omega_rad_s()).abs() / 9.4);
        assert!(t > k as f64 * 0.01 - 1e-9);
    }
    println!("40 µs vs 1 ms from rest: max |Δp| {ep:.2e} of 0.4 MPa, max |Δω| {ew:.2e} of 9.4 rad/s");
    assert!(ep < 5e-3 && ew < 1e-3, "{ep:e} {ew:e}");
    assert!(rel(a.wheel_angle_rad(), b.wheel_angle_rad()) < 1e-4);
}

/// A jammed chain (a force whose torque is twice the relief torque) stalls the motor at the relief once the
/// valve delivers more than the leakage at p_relief (C p_relief = 8e-5 m³/s, u = 0.48; a loop whose speed has
/// dropped to zero opens the valve fully): p → p_relief, never above it, ω = 0, motor torque
/// D_r p_relief = 127.3 N·m, the excess flow over the relief. Below that flow the stalled motor's leakage
/// holds the line at Q/C (15.7 MPa at u = 0.47), as [`steady_state`] predicts.
#[test]
fn jammed_chain_stalls_at_the_relief_pressure() {
    let pr = params();
    let torque = 2.0 * pr.displacement_m3_per_rad() * pr.relief_pa;
    for u in [1.0, 0.47] {
        let mut pl = plant();
        pl.set_steady_state(0.0, 0.47, 0.0);
        let force = torque / pl.lever_m();
        let mut theta = pl.wheel_angle_rad();
        for i in 0..50_000 {
            pl.step(i as f64 * DT_DEM, DT_DEM, u, force);
            assert!(pl.pressure_pa() <= pr.relief_pa, "relief exceeded: {}", pl.pressure_pa());
            assert!(pl.omega_rad_s() >= 0.0 && pl.wheel_angle_rad() >= theta);
            theta = pl.wheel_angle_rad();
        }
        assert!(pl.is_stuck() && pl.omega_rad_s() == 0.0);
        let s = steady_state(&pr, u, torque);
        assert!(s.stalled && rel(pl.pressure_pa(), s.pressure_pa) < 1e-6, "u {u}: {} vs {s:?}", pl.pressure_pa());
        let q = u * pr.valve_max_flow_m3_s;
        if u == 1.0 {
            assert_eq!(pl.pressure_pa(), pr.relief_pa);
            assert!((pl.motor_torque_nm() - 127.324).abs() < 1e-3);
            assert!(rel(pl.relief_flow_m3_s(), q - 5e-12 * pr.relief_pa) < 1e-9);
        } else {
            assert!(rel(pl.pressure_pa(), q / 5e-12) < 1e-6 && pl.relief_flow_m3_s() == 0.0);
        }
    }
}

/// A bar against an elastic obstacle (force rising 2e5 N/m with chain travel past a point), valve at 0.6:
/// the motor pushes until it stalls at the relief, where the bars' torque balances D_r p_relief within the static
/// friction (and the overshoot of the moving inertia).
#[test]
fn elastic_obstacle_stalls_at_the_relief_pressure() {
    let mut pl = plant();
    pl.set_steady_state(0.0, 0.6, 0.0);
    let pr = params();
    let x0 = pl.chain_travel_m() + 0.01;
    let force_at = |pl: &Plant| 2e5 * (pl.chain_travel_m() - x0).max(0.0);
    for i in 0..100_000 {
        let f = force_at(&pl);
        pl.step(i as f64 * DT_DEM, DT_DEM, 0.6, f);
        assert!(pl.pressure_pa() <= pr.relief_pa);
        assert!((pl.load_torque_nm() - (pl.lever_m() * f + pl.chain_friction_nm())).abs() < 1e-9);
    }
    assert_eq!(pl.pressure_pa(), pr.relief_pa);
    assert!(pl.is_stuck());
    let bars = pl.lever_m() * force_at(&pl);
    let stall = pr.displacement_m3_per_rad() * pr.relief_pa;
    println!("elastic obstacle: bars' torque {bars:.2} N·m at stall, D_r p_relief {stall:.2} N·m");
    assert!(bars > stall - 1.3 * (1.5 + 0.01 * stall) - 1.0 - 1e-6 && bars < 1.2 * stall, "{bars}");
}

/// A worn motor (leakage × 10) runs slower under load by the amount the flow balance predicts.
#[test]
fn worn_motor_runs_slower_by_the_predicted_amount() {
    let faults = PlantFaults { leakage_factor: 10.0, ..PlantFaults::default() };
    for load in [1.0, 4.0] {
        let mut healthy = plant();
        let mut worn = Plant::new(params(), faults.clone());
        let force = load / healthy.lever_m();
        run(&mut healthy, 0.0, 3.0, DT_SURROGATE, 0.47, force);
        run(&mut worn, 0.0, 3.0, DT_SURROGATE, 0.47, force);
        let predicted = steady_speed_rad_s(&faults.effective_params(&params(), 0.0), 0.47, load);
        assert!(rel(worn.omega_rad_s(), predicted) < 1e-3, "{} vs {predicted}", worn.omega_rad_s());
        let drop = healthy.omega_rad_s() - worn.omega_rad_s();
        let predicted_drop = steady_speed_rad_s(&params(), 0.47, load) - predicted;
        println!("worn ×10, load {load} N·m: slower by {drop:.4} rad/s, predicted {predicted_drop:.4}");
        assert!(rel(drop, predicted_drop) < 1e-3);
        // Leakage grows with pressure: the drop is the extra leakage 9 C p over D_r.
        let extra = 9.0 * 5e-12 * worn.pressure_pa() / params().displacement_m3_per_rad();
        assert!(rel(drop, extra) < 0.05, "{drop} vs {extra}");
    }
}

/// A supply loss to 0.8 MPa (compensator margin 1 MPa, load needing ~0.5 MPa) cuts the valve's flow and the
/// speed to the predicted steady state; before it the plant is unaffected.
#[test]
fn supply_loss_reduces_speed() {
    let faults = PlantFaults { supply_loss_from_s: Some(2.0), supply_loss_pa: 0.8e6, ..PlantFaults::default() };
    let mut pl = Plant::new(params(), faults.clone());
    let force = 1.0 / pl.lever_m();
    let t = run(&mut pl, 0.0, 2.0, DT_SURROGATE, 0.47, force);
    let before = pl.omega_rad_s();
    assert!(rel(before, steady_speed_rad_s(&params(), 0.47, 1.0)) < 1e-3);
    run(&mut pl, t, 3.0, DT_SURROGATE, 0.47, force);
    let s = steady_state(&faults.effective_params(&params(), 3.0), 0.47, 1.0);
    assert!(rel(pl.omega_rad_s(), s.omega_rad_s) < 1e-3, "{} vs {s:?}", pl.omega_rad_s());
    assert!(pl.omega_rad_s() < 0.6 * before, "{} vs {before}", pl.omega_rad_s());
    assert!(s.pressure_pa > 0.8e6 - 1e6 && s.pressure_pa < 0.8e6);
    // Total loss: the motor stops.
    let gone = PlantFaults { supply_loss_from_s: Some(0.5), ..PlantFaults::default() };
    let mut pl = Plant::new(params(), gone);
    run(&mut pl, 0.0, 2.0, DT_SURROGATE, 0.47, force);
    assert!(pl.is_stuck() && pl.omega_rad_s() == 0.0);
}

/// A frozen spool holds its flow (and the speed) whatever the command; a dead band ignores small commands.
#[test]
fn stuck_valve_holds_flow_and_dead_band_ignores_small_commands() {
    let faults = PlantFaults { valve_stuck_from_s: Some(1.0), ..PlantFaults::default() };
    let mut pl = Plant::new(params(), faults);
    pl.set_steady_state(0.0, 0.47, 0.0);
    let t = run(&mut pl, 0.0, 1.0, DT_SURROGATE, 0.47, 0.0);
    let (q, w) = (pl.spool_flow_m3_s(), pl.omega_rad_s());
    run(&mut pl, t, 2.0, DT_SURROGATE, 0.0, 0.0);
    assert_eq!(pl.spool_flow_m3_s(), q);
    assert!(rel(pl.omega_rad_s(), w) < 1e-6 && pl.valve_command() == 0.0);

    let faults = PlantFaults { valve_dead_band: 0.2, ..PlantFaults::default() };
    let mut pl = Plant::new(params(), faults);
    let t = run(&mut pl, 0.0, 2.0, DT_SURROGATE, 0.15, 0.0);
    assert!(pl.spool_flow_m3_s() == 0.0 && pl.pressure_pa() == 0.0 && pl.wheel_angle_rad() == 0.0);
    run(&mut pl, t, 3.0, DT_SURROGATE, 0.25, 0.0);
    assert!(rel(pl.omega_rad_s(), steady_speed_rad_s(&params(), 0.25, 0.0)) < 1e-3);
}

/// Chordal action: at constant ω the chain speed ω R_p cos φ has the mean z·p·n and the ripple
/// (max − min)/max = 1 − cos(π/z) = 4.05 % at z = 11. Sampling at 40 µs resolves φ to 4e-4 rad, so the
/// extremes are within 1e-7 relative; the travel over 20 teeth is 20 pitches to rounding.
#[test]
fn chordal_action_gives_mean_speed_and_ripple() {
    let pr = PlantParams { chordal_action: true, ..params() };
    let mut pl = Plant::new(pr.clone(), PlantFaults::default());
    pl.set_steady_state(0.0, 0.47, 0.0);
    let w = pl.omega_rad_s();
    let z = f64::from(pr.sprocket_teeth);
    let period = 20.0 * (2.0 * PI / z) / w;
    let n = 20_000;
    let dt = period / n as f64;
    let x0 = pl.chain_travel_m();
    let (mut vmin, mut vmax) = (f64::MAX, f64::MIN);
    for i in 0..n {
        pl.step(i as f64 * dt, dt, 0.47, 0.0);
        vmin = vmin.min(pl.chain_speed_mps());
        vmax = vmax.max(pl.chain_speed_mps());
    }
    assert!(rel(pl.omega_rad_s(), w) < 1e-9, "unloaded, ω stays constant");
    let mean = (pl.chain_travel_m() - x0) / period;
    let znp = z * pr.chain_pitch_m * w / (2.0 * PI);
    assert!(rel(mean, znp) < 1e-6, "{mean} vs {znp}");
    assert!(((pl.chain_travel_m() - x0) - 20.0 * pr.chain_pitch_m).abs() < 1e-6);
    let ripple = (vmax - vmin) / vmax;
    let predicted = 1.0 - (PI / z).cos();
    println!("chordal ripple {ripple:.5}, predicted {predicted:.5}");
    assert!((ripple - predicted).abs() < 1e-5 && (predicted - 0.0405).abs() < 1e-4);
    assert!(rel(vmax, w * pr.pitch_radius_m()) < 1e-6);
}

/// x(θ + 2π) − x(θ) = z·p, x is continuous and monotone across tooth boundaries, and dx/dθ = lever_m().
#[test]
fn chain_travel_per_revolution_is_z_pitches() {
    for chordal in [false, true] {
        let pr = PlantParams { chordal_action: chordal, ..params() };
        let zp = f64::from(pr.sprocket_teeth) * pr.chain_pitch_m;
        let mut pl = Plant::new(pr, PlantFaults::default());
        let at = |pl: &mut Plant, th: f64| {
            pl.theta = th;
            (pl.chain_travel_m(), pl.lever_m())
        };
        let mut prev = at(&mut pl, 0.0).0;
        for i in 1..20_000 {
            let th = i as f64 * 0.003_7;
            let (x, lever) = at(&mut pl, th);
            let (x2, _) = at(&mut pl, th + 2.0 * PI);
            assert!((x2 - x - zp).abs() < 1e-12, "chordal {chordal} θ {th}: {}", x2 - x);
            assert!(x > prev, "monotone");
            let h = 1e-7;
            let dxdth = (at(&mut pl, th + h).0 - at(&mut pl, th - h).0) / (2.0 * h);
            let near_tooth_edge = chordal && (pl.phase(th).0.abs() > PI / 11.0 - 2e-7);
            if !near_tooth_edge {
                assert!((dxdth - lever).abs() < 1e-6, "dx/dθ {dxdth} vs lever {lever}");
            }
            prev = x;
        }
        // Far out (3 h at 10 rad/s) the identity holds to the f64 resolution of θ.
        let (x, _) = at(&mut pl, 1.08e5);
        let (x2, _) = at(&mut pl, 1.08e5 + 2.0 * PI);
        assert!((x2 - x - zp).abs() < 1e-9);
    }
}

/// Static friction: the wheel stays stuck until D_r p − r F exceeds k_b T_cm(p) + T_cc; it never turns
/// backwards: a net backward torque at rest keeps it stuck, a backdriving load decelerates it into stick.
#[test]
fn stick_and_breakaway_are_consistent() {
    // Nothing happens with the valve closed.
    let mut pl = plant();
    run(&mut pl, 0.0, 1.0, DT_DEM, 0.0, 0.0);
    assert!(pl.is_stuck() && pl.pressure_pa() == 0.0 && pl.wheel_angle_rad() == 0.0);
    // A backward torque at rest keeps it stuck; the reported friction balances it within ±T_cc.
    run(&mut pl, 1.0, 1.0, DT_DEM, 0.0, 1000.0);
    assert!(pl.is_stuck() && pl.wheel_angle_rad() == 0.0);
    assert!((pl.load_torque_nm() - (pl.lever_m() * 1000.0 + pl.chain_friction_nm())).abs() < 1e-12);
    assert!(pl.chain_friction_nm().abs() <= 1.0);
    // Breakaway from rest at the predicted pressure: D_r p (1 − 1.3 c_f) = 1.3·1.5 + 1.0 (no billets).
    let mut pl = plant();
    let d_r = params().displacement_m3_per_rad();
    let p_break = (1.3 * 1.5 + 1.0) / (d_r * (1.0 - 1.3 * 0.01));
    let mut i = 0;
    while pl.is_stuck() {
        assert!(pl.pressure_pa() <= p_break && pl.omega_rad_s() == 0.0);
        pl.step(i as f64 * DT_DEM, DT_DEM, 0.47, 0.0);
        i += 1;
    }
    println!(
        "breakaway at {:.1} kPa, predicted {:.1} kPa, t {:.4} s",
        pl.pressure_pa() / 1e3,
        p_break / 1e3,
        i as f64 * DT_DEM
    );
    assert!(rel(pl.pressure_pa(), p_break) < 0.01, "{} vs {p_break}", pl.pressure_pa());
    // A backdriving load while moving: decelerates through zero into stick, never backwards.
    let mut pl = plant();
    pl.set_steady_state(0.0, 0.47, 0.0);
    let mut theta = pl.wheel_angle_rad();
    for i in 0..25_000 {
        pl.step(i as f64 * DT_DEM, DT_DEM, 0.0, 1000.0);
        assert!(pl.omega_rad_s() >= 0.0 && pl.wheel_angle_rad() >= theta);
        theta = pl.wheel_angle_rad();
    }
    assert!(pl.is_stuck() && pl.omega_rad_s() == 0.0);
}

/// The torque identity T_load = lever·F + T_chain holds after every step, with a force that varies step to
/// step (chordal lever varying too).
#[test]
fn torque_identity_holds_every_step() {
    let pr = PlantParams { chordal_action: true, ..params() };
    let mut pl = Plant::new(pr, PlantFaults::default());
    for i in 0..50_000 {
        let f = 2.0 + 1.5 * (i as f64 * 0.013).sin();
        pl.step(i as f64 * DT_DEM, DT_DEM, 0.47, f);
        let identity = pl.lever_m() * f + pl.chain_friction_nm();
        assert!((pl.load_torque_nm() - identity).abs() <= 1e-12 * identity.abs().max(1.0));
        if !pl.is_stuck() {
            assert!((pl.chain_friction_nm() - (1.0 + 0.02 * pl.omega_rad_s())).abs() < 1e-12);
        }
    }
}

/// θ stays accurate over long runs: 600 s at 1 ms steady-state steps is ω t to 1e-12 relative.
#[test]
fn wheel_angle_stays_accurate_over_long_runs() {
    let mut pl = plant();
    pl.set_steady_state(0.0, 0.47, 0.0);
    let w = pl.omega_rad_s();
    run(&mut pl, 0.0, 600.0, DT_SURROGATE, 0.47, 0.0);
    assert!(rel(pl.omega_rad_s(), w) < 1e-9);
    assert!(rel(pl.wheel_angle_rad(), w * 600.0) < 1e-12, "{} vs {}", pl.wheel_angle_rad(), w * 600.0);
    assert!(rel(pl.rpm(), w * 60.0 / (2.0 * PI)) < 1e-15);
}
