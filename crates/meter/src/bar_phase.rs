//! The bars' load by chain phase: the part of the billets' force on the rake bars that repeats with every
//! bar passing (one bar every `bar_spacing_m` of chain travel: 4.1 Hz at 90 rpm, with its harmonics).
//!
//! Each bar loads the chain as it enters the bed and lets go as it leaves it, so the DEM's bar force, and
//! the drive's line pressure with it, has lines at the bar-passing frequency and its harmonics. The
//! surrogate's mean load and its Ornstein–Uhlenbeck fluctuation have none. This module samples the DEM's
//! force by phase ([`PhaseSampler`]), fits the periodic profile relative to the mean load
//! ([`BarPhaseLoad::fit`]), and evaluates it ([`BarPhaseLoad::factor`]).
//!
//! The phase φ ∈ [0, 1) is the fractional number of bar spacings bar 0's upper face has travelled along the
//! chain loop from the loop's arc origin ([`crate::device::Device::bar_arc_m`]): the same for every bar, since
//! they are evenly spaced, and the same in both fidelities, which share the device's geometry.

use serde::{Deserialize, Serialize};

/// Phase bins per bar spacing in which the DEM's force is sampled (one bin: 6.35 mm of chain travel at the
/// default 203.2-mm spacing, 7.6 ms at 90 rpm).
pub const PHASE_BINS: usize = 32;

/// Harmonics of the bar-passing frequency the profile keeps: up to 49 Hz at 90 rpm, past the catalogue's
/// vibration band (10–30 Hz ± 25 %) in which the diagnosis looks for lines (the fourth harmonic is the
/// tooth frequency: a bar every four links).
pub const PHASE_HARMONICS: usize = 12;

/// Share of the periods dropped at each end, per bin, before the profile's mean: a bar that jams against
/// the bed loads one period with tens of newtons; that is a jam, not the profile.
const TRIM: f64 = 0.1;

/// A harmonic enters the profile when its amplitude is at least this many of its coefficients' standard
/// errors (pure noise passes with probability e^(−9/2) ≈ 1 %).
const SIGNIFICANT: f64 = 3.0;

/// The mean bar force (N) over one phase bin of one bar period, with the box's billets then.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseSample {
    /// The bin's index counted along the chain from the arc origin (bin = period × [`PHASE_BINS`] + phase bin).
    pub bin: i64,
    /// Billets in the box.
    pub box_remaining: u32,
    /// Mean force over the bin (N).
    pub force_n: f64,
}

/// Collects [`PhaseSample`]s step by step.
#[derive(Clone, Debug, Default)]
pub struct PhaseSampler {
    current: Option<i64>,
    /// Whether the current bin was entered from its predecessor (so it is sampled from its start).
    whole: bool,
    sum: f64,
    steps: u32,
    box_remaining: u32,
    /// The finished bins, in order.
    pub samples: Vec<PhaseSample>,
}

impl PhaseSampler {
    /// Adds one step's force `force_n` (N) with bar 0's arc at `arc_m` (m) and the bars `spacing_m` (m)
    /// apart; a bin is finished when the arc leaves it. `moving`: the chain runs (a stopped chain's steps
    /// end the current bin without a sample).
    pub fn push(&mut self, arc_m: f64, spacing_m: f64, moving: bool, box_remaining: u32, force_n: f64) {
        let bin = (arc_m / spacing_m * PHASE_BINS as f64).floor() as i64;
        if !moving {
            self.current = None;
            self.sum = 0.0;
            self.steps = 0;
            return;
        }
        if self.current != Some(bin) {
            if let Some(b) = self.current.filter(|_| self.steps > 0) {
                // Only a bin the chain passed through whole: entered from its predecessor, left to its
                // successor.
                if self.whole && bin == b + 1 {
                    self.samples.push(PhaseSample {
                        bin: b,
                        box_remaining: self.box_remaining,
                        force_n: self.sum / f64::from(self.steps),
                    });
                }
            }
            self.whole = self.current == Some(bin - 1);
            self.current = Some(bin);
            self.sum = 0.0;
            self.steps = 0;
        }
        self.sum += force_n;
        self.steps += 1;
        self.box_remaining = box_remaining;
    }
}

/// The periodic part of the bars' load relative to its mean: load = mean × [`BarPhaseLoad::factor`](φ).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BarPhaseLoad {
    /// Cosine coefficients a_k of harmonics k = 1 … (relative to the mean load, dimensionless).
    pub cos: Vec<f64>,
    /// Sine coefficients b_k, as `cos`.
    pub sin: Vec<f64>,
    /// Bar periods the fit used.
    pub periods: usize,
}

/// [`BarPhaseLoad`] at one design point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhasePoint {
    /// Chain angle (degrees).
    pub angle_deg: f64,
    /// Drive-wheel speed (rpm).
    pub rpm: f64,
    /// The profile there.
    pub phase: BarPhaseLoad,
}

impl BarPhaseLoad {
    /// 1 + Σ_k a_k cos 2πkφ + b_k sin 2πkφ at phase `phi` (bar spacings; any real, taken modulo 1).
    pub fn factor(&self, phi: f64) -> f64 {
        let (s1, c1) = (std::f64::consts::TAU * phi.rem_euclid(1.0)).sin_cos();
        self.factor_at(c1, s1)
    }

    /// [`Self::factor`] from cos 2πφ and sin 2πφ: the harmonics by the angle-addition recurrence (one
    /// sine and cosine per call, not one per harmonic: the surrogate calls it every step).
    fn factor_at(&self, c1: f64, s1: f64) -> f64 {
        let (mut c, mut s) = (c1, s1);
        let mut sum = 1.0;
        for (a, b) in self.cos.iter().zip(&self.sin) {
            sum += a * c + b * s;
            (c, s) = (c * c1 - s * s1, s * c1 + c * s1);
        }
        sum
    }

    /// The factor's mean over phase bin `bin` (of [`PHASE_BINS`] per spacing; any index along the chain):
    /// each harmonic k at the bin's centre times sinc(πk/B), its mean over the bin's width.
    pub fn bin_factor(&self, bin: i64) -> f64 {
        let b = PHASE_BINS as f64;
        let centre = (bin.rem_euclid(PHASE_BINS as i64) as f64 + 0.5) / b;
        let w = std::f64::consts::TAU * centre;
        1.0 + self
            .cos
            .iter()
            .zip(&self.sin)
            .enumerate()
            .map(|(k, (a, c))| {
                let k = (k + 1) as f64;
                let s = std::f64::consts::PI * k / b;
                (s.sin() / s) * (a * (w * k).cos() + c * (w * k).sin())
            })
            .sum::<f64>()
    }

    /// The coefficients a + w (b − a) of `self` (a) and `other` (b), harmonic by harmonic (a missing one: 0).
    pub fn lerp(&self, other: &Self, w: f64) -> Self {
        let mix = |x: &[f64], y: &[f64]| -> Vec<f64> {
            (0..x.len().max(y.len()))
                .map(|k| {
                    let (p, q) = (x.get(k).copied().unwrap_or(0.0), y.get(k).copied().unwrap_or(0.0));
                    p + w * (q - p)
                })
                .collect()
        };
        Self {
            cos: mix(&self.cos, &other.cos),
            sin: mix(&self.sin, &other.sin),
            periods: self.periods.min(other.periods),
        }
    }

    /// The amplitude √(a_k² + b_k²) of harmonic `k` (1-based; 0 past the last).
    pub fn amplitude(&self, k: usize) -> f64 {
        match (self.cos.get(k.wrapping_sub(1)), self.sin.get(k.wrapping_sub(1))) {
            (Some(a), Some(b)) => a.hypot(*b),
            _ => 0.0,
        }
    }

    /// Fits the profile to runs of samples (each run's samples in order; samples with fewer than
    /// `min_box` billets in the box left out). Each bar period sampled in all [`PHASE_BINS`] bins gives
    /// its bins' deviations from the period's own mean (slow changes of the load cancel) divided by its
    /// run's typical load (the mean of its periods' means without [`TRIM`] of them at each end); per bin the deviations are averaged over all periods with [`TRIM`] of them
    /// dropped at each end, and the averaged profile's first [`PHASE_HARMONICS`] Fourier coefficients at
    /// the bins' centres are the result, each harmonic within the noise ([`SIGNIFICANT`]) set to 0. `None` without at least 20 complete periods or with a mean load
    /// ≤ 0.
    pub fn fit(runs: &[Vec<PhaseSample>], min_box: u32) -> Option<Self> {
        let mut dev: Vec<Vec<f64>> = vec![Vec::new(); PHASE_BINS];
        let mut periods = 0usize;
        for run in runs {
            let kept: Vec<&PhaseSample> = run.iter().filter(|s| s.box_remaining >= min_box).collect();
            if kept.is_empty() {
                continue;
            }
            let period_of = |s: &PhaseSample| s.bin.div_euclid(PHASE_BINS as i64);
            let chunks: Vec<&[&PhaseSample]> = kept.chunk_by(|a, b| period_of(a) == period_of(b)).collect();
            // The run's typical load: the trimmed mean of its periods' means (a jam's periods do not
            // count).
            let mut means: Vec<f64> =
                chunks.iter().map(|c| c.iter().map(|s| s.force_n).sum::<f64>() / c.len() as f64).collect();
            let mean = trimmed_mean(&mut means, TRIM);
            if mean <= 0.0 {
                continue;
            }
            for period in &chunks {
                let whole = period.len() == PHASE_BINS
                    && period.iter().enumerate().all(|(k, s)| s.bin.rem_euclid(PHASE_BINS as i64) == k as i64);
                if whole {
                    let m = period.iter().map(|s| s.force_n).sum::<f64>() / PHASE_BINS as f64;
                    for (k, s) in period.iter().enumerate() {
                        dev[k].push((s.force_n - m) / mean);
                    }
                    periods += 1;
                }
            }
        }
        if periods < 20 {
            return None;
        }
        let stats: Vec<(f64, f64)> = dev.iter_mut().map(|d| trimmed_mean_se(d, TRIM)).collect();
        let profile: Vec<f64> = stats.iter().map(|s| s.0).collect();
        // A coefficient's standard error from the bins' (each bin's weight in it is 2/B × its cosine or
        // sine, whose square averages ½ over the bins).
        let coef_se = (2.0 / PHASE_BINS as f64) * (0.5 * stats.iter().map(|s| s.1 * s.1).sum::<f64>()).sqrt();
        let (mut cos, mut sin) = (Vec::new(), Vec::new());
        for k in 1..=PHASE_HARMONICS {
            let (mut a, mut b) = (0.0, 0.0);
            for (j, y) in profile.iter().enumerate() {
                let x = std::f64::consts::TAU * k as f64 * (j as f64 + 0.5) / PHASE_BINS as f64;
                a += y * x.cos();
                b += y * x.sin();
            }
            // A bin's mean of cos kx over its width is sinc(πk/B) × its centre value: undo that.
            let s = std::f64::consts::PI * k as f64 / PHASE_BINS as f64;
            let sinc = s.sin() / s;
            let (a, b) = (2.0 * a / PHASE_BINS as f64, 2.0 * b / PHASE_BINS as f64);
            // A harmonic within the noise (amplitude below SIGNIFICANT standard errors) is left out: it
            // would put the same spurious line in every surrogate run.
            let keep = a.hypot(b) >= SIGNIFICANT * coef_se;
            cos.push(if keep { a / sinc } else { 0.0 });
            sin.push(if keep { b / sinc } else { 0.0 });
        }
        Some(Self { cos, sin, periods })
    }
}

/// The load's fluctuation about its periodic mean in one run: for each stretch of consecutive bins (a
/// stopped chain or a skipped bin ends one), the means over `bins_per_window` bins of force − mean ×
/// the profile's mean over the bin, with `mean_of` the mean load (N) for a sample (called in order).
/// Each stretch is one series of window means, as [`crate::surrogate::LoadFluctuation::fit`] takes them;
/// a stretch's last incomplete window is dropped.
pub fn residual_windows(
    samples: &[PhaseSample],
    profile: &BarPhaseLoad,
    mut mean_of: impl FnMut(&PhaseSample) -> f64,
    bins_per_window: usize,
) -> Vec<Vec<f64>> {
    let w = bins_per_window.max(1);
    let mut out: Vec<Vec<f64>> = Vec::new();
    let mut series: Vec<f64> = Vec::new();
    let (mut sum, mut n) = (0.0, 0usize);
    let mut last: Option<i64> = None;
    for (bin, r) in residuals(samples, profile, &mut mean_of) {
        if last.is_some_and(|b| bin != b + 1) {
            if series.len() >= 2 {
                out.push(std::mem::take(&mut series));
            }
            series.clear();
            (sum, n) = (0.0, 0);
        }
        last = Some(bin);
        sum += r;
        n += 1;
        if n == w {
            series.push(sum / w as f64);
            (sum, n) = (0.0, 0);
        }
    }
    if series.len() >= 2 {
        out.push(series);
    }
    out
}

/// (bin, force − mean × the profile's mean over the bin) of each sample, `mean_of` called in order.
fn residuals(
    samples: &[PhaseSample],
    profile: &BarPhaseLoad,
    mean_of: &mut impl FnMut(&PhaseSample) -> f64,
) -> Vec<(i64, f64)> {
    samples.iter().map(|s| (s.bin, s.force_n - mean_of(s) * profile.bin_factor(s.bin))).collect()
}

/// Robust standard deviations past which a bin-to-bin difference is left out in [`white_intensity`]: the
/// contacts' chatter is heavy-tailed (a median-based spread alone sees a quarter of its variance) but a
/// jam's step of hundreds of newtons is not chatter.
const CLAMP_SD: f64 = 20.0;

/// The intensity q (N²·s) of the load's fast, white part in one run, from its phase samples `bin_s` (s)
/// apart: with r the residuals about mean × profile (as [`residual_windows`]), q = `bin_s` var(Δr) / 2
/// over differences of consecutive bins (white bin means of variance q/T differ by 2q/T; slow parts
/// cancel), those past [`CLAMP_SD`] robust standard deviations (1.4826 × MAD) left out. This is
/// the floor of the load's spectrum between the bar-passing lines, which the 0.1-s means cannot see
/// apart from the periodic part. `None` with fewer than 100 differences.
pub fn white_intensity(
    samples: &[PhaseSample],
    profile: &BarPhaseLoad,
    mut mean_of: impl FnMut(&PhaseSample) -> f64,
    bin_s: f64,
) -> Option<f64> {
    let r = residuals(samples, profile, &mut mean_of);
    let d: Vec<f64> = r.windows(2).filter(|w| w[1].0 == w[0].0 + 1).map(|w| w[1].1 - w[0].1).collect();
    if d.len() < 100 {
        return None;
    }
    let med = crate::stats::median(&d);
    let dev: Vec<f64> = d.iter().map(|x| (x - med).abs()).collect();
    let c = CLAMP_SD * 1.4826 * crate::stats::median(&dev);
    let clamped: Vec<f64> = d.iter().copied().filter(|x| (x - med).abs() <= c).collect();
    let m = clamped.iter().sum::<f64>() / clamped.len() as f64;
    let var = clamped.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (clamped.len() - 1) as f64;
    Some(bin_s * var / 2.0)
}

/// The profile at `angle_deg` and `rpm` from profiles at design points (a grid of angles × speeds, in
/// any order): at each design speed the coefficients interpolated linearly in angle between the
/// neighbouring design angles (the nearest end's outside them), then linearly in speed between the
/// neighbouring design speeds (likewise); `None` without points.
pub fn phase_load_at(points: &[PhasePoint], angle_deg: f64, rpm: f64) -> Option<BarPhaseLoad> {
    let rows = PhaseBySpeed::at_angle(points, angle_deg)?;
    let (k, w) = rows.bracket(rpm);
    Some(rows.rows[k].1.lerp(&rows.rows[(k + 1).min(rows.rows.len() - 1)].1, w))
}

/// The profiles at one chain angle, one per design speed: what a run at that angle evaluates step by
/// step as its speed changes ([`PhaseBySpeed::factor`]).
#[derive(Clone, Debug, PartialEq)]
pub struct PhaseBySpeed {
    /// (drive-wheel speed (rpm), profile), by increasing speed; never empty.
    rows: Vec<(f64, BarPhaseLoad)>,
}

impl PhaseBySpeed {
    /// At `angle_deg`, each design speed's profile interpolated in angle as [`phase_load_at`] says;
    /// `None` without points.
    pub fn at_angle(points: &[PhasePoint], angle_deg: f64) -> Option<Self> {
        let mut speeds: Vec<f64> = points.iter().map(|p| p.rpm).collect();
        speeds.sort_by(f64::total_cmp);
        speeds.dedup();
        let mut rows = Vec::new();
        for r in speeds {
            let mut row: Vec<&PhasePoint> = points.iter().filter(|p| p.rpm == r).collect();
            row.sort_by(|a, b| a.angle_deg.total_cmp(&b.angle_deg));
            let (first, last) = (row[0], row[row.len() - 1]);
            let phase = if angle_deg <= first.angle_deg {
                first.phase.clone()
            } else if angle_deg >= last.angle_deg {
                last.phase.clone()
            } else {
                let k = row.iter().position(|a| a.angle_deg > angle_deg).unwrap_or(row.len() - 1);
                let (a, b) = (row[k - 1], row[k]);
                a.phase.lerp(&b.phase, (angle_deg - a.angle_deg) / (b.angle_deg - a.angle_deg))
            };
            rows.push((r, phase));
        }
        (!rows.is_empty()).then_some(Self { rows })
    }

    /// The row at or below `rpm` and the weight of the next one (0 outside the design speeds).
    fn bracket(&self, rpm: f64) -> (usize, f64) {
        let r = &self.rows;
        if rpm <= r[0].0 || r.len() == 1 {
            return (0, 0.0);
        }
        if rpm >= r[r.len() - 1].0 {
            return (r.len() - 1, 0.0);
        }
        let k = r.iter().position(|x| x.0 > rpm).unwrap_or(r.len() - 1) - 1;
        (k, (rpm - r[k].0) / (r[k + 1].0 - r[k].0))
    }

    /// [`BarPhaseLoad::factor`] at phase `phi` and drive-wheel speed `rpm`: linear in speed between the
    /// neighbouring design speeds, the nearest one's outside them (no allocation: a per-step call).
    pub fn factor(&self, phi: f64, rpm: f64) -> f64 {
        let (k, w) = self.bracket(rpm);
        let (s1, c1) = (std::f64::consts::TAU * phi.rem_euclid(1.0)).sin_cos();
        let a = self.rows[k].1.factor_at(c1, s1);
        if w == 0.0 { a } else { a + w * (self.rows[k + 1].1.factor_at(c1, s1) - a) }
    }
}

/// Mean of `v` without the `share` smallest and largest values (sorts `v`); 0 for an empty `v`.
fn trimmed_mean(v: &mut [f64], share: f64) -> f64 {
    trimmed_mean_se(v, share).0
}

/// [`trimmed_mean`] and its standard error (the winsorised standard deviation over (1 − 2 `share`) √n;
/// 0 for fewer than 2 values).
fn trimmed_mean_se(v: &mut [f64], share: f64) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let cut = ((n as f64 * share).floor() as usize).min((n - 1) / 2);
    let kept = &v[cut..n - cut];
    let mean = kept.iter().sum::<f64>() / kept.len() as f64;
    if n < 2 {
        return (mean, 0.0);
    }
    let (lo, hi) = (kept[0], kept[kept.len() - 1]);
    let w: Vec<f64> = v.iter().map(|x| x.clamp(lo, hi)).collect();
    let wm = w.iter().sum::<f64>() / n as f64;
    let sd = (w.iter().map(|x| (x - wm).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    (mean, sd / ((1.0 - 2.0 * cut as f64 / n as f64) * (n as f64).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A run sampled step by step from a known profile (mean 2 N, harmonics 1, 3 and 8), with the DEM's white noise,
    /// a slow drift of the mean and jams of +30 N for a bar period at a time (about 6 % of the run): the fit gives the harmonics back.
    #[test]
    fn the_fit_recovers_a_known_profile_through_noise_drift_and_jams() {
        let mut truth = BarPhaseLoad { cos: vec![0.20, 0.0, -0.05], sin: vec![-0.10, 0.0, 0.08], periods: 0 };
        truth.cos.resize(PHASE_HARMONICS, 0.0);
        truth.sin.resize(PHASE_HARMONICS, 0.0);
        truth.cos[7] = 0.05;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (spacing, v, dt) = (0.2032, 0.8382, 4e-5);
        let mut s = PhaseSampler::default();
        let steps = (120.0 / dt) as usize;
        let mut jam_until = 0.0;
        for n in 0..steps {
            let t = n as f64 * dt;
            let arc = 0.03 + v * t;
            let mean = 2.0 * (1.0 + 0.2 * (t / 7.0).sin());
            if t > jam_until && rng.random::<f64>() < 1e-5 {
                jam_until = t + spacing / v;
            }
            let jam = if t < jam_until { 30.0 } else { 0.0 };
            // The DEM's contact chatter: white at 0.013 N²·s (the calibrated fast part), 18 N per step.
            let f = mean * truth.factor(arc / spacing) + 62.0 * (rng.random::<f64>() - 0.5) + jam;
            s.push(arc, spacing, true, 80, f);
        }
        let fit = BarPhaseLoad::fit(&[s.samples.clone()], 20).expect("enough periods");
        assert!(fit.periods > 400, "{} periods", fit.periods);
        for k in 0..PHASE_HARMONICS {
            assert!((fit.cos[k] - truth.cos[k]).abs() < 0.025, "cos {k}: {} vs {}", fit.cos[k], truth.cos[k]);
            assert!((fit.sin[k] - truth.sin[k]).abs() < 0.025, "sin {k}: {} vs {}", fit.sin[k], truth.sin[k]);
        }
        assert!((fit.amplitude(1) - truth.amplitude(1)).abs() < 0.025);
        // Most of the nine harmonics without a line are left out as noise.
        let zero = (0..PHASE_HARMONICS).filter(|&k| truth.amplitude(k + 1) == 0.0 && fit.amplitude(k + 1) == 0.0);
        assert!(zero.count() >= 7, "{fit:?}");
        // Too few billets: no periods, no fit.
        assert!(BarPhaseLoad::fit(&[s.samples], 81).is_none());
    }

    /// The residual of a pure profile times a mean is zero, and a bin gap splits the series.
    #[test]
    fn residual_windows_remove_the_profile_and_split_at_gaps() {
        let prof = BarPhaseLoad { cos: vec![0.3, 0.1], sin: vec![0.2, 0.0], periods: 0 };
        let mut samples: Vec<PhaseSample> = (0..100)
            .map(|b| PhaseSample { bin: b, box_remaining: 50, force_n: 2.0 * prof.bin_factor(b) + 0.5 })
            .collect();
        samples.extend((110..150).map(|b| PhaseSample {
            bin: b,
            box_remaining: 50,
            force_n: 2.0 * prof.bin_factor(b),
        }));
        let r = residual_windows(&samples, &prof, |_| 2.0, 10);
        assert_eq!(r.len(), 2);
        assert_eq!((r[0].len(), r[1].len()), (10, 4));
        assert!(r[0].iter().all(|x| (x - 0.5).abs() < 1e-12) && r[1].iter().all(|x| x.abs() < 1e-12));
        // The bin mean of the factor: the mean of the point factor over the bin's width.
        let fine: f64 =
            (0..1000).map(|i| prof.factor((3.0 + (i as f64 + 0.5) / 1000.0) / PHASE_BINS as f64)).sum::<f64>() / 1000.0;
        assert!((prof.bin_factor(3) - fine).abs() < 1e-6);
    }

    /// White bin means of known intensity, on a profile, with a slow drift and a jam's step: the
    /// intensity comes back within 5 %.
    #[test]
    fn the_white_intensity_comes_back_through_a_profile_a_drift_and_a_jam() {
        let prof = BarPhaseLoad { cos: vec![0.4, 0.2], sin: vec![0.1, -0.3], periods: 0 };
        let (q, bin_s) = (0.006, 0.0076);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let samples: Vec<PhaseSample> = (0..20_000)
            .map(|b| {
                let z: f64 = (0..12).map(|_| rng.random::<f64>()).sum::<f64>() - 6.0;
                let jam = if (9000..9100).contains(&b) { 300.0 } else { 0.0 };
                let slow = 0.5 * (b as f64 * bin_s / 5.0).sin();
                let force_n = 1.5 * prof.bin_factor(b) + slow + jam + z * (q / bin_s).sqrt();
                PhaseSample { bin: b, box_remaining: 80, force_n }
            })
            .collect();
        let got = white_intensity(&samples, &prof, |_| 1.5, bin_s).expect("enough");
        assert!((got / q - 1.0).abs() < 0.05, "{got} vs {q}");
        assert!(white_intensity(&samples[..50], &prof, |_| 1.5, bin_s).is_none());
    }

    #[test]
    fn a_stopped_chain_or_a_skipped_bin_gives_no_sample() {
        let mut s = PhaseSampler::default();
        let w = 0.2032 / PHASE_BINS as f64;
        // Bin 0 is entered mid-way (the first step): not sampled.
        s.push(0.5 * w, 0.2032, true, 10, 1.0);
        s.push(1.01 * w, 0.2032, true, 10, 2.0);
        s.push(1.5 * w, 0.2032, true, 12, 3.0);
        // Bin 1 ends with a stop: not sampled.
        s.push(1.6 * w, 0.2032, false, 10, 2.0);
        s.push(1.7 * w, 0.2032, true, 10, 3.0);
        s.push(2.01 * w, 0.2032, true, 10, 4.0);
        s.push(2.5 * w, 0.2032, true, 11, 6.0);
        // Bin 2 was entered after the stop, from bin 1: sampled. Bin 4 is skipped, so bin 3 is not.
        s.push(3.01 * w, 0.2032, true, 10, 7.0);
        s.push(5.01 * w, 0.2032, true, 10, 8.0);
        s.push(6.01 * w, 0.2032, true, 10, 9.0);
        assert_eq!(s.samples, vec![PhaseSample { bin: 2, box_remaining: 11, force_n: 5.0 }]);
    }

    #[test]
    fn profiles_interpolate_between_design_angles_and_speeds() {
        let p = |a: f64| BarPhaseLoad { cos: vec![a], sin: vec![-a], periods: 10 };
        let pt = |angle_deg: f64, rpm: f64, a: f64| PhasePoint { angle_deg, rpm, phase: p(a) };
        let v = vec![pt(117.0, 60.0, 0.3), pt(97.0, 60.0, 0.1), pt(97.0, 120.0, 0.5), pt(117.0, 120.0, 0.9)];
        let at = phase_load_at(&v, 112.0, 60.0).expect("some");
        assert!((at.cos[0] - 0.25).abs() < 1e-12 && (at.sin[0] + 0.25).abs() < 1e-12);
        // 112 degrees at 120 rpm: 0.8; half-way in speed: 0.525.
        assert!((phase_load_at(&v, 112.0, 90.0).expect("some").cos[0] - 0.525).abs() < 1e-12);
        assert_eq!(phase_load_at(&v, 90.0, 60.0).expect("some").cos, vec![0.1]);
        assert_eq!(phase_load_at(&v, 130.0, 200.0).expect("some").cos, vec![0.9]);
        assert_eq!(phase_load_at(&v, 97.0, 10.0).expect("some").cos, vec![0.1]);
        assert!(phase_load_at(&[], 100.0, 90.0).is_none());
        let rows = PhaseBySpeed::at_angle(&v, 112.0).expect("some");
        assert!((rows.factor(0.0, 90.0) - 1.525).abs() < 1e-12);
        assert!((rows.factor(0.0, 30.0) - 1.25).abs() < 1e-12 && (rows.factor(0.0, 150.0) - 1.8).abs() < 1e-12);
        assert!((p(0.1).factor(0.0) - 1.1).abs() < 1e-12);
        assert!((p(0.1).factor(1.25) - 0.9).abs() < 1e-12);
        // The recurrence against the direct sum, over twelve harmonics.
        let many = BarPhaseLoad { cos: (1..=12).map(|k| 0.1 / k as f64).collect(), sin: vec![0.05; 12], periods: 1 };
        for phi in [0.0, 0.13, 0.5, 0.77, 3.21, -0.4] {
            let direct: f64 = 1.0
                + (1..=12)
                    .map(|k| {
                        let x = std::f64::consts::TAU * k as f64 * phi;
                        0.1 / k as f64 * x.cos() + 0.05 * x.sin()
                    })
                    .sum::<f64>();
            assert!((many.factor(phi) - direct).abs() < 1e-12, "{phi}");
        }
        let short = BarPhaseLoad { cos: vec![0.2, 0.4], sin: vec![0.0, 0.0], periods: 5 };
        let mid = p(0.1).lerp(&short, 0.5);
        assert!((mid.cos[0] - 0.15).abs() < 1e-12 && (mid.cos[1] - 0.2).abs() < 1e-12 && mid.sin.len() == 2);
    }
}
