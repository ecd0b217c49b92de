//! Work partitioning. Results never depend on it: every element is computed by the same code in the
//! same order whichever chunk it falls in, and reductions run sequentially in index order afterwards.

use std::ops::Range;

/// Splits `0..n` into contiguous chunks for the current rayon pool: one chunk (run inline, no rayon
/// call) when there is one thread or too little work to pay for the synchronisation.
pub(crate) fn chunks(n: usize, min_per_chunk: usize) -> Vec<Range<usize>> {
    let threads = rayon::current_num_threads().max(1);
    let k = if threads == 1 { 1 } else { (n / min_per_chunk.max(1)).clamp(1, 4 * threads) };
    let size = n.div_ceil(k).max(1);
    (0..k).map(|c| (c * size).min(n)..((c + 1) * size).min(n)).filter(|r| !r.is_empty()).collect()
}

/// Runs `f` on every chunk (in parallel when there are several) and returns the results in chunk order.
pub(crate) fn map_chunks<T: Send>(ranges: &[Range<usize>], f: impl Fn(Range<usize>) -> T + Sync + Send) -> Vec<T> {
    use rayon::prelude::*;
    if ranges.len() <= 1 {
        ranges.iter().cloned().map(f).collect()
    } else {
        ranges.par_iter().cloned().map(f).collect()
    }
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
