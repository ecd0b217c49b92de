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

/// Long transient intervals closer than this to the previous stall's start belong to it (s): the chain
/// stops for about 0.1 s, surges when the jam gives and settles within about a second (DEM twin, box
/// vibration, 1.5 mm at 20 Hz: long intervals at 146.13, 146.62, 146.80, 146.93 and 147.03 s).
pub const STALL_MERGE_S: f64 = 2.0;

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
    /// Stalls: the chain held still for a moment (a billet wedged between a bar and the box), seen as
    /// long intervals without a missing edge's pattern; those within [`STALL_MERGE_S`] of the one before
    /// count as the same stall (the surge when the jam gives, and the speed loop's recovery). Their start
    /// times (s).
    pub stalls: Vec<f64>,
    /// Time the classified intervals span (s): what a stall rate is per.
    pub span_s: f64,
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
    let span_s = edges.last().zip(edges.first()).map_or(0.0, |(b, a)| b - a);
    let mut out = HallStats { intervals: d.len(), span_s, ..HallStats::default() };
    let mut last_stall = f64::NEG_INFINITY;
    let mut normal = Vec::new();
    let mut buf = Vec::with_capacity(2 * w + 1);
    for i in 0..d.len() {
        buf.clear();
        let (lo, hi) = (i.saturating_sub(w), (i + w + 1).min(d.len()));
        buf.extend_from_slice(&d[lo..hi]);
        let m = median_in_place(&mut buf);
        let r = d[i] / m.max(1e-12);
        out.ratios.push((edges[i + 1], r));
        if r > LONG_RATIO && !missing_edge(&d, i) {
            out.transient += 1;
            if edges[i] - last_stall > STALL_MERGE_S {
                out.stalls.push(edges[i]);
                last_stall = edges[i];
            }
        } else if r < SHORT_RATIO && !spurious_edge(&d, i) {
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
    // A chain that stopped for good stalled against a jam the drive could not break.
    if let Some(t) = obs.stopped_at_s
        && t - last_stall > STALL_MERGE_S
    {
        out.stalls.push(t);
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

/// A pure tone in the pressure of `d` at `f_hz` (Hz), by lock-in over the samples further than
/// [`TONE_GUARD_S`] from each of `exclude_s` (stalls, whose transients would swamp it): (its amplitude,
/// the noise's: the root mean square of the lock-in amplitudes at 30 frequencies 0.2–1.5 Hz either side)
/// (Pa). A box vibration's ripple is phase-locked to the box, so it is one line however the chain's speed
/// wanders. `None` with fewer than 1000 samples left.
pub fn tone(d: &DriveSeries, f_hz: f64, exclude_s: &[f64]) -> Option<(f64, f64)> {
    let (mask, mean) = away_from_stalls(d, exclude_s);
    let keep: Vec<usize> = (0..mask.len()).filter(|&i| mask[i]).collect();
    if keep.len() < 1000 {
        return None;
    }
    let lock = |f: f64| {
        let w = std::f64::consts::TAU * f;
        let (mut c, mut s) = (0.0, 0.0);
        for &i in &keep {
            let x = d.pressure_pa[i] - mean;
            c += x * (w * d.t_s[i]).cos();
            s += x * (w * d.t_s[i]).sin();
        }
        2.0 * c.hypot(s) / keep.len() as f64
    };
    let offsets: Vec<f64> = (1..=15).map(|k| 0.2 + 1.3 * f64::from(k - 1) / 14.0).collect();
    let noise2: f64 = offsets.iter().flat_map(|&o| [lock(f_hz - o).powi(2), lock(f_hz + o).powi(2)]).sum::<f64>()
        / (2 * offsets.len()) as f64;
    Some((lock(f_hz), noise2.sqrt()))
}

/// Which samples of `d` lie further than [`TONE_GUARD_S`] from each of `exclude_s` (s), and their mean
/// pressure (Pa).
fn away_from_stalls(d: &DriveSeries, exclude_s: &[f64]) -> (Vec<bool>, f64) {
    let keep: Vec<bool> = d.t_s.iter().map(|&t| exclude_s.iter().all(|&s| (t - s).abs() > TONE_GUARD_S)).collect();
    let kept = keep.iter().filter(|k| **k).count().max(1);
    let mean = d.pressure_pa.iter().zip(&keep).filter(|x| *x.1).map(|x| x.0).sum::<f64>() / kept as f64;
    (keep, mean)
}

/// The strongest pure tone of a record: a line one whole-record periodogram bin wide.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tone {
    /// Its frequency (Hz).
    pub f_hz: f64,
    /// Its bin's power over the local floor (the median of the bins within ±[`TONE_FLOOR_HZ`]).
    pub ratio: f64,
    /// The chance that noise alone gives a ratio that high in one of the searched bins
    /// ([`TonePeriodogram`]'s tail, Bonferroni over the independent bins).
    pub p_value: f64,
}

/// Half-width of the floor a [`Tone`]'s bin is compared with (Hz): narrow, so that a line the speed's
/// wander spreads over a few tenths of a hertz raises its own floor, and only a line one bin wide (phase-
/// locked to something that keeps time, like a shaken box) stands out.
pub const TONE_FLOOR_HZ: f64 = 0.1;

/// Where a tone is looked for (Hz): the vibration band of the catalogue, widened by its ±25 %.
pub const TONE_BAND_HZ: (f64, f64) = (7.5, 37.5);

/// The periodogram of a whole pressure record for tone searches: Hann window, zero-padded to twice its
/// length, the samples within [`TONE_GUARD_S`] of the stalls set to the mean. A line phase-locked to a
/// box's motion stays in one bin however long the record, where the noise spreads over all of them, so it
/// stands out √(record / segment) times better than in the Welch spectrum's 5-s segments.
#[derive(Clone, Debug)]
pub struct TonePeriodogram {
    df: f64,
    power: Vec<f64>,
    /// The floor (median over ±[`TONE_FLOOR_HZ`]) of each block of [`Self::BLOCK_HZ`] in the band.
    floor: Vec<f64>,
    block: usize,
    first_block: usize,
    hi_hz: f64,
    /// Bins in a floor's window.
    floor_bins: usize,
}

impl TonePeriodogram {
    /// Width of the blocks that share a floor (Hz).
    const BLOCK_HZ: f64 = 0.01;

    /// The periodogram of `d`'s pressure, the stalls `exclude_s` (s) left out, and with `bars` the
    /// bars' own lines taken out ([`remove_bar_lines`] over the band). `None` without 1000 samples.
    pub fn of(d: &DriveSeries, exclude_s: &[f64], bars: Option<&BarPhase>) -> Option<Self> {
        let n = d.pressure_pa.len();
        if n < 1000 || d.dt_s.is_nan() || d.dt_s <= 0.0 {
            return None;
        }
        let (keep, mean) = away_from_stalls(d, exclude_s);
        let residual;
        let pressure: &[f64] = match bars {
            Some(b) => {
                let turning: Vec<bool> = keep.iter().zip(&d.rpm).map(|(&k, &r)| k && r > 1.0).collect();
                residual = remove_bar_lines(&d.t_s, &d.pressure_pa, &b.at_samples(d), &turning, TONE_BAND_HZ.1 + 1.0);
                &residual
            }
            None => &d.pressure_pa,
        };
        let len = (2 * n).next_power_of_two();
        let mut buf: Vec<rustfft::num_complex::Complex<f64>> = (0..len)
            .map(|i| {
                let x = if i < n && keep[i] {
                    let w = 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / (n - 1) as f64).cos();
                    (pressure[i] - mean) * w
                } else {
                    0.0
                };
                rustfft::num_complex::Complex::new(x, 0.0)
            })
            .collect();
        rustfft::FftPlanner::new().plan_fft_forward(len).process(&mut buf);
        let df = 1.0 / (len as f64 * d.dt_s);
        let power: Vec<f64> = buf[..len / 2].iter().map(|c| c.norm_sqr()).collect();
        let hi_hz = TONE_BAND_HZ.1.min(0.45 / d.dt_s);
        let block = ((Self::BLOCK_HZ / df).round() as usize).max(1);
        let half = (TONE_FLOOR_HZ / df).round() as usize;
        let first_block = (TONE_BAND_HZ.0 / df) as usize / block;
        let last_block = ((hi_hz / df) as usize / block).min(power.len() / block);
        let mut scratch = Vec::with_capacity(2 * half + 1);
        let floor = (first_block..=last_block)
            .map(|b| {
                let c = b * block + block / 2;
                scratch.clear();
                scratch.extend_from_slice(&power[c.saturating_sub(half)..(c + half + 1).min(power.len())]);
                median_in_place(&mut scratch).max(1e-300)
            })
            .collect();
        Some(Self { df, power, floor, block, first_block, hi_hz, floor_bins: 2 * half + 1 })
    }

    /// The strongest tone among the band's bins at frequencies `keep` accepts, with its p-value over
    /// them. For Gaussian noise a bin's power is exponential and the floor, the median, is ln 2 times its
    /// mean, but estimated from the window's m independent bins (zero-padding to twice the length makes
    /// neighbours alike: half the bins are independent), and a floor a few per cent low would make a noise
    /// bin look like a tone: so a bin's ratio r exceeds x with probability (1 + x ln 2 / m')^(−m'), the tail
    /// of a power over a floor estimated with m' = m/2 degrees of freedom (the median's efficiency, about
    /// half the mean's), rather than exp(−x ln 2). Bonferroni over the independent bins searched.
    fn strongest(&self, keep: impl Fn(f64) -> bool) -> Option<Tone> {
        let lo = (TONE_BAND_HZ.0 / self.df).ceil() as usize;
        let hi = ((self.hi_hz / self.df) as usize).min(self.power.len() - 1);
        let mut best: Option<(usize, f64)> = None;
        let mut bins = 0usize;
        for k in lo..=hi {
            if !keep(k as f64 * self.df) {
                continue;
            }
            bins += 1;
            let Some(&floor) = self.floor.get((k / self.block).saturating_sub(self.first_block)) else { continue };
            let r = self.power[k] / floor;
            if best.is_none_or(|x| r > x.1) {
                best = Some((k, r));
            }
        }
        let (k, ratio) = best?;
        let independent = (bins / 2).max(1) as f64;
        let m = (self.floor_bins as f64 / 4.0).max(1.0);
        let tail = (-m * (ratio * std::f64::consts::LN_2 / m).ln_1p()).exp();
        Some(Tone { f_hz: k as f64 * self.df, ratio, p_value: (independent * tail).min(1.0) })
    }

    /// The strongest tone in the band away from `avoid` ((Hz, half-width (Hz))).
    pub fn best(&self, avoid: &[(f64, f64)]) -> Option<Tone> {
        self.strongest(|f| avoid.iter().all(|&(a, w)| (f - a).abs() > w))
    }

    /// The strongest tone within `tol_hz` of `f_hz` (its p-value over those bins only).
    pub fn near(&self, f_hz: f64, tol_hz: f64) -> Option<Tone> {
        self.strongest(|f| (f - f_hz).abs() <= tol_hz)
    }
}

/// The lines a tone search leaves alone where the bars pass at `bar_hz` (Hz): every harmonic of it in
/// the band, 0.05 Hz either side. The bars' load is locked to the chain's travel, and the speed loop holds
/// the speed so steady that these lines are tones too (DEM and surrogate alike: 0.005–0.02 Hz wide over
/// 600 s, hundreds of times their floor).
pub fn bar_lines(bar_hz: f64) -> Vec<(f64, f64)> {
    if bar_hz.is_nan() || bar_hz <= 0.5 {
        return Vec::new();
    }
    (1..).map(|k| k as f64 * bar_hz).take_while(|&f| f < TONE_BAND_HZ.1 + 1.0).map(|f| (f, 0.05)).collect()
}

/// Samples this close to a stall are left out of a [`tone`] and a [`TonePeriodogram`] (s).
pub const TONE_GUARD_S: f64 = 3.0;

/// The chain's travel in bar pitches, from the counted bars: the pitches passed since the first bar at
/// each bar's time (a step is the bar indices' difference modulo the bars on the chain, a whole loop
/// where an index follows itself), and between and beyond the bars the wheel's turning
/// ([`DriveSeries::rpm`] integrated) in proportion. The bars' load repeats with this phase, not with
/// time: the speed loop lets the speed wander by a few tenths of a per cent, which spreads the bars'
/// harmonics over 0.005–0.02 Hz in 600 s, and in their phase they stay lines however the speed moved.
#[derive(Clone, Debug, PartialEq)]
pub struct BarPhase {
    /// Times of the counted bars (s), increasing.
    t_s: Vec<f64>,
    /// Pitches passed at each since the first.
    pitches: Vec<f64>,
}

impl BarPhase {
    /// From bars crossing the counting line at `t_s` (s, increasing) with indices `bar_index` on a
    /// chain of `rake_bars`. `None` with fewer than two bars or times that do not increase.
    pub fn of(t_s: &[f64], bar_index: &[u32], rake_bars: u32) -> Option<Self> {
        if t_s.len() < 2 || t_s.len() != bar_index.len() || rake_bars == 0 {
            return None;
        }
        let b = i64::from(rake_bars);
        let mut pitches = Vec::with_capacity(t_s.len());
        let mut p = 0.0;
        pitches.push(p);
        for k in 1..t_s.len() {
            if t_s[k].partial_cmp(&t_s[k - 1]) != Some(std::cmp::Ordering::Greater) {
                return None;
            }
            let step = (i64::from(bar_index[k]) - i64::from(bar_index[k - 1])).rem_euclid(b);
            p += if step == 0 { b } else { step } as f64;
            pitches.push(p);
        }
        Some(Self { t_s: t_s.to_vec(), pitches })
    }

    /// The bars' mean passing rate over their span (Hz).
    pub fn mean_rate_hz(&self) -> f64 {
        let m = self.t_s.len();
        (self.pitches[m - 1] - self.pitches[0]) / (self.t_s[m - 1] - self.t_s[0])
    }

    /// The phase (pitches) at each sample of `d`: between two bars in proportion to the wheel's turning
    /// between them (in proportion to time where the log shows none), before the first and after the last
    /// bar the turning times the pitches per turn over the bars' span. NaN where neither tells.
    pub fn at_samples(&self, d: &DriveSeries) -> Vec<f64> {
        let n = d.t_s.len().min(d.rpm.len());
        if n == 0 {
            return Vec::new();
        }
        // Revolutions of the wheel at each sample (trapezoids).
        let mut revs = vec![0.0; n];
        for i in 1..n {
            let (a, b) = (d.rpm[i - 1], d.rpm[i]);
            let step = 0.5 * (a + b) / 60.0 * (d.t_s[i] - d.t_s[i - 1]);
            revs[i] = revs[i - 1] + if step.is_finite() { step.max(0.0) } else { 0.0 };
        }
        let turned: Vec<(f64, f64)> = d.t_s[..n].iter().copied().zip(revs.iter().copied()).collect();
        let bar_revs: Vec<f64> = self.t_s.iter().map(|&t| interpolate(&turned, t).unwrap_or(0.0)).collect();
        let m = self.t_s.len();
        let span_revs = bar_revs[m - 1] - bar_revs[0];
        let per_rev = if span_revs > 0.0 { (self.pitches[m - 1] - self.pitches[0]) / span_revs } else { f64::NAN };
        (0..n)
            .map(|i| {
                let t = d.t_s[i];
                let k = self.t_s.partition_point(|&x| x <= t);
                if k == 0 {
                    self.pitches[0] - (bar_revs[0] - revs[i]) * per_rev
                } else if k >= m {
                    self.pitches[m - 1] + (revs[i] - bar_revs[m - 1]) * per_rev
                } else {
                    let (dr, dp) = (bar_revs[k] - bar_revs[k - 1], self.pitches[k] - self.pitches[k - 1]);
                    let w = if dr > 0.0 {
                        (revs[i] - bar_revs[k - 1]) / dr
                    } else {
                        (t - self.t_s[k - 1]) / (self.t_s[k] - self.t_s[k - 1])
                    };
                    self.pitches[k - 1] + w.clamp(0.0, 1.0) * dp
                }
            })
            .collect()
    }
}

/// Length of the blocks over which [`remove_bar_lines`] fits the bars' harmonics (s): their strength
/// follows what the bars carry, which changes with the box's level over minutes.
pub const BAR_LINE_BLOCK_S: f64 = 100.0;

/// How close to a harmonic of the bars a tone search of a periodogram with the bars' lines taken out
/// ([`remove_bar_lines`]) still leaves a line alone (Hz): about one cycle per [`BAR_LINE_BLOCK_S`], where
/// a line that keeps its own time is taken out with the bars'. Without the bars' phase the search leaves
/// 0.05 Hz either side ([`bar_lines`]).
pub const BAR_LINE_REMOVED_HZ: f64 = 0.01;

/// `x` (samples at the times `t_s` (s), at phases `phase` (pitches, [`BarPhase::at_samples`])) with what
/// repeats with the bars' passing taken out: its harmonics up to `max_hz` (at the bars' mean rate),
/// fitted by least squares (with a constant) over the samples `keep` marks, block by block of about
/// [`BAR_LINE_BLOCK_S`]. What keeps its own time, like a shaken box's ripple, stays: over a block it
/// drifts against the bars' phase by (its frequency's distance from the harmonic) × the block's length
/// in cycles, so it is taken out only within about one cycle per block of a harmonic.
pub fn remove_bar_lines(t_s: &[f64], x: &[f64], phase: &[f64], keep: &[bool], max_hz: f64) -> Vec<f64> {
    let n = x.len();
    let mut out = x.to_vec();
    if t_s.len() != n || phase.len() != n || keep.len() != n {
        return out;
    }
    let usable: Vec<usize> = (0..n).filter(|&i| keep[i] && phase[i].is_finite() && x[i].is_finite()).collect();
    if usable.len() < 100 {
        return out;
    }
    let (i0, i1) = (usable[0], usable[usable.len() - 1]);
    let span_s = t_s[i1] - t_s[i0];
    let rate = (phase[i1] - phase[i0]) / span_s.max(1e-9);
    if rate.is_nan() || rate <= 0.0 {
        return out;
    }
    let harmonics = ((max_hz / rate).floor() as usize).clamp(1, 64);
    let blocks = ((span_s / BAR_LINE_BLOCK_S).round() as usize).max(1);
    let dim = 2 * harmonics + 1;
    let basis = |p: f64, row: &mut Vec<f64>| {
        row.clear();
        row.push(1.0);
        let w = std::f64::consts::TAU * p;
        for k in 1..=harmonics {
            let (s, c) = (w * k as f64).sin_cos();
            row.push(c);
            row.push(s);
        }
    };
    let mut row = Vec::with_capacity(dim);
    for b in 0..blocks {
        let (lo, hi) = (t_s[i0] + span_s * b as f64 / blocks as f64, t_s[i0] + span_s * (b + 1) as f64 / blocks as f64);
        let last = b + 1 == blocks;
        let in_block = |t: f64| t >= lo && (t < hi || last && t <= hi);
        let mut ata = nalgebra::DMatrix::<f64>::zeros(dim, dim);
        let mut atb = nalgebra::DVector::<f64>::zeros(dim);
        let mut used = 0usize;
        for &i in usable.iter().filter(|&&i| in_block(t_s[i])) {
            basis(phase[i], &mut row);
            for r in 0..dim {
                atb[r] += row[r] * x[i];
                for c in 0..=r {
                    ata[(r, c)] += row[r] * row[c];
                }
            }
            used += 1;
        }
        if used < 4 * dim {
            continue;
        }
        for r in 0..dim {
            for c in r + 1..dim {
                ata[(r, c)] = ata[(c, r)];
            }
        }
        let Some(coef) = ata.cholesky().map(|ch| ch.solve(&atb)) else { continue };
        // Every sample of the block with a phase, kept or not (the stalls' are set to the mean later).
        for i in (0..n).filter(|&i| phase[i].is_finite() && in_block(t_s[i])) {
            basis(phase[i], &mut row);
            out[i] -= (1..dim).map(|r| coef[r] * row[r]).sum::<f64>();
        }
    }
    out
}

/// ln I₀(x), the modified Bessel function of the first kind and order 0, for x ≥ 0 (Abramowitz & Stegun
/// 9.8.1 and 9.8.2: relative error below 2e-7).
pub fn ln_bessel_i0(x: f64) -> f64 {
    let x = x.abs();
    if x <= 3.75 {
        let t = (x / 3.75).powi(2);
        let p = 1.0
            + t * (3.515_622_9
                + t * (3.089_942_4 + t * (1.206_749_2 + t * (0.265_973_2 + t * (0.036_076_8 + t * 0.004_581_3)))));
        p.ln()
    } else {
        let u = 3.75 / x;
        let p = 0.398_942_28
            + u * (0.013_285_92
                + u * (0.002_253_19
                    + u * (-0.001_575_65
                        + u * (0.009_162_81
                            + u * (-0.020_577_06 + u * (0.026_355_37 + u * (-0.016_476_33 + u * 0.003_923_77)))))));
        x - 0.5 * x.ln() + p.ln()
    }
}

/// The log-density of a lock-in amplitude `a` (≥ 0) of a line of amplitude `nu` in Gaussian noise of
/// standard deviation `sigma` per component (the Rice distribution; Rayleigh at `nu` = 0).
pub fn rice_ln_pdf(a: f64, nu: f64, sigma: f64) -> f64 {
    let s2 = sigma * sigma;
    (a / s2).ln() - (a * a + nu * nu) / (2.0 * s2) + ln_bessel_i0(a * nu / s2)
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

    /// A trial at 90 rpm (12 magnets: 55.6-ms intervals) from t = 0 to 120 s, the drive logged at 100 Hz,
    /// with the chain held still for 0.15 s from each of `stalls` (s), surging at 270 rpm for 0.1 s after,
    /// the pressure at 8 MPa while held; and a missing edge at 90 s.
    fn trial_with_stalls(stalls: &[f64]) -> Observed {
        let held = |t: f64| stalls.iter().any(|&s| t >= s && t < s + 0.15);
        let surge = |t: f64| stalls.iter().any(|&s| t >= s + 0.15 && t < s + 0.25);
        let rpm_at = |t: f64| {
            if held(t) {
                0.0
            } else if surge(t) {
                270.0
            } else {
                90.0
            }
        };
        // Edges where the wheel's angle (integrated at 0.1 ms) crosses each twelfth of a turn.
        let (mut edges, mut revs, mut t, mut missing) = (Vec::new(), 0.0f64, 0.0, false);
        let mut next = 1.0 / 12.0;
        while t < 120.0 {
            revs += rpm_at(t) / 60.0 * 1e-4;
            t += 1e-4;
            if revs >= next {
                next += 1.0 / 12.0;
                if t >= 90.0 && !missing {
                    missing = true;
                } else {
                    edges.push(t);
                }
            }
        }
        let ts: Vec<f64> = (0..12_000).map(|i| i as f64 * 0.01).collect();
        Observed {
            angle_deg: 117.0,
            rake_bars: 10,
            billets: 200,
            setpoint_rpm: Some(90.0),
            chain_start_s: 0.0,
            teeth: 11,
            magnets: 12,
            travel_per_rev_m: 11.0 * 0.0508,
            bars: Vec::new(),
            hall_s: edges,
            drive: Some(DriveSeries {
                dt_s: 0.01,
                pressure_pa: ts.iter().map(|&t| if held(t) { 8e6 } else { 4e5 }).collect(),
                valve: vec![0.5; ts.len()],
                rpm: ts.iter().map(|&t| rpm_at(t)).collect(),
                t_s: ts,
            }),
            end_s: 120.0,
            wheel_revs: Vec::new(),
            stopped_at_s: None,
            repose_deg: Vec::new(),
        }
    }

    /// A tone of 1 kPa at 20 Hz in white noise of 20 kPa (σ) over 600 s at 100 Hz: the lock-in's noise
    /// amplitude has a root mean square of 2σ/√N ≈ 164 Pa (each component's sd √2·σ/√N); the tone comes out
    /// within 3 of those, the noise within 25 % (30 frequencies: its mean square to ±18 %); the samples near
    /// a stall (a 2-MPa spike) are left out.
    #[test]
    fn a_tone_is_found_by_lock_in_away_from_stalls() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let n = 60_000;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
        let mut p: Vec<f64> = t
            .iter()
            .map(|&t| {
                let z: f64 = rng.sample(rand_distr::StandardNormal);
                4e5 + 1000.0 * (std::f64::consts::TAU * 20.0 * t).sin() + 2e4 * z
            })
            .collect();
        for x in &mut p[30_000..30_020] {
            *x = 2e6;
        }
        let d = DriveSeries { dt_s: 0.01, valve: vec![0.5; n], rpm: vec![90.0; n], t_s: t, pressure_pa: p };
        let expected_noise = 2.0 * 2e4 / (n as f64 - 600.0).sqrt();
        let (a, noise) = tone(&d, 20.0, &[300.1]).expect("enough samples");
        assert!((noise / expected_noise - 1.0).abs() < 0.25, "{noise} against {expected_noise}");
        assert!((a - 1000.0).abs() < 3.0 * expected_noise, "{a}");
        let (off, _) = tone(&d, 23.3, &[300.1]).expect("enough samples");
        assert!(off < 3.0 * expected_noise, "{off}");
        let (with_stall, _) = tone(&d, 20.0, &[]).expect("enough samples");
        assert!((with_stall - a).abs() > 1.0, "the spike moves the lock-in when not left out");
        assert!(tone(&d, 20.0, &(0..600).map(f64::from).collect::<Vec<_>>()).is_none());
    }

    /// The whole-record scan finds a 1-kPa tone at 23.31 Hz in 20 kPa of white noise over 600 s, to within a
    /// bin: with a Hann window its bin's power is a² N / (6 σ²) = 25 times the noise's mean (36 times the
    /// median floor), where noise alone reaches ln(18 000)/ln 2 ≈ 14 over the band's bins. Noise alone
    /// gives no significant tone; an avoided line is not reported.
    #[test]
    fn the_tone_scan_finds_a_weak_phase_locked_line() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let n = 60_000;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
        let noise: Vec<f64> = (0..n).map(|_| 2e4 * rng.sample::<f64, _>(rand_distr::StandardNormal)).collect();
        let with = |a: f64, f: f64| DriveSeries {
            dt_s: 0.01,
            valve: vec![0.5; n],
            rpm: vec![90.0; n],
            pressure_pa: t
                .iter()
                .zip(&noise)
                .map(|(&t, z)| 4e5 + a * (std::f64::consts::TAU * f * t).sin() + z)
                .collect(),
            t_s: t.clone(),
        };
        let scan =
            |d: DriveSeries, avoid: &[(f64, f64)]| TonePeriodogram::of(&d, &[], None).and_then(|pg| pg.best(avoid));
        let found = scan(with(1000.0, 23.31), &[]).expect("samples");
        assert!((found.f_hz - 23.31).abs() < 0.002, "{found:?}");
        assert!(found.p_value < 1e-4, "{found:?}");
        let none = scan(with(0.0, 23.31), &[]).expect("samples");
        assert!(none.p_value > 0.01, "{none:?}");
        let avoided = scan(with(1000.0, 23.31), &[(23.3, 0.2)]).expect("samples");
        assert!((avoided.f_hz - 23.31).abs() > 0.2 && avoided.p_value > 0.01, "{avoided:?}");
        let lines = bar_lines(4.125);
        assert!((lines[0].0 - 4.125).abs() < 1e-12 && (lines[3].0 - 16.5).abs() < 1e-12, "{lines:?}");
    }

    /// The bars' phase counts a skipped bar index as two pitches and an index that follows itself as a
    /// whole loop, and follows the wheel between and beyond the bars.
    #[test]
    fn the_bar_phase_follows_the_indices_and_the_wheel() {
        assert!(BarPhase::of(&[1.0], &[0], 10).is_none());
        assert!(BarPhase::of(&[1.0, 1.0], &[0, 1], 10).is_none(), "times must increase");
        let p = BarPhase::of(&[1.0, 2.0, 3.0, 4.0], &[8, 9, 1, 1], 10).unwrap();
        assert_eq!(p.pitches, vec![0.0, 1.0, 3.0, 13.0]);
        // The wheel turns at 60 rpm from t = 0.5 s to 2.5 s and at 120 rpm after: between the bars the
        // phase goes with the turning, not the time, and beyond them with the span's pitches per turn.
        let t: Vec<f64> = (0..=500).map(|i| f64::from(i) * 0.01).collect();
        let rpm: Vec<f64> = t
            .iter()
            .map(|&t| {
                if t < 0.5 {
                    0.0
                } else if t < 2.5 {
                    60.0
                } else {
                    120.0
                }
            })
            .collect();
        let d = DriveSeries { dt_s: 0.01, pressure_pa: vec![0.0; t.len()], valve: vec![0.0; t.len()], rpm, t_s: t };
        let two = BarPhase::of(&[1.0, 3.0], &[0, 1], 10).unwrap();
        assert!(two.at_samples(&DriveSeries { dt_s: 0.01, ..DriveSeries::default() }).is_empty());
        let ph = two.at_samples(&d);
        // 2.5 turns between the bars (1.0 → 2.5 s at 1 rev/s, 2.5 → 3.0 s at 2 rev/s), so 0.4 pitches a
        // turn; the trapezoids across the steps of the speed add up to 0.005 turns.
        assert!((ph[250] - 1.5 / 2.5).abs() < 0.005, "{}", ph[250]);
        assert!((ph[400] - (1.0 + 2.0 / 2.5)).abs() < 0.005, "{}", ph[400]);
        assert!((ph[50] + 0.5 / 2.5).abs() < 0.005 && (ph[0] - ph[50]).abs() < 0.005, "{} {}", ph[0], ph[50]);
    }

    /// Bar lines 30/k kPa at the first nine harmonics of a bar rate that wanders by ±0.3 % hide a 1-kPa
    /// tone 0.03 Hz from the third from a search that leaves 0.05 Hz either side of each harmonic; with
    /// the lines taken out in the bars' phase it is found within a bin, with the bars' lines left
    /// alone only 0.01 Hz either side, and without it nothing near the lines stands out.
    #[test]
    fn the_bars_lines_are_taken_out_in_their_phase() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let n = 60_000;
        let dt = 0.01;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * dt).collect();
        let rate = |t: f64| 4.11 * (1.0 + 0.003 * (std::f64::consts::TAU * 0.05 * t).sin());
        let mut phase = vec![0.0; n];
        for i in 1..n {
            phase[i] = phase[i - 1] + 0.5 * (rate(t[i - 1]) + rate(t[i])) * dt;
        }
        // The bars cross the counting line where the phase passes a whole number.
        let (mut bt, mut bi) = (Vec::new(), Vec::new());
        for i in 1..n {
            if phase[i].floor() > phase[i - 1].floor() {
                let w = (phase[i].floor() - phase[i - 1]) / (phase[i] - phase[i - 1]);
                bt.push(t[i - 1] + w * dt);
                bi.push(phase[i].floor() as u32 % 10);
            }
        }
        let noise: Vec<f64> = (0..n).map(|_| 2e4 * rng.sample::<f64, _>(rand_distr::StandardNormal)).collect();
        let with = |a: f64| DriveSeries {
            dt_s: dt,
            valve: vec![0.5; n],
            rpm: t.iter().map(|&t| rate(t) * 60.0 / 2.75).collect(),
            pressure_pa: (0..n)
                .map(|i| {
                    let lines: f64 = (1..=9)
                        .map(|k| 3e4 / k as f64 * (std::f64::consts::TAU * k as f64 * phase[i] + k as f64).cos())
                        .sum();
                    4e5 + lines + a * (std::f64::consts::TAU * 12.30 * t[i]).sin() + noise[i]
                })
                .collect(),
            t_s: t.clone(),
        };
        let bars = BarPhase::of(&bt, &bi, 10).unwrap();
        assert!((bars.mean_rate_hz() - 4.11).abs() < 0.001, "{}", bars.mean_rate_hz());
        let removed: Vec<(f64, f64)> = bar_lines(4.11).iter().map(|&(f, _)| (f, BAR_LINE_REMOVED_HZ)).collect();
        let raw = TonePeriodogram::of(&with(1000.0), &[], None).unwrap().best(&bar_lines(4.11)).unwrap();
        assert!((raw.f_hz - 12.30).abs() > 0.04, "{raw:?}");
        let found = TonePeriodogram::of(&with(1000.0), &[], Some(&bars)).unwrap().best(&removed).unwrap();
        assert!((found.f_hz - 12.30).abs() < 0.002 && found.p_value < 1e-4, "{found:?}");
        let none = TonePeriodogram::of(&with(0.0), &[], Some(&bars)).unwrap();
        assert!(none.best(&removed).unwrap().p_value > 0.01, "{:?}", none.best(&removed));
        // The lines themselves are gone to the noise's level.
        for k in 2..=9 {
            let at = none.near(4.11 * k as f64, 0.02).unwrap();
            assert!(at.ratio < 15.0, "harmonic {k}: {at:?}");
        }
    }

    /// ln I₀ against tabulated values (A&S table 9.8), and the Rice density integrates to 1 and is the
    /// Rayleigh density without a line.
    #[test]
    fn the_rice_density_is_normalised() {
        for (x, i0) in
            [(0.0, 1.0), (1.0, 1.266_065_878), (3.75, 9.118_945_860), (5.0, 27.239_871_82), (10.0, 2_815.716_628)]
        {
            assert!((ln_bessel_i0(x) - f64::ln(i0)).abs() < 5e-7, "{x}: {} against {}", ln_bessel_i0(x), f64::ln(i0));
        }
        for nu in [0.0, 0.5, 3.0, 20.0] {
            let h = 1e-3;
            let total: f64 = (1..60_000).map(|i| rice_ln_pdf(i as f64 * h, nu, 1.3).exp() * h).sum();
            assert!((total - 1.0).abs() < 1e-3, "nu {nu}: {total}");
        }
        let rayleigh = |a: f64, s: f64| (a / (s * s)).ln() - a * a / (2.0 * s * s);
        assert!((rice_ln_pdf(2.0, 0.0, 1.3) - rayleigh(2.0, 1.3)).abs() < 1e-12);
    }

    /// Stalls are counted once each (the surge after one is part of it, and so is a second within 2 s),
    /// and a missing edge is not one.
    #[test]
    fn stalls_are_counted_once_each() {
        let obs = trial_with_stalls(&[30.0, 31.0, 60.0]);
        let h = hall_stats(&obs);
        assert_eq!(h.stalls.len(), 2, "{:?}", h.stalls);
        assert!((h.stalls[0] - 30.0).abs() < 0.1 && (h.stalls[1] - 60.0).abs() < 0.1, "{:?}", h.stalls);
        assert_eq!(h.long, 1, "the missing edge at 90 s");
        assert!((h.span_s - 117.0).abs() < 0.1, "{}", h.span_s);
        assert!(hall_stats(&trial_with_stalls(&[])).stalls.is_empty());
    }
}
