//! The surrogate fill model: the distribution of a rake bar's count given the chain angle, the chain speed,
//! the billets left in the box and the previous bar's count, calibrated from DEM seed-filling runs.
//!
//! The count (0, 1, 2, 3, 4+) is an ordered category, so the model is the proportional-odds (ordered
//! logit) model: P(count ≤ k) = σ(c_k − η) with η = β · x(inputs) and increasing cut points c_0 < … < c_3.
//! It is smooth in every input, needs few parameters (one per feature plus four cuts) and is fitted by
//! maximum likelihood on every fill event of the calibration runs. Features are named, so further inputs
//! (model extensions: vibration, a defective bar, the billet shape) are added as features and calibrated
//! the same way. Successive bars are correlated in the DEM (a bar that took many billets leaves a hollow);
//! the previous count is a feature, and the calibration reports how much it improves the likelihood.

use crate::extensions::Extensions;
use serde::{Deserialize, Serialize};

/// Format tag of a surrogate file.
pub const FORMAT: &str = "canetwin-surrogate/1";

/// Count categories: 0, 1, 2, 3, 4+.
pub const CATEGORIES: usize = 5;

/// What the model is conditioned on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FillInputs {
    /// Chain angle from the horizontal (degrees).
    pub angle_deg: f64,
    /// Chain drive-wheel speed (rpm).
    pub rpm: f64,
    /// Billets in the box when the bar passes the counting line.
    pub box_remaining: f64,
    /// The previous counted bar's count (None for the first bar of a run).
    pub prev_count: Option<u32>,
    /// Whether a feed is topping the box up ([`FedLatch`]): billets then keep arriving on the bed from
    /// above, which keeps it moving, where a draining box can bridge and leave the bars empty.
    pub fed: bool,
}

/// Whether a feed tops the box up, bar by bar: on from the chain's start for a feed at a rate, and from
/// the first bar at or below the level for a feed to a level (above it the feed adds nothing and the box
/// drains); off without a feed. The same rule for the DEM runs, the surrogate and measured trials (where
/// the level is the trial's median box level).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FedLatch {
    level: Option<f64>,
    on: bool,
}

impl FedLatch {
    /// No feed.
    pub const OFF: FedLatch = FedLatch { level: None, on: false };

    /// The latch of a `[feed]` section.
    pub fn of(feed: &crate::config::Feed) -> Self {
        match feed.mode {
            crate::config::FeedMode::Off => Self::OFF,
            crate::config::FeedMode::Rate => FedLatch { level: None, on: true },
            crate::config::FeedMode::Level => Self::level(feed.level as f64),
        }
    }

    /// A feed to `level` billets.
    pub fn level(level: f64) -> Self {
        FedLatch { level: Some(level), on: false }
    }

    /// The feed of a recorded run that loaded `loaded` billets, from its bars' (count, billets in the box):
    /// fed when it counted more billets than it loaded, to its median box level (the upper median), which
    /// it returns; off otherwise. How a measured trial's feed is read (the trial format has no feed).
    pub fn of_record(loaded: u32, bars: impl Iterator<Item = (u32, f64)> + Clone) -> (Self, Option<f64>) {
        let counted: u64 = bars.clone().map(|(c, _)| u64::from(c)).sum();
        if counted <= u64::from(loaded) {
            return (Self::OFF, None);
        }
        let mut v: Vec<f64> = bars.map(|(_, n)| n).collect();
        v.sort_by(f64::total_cmp);
        let level = v[v.len() / 2];
        (Self::level(level), Some(level))
    }

    /// Whether the latch is on (as of its last update).
    pub fn is_on(&self) -> bool {
        self.on
    }

    /// Whether the bar that sees `box_remaining` billets is fed.
    pub fn update(&mut self, box_remaining: f64) -> bool {
        if let Some(l) = self.level {
            self.on |= box_remaining <= l;
        }
        self.on
    }
}

/// The features the model knows, by name: each maps the inputs to a number of order 1. With a = (θ −
/// 112°)/15°, v = (rpm − 90)/30, f = billets in the box / 200 and the previous count c: `angle` a,
/// `speed` v, `fill` f, `fill2` f², `fill3` f³, `angle_fill` a f, `speed_fill` v f, `angle2` a², `speed2`
/// v², `prev` min(c, 4)/4, `prev0` [c = 0], `prev_hi` [c ≥ 3], `prev0_fill` [c = 0] f, and with the fed
/// indicator F ([`FillInputs::fed`]) `fed` F, `fed_fill` F f, `fed_angle` F a, `fed_prev0` F [c = 0], and
/// `speed_prev0` v [c = 0], `angle_prev0` a [c = 0].
pub const KNOWN_FEATURES: [&str; 19] = [
    "angle",
    "speed",
    "fill",
    "fill2",
    "fill3",
    "angle_fill",
    "speed_fill",
    "angle2",
    "speed2",
    "prev",
    "prev0",
    "prev_hi",
    "prev0_fill",
    "fed",
    "fed_fill",
    "fed_angle",
    "fed_prev0",
    "speed_prev0",
    "angle_prev0",
];

/// The features `canetwin calibrate` fits. Chosen on held-out DEM runs (112° and 117° at 75 and 90 rpm):
/// the indicator terms of the previous count capture the runs of empty bars when the bed jams; more
/// speed terms only fitted the calibration runs' noise.
/// The `fed*` terms are fitted only when the design has fed runs (`--feed-levels`).
pub const CALIBRATED_FEATURES: [&str; 16] = [
    "angle",
    "speed",
    "fill",
    "fill2",
    "fill3",
    "angle_fill",
    "speed_fill",
    "angle2",
    "prev",
    "prev0",
    "prev_hi",
    "prev0_fill",
    "fed",
    "fed_fill",
    "fed_angle",
    "fed_prev0",
];

/// The features of the empty-bar hurdle ([`FillModel`]) that `canetwin calibrate` fits: whether the bed
/// jammed at the last bar (by box level, chain speed and angle, and fed), the chain speed, the chain angle,
/// and whether the box is fed. Without the hurdle the model gives too many bars of one billet (the jams'
/// empty bars pull the whole distribution down); without `speed` it misses the slower chain's multiples;
/// without `fed` it empties too many bars of a fed box, which rarely jams. `speed_prev0` is the largest
/// term: at 120 rpm an empty bar is a gap in the stream (the next bar is empty a third to a half of the
/// time), at 60–90 rpm it is the bed bridged, which stays so (0.9–1.0). Chosen among eight variants by
/// BIC on the 160 runs of the calibration design (`--repeats 8`) alone; the README's held-out table
/// scores them all, and the one that scores best there is not this one. The `fed*` ones only with fed runs.
pub const CALIBRATED_ZERO_FEATURES: [&str; 8] =
    ["prev0", "prev0_fill", "fed_prev0", "speed", "fed", "angle", "speed_prev0", "angle_prev0"];

/// Reference values that centre and scale the inputs (so the coefficients are comparable).
const ANGLE_C: f64 = 112.0;
const ANGLE_S: f64 = 15.0;
const RPM_C: f64 = 90.0;
const RPM_S: f64 = 30.0;
const FILL_S: f64 = 200.0;

fn feature(name: &str, x: &FillInputs, prev_default: f64) -> f64 {
    let a = (x.angle_deg - ANGLE_C) / ANGLE_S;
    let v = (x.rpm - RPM_C) / RPM_S;
    let f = x.box_remaining / FILL_S;
    // The first bar of a run has no predecessor: the indicators take the calibration's shares (fixed
    // typical values; the first bar is one of ~100).
    let p0 = x.prev_count.map_or(0.2, |c| f64::from(c == 0));
    match name {
        "angle" => a,
        "speed" => v,
        "fill" => f,
        "fill2" => f * f,
        "angle_fill" => a * f,
        "speed_fill" => v * f,
        "angle2" => a * a,
        "fill3" => f * f * f,
        "speed2" => v * v,
        "prev" => x.prev_count.map_or(prev_default, |c| c.min(4) as f64 / 4.0),
        "prev0" => p0,
        "prev_hi" => x.prev_count.map_or(0.3, |c| f64::from(c >= 3)),
        "prev0_fill" => p0 * f,
        "fed" => f64::from(x.fed),
        "fed_fill" => f64::from(x.fed) * f,
        "fed_angle" => f64::from(x.fed) * a,
        "fed_prev0" => f64::from(x.fed) * p0,
        "speed_prev0" => v * p0,
        "angle_prev0" => a * p0,
        _ => 0.0,
    }
}

fn sigmoid(z: f64) -> f64 {
    if z >= 0.0 {
        1.0 / (1.0 + (-z).exp())
    } else {
        let e = z.exp();
        e / (1.0 + e)
    }
}

/// The ordered-logit fill model, with an optional hurdle for the empty bar.
///
/// With F_k = σ(c_k − η): without `zero_features`, P(count ≤ k) = F_k (proportional odds). With them, the
/// empty bar has its own predictor ζ on top of η, P(0) = σ(c_0 − η − ζ), and the non-empty counts keep the
/// ordered logit's shape: P(k) = (1 − P(0)) (F_k − F_{k−1}) / (1 − F_0) for k ≥ 1. A bed that jams empties
/// bars without shifting how many billets the bars that do fill take (ζ = 0 is the plain model).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FillModel {
    /// Feature names (from [`KNOWN_FEATURES`]), in the order of `beta`.
    pub features: Vec<String>,
    /// Coefficients β, one per feature.
    pub beta: Vec<f64>,
    /// Cut points c_0 < c_1 < c_2 < c_3 between the categories 0 | 1 | 2 | 3 | 4+.
    pub cuts: [f64; 4],
    /// Value of the `prev` feature for the first bar of a run (the calibration data's mean).
    pub prev_default: f64,
    /// Features of the empty-bar hurdle ζ (absent: none, the plain ordered logit).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub zero_features: Vec<String>,
    /// Their coefficients, one per feature of `zero_features`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub zero_beta: Vec<f64>,
}

/// A model fitted to data, with how well it fits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitReport {
    /// Observations (bars).
    pub bars: usize,
    /// Maximised log-likelihood.
    pub log_likelihood: f64,
    /// Log-likelihood without the previous count's features (`prev*`).
    pub log_likelihood_without_prev: f64,
    /// Optimiser iterations.
    pub iterations: usize,
}

impl FillModel {
    /// The linear predictor η for `x`.
    pub fn eta(&self, x: &FillInputs) -> f64 {
        self.features.iter().zip(&self.beta).map(|(f, b)| b * feature(f, x, self.prev_default)).sum()
    }

    /// P(count = k) for k = 0, 1, 2, 3, 4+.
    pub fn probabilities(&self, x: &FillInputs) -> [f64; CATEGORIES] {
        self.probabilities_shifted(x, Shift::NONE)
    }

    /// The empty-bar predictor ζ for `x` (0 without `zero_features`).
    pub fn zeta(&self, x: &FillInputs) -> f64 {
        self.zero_features.iter().zip(&self.zero_beta).map(|(f, b)| b * feature(f, x, self.prev_default)).sum()
    }

    /// P(count = k) with an extension's shift of the linear predictor and scale of the latent variable:
    /// P(count ≤ k) = σ((c_k − η − shift) / scale) (and the hurdle's P(0) = σ((c_0 − η − ζ − shift) / scale)).
    pub fn probabilities_shifted(&self, x: &FillInputs, shift: Shift) -> [f64; CATEGORIES] {
        let eta = self.eta(x) + shift.eta;
        let s = shift.scale.max(1e-6);
        let mut p = [0.0; CATEGORIES];
        if self.zero_features.is_empty() {
            let mut below = 0.0;
            for k in 0..4 {
                let c = sigmoid((self.cuts[k] - eta) / s);
                p[k] = (c - below).max(0.0);
                below = c;
            }
            p[4] = (1.0 - below).max(0.0);
            return p;
        }
        let z0 = (self.cuts[0] - eta - self.zeta(x)) / s;
        p[0] = sigmoid(z0);
        // (1 − P(0)) / (1 − F_0), each as σ(−z) for precision.
        let carry = sigmoid(-z0) / sigmoid(-(self.cuts[0] - eta) / s).max(1e-300);
        let mut below = sigmoid((self.cuts[0] - eta) / s);
        for k in 1..4 {
            let c = sigmoid((self.cuts[k] - eta) / s);
            p[k] = carry * (c - below).max(0.0);
            below = c;
        }
        p[4] = carry * sigmoid(-(self.cuts[3] - eta) / s);
        p
    }

    /// A count drawn with the uniform number `u` in [0, 1) (4 stands for 4+; see [`FillModel::draw_count`]).
    pub fn draw_category(&self, x: &FillInputs, u: f64) -> u32 {
        self.draw_category_shifted(x, Shift::NONE, u)
    }

    /// [`FillModel::draw_category`] under an extension's [`Shift`].
    pub fn draw_category_shifted(&self, x: &FillInputs, shift: Shift, u: f64) -> u32 {
        let p = self.probabilities_shifted(x, shift);
        let mut acc = 0.0;
        for (k, pk) in p.iter().enumerate() {
            acc += pk;
            if u < acc {
                return k as u32;
            }
        }
        4
    }

    /// A count drawn with uniforms `u` and `u_tail` in [0, 1): the category, and for 4+ a count of 4 or
    /// more with the calibration's tail (`tail_mean` billets above 4 on average, geometric).
    pub fn draw_count(&self, x: &FillInputs, u: f64, u_tail: f64, tail_mean: f64) -> u32 {
        self.draw_count_shifted(x, Shift::NONE, u, u_tail, tail_mean)
    }

    /// [`FillModel::draw_count`] under an extension's [`Shift`].
    pub fn draw_count_shifted(&self, x: &FillInputs, shift: Shift, u: f64, u_tail: f64, tail_mean: f64) -> u32 {
        let k = self.draw_category_shifted(x, shift, u);
        if k < 4 || tail_mean <= 0.0 {
            return k;
        }
        // Geometric on 0, 1, 2, … with mean tail_mean: P(j) = (1 − q) q^j, q = m / (1 + m).
        let q = tail_mean / (1.0 + tail_mean);
        4 + ((1.0 - u_tail).ln() / q.ln()).floor().max(0.0) as u32
    }

    /// The expected count (billets) under an extension's [`Shift`]: the categories 0–3 at their value and
    /// 4+ at 4 + `tail_mean` (the mean of the geometric tail [`FillModel::draw_count`] draws).
    pub fn expected_count_shifted(&self, x: &FillInputs, shift: Shift, tail_mean: f64) -> f64 {
        let p = self.probabilities_shifted(x, shift);
        p[1] + 2.0 * p[2] + 3.0 * p[3] + (4.0 + tail_mean.max(0.0)) * p[4]
    }

    /// Log-likelihood of `data` (inputs, observed count).
    pub fn log_likelihood(&self, data: &[(FillInputs, u32)]) -> f64 {
        data.iter().map(|(x, c)| self.probabilities(x)[(*c).min(4) as usize].max(1e-300).ln()).sum()
    }

    /// Fits the model with `features` to `data` by maximum likelihood (BFGS with an analytic gradient;
    /// cut points parametrised as c_0 and log-increments so that they stay ordered).
    pub fn fit(features: &[&str], data: &[(FillInputs, u32)]) -> Result<(Self, usize), String> {
        Self::fit_with_hurdle(features, &[], data)
    }

    /// [`FillModel::fit`] with the empty-bar hurdle's `zero_features` (empty: the plain model).
    pub fn fit_with_hurdle(
        features: &[&str],
        zero_features: &[&str],
        data: &[(FillInputs, u32)],
    ) -> Result<(Self, usize), String> {
        if let Some(f) = features.iter().chain(zero_features).find(|f| !KNOWN_FEATURES.contains(f)) {
            return Err(format!("unknown feature `{f}` (known: {})", KNOWN_FEATURES.join(", ")));
        }
        if data.len() < 20 {
            return Err(format!("{} bars are too few to fit a fill model", data.len()));
        }
        let prevs: Vec<f64> = data.iter().filter_map(|(x, _)| x.prev_count).map(|c| c.min(4) as f64 / 4.0).collect();
        let prev_default = if prevs.is_empty() { 0.0 } else { prevs.iter().sum::<f64>() / prevs.len() as f64 };
        let d = features.len();
        let xs: Vec<Vec<f64>> =
            data.iter().map(|(x, _)| features.iter().map(|f| feature(f, x, prev_default)).collect()).collect();
        let ys: Vec<usize> = data.iter().map(|(_, c)| (*c).min(4) as usize).collect();
        // Start: cuts at the empirical cumulative logits, β = 0.
        let mut counts = [0.0f64; CATEGORIES];
        for &y in &ys {
            counts[y] += 1.0;
        }
        let n = ys.len() as f64;
        let mut cum = 0.0;
        let mut start_cuts = [0.0; 4];
        for k in 0..4 {
            cum += counts[k];
            let p = ((cum + 0.5) / (n + 1.0)).clamp(1e-4, 1.0 - 1e-4);
            start_cuts[k] = (p / (1.0 - p)).ln();
        }
        for k in 1..4 {
            start_cuts[k] = start_cuts[k].max(start_cuts[k - 1] + 1e-3);
        }
        let mut theta = vec![0.0; d + 4];
        theta[d] = start_cuts[0];
        for k in 1..4 {
            theta[d + k] = (start_cuts[k] - start_cuts[k - 1]).ln();
        }
        if !zero_features.is_empty() {
            return fit_hurdle(features, zero_features, data, prev_default, xs, ys, theta);
        }
        let nll_grad = |th: &[f64]| -> (f64, Vec<f64>) {
            let beta = &th[..d];
            let cuts = cuts_of(th, d);
            let mut g = vec![0.0; d + 4];
            let mut nll = 0.0;
            for (x, &y) in xs.iter().zip(&ys) {
                let eta: f64 = x.iter().zip(beta).map(|(a, b)| a * b).sum();
                // F at the upper and lower cut of category y.
                let (fu, du) = if y < 4 {
                    let s = sigmoid(cuts[y] - eta);
                    (s, s * (1.0 - s))
                } else {
                    (1.0, 0.0)
                };
                let (fl, dl) = if y > 0 {
                    let s = sigmoid(cuts[y - 1] - eta);
                    (s, s * (1.0 - s))
                } else {
                    (0.0, 0.0)
                };
                let p = (fu - fl).max(1e-300);
                nll -= p.ln();
                // d(-ln p)/dη = (du − dl)/p; d/dc_y = −du/p; d/dc_{y−1} = dl/p.
                let de = (du - dl) / p;
                for j in 0..d {
                    g[j] += de * x[j];
                }
                let mut dc = [0.0; 4];
                if y < 4 {
                    dc[y] -= du / p;
                }
                if y > 0 {
                    dc[y - 1] += dl / p;
                }
                add_cut_gradient(&mut g, &dc, th, d);
            }
            (nll, g)
        };
        let iterations = bfgs(&mut theta, nll_grad, 500)?;
        let cuts = cuts_of(&theta, d);
        Ok((
            Self {
                features: features.iter().map(|s| s.to_string()).collect(),
                beta: theta[..d].to_vec(),
                cuts,
                prev_default,
                zero_features: Vec::new(),
                zero_beta: Vec::new(),
            },
            iterations,
        ))
    }
}

/// The ordered cut points from the fit's parameters θ[d..d + 4]: c_0 = θ_d, c_k = c_{k−1} + exp(θ_{d+k}).
fn cuts_of(th: &[f64], d: usize) -> [f64; 4] {
    let mut cuts = [th[d]; 4];
    for k in 1..4 {
        cuts[k] = cuts[k - 1] + th[d + k].exp();
    }
    cuts
}

/// Adds to `g` the gradient in θ of a function whose derivatives in the cut points are `dc`, through
/// [`cuts_of`]: ∂c_k/∂θ_d = 1, ∂c_k/∂θ_{d+i} = exp(θ_{d+i}) for 1 ≤ i ≤ k.
fn add_cut_gradient(g: &mut [f64], dc: &[f64; 4], th: &[f64], d: usize) {
    for k in 0..4 {
        g[d] += dc[k];
        for i in 1..=k {
            g[d + i] += dc[k] * th[d + i].exp();
        }
    }
}

/// The hurdle model's fit: θ = (β, c_0, log-increments of the cuts, γ), started from the plain model's
/// start `theta0` with γ = 0. Per bar, with z_k = c_k − η, F_k = σ(z_k), f_k = F_k (1 − F_k) and
/// z' = z_0 − ζ: ln P(0) = ln σ(z'), and for k ≥ 1 ln P(k) = ln σ(−z') + ln(F_k − F_{k−1}) − ln(1 − F_0).
fn fit_hurdle(
    features: &[&str],
    zero_features: &[&str],
    data: &[(FillInputs, u32)],
    prev_default: f64,
    xs: Vec<Vec<f64>>,
    ys: Vec<usize>,
    theta0: Vec<f64>,
) -> Result<(FillModel, usize), String> {
    let d = features.len();
    let dz = zero_features.len();
    let zs: Vec<Vec<f64>> =
        data.iter().map(|(x, _)| zero_features.iter().map(|f| feature(f, x, prev_default)).collect()).collect();
    let mut theta = theta0;
    theta.extend(std::iter::repeat_n(0.0, dz));
    let nll_grad = |th: &[f64]| -> (f64, Vec<f64>) {
        let beta = &th[..d];
        let gamma = &th[d + 4..];
        let cuts = cuts_of(th, d);
        let mut g = vec![0.0; d + 4 + dz];
        let mut nll = 0.0;
        for ((x, z), &y) in xs.iter().zip(&zs).zip(&ys) {
            let eta: f64 = x.iter().zip(beta).map(|(a, b)| a * b).sum();
            let zeta: f64 = z.iter().zip(gamma).map(|(a, b)| a * b).sum();
            let zp = cuts[0] - eta - zeta;
            // dℓ/dz', dℓ/dc_k, dℓ/dη (ℓ = ln P(y)); ζ enters only through z' = c_0 − η − ζ.
            let mut dc = [0.0; 4];
            let (ll, d_zp, d_eta) = if y == 0 {
                (sigmoid(zp).max(1e-300).ln(), sigmoid(-zp), 0.0)
            } else {
                let f = |k: usize| if k < 4 { sigmoid(cuts[k] - eta) } else { 1.0 };
                let dens = |k: usize| if k < 4 { f(k) * (1.0 - f(k)) } else { 0.0 };
                let p = (f(y) - f(y - 1)).max(1e-300);
                let one_minus_f0 = sigmoid(-(cuts[0] - eta)).max(1e-300);
                let ll = sigmoid(-zp).max(1e-300).ln() + p.ln() - one_minus_f0.ln();
                if y < 4 {
                    dc[y] += dens(y) / p;
                }
                dc[y - 1] -= dens(y - 1) / p;
                // −ln(1 − F_0): derivative f_0 / (1 − F_0) in c_0, the opposite in η.
                dc[0] += dens(0) / one_minus_f0;
                let d_eta = -(dens(y) - dens(y - 1)) / p - dens(0) / one_minus_f0;
                (ll, -sigmoid(zp), d_eta)
            };
            nll -= ll;
            dc[0] += d_zp;
            let de = d_eta - d_zp;
            for j in 0..d {
                g[j] -= de * x[j];
            }
            for j in 0..dz {
                g[d + 4 + j] += d_zp * z[j];
            }
            add_cut_gradient(&mut g, &dc.map(|x| -x), th, d);
        }
        (nll, g)
    };
    let iterations = bfgs(&mut theta, nll_grad, 800)?;
    let cuts = cuts_of(&theta, d);
    Ok((
        FillModel {
            features: features.iter().map(|s| s.to_string()).collect(),
            beta: theta[..d].to_vec(),
            cuts,
            prev_default,
            zero_features: zero_features.iter().map(|s| s.to_string()).collect(),
            zero_beta: theta[d + 4..].to_vec(),
        },
        iterations,
    ))
}

/// Minimises `f` from `x` with BFGS and a backtracking (Armijo) line search; returns the iterations.
fn bfgs(x: &mut [f64], f: impl Fn(&[f64]) -> (f64, Vec<f64>), max_iter: usize) -> Result<usize, String> {
    let n = x.len();
    let mut h = vec![vec![0.0; n]; n];
    for i in 0..n {
        h[i][i] = 1e-3;
    }
    let (mut fx, mut g) = f(x);
    for it in 0..max_iter {
        let gnorm = g.iter().map(|v| v * v).sum::<f64>().sqrt();
        if gnorm < 1e-6 * (1.0 + fx.abs()) * 1e-3 || !fx.is_finite() {
            return if fx.is_finite() { Ok(it) } else { Err("the fit diverged".into()) };
        }
        let p: Vec<f64> = (0..n).map(|i| -(0..n).map(|j| h[i][j] * g[j]).sum::<f64>()).collect();
        let slope: f64 = p.iter().zip(&g).map(|(a, b)| a * b).sum();
        let (p, slope) = if slope < 0.0 {
            (p, slope)
        } else {
            // Not a descent direction: reset to steepest descent.
            for i in 0..n {
                for j in 0..n {
                    h[i][j] = if i == j { 1e-3 } else { 0.0 };
                }
            }
            let p: Vec<f64> = g.iter().map(|v| -1e-3 * v).collect();
            let s = p.iter().zip(&g).map(|(a, b)| a * b).sum();
            (p, s)
        };
        let mut step = 1.0;
        let (mut xn, mut fn_, mut gn);
        loop {
            xn = x.iter().zip(&p).map(|(a, b)| a + step * b).collect::<Vec<f64>>();
            (fn_, gn) = f(&xn);
            if fn_.is_finite() && fn_ <= fx + 1e-4 * step * slope {
                break;
            }
            step *= 0.5;
            if step < 1e-12 {
                return Ok(it);
            }
        }
        let s: Vec<f64> = xn.iter().zip(x.iter()).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = gn.iter().zip(&g).map(|(a, b)| a - b).collect();
        let sy: f64 = s.iter().zip(&y).map(|(a, b)| a * b).sum();
        if sy > 1e-12 {
            let hy: Vec<f64> = (0..n).map(|i| (0..n).map(|j| h[i][j] * y[j]).sum()).collect();
            let yhy: f64 = y.iter().zip(&hy).map(|(a, b)| a * b).sum();
            for i in 0..n {
                for j in 0..n {
                    h[i][j] += (sy + yhy) * s[i] * s[j] / (sy * sy) - (hy[i] * s[j] + s[i] * hy[j]) / sy;
                }
            }
        }
        let done = (fx - fn_).abs() < 1e-10 * (1.0 + fx.abs());
        x.copy_from_slice(&xn);
        fx = fn_;
        g = gn;
        if done {
            return Ok(it + 1);
        }
    }
    Ok(max_iter)
}

/// The force of the billets on the rake bars along the chain (N, all bars together). Its mean is a function
/// of the billets in the box n and the chain angle θ, with f = n / 200 and a = (θ − 112°) / 15°:
/// F = c₀ + c₁ f + c₂ f² + c₃ a + c₄ a² + c₅ a f (the steep chain's bars push through the bed, the flat
/// one's carry it: 7 N on average over the angles against 1 N at 117° with ~80 billets), one surface for
/// a draining box and one for a fed box, each fitted by least squares to the DEM's 0.1-s averages while
/// the chain runs. Files calibrated since carry a model of the load in what the bars carry instead
/// ([`crate::carried_load`]), which takes precedence: the surfaces miss the fed runs' load by up to 3×
/// (0.34 N at 117° with 60 billets where the runs have 1.14 N) and are negative above 140 billets at 117°.
/// About it the load fluctuates (billets caught, dragged and released by
/// the bars): [`LoadFluctuation`], fitted to the same averages. The drive sees both as load.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BarForceModel {
    /// Coefficients (N) of the terms 1, f, f², a, a², a f (f = billets / 200, a = (θ − 112°) / 15°); three
    /// of them: the quadratic in f alone (files calibrated before the angle terms, or at one angle).
    pub coefficients: Vec<f64>,
    /// The same for a fed box ([`FillInputs::fed`]), fitted to the fed runs' samples (absent: the
    /// draining box's also when fed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fed_coefficients: Option<Vec<f64>>,
    /// The fluctuation about the mean, pooled over the design (absent in files calibrated before it: none).
    #[serde(default, skip_serializing_if = "LoadFluctuation::is_none")]
    pub fluctuation: LoadFluctuation,
    /// The fluctuation fitted at each design angle, by increasing angle (absent: the pooled one at every
    /// angle). The steep chain's load has slow swings of tens of newtons as the bed jams against the bars
    /// and lets go, the flatter chain's a fraction of a newton, so one pooled fit suits no angle.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fluctuation_by_angle: Vec<AngleFluctuation>,
    /// The load's periodic part with every bar passing, relative to the mean, at each design angle and
    /// speed ([`crate::bar_phase`]; absent in files calibrated before it: none). Each bar loads the chain
    /// as it enters the bed, which puts lines at the bar-passing frequency and its harmonics in the
    /// drive's pressure.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub phase_by_design: Vec<crate::bar_phase::PhasePoint>,
    /// The mean load in the carried count, the level, the speed and the feed at each design angle
    /// ([`crate::carried_load`]; absent in files calibrated before it: the surfaces above).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub carried: Vec<crate::carried_load::CarriedLoad>,
    /// Counted bars the carried count is the mean over (the chain's bars; 0 without `carried`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub carried_bars: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// The load fluctuation at one design angle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AngleFluctuation {
    /// Chain angle (degrees).
    pub angle_deg: f64,
    /// Its fluctuation.
    pub fluctuation: LoadFluctuation,
}

/// The bars' load fluctuation about its mean: a slow part, a stationary Ornstein–Uhlenbeck process x with
/// dx = −x/τ dt + σ √(2/τ) dW (standard deviation σ, autocorrelation e^(−|t|/τ)), plus a fast part white
/// over the model's step (the contacts' chatter, correlated over about a millisecond in the DEM) of
/// intensity q: its mean over a window T has variance q/T.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadFluctuation {
    /// The slow part's standard deviation σ (N).
    pub sd_n: f64,
    /// The slow part's correlation time τ (s).
    pub tau_s: f64,
    /// The fast part's intensity q (N²·s).
    pub white_n2_s: f64,
}

/// Lags of window means the slow part is fitted over (at 0.1-s windows: 0.1–3 s).
const FLUCTUATION_LAGS: usize = 30;

/// For a stationary OU process of unit variance and correlation time τ, with x = T/τ: the variance of its
/// mean over a window T, and the covariance of two window means k ≥ 1 windows apart divided by e^(−(k−1)x).
fn ou_window_moments(x: f64) -> (f64, f64) {
    let e = (-x).exp();
    (2.0 * (x - 1.0 + e) / (x * x), (1.0 - e).powi(2) / (x * x))
}

impl LoadFluctuation {
    /// No fluctuation.
    pub fn is_none(&self) -> bool {
        self.sd_n <= 0.0 && self.white_n2_s <= 0.0
    }

    /// The fluctuation (N) over the next step of `dt_s` (s), advancing the slow part's state `x` (N) with the
    /// standard normal draws `z_slow` (exact discretisation: x e^(−dt/τ) + σ √(1 − e^(−2dt/τ)) z) and adding
    /// the fast part's step mean √(q/dt) `z_fast`.
    pub fn step(&self, x: &mut f64, dt_s: f64, z_slow: f64, z_fast: f64) -> f64 {
        *x = if self.sd_n > 0.0 && self.tau_s > 0.0 {
            let a = (-dt_s / self.tau_s).exp();
            *x * a + self.sd_n * (1.0 - a * a).max(0.0).sqrt() * z_slow
        } else {
            0.0
        };
        let fast = if self.white_n2_s > 0.0 && dt_s > 0.0 { (self.white_n2_s / dt_s).sqrt() * z_fast } else { 0.0 };
        *x + fast
    }

    /// Fits the slow and the fast part to runs of window means (each run one series of consecutive means
    /// over `window_s` (s), the mean model already subtracted) by their autocovariances. The residuals are
    /// first centred on their median and winsorised at 5 robust standard deviations (1.4826 × MAD): a
    /// jammed bar's spikes of hundreds of newtons are the twin's jam model, not the running fluctuation.
    /// Each run is then centred on its own mean (its level against the pooled mean model is not a
    /// fluctuation within the run). The fast part adds to the windows' variance only, the slow part to
    /// every lag: with c_k the pooled autocovariance at lag k, ln c_k = ln(σ² m(x)) − (k − 1) x over
    /// k = 1 … up to 30 lags while c_k stays above a tenth of c_1 (least squares; x = T/τ), and
    /// q = T (c_0 − σ² v(x)) (see `ou_window_moments`). Where c_1 ≤ 0 or the fit's decay is not positive
    /// the slow part is absent or capped at τ = 100 T; fewer than 10 means give no fluctuation.
    pub fn fit(runs: &[Vec<f64>], window_s: f64) -> Self {
        let all: Vec<f64> = runs.iter().flatten().copied().collect();
        if all.len() < 10 || window_s <= 0.0 {
            return Self::default();
        }
        let med = crate::stats::median(&all);
        let dev: Vec<f64> = all.iter().map(|r| (r - med).abs()).collect();
        let scale = 1.4826 * crate::stats::median(&dev);
        let mut cov = [0.0f64; FLUCTUATION_LAGS + 1];
        let mut pairs = [0usize; FLUCTUATION_LAGS + 1];
        for run in runs.iter().filter(|r| r.len() >= 2) {
            let w: Vec<f64> = run.iter().map(|&r| (r - med).clamp(-5.0 * scale, 5.0 * scale)).collect();
            let m = w.iter().sum::<f64>() / w.len() as f64;
            for k in 0..=FLUCTUATION_LAGS.min(w.len() - 1) {
                for i in k..w.len() {
                    cov[k] += (w[i] - m) * (w[i - k] - m);
                }
                pairs[k] += w.len() - k;
            }
        }
        for (c, &n) in cov.iter_mut().zip(&pairs) {
            *c = if n > 0 { *c / n as f64 } else { 0.0 };
        }
        if pairs[0] < 10 {
            return Self::default();
        }
        // The slow part: a line through ln c_k over the lags where it is well above the noise.
        let pts: Vec<(f64, f64)> = (1..=FLUCTUATION_LAGS)
            .take_while(|&k| pairs[k] >= 10 && cov[k] > 0.1 * cov[1] && cov[1] > 0.0)
            .map(|k| ((k - 1) as f64, cov[k].ln()))
            .collect();
        let (sd_n, tau_s, slow_var) = match crate::stats::fit_line(&pts) {
            Some((a, b)) => {
                let x = (-b).max(0.01);
                let (v, m) = ou_window_moments(x);
                let s2 = a.exp() / m;
                (s2.sqrt(), window_s / x, s2 * v)
            }
            None if pts.len() == 1 => {
                // One usable lag: the slow part's decay is not identified; take τ = T.
                let (v, m) = ou_window_moments(1.0);
                let s2 = cov[1] / m;
                (s2.sqrt(), window_s, s2 * v)
            }
            None => (0.0, 0.0, 0.0),
        };
        Self { sd_n, tau_s, white_n2_s: (window_s * (cov[0] - slow_var)).max(0.0) }
    }
}

impl BarForceModel {
    /// The fluctuation at `angle_deg`: interpolated linearly in angle between the design angles' fits
    /// (variances and the slow part's time constant; the nearest end outside them), else the pooled one.
    pub fn fluctuation_at(&self, angle_deg: f64) -> LoadFluctuation {
        let v = &self.fluctuation_by_angle;
        let (Some(first), Some(last)) = (v.first(), v.last()) else { return self.fluctuation };
        if angle_deg <= first.angle_deg {
            return first.fluctuation;
        }
        if angle_deg >= last.angle_deg {
            return last.fluctuation;
        }
        let k = v.iter().position(|a| a.angle_deg > angle_deg).unwrap_or(v.len() - 1);
        let (a, b) = (&v[k - 1], &v[k]);
        let w = (angle_deg - a.angle_deg) / (b.angle_deg - a.angle_deg);
        let lerp = |x: f64, y: f64| x + w * (y - x);
        let (fa, fb) = (a.fluctuation, b.fluctuation);
        LoadFluctuation {
            sd_n: lerp(fa.sd_n * fa.sd_n, fb.sd_n * fb.sd_n).sqrt(),
            tau_s: lerp(fa.tau_s, fb.tau_s),
            white_n2_s: lerp(fa.white_n2_s, fb.white_n2_s),
        }
    }

    /// The load's periodic part at `angle_deg` and drive-wheel speed `rpm`
    /// ([`crate::bar_phase::phase_load_at`]); `None` in a file without one.
    pub fn phase_at(&self, angle_deg: f64, rpm: f64) -> Option<crate::bar_phase::BarPhaseLoad> {
        crate::bar_phase::phase_load_at(&self.phase_by_design, angle_deg, rpm)
    }

    /// Mean bar force (N) with `box_remaining` billets in a draining box at the chain angle `angle_deg`;
    /// never negative.
    pub fn force_n(&self, box_remaining: f64, angle_deg: f64) -> f64 {
        load_surface(&self.coefficients, box_remaining, angle_deg)
    }

    /// The mean bar force (N, never negative) at `x`: the carried-load model where the file has one,
    /// else the surface of the box level ([`BarForceModel::force_fed_n`]).
    pub fn mean_n(&self, x: &crate::carried_load::LoadInputs) -> f64 {
        crate::carried_load::load_at(&self.carried, x)
            .unwrap_or_else(|| self.force_fed_n(x.box_remaining, x.angle_deg, x.fed))
    }

    /// Mean bar force (N) with `box_remaining` billets in the box, fed or draining, at `angle_deg`; never
    /// negative.
    pub fn force_fed_n(&self, box_remaining: f64, angle_deg: f64, fed: bool) -> f64 {
        match (fed, &self.fed_coefficients) {
            (true, Some(c)) => load_surface(c, box_remaining, angle_deg),
            _ => self.force_n(box_remaining, angle_deg),
        }
    }

    /// Least-squares fit to (billets in the box, chain angle (degrees), mean force (N)) samples of a
    /// draining box, and of a fed one (`fed` empty: none). With one angle in a set of samples its surface
    /// has no angle terms.
    pub fn fit_with_fed(draining: &[(f64, f64, f64)], fed: &[(f64, f64, f64)]) -> Self {
        let mut m = Self::fit(draining);
        if fed.len() >= 6 {
            m.fed_coefficients = Some(Self::fit(fed).coefficients);
        }
        m
    }

    /// Least-squares fit of the surface a + b f + c f² + d a + e a² + g a f (f = billets / 200,
    /// a = (θ − 112°) / 15°) to (billets, angle (degrees), mean force (N)) samples; the quadratic in f
    /// alone when the samples have fewer than 3 angles.
    pub fn fit(samples: &[(f64, f64, f64)]) -> Self {
        let mut angles: Vec<f64> = samples.iter().map(|s| s.1).collect();
        angles.sort_by(f64::total_cmp);
        angles.dedup();
        let terms = if angles.len() >= 3 { 6 } else { 3 };
        let mut ata = nalgebra::DMatrix::<f64>::zeros(terms, terms);
        let mut atb = nalgebra::DVector::<f64>::zeros(terms);
        for &(n, angle, y) in samples {
            let row = nalgebra::DVector::from_vec(surface_terms(n, angle)[..terms].to_vec());
            ata += &row * row.transpose();
            atb += &row * y;
        }
        let coefficients = ata.try_inverse().map(|m| (m * atb).as_slice().to_vec()).unwrap_or_else(|| {
            let mean = samples.iter().map(|s| s.2).sum::<f64>() / samples.len().max(1) as f64;
            vec![mean, 0.0, 0.0]
        });
        Self {
            coefficients,
            fed_coefficients: None,
            fluctuation: LoadFluctuation::default(),
            fluctuation_by_angle: Vec::new(),
            phase_by_design: Vec::new(),
            carried: Vec::new(),
            carried_bars: 0,
        }
    }
}

/// The terms 1, f, f², a, a², a f of the load surface (f = billets / 200, a = (θ − 112°) / 15°).
fn surface_terms(box_remaining: f64, angle_deg: f64) -> [f64; 6] {
    let f = box_remaining / FILL_S;
    let a = (angle_deg - ANGLE_C) / ANGLE_S;
    [1.0, f, f * f, a, a * a, a * f]
}

/// The load surface with `c` (3 coefficients: the quadratic in f; 6: with the angle terms), never negative.
fn load_surface(c: &[f64], box_remaining: f64, angle_deg: f64) -> f64 {
    let t = surface_terms(box_remaining, angle_deg);
    c.iter().zip(t).map(|(c, t)| c * t).sum::<f64>().max(0.0)
}

/// One condition of the calibration design.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DesignPoint {
    /// Chain angle (degrees).
    pub angle_deg: f64,
    /// Chain speed (rpm).
    pub rpm: f64,
    /// Seeds run.
    pub seeds: Vec<u64>,
    /// Bars counted over those runs.
    pub bars: usize,
    /// The feed's level (billets) when the runs were fed (absent: the box drained).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feed_level: Option<u32>,
}

/// A calibrated surrogate: the file `canetwin calibrate` writes and the twin's surrogate fidelity reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurrogateFile {
    /// Always [`FORMAT`].
    pub format: String,
    /// SHA-256 of the seed-filling configuration text the DEM runs used.
    pub config_sha256: String,
    /// Version of canetwin that calibrated it.
    pub version: String,
    /// Billets loaded in the calibration runs.
    pub billets: u32,
    /// Mean billets above 4 in bars of the 4+ category.
    pub tail_mean: f64,
    /// The count model.
    pub model: FillModel,
    /// The bars' load.
    pub bar_force: BarForceModel,
    /// The design that was run.
    pub design: Vec<DesignPoint>,
    /// The fit.
    pub fit: FitReport,
    /// Calibrated effects of the fill-related model extensions (absent: not calibrated).
    #[serde(default, skip_serializing_if = "ExtensionEffects::is_empty")]
    pub extensions: ExtensionEffects,
    /// The billets' angle of repose and how the billet-changing extensions move it (absent: not
    /// calibrated; `canetwin calibrate --repose`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub repose: Option<ReposeModel>,
}

/// The billets' angle of repose in the paper's hollow-cylinder test (`canetwin repose`, the slice method)
/// and how the catalogue's mechanisms that change the billets move it:
///
/// θ = θ₀ + c_bb ln f_bb + c_bs ln f_bs + c_r ln f_r + c_L ΔL / 1 cm,
///
/// f the friction factors of `material_parameters` (billet–billet and billet–steel static, rolling) and ΔL
/// `billet_shape`'s length change; fitted by least squares to DEM runs of the test with the extensions on.
/// What the runs did not vary has no calibrated effect ([`ReposeModel::angle_deg_with`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReposeModel {
    /// θ₀: the baseline billets' angle (degrees).
    pub angle_deg: f64,
    /// One test's spread about the model (degrees): the fit's residual standard deviation.
    pub sd_deg: f64,
    /// Standard error of θ₀ (degrees).
    pub angle_se_deg: f64,
    /// c_bb: degrees per unit of ln(billet–billet static friction factor); absent: not calibrated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub billet_billet_friction: Option<f64>,
    /// c_bs: degrees per unit of ln(billet–steel static friction factor); absent: not calibrated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub billet_steel_friction: Option<f64>,
    /// c_r: degrees per unit of ln(rolling friction factor); absent: not calibrated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rolling_friction: Option<f64>,
    /// c_L: degrees per centimetre of billet length above the baseline's; absent: not calibrated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length_per_cm: Option<f64>,
    /// Runs of the test it was fitted to.
    pub runs: usize,
}

/// The repose model's terms for billets changed by `ext` (baseline length `base_length_m`, m):
/// [ln f_bb, ln f_bs, ln f_r, ΔL / 1 cm], in [`ReposeModel`]'s order; or what `ext` changes that the model
/// has no term for (a restitution, a density, a diameter, a bend). Mechanisms that do not change the
/// billets give no terms.
pub fn repose_terms(ext: &crate::extensions::Extensions, base_length_m: f64) -> Result<[f64; 4], &'static str> {
    let mut x = [0.0; 4];
    if let Some(m) = &ext.material_parameters {
        if m.restitution_factor != 1.0 {
            return Err("a restitution change");
        }
        if m.billet_density_kg_m3 > 0.0 {
            return Err("a density change");
        }
        x[0] = m.billet_billet_friction_factor.ln();
        x[1] = m.billet_steel_friction_factor.ln();
        x[2] = m.rolling_friction_factor.ln();
    }
    if let Some(b) = &ext.billet_shape {
        if b.diameter_mean_m > 0.0 {
            return Err("a diameter change");
        }
        if b.bent_fraction > 0.0 && b.bend_deg > 0.0 {
            return Err("bent billets");
        }
        if b.length_m > 0.0 {
            x[3] = (b.length_m - base_length_m) / 0.01;
        }
    }
    Ok(x)
}

impl ReposeModel {
    /// The coefficients in [`repose_terms`]' order (`None`: not calibrated).
    pub fn coefficients(&self) -> [Option<f64>; 4] {
        [self.billet_billet_friction, self.billet_steel_friction, self.rolling_friction, self.length_per_cm]
    }

    /// The angle (degrees) of billets changed by `ext` (baseline length `base_length_m`, m), or `None` where
    /// `ext` changes them in a way the model has no calibrated effect of: a term ≠ 0 whose coefficient is
    /// absent, or a change [`repose_terms`] has no term for. The other mechanisms act on the device or its
    /// drive and leave the angle at θ₀.
    pub fn angle_deg_with(&self, ext: &crate::extensions::Extensions, base_length_m: f64) -> Option<f64> {
        let x = repose_terms(ext, base_length_m).ok()?;
        let mut a = self.angle_deg;
        for (c, x) in self.coefficients().into_iter().zip(x) {
            if x != 0.0 {
                a += c? * x;
            }
        }
        Some(a)
    }

    /// The angle (degrees) a diagnosis scores `ext`'s billets at: [`ReposeModel::angle_deg_with`], or θ₀
    /// where the model has no angle for them (the repose neither supports nor contradicts such a change).
    pub fn scored_angle_deg(&self, ext: &crate::extensions::Extensions, base_length_m: f64) -> f64 {
        self.angle_deg_with(ext, base_length_m).unwrap_or(self.angle_deg)
    }
}

impl SurrogateFile {
    /// Parses a surrogate file (TOML); `path` names it in errors.
    pub fn parse(path: &str, text: &str) -> Result<Self, String> {
        let f: Self = toml::from_str(text).map_err(|e| format!("{path}: {}", e.to_string().trim()))?;
        if f.format != FORMAT {
            return Err(format!("{path}: format `{}` is not `{FORMAT}`", f.format));
        }
        if f.model.features.len() != f.model.beta.len() {
            return Err(format!("{path}: {} features but {} coefficients", f.model.features.len(), f.model.beta.len()));
        }
        if let Some(x) = f.model.features.iter().find(|x| !KNOWN_FEATURES.contains(&x.as_str())) {
            return Err(format!("{path}: unknown feature `{x}`"));
        }
        if !f.model.cuts.windows(2).all(|w| w[0] < w[1]) {
            return Err(format!("{path}: the cut points must increase"));
        }
        Ok(f)
    }

    /// The file as TOML text.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a surrogate file serialises")
    }
}

/// What an extension does to one bar's count distribution: η → η + `eta`, and the latent variable's
/// scale (1 = the baseline's spread; > 1 a broader distribution).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shift {
    /// Added to the linear predictor η (positive: more billets).
    pub eta: f64,
    /// Scale of the latent logistic variable (> 0).
    pub scale: f64,
}

impl Shift {
    /// No change.
    pub const NONE: Shift = Shift { eta: 0.0, scale: 1.0 };

    /// Both shifts together (η shifts add, scales multiply).
    pub fn then(self, other: Shift) -> Shift {
        Shift { eta: self.eta + other.eta, scale: self.scale * other.scale }
    }
}

/// The calibrated effect of a vibration (chain or box) with peak acceleration Γ (in g), through
/// z = ln(1 + Γ): η shift z·(`shift` + `shift_angle`·a) with a = (θ − 112°)/15°, and scale exp(`log_scale`·z).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VibrationEffect {
    /// η shift per unit of z.
    pub shift: f64,
    /// Its change per unit of the angle feature a.
    pub shift_angle: f64,
    /// Log-scale per unit of z.
    pub log_scale: f64,
    /// Bars of the DEM runs it was fitted to.
    pub bars: usize,
    /// The load ripple it puts on the bars (a box's: absent, none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ripple: Option<RippleEffect>,
}

/// The bars' load ripple of a shaken box: the bed passes the box's motion on to the bars that rake
/// through it, a force F·sin(2π f t) with F = `force_n_per_mm` · (A / 1 mm) · (f / 20 Hz)^`frequency_exponent`
/// for a vibration of amplitude A at frequency f, while the chain runs through a filled box. The DEM's
/// bar force is too noisy to show it, but the drive's speed and pressure do (the plant filters the
/// contacts' noise): it is calibrated from the pressure's line at f in runs of the DEM twin, through the
/// drive's own response to a force ripple.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RippleEffect {
    /// Force amplitude per millimetre of box amplitude at 20 Hz (N/mm).
    pub force_n_per_mm: f64,
    /// How it grows with the frequency (exponent of f / 20 Hz).
    pub frequency_exponent: f64,
    /// DEM runs it was fitted to.
    pub runs: usize,
}

impl RippleEffect {
    /// The ripple's force amplitude for a box vibration of `amplitude_m` (m) at `frequency_hz` (Hz) (N).
    pub fn force_n(&self, amplitude_m: f64, frequency_hz: f64) -> f64 {
        if !(amplitude_m > 0.0 && frequency_hz > 0.0) {
            return 0.0;
        }
        self.force_n_per_mm * amplitude_m / 1e-3 * (frequency_hz / 20.0).powf(self.frequency_exponent)
    }
}

impl VibrationEffect {
    /// The shift at peak acceleration `accel_g` (g) and chain angle `angle_deg` (degrees).
    pub fn shift(&self, accel_g: f64, angle_deg: f64) -> Shift {
        let z = (1.0 + accel_g.max(0.0)).ln();
        let a = (angle_deg - ANGLE_C) / ANGLE_S;
        Shift { eta: z * (self.shift + self.shift_angle * a), scale: (self.log_scale * z).exp() }
    }
}

/// The calibrated effect of a rake bar's height loss h on that bar: η shift `shift_per_cm`·(h / 1 cm).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DefectEffect {
    /// η shift per centimetre of height loss.
    pub shift_per_cm: f64,
    /// Bars of the defective bar in the DEM runs it was fitted to.
    pub bars: usize,
}

/// The calibrated effect of the billet shape: η shift `length_shift`·ΔL/1 cm + `bent_shift`·f_b·(bend/15°),
/// scale exp(`length_log_scale`·ΔL/1 cm), ΔL the length change, f_b the bent share.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShapeEffect {
    /// η shift per centimetre of billet length above the baseline's.
    pub length_shift: f64,
    /// Log-scale per centimetre of length.
    pub length_log_scale: f64,
    /// η shift per unit of bent share × bend / 15°.
    pub bent_shift: f64,
    /// Bars of the DEM runs it was fitted to.
    pub bars: usize,
}

/// The calibrated effect of the material parameters: η shift Σ c_k ln(factor_k) over the friction and
/// restitution factors, plus c_ρ ln(ρ/ρ₀) for the density.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialEffect {
    /// c for the billet–billet static friction factor.
    pub billet_billet_friction: f64,
    /// c for the billet–steel static friction factor.
    pub billet_steel_friction: f64,
    /// c for the rolling friction factor.
    pub rolling_friction: f64,
    /// c for the restitution factor.
    pub restitution: f64,
    /// c for the density ratio.
    pub density: f64,
    /// Bars of the DEM runs it was fitted to.
    pub bars: usize,
}

/// Calibrated effects of the fill-related extensions on the count model (`[extensions.*]` of a surrogate
/// file). An extension without a calibrated effect cannot run in the surrogate fidelity.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExtensionEffects {
    /// `chain_vibration` (rig vibration and chordal action, by their peak along-chain acceleration).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chain_vibration: Option<VibrationEffect>,
    /// `box_vibration`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub box_vibration: Option<VibrationEffect>,
    /// `defective_rake_bar`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub defective_rake_bar: Option<DefectEffect>,
    /// `billet_shape`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub billet_shape: Option<ShapeEffect>,
    /// `material_parameters`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub material_parameters: Option<MaterialEffect>,
}

/// A fill-related extension that is on but has no calibrated effect in the surrogate file.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("the surrogate has no calibrated effect for `{0}` (run `canetwin calibrate --extensions`)")]
pub struct Uncalibrated(pub &'static str);

impl ExtensionEffects {
    /// Whether nothing is calibrated.
    pub fn is_empty(&self) -> bool {
        self.chain_vibration.is_none()
            && self.box_vibration.is_none()
            && self.defective_rake_bar.is_none()
            && self.billet_shape.is_none()
            && self.material_parameters.is_none()
    }

    /// Checks that every fill-related mechanism on in `ext` has an effect.
    pub fn check(&self, ext: &Extensions) -> Result<(), Uncalibrated> {
        let need = [
            (ext.chain_vibration.is_some(), self.chain_vibration.is_some(), "chain_vibration"),
            (ext.box_vibration.is_some(), self.box_vibration.is_some(), "box_vibration"),
            (ext.defective_rake_bar.is_some(), self.defective_rake_bar.is_some(), "defective_rake_bar"),
            (ext.billet_shape.is_some(), self.billet_shape.is_some(), "billet_shape"),
            (ext.material_parameters.is_some(), self.material_parameters.is_some(), "material_parameters"),
        ];
        match need.iter().find(|(on, have, _)| *on && !*have) {
            Some((_, _, name)) => Err(Uncalibrated(name)),
            None => Ok(()),
        }
    }

    /// The shift of bar `bar_index`'s count under `ext` at chain angle `angle_deg` (degrees) and drive-wheel
    /// speed `rpm`, for a device whose baseline billets are `base` (length, mean diameter, density) and
    /// whose sprocket has pitch radius `pitch_radius_m` (m) and `teeth` teeth. Mechanisms without an
    /// effect are ignored here (see [`ExtensionEffects::check`]).
    pub fn shift(&self, ext: &Extensions, bar_index: u32, angle_deg: f64, rpm: f64, base: &Baseline) -> Shift {
        let mut s = Shift::NONE;
        if let (Some(c), Some(e)) = (&ext.chain_vibration, &self.chain_vibration) {
            let g = c.vibration_g() + c.chordal_g(rpm, base.pitch_radius_m, base.teeth);
            s = s.then(e.shift(g, angle_deg));
        }
        if let (Some(b), Some(e)) = (&ext.box_vibration, &self.box_vibration) {
            s = s.then(e.shift(b.vibration_g(), angle_deg));
        }
        if let (Some(d), Some(e)) = (&ext.defective_rake_bar, &self.defective_rake_bar)
            && d.bar_index == bar_index
        {
            s = s.then(Shift { eta: e.shift_per_cm * d.height_loss_m / 0.01, scale: 1.0 });
        }
        if let (Some(b), Some(e)) = (&ext.billet_shape, &self.billet_shape) {
            let dl = if b.length_m > 0.0 { (b.length_m - base.length_m) / 0.01 } else { 0.0 };
            let bent = b.bent_fraction * b.bend_deg / 15.0;
            s = s
                .then(Shift { eta: e.length_shift * dl + e.bent_shift * bent, scale: (e.length_log_scale * dl).exp() });
        }
        if let (Some(m), Some(e)) = (&ext.material_parameters, &self.material_parameters) {
            let rho =
                if m.billet_density_kg_m3 > 0.0 { (m.billet_density_kg_m3 / base.density_kg_m3).ln() } else { 0.0 };
            let eta = e.billet_billet_friction * m.billet_billet_friction_factor.ln()
                + e.billet_steel_friction * m.billet_steel_friction_factor.ln()
                + e.rolling_friction * m.rolling_friction_factor.ln()
                + e.restitution * m.restitution_factor.ln()
                + e.density * rho;
            s = s.then(Shift { eta, scale: 1.0 });
        }
        s
    }
}

/// The baseline device's values the extensions are relative to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Baseline {
    /// Billet length parameter (m).
    pub length_m: f64,
    /// Billet density (kg/m³).
    pub density_kg_m3: f64,
    /// Sprocket pitch radius (m).
    pub pitch_radius_m: f64,
    /// Sprocket teeth.
    pub teeth: u32,
}

impl Baseline {
    /// The values of a seed-filling configuration.
    pub fn of(config: &crate::config::SeedFillingConfig) -> Self {
        Self {
            length_m: config.billets.length_m,
            density_kg_m3: config.materials.billet.density_kg_m3,
            pitch_radius_m: config.chain.pitch_radius_m(),
            teeth: config.chain.sprocket_teeth,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn normal(rng: &mut rand_chacha::ChaCha8Rng) -> f64 {
        rng.sample(rand_distr::StandardNormal)
    }

    /// A slow OU process plus a white part, sampled at 1 ms and averaged over 0.1-s windows: the fit
    /// recovers σ, τ and q. 40 runs of 100 s (2000 τ at τ = 2 s): the slow variance is known to about ±5 %
    /// (each run's own centring takes about 2τ/L = 4 % of it), its decay to about ±10 %, and the white part
    /// (a third of the windows' variance) to about ±10 %: tolerances 12 % on σ, 25 % on τ and 25 % on q.
    #[test]
    fn load_fluctuation_fit_recovers_slow_and_fast_parts() {
        let truth = LoadFluctuation { sd_n: 0.7, tau_s: 2.0, white_n2_s: 0.02 };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let runs: Vec<Vec<f64>> = (0..40)
            .map(|_| {
                let mut x = truth.sd_n * normal(&mut rng);
                (0..1000)
                    .map(|_| {
                        let mut sum = 0.0;
                        for _ in 0..100 {
                            let (a, b) = (normal(&mut rng), normal(&mut rng));
                            sum += truth.step(&mut x, 0.001, a, b);
                        }
                        2.0 + sum / 100.0
                    })
                    .collect()
            })
            .collect();
        let fit = LoadFluctuation::fit(&runs, 0.1);
        assert!((fit.sd_n / truth.sd_n - 1.0).abs() < 0.12, "{fit:?}");
        assert!((fit.tau_s / truth.tau_s - 1.0).abs() < 0.25, "{fit:?}");
        assert!((fit.white_n2_s / truth.white_n2_s - 1.0).abs() < 0.25, "{fit:?}");
        // White over the windows: no slow part to speak of, the intensity from the windows' variance.
        let white: Vec<Vec<f64>> = (0..20).map(|_| (0..200).map(|_| normal(&mut rng)).collect()).collect();
        let w = LoadFluctuation::fit(&white, 0.1);
        assert!(w.sd_n < 0.2 && (w.white_n2_s / 0.1 - 1.0).abs() < 0.15, "{w:?}");
        assert!(LoadFluctuation::fit(&[vec![1.0; 5]], 0.1).is_none());
    }

    /// The exact discretisation keeps the slow part stationary at σ whatever the step, and the fast part's
    /// step means have variance q/dt.
    #[test]
    fn load_fluctuation_steps_are_stationary() {
        let f = LoadFluctuation { sd_n: 0.8, tau_s: 0.05, white_n2_s: 0.0 };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for dt in [1e-4, 1e-3, 0.2] {
            let mut x = 0.0;
            // At least 4000 τ of samples: the sd to about ±2 % (tolerance 5 %).
            let steps = (4000.0 * f.tau_s / dt).max(200_000.0) as usize;
            let v: Vec<f64> = (0..steps)
                .map(|_| {
                    let z = normal(&mut rng);
                    f.step(&mut x, dt, z, 0.0)
                })
                .collect();
            let sd = crate::stats::sample_sd(&v[1000..]);
            assert!((sd / 0.8 - 1.0).abs() < 0.05, "dt {dt}: sd {sd}");
        }
        let w = LoadFluctuation { sd_n: 0.0, tau_s: 0.0, white_n2_s: 0.01 };
        let mut x = 0.0;
        let v: Vec<f64> = (0..100_000).map(|_| w.step(&mut x, 1e-3, 0.0, normal(&mut rng))).collect();
        let sd = crate::stats::sample_sd(&v);
        assert!((sd / (0.01f64 / 1e-3).sqrt() - 1.0).abs() < 0.02, "white sd {sd}");
    }

    fn truth() -> FillModel {
        FillModel {
            features: vec!["angle".into(), "fill".into(), "prev".into()],
            beta: vec![-0.8, 2.5, -0.6],
            cuts: [-1.0, 0.2, 1.0, 1.6],
            prev_default: 0.4,
            zero_features: Vec::new(),
            zero_beta: Vec::new(),
        }
    }

    #[test]
    fn the_fed_latch_follows_the_feed() {
        let mut l = FedLatch::level(80.0);
        assert_eq!([190.0, 120.0, 80.0, 95.0].map(|b| l.update(b)), [false, false, true, true]);
        let mut off = FedLatch::of(&crate::config::Feed::default());
        assert!(!off.update(0.0), "the default feed is off");
        let rate = crate::config::Feed { mode: crate::config::FeedMode::Rate, ..Default::default() };
        assert!(FedLatch::of(&rate).update(200.0), "a feed at a rate feeds from the start");
        // A record that counted more than it loaded was fed, to its median level.
        let bars = [(6, 190.0), (5, 120.0), (4, 80.0), (3, 81.0), (4, 80.0)];
        let (mut l, level) = FedLatch::of_record(20, bars.iter().copied());
        assert_eq!(level, Some(81.0));
        assert_eq!(bars.map(|b| l.update(b.1)), [false, false, true, true, true]);
        assert_eq!(FedLatch::of_record(200, bars.iter().copied()).1, None);
    }

    #[test]
    fn probabilities_sum_to_one_and_move_with_eta() {
        let m = truth();
        let x = FillInputs { angle_deg: 117.0, rpm: 90.0, box_remaining: 100.0, prev_count: Some(1), fed: false };
        let p = m.probabilities(&x);
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        let fuller = FillInputs { box_remaining: 200.0, ..x };
        assert!(m.probabilities(&fuller)[4] > p[4], "a fuller box gives more 4+ bars");
    }

    /// The hurdle with ζ = 0 is the plain model; with ζ it moves P(0) and keeps the shape of the rest.
    #[test]
    fn the_empty_bar_hurdle_moves_only_the_empty_bars() {
        let plain = truth();
        let mut h = truth();
        h.zero_features = vec!["prev0".into()];
        h.zero_beta = vec![0.0];
        let x = FillInputs { angle_deg: 112.0, rpm: 90.0, box_remaining: 120.0, prev_count: Some(0), fed: false };
        let (p, q) = (plain.probabilities(&x), h.probabilities(&x));
        assert!(p.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-12), "{p:?} vs {q:?}");
        h.zero_beta = vec![-2.0];
        let r = h.probabilities(&x);
        assert!((r.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(r[0] > p[0] + 0.1, "a negative ζ empties more bars: {r:?} vs {p:?}");
        for k in 2..CATEGORIES {
            let (a, b) = (r[k] / r[1], p[k] / p[1]);
            assert!((a - b).abs() < 1e-9 * b, "the non-empty counts keep their shape: {r:?} vs {p:?}");
        }
    }

    /// `runs` draining runs of 100 bars at random design angles, drawn from `m` with `seed`, at 90 rpm.
    fn draw_runs(m: &FillModel, runs: usize, seed: u64) -> Vec<(FillInputs, u32)> {
        draw_runs_at(m, runs, seed, &[90.0])
    }

    /// [`draw_runs`] with each run's chain speed drawn from `rpms`.
    fn draw_runs_at(m: &FillModel, runs: usize, seed: u64, rpms: &[f64]) -> Vec<(FillInputs, u32)> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut data = Vec::new();
        for _ in 0..runs {
            let angle = [97.0, 107.0, 117.0, 127.0][rng.random_range(0..4)];
            let rpm = rpms[rng.random_range(0..rpms.len())];
            let mut prev = None;
            for k in 0..100 {
                let x = FillInputs {
                    angle_deg: angle,
                    rpm,
                    box_remaining: 200.0 - 2.0 * k as f64,
                    prev_count: prev,
                    fed: false,
                };
                let c = m.draw_category(&x, rng.random());
                data.push((x, c));
                prev = Some(c);
            }
        }
        data
    }

    /// Data drawn from a known hurdle model: the fit recovers the hurdle's coefficient.
    #[test]
    fn the_hurdle_fit_recovers_a_known_model() {
        let mut m = truth();
        m.zero_features = vec!["prev0".into()];
        m.zero_beta = vec![-1.5];
        let data = draw_runs(&m, 30, 11);
        let (fit, _) = FillModel::fit_with_hurdle(&["angle", "fill", "prev"], &["prev0"], &data).unwrap();
        assert!((fit.zero_beta[0] + 1.5).abs() < 0.35, "{:?}", fit.zero_beta);
        for (b, t) in fit.beta.iter().zip(&m.beta) {
            assert!((b - t).abs() < 0.3, "{:?} vs {:?}", fit.beta, m.beta);
        }
        let (plain, _) = FillModel::fit(&["angle", "fill", "prev"], &data).unwrap();
        assert!(fit.log_likelihood(&data) > plain.log_likelihood(&data) + 5.0, "the hurdle explains the data better");
    }

    /// The DEM's empty bars persist at a slow chain (a bridged bed) and not at a fast one (a gap in the
    /// stream): data drawn with a speed-dependent persistence (`speed_prev0`) give its coefficient back,
    /// and a fit without the term is clearly worse.
    #[test]
    fn the_hurdle_fit_recovers_a_speed_dependent_persistence() {
        let mut m = truth();
        m.zero_features = vec!["prev0".into(), "speed_prev0".into()];
        m.zero_beta = vec![-2.0, 2.0];
        let data = draw_runs_at(&m, 60, 5, &[60.0, 90.0, 120.0]);
        let f = ["angle", "fill", "prev"];
        let (fit, _) = FillModel::fit_with_hurdle(&f, &["prev0", "speed_prev0"], &data).unwrap();
        assert!((fit.zero_beta[0] + 2.0).abs() < 0.4 && (fit.zero_beta[1] - 2.0).abs() < 0.4, "{:?}", fit.zero_beta);
        let (without, _) = FillModel::fit_with_hurdle(&f, &["prev0"], &data).unwrap();
        assert!(fit.log_likelihood(&data) > without.log_likelihood(&data) + 10.0, "the speed term explains the data");
    }

    /// Data drawn from a known model: the fit recovers its parameters within their sampling error.
    #[test]
    fn fit_recovers_a_known_model() {
        let m = truth();
        let data = draw_runs(&m, 20, 7);
        let (fit, _) = FillModel::fit(&["angle", "fill", "prev"], &data).unwrap();
        for (b, t) in fit.beta.iter().zip(&m.beta) {
            assert!((b - t).abs() < 0.25, "{:?} vs {:?}", fit.beta, m.beta);
        }
        for (c, t) in fit.cuts.iter().zip(&m.cuts) {
            assert!((c - t).abs() < 0.25, "{:?} vs {:?}", fit.cuts, m.cuts);
        }
        assert!(
            fit.log_likelihood(&data) >= m.log_likelihood(&data) - 1e-6,
            "the MLE is at least as likely as the truth"
        );
    }

    #[test]
    fn bar_force_fit_is_exact_on_a_quadratic() {
        let s: Vec<(f64, f64, f64)> = (0..=20)
            .map(|k| {
                let n = 10.0 * k as f64;
                (n, 117.0, 1.0 + 3.0 * n / 200.0 - 0.5 * (n / 200.0).powi(2))
            })
            .collect();
        let m = BarForceModel::fit(&s);
        assert_eq!(m.coefficients.len(), 3, "one angle: no angle terms");
        for (c, t) in m.coefficients.iter().zip([1.0, 3.0, -0.5]) {
            assert!((c - t).abs() < 1e-9);
        }
        // Over angles, the whole surface is recovered, and the fed surface is separate.
        let truth = [1.0, 3.0, -0.5, -0.5, 0.7, 0.4]; // positive over the samples (no clamping at 0)
        let mut s = Vec::new();
        for angle in [97.0, 107.0, 117.0, 127.0] {
            for k in 0..=20 {
                let n = 10.0 * k as f64;
                s.push((n, angle, load_surface(&truth, n, angle)));
            }
        }
        let fed: Vec<(f64, f64, f64)> = s.iter().map(|&(n, a, y)| (n, a, 0.5 * y)).collect();
        let m = BarForceModel::fit_with_fed(&s, &fed);
        for (c, t) in m.coefficients.iter().zip(truth) {
            assert!((c - t).abs() < 1e-9, "{:?}", m.coefficients);
        }
        assert!((m.force_fed_n(80.0, 112.0, true) - 0.5 * m.force_n(80.0, 112.0)).abs() < 1e-9);
    }

    #[test]
    fn file_round_trips_and_rejects_bad_content() {
        let f = SurrogateFile {
            format: FORMAT.into(),
            config_sha256: "ab".into(),
            version: "0".into(),
            billets: 200,
            tail_mean: 0.5,
            model: truth(),
            bar_force: BarForceModel {
                coefficients: vec![1.0, 2.0, 0.0],
                fed_coefficients: None,
                fluctuation: LoadFluctuation::default(),
                fluctuation_by_angle: Vec::new(),
                phase_by_design: Vec::new(),
                carried: Vec::new(),
                carried_bars: 0,
            },
            design: vec![DesignPoint { angle_deg: 117.0, rpm: 90.0, seeds: vec![1, 2], bars: 170, feed_level: None }],
            fit: FitReport { bars: 170, log_likelihood: -200.0, log_likelihood_without_prev: -210.0, iterations: 30 },
            extensions: ExtensionEffects {
                defective_rake_bar: Some(DefectEffect { shift_per_cm: -0.8, bars: 40 }),
                ..Default::default()
            },
            repose: Some(ReposeModel {
                angle_deg: 26.0,
                sd_deg: 1.1,
                angle_se_deg: 0.3,
                billet_billet_friction: Some(3.0),
                billet_steel_friction: None,
                rolling_friction: Some(1.0),
                length_per_cm: Some(-0.5),
                runs: 12,
            }),
        };
        let text = f.to_toml();
        assert_eq!(SurrogateFile::parse("s.toml", &text).unwrap(), f);
        let bad = text.replace(FORMAT, "other/1");
        assert!(SurrogateFile::parse("s.toml", &bad).unwrap_err().contains("format"));
        let bad = text.replace("\"prev\"", "\"wobble\"");
        assert!(SurrogateFile::parse("s.toml", &bad).unwrap_err().contains("wobble"));
    }

    /// The angle of repose under an extension: θ₀ plus each calibrated term; a mechanism that does not
    /// change the billets leaves θ₀; an uncalibrated change gives no angle.
    #[test]
    fn repose_angle_follows_the_calibrated_terms_only() {
        use crate::extensions::{BilletShape, BoxVibration, Extensions, MaterialParameters};
        let m = ReposeModel {
            angle_deg: 26.0,
            sd_deg: 1.1,
            angle_se_deg: 0.3,
            billet_billet_friction: Some(4.0),
            billet_steel_friction: None,
            rolling_friction: Some(1.0),
            length_per_cm: Some(-0.5),
            runs: 12,
        };
        let mat = |p: MaterialParameters| Extensions { material_parameters: Some(p), ..Default::default() };
        let shape = |b: BilletShape| Extensions { billet_shape: Some(b), ..Default::default() };
        assert_eq!(m.angle_deg_with(&Extensions::default(), 0.05), Some(26.0));
        let shaken = Extensions {
            box_vibration: Some(BoxVibration { amplitude_m: 0.001, frequency_hz: 20.0 }),
            ..Default::default()
        };
        assert_eq!(m.angle_deg_with(&shaken, 0.05), Some(26.0));
        let a = m.angle_deg_with(
            &mat(MaterialParameters { billet_billet_friction_factor: 2.0, ..Default::default() }),
            0.05,
        );
        assert!((a.unwrap() - (26.0 + 4.0 * 2f64.ln())).abs() < 1e-12);
        let a = m.angle_deg_with(&shape(BilletShape { length_m: 0.06, ..Default::default() }), 0.05);
        assert!((a.unwrap() - 25.5).abs() < 1e-12);
        // Uncalibrated: the billet–steel friction, a restitution, a density, a bend, a diameter.
        let none = [
            mat(MaterialParameters { billet_steel_friction_factor: 0.7, ..Default::default() }),
            mat(MaterialParameters { restitution_factor: 0.9, ..Default::default() }),
            mat(MaterialParameters { billet_density_kg_m3: 1100.0, ..Default::default() }),
            shape(BilletShape { bent_fraction: 0.2, bend_deg: 15.0, ..Default::default() }),
            shape(BilletShape { diameter_mean_m: 0.03, ..Default::default() }),
        ];
        for e in none {
            assert_eq!(m.angle_deg_with(&e, 0.05), None, "{e:?}");
        }
        // A factor of 1 needs no coefficient.
        let one = mat(MaterialParameters { billet_steel_friction_factor: 1.0, ..Default::default() });
        assert_eq!(m.angle_deg_with(&one, 0.05), Some(26.0));
    }
}
