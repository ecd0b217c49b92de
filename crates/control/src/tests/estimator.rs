use super::sim::{Rng, Wheel};
use crate::estimator::*;

const P: f64 = 0.01; // control period, s

fn constant(rpm: f64) -> impl Fn(f64) -> f64 {
    move |_| rpm
}

fn t_method(hz: u32) -> TMethod {
    TMethod::new(TMethodConfig { timer_hz: hz, ..Default::default() })
}

fn robust(average_revolution: bool) -> Robust {
    Robust::new(RobustConfig { average_revolution, ..Default::default() })
}

/// Largest |estimate − rpm| over `phases` random wheel phases, from `settle_s` to `run_s`.
fn max_error(
    make: &dyn Fn() -> AnyEstimator,
    rpm: f64,
    hz: f64,
    phases: usize,
    settle_s: f64,
    run_s: f64,
) -> (f64, usize) {
    let mut rng = Rng(7);
    let (mut worst, mut samples) = (0.0_f64, 0);
    for _ in 0..phases {
        let mut w = Wheel::new(12, rng.uniform(), 1);
        w.timer_hz = hz;
        w.tick0 = rng.next_u64() as u32;
        let mut est = make();
        let periods = libm::round(run_s / P) as usize;
        for k in 0..periods {
            let n = w.feed(&mut est, P, &constant(rpm));
            if k as f64 * P >= settle_s {
                worst = worst.max((n - rpm).abs());
                samples += 1;
            }
        }
    }
    (worst, samples)
}

#[test]
fn resolution_formulas() {
    // 90 rpm, 12 magnets, 1 MHz: period 55 556 ticks, so Δn = 90²·12/60e6 = 1.62e-3 rpm.
    assert!((t_method_resolution_rpm(90.0, 12, 1_000_000) - 1.62e-3).abs() < 1e-9);
    assert!((m_method_resolution_rpm(12, 0.5) - 10.0).abs() < 1e-12);
}

#[test]
fn t_method_quantisation_matches_formula() {
    // Speeds whose period in ticks is far from an integer, so both neighbouring tick counts occur.
    for (rpm, hz) in [(11.0, 1e6), (37.0, 1e6), (93.0, 1e6), (181.0, 1e6), (93.0, 1e4), (37.0, 2e4)] {
        let edge_s = 60.0 / (12.0 * rpm);
        let make = || AnyEstimator::T(t_method(hz as u32));
        let (worst, samples) = max_error(&make, rpm, hz, 150, 2.5 * edge_s, 6.0 * edge_s);
        let ratio = worst / t_method_resolution_rpm(rpm, 12, hz as u32);
        assert!(samples > 100 && (0.5..=1.01).contains(&ratio), "{rpm} rpm at {hz} Hz: error/Δn = {ratio}");
    }
}

#[test]
fn m_method_quantisation_matches_formula() {
    // 12 magnets over 0.5 s: 0.1 edges per rpm, non-integer counts at these speeds.
    for rpm in [23.0, 57.0, 93.0, 147.0] {
        let make = || AnyEstimator::M(MMethod::new(MMethodConfig::default()));
        let (worst, samples) = max_error(&make, rpm, 1e6, 60, 0.5, 1.5);
        let ratio = worst / m_method_resolution_rpm(12, 0.5);
        assert!(samples > 100 && (0.5..=1.01).contains(&ratio), "{rpm} rpm: error/Δn = {ratio}");
    }
}

#[test]
fn m_method_window_follows_config() {
    let m = MMethod::new(MMethodConfig { window_s: 0.2, period_s: 0.005, ..Default::default() });
    assert_eq!(m.window_periods(), 40);
    let m = MMethod::new(MMethodConfig { window_s: 1e9, ..Default::default() });
    assert_eq!(m.window_periods(), MAX_WINDOW_PERIODS);
}

#[test]
fn mt_method_is_accurate_with_jitter() {
    let mut w = Wheel::new(12, 0.3, 5);
    w.jitter_s = 20e-6;
    let mut est = MtMethod::new(MtMethodConfig::default());
    for k in 0..300 {
        let n = w.feed(&mut est, P, &constant(90.0));
        if k > 30 {
            assert!((n - 90.0).abs() < 0.2, "{n}");
        }
    }
}

/// A missing magnet: the T-method dips to about half speed once per revolution; the robust estimator repairs
/// the gap and stays within 1 %.
#[test]
fn missing_magnet_dips_t_method_not_robust() {
    for avg in [true, false] {
        let mut w = Wheel::new(12, 0.41, 3);
        w.missing = Some(5);
        w.jitter_s = 20e-6;
        let (mut t, mut r) = (t_method(1_000_000), robust(avg));
        let (mut dips, mut low, mut was_low, mut t_min) = (0, false, false, f64::MAX);
        for k in 0..400 {
            let e = w.run(P, 1e-4, &constant(90.0));
            for &tick in &e.ticks[..e.count as usize] {
                t.on_edge(tick);
                r.on_edge(tick);
            }
            let (nt, nr) = (t.update(e.now), r.update(e.now));
            if k < 100 {
                continue; // 1 s to fill a revolution
            }
            assert!((nr - 90.0).abs() < 0.9, "robust (average {avg}) read {nr} at {k}");
            t_min = t_min.min(nt);
            low = nt < 0.75 * 90.0;
            if low && !was_low {
                dips += 1;
            }
            was_low = low;
        }
        let _ = low;
        // 3 s at 1.5 rev/s: 4 or 5 gaps; the repaired pair is half speed (45 rpm).
        assert!((4..=5).contains(&dips), "T-method dips: {dips}");
        assert!((t_min - 45.0).abs() < 1.0, "T-method minimum {t_min}");
        assert!((4..=6).contains(&(r.rejected_edges())), "repairs {}", r.rejected_edges());
    }
}

#[test]
fn robust_discards_double_pulses() {
    let mut w = Wheel::new(12, 0.2, 9);
    w.double_every = 7;
    w.double_delay_s = 3e-3;
    w.jitter_s = 20e-6;
    let (mut t, mut r) = (t_method(1_000_000), robust(true));
    let mut t_max = 0.0_f64;
    for k in 0..400 {
        let e = w.run(P, 1e-4, &constant(90.0));
        for &tick in &e.ticks[..e.count as usize] {
            t.on_edge(tick);
            r.on_edge(tick);
        }
        let (nt, nr) = (t.update(e.now), r.update(e.now));
        t_max = t_max.max(nt);
        if k >= 100 {
            assert!((nr - 90.0).abs() < 0.9, "robust read {nr} at {k}");
        }
    }
    // 4 s × 18 edges/s / 7 ≈ 10 echoes, each discarded once; the T-method reads one as ~1700 rpm.
    assert!((9..=11).contains(&r.rejected_edges()), "rejections {}", r.rejected_edges());
    assert!(t_max > 1000.0, "T-method max {t_max}");
}

fn ramp(t: f64) -> f64 {
    if t < 1.0 {
        90.0
    } else if t < 2.0 {
        90.0 - 60.0 * (t - 1.0)
    } else {
        30.0
    }
}

/// A real deceleration 90 → 30 rpm in 1 s is accepted, not repaired: no rejection, and the last-period estimate
/// stays between the speed now and the speed two edge periods ago (where a period measurement belongs).
#[test]
fn robust_accepts_real_deceleration() {
    for avg in [false, true] {
        let mut w = Wheel::new(12, 0.77, 11);
        w.jitter_s = 20e-6;
        let mut r = robust(avg);
        for k in 0..500 {
            let n = w.feed(&mut r, P, &ramp);
            let t = (k + 1) as f64 * P;
            if !avg && t > 0.5 {
                let lag = 2.0 * 60.0 / (12.0 * ramp(t)) + P;
                assert!(n > 0.98 * ramp(t) && n < 1.02 * ramp(t - lag), "t {t}: {n} vs {}", ramp(t));
            }
            if t > 2.5 + if avg { 2.0 } else { 0.0 } {
                assert!((n - 30.0).abs() < 0.3, "average {avg}, t {t}: {n}");
            }
        }
        assert_eq!(r.rejected_edges(), 0, "average {avg}");
    }
}

#[test]
fn timer_wrap_gives_correct_speeds() {
    let makers: [fn() -> AnyEstimator; 4] = [
        || AnyEstimator::T(TMethod::new(TMethodConfig::default())),
        || AnyEstimator::Mt(MtMethod::new(MtMethodConfig::default())),
        || AnyEstimator::Robust(Robust::new(RobustConfig::default())),
        || AnyEstimator::M(MMethod::new(MMethodConfig::default())),
    ];
    for (i, make) in makers.iter().enumerate() {
        let mut w = Wheel::new(12, 0.5, 2);
        w.tick0 = u32::MAX - 1_200_000; // wraps 1.2 s in
        let mut est = make();
        let tol = if i == 3 { m_method_resolution_rpm(12, 0.5) } else { 0.01 };
        for k in 0..250 {
            let n = w.feed(&mut est, P, &constant(90.0));
            if k > 100 {
                assert!((n - 90.0).abs() <= tol, "estimator {i} at {k}: {n}");
            }
        }
    }
}

/// ±3 % magnet spacing error: the revolution average cancels it exactly, the T-method ripples by it, and no
/// edge is rejected.
#[test]
fn spacing_error_is_cancelled_by_revolution_average() {
    let mut rng = Rng(42);
    let mut w = Wheel::new(12, 0.1, 4);
    for s in w.spacing.iter_mut().take(12) {
        *s = 0.06 * (rng.uniform() - 0.5);
    }
    let (mut t, mut avg, mut last) = (t_method(1_000_000), robust(true), robust(false));
    let (mut t_dev, mut last_dev) = (0.0_f64, 0.0_f64);
    for k in 0..400 {
        let e = w.run(P, 1e-4, &constant(90.0));
        for &tick in &e.ticks[..e.count as usize] {
            t.on_edge(tick);
            avg.on_edge(tick);
            last.on_edge(tick);
        }
        let (nt, na, nl) = (t.update(e.now), avg.update(e.now), last.update(e.now));
        if k > 100 {
            assert!((na - 90.0).abs() < 0.01, "averaged {na}");
            t_dev = t_dev.max((nt - 90.0).abs());
            last_dev = last_dev.max((nl - 90.0).abs());
        }
    }
    assert!(t_dev > 1.0 && last_dev > 1.0, "spacing ripple {t_dev} {last_dev}");
    assert_eq!(avg.rejected_edges() + last.rejected_edges(), 0);
}

/// A stopping wheel reads decelerating, then 0 after the timeout, with every estimator that times.
#[test]
fn stopping_wheel_reads_decelerating_then_zero() {
    let stop = |t: f64| if t < 1.0 { 90.0 } else { 0.0 };
    let makers: [fn() -> AnyEstimator; 3] = [
        || AnyEstimator::T(TMethod::new(TMethodConfig::default())),
        || AnyEstimator::Mt(MtMethod::new(MtMethodConfig::default())),
        || AnyEstimator::Robust(Robust::new(RobustConfig::default())),
    ];
    for (i, make) in makers.iter().enumerate() {
        let mut w = Wheel::new(12, 0.5, 2);
        let mut est = make();
        let mut prev = f64::MAX;
        for k in 0..200 {
            let n = w.feed(&mut est, P, &stop);
            let t = (k + 1) as f64 * P;
            if t > 1.0 {
                assert!(n <= prev + 1e-9, "estimator {i} rose at {t}: {n}");
                prev = n;
            }
            if (1.3..1.45).contains(&t) {
                // Bounded by the silence: 5 rpm·s / (t − 1) for one period, 2.4 periods for the robust one.
                let k = if i == 2 { 2.4 } else { 1.0 };
                assert!(n > 0.0 && n <= k * 5.0 / (t - 1.0 - P), "estimator {i} at {t}: {n}");
            }
            if t > 1.6 {
                assert_eq!(n, 0.0, "estimator {i} at {t}");
            }
        }
    }
}

/// More than 16 edges in a period (64 magnets at 2000 rpm: 21 per 10 ms): the lost edges never make a bogus
/// long period.
#[test]
fn lost_edges_beyond_sixteen_captures() {
    for kind in [EstimatorKind::T, EstimatorKind::M, EstimatorKind::Mt, EstimatorKind::Robust] {
        let mut w = Wheel::new(64, 0.3, 8);
        let mut est = kind.build(64, 1_000_000, P);
        let mut lost = 0;
        for k in 0..150 {
            let e = w.run(P, 1e-5, &constant(2000.0));
            lost += e.count.saturating_sub(16);
            for &tick in &e.ticks[..(e.count as usize).min(16)] {
                est.on_edge(tick);
            }
            est.on_lost_edges(e.count.saturating_sub(16));
            let n = est.update(e.now);
            let tol = if kind == EstimatorKind::M {
                m_method_resolution_rpm(64, 0.5)
            } else {
                t_method_resolution_rpm(2000.0, 64, 1_000_000)
            };
            if k > 60 {
                assert!((n - 2000.0).abs() <= tol, "{kind:?} at {k}: {n}");
            }
        }
        assert!(lost > 500);
        assert_eq!(est.rejected_edges(), 0, "{kind:?}");
    }
}

#[test]
fn robust_resynchronises_after_consecutive_rejections() {
    // Edges every 10 000 ticks, then suddenly every 20 000 (the speed halves at once, as in a jam): the first
    // three long periods look like missing edges and are repaired, the fourth re-synchronises.
    let mut r = robust(false);
    let mut tick = 0_u32;
    for _ in 0..10 {
        tick += 10_000;
        r.on_edge(tick);
    }
    let fast = r.update(tick);
    assert!((fast - 500.0).abs() < 1e-9, "{fast}");
    for i in 0..4 {
        tick += 20_000;
        r.on_edge(tick);
        let n = r.update(tick);
        let expected = if i < 3 { 500.0 } else { 250.0 };
        assert!((n - expected).abs() < 1e-9, "edge {i}: {n}");
    }
    assert_eq!(r.rejected_edges(), 3);
    // Two more periods to judge by again; then a spurious edge right after a real one is discarded and the
    // next period is timed from the real edge.
    for _ in 0..2 {
        tick += 20_000;
        r.on_edge(tick);
    }
    r.on_edge(tick + 500);
    tick += 20_000;
    r.on_edge(tick);
    assert!((r.update(tick) - 250.0).abs() < 1e-9);
    assert_eq!(r.rejected_edges(), 4);
}

#[test]
fn kinds_build_with_their_settings() {
    let mut e = EstimatorKind::default().build(12, 1_000_000, P);
    assert!(matches!(e, AnyEstimator::Robust(_)));
    assert_eq!(e.timer_hz(), Some(1_000_000));
    e.set_timer_hz(2_000_000);
    assert_eq!(e.timer_hz(), Some(2_000_000));
    assert_eq!(EstimatorKind::M.build(12, 1_000_000, P).timer_hz(), None);
    assert_eq!(e.update(0), 0.0);
}
