//! The planted row: where billets land and the spacing statistics of ISO 7256-1.
//!
//! A billet that leaves the meter over the top sprocket falls through the seeding channel (a drop delay)
//! and lands where the planter is at that moment: its position along the row is the ground distance
//! travelled by then. With a nominal spacing X_ref, ISO 7256-1 classes each spacing x as a multiple
//! (x ≤ 0.5 X_ref, here "double"), a miss (x > 1.5 X_ref, "gap") or a single; the quality-of-feed index is
//! the share of singles, and the precision is the coefficient of variation of the singles' spacings.

use serde::Serialize;

/// Spacing statistics of a row.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RowStats {
    /// Billets that landed, count.
    pub billets: usize,
    /// Row length from the first to the last billet (m).
    pub length_m: f64,
    /// Billets per metre of row over that length (1/m); 0 with fewer than two billets.
    pub billets_per_m: f64,
    /// The nominal (reference) spacing X_ref (m).
    pub nominal_spacing_m: f64,
    /// Spacings measured (billets − 1), count.
    pub spacings: usize,
    /// Mean spacing (m).
    pub spacing_mean_m: f64,
    /// Coefficient of variation of all spacings (standard deviation / mean).
    pub spacing_cv: f64,
    /// Spacings longer than 1.5 X_ref (gaps, ISO 7256-1 misses), count.
    pub gaps: usize,
    /// Spacings of at most 0.5 X_ref (doubles, ISO 7256-1 multiples), count.
    pub doubles: usize,
    /// Miss index: gaps / spacings.
    pub miss_index: f64,
    /// Multiple index: doubles / spacings.
    pub multiple_index: f64,
    /// Quality-of-feed index: 1 − miss − multiple index.
    pub quality_of_feed_index: f64,
    /// Precision: coefficient of variation of the spacings in (0.5, 1.5] X_ref.
    pub precision_cv: f64,
}

fn mean_cv(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 || m == 0.0 {
        return (m, 0.0);
    }
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt() / m)
}

/// The statistics of billets landed at `positions` (m, along the row, in landing order) against the
/// nominal spacing `nominal_spacing_m` (m). Spacings are taken between neighbours in position order.
pub fn row_stats(positions: &[f64], nominal_spacing_m: f64) -> RowStats {
    let mut p = positions.to_vec();
    p.sort_by(f64::total_cmp);
    let spacings: Vec<f64> = p.windows(2).map(|w| w[1] - w[0]).collect();
    let length_m = if p.len() >= 2 { p[p.len() - 1] - p[0] } else { 0.0 };
    let (spacing_mean_m, spacing_cv) = mean_cv(&spacings);
    let x = nominal_spacing_m;
    let gaps = spacings.iter().filter(|&&s| s > 1.5 * x).count();
    let doubles = spacings.iter().filter(|&&s| s <= 0.5 * x).count();
    let singles: Vec<f64> = spacings.iter().copied().filter(|&s| s > 0.5 * x && s <= 1.5 * x).collect();
    let n = spacings.len().max(1) as f64;
    let (miss_index, multiple_index) = (gaps as f64 / n, doubles as f64 / n);
    RowStats {
        billets: p.len(),
        length_m,
        billets_per_m: if length_m > 0.0 { (p.len() - 1) as f64 / length_m } else { 0.0 },
        nominal_spacing_m: x,
        spacings: spacings.len(),
        spacing_mean_m,
        spacing_cv,
        gaps,
        doubles,
        miss_index,
        multiple_index,
        quality_of_feed_index: if spacings.is_empty() { 0.0 } else { 1.0 - miss_index - multiple_index },
        precision_cv: mean_cv(&singles).1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regular_row_is_all_singles() {
        let p: Vec<f64> = (0..11).map(|k| 0.3 * k as f64).collect();
        let s = row_stats(&p, 0.3);
        assert_eq!((s.billets, s.spacings, s.gaps, s.doubles), (11, 10, 0, 0));
        assert!((s.billets_per_m - 1.0 / 0.3).abs() < 1e-12);
        assert!((s.spacing_mean_m - 0.3).abs() < 1e-12);
        assert!(s.spacing_cv < 1e-12);
        assert_eq!(s.quality_of_feed_index, 1.0);
    }

    /// A hand-made row (X_ref = 0.25 m, dyadic numbers so that the class limits are exact): spacings 0.25,
    /// 0.0625 (double), 0.5 (gap), 0.25, 0.375 (single: 1.5 X_ref is still a single), 0.125 (double:
    /// 0.5 X_ref is a multiple).
    #[test]
    fn classes_by_iso_7256_1() {
        let sp = [0.25, 0.0625, 0.5, 0.25, 0.375, 0.125];
        let mut p = vec![1.0];
        for s in sp {
            p.push(p.last().unwrap() + s);
        }
        p.swap(2, 3); // landing order need not be position order
        let s = row_stats(&p, 0.25);
        assert_eq!((s.gaps, s.doubles, s.spacings), (1, 2, 6));
        assert!((s.miss_index - 1.0 / 6.0).abs() < 1e-12);
        assert!((s.multiple_index - 2.0 / 6.0).abs() < 1e-12);
        assert!((s.quality_of_feed_index - 0.5).abs() < 1e-12);
        let singles = [0.25, 0.25, 0.375];
        let m = 0.875 / 3.0;
        let sd = (singles.iter().map(|x: &f64| (x - m).powi(2)).sum::<f64>() / 2.0).sqrt();
        assert!((s.precision_cv - sd / m).abs() < 1e-9);
        assert_eq!(s.length_m, 1.5625);
    }

    #[test]
    fn tiny_rows() {
        assert_eq!(row_stats(&[], 0.3).billets, 0);
        let s = row_stats(&[2.0], 0.3);
        assert_eq!((s.billets, s.spacings, s.billets_per_m), (1, 0, 0.0));
    }
}
