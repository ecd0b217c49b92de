//! Work partitioning. Results never depend on it: every element is computed by the same code in the
//! same order whichever part it falls in, and reductions run sequentially in index order afterwards.

use crate::geometry::neighbor::Transpose;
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
    shared_chunks(n, &vec![1.0; k], cum)
}

/// Splits `0..n` into `shares.len()` contiguous parts (fewer where parts would be empty) whose cumulative
/// weight `cum` (non-decreasing, `cum(0)` = 0) is split in the proportions `shares` (positive; they need
/// not sum to 1): the parts of threads that measured faster get more.
pub(crate) fn shared_chunks(n: usize, shares: &[f64], cum: impl Fn(usize) -> usize) -> Vec<Range<usize>> {
    let k = shares.len();
    if k <= 1 || n == 0 {
        return std::iter::once(0..n).collect();
    }
    let total = cum(n).max(1) as f64;
    let sum: f64 = shares.iter().sum();
    let mut bounds = vec![0usize];
    let mut i = 0;
    let mut acc = 0.0;
    for s in &shares[..k - 1] {
        acc += s / sum;
        let target = total * acc;
        while i < n && (cum(i) as f64) < target {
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

/// One thread's writer of pair results into an array kept in the transposed order of the pair list
/// (the order in which phase C sums the pairs where a sphere is second, so that it reads them
/// contiguously): it owns a contiguous range of pairs (a range of rows) and writes each of its
/// pairs' results at that pair's transposed position, which may lie anywhere in the array.
pub(crate) struct TransposedWriter<'a, T> {
    ptr: *mut T,
    len: usize,
    /// Transposed positions of this writer's pairs.
    positions: &'a [u32],
    _out: std::marker::PhantomData<&'a mut [T]>,
}

// SAFETY: a writer only writes (never reads) the array, at the positions of its own pairs; the
// writers of one `split` own disjoint pair ranges, and a `Transpose` gives distinct pairs distinct
// positions, so no element is written by two writers. The array stays mutably borrowed for `'a`, so
// nothing else reads it meanwhile. `T: Send` because values move to another thread through it.
#[allow(unsafe_code)]
unsafe impl<T: Send> Send for TransposedWriter<'_, T> {}

impl<'a, T: Copy> TransposedWriter<'a, T> {
    /// Writers for the pair ranges between consecutive `bounds` (ascending, first 0, last the number of
    /// pairs) over `out`, which has one element per pair, in the order of `tpos`.
    pub(crate) fn split(out: &'a mut [T], tpos: &'a Transpose, bounds: &[usize]) -> Vec<Self> {
        let positions = tpos.positions();
        assert_eq!(out.len(), positions.len(), "one result per listed pair");
        let ptr = out.as_mut_ptr();
        let len = out.len();
        bounds
            .windows(2)
            .map(|w| TransposedWriter { ptr, len, positions: &positions[w[0]..w[1]], _out: std::marker::PhantomData })
            .collect()
    }

    /// Writes the result of this writer's pair `k` (counted from the start of its range).
    #[inline(always)]
    pub(crate) fn write(&mut self, k: usize, value: T) {
        let p = self.positions[k] as usize;
        assert!(p < self.len);
        // SAFETY: `p` is in bounds (checked above) and is written by no other writer (see `Send`).
        #[allow(unsafe_code)]
        unsafe {
            self.ptr.add(p).write(value)
        };
    }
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

    #[test]
    fn shared_chunks_split_the_weight_in_proportion() {
        // Weight i per item: equal shares split 0..100 where the cumulative count reaches half.
        assert_eq!(shared_chunks(100, &[1.0, 1.0], |i| i), vec![0..50, 50..100]);
        assert_eq!(shared_chunks(100, &[3.0, 1.0], |i| i), vec![0..75, 75..100]);
        assert_eq!(shared_chunks(100, &[0.2, 0.3, 0.5], |i| 2 * i), vec![0..20, 20..50, 50..100]);
        assert_eq!(shared_chunks(0, &[1.0, 1.0], |i| i), vec![0..0]);
        assert_eq!(shared_chunks(5, &[1.0], |i| i), vec![0..5]);
        // A tiny share still gets the item that reaches past its target; a zero one none (no empty part).
        assert_eq!(shared_chunks(4, &[1e-9, 1.0], |i| i), vec![0..1, 1..4]);
        assert_eq!(shared_chunks(4, &[0.0, 1.0], |i| i), vec![0..4]);
    }

    #[test]
    fn transposed_writers_fill_each_position_once() {
        use crate::geometry::neighbor::NeighborList;
        use crate::math::Vec3;
        // Rows 0: [2, 3], 1: [2], 2: [3] are pairs 0: (0, 2), 1: (0, 3), 2: (1, 2), 3: (2, 3); grouped by
        // the second sphere, the transposed order is 0, 2 (sphere 2) then 1, 3 (sphere 3).
        let pos = vec![Vec3::zeros(); 4];
        let list = NeighborList::assemble(vec![(vec![2, 1, 1, 0], vec![2, 3, 2, 3])], &pos, 1);
        let mut out = vec![u32::MAX; list.len()];
        let bounds = [0, 2, 4];
        let writers = TransposedWriter::split(&mut out, list.transpose(), &bounds);
        std::thread::scope(|s| {
            for (w, range) in writers.into_iter().zip(bounds.windows(2)) {
                let first = range[0];
                s.spawn(move || {
                    let mut w = w;
                    for k in 0..range[1] - first {
                        w.write(k, (first + k) as u32);
                    }
                });
            }
        });
        // Each writer wrote its pairs' indices; read in the transposed order they come back grouped.
        assert_eq!(out, vec![0, 2, 1, 3]);
    }
}
