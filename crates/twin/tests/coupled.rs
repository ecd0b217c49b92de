//! The twin with the DEM seed meter: the drive holds 90 rpm under the billets' load, the torque identity
//! holds every step, the bars' load shows in the motor's torque, and the result does not depend on the
//! number of DEM threads.

use canetwin_meter::config::ScenarioConfig;
use canetwin_twin::config::{Fidelity, TwinConfig};
use canetwin_twin::cosim::{NoSink, TwinOutcome};
use canetwin_twin::setup::Prepared;

fn prepared(duration_s: f64, fidelity: Fidelity) -> Prepared {
    let mut twin = TwinConfig::embedded();
    twin.config.twin.duration_s = duration_s;
    twin.config.twin.fidelity = fidelity;
    let mut meter = twin.config.meter(&twin.source).unwrap();
    meter.config.simulation.end_time_s = duration_s;
    assert_eq!((meter.config.chain.angle_deg, meter.config.billets.count), (117.0, 200));
    Prepared::new(twin, meter, None).unwrap()
}

fn run_in(p: &Prepared, threads: usize) -> TwinOutcome {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    let mut c = p.builtin_controller();
    pool.install(|| p.run(&mut c, &mut NoSink)).unwrap()
}

/// 200 billets at 117°: the chain starts at 4 s, ramps to 90 rpm by 4.45 s and is judged from 6.5 s on.
#[test]
fn holds_90_rpm_under_the_dem_load_with_the_torque_identity_every_step() {
    let p = prepared(10.0, Fidelity::Dem);
    let o = run_in(&p, 2);
    let empty = run_in(&prepared(10.0, Fidelity::Empty), 1);
    // The identity T_load = lever · Σ bar forces + T_chain, checked inside every drive step.
    assert!(o.torque_identity_max_err_nm <= 1e-9, "{} N m", o.torque_identity_max_err_nm);
    // Wheel speed as the Hall sensor sees it, each interval between edges: within ±1 % of 90 rpm.
    let n = p.twin.config.drive.hall.magnets as f64;
    let hall: Vec<f64> = o.hall_s.windows(2).filter(|w| w[1] >= 6.5).map(|w| 60.0 / (n * (w[1] - w[0]))).collect();
    let (lo, hi) = hall.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    eprintln!("{} Hall intervals after 6.5 s: {lo:.2} .. {hi:.2} rpm", hall.len());
    assert!(hall.len() > 50 && lo > 89.1 && hi < 90.9, "{lo:.2} .. {hi:.2} rpm");
    // The bars' load: the motor's load torque over the empty chain's (chain friction alone).
    let mean = |o: &TwinOutcome, t0: f64, t1: f64| {
        let v: Vec<f64> = o.drive.iter().filter(|s| s.t_s >= t0 && s.t_s < t1).map(|s| s.load_torque_nm).collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let before = mean(&o, 2.0, 4.0);
    let (with, without) = (mean(&o, 6.5, 10.0), mean(&empty, 6.5, 10.0));
    eprintln!("load torque: {before:.3} N m at rest, {with:.3} N m running in the bed, {without:.3} N m empty chain");
    assert!(with - without > 0.02, "the billets load the bars: {with:.3} vs {without:.3} N m");
    assert!(with - without < 1.0, "the billets' share is small (spec: 0.05-0.5 N m): {:.3}", with - without);
    assert!(o.fills.len() >= 15, "{} bars counted", o.fills.len());
}

/// Same configuration and seed, 1 or 2 DEM threads: bitwise the same drive, Hall edges and fills.
#[test]
fn identical_for_any_thread_count() {
    let p = prepared(5.0, Fidelity::Dem);
    let (a, b) = (run_in(&p, 1), run_in(&p, 2));
    assert!(!a.hall_s.is_empty() && a.drive.len() == 500);
    assert_eq!(a.drive, b.drive);
    assert_eq!(a.hall_s, b.hall_s);
    assert_eq!(a.fills, b.fills);
    assert_eq!(a.row, b.row);
}
