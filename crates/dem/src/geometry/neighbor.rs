//! Neighbour search: a uniform cell grid (counting sort, O(N)) builds a Verlet half-list of sphere
//! pairs within `r_i + r_j + skin`; the list is rebuilt only when some sphere has moved more than half
//! the skin since the last build, so between rebuilds it still holds every pair that can touch.
//!
//! The list is in compressed-row form: row `i` holds the partners `j > i` in ascending order, so the
//! contact history can be carried over from the previous list by a merge (no hashing), and a
//! transposed order groups, for each sphere, the pairs in which it is the second member (ascending
//! within a group) — the fixed order in which forces are summed, whatever the number of threads.

use crate::math::{Real, Vec3};
use std::ops::Range;

/// A Verlet half-list of sphere pairs in compressed-row form.
#[derive(Clone, Debug, Default)]
pub struct NeighborList {
    /// Row starts: pairs of sphere `i` are `cols[row_start[i]..row_start[i + 1]]` (length N + 1).
    pub row_start: Vec<u32>,
    /// Second sphere `j > i` of each pair.
    pub cols: Vec<u32>,
    /// First sphere of each pair (redundant with `row_start`, kept for direct access).
    pub rows: Vec<u32>,
    /// Transposed starts: the pairs where sphere `s` is second occupy the places
    /// `trans_start[s]..trans_start[s + 1]` of the transposed order.
    pub trans_start: Vec<u32>,
    /// Each pair's place in the transposed order.
    tpos: Transpose,
    /// Sphere positions at the last build (m).
    pub ref_pos: Vec<Vec3>,
    /// Number of builds so far.
    pub builds: u64,
}

/// Per pair, its place in the transposed order (pairs grouped by their second sphere, ascending
/// within a group): a permutation of `0..len`. Only [`NeighborList::assemble`] makes one (by a counting sort, which gives every pair its
/// own position), so code that writes pair results at these positions from several threads may rely on
/// no two pairs sharing one.
#[derive(Clone, Debug, Default)]
pub(crate) struct Transpose(Vec<u32>);

impl Transpose {
    /// The positions, by pair.
    pub(crate) fn positions(&self) -> &[u32] {
        &self.0
    }
}

/// Rows of the half-list for the spheres in `range`: (counts per row, partners).
pub(crate) type RowBlock = (Vec<u32>, Vec<u32>);

/// The cell grid used to build the list.
pub(crate) struct CellGrid {
    dims: [usize; 3],
    cell_start: Vec<u32>,
    sorted: Vec<u32>,
    cell_of: Vec<u32>,
}

impl CellGrid {
    /// Bins the spheres into cubic cells of at least `min_cell` (m). The cell grows if the spheres
    /// spread so far that the grid would have many more cells than spheres (memory stays O(N)).
    pub(crate) fn new(pos: &[Vec3], min_cell: Real) -> Self {
        let n = pos.len();
        let mut lo = Vec3::repeat(Real::INFINITY);
        let mut hi = Vec3::repeat(Real::NEG_INFINITY);
        for p in pos {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        if n == 0 {
            lo = Vec3::zeros();
            hi = Vec3::zeros();
        }
        let ext = hi - lo;
        let max_cells = (8 * n).max(4096) as Real;
        let mut cell = min_cell.max(1e-9);
        let count = |c: Real| ext.iter().map(|e| (e / c).floor() + 1.0).product::<Real>();
        while count(cell) > max_cells {
            cell *= 1.25;
        }
        let dims = [0, 1, 2].map(|k| (ext[k] / cell).floor() as usize + 1);
        let ncell = dims[0] * dims[1] * dims[2];
        let inv_cell = 1.0 / cell;
        let cell_of: Vec<u32> = pos
            .iter()
            .map(|p| {
                let c = (p - lo) * inv_cell;
                let ix = (c.x as usize).min(dims[0] - 1);
                let iy = (c.y as usize).min(dims[1] - 1);
                let iz = (c.z as usize).min(dims[2] - 1);
                ((iz * dims[1] + iy) * dims[0] + ix) as u32
            })
            .collect();
        let mut cell_start = vec![0u32; ncell + 1];
        for &c in &cell_of {
            cell_start[c as usize + 1] += 1;
        }
        for k in 1..=ncell {
            cell_start[k] += cell_start[k - 1];
        }
        let mut fill = cell_start.clone();
        let mut sorted = vec![0u32; n];
        for (i, &c) in cell_of.iter().enumerate() {
            sorted[fill[c as usize] as usize] = i as u32;
            fill[c as usize] += 1;
        }
        Self { dims, cell_start, sorted, cell_of }
    }

    /// Rows of the half-list for spheres in `range`: partners j > i of another body within
    /// r_i + r_j + skin, ascending.
    pub(crate) fn rows(
        &self,
        range: Range<usize>,
        pos: &[Vec3],
        radius: &[Real],
        body: &[u32],
        skin: Real,
    ) -> RowBlock {
        let mut counts = Vec::with_capacity(range.len());
        let mut cols = Vec::with_capacity(range.len() * 8);
        let [dx, dy, dz] = self.dims;
        for i in range {
            let start = cols.len();
            let c = self.cell_of[i] as usize;
            let (cx, cy, cz) = (c % dx, (c / dx) % dy, c / (dx * dy));
            let pi = pos[i];
            let ri = radius[i] + skin;
            let bi = body[i];
            for z in cz.saturating_sub(1)..=(cz + 1).min(dz - 1) {
                for y in cy.saturating_sub(1)..=(cy + 1).min(dy - 1) {
                    let row = (z * dy + y) * dx;
                    let c0 = row + cx.saturating_sub(1);
                    let c1 = row + (cx + 1).min(dx - 1);
                    let s0 = self.cell_start[c0] as usize;
                    let s1 = self.cell_start[c1 + 1] as usize;
                    for &j in &self.sorted[s0..s1] {
                        let ju = j as usize;
                        if ju <= i || body[ju] == bi {
                            continue;
                        }
                        let cut = ri + radius[ju];
                        if (pos[ju] - pi).norm_squared() < cut * cut {
                            cols.push(j);
                        }
                    }
                }
            }
            cols[start..].sort_unstable();
            counts.push((cols.len() - start) as u32);
        }
        (counts, cols)
    }
}

impl NeighborList {
    /// Assembles a list from row blocks given in sphere order.
    pub(crate) fn assemble(blocks: Vec<RowBlock>, pos: &[Vec3], builds: u64) -> Self {
        let n = pos.len();
        let mut row_start = Vec::with_capacity(n + 1);
        row_start.push(0u32);
        let total: usize = blocks.iter().map(|b| b.1.len()).sum();
        let mut cols = Vec::with_capacity(total);
        for (counts, c) in blocks {
            for k in counts {
                let last = *row_start.last().unwrap();
                row_start.push(last + k);
            }
            cols.extend_from_slice(&c);
        }
        debug_assert_eq!(row_start.len(), n + 1);
        let mut rows = vec![0u32; cols.len()];
        for i in 0..n {
            for r in &mut rows[row_start[i] as usize..row_start[i + 1] as usize] {
                *r = i as u32;
            }
        }
        let mut trans_start = vec![0u32; n + 1];
        for &j in &cols {
            trans_start[j as usize + 1] += 1;
        }
        for k in 1..=n {
            trans_start[k] += trans_start[k - 1];
        }
        let mut fill = trans_start.clone();
        let mut tpos = vec![0u32; cols.len()];
        for (k, &j) in cols.iter().enumerate() {
            tpos[k] = fill[j as usize];
            fill[j as usize] += 1;
        }
        Self { row_start, cols, rows, trans_start, tpos: Transpose(tpos), ref_pos: pos.to_vec(), builds }
    }

    /// Each pair's position in the transposed order.
    pub(crate) fn transpose(&self) -> &Transpose {
        &self.tpos
    }

    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.cols.len()
    }

    /// Whether the list is empty.
    pub fn is_empty(&self) -> bool {
        self.cols.is_empty()
    }

    /// Pair range of sphere `i`'s row.
    #[inline]
    pub fn row(&self, i: usize) -> Range<usize> {
        self.row_start[i] as usize..self.row_start[i + 1] as usize
    }

    /// Copies per-pair values of `old` (a list over the same sphere indices) into the pairs of `self`
    /// that also existed in `old`; others get `T::default()`.
    pub(crate) fn transfer<T: Copy + Default>(&self, old: &NeighborList, old_vals: &[T]) -> Vec<T> {
        let mut out = vec![T::default(); self.len()];
        let n_old = old.row_start.len().saturating_sub(1);
        for i in 0..self.row_start.len() - 1 {
            if i >= n_old {
                break;
            }
            let new_r = self.row(i);
            let old_r = old.row(i);
            let (mut a, mut b) = (new_r.start, old_r.start);
            while a < new_r.end && b < old_r.end {
                match self.cols[a].cmp(&old.cols[b]) {
                    std::cmp::Ordering::Less => a += 1,
                    std::cmp::Ordering::Greater => b += 1,
                    std::cmp::Ordering::Equal => {
                        out[a] = old_vals[b];
                        a += 1;
                        b += 1;
                    }
                }
            }
        }
        out
    }

    /// The list after renumbering the spheres (`map[old] = Some(new)`, `None` for a removed sphere;
    /// `n_new` spheres remain). Values move with their pairs; a pair whose order flips (new i > new j)
    /// has its value passed through `flip` (a history seen from the other side).
    pub(crate) fn renumber<T: Copy>(
        &self,
        map: &[Option<u32>],
        n_new: usize,
        vals: &[T],
        flip: impl Fn(T) -> T,
    ) -> (Self, Vec<T>) {
        let mut triples: Vec<(u32, u32, T)> = Vec::with_capacity(self.len());
        for i in 0..self.row_start.len().saturating_sub(1) {
            let Some(a) = map[i] else { continue };
            for k in self.row(i) {
                if let Some(b) = map[self.cols[k] as usize] {
                    triples.push(if a < b { (a, b, vals[k]) } else { (b, a, flip(vals[k])) });
                }
            }
        }
        triples.sort_unstable_by_key(|t| (t.0, t.1));
        let mut counts = vec![0u32; n_new];
        for t in &triples {
            counts[t.0 as usize] += 1;
        }
        let cols = triples.iter().map(|t| t.1).collect();
        let out_vals = triples.iter().map(|t| t.2).collect();
        // A list never built has no reference positions; its owner rebuilds it before use anyway.
        let mut ref_pos = vec![Vec3::zeros(); n_new];
        for (old, new) in map.iter().enumerate() {
            if let (Some(new), Some(p)) = (new, self.ref_pos.get(old)) {
                ref_pos[*new as usize] = *p;
            }
        }
        let mut list = Self::assemble(vec![(counts, cols)], &ref_pos, self.builds);
        list.ref_pos = ref_pos;
        (list, out_vals)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(pos: &[Vec3], radius: &[Real], body: &[u32], skin: Real) -> Vec<(u32, u32)> {
        let mut v = Vec::new();
        for i in 0..pos.len() {
            for j in i + 1..pos.len() {
                let cut = radius[i] + radius[j] + skin;
                if body[i] != body[j] && (pos[i] - pos[j]).norm_squared() < cut * cut {
                    v.push((i as u32, j as u32));
                }
            }
        }
        v
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn grid_finds_exactly_the_brute_force_pairs(
            pts in prop::collection::vec((prop::array::uniform3(-0.3f64..0.3), 0.002f64..0.02, 0u32..40), 1..300),
            skin in 0.0f64..0.01,
            split in 1usize..5,
        ) {
            let pos: Vec<Vec3> = pts.iter().map(|p| Vec3::from(p.0)).collect();
            let radius: Vec<Real> = pts.iter().map(|p| p.1).collect();
            // Some spheres share a body (clumps): those pairs are excluded.
            let body: Vec<u32> = pts.iter().enumerate().map(|(i, p)| if p.2 < 8 { p.2 } else { 100 + i as u32 }).collect();
            let rmax = radius.iter().copied().fold(0.0, Real::max);
            let grid = CellGrid::new(&pos, 2.0 * rmax + skin);
            let n = pos.len();
            let chunk = n.div_ceil(split);
            let blocks: Vec<RowBlock> = (0..n).step_by(chunk).map(|s| grid.rows(s..(s + chunk).min(n), &pos, &radius, &body, skin)).collect();
            let list = NeighborList::assemble(blocks, &pos, 1);
            let got: Vec<(u32, u32)> = (0..n).flat_map(|i| list.row(i).map(move |k| (i as u32, k))).map(|(i, k)| (i, list.cols[k])).collect();
            prop_assert_eq!(got, brute(&pos, &radius, &body, skin));
            // The transposed order gives every pair its own place, within its second sphere's group,
            // in ascending pair order there.
            let places = list.transpose().positions();
            let mut seen = vec![false; places.len()];
            for (k, &p) in places.iter().enumerate() {
                let s = list.cols[k] as usize;
                prop_assert!(!std::mem::replace(&mut seen[p as usize], true));
                prop_assert!(list.trans_start[s] <= p && p < list.trans_start[s + 1]);
                if k > 0 && list.cols[k - 1] as usize == s {
                    prop_assert!(places[k - 1] < p);
                }
            }
        }
    }
}
