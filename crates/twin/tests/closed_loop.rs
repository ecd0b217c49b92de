//! The closed speed loop on the hydraulic plant without billets (fidelity `empty`): step responses against
//! the linearised loop, faults of the sensor and of the plant, the controller's safe state, and the replay
//! of the real field log.

use canetwin_control::flags;
use canetwin_meter::config::ScenarioConfig;
use canetwin_twin::config::{EstimatorChoice, Fidelity, TwinConfig};
use canetwin_twin::cosim::{DriveSample, NoSink, TwinOutcome};
use canetwin_twin::linear::{drive_step_metrics, predicted_step, step_metrics};
use canetwin_twin::profile::{SpeedUnit, TimeFormat};
use canetwin_twin::schedule::Schedule;
use canetwin_twin::setup::Prepared;
use std::path::{Path, PathBuf};

/// A twin of the drive alone (no billets), with `edit` applied to its configuration.
fn prepared_with(edit: impl FnOnce(&mut TwinConfig), profile: Option<&Path>) -> Prepared {
    let mut twin = TwinConfig::embedded();
    twin.config.twin.fidelity = Fidelity::Empty;
    edit(&mut twin.config);
    twin.config.validate(&twin.source).unwrap();
    let meter = twin.config.meter(&twin.source).unwrap();
    Prepared::new(twin, meter, profile).unwrap()
}

fn prepared(edit: impl FnOnce(&mut TwinConfig)) -> Prepared {
    prepared_with(edit, None)
}

fn run(p: &Prepared) -> TwinOutcome {
    let mut c = p.builtin_controller();
    p.run(&mut c, &mut NoSink).unwrap()
}

fn window(d: &[DriveSample], t0: f64, t1: f64) -> impl Iterator<Item = &DriveSample> {
    d.iter().filter(move |s| s.t_s >= t0 && s.t_s < t1)
}

/// Wheel speed as the Hall sensor sees it: 60 / (N Δt) for each interval between edges ending in [t0, t1).
fn hall_rpm(o: &TwinOutcome, magnets: f64, t0: f64, t1: f64) -> Vec<f64> {
    o.hall_s.windows(2).filter(|w| w[1] >= t0 && w[1] < t1).map(|w| 60.0 / (magnets * (w[1] - w[0]))).collect()
}

fn min_max(v: &[f64]) -> (f64, f64) {
    v.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)))
}

/// 0 → 90 rpm and 90 → 60 rpm: rise time, overshoot and settling time of the simulated loop against the
/// linearised loop (valve lag, line compressibility and leakage, inertia and viscous friction, the
/// discrete PI with feed-forward and ramp, the T-method's half-period delay). The linear model leaves out
/// stiction, the estimator's start-up and the pressure floor at tank, so the tolerances are: rise time
/// 15 %, overshoot 5 points (up) and 12 points (down: the deceleration unloads the line), settling 30 %.
#[test]
fn step_responses_match_the_linear_prediction() {
    let mut p = prepared(|c| c.twin.duration_s = 9.0);
    p.schedule = Schedule::Steps { steps: vec![(1.0, 90.0), (5.0, 60.0)], ground_speed_mps: 1.8 };
    let o = run(&p);
    let c = &p.twin.config;
    let up = drive_step_metrics(&o.drive, 1.0, 5.0, 0.0, 90.0);
    let down = drive_step_metrics(&o.drive, 5.0, 9.0, 90.0, 60.0);
    let pu = step_metrics(&predicted_step(c, 0.0, 90.0, 4.0), 0.0, 4.0, 0.0, 90.0);
    let pd = step_metrics(&predicted_step(c, 90.0, 60.0, 4.0), 0.0, 4.0, 90.0, 60.0);
    eprintln!("0 -> 90 rpm: simulated {up:?}\n             linear    {pu:?}");
    eprintln!("90 -> 60 rpm: simulated {down:?}\n              linear    {pd:?}");
    assert!((up.rise_time_s - pu.rise_time_s).abs() <= 0.15 * pu.rise_time_s, "rise {up:?} vs {pu:?}");
    assert!((up.overshoot - pu.overshoot).abs() <= 0.05, "overshoot {up:?} vs {pu:?}");
    assert!((up.settling_time_s - pu.settling_time_s).abs() <= 0.3 * pu.settling_time_s, "settling {up:?} vs {pu:?}");
    assert!((down.rise_time_s - pd.rise_time_s).abs() <= 0.15 * pd.rise_time_s + 0.01, "rise {down:?} vs {pd:?}");
    assert!((down.overshoot - pd.overshoot).abs() <= 0.12, "overshoot {down:?} vs {pd:?}");
    assert!((down.settling_time_s - pd.settling_time_s).abs() <= 0.3 * pd.settling_time_s, "{down:?} vs {pd:?}");
    // Steady state as the Hall sensor sees it: within ±1 % of each setpoint.
    let n = c.drive.hall.magnets as f64;
    for (t0, t1, sp) in [(3.0, 5.0, 90.0), (7.5, 9.0, 60.0)] {
        let (lo, hi) = min_max(&hall_rpm(&o, n, t0, t1));
        assert!(lo > 0.99 * sp && hi < 1.01 * sp, "{t0}..{t1} s: {lo:.2}..{hi:.2} rpm");
    }
    // The torque identity holds every step (here: chain friction alone).
    assert_eq!(o.torque_identity_max_err_nm, 0.0);
}

/// A stuck Hall sensor: no edge, the valve open: the controller latches its safe state and closes the
/// valve; the chain stops instead of running away.
#[test]
fn stuck_hall_sensor_ends_in_the_safe_state() {
    let p = prepared(|c| {
        c.twin.duration_s = 9.0;
        c.twin.chain_start_s = 1.0;
        c.drive.hall.faults.stuck_from_s = Some(4.0);
    });
    let o = run(&p);
    let stuck_s = 4.0;
    let latched = o.drive.iter().find(|s| s.controller_flags & flags::SAFE_STATE != 0).expect("the safe state");
    assert!(latched.controller_flags & flags::SENSOR_FAULT != 0);
    let timeout = p.twin.config.controller.stuck_timeout_s;
    assert!(latched.t_s > stuck_s && latched.t_s < stuck_s + timeout + 0.1, "latched at {} s", latched.t_s);
    let max_after = window(&o.drive, stuck_s, 9.0).map(|s| s.true_rpm).fold(0.0, f64::max);
    assert!(max_after < 1.02 * 90.0, "no runaway: {max_after:.1} rpm");
    let end = o.drive.last().unwrap();
    assert_eq!(end.valve_command, 0.0);
    assert!(end.true_rpm < 0.5, "the chain stopped: {} rpm", end.true_rpm);
    assert!(window(&o.drive, latched.t_s, 9.0).all(|s| s.controller_flags & flags::SAFE_STATE != 0), "latched");
}

/// A missing magnet: the naive T-method reads about half the speed for one period every revolution and
/// the loop kicks the chain; the robust estimator repairs the gap and stays within 1 %.
#[test]
fn missing_magnet_t_method_dips_robust_does_not() {
    let run_with = |est: EstimatorChoice| {
        let p = prepared(|c| {
            c.twin.duration_s = 8.0;
            c.twin.chain_start_s = 1.0;
            c.controller.estimator = est;
            c.drive.hall.faults.missing_magnet = Some(5);
        });
        run(&p)
    };
    let (t0, t1) = (4.0, 8.0);
    let naive = run_with(EstimatorChoice::T);
    let robust = run_with(EstimatorChoice::Robust);
    // Dips: entries into estimated < 70 % of the setpoint.
    let mut dips = 0;
    let mut below = false;
    for s in window(&naive.drive, t0, t1) {
        let b = s.estimated_rpm < 0.7 * 90.0;
        if b && !below {
            dips += 1;
        }
        below = b;
    }
    let revolutions = 90.0 / 60.0 * (t1 - t0);
    eprintln!("T-method: {dips} dips in {revolutions} revolutions");
    assert!((dips as f64 - revolutions).abs() <= 1.0, "{dips} dips in {revolutions} revolutions");
    let spread = |o: &TwinOutcome| {
        let (lo, hi) = min_max(&window(&o.drive, t0, t1).map(|s| s.true_rpm).collect::<Vec<_>>());
        hi - lo
    };
    let (sn, sr) = (spread(&naive), spread(&robust));
    eprintln!("true speed spread: T-method {sn:.2} rpm, robust {sr:.2} rpm");
    assert!(sn > 2.0 * sr && sn > 1.0, "the loop reacts to the naive dips: {sn:.2} vs {sr:.2} rpm");
    let worst =
        window(&robust.drive, t0, t1).map(|s| ((s.estimated_rpm - s.true_rpm) / s.true_rpm).abs()).fold(0.0, f64::max);
    eprintln!("robust estimator: worst error {:.3} %", 100.0 * worst);
    assert!(worst < 0.01, "robust estimate error {:.2} %", 100.0 * worst);
}

/// A jammed bar: the chain meets a fixed stop and the motor stalls. Stalled, the valve's flow can only
/// leak, so the line settles where Q_in = C_leak p, capped by the relief: at 90 rpm (u ≈ 0.46) that is
/// 15.4 MPa, below the 16 MPa relief; at 100 rpm (u ≈ 0.51) the relief caps it and the motor holds
/// D_r p_relief ≈ 127 N·m. Both against the hand calculation (`steady_state`); never above the relief.
/// Then the sensor sees no edge with the valve open and the controller closes the valve (it cannot tell
/// a jam from a stuck sensor; `spec/drive.md`).
#[test]
fn jammed_bar_stalls_the_motor_at_the_relief_pressure() {
    for setpoint in [90.0, 100.0] {
        let p = prepared(|c| {
            c.twin.duration_s = 6.0;
            c.twin.chain_start_s = 0.5;
            c.twin.setpoint_rpm = setpoint;
            c.jam.at_s = 3.0;
        });
        let o = run(&p);
        let plant = &p.twin.config.drive.plant;
        let relief = plant.relief_pa;
        assert!(o.max_pressure_pa <= relief * (1.0 + 1e-9), "{} Pa", o.max_pressure_pa);
        let stall: Vec<&DriveSample> = window(&o.drive, 3.6, 3.95).collect();
        let u = stall[0].valve_command;
        let expect = canetwin_drive::steady_state(plant, u, 1e6);
        assert!(expect.stalled);
        let torque = plant.displacement_m3_per_rad() * expect.pressure_pa;
        eprintln!(
            "{setpoint} rpm: valve {u:.4}, stall pressure {:.3} MPa (hand: {:.3} MPa, relief {:.0} MPa), motor torque {torque:.1} N m",
            stall[0].pressure_pa * 1e-6,
            expect.pressure_pa * 1e-6,
            relief * 1e-6
        );
        for s in &stall {
            assert!((s.pressure_pa - expect.pressure_pa).abs() < 0.002 * expect.pressure_pa, "{} Pa", s.pressure_pa);
            assert!(s.true_rpm.abs() < 0.05, "stalled: {} rpm", s.true_rpm);
            // The stop holds the motor torque, give or take the motor's static friction (which holds the
            // wheel whichever way the difference points: 1.3 × (1.5 + 0.01 · 127) N·m ≈ 3.6 N·m).
            assert!((s.load_torque_nm - torque).abs() < 0.05 * torque, "{} N m", s.load_torque_nm);
        }
        if setpoint == 100.0 {
            assert_eq!(expect.pressure_pa, relief);
            assert!((torque - 127.3).abs() < 0.1, "D_r p_relief = {torque} N m");
        } else {
            assert!(expect.pressure_pa < relief);
        }
        let last = o.drive.last().unwrap();
        assert!(last.controller_flags & flags::SAFE_STATE != 0 && last.valve_command == 0.0);
    }
}

/// A worn motor (leakage 10×): more of the flow leaks at the working pressure, so the valve must open
/// further; the loop finds the extra opening C_leak·9·p/Q_max and holds the speed.
#[test]
fn worn_motor_needs_more_valve_and_the_loop_finds_it() {
    let steady = |factor: f64| {
        let p = prepared(|c| {
            c.twin.duration_s = 6.0;
            c.twin.chain_start_s = 0.5;
            c.drive.faults.leakage_factor = factor;
        });
        let o = run(&p);
        let w: Vec<&DriveSample> = window(&o.drive, 4.0, 6.0).collect();
        let n = w.len() as f64;
        let mean = |f: fn(&DriveSample) -> f64| w.iter().map(|s| f(s)).sum::<f64>() / n;
        let early = window(&o.drive, 1.0, 1.5).map(|s| s.true_rpm / s.setpoint_rpm).fold(f64::MAX, f64::min);
        (mean(|s| s.true_rpm), mean(|s| s.valve_command), mean(|s| s.pressure_pa), early, p)
    };
    let (rpm_ok, u_ok, _, early_ok, _) = steady(1.0);
    let (rpm_worn, u_worn, p_worn, early_worn, p) = steady(10.0);
    let plant = &p.twin.config.drive.plant;
    let predicted = 9.0 * plant.leakage_m3_per_s_pa * p_worn / plant.valve_max_flow_m3_s;
    eprintln!(
        "valve {u_ok:.4} -> {u_worn:.4} (+{:.4}, predicted +{predicted:.4}); speed {rpm_ok:.2} / {rpm_worn:.2} rpm; \
         lowest speed/setpoint after the ramp {early_ok:.3} / {early_worn:.3}",
        u_worn - u_ok
    );
    assert!(((u_worn - u_ok) - predicted).abs() < 0.05 * predicted);
    assert!((rpm_worn - 90.0).abs() < 0.9 && (rpm_ok - 90.0).abs() < 0.9);
    assert!(early_worn < early_ok - 0.02, "the worn motor runs slow until the integrator catches up");
}

/// Supply pressure loss: the tractor's supply drops to 0.6 MPa, so the compensated valve can pass only
/// a fifth of its flow at the 0.4 MPa working pressure; the loop opens the valve fully, says it is
/// saturated, and the chain runs at the speed the hand calculation gives for the full valve.
#[test]
fn supply_loss_slows_the_chain_and_saturates_the_loop() {
    let p = prepared(|c| {
        c.twin.duration_s = 8.0;
        c.twin.chain_start_s = 0.5;
        c.drive.faults.supply_loss_from_s = Some(3.0);
        c.drive.faults.supply_loss_pa = 0.6e6;
    });
    let o = run(&p);
    let d = &p.twin.config.drive;
    let lost = d.faults.effective_params(&d.plant, 10.0);
    let expect = canetwin_drive::steady_state(&lost, 1.0, 0.0).omega_rad_s * 60.0 / (2.0 * std::f64::consts::PI);
    let late: Vec<&DriveSample> = window(&o.drive, 6.0, 8.0).collect();
    let mean = late.iter().map(|s| s.true_rpm).sum::<f64>() / late.len() as f64;
    eprintln!("after the supply loss: {mean:.2} rpm (hand calculation at full valve {expect:.2} rpm)");
    assert!((mean - expect).abs() < 0.01 * expect);
    assert!(late.iter().all(|s| s.controller_flags & flags::SATURATED != 0 && s.valve_command == 1.0));
    assert!(late.iter().all(|s| s.controller_flags & flags::SAFE_STATE == 0), "edges still come: no safe state");
}

fn field_log() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/field/tractor_ground_speed_1hz.csv");
    assert!(p.exists(), "{} is missing: the tests need ../shared beside the clone", p.display());
    p
}

/// The real field log, a 200 s slice with seven working passes: the chain follows ratio × ground speed while
/// working and stops at the headlands; the gaps of the log are reported.
#[test]
fn replays_the_field_log() {
    let p = prepared_with(
        |c| {
            c.twin.duration_s = 204.0;
            c.twin.chain_start_s = 4.0;
            c.twin.record_every_s = 0.1;
            c.twin.keep_hall = false;
            let m = &mut c.profile;
            m.time_column = "timestamp".into();
            m.time_format = TimeFormat::Datetime;
            m.speed_column = "wheel_speed_kmh".into();
            m.speed_unit = SpeedUnit::Kmh;
            m.state_column = "state".into();
            c.profile.offset_s = 4520.0;
        },
        Some(&field_log()),
    );
    let profile = p.profile.as_ref().unwrap();
    assert_eq!(profile.gaps.len(), 8, "gaps in the whole log (213 missing rows)");
    let o = run(&p);
    let sample = |t: f64| p.schedule.at(t);
    let (mut working, mut stopped, mut err2, mut n, mut worst_stop) = (0, 0, 0.0, 0, 0.0f64);
    for s in &o.drive {
        // Settled: the demand has been in this state for 2 s.
        let now = sample(s.t_s);
        let settled = (1..=20).all(|k| sample(s.t_s - 0.1 * k as f64).active == now.active);
        if !settled || s.t_s < 6.0 {
            continue;
        }
        if now.active && now.setpoint_rpm > 20.0 {
            working += 1;
            let target = 13.85 * now.ground_speed_mps * 3.6;
            let e = (s.true_rpm - target) / target;
            err2 += e * e;
            n += 1;
        } else if !now.active {
            stopped += 1;
            worst_stop = worst_stop.max(s.true_rpm);
        }
    }
    let rms = (err2 / n as f64).sqrt();
    eprintln!(
        "{working} working samples: tracking error {:.2} % rms; {stopped} headland samples, max {worst_stop:.2} rpm",
        100.0 * rms
    );
    assert!(working > 500 && stopped > 200);
    // The log's wheel speed jumps by up to ±0.3 km/h from second to second; the chain follows it with the
    // loop's lag of about 0.1 s.
    assert!(rms < 0.05, "tracking error {:.2} % rms", 100.0 * rms);
    assert!(worst_stop < 0.5, "the chain stops at the headlands: {worst_stop} rpm");
}

/// The planting rate: the controller sets the chain from ground speed, rpm = 60 · rate · v / (billets per
/// bar · bars per revolution): 3 billets/m at 6.5 km/h → 60 · 3 · 1.8056 / (1.3 · 2.75) = 90.91 rpm.
#[test]
fn planting_rate_sets_the_chain_from_ground_speed() {
    let p = prepared(|c| {
        c.twin.duration_s = 6.0;
        c.twin.chain_start_s = 0.5;
        c.twin.planting_rate_per_m = 3.0;
        c.twin.ground_speed_kmh = 6.5;
    });
    let o = run(&p);
    let expect = 60.0 * 3.0 * (6.5 / 3.6) / (1.3 * 2.75);
    let w: Vec<f64> = window(&o.drive, 4.0, 6.0).map(|s| s.true_rpm).collect();
    let mean = w.iter().sum::<f64>() / w.len() as f64;
    eprintln!("planting rate 3 /m at 6.5 km/h: {mean:.2} rpm (expected {expect:.2})");
    assert!((mean - expect).abs() < 0.01 * expect);
    assert!((p.nominal_spacing_m() - 1.0 / 3.0).abs() < 1e-12);
}

/// Real-time pacing: simulated time tracks the wall clock, and the pacing is reported.
#[test]
fn realtime_paces_to_the_wall_clock() {
    let p = prepared(|c| {
        c.twin.duration_s = 1.0;
        c.twin.realtime = true;
    });
    let t0 = std::time::Instant::now();
    let o = run(&p);
    let wall = t0.elapsed().as_secs_f64();
    eprintln!("realtime: 1 s simulated in {wall:.3} s; {:?}", o.pacing);
    assert!(o.pacing.realtime && (0.99..3.0).contains(&wall), "{wall} s");
}

/// Open loop (`imposed`): the demanded rpm is put on the wheel directly, no hydraulics; the Hall sensor
/// still sees it (edges every 60 / (N · rpm) s).
#[test]
fn open_loop_imposes_the_profile_on_the_wheel() {
    let dir = tempfile::tempdir().unwrap();
    let prof = dir.path().join("p.csv");
    std::fs::write(&prof, "t_s,rpm\n0,60\n2,60\n3,90\n10,90\n").unwrap();
    let p = prepared_with(
        |c| {
            c.twin.duration_s = 8.0;
            c.twin.chain_start_s = 1.0;
            c.twin.mode = canetwin_twin::cosim::ChainMode::Imposed;
        },
        Some(&prof),
    );
    let o = run(&p);
    for s in window(&o.drive, 1.05, 8.0) {
        let want = p.schedule.at(s.t_s - 1e-9).setpoint_rpm;
        assert!((s.true_rpm - want).abs() < 0.2, "{} s: {} rpm vs {want}", s.t_s, s.true_rpm);
        assert!(s.pressure_pa.is_nan(), "no hydraulics in open loop");
    }
    let (lo, hi) = min_max(&hall_rpm(&o, 12.0, 5.0, 8.0));
    assert!(lo > 89.0 && hi < 91.0, "{lo}..{hi}");
}
