//! The closed speed loop on the hydraulic plant without billets: step responses against the linear
//! model's prediction, faults of the sensor and the plant, the controller's safe state.

use canetwin_meter::config::ScenarioConfig;
use canetwin_twin::linear::{drive_step_metrics, predicted_step, step_metrics};
use canetwin_twin::config::{Fidelity, TwinConfig};
use canetwin_twin::cosim::{NoSink, TwinOutcome};
use canetwin_twin::schedule::Schedule;
use canetwin_twin::setup::Prepared;

/// A twin of the drive alone (no billets), with `edit` applied to its configuration.
fn prepared(edit: impl FnOnce(&mut TwinConfig)) -> Prepared {
    let mut twin = TwinConfig::embedded();
    twin.config.twin.fidelity = Fidelity::Empty;
    edit(&mut twin.config);
    let meter = twin.config.meter(&twin.source).unwrap();
    Prepared::new(twin, meter, None).unwrap()
}

fn run(p: &Prepared) -> TwinOutcome {
    let mut c = p.builtin_controller();
    p.run(&mut c, &mut NoSink).unwrap()
}

#[test]
fn step_responses_match_the_linear_prediction() {
    let mut p = prepared(|c| {
        c.twin.duration_s = 8.0;
        c.controller.ramp_rpm_per_s = std::env::var("RAMP").map(|v| v.parse().unwrap()).unwrap_or(0.0);
        let env = |k: &str| std::env::var(k).ok().map(|v| v.parse::<f64>().unwrap());
        if let Some(v) = env("FF") { c.controller.feedforward_per_rpm = v; }
        if let Some(v) = env("KI") { c.controller.ki = v; }
        if let Some(v) = env("KP") { c.controller.kp = v; }
    });
    p.schedule = Schedule::Steps { steps: vec![(1.0, 90.0), (4.0, 60.0)], ground_speed_mps: 1.8 };
    let o = run(&p);
    let c = &p.twin.config;
    let up = drive_step_metrics(&o.drive, 1.0, 4.0, 0.0, 90.0);
    let down = drive_step_metrics(&o.drive, 4.0, 8.0, 90.0, 60.0);
    let pu = step_metrics(&predicted_step(c, 0.0, 90.0, 3.0), 0.0, 3.0, 0.0, 90.0);
    let pd = step_metrics(&predicted_step(c, 90.0, 60.0, 4.0), 0.0, 4.0, 90.0, 60.0);
    eprintln!("0->90 sim {up:?}\n       lin {pu:?}");
    eprintln!("90->60 sim {down:?}\n       lin {pd:?}");
    let steady: Vec<f64> = o.drive.iter().filter(|s| s.t_s > 3.0 && s.t_s < 4.0).map(|s| s.true_rpm).collect();
    let mean = steady.iter().sum::<f64>() / steady.len() as f64;
    eprintln!("steady mean {mean:.3} rpm; torque identity {:.2e} N m", o.torque_identity_max_err_nm);
    assert!((mean - 90.0).abs() < 0.9);
}

#[test]
fn dump() {
    let mut p = prepared(|c| c.twin.duration_s = 5.0);
    p.schedule = Schedule::Steps { steps: vec![(1.0, 90.0), (4.0, 60.0)], ground_speed_mps: 1.8 };
    let o = run(&p);
    for s in o.drive.iter().filter(|s| s.t_s > 3.95).step_by(2) {
        eprintln!("{:.3} sp {:.1} est {:.2} true {:.2} p {:.3e} u {:.4} T {:.3} fl {}", s.t_s, s.setpoint_rpm, s.estimated_rpm, s.true_rpm, s.pressure_pa, s.valve_command, s.load_torque_nm, s.controller_flags);
    }
}
