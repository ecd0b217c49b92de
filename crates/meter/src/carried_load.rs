//! The bars' mean load from what they carry: at each design angle a linear model of the load (N, all bars
//! together) in the mean count of the last loop of counted bars C̄ (billets), the box level f = n / 200, the
//! drive-wheel speed s = rpm / 90 − 1 and the feed (1 when the box is topped up):
//!
//! F = c₀ + c_C C̄ + c_f f + c_s s + c_fed fed,
//!
//! fitted by least squares to the DEM runs' 0.1-s load averages, and interpolated linearly in the angle.
//!
//! Why the carried count and not the box level alone: in the DEM runs at 90 rpm the 0.1-s load correlates
//! with C̄ at 0.86–0.89 at every design angle and with the box level at 0.20–0.53. A bed that bridges over
//! the bars leaves them empty and the load near zero at any level (two of four fed runs at 80 billets did,
//! for the whole run), which a function of the level can only average into a wrong value at every level;
//! the carried count has it. And whatever changes the counts (a vibration, another billet, a jam) changes
//! the load with them, as the DEM's does. The load is also lifted per billet: a billet's mass scales the
//! carried term ([`LoadInputs::mass_ratio`]). Samples above the angle's 98th percentile (jams' spikes of
//! tens to hundreds of newtons) are left out of the fit: they belong to the fluctuation about the mean
//! ([`crate::surrogate::LoadFluctuation`]).

use serde::{Deserialize, Serialize};

/// Share of each angle's highest load samples left out of its fit.
pub const SPIKE_SHARE: f64 = 0.02;

/// The reference speed of the speed term (drive-wheel rpm).
pub const RPM_REF: f64 = 90.0;

/// What the mean load depends on at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadInputs {
    /// Chain angle (degrees).
    pub angle_deg: f64,
    /// Drive-wheel speed (rpm).
    pub rpm: f64,
    /// Billets in the box.
    pub box_remaining: f64,
    /// Whether the feed tops the box up.
    pub fed: bool,
    /// Mean count of the last loop of counted bars (billets).
    pub carried: f64,
    /// A billet's mass over the calibrated billet's (1 for the baseline).
    pub mass_ratio: f64,
}

/// One 0.1-s load average of a calibration run with its inputs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadSample {
    /// Its inputs (at the calibrated billet: `mass_ratio` 1).
    pub inputs: LoadInputs,
    /// The mean load over the 0.1 s (N).
    pub force_n: f64,
}

/// The carried-load model at one design angle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CarriedLoad {
    /// Chain angle (degrees).
    pub angle_deg: f64,
    /// Coefficients (N) of 1, C̄, f, s, fed (0 for a term the samples do not vary).
    pub coefficients: [f64; 5],
    /// Load samples fitted.
    pub samples: usize,
    /// Correlation of the samples' load with the model's prediction.
    pub correlation: f64,
}

impl CarriedLoad {
    /// The mean load (N) at `x`, the carried count weighed by `x.mass_ratio` (may be negative: [`load_at`]
    /// clamps).
    pub fn at(&self, x: &LoadInputs) -> f64 {
        terms(x).iter().zip(&self.coefficients).map(|(t, c)| t * c).sum()
    }
}

/// The model's terms at `x`, the carried count scaled by its mass ratio.
fn terms(x: &LoadInputs) -> [f64; 5] {
    [1.0, x.carried * x.mass_ratio, x.box_remaining / 200.0, x.rpm / RPM_REF - 1.0, if x.fed { 1.0 } else { 0.0 }]
}

/// Fits one model per angle of `samples` (by increasing angle): least squares over each angle's samples
/// but its highest [`SPIKE_SHARE`], with the terms its samples do not vary left out.
pub fn fit(samples: &[LoadSample]) -> Vec<CarriedLoad> {
    let mut angles: Vec<f64> = samples.iter().map(|s| s.inputs.angle_deg).collect();
    angles.sort_by(f64::total_cmp);
    angles.dedup();
    let mut out = Vec::new();
    for angle in angles {
        let mut v: Vec<&LoadSample> = samples.iter().filter(|s| s.inputs.angle_deg == angle).collect();
        if v.len() < 10 {
            continue;
        }
        let mut f: Vec<f64> = v.iter().map(|s| s.force_n).collect();
        f.sort_by(f64::total_cmp);
        let cut = f[((1.0 - SPIKE_SHARE) * (f.len() - 1) as f64).round() as usize];
        v.retain(|s| s.force_n <= cut);
        let rows: Vec<[f64; 5]> = v.iter().map(|s| terms(&s.inputs)).collect();
        // The terms that vary over the samples (the constant always).
        let used: Vec<usize> =
            (0..5).filter(|&j| j == 0 || rows.iter().any(|r| (r[j] - rows[0][j]).abs() > 1e-12)).collect();
        let k = used.len();
        let mut ata = nalgebra::DMatrix::<f64>::zeros(k, k);
        let mut atb = nalgebra::DVector::<f64>::zeros(k);
        for (r, s) in rows.iter().zip(&v) {
            let x = nalgebra::DVector::from_iterator(k, used.iter().map(|&j| r[j]));
            ata += &x * x.transpose();
            atb += &x * s.force_n;
        }
        let mut coefficients = [0.0; 5];
        match ata.try_inverse() {
            Some(inv) => {
                let b = inv * atb;
                for (i, &j) in used.iter().enumerate() {
                    coefficients[j] = b[i];
                }
            }
            None => coefficients[0] = v.iter().map(|s| s.force_n).sum::<f64>() / v.len() as f64,
        }
        let model = CarriedLoad { angle_deg: angle, coefficients, samples: v.len(), correlation: 0.0 };
        let pred: Vec<f64> = v.iter().map(|s| model.at(&s.inputs)).collect();
        let obs: Vec<f64> = v.iter().map(|s| s.force_n).collect();
        out.push(CarriedLoad { correlation: correlation(&pred, &obs), ..model });
    }
    out
}

/// Pearson correlation of `a` and `b` (0 when either is constant).
fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len()) as f64;
    if n < 2.0 {
        return 0.0;
    }
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa > 0.0 && sbb > 0.0 { sab / (saa * sbb).sqrt() } else { 0.0 }
}

/// The mean load (N, never negative) at `x` from `models` (by increasing angle): linear in the angle
/// between the two around it, the end one's beyond them; the carried count scaled by the billet's mass.
/// `None` without models.
pub fn load_at(models: &[CarriedLoad], x: &LoadInputs) -> Option<f64> {
    let (first, last) = (models.first()?, models.last()?);
    let f = if x.angle_deg <= first.angle_deg {
        first.at(x)
    } else if x.angle_deg >= last.angle_deg {
        last.at(x)
    } else {
        let k = models.iter().position(|m| m.angle_deg > x.angle_deg).unwrap_or(models.len() - 1);
        let (a, b) = (&models[k - 1], &models[k]);
        let w = (x.angle_deg - a.angle_deg) / (b.angle_deg - a.angle_deg);
        a.at(x) + w * (b.at(x) - a.at(x))
    };
    Some(f.max(0.0))
}

/// For each time of `times` (s), the mean count of the last `window` bars of `bars` ((time (s), count), by
/// time) counted at or before it; the mean of those there are when fewer, `None` before the first.
pub fn carried_counts(bars: &[(f64, u32)], times: &[f64], window: usize) -> Vec<Option<f64>> {
    let w = window.max(1);
    times
        .iter()
        .map(|&t| {
            let k = bars.partition_point(|b| b.0 <= t);
            (k > 0).then(|| {
                let from = k.saturating_sub(w);
                bars[from..k].iter().map(|b| f64::from(b.1)).sum::<f64>() / (k - from) as f64
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(angle_deg: f64, rpm: f64, box_remaining: f64, fed: bool, carried: f64) -> LoadInputs {
        LoadInputs { angle_deg, rpm, box_remaining, fed, carried, mass_ratio: 1.0 }
    }

    /// A load linear in the carried count, the level, the speed and the feed at two angles comes back
    /// through jams' spikes (1.5 % of the samples at +200 N, all above the 98th percentile cut) to within
    /// 0.05 N; interpolated between the angles, flat beyond, scaled per billet by the mass, and
    /// clamped at 0.
    #[test]
    fn the_carried_load_comes_back_through_spikes_and_interpolates() {
        let truth = |x: &LoadInputs| {
            let a = (x.angle_deg - 107.0) / 20.0;
            -0.2 + (0.35 - 0.05 * a) * x.carried
                + 0.5 * x.box_remaining / 200.0
                + 0.6 * (x.rpm / 90.0 - 1.0)
                + 0.1 * f64::from(u8::from(x.fed))
        };
        let mut s = Vec::new();
        let mut k = 0u32;
        for angle in [107.0, 127.0] {
            for rpm in [60.0, 90.0, 120.0] {
                for fed in [false, true] {
                    for c in 0..=12 {
                        for n in [40.0, 90.0, 150.0] {
                            k += 1;
                            let x = inputs(angle, rpm, n, fed, 0.5 * c as f64);
                            let noise = 0.1 * ((k % 7) as f64 - 3.0) / 3.0;
                            let spike = if k % 67 == 5 { 200.0 } else { 0.0 };
                            s.push(LoadSample { inputs: x, force_n: truth(&x) + noise + spike });
                        }
                    }
                }
            }
        }
        let m = fit(&s);
        assert_eq!(m.len(), 2);
        for x in [inputs(107.0, 90.0, 80.0, true, 3.0), inputs(127.0, 120.0, 150.0, false, 5.0)] {
            let f = load_at(&m, &x).unwrap();
            assert!((f - truth(&x)).abs() < 0.05, "{x:?}: {f} vs {}", truth(&x));
        }
        let mid = inputs(117.0, 90.0, 80.0, false, 3.0);
        assert!((load_at(&m, &mid).unwrap() - truth(&mid)).abs() < 0.05, "linear in the angle between");
        let below = inputs(97.0, 90.0, 80.0, false, 3.0);
        assert_eq!(load_at(&m, &below), load_at(&m, &LoadInputs { angle_deg: 107.0, ..below }));
        let heavy = LoadInputs { mass_ratio: 1.2, ..mid };
        let per_billet = load_at(&m, &inputs(117.0, 90.0, 80.0, false, 4.0)).unwrap() - load_at(&m, &mid).unwrap();
        let d = load_at(&m, &heavy).unwrap() - load_at(&m, &mid).unwrap();
        assert!((d - 0.2 * 3.0 * per_billet).abs() < 1e-9, "the carried term scales with the mass");
        assert_eq!(load_at(&m, &inputs(117.0, 30.0, 0.0, false, 0.0)), Some(0.0), "never negative");
        assert_eq!(load_at(&[], &mid), None);
        assert!(m.iter().all(|c| c.correlation > 0.95), "{m:?}");
    }

    /// Without variation in a term (one speed, no feed) the term is left out, not a singular fit.
    #[test]
    fn terms_the_samples_do_not_vary_are_left_out() {
        let s: Vec<LoadSample> = (0..60)
            .map(|k| {
                let x = inputs(117.0, 90.0, 100.0 + (k % 5) as f64, false, (k % 9) as f64);
                LoadSample { inputs: x, force_n: 0.3 * x.carried + 0.2 }
            })
            .collect();
        let m = fit(&s);
        assert_eq!(m[0].coefficients[3], 0.0);
        assert_eq!(m[0].coefficients[4], 0.0);
        assert!((m[0].coefficients[1] - 0.3).abs() < 1e-6, "{:?}", m[0].coefficients);
    }

    /// The carried count is the mean over the last bars counted by each time, fewer at the start.
    #[test]
    fn carried_counts_average_the_last_bars() {
        let bars = [(1.0, 2), (2.0, 4), (3.0, 6), (4.0, 0)];
        let c = carried_counts(&bars, &[0.5, 1.0, 2.5, 3.5, 10.0], 3);
        assert_eq!(c, vec![None, Some(2.0), Some(3.0), Some(4.0), Some(10.0 / 3.0)]);
    }
}
