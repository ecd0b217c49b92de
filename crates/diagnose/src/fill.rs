//! The fill side: each counted bar's count distribution under the baseline or an extension (the calibrated
//! surrogate, conditioned on the bar's own inputs), the exact log-likelihood of the counts, and the
//! discrepancy tests along `totals`, `bar_index`, `time` and `sprocket_phase`.

use crate::Discrepancy;
use crate::data::Bar;
use canetwin_meter::extensions::Extensions;
use canetwin_meter::stats::chi_square_sf;
use canetwin_meter::surrogate::{Baseline, CATEGORIES, FillInputs, Shift, SurrogateFile};

/// Share of bars miscounted by one billet (up or down with equal chance, never below 0) that the
/// likelihood allows for: counting by eye or by a light curtain is not perfect (`spec/diagnosis.md` asks
/// the hidden-effect tests to miscount 1 % of bars).
pub const MISCOUNT: f64 = 0.01;

/// The count model the data are compared with.
#[derive(Clone, Debug)]
pub struct FillContext<'a> {
    /// The calibrated surrogate.
    pub model: &'a SurrogateFile,
    /// The baseline device's billets and sprocket.
    pub baseline: Baseline,
    /// Chain angle (degrees).
    pub angle_deg: f64,
}

impl FillContext<'_> {
    /// The shift an extension gives `bar`.
    pub fn shift(&self, ext: &Extensions, bar: &Bar) -> Shift {
        self.model.extensions.shift(ext, bar.bar_index, self.angle_deg, bar.rpm, &self.baseline)
    }

    /// P(observed count = k), k = 0 … 4+, for `bar` under `shift`, with the miscount allowance.
    pub fn probabilities(&self, bar: &Bar, shift: Shift) -> [f64; CATEGORIES] {
        let x = FillInputs {
            angle_deg: self.angle_deg,
            rpm: bar.rpm,
            box_remaining: bar.box_remaining,
            prev_count: bar.prev,
            fed: bar.fed,
        };
        let p = self.model.model.probabilities_shifted(&x, shift);
        let e = MISCOUNT;
        let mut q = [0.0; CATEGORIES];
        for k in 0..CATEGORIES {
            q[k] += (1.0 - e) * p[k];
            let down = if k == 0 { 0 } else { k - 1 };
            let up = (k + 1).min(CATEGORIES - 1);
            q[down] += 0.5 * e * p[k];
            q[up] += 0.5 * e * p[k];
        }
        q
    }

    /// Probabilities of every bar under the extension `ext` (empty: the baseline), each conditioned on the
    /// observed previous count: the exact likelihood of the counts as a Markov chain.
    pub fn all_probabilities(&self, bars: &[Bar], ext: &Extensions) -> Vec<[f64; CATEGORIES]> {
        bars.iter().map(|b| self.probabilities(b, self.shift(ext, b))).collect()
    }

    /// Each bar's distribution under `ext` not conditioned on the data's counts: the previous count is
    /// averaged over the model's own distribution for the previous bar (a forward recursion). This is what the
    /// discrepancy tests compare with, so that the data's own counts (an injected run of misses, say) cannot
    /// make the expectation follow them.
    pub fn marginal_probabilities(&self, bars: &[Bar], ext: &Extensions) -> Vec<[f64; CATEGORIES]> {
        let mut out = Vec::with_capacity(bars.len());
        let mut prev: Option<[f64; CATEGORIES]> = None;
        for b in bars {
            let shift = self.shift(ext, b);
            let p = match prev {
                None => self.probabilities(&Bar { prev: None, ..*b }, shift),
                Some(pp) => {
                    let mut acc = [0.0; CATEGORIES];
                    for (k, w) in pp.iter().enumerate() {
                        if *w <= 0.0 {
                            continue;
                        }
                        let q = self.probabilities(&Bar { prev: Some(k as u32), ..*b }, shift);
                        for j in 0..CATEGORIES {
                            acc[j] += w * q[j];
                        }
                    }
                    acc
                }
            };
            out.push(p);
            prev = Some(p);
        }
        out
    }
}

/// Log-likelihood of the counts given each bar's probabilities.
pub fn log_likelihood(bars: &[Bar], probs: &[[f64; CATEGORIES]]) -> f64 {
    bars.iter().zip(probs).map(|(b, p)| p[(b.count as usize).min(CATEGORIES - 1)].max(1e-300).ln()).sum()
}

/// Mean and variance of the (4-capped) count under `p`.
fn moments(p: &[f64; CATEGORIES]) -> (f64, f64) {
    let m: f64 = p.iter().enumerate().map(|(k, pk)| k as f64 * pk).sum();
    let v: f64 = p.iter().enumerate().map(|(k, pk)| (k as f64 - m).powi(2) * pk).sum();
    (m, v.max(1e-9))
}

/// Sq, Se, Sm of observed counts, and their expectations under `probs` (fractions).
pub fn rates(bars: &[Bar], probs: &[[f64; CATEGORIES]]) -> ([f64; 3], [f64; 3]) {
    let n = bars.len().max(1) as f64;
    let mut obs = [0.0; 3];
    let mut exp = [0.0; 3];
    for (b, p) in bars.iter().zip(probs) {
        match b.count {
            1 => obs[0] += 1.0,
            0 => obs[1] += 1.0,
            _ => obs[2] += 1.0,
        }
        exp[0] += p[1];
        exp[1] += p[0];
        exp[2] += 1.0 - p[0] - p[1];
    }
    (obs.map(|x| x / n), exp.map(|x| x / n))
}

/// Pearson's X² of observed category counts against expected ones, categories with an expectation below 5
/// merged into their neighbour; (statistic, degrees of freedom).
fn pearson(obs: &[f64], exp: &[f64]) -> (f64, u32) {
    let mut o = Vec::new();
    let mut e = Vec::new();
    let (mut ao, mut ae) = (0.0, 0.0);
    for (x, y) in obs.iter().zip(exp) {
        ao += x;
        ae += y;
        if ae >= 5.0 {
            o.push(ao);
            e.push(ae);
            ao = 0.0;
            ae = 0.0;
        }
    }
    if ae > 0.0 {
        if let (Some(lo), Some(le)) = (o.last_mut(), e.last_mut()) {
            *lo += ao;
            *le += ae;
        } else {
            o.push(ao);
            e.push(ae);
        }
    }
    let x2 = o.iter().zip(&e).map(|(o, e)| (o - e).powi(2) / e.max(1e-9)).sum();
    (x2, (o.len() as u32).saturating_sub(1).max(1))
}

/// Groups the bars' count sums and compares them with their expectations, after scaling the expectation
/// so that the totals agree (the `totals` test covers the overall level): Σ_g (S_g − r E_g)² / V_g with
/// r = ΣS/ΣE, degrees of freedom G − 1.
fn grouped(
    bars: &[Bar],
    probs: &[[f64; CATEGORIES]],
    group: impl Fn(usize, &Bar) -> usize,
    groups: usize,
) -> (f64, u32) {
    let (x2, df) = grouped_raw(bars, probs, group, groups);
    (x2 / dispersion(bars, probs), df)
}

/// Per group: the (4-capped) counts' sum, its expectation and its variance under the probabilities.
struct GroupSums {
    s: Vec<f64>,
    e: Vec<f64>,
    v: Vec<f64>,
}

impl GroupSums {
    fn of(bars: &[Bar], probs: &[[f64; CATEGORIES]], group: impl Fn(usize, &Bar) -> usize, groups: usize) -> Self {
        let mut out = Self { s: vec![0.0; groups], e: vec![0.0; groups], v: vec![0.0; groups] };
        for (i, (b, p)) in bars.iter().zip(probs).enumerate() {
            let g = group(i, b).min(groups - 1);
            let (m, var) = moments(p);
            out.s[g] += f64::from(b.count.min(4));
            out.e[g] += m;
            out.v[g] += var;
        }
        out
    }
}

fn grouped_raw(
    bars: &[Bar],
    probs: &[[f64; CATEGORIES]],
    group: impl Fn(usize, &Bar) -> usize,
    groups: usize,
) -> (f64, u32) {
    let GroupSums { s, e, v } = GroupSums::of(bars, probs, group, groups);
    let r = s.iter().sum::<f64>() / e.iter().sum::<f64>().max(1e-9);
    let used: Vec<usize> = (0..groups).filter(|&g| v[g] > 0.0 && e[g] > 0.0).collect();
    let x2: f64 = used.iter().map(|&g| (s[g] - r * e[g]).powi(2) / (r * r * v[g]).max(1e-9)).sum();
    (x2, (used.len() as u32).saturating_sub(1).max(1))
}

/// The largest squared z of one group's count sum against its expectation, on the same scale as
/// [`grouped`]'s terms (expectations scaled to the total, the dispersion divided out).
fn grouped_max_z2(
    bars: &[Bar],
    probs: &[[f64; CATEGORIES]],
    group: impl Fn(usize, &Bar) -> usize,
    groups: usize,
) -> f64 {
    let GroupSums { s, e, v } = GroupSums::of(bars, probs, group, groups);
    let r = s.iter().sum::<f64>() / e.iter().sum::<f64>().max(1e-9);
    // The group's residual against the others' (its share of the total is fixed by the scaling): variance
    // r² V_g (1 − E_g/ΣE).
    let et = e.iter().sum::<f64>().max(1e-9);
    let d = dispersion(bars, probs);
    (0..groups)
        .filter(|&g| v[g] > 0.0 && e[g] > 0.0)
        .map(|g| (s[g] - r * e[g]).powi(2) / (r * r * v[g] * (1.0 - e[g] / et)).max(1e-9) / d)
        .fold(0.0, f64::max)
}

/// Pearson's dispersion of the counts about the model, floored at 1: Σ (c − μ)² / σ² / n. A count
/// distribution wider than the model's (a mixture, extra misses) inflates every grouped statistic by this
/// factor; the grouped tests divide it out (quasi-likelihood), so that they detect a pattern across groups
/// and leave a wrong overall distribution to the `totals` test.
pub fn dispersion(bars: &[Bar], probs: &[[f64; CATEGORIES]]) -> f64 {
    let n = bars.len().max(1) as f64;
    let s: f64 = bars
        .iter()
        .zip(probs)
        .map(|(b, p)| {
            let (m, v) = moments(p);
            (f64::from(b.count.min(4)) - m).powi(2) / v
        })
        .sum();
    (s / n).max(1.0)
}

/// The `time` test's raw statistics of `bars` against `probs`: the centred chi-square of the count sums
/// in [`TIME_BINS`] equal-count bins, and the squared z of the residuals' linear trend (no dispersion
/// correction: their null distribution is taken from simulations).
pub fn time_statistics(bars: &[Bar], probs: &[[f64; CATEGORIES]]) -> (f64, f64) {
    let n = bars.len();
    if n < 2 {
        return (0.0, 0.0);
    }
    let (xb, _) = grouped_raw(bars, probs, |i, _| i * TIME_BINS / n, TIME_BINS);
    let t0 = bars[0].t_s;
    let span = (bars[n - 1].t_s - t0).max(1e-9);
    let tau: Vec<f64> = bars.iter().map(|b| (b.t_s - t0) / span).collect();
    let tm = tau.iter().sum::<f64>() / n as f64;
    let (mut num, mut den) = (0.0, 0.0);
    for ((b, p), t) in bars.iter().zip(probs).zip(&tau) {
        let (m, v) = moments(p);
        num += (f64::from(b.count.min(4)) - m) * (t - tm);
        den += v * (t - tm).powi(2);
    }
    (xb, num * num / den.max(1e-12))
}

/// Replicates of the `time` test's parametric bootstrap: p-values resolve to 1/1000, well below the
/// per-dimension level (the family's 5 % over about 7 dimensions, 0.7 %).
pub const TIME_REPLICATES: usize = 999;

impl FillContext<'_> {
    /// The `time` statistics' null distribution under `ext` at the data's own inputs (each bar's speed
    /// and billets in the box): `replicates` count sequences drawn from the model's Markov chain (each bar
    /// from its distribution given the previous drawn count, with the miscount allowance), each scored
    /// against the same marginal distributions as the data ([`time_statistics`]). The model's jams, runs of
    /// empty bars whose length the chain sets, are in the null as often as the model makes them, which a
    /// handful of whole-twin runs cannot show. Deterministic in `seed`.
    pub fn time_null(
        &self,
        bars: &[Bar],
        marginal: &[[f64; CATEGORIES]],
        ext: &Extensions,
        replicates: usize,
        seed: u64,
    ) -> Vec<(f64, f64)> {
        use rand::{Rng, SeedableRng};
        let shifts: Vec<Shift> = bars.iter().map(|b| self.shift(ext, b)).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut sim: Vec<Bar> = bars.to_vec();
        (0..replicates)
            .map(|_| {
                let mut prev: Option<u32> = bars.first().and_then(|b| b.prev);
                for (b, s) in sim.iter_mut().zip(&shifts) {
                    b.prev = prev;
                    let q = self.probabilities(b, *s);
                    let u: f64 = rng.random();
                    let mut acc = 0.0;
                    let mut k = CATEGORIES - 1;
                    for (j, qj) in q.iter().enumerate() {
                        acc += qj;
                        if u < acc {
                            k = j;
                            break;
                        }
                    }
                    b.count = k as u32;
                    prev = Some(k as u32);
                }
                time_statistics(&sim, marginal)
            })
            .collect()
    }
}

/// Share of `null` at or above `x`, counting the data as one of the draws: (1 + #{y ≥ x}) / (n + 1).
pub fn empirical_sf(x: f64, null: &[f64]) -> f64 {
    let above = null.iter().filter(|&&y| y >= x).count();
    (1 + above) as f64 / (null.len() + 1) as f64
}

/// Number of time bins of the `time` test.
pub const TIME_BINS: usize = 8;

/// Per-group observed and expected mean counts (for plots and the report): (observed, expected) per group.
pub fn group_means(
    bars: &[Bar],
    probs: &[[f64; CATEGORIES]],
    group: impl Fn(usize, &Bar) -> usize,
    groups: usize,
) -> Vec<(f64, f64)> {
    let mut acc = vec![(0.0, 0.0, 0usize); groups];
    for (i, (b, p)) in bars.iter().zip(probs).enumerate() {
        let g = group(i, b).min(groups - 1);
        acc[g].0 += f64::from(b.count.min(4));
        acc[g].1 += moments(p).0;
        acc[g].2 += 1;
    }
    acc.into_iter().map(|(s, e, n)| if n == 0 { (0.0, 0.0) } else { (s / n as f64, e / n as f64) }).collect()
}

/// The fill dimensions' tests of the counts against `probs`, at significance level `alpha` each.
pub fn discrepancies(
    bars: &[Bar],
    probs: &[[f64; CATEGORIES]],
    marginal: &[[f64; CATEGORIES]],
    time_null: Option<&[(f64, f64)]>,
    rake_bars: u32,
    teeth: u32,
    alpha: f64,
) -> Vec<Discrepancy> {
    let n = bars.len();
    let mut out = Vec::new();
    if n < 20 {
        return out;
    }
    // totals: the histogram 0, 1, 2, 3, 4+.
    let mut obs = [0.0; CATEGORIES];
    let mut exp = [0.0; CATEGORIES];
    for (b, p) in bars.iter().zip(probs) {
        obs[(b.count as usize).min(CATEGORIES - 1)] += 1.0;
        for k in 0..CATEGORIES {
            exp[k] += p[k];
        }
    }
    let (x2, df) = pearson(&obs, &exp);
    out.push(Discrepancy::new("totals", x2, df, alpha));
    // bar_index: count sums per bar on the chain, the chi-square over all bars (a pattern along the
    // chain) and the largest single bar's z (one bad bar: the common fault, which the chi-square's 9
    // degrees of freedom dilute), each Bonferroni-corrected, the smaller p doubled.
    let g = rake_bars.max(1) as usize;
    let (x2, df) = grouped(bars, probs, |_, b| b.bar_index as usize, g);
    let z2 = grouped_max_z2(bars, probs, |_, b| b.bar_index as usize, g);
    let p_chi = chi_square_sf(x2, df);
    let p_one = (g as f64 * chi_square_sf(z2, 1)).min(1.0);
    let p_bar = (2.0 * p_chi.min(p_one)).min(1.0);
    let (stat, df) = if p_one < p_chi { (z2, 1) } else { (x2, df) };
    out.push(Discrepancy {
        p_value: p_bar,
        significant: p_bar < alpha,
        ..Discrepancy::new("bar_index", stat, df, alpha)
    });
    // time: count sums in equal-count bins along the trial, and a linear trend of the residuals, against the
    // model's distributions not conditioned on the data (`marginal`), so that the expectation cannot follow
    // the data; their null distribution is the model's own (`time_null`: [`FillContext::time_null`]), whose
    // jams are as long as the model makes them.
    let (xb, z2) = time_statistics(bars, marginal);
    let (p_bins, p_trend) = match time_null {
        Some(null) if null.len() >= 3 => (
            empirical_sf(xb, &null.iter().map(|x| x.0).collect::<Vec<_>>()),
            empirical_sf(z2, &null.iter().map(|x| x.1).collect::<Vec<_>>()),
        ),
        _ => (chi_square_sf(xb, TIME_BINS as u32 - 1), chi_square_sf(z2, 1)),
    };
    let p_time = (2.0 * p_bins.min(p_trend)).min(1.0);
    let (stat, df) = if p_trend <= p_bins { (z2, 1) } else { (xb, TIME_BINS as u32 - 1) };
    out.push(Discrepancy { p_value: p_time, significant: p_time < alpha, ..Discrepancy::new("time", stat, df, alpha) });
    // sprocket_phase: count sums against the drive wheel's phase, one bin per tooth.
    let z = teeth.max(2) as usize;
    let (x2, df) = grouped(bars, probs, |_, b| ((b.wheel_phase * z as f64) as usize).min(z - 1), z);
    out.push(Discrepancy::new("sprocket_phase", x2, df, alpha));
    out
}
