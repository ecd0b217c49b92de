//! The Hall sensor: edge counts, intervals, faults, timer wrap, determinism and ordering under jitter.

use canetwin_drive::{HallConfig, HallEdge, HallFaults, HallSensor};
use proptest::prelude::*;
use std::f64::consts::PI;

const DT: f64 = 40e-6;
/// 90 rpm (rad/s).
const W90: f64 = 90.0 * 2.0 * PI / 60.0;

fn config(jitter_s: f64, faults: HallFaults) -> HallConfig {
    HallConfig { jitter_s, faults, ..HallConfig::default() }
}

/// Edges of a wheel turning at constant speed `w` (rad/s) from angle 0 at t = 0, stepped at 40 µs over
/// `[0, duration)`, then flushed.
fn constant_speed(sensor: &mut HallSensor, w: f64, duration: f64) -> Vec<HallEdge> {
    let mut out = Vec::new();
    let n = (duration / DT).round() as usize;
    for i in 0..n {
        let (t0, t1) = (i as f64 * DT, (i + 1) as f64 * DT);
        sensor.advance(t0, w * t0, t1, w * t1, &mut out);
    }
    let t = n as f64 * DT;
    sensor.advance(t, w * t, t + 1.0, w * t, &mut out);
    out
}

/// Revolutions of 90 rpm in `duration` (s) is 1.5 × duration; the run stops short of a magnet.
fn revs(duration: f64) -> f64 {
    W90 * duration / (2.0 * PI)
}

#[test]
fn one_edge_per_magnet_per_revolution_at_the_interpolated_times() {
    let mut s = HallSensor::new(config(0.0, HallFaults::default()));
    let duration = 100.0 / 1.5 - 1e-3; // just under 100 revolutions
    let edges = constant_speed(&mut s, W90, duration);
    assert_eq!(edges.len(), 1200);
    let slot = 2.0 * PI / 12.0;
    for (i, e) in edges.iter().enumerate() {
        assert_eq!(e.magnet, (i % 12) as u32);
        assert!(!e.spurious);
        // Exact crossing time of magnet i (linear interpolation of a linear trajectory): to rounding.
        let t = i as f64 * slot / W90;
        assert!((e.t_s - t).abs() < 1e-9, "edge {i}: {} vs {t}", e.t_s);
        assert_eq!(e.ticks, (e.t_s * 1e6).floor() as u32);
    }
    assert!((revs(duration) - 100.0).abs() < 1e-2);
}

/// At constant speed with σ = 20 µs: the mean interval is 60/(N·rpm) = 55.556 ms within 4 standard errors
/// (σ√2/√n ≈ 0.8 µs), their spread is σ√2 = 28.3 µs within 10 % (n = 1199: the standard error of a
/// standard deviation is ~2 %; the 1 µs tick adds 0.3 µs² of variance), and timer intervals agree.
#[test]
fn intervals_match_the_speed_within_the_jitter() {
    let mut s = HallSensor::new(HallConfig::default());
    let edges = constant_speed(&mut s, W90, 100.0 / 1.5 - 1e-3);
    assert_eq!(edges.len(), 1200);
    let dts: Vec<f64> = edges.windows(2).map(|w| w[1].t_s - w[0].t_s).collect();
    let n = dts.len() as f64;
    let mean = dts.iter().sum::<f64>() / n;
    let sd = (dts.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let nominal = 60.0 / (12.0 * 90.0);
    let se = 20e-6 * 2f64.sqrt() / n.sqrt();
    assert!((mean - nominal).abs() < 4.0 * se, "mean {mean} vs {nominal}");
    assert!((sd / (20e-6 * 2f64.sqrt()) - 1.0).abs() < 0.1, "sd {sd}");
    for w in edges.windows(2) {
        let ticks = w[1].ticks.wrapping_sub(w[0].ticks) as f64;
        assert!((ticks - (w[1].t_s - w[0].t_s) * 1e6).abs() <= 1.0);
    }
}

#[test]
fn missing_magnet_gives_n_minus_1_edges_per_revolution() {
    let faults = HallFaults { missing_magnet: Some(7), ..HallFaults::default() };
    let mut s = HallSensor::new(config(0.0, faults));
    let edges = constant_speed(&mut s, W90, 100.0 / 1.5 - 1e-3);
    assert_eq!(edges.len(), 1100);
    assert!(edges.iter().all(|e| e.magnet != 7));
    let nominal = 60.0 / (12.0 * 90.0);
    let long = edges.windows(2).filter(|w| ((w[1].t_s - w[0].t_s) / nominal - 2.0).abs() < 1e-6).count();
    assert_eq!(long, 100, "one double interval per revolution");
}

#[test]
fn stuck_sensor_gives_no_edges_from_then_on() {
    let faults = HallFaults { stuck_from_s: Some(10.0), ..HallFaults::default() };
    let mut s = HallSensor::new(config(20e-6, faults));
    let edges = constant_speed(&mut s, W90, 20.0);
    assert!(edges.iter().all(|e| e.t_s < 10.0));
    assert!((edges.len() as i64 - 180).abs() <= 1, "{} edges in 10 s", edges.len());
    let mut s = HallSensor::new(config(20e-6, HallFaults { stuck_from_s: Some(0.0), ..HallFaults::default() }));
    assert!(constant_speed(&mut s, W90, 5.0).is_empty());
}

/// Double pulses at probability 0.2 over 6000 edges: the rate is within 4 binomial standard errors
/// (√(0.2·0.8/6000) = 0.52 %), each spurious edge 0.5 ms after its real one, same magnet.
#[test]
fn double_pulses_come_at_the_given_rate_and_delay() {
    let faults = HallFaults { double_pulse_probability: 0.2, ..HallFaults::default() };
    let mut s = HallSensor::new(config(20e-6, faults));
    let edges = constant_speed(&mut s, W90, 500.0 - 1e-3);
    let real: Vec<&HallEdge> = edges.iter().filter(|e| !e.spurious).collect();
    assert_eq!(real.len(), 9000);
    let spurious = edges.len() - real.len();
    let rate = spurious as f64 / real.len() as f64;
    assert!((rate - 0.2).abs() < 4.0 * (0.2_f64 * 0.8 / 9000.0).sqrt(), "rate {rate}");
    for w in edges.windows(2) {
        if w[1].spurious {
            assert!(!w[0].spurious && w[0].magnet == w[1].magnet);
            assert!((w[1].t_s - w[0].t_s - 0.5e-3).abs() < 1e-9, "{:?}", w);
        }
    }
}

/// The 32-bit 1 MHz timer wraps at 2³² µs = 4294.967296 s: an edge 2.5 µs before the wrap latches
/// 4294967293, the next one (55.556 ms later) a small count, and the wrapping difference is the interval.
#[test]
fn timer_wraps_at_2_pow_32_ticks() {
    let mut s = HallSensor::new(config(0.0, HallFaults::default()));
    let slot = 2.0 * PI / 12.0;
    let t_star = (4_294_967_296.0 - 2.5) / 1e6;
    let theta = |t: f64| 5.0 * slot + W90 * (t - t_star);
    let mut out = Vec::new();
    let t_start = t_star - 0.2;
    for i in 0..10_000 {
        let (t0, t1) = (t_start + i as f64 * DT, t_start + (i + 1) as f64 * DT);
        s.advance(t0, theta(t0), t1, theta(t1), &mut out);
    }
    let k = out.iter().position(|e| e.magnet == 5).expect("the edge at the wrap");
    assert!((out[k].t_s - t_star).abs() < 1e-8);
    assert_eq!(out[k].ticks, 4_294_967_293);
    let next = out[k + 1];
    assert_eq!(next.ticks, ((next.t_s * 1e6).floor() - 4_294_967_296.0) as u32);
    assert!(next.ticks < 60_000);
    let interval = next.ticks.wrapping_sub(out[k].ticks);
    assert!((f64::from(interval) - 1e6 * 60.0 / (12.0 * 90.0)).abs() <= 1.0, "{interval}");
    assert_eq!(s.ticks_at(4294.967296 + 1e-7), 0);
}

#[test]
fn same_seed_same_edges() {
    let faults = HallFaults { double_pulse_probability: 0.3, ..HallFaults::default() };
    let run =
        |seed| constant_speed(&mut HallSensor::new(HallConfig { seed, ..config(20e-6, faults.clone()) }), W90, 10.0);
    assert_eq!(run(7), run(7));
    assert_ne!(run(7), run(8));
}

/// Spacing error e: magnet k at 2πk/N + (−1)^k e, so intervals alternate (slot − 2e)/ω, (slot + 2e)/ω.
#[test]
fn spacing_error_alternates_intervals() {
    let e = 0.01;
    let mut s = HallSensor::new(config(0.0, HallFaults { spacing_error_rad: e, ..HallFaults::default() }));
    let edges = constant_speed(&mut s, W90, 10.0);
    let slot = 2.0 * PI / 12.0;
    for w in edges.windows(2) {
        let expected = if w[0].magnet % 2 == 0 { slot - 2.0 * e } else { slot + 2.0 * e } / W90;
        assert!((w[1].t_s - w[0].t_s - expected).abs() < 1e-9);
    }
}

#[test]
fn no_edges_without_forward_motion() {
    let mut s = HallSensor::new(config(0.0, HallFaults::default()));
    let mut out = Vec::new();
    s.advance(0.0, 1.0, 1.0, 1.0, &mut out);
    s.advance(1.0, 1.0, 2.0, 0.1, &mut out);
    assert!(out.is_empty() && s.pending() == 0);
    // Stopped exactly on a magnet: no edge until it moves past.
    let a = 2.0 * PI / 12.0;
    s.advance(2.0, a, 3.0, a, &mut out);
    assert!(out.is_empty());
    s.advance(3.0, a, 3.1, a + 0.1, &mut out);
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].t_s, 3.0);
}

/// Forward crossings of magnets (angles 2πk/N + (−1)^k e) in [θs, θe), counted independently.
fn crossings(n: u32, e: f64, theta_s: f64, theta_e: f64) -> usize {
    (0..n)
        .map(|k| {
            let a = 2.0 * PI * f64::from(k) / f64::from(n) + if k % 2 == 0 { e } else { -e };
            let first = ((theta_s - a) / (2.0 * PI)).ceil();
            let last = ((theta_e - a) / (2.0 * PI)).ceil();
            (last - first).max(0.0) as usize
        })
        .sum()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Under any jitter (up to 2 ms, far above the step), double pulses and irregular steps and speeds, the
    /// edges come out in time order, each call's before its t1, with the timer value of their time, and
    /// every forward crossing gives exactly one real edge.
    #[test]
    fn edges_are_ordered_and_complete_under_jitter(
        seed in any::<u64>(),
        jitter in prop_oneof![Just(0.0), 0.0..2e-3],
        double in 0.0..1.0_f64,
        spacing in -0.2..0.2_f64,
        steps in prop::collection::vec((1e-6..2e-3_f64, prop_oneof![Just(0.0), 0.0..200.0_f64]), 1..400),
    ) {
        let faults = HallFaults { double_pulse_probability: double, spacing_error_rad: spacing, ..HallFaults::default() };
        let mut s = HallSensor::new(HallConfig { seed, ..config(jitter, faults) });
        let (mut t, mut th) = (1.0, 0.3);
        let mut last = f64::MIN;
        let mut all = Vec::new();
        for &(dt, w) in &steps {
            let mut out = Vec::new();
            s.advance(t, th, t + dt, th + w * dt, &mut out);
            for e in &out {
                prop_assert!(e.t_s >= last && e.t_s < t + dt);
                if jitter == 0.0 && double == 0.0 {
                    prop_assert!(e.t_s >= t, "without jitter every edge is in its own step");
                }
                prop_assert_eq!(e.ticks, s.ticks_at(e.t_s));
                last = e.t_s;
            }
            all.extend(out);
            t += dt;
            th += w * dt;
        }
        let mut out = Vec::new();
        s.advance(t, th, t + 100.0, th, &mut out);
        prop_assert!(out.iter().all(|e| e.t_s >= last) && s.pending() == 0);
        all.extend(out);
        prop_assert!(all.windows(2).all(|w| w[0].t_s <= w[1].t_s));
        let real = all.iter().filter(|e| !e.spurious).count();
        prop_assert_eq!(real, crossings(12, spacing, 0.3, th));
    }
}
