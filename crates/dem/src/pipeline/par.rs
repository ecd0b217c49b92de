//! Work partitioning. Results never depend on it: every element is computed by the same code in the
//! same order whichever part it falls in, and reductions run sequentially in index order afterwards.

use std::ops::Range;

/// Splits `0..n` into at most `threads` contiguous parts of at least `grain` items each (one part
/// when there is one thread or too little work).
pub(crate) fn chunks(n: usize, grain: usize, threads: usize) -> Vec<Range<usize>> {
    weighted_chunks(n, grain, threads, |i| i)
}

/// As [`chunks`], balancing a cumulative weight `cum(i)` (non-decreasing, `cum(0)` = 0) instead of
/// the item count, e.g. spheres plus their listed pairs.
pub(crate) fn weighted_chunks(
    n: usize,
    grain: usize,
    threads: usize,
    cum: impl Fn(usize) -> usize,
) -> Vec<Range<usize>> {
    let k = (n / grain.max(1)).clamp(1, threads.max(1));
    if k == 1 || n == 0 {
        return std::iter::once(0..n).collect();
    }
    let total = cum(n).max(1);
    let mut bounds = vec![0usize];
    let mut i = 0;
    for c in 1..k {
        let target = total * c / k;
        while i < n && cum(i) < target {
            i += 1;
        }
        if i > *bounds.last().unwrap() {
            bounds.push(i);
        }
    }
    bounds.push(n);
    bounds.dedup();
    bounds.windows(2).map(|w| w[0]..w[1]).collect()
}

/// Splits a mutable slice into consecutive pieces at the given boundaries (`bounds` ascending,
/// first 0, last `s.len()`).
pub(crate) fn split_at_bounds<'a, T>(mut s: &'a mut [T], bounds: &[usize]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(bounds.len().saturating_sub(1));
    for w in bounds.windows(2) {
        let (a, b) = s.split_at_mut(w[1] - w[0]);
        out.push(a);
        s = b;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_cover_the_range_exactly() {
        for n in [0, 1, 5, 100, 601] {
            for t in 1..5 {
                let c = chunks(n, 10, t);
                assert_eq!(c.first().unwrap().start, 0);
                assert_eq!(c.last().unwrap().end, n);
                assert!(c.windows(2).all(|w| w[0].end == w[1].start));
                assert!(c.len() <= t);
            }
        }
        let w = weighted_chunks(10, 1, 2, |i| if i <= 2 { i * 100 } else { 200 + i });
        assert_eq!(w, vec![0..2, 2..10]);
    }
}
