//! Small statistics helpers: mean, sample standard deviation, median, least-squares line.

use canetwin_dem::math::Real;

/// Mean of the values (NaN when empty).
pub fn mean(v: &[Real]) -> Real {
    if v.is_empty() { Real::NAN } else { v.iter().sum::<Real>() / v.len() as Real }
}

/// Sample standard deviation (n − 1 in the denominator; 0 for one value, NaN when empty).
pub fn sample_sd(v: &[Real]) -> Real {
    match v.len() {
        0 => Real::NAN,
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
