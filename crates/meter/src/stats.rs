//! Small statistics helpers: mean, sample standard deviation, median, least-squares line, chi-square
//! tail, and the clustered standard error and Rao–Scott correction for pooled runs.

use canetwin_dem::math::Real;

/// Mean of the values (NaN when empty).
pub fn mean(v: &[Real]) -> Real {
    if v.is_empty() { Real::NAN } else { v.iter().sum::<Real>() / v.len() as Real }
}

/// Sample standard deviation (n − 1 in the denominator; 0 for one value unless it is NaN, NaN when empty).
pub fn sample_sd(v: &[Real]) -> Real {
    match v.len() {
        0 => Real::NAN,
        1 if v[0].is_nan() => Real::NAN,
        1 => 0.0,
        n => {
            let m = mean(v);
            (v.iter().map(|x| (x - m).powi(2)).sum::<Real>() / (n - 1) as Real).sqrt()
        }
    }
}

/// Median of the values (the mean of the middle two for an even count; NaN when empty).
pub fn median(v: &[Real]) -> Real {
    median_in_place(&mut v.to_vec())
}

/// [`median`] of a scratch buffer, which it sorts (no allocation: for loops that refill one buffer).
pub fn median_in_place(v: &mut [Real]) -> Real {
    if v.is_empty() {
        return Real::NAN;
    }
    v.sort_by(Real::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// Least-squares line y = a + b x through the points: (a, b); `None` with fewer than 2 distinct x.
pub fn fit_line(pts: &[(Real, Real)]) -> Option<(Real, Real)> {
    let n = pts.len() as Real;
    if pts.len() < 2 {
        return None;
    }
    let mx = pts.iter().map(|p| p.0).sum::<Real>() / n;
    let my = pts.iter().map(|p| p.1).sum::<Real>() / n;
    let sxx: Real = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: Real = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let b = sxy / sxx;
    Some((my - b * mx, b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        assert_eq!(mean(&[1.0, 2.0, 3.0]), 2.0);
        assert!((sample_sd(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]) - 2.138_089_935_299_395).abs() < 1e-12);
        let (a, b) = fit_line(&[(0.0, 1.0), (1.0, 3.0), (2.0, 5.0)]).unwrap();
        assert!((a - 1.0).abs() < 1e-12 && (b - 2.0).abs() < 1e-12);
        assert!(fit_line(&[(1.0, 1.0), (1.0, 2.0)]).is_none());
    }
}

/// ln Γ(x) for x > 0 (Lanczos, g = 7, n = 9; relative error below 1e-13).
pub fn ln_gamma(x: Real) -> Real {
    const G: [Real; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection.
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (k, g) in G.iter().enumerate().skip(1) {
        a += g / (x + k as Real);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Regularised upper incomplete gamma Q(a, x) = Γ(a, x)/Γ(a) (series below a + 1, continued fraction
/// above; Numerical Recipes §6.2).
pub fn gamma_q(a: Real, x: Real) -> Real {
    if x <= 0.0 {
        return 1.0;
    }
    let ln_pre = -x + a * x.ln() - ln_gamma(a);
    if x < a + 1.0 {
        let (mut sum, mut del, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..1000 {
            ap += 1.0;
            del *= x / ap;
            sum += del;
            if del.abs() < sum.abs() * 1e-15 {
                break;
            }
        }
        1.0 - sum * ln_pre.exp()
    } else {
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..1000 {
            let an = -(i as Real) * (i as Real - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-15 {
                break;
            }
        }
        ln_pre.exp() * h
    }
}

/// P(χ² ≥ x) with `df` degrees of freedom.
pub fn chi_square_sf(x: Real, df: u32) -> Real {
    gamma_q(0.5 * df as Real, 0.5 * x)
}

/// Standard error of a pooled difference d = Σ a_r / Σ n_r over R clusters (runs), by the ratio
/// estimator's linearisation: SE² = R/(R − 1) · Σ (a_r − d n_r)² / (Σ n_r)².
///
/// `a[r]` is cluster r's sum (e.g. observed minus expected bars in a category), `n[r]` its size (bars).
/// Bars of one run share the run's state (a DEM run that jams gives a long stretch of empty bars), so
/// they are not independent; this standard error includes the between-run variance that the binomial
/// √(p(1 − p)/N) leaves out. NaN with fewer than 2 clusters or no bars.
pub fn cluster_ratio_se(a: &[Real], n: &[Real]) -> Real {
    let r = a.len().min(n.len());
    let total: Real = n[..r].iter().sum();
    if r < 2 || total <= 0.0 {
        return Real::NAN;
    }
    let d = a[..r].iter().sum::<Real>() / total;
    let ss: Real = a[..r].iter().zip(&n[..r]).map(|(ar, nr)| (ar - d * nr).powi(2)).sum();
    (r as Real / (r - 1) as Real * ss).sqrt() / total
}

/// The first-order Rao–Scott correction of a goodness-of-fit chi-square for clustered counts:
/// δ̄ = Σ_k (1 − p_k) deff_k / (K − 1), where p_k are the expected proportions of the K bins and deff_k
/// each bin's design effect (clustered variance of its proportion over the binomial one). Divide the
/// Pearson χ² by δ̄ and refer it to χ² with K − 1 degrees of freedom (Rao & Scott 1981, J. Am. Stat.
/// Assoc. 76, 221). Floored at 1: only overdispersion is corrected. 1 for fewer than 2 bins.
pub fn rao_scott_factor(p: &[Real], deff: &[Real]) -> Real {
    let k = p.len().min(deff.len());
    if k < 2 {
        return 1.0;
    }
    let s: Real = p[..k].iter().zip(&deff[..k]).map(|(pk, dk)| (1.0 - pk) * dk).sum();
    (s / (k - 1) as Real).max(1.0)
}

#[cfg(test)]
mod cluster_tests {
    use super::*;

    /// Equal clusters: the ratio estimator's SE is the SE of the mean of the cluster rates, s/√R.
    #[test]
    fn equal_clusters_give_the_se_of_the_mean_of_their_rates() {
        let rates = [0.2, 0.5, 0.3, 0.6];
        let n = [100.0; 4];
        let a: Vec<Real> = rates.iter().map(|r| r * 100.0).collect();
        let expect = sample_sd(&rates) / 2.0;
        assert!((cluster_ratio_se(&a, &n) - expect).abs() < 1e-12, "{} vs {expect}", cluster_ratio_se(&a, &n));
        assert!(cluster_ratio_se(&a[..1], &n[..1]).is_nan());
    }

    /// No between-cluster variance: zero clustered SE; and the Rao–Scott factor on known design effects.
    #[test]
    fn clusters_without_between_run_variance_keep_the_binomial_se() {
        // 10 clusters of 100 bars, each with exactly 30 successes: no between-cluster variance at all.
        let a = [30.0; 10];
        let n = [100.0; 10];
        assert_eq!(cluster_ratio_se(&a, &n), 0.0);
        assert_eq!(rao_scott_factor(&[0.3, 0.7], &[0.0, 0.0]), 1.0);
        // Design effects of 4 in both bins of a 2-bin table: δ̄ = (0.7·4 + 0.3·4)/1 = 4.
        assert!((rao_scott_factor(&[0.3, 0.7], &[4.0, 4.0]) - 4.0).abs() < 1e-12);
    }
}

#[cfg(test)]
mod chi_tests {
    use super::*;

    /// Critical values of the chi-square distribution at the 5 % level (any statistics table:
    /// 3.841, 5.991, 7.815, 9.488 for 1–4 degrees of freedom).
    #[test]
    fn chi_square_matches_the_tables() {
        for (df, x) in [(1, 3.841_459), (2, 5.991_465), (3, 7.814_728), (4, 9.487_729)] {
            assert!((chi_square_sf(x, df) - 0.05).abs() < 1e-6, "df {df}: {}", chi_square_sf(x, df));
        }
        assert!((chi_square_sf(2.0, 2) - (-1.0f64).exp()).abs() < 1e-12, "df 2 is exponential");
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-12);
    }
}
