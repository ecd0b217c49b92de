//! Triangle meshes as walls: read from binary or ASCII STL, indexed by a uniform grid of triangles,
//! queried for sphere contacts with one contact per flat or edge region.
//!
//! Contact resolution. Every triangle within reach of the sphere gives its closest point p and the
//! normal n = (c − p)/|c − p|. The candidates are taken in order of distance; one is accepted only if
//! its point lies strictly on the sphere's side of the tangent plane of every contact accepted before
//! it, (p − p_a)·n_a > tol. On a flat region tessellated into many triangles all the neighbours' points
//! lie in the first contact's plane, and at a convex edge or vertex shared by several triangles their
//! closest points coincide, so either way one contact remains and the force does not double. In a
//! concave corner (a V or a box corner) the other faces rise towards the sphere and each gives its own
//! contact, as they should. `tol` = 1e-4 of the radius absorbs the single-precision noise of STL files.

use crate::geometry::closest_point_on_triangle;
use crate::math::{Real, Vec3};
use std::path::Path;

/// A rigid triangle mesh in its owner's body frame, with a grid of triangles for queries.
#[derive(Clone, Debug)]
pub struct TriMesh {
    /// Vertex positions (m).
    pub vertices: Vec<Vec3>,
    /// Triangles as vertex indices.
    pub triangles: Vec<[u32; 3]>,
    /// Each triangle's plane: unit normal and offset n·a (m), for a cheap rejection before the
    /// closest-point test.
    planes: Vec<(Vec3, Real)>,
    grid: TriGrid,
}

#[derive(Clone, Debug)]
struct TriGrid {
    origin: Vec3,
    cell: Real,
    dims: [usize; 3],
    starts: Vec<u32>,
    items: Vec<u32>,
}

/// Errors of reading a mesh.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be read or parsed.
    #[error("{path}: cannot read STL: {message}")]
    Read {
        /// File.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The mesh has no usable (non-degenerate) triangle.
    #[error("{0}: mesh has no non-degenerate triangle")]
    Empty(String),
}

/// One mesh contact: point on the surface, unit normal towards the sphere centre, overlap.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshContact {
    /// Contact point on the surface (m, mesh frame).
    pub point: Vec3,
    /// Unit normal from the surface towards the sphere centre (mesh frame).
    pub normal: Vec3,
    /// Overlap (m).
    pub overlap: Real,
}

impl TriMesh {
    /// A mesh from vertices (m) and triangles; degenerate triangles (zero area) are dropped.
    /// Returns `None` if nothing is left.
    pub fn new(vertices: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Option<Self> {
        let triangles: Vec<[u32; 3]> = triangles
            .into_iter()
            .filter(|t| {
                t.iter().all(|&k| (k as usize) < vertices.len()) && {
                    let [a, b, c] = t.map(|k| vertices[k as usize]);
                    (b - a).cross(&(c - a)).norm_squared() > 0.0
                }
            })
            .collect();
        if triangles.is_empty() {
            return None;
        }
        let grid = TriGrid::build(&vertices, &triangles);
        let planes = triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|k| vertices[k as usize]);
                let n = (b - a).cross(&(c - a)).normalize();
                (n, n.dot(&a))
            })
            .collect();
        Some(Self { vertices, triangles, planes, grid })
    }

    /// Reads a binary or ASCII STL file, scaling coordinates by `scale` (e.g. 0.001 for millimetres).
    pub fn from_stl(path: &Path, scale: Real) -> Result<Self, MeshError> {
        let name = path.display().to_string();
        let mut f =
            std::fs::File::open(path).map_err(|e| MeshError::Read { path: name.clone(), message: e.to_string() })?;
        let mesh =
            stl_io::read_stl(&mut f).map_err(|e| MeshError::Read { path: name.clone(), message: e.to_string() })?;
        let vertices: Vec<Vec3> =
            mesh.vertices.iter().map(|v| Vec3::new(v[0] as Real, v[1] as Real, v[2] as Real) * scale).collect();
        if vertices.iter().any(|v| !v.iter().all(|x| x.is_finite())) {
            return Err(MeshError::Read { path: name, message: "non-finite vertex coordinate".into() });
        }
        let tris =
            mesh.faces.iter().map(|f| [f.vertices[0] as u32, f.vertices[1] as u32, f.vertices[2] as u32]).collect();
        Self::new(vertices, tris).ok_or(MeshError::Empty(name))
    }

    /// The closed axis-aligned box between the corners `lo` and `hi` (m) as 12 triangles. `None` when
    /// the box is flat in two or more directions.
    pub fn cuboid(lo: Vec3, hi: Vec3) -> Option<Self> {
        let c = |i: usize| {
            Vec3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            )
        };
        let quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]];
        let t = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
        Self::new((0..8).map(c).collect(), t)
    }

    /// An axis-aligned rectangle in the plane z = `z` split into `nx` × `ny` cells of two triangles.
    pub fn grid_rectangle(min: [Real; 2], max: [Real; 2], z: Real, nx: usize, ny: usize) -> Self {
        let mut v = Vec::new();
        for j in 0..=ny {
            for i in 0..=nx {
                let x = min[0] + (max[0] - min[0]) * i as Real / nx as Real;
                let y = min[1] + (max[1] - min[1]) * j as Real / ny as Real;
                v.push(Vec3::new(x, y, z));
            }
        }
        let mut t = Vec::new();
        let id = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
        for j in 0..ny {
            for i in 0..nx {
                t.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                t.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        Self::new(v, t).expect("rectangle has area")
    }

    /// Contacts of a sphere (centre `c` in the mesh frame, radius `r`, m), appended to `out`.
    /// `scratch` is reused candidate storage.
    pub fn sphere_contacts(&self, c: &Vec3, r: Real, scratch: &mut Vec<(Real, u32, Vec3)>, out: &mut Vec<MeshContact>) {
        self.contacts(c, r, scratch, out, true);
    }

    /// [`TriMesh::sphere_contacts`], with or without the rejection of triangles by their plane.
    #[inline]
    fn contacts(
        &self,
        c: &Vec3,
        r: Real,
        scratch: &mut Vec<(Real, u32, Vec3)>,
        out: &mut Vec<MeshContact>,
        by_plane: bool,
    ) {
        scratch.clear();
        let g = &self.grid;
        let lo = ((c - Vec3::repeat(r) - g.origin) / g.cell).map(|x| x.floor());
        let hi = ((c + Vec3::repeat(r) - g.origin) / g.cell).map(|x| x.floor());
        let clamp = |x: Real, n: usize| -> Option<(usize, usize)> { Some((x.max(0.0) as usize, n)) };
        for k in 0..3 {
            if hi[k] < 0.0 || lo[k] >= g.dims[k] as Real {
                return;
            }
        }
        let (x0, _) = clamp(lo.x, g.dims[0]).unwrap();
        let (y0, _) = clamp(lo.y, g.dims[1]).unwrap();
        let (z0, _) = clamp(lo.z, g.dims[2]).unwrap();
        let x1 = (hi.x as usize).min(g.dims[0] - 1);
        let y1 = (hi.y as usize).min(g.dims[1] - 1);
        let z1 = (hi.z as usize).min(g.dims[2] - 1);
        let r2 = r * r;
        // A triangle whose plane is farther than r cannot be touched. The margin (1e-12 m and 1e-9 r)
        // is many orders above the rounding of either test, so no triangle the exact test would keep
        // is dropped here: the contacts are the same bits as without this shortcut.
        let reach = r + 1e-9 * r + 1e-12;
        for iz in z0..=z1 {
            for iy in y0..=y1 {
                for ix in x0..=x1 {
                    let cell = (iz * g.dims[1] + iy) * g.dims[0] + ix;
                    for &t in &g.items[g.starts[cell] as usize..g.starts[cell + 1] as usize] {
                        let (n, off) = &self.planes[t as usize];
                        if by_plane && (n.dot(c) - off).abs() > reach {
                            continue;
                        }
                        let [a, b, cc] = self.triangles[t as usize].map(|k| self.vertices[k as usize]);
                        let p = closest_point_on_triangle(c, &a, &b, &cc);
                        let d2 = (c - p).norm_squared();
                        if d2 < r2 {
                            scratch.push((d2, t, p));
                        }
                    }
                }
            }
        }
        if scratch.is_empty() {
            return;
        }
        scratch.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        scratch.dedup_by_key(|e| e.1);
        let tol = 1e-4 * r;
        let first = out.len();
        for &(d2, t, p) in scratch.iter() {
            let d = d2.sqrt();
            let normal = if d > 1e-12 * r {
                (c - p) / d
            } else {
                let [a, b, cc] = self.triangles[t as usize].map(|k| self.vertices[k as usize]);
                (b - a).cross(&(cc - a)).normalize()
            };
            let shadowed = out[first..].iter().any(|a| (p - a.point).dot(&a.normal) <= tol);
            if !shadowed {
                out.push(MeshContact { point: p, normal, overlap: r - d });
            }
        }
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.triangles.len()
    }

    /// Whether the mesh is empty (never true for a built mesh).
    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }
}

impl TriGrid {
    fn build(vertices: &[Vec3], triangles: &[[u32; 3]]) -> Self {
        let mut lo = Vec3::repeat(Real::INFINITY);
        let mut hi = Vec3::repeat(Real::NEG_INFINITY);
        for v in vertices {
            lo = lo.inf(v);
            hi = hi.sup(v);
        }
        let diag = (hi - lo).norm().max(1e-9);
        let mean_edge: Real = triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|k| vertices[k as usize]);
                ((b - a).norm() + (c - b).norm() + (a - c).norm()) / 3.0
            })
            .sum::<Real>()
            / triangles.len() as Real;
        let cell = mean_edge.max(diag / 128.0);
        let origin = lo - Vec3::repeat(0.5 * cell);
        let dims = [0, 1, 2].map(|k| (((hi[k] - origin[k]) / cell).floor() as usize + 1).max(1));
        let ncell = dims[0] * dims[1] * dims[2];
        let cell_range = |t: &[u32; 3]| {
            let [a, b, c] = t.map(|k| vertices[k as usize]);
            let tlo = a.inf(&b).inf(&c);
            let thi = a.sup(&b).sup(&c);
            let l = [0, 1, 2].map(|k| (((tlo[k] - origin[k]) / cell).floor() as usize).min(dims[k] - 1));
            let h = [0, 1, 2].map(|k| (((thi[k] - origin[k]) / cell).floor() as usize).min(dims[k] - 1));
            (l, h)
        };
        let mut counts = vec![0u32; ncell + 1];
        for t in triangles {
            let (l, h) = cell_range(t);
            for z in l[2]..=h[2] {
                for y in l[1]..=h[1] {
                    for x in l[0]..=h[0] {
                        counts[(z * dims[1] + y) * dims[0] + x + 1] += 1;
                    }
                }
            }
        }
        for k in 1..=ncell {
            counts[k] += counts[k - 1];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; counts[ncell] as usize];
        for (ti, t) in triangles.iter().enumerate() {
            let (l, h) = cell_range(t);
            for z in l[2]..=h[2] {
                for y in l[1]..=h[1] {
                    for x in l[0]..=h[0] {
                        let c = (z * dims[1] + y) * dims[0] + x;
                        items[fill[c] as usize] = ti as u32;
                        fill[c] += 1;
                    }
                }
            }
        }
        Self { origin, cell, dims, starts: counts, items }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The rejection of triangles by their plane changes no contact: a rake-bar-like box, spheres all
    /// around it (faces, edges, corners, and grazing within 1e-13 r of touching), the same bits with and
    /// without it.
    #[test]
    fn plane_rejection_keeps_every_contact() {
        let (hx, hy, hz) = (0.06, 0.0175, 0.005);
        let m = TriMesh::cuboid(Vec3::new(-hx, -hy, -hz), Vec3::new(hx, hy, hz)).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let r = 0.0125;
        let (mut s, mut a, mut b) = (Vec::new(), Vec::new(), Vec::new());
        let mut touching = 0;
        for k in 0..20_000 {
            let mut c = Vec3::new(
                rng.random_range(-hx - r..hx + r),
                rng.random_range(-hy - r..hy + r),
                rng.random_range(-hz - r..hz + r),
            );
            if k % 4 == 0 {
                // Grazing the top face: distance r (1 ± 1e-13).
                c.z = hz + r * (1.0 + rng.random_range(-1e-13..1e-13));
            }
            a.clear();
            b.clear();
            m.contacts(&c, r, &mut s, &mut a, true);
            m.contacts(&c, r, &mut s, &mut b, false);
            let bits = |o: &[MeshContact]| -> Vec<[u64; 7]> {
                o.iter()
                    .map(|x| {
                        let (p, n) = (x.point, x.normal);
                        [p.x, p.y, p.z, n.x, n.y, n.z, x.overlap].map(Real::to_bits)
                    })
                    .collect()
            };
            assert_eq!(bits(&a), bits(&b), "sphere at {c:?}");
            touching += !a.is_empty() as usize;
        }
        assert!(touching > 1000, "{touching} of 20000 queries touch");
    }

    #[test]
    fn sphere_on_fine_flat_mesh_has_one_contact() {
        let m = TriMesh::grid_rectangle([-0.1, -0.1], [0.1, 0.1], 0.0, 40, 40);
        let mut s = Vec::new();
        for (x, y) in [(0.0, 0.0), (0.0025, 0.0025), (0.00123, 0.0041), (0.005, 0.0)] {
            let mut out = Vec::new();
            m.sphere_contacts(&Vec3::new(x, y, 0.009), 0.01, &mut s, &mut out);
            assert_eq!(out.len(), 1, "at ({x}, {y}): {out:?}");
            assert!((out[0].overlap - 0.001).abs() < 1e-12);
            assert!((out[0].normal - Vec3::z()).norm() < 1e-9);
        }
    }

    #[test]
    fn concave_corner_gives_two_contacts_convex_edge_one() {
        // Floor z = 0 (x < 0.1) and a wall x = 0.1 going up: concave corner.
        let v = vec![
            Vec3::new(-0.1, -0.1, 0.0),
            Vec3::new(0.1, -0.1, 0.0),
            Vec3::new(0.1, 0.1, 0.0),
            Vec3::new(-0.1, 0.1, 0.0),
            Vec3::new(0.1, -0.1, 0.2),
            Vec3::new(0.1, 0.1, 0.2),
        ];
        let t = vec![[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]];
        let m = TriMesh::new(v, t).unwrap();
        let mut s = Vec::new();
        let mut out = Vec::new();
        m.sphere_contacts(&Vec3::new(0.091, 0.0, 0.009), 0.01, &mut s, &mut out);
        assert_eq!(out.len(), 2);
        // Convex ridge: roof of two faces meeting at x = 0, sphere right above the ridge.
        let v = vec![
            Vec3::new(-0.1, -0.1, -0.05),
            Vec3::new(0.0, -0.1, 0.0),
            Vec3::new(0.0, 0.1, 0.0),
            Vec3::new(-0.1, 0.1, -0.05),
            Vec3::new(0.1, -0.1, -0.05),
            Vec3::new(0.1, 0.1, -0.05),
        ];
        let t = vec![[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]];
        let m = TriMesh::new(v, t).unwrap();
        out.clear();
        m.sphere_contacts(&Vec3::new(0.0, 0.0, 0.009), 0.01, &mut s, &mut out);
        assert_eq!(out.len(), 1, "{out:?}");
        assert!((out[0].overlap - 0.001).abs() < 1e-12);
    }
}
