//! The drive and sensor side: Hall intervals (`hall_intervals`), the pressure spectrum (`drive_spectrum`)
//! and the flow the motor does not turn into speed against the pressure (`speed_vs_load`).

use crate::data::{DriveSeries, Observed, SETTLE_S, interpolate};
use canetwin_meter::stats::{gamma_q, median, median_in_place};

/// Interval ratio (to the local median) above which a Hall interval counts as long (a missing edge).
pub const LONG_RATIO: f64 = 1.5;
/// Interval ratio below which a Hall interval counts as short (a spurious edge).
pub const SHORT_RATIO: f64 = 0.6;
/// How far (relative) a fault's pattern may be from its exact form: a spurious edge's short interval and
/// its neighbour add up to the intervals just outside them, a missing edge's interval is twice them.
pub const PATTERN_TOLERANCE: f64 = 0.15;

/// The Hall intervals of steady running, classified.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HallStats {
    /// Intervals.
    pub intervals: usize,
    /// Long ones (ratio > [`LONG_RATIO`]) with a missing edge's pattern: about twice the intervals on
    /// either side ([`missing_edge`]).
    pub long: usize,
    /// Short ones (ratio < [`SHORT_RATIO`]) with a spurious edge's pattern: with a neighbour they make up
    /// about one of the intervals just outside the pair ([`spurious_edge`]).
    pub short: usize,
    /// Long or short ones without a fault's pattern: the wheel itself stopping or surging (a jammed
    /// bed holds the chain, the pressure builds and the chain runs away when it gives), not the sensor.
    pub transient: usize,
    /// Robust standard deviation of the normal intervals' ratio (1.4826 × MAD).
    pub jitter: f64,
    /// Magnet under the sensor at the middle of each long interval (by the wheel's angle).
    pub long_magnets: Vec<u32>,
    /// Ratios of all intervals (for plots), with their times (s).
    pub ratios: Vec<(f64, f64)>,
}

/// Classifies the intervals between the Hall edges after the start-up: each against the median of the
/// 2N + 1 intervals around it.
pub fn hall_stats(obs: &Observed) -> HallStats {
    let t0 = obs.chain_start_s + SETTLE_S;
    let edges: Vec<f64> = obs.hall_s.iter().copied().filter(|&t| t >= t0).collect();
    if edges.len() < 4 * obs.magnets as usize {
        return HallStats::default();
    }
    let d: Vec<f64> = edges.windows(2).map(|w| w[1] - w[0]).collect();
    let w = obs.magnets.max(1) as usize;
    let mut out = HallStats { intervals: d.len(), ..HallStats::default() };
    let mut normal = Vec::new();
    let mut buf = Vec::with_capacity(2 * w + 1);
    for i in 0..d.len() {
        buf.clear();
        let (lo, hi) = (i.saturating_sub(w), (i + w + 1).min(d.len()));
        buf.extend_from_slice(&d[lo..hi]);
        let m = median_in_place(&mut buf);
        let r = d[i] / m.max(1e-12);
        out.ratios.push((edges[i + 1], r));
        if (r > LONG_RATIO && !missing_edge(&d, i)) || (r < SHORT_RATIO && !spurious_edge(&d, i)) {
            out.transient += 1;
        } else if r > LONG_RATIO {
            out.long += 1;
            let mid = 0.5 * (edges[i] + edges[i + 1]);
            let revs = interpolate(&obs.wheel_revs, mid).unwrap_or(0.0);
            let k = (revs.rem_euclid(1.0) * f64::from(obs.magnets)).round() as u32 % obs.magnets.max(1);
            out.long_magnets.push(k);
        } else if r < SHORT_RATIO {
            out.short += 1;
        } else {
            normal.push(r);
        }
    }
    let med = median(&normal);
    let mut dev: Vec<f64> = normal.iter().map(|r| (r - med).abs()).collect();
    out.jitter = 1.4826 * median_in_place(&mut dev);
    out
}

/// The mean of the intervals at `a` and `b` of `d` that exist.
fn outside_mean(d: &[f64], a: Option<usize>, b: usize) -> Option<f64> {
    let v: Vec<f64> = a.into_iter().chain((b < d.len()).then_some(b)).map(|k| d[k]).collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Whether the short interval `i` of `d` is a spurious edge's: with the interval before or after it, it
/// makes up one interval like those just outside the pair (within [`PATTERN_TOLERANCE`]). The wheel
/// surging shortens a run of intervals alike, so a pair of them adds up to twice its outside neighbours.
pub fn spurious_edge(d: &[f64], i: usize) -> bool {
    let pair = |a: usize, b: usize| {
        outside_mean(d, a.checked_sub(1), b + 1)
            .is_some_and(|m| ((d[a] + d[b]) / m.max(1e-12) - 1.0).abs() <= PATTERN_TOLERANCE)
    };
    (i > 0 && pair(i - 1, i)) || (i + 1 < d.len() && pair(i, i + 1))
}

/// Whether the long interval `i` of `d` is a missing edge's: about twice the intervals on either side
/// (within [`PATTERN_TOLERANCE`]). A stall is any length, and the chain leaving it is fast.
pub fn missing_edge(d: &[f64], i: usize) -> bool {
    outside_mean(d, i.checked_sub(1), i + 1)
        .is_some_and(|m| (d[i] / (2.0 * m.max(1e-12)) - 1.0).abs() <= PATTERN_TOLERANCE)
}

/// Log-likelihood of the interval classes under rates (long, short) per interval.
pub fn hall_log_likelihood(s: &HallStats, long_rate: f64, short_rate: f64) -> f64 {
    let (l, sh) = (long_rate.clamp(1e-9, 0.999), short_rate.clamp(1e-9, 0.999));
    let normal = (1.0 - l - sh).max(1e-9);
    s.long as f64 * l.ln() + s.short as f64 * sh.ln() + (s.intervals - s.long - s.short) as f64 * normal.ln()
}

/// P(X ≥ k) for X Poisson with mean `mu`.
pub fn poisson_upper(k: usize, mu: f64) -> f64 {
    if k == 0 {
        return 1.0;
    }
    // P(X ≥ k) = P(k, μ), the regularised lower incomplete gamma function.
    (1.0 - gamma_q(k as f64, mu.max(1e-12))).clamp(0.0, 1.0)
}

/// A Welch power spectrum of one drive signal in a frequency band.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Spectrum {
    /// Bin frequencies (Hz).
    pub freqs_hz: Vec<f64>,
    /// Mean periodogram over the segments (signal unit² per bin).
    pub power: Vec<f64>,
    /// Local floor: the median of the bins around each (excluding its neighbours).
    pub floor: Vec<f64>,
    /// Segments averaged.
    pub segments: usize,
}

/// Welch segment length (samples): 5.12 s at the twin's 100-Hz drive log, 0.2-Hz bins.
pub const SEGMENT: usize = 512;
/// Band searched for lines (Hz): above the speed loop's own dynamics, up to the vibration range's top.
pub const BAND_HZ: (f64, f64) = (3.0, 45.0);

impl Spectrum {
    /// Width of a bin (Hz; 0.2 for an empty spectrum).
    pub fn bin_hz(&self) -> f64 {
        self.freqs_hz.get(1).zip(self.freqs_hz.first()).map_or(0.2, |(a, b)| a - b)
    }

    /// The spectrum of `x` sampled every `dt_s` (s): Hann-windowed segments of [`SEGMENT`] samples with 50 %
    /// overlap, each detrended (mean removed); bins in [`BAND_HZ`] below 0.45/dt.
    pub fn welch(x: &[f64], dt_s: f64) -> Self {
        let n = SEGMENT;
        if x.len() < n || dt_s <= 0.0 {
            return Self::default();
        }
        let df = 1.0 / (n as f64 * dt_s);
        let hi = BAND_HZ.1.min(0.45 / dt_s);
        let bins: Vec<usize> = (1..n / 2).filter(|&k| (BAND_HZ.0..=hi).contains(&(k as f64 * df))).collect();
        let win: Vec<f64> =
            (0..n).map(|i| 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / (n - 1) as f64).cos()).collect();
        // The direct sum's twiddles, once per call rather than once per segment (a 600-s log at 100 Hz
        // has 233 segments): the same values, so the same sums bit for bit.
        let twiddles: Vec<(f64, f64)> = bins
            .iter()
            .flat_map(|&k| {
                let w = std::f64::consts::TAU * k as f64 / n as f64;
                (0..n).map(move |i| {
                    let a = w * i as f64;
                    (a.cos(), a.sin())
                })
            })
            .collect();
        let mut power = vec![0.0; bins.len()];
        let mut segments = 0;
        let mut start = 0;
        let mut seg = vec![0.0; n];
        while start + n <= x.len() {
            let s = &x[start..start + n];
            let mean = s.iter().sum::<f64>() / n as f64;
            for i in 0..n {
                seg[i] = (s[i] - mean) * win[i];
            }
            for (j, tw) in twiddles.chunks_exact(n).enumerate() {
                let (mut re, mut im) = (0.0, 0.0);
                // Goertzel would do; the direct sum is clear and fast enough for ~200 bins.
                for (v, (c, sn)) in seg.iter().zip(tw) {
                    re += v * c;
                    im += v * sn;
                }
                power[j] += re * re + im * im;
            }
            segments += 1;
            start += n / 2;
        }
        for p in &mut power {
            *p /= segments as f64;
        }
        let floor = (0..power.len())
            .map(|j| {
                let mut v: Vec<f64> = (j.saturating_sub(12)..(j + 13).min(power.len()))
                    .filter(|&i| i.abs_diff(j) > 2)
                    .map(|i| power[i])
                    .collect();
                median_in_place(&mut v).max(1e-300)
            })
            .collect();
        Self { freqs_hz: bins.iter().map(|&k| k as f64 * df).collect(), power, floor, segments }
    }

    /// Each bin's power over its local floor.
    pub fn ratios(&self) -> Vec<f64> {
        self.power.iter().zip(&self.floor).map(|(p, f)| p / f).collect()
    }

    /// The bin nearest `f_hz`.
    pub fn bin_of(&self, f_hz: f64) -> Option<usize> {
        (0..self.freqs_hz.len())
            .min_by(|&a, &b| (self.freqs_hz[a] - f_hz).abs().total_cmp(&(self.freqs_hz[b] - f_hz).abs()))
    }

    /// Whittle log-likelihood gain of a free line in bin `j` over the expectation `floor × reference ratio`:
    /// M (x − 1 − ln x) with x the observed over the expected power (0 when x ≤ 1).
    pub fn line_gain(&self, j: usize, reference_ratio: f64) -> f64 {
        let x = self.power[j] / (self.floor[j] * reference_ratio.max(1e-9));
        if x <= 1.0 { 0.0 } else { self.effective_segments() * (x - 1.0 - x.ln()) }
    }

    /// Independent segments the average is worth: Hann windows overlapping by half are correlated, which
    /// costs about 10 % of the segments' degrees of freedom (Welch 1967).
    pub fn effective_segments(&self) -> f64 {
        self.segments as f64 / 1.1
    }
}

/// Length of the blocks the pressure's level is taken over (s): a few decay times of the bars' slow load
/// fluctuation (0.5–1.3 s in the calibrated surrogate), so that successive block means are nearly
/// independent.
pub const LEVEL_BLOCK_S: f64 = 2.0;

/// The load the bars put on the drive, as the line pressure's level over steady running: the median of
/// its [`LEVEL_BLOCK_S`] block means (Pa), robust to a jammed bed's stall, with its standard error (Pa;
/// 1.2533 × the blocks' robust standard deviation / √blocks, the median's large-sample error) and the
/// number of blocks; `None` with fewer than 10 blocks.
pub fn pressure_level(d: &DriveSeries) -> Option<(f64, f64, usize)> {
    let block = (LEVEL_BLOCK_S / d.dt_s.max(1e-6)).round().max(1.0) as usize;
    let mut means: Vec<f64> = d.pressure_pa.chunks_exact(block).map(|c| c.iter().sum::<f64>() / block as f64).collect();
    let m = means.len();
    if m < 10 {
        return None;
    }
    let level = median_in_place(&mut means);
    let mut dev: Vec<f64> = means.iter().map(|x| (x - level).abs()).collect();
    let sd = 1.4826 * median_in_place(&mut dev);
    Some((level, 1.2533 * sd / (m as f64).sqrt(), m))
}

/// The share of the valve's flow the motor does not turn into speed, per pascal: with the valve's flow
/// u·Q_max and the motor's D_r·ω, the leak (u·Q_max − D_r·ω) = C_eff·p. Estimated in 5-s blocks of steady
/// running: (C_eff (m³/(s·Pa)), its standard error, blocks).
pub fn leakage_estimate(d: &DriveSeries, displacement_m3_per_rev: f64, valve_max_flow_m3_s: f64) -> (f64, f64, usize) {
    let block = (5.0 / d.dt_s.max(1e-6)).round().max(1.0) as usize;
    let mut est = Vec::new();
    let n = d.t_s.len();
    let mut i = 0;
    while i + block <= n {
        let (mut q, mut p) = (0.0, 0.0);
        for k in i..i + block {
            q += d.valve[k] * valve_max_flow_m3_s - displacement_m3_per_rev * d.rpm[k] / 60.0;
            p += d.pressure_pa[k];
        }
        if p > 0.0 {
            est.push(q / p);
        }
        i += block;
    }
    let m = est.len();
    if m < 3 {
        return (f64::NAN, f64::INFINITY, m);
    }
    let mean = est.iter().sum::<f64>() / m as f64;
    let var = est.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (m - 1) as f64;
    (mean, (var / m as f64).sqrt(), m)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The level is the blocks' median: a jammed bed's stall (a few blocks at 3 × the pressure) moves it by
    /// less than a block's own spread, where it would move the mean by 6 %; its standard error is the
    /// median's, 1.2533 σ/√m for m blocks of spread σ (within 15 %: 150 blocks give the MAD's σ to ±8 %).
    #[test]
    fn pressure_level_is_the_blocks_median_and_ignores_a_stall() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let dt = 0.01;
        let per_block = (LEVEL_BLOCK_S / dt) as usize;
        // 150 blocks whose means scatter by 2 kPa about 416 kPa.
        let mut p = Vec::new();
        for _ in 0..150 {
            let m = 416e3 + 2e3 * rng.sample::<f64, _>(rand_distr::StandardNormal);
            p.extend(std::iter::repeat_n(m, per_block));
        }
        let d = |p: &[f64]| DriveSeries {
            dt_s: dt,
            t_s: (0..p.len()).map(|i| i as f64 * dt).collect(),
            pressure_pa: p.to_vec(),
            valve: vec![0.5; p.len()],
            rpm: vec![90.0; p.len()],
        };
        let (level, se, m) = pressure_level(&d(&p)).expect("150 blocks");
        assert_eq!(m, 150);
        assert!((level - 416e3).abs() < 3.0 * 1.2533 * 2e3 / 150f64.sqrt(), "{level}");
        assert!((se / (1.2533 * 2e3 / 150f64.sqrt()) - 1.0).abs() < 0.15, "{se}");
        let mut stalled = p.clone();
        for x in &mut stalled[40 * per_block..44 * per_block] {
            *x = 1.2e6;
        }
        let (with_stall, _, _) = pressure_level(&d(&stalled)).expect("150 blocks");
        assert!((with_stall - level).abs() < 2e3, "{with_stall} against {level}");
        assert!(pressure_level(&d(&p[..9 * per_block])).is_none());
    }

    /// Steady intervals of 55.5 ms with one fault or transient spliced in at index 10.
    fn steady_with(fault: &[f64]) -> Vec<f64> {
        let mut d = vec![0.0555; 10];
        d.extend_from_slice(fault);
        d.extend(std::iter::repeat_n(0.0555, 10));
        d
    }

    /// A bounce 0.5 ms after an edge (the twin's `double_pulse_delay_s`) and a spurious edge in the middle
    /// of an interval are spurious edges; a missing magnet's double interval is a missing edge.
    #[test]
    fn sensor_faults_have_their_patterns() {
        let bounce = steady_with(&[0.0005, 0.0550]);
        assert!(spurious_edge(&bounce, 10));
        let middle = steady_with(&[0.0200, 0.0355]);
        assert!(spurious_edge(&middle, 10) && spurious_edge(&middle, 11));
        let missing = steady_with(&[0.1110]);
        assert!(missing_edge(&missing, 10));
        assert!(spurious_edge(&[0.0005, 0.0550, 0.0555], 0), "at the start of the log, one outside neighbour");
    }

    /// A stall and the chain's surge when a jammed bed gives, as the DEM twin logged them (box vibration,
    /// seed 21, t = 146.0 s): neither a missing edge nor spurious ones, though each interval crosses the
    /// long or the short threshold.
    #[test]
    fn a_stall_and_surge_is_not_a_sensor_fault() {
        let d = steady_with(&[0.1237, 0.0182, 0.0194, 0.0209, 0.0227, 0.0247, 0.0274, 0.0310, 0.0363, 0.0451]);
        assert!(!missing_edge(&d, 10));
        for i in 11..=16 {
            assert!(!spurious_edge(&d, i), "interval {i}");
        }
        let slow = steady_with(&[0.0906, 0.0598, 0.0253, 0.0283, 0.0326]);
        assert!(!missing_edge(&slow, 10));
        assert!(!spurious_edge(&slow, 12));
    }
}
