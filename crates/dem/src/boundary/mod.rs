//! Boundaries: walls (planes, cylinders, cuboids and rectangles, triangle meshes) owned by kinematic
//! bodies.

mod kinematic;
mod mesh;

pub use kinematic::{KinematicBody, KinematicId, Motion};
pub use mesh::{MeshContact, MeshError, TriMesh};

use crate::material::MaterialId;
use crate::math::{Mat3, Quat, Real, Vec3};
use std::sync::Arc;

/// Index of a wall in the world.
pub type WallId = usize;

/// Shape of a wall, in its owner's body frame.
#[derive(Clone, Debug)]
pub enum WallShape {
    /// Infinite plane through `point` (m) with unit `normal` pointing into the domain; spheres
    /// interact on the normal side.
    Plane {
        /// A point of the plane (m).
        point: Vec3,
        /// Unit normal into the domain.
        normal: Vec3,
    },
    /// Circular cylinder about the axis through `point` along `axis`, radius `radius` (m); with
    /// `inside` the spheres are contained within it, otherwise kept outside. `extent` limits it
    /// axially to [a, b] (m, measured along the axis from `point`); `None` is infinite.
    Cylinder {
        /// A point on the axis (m).
        point: Vec3,
        /// Unit axis direction.
        axis: Vec3,
        /// Radius (m).
        radius: Real,
        /// Contain (true) or exclude (false) the spheres.
        inside: bool,
        /// Axial extent [a, b] (m) or infinite.
        extent: Option<[Real; 2]>,
    },
    /// A solid rectangular box (cuboid) centred at `centre` (m) with its edges along the axes of
    /// `orientation` and half side lengths `half_extents` (m, each ≥ 0). A zero half-extent makes it a
    /// double-sided rectangle ([`WallShape::rectangle`]). Convex, so a sphere has at most one contact,
    /// on the closest face, edge or corner; a sphere whose centre is inside is pushed out through the
    /// nearest face. The same contacts as the box's triangle mesh gives (tested) at a fraction of the
    /// query's cost: a rake bar or a plate needs no mesh.
    Cuboid {
        /// Centre (m).
        centre: Vec3,
        /// Orientation of the box's axes.
        orientation: Quat,
        /// Half side lengths along the box's axes (m), each ≥ 0.
        half_extents: Vec3,
    },
    /// A rigid triangle mesh.
    Mesh(Arc<TriMesh>),
}

impl WallShape {
    /// The axis-aligned solid box between the corners `lo` and `hi` (m).
    pub fn cuboid(lo: Vec3, hi: Vec3) -> Self {
        WallShape::Cuboid {
            centre: (lo + hi) * 0.5,
            orientation: Quat::identity(),
            half_extents: (hi - lo).abs() * 0.5,
        }
    }

    /// The double-sided rectangle with corner `corner` and perpendicular edges `e1`, `e2` (m): the
    /// points corner + a e1 + b e2, 0 ≤ a, b ≤ 1. `None` when an edge has no length or the edges are
    /// not perpendicular (|cos| > 1e-9).
    pub fn rectangle(corner: Vec3, e1: Vec3, e2: Vec3) -> Option<Self> {
        let (l1, l2) = (e1.norm(), e2.norm());
        if !(l1 > 0.0 && l2 > 0.0) || (e1.dot(&e2) / (l1 * l2)).abs() > 1e-9 {
            return None;
        }
        let (a, b) = (e1 / l1, e2 / l2);
        // Exactly perpendicular unit axes (Gram–Schmidt of the second) and their right-handed normal.
        let b = (b - a * a.dot(&b)).normalize();
        let rot = nalgebra::Rotation3::from_matrix_unchecked(Mat3::from_columns(&[a, b, a.cross(&b)]));
        Some(WallShape::Cuboid {
            centre: corner + (e1 + e2) * 0.5,
            orientation: Quat::from_rotation_matrix(&rot),
            half_extents: Vec3::new(0.5 * l1, 0.5 * l2, 0.0),
        })
    }
}

/// A wall: a shape, its material and the kinematic body that carries it.
#[derive(Clone, Debug)]
pub struct Wall {
    /// Name for reports.
    pub name: String,
    /// Shape in the owner's body frame.
    pub shape: WallShape,
    /// Material id.
    pub material: MaterialId,
    /// Owning kinematic body.
    pub body: KinematicId,
}

/// A sphere–wall contact found by [`Wall::sphere_contacts`], in the world frame.
#[derive(Clone, Copy, Debug)]
pub(crate) struct WallHit {
    pub point: Vec3,
    pub normal: Vec3,
    pub overlap: Real,
}

/// World-frame pose of the wall's owner, cached per step.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Pose {
    pub position: Vec3,
    pub orientation: Quat,
}

/// A wall in the world frame for one step: analytic shapes transformed once, meshes queried in
/// their own frame.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Prepared<'a> {
    Plane {
        point: Vec3,
        normal: Vec3,
    },
    Cylinder {
        point: Vec3,
        axis: Vec3,
        radius: Real,
        inside: bool,
        extent: Option<[Real; 2]>,
    },
    /// `rot`: world from box axes (columns are the box's axes in the world frame).
    Cuboid {
        centre: Vec3,
        rot: Mat3,
        half: Vec3,
    },
    Mesh {
        mesh: &'a TriMesh,
        pose: Pose,
    },
}

impl Wall {
    /// The wall in the world frame at the owner's pose.
    pub(crate) fn prepare(&self, pose: &Pose) -> Prepared<'_> {
        match &self.shape {
            WallShape::Plane { point, normal } => Prepared::Plane {
                point: pose.position + pose.orientation.transform_vector(point),
                normal: pose.orientation.transform_vector(normal),
            },
            WallShape::Cylinder { point, axis, radius, inside, extent } => Prepared::Cylinder {
                point: pose.position + pose.orientation.transform_vector(point),
                axis: pose.orientation.transform_vector(axis),
                radius: *radius,
                inside: *inside,
                extent: *extent,
            },
            WallShape::Cuboid { centre, orientation, half_extents } => Prepared::Cuboid {
                centre: pose.position + pose.orientation.transform_vector(centre),
                rot: (pose.orientation * orientation).to_rotation_matrix().into_inner(),
                half: *half_extents,
            },
            WallShape::Mesh(m) => Prepared::Mesh { mesh: m, pose: *pose },
        }
    }

    /// Largest distance (m) of any point of the shape from its owner's reference point; infinite for
    /// unbounded shapes (planes, cylinders without an extent). Bounds how far the wall's points move
    /// when the owner moves, so that the walls of moving bodies need not be tested against every sphere.
    pub(crate) fn reach_m(&self) -> Real {
        match &self.shape {
            WallShape::Plane { .. } | WallShape::Cylinder { extent: None, .. } => Real::INFINITY,
            WallShape::Cylinder { point, radius, extent: Some([a, b]), .. } => {
                point.norm() + (radius * radius + a.abs().max(b.abs()).powi(2)).sqrt()
            }
            WallShape::Cuboid { centre, half_extents, .. } => centre.norm() + half_extents.norm(),
            WallShape::Mesh(m) => m.vertices.iter().map(|v| v.norm()).fold(0.0, Real::max),
        }
    }

    /// Signed clearance of a sphere from this wall (m): negative when it overlaps; `INFINITY` when out
    /// of reach. Used by particle factories to insert without overlap.
    pub(crate) fn clearance(&self, pose: &Pose, c: &Vec3, r: Real) -> Real {
        let mut scratch = Vec::new();
        let mut mesh_out = Vec::new();
        let mut out = Vec::new();
        self.prepare(pose).sphere_contacts(c, r, &mut scratch, &mut mesh_out, &mut out);
        out.iter().map(|h| -h.overlap).fold(Real::INFINITY, Real::min)
    }
}

/// The contact of a sphere (world centre `c`, radius `r`, m) with the plane through `point` with unit
/// `normal` (both sides of it), if they touch.
#[inline(always)]
pub(crate) fn plane_contact(point: &Vec3, normal: &Vec3, c: &Vec3, r: Real) -> Option<WallHit> {
    let d = (c - point).dot(normal);
    (d < r && d > -r).then(|| WallHit { point: c - normal * d, normal: *normal, overlap: r - d })
}

impl Prepared<'_> {
    /// Contacts of a sphere (world centre `c`, radius `r`, m), appended to `out`.
    #[inline]
    pub(crate) fn sphere_contacts(
        &self,
        c: &Vec3,
        r: Real,
        scratch: &mut Vec<(Real, u32, Vec3)>,
        mesh_out: &mut Vec<MeshContact>,
        out: &mut Vec<WallHit>,
    ) {
        match self {
            Prepared::Plane { point, normal } => out.extend(plane_contact(point, normal, c, r)),
            Prepared::Cylinder { point, axis, radius, inside, extent } => {
                let rel = c - point;
                let h = rel.dot(axis);
                if let Some([a, b]) = extent
                    && (h < *a || h > *b)
                {
                    return;
                }
                let radial = rel - axis * h;
                let rho = radial.norm();
                if rho < 1e-15 {
                    return;
                }
                let u = radial / rho;
                let (d, n) = if *inside { (radius - rho, -u) } else { (rho - radius, u) };
                if d < r && d > -r {
                    out.push(WallHit { point: c - n * d, normal: n, overlap: r - d });
                }
            }
            Prepared::Cuboid { centre, rot, half } => {
                let local = rot.tr_mul(&(c - centre));
                let q = local.zip_map(half, |x, h| x.clamp(-h, h));
                let gap = local - q;
                let d2 = gap.norm_squared();
                let eps = 1e-12 * r;
                if d2 > eps * eps {
                    // Outside: the closest point of a face, an edge or a corner.
                    if d2 < r * r {
                        let d = d2.sqrt();
                        out.push(WallHit { point: centre + rot * q, normal: rot * (gap / d), overlap: r - d });
                    }
                } else {
                    // Inside or on the surface: out through the nearest face (lowest axis on a tie).
                    let depth = half - local.abs();
                    let k = depth.imin();
                    if depth[k] < r {
                        let sign = if local[k] >= 0.0 { 1.0 } else { -1.0 };
                        let mut p = local;
                        p[k] = sign * half[k];
                        let mut n = Vec3::zeros();
                        n[k] = sign;
                        out.push(WallHit { point: centre + rot * p, normal: rot * n, overlap: r + depth[k] });
                    }
                }
            }
            Prepared::Mesh { mesh, pose } => {
                let local = pose.orientation.inverse_transform_vector(&(c - pose.position));
                mesh_out.clear();
                mesh.sphere_contacts(&local, r, scratch, mesh_out);
                for mc in mesh_out.iter() {
                    out.push(WallHit {
                        point: pose.position + pose.orientation.transform_vector(&mc.point),
                        normal: pose.orientation.transform_vector(&mc.normal),
                        overlap: mc.overlap,
                    });
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn contacts(p: &Prepared<'_>, c: &Vec3, r: Real) -> Vec<WallHit> {
        let (mut s, mut m, mut out) = (Vec::new(), Vec::new(), Vec::new());
        p.sphere_contacts(c, r, &mut s, &mut m, &mut out);
        out
    }

    fn wall(shape: WallShape) -> Wall {
        Wall { name: "test".into(), shape, material: Default::default(), body: 0 }
    }

    fn close(a: &WallHit, b: &WallHit, r: Real) -> bool {
        (a.point - b.point).norm() < 1e-12 * r
            && (a.normal - b.normal).norm() < 1e-9
            && (a.overlap - b.overlap).abs() < 1e-12 * r
    }

    /// A cuboid on a moved and turned owner gives, for every sphere whose centre is outside it, the
    /// contact its 12-triangle mesh gives (faces, edges, corners; the same count, point, normal and
    /// overlap to rounding), and a sphere whose centre is inside is pushed out through the nearest face
    /// (where the double-sided mesh would push it further in).
    #[test]
    fn cuboid_gives_the_contacts_of_its_mesh() {
        let (lo, hi) = (Vec3::new(-0.06, -0.01, 0.0), Vec3::new(0.06, 0.0, 0.035));
        let centre = Vec3::new(0.01, 0.02, 0.03);
        let orientation = Quat::from_euler_angles(0.3, -0.2, 0.7);
        let boxed = wall(WallShape::Cuboid { centre, orientation, half_extents: (hi - lo) * 0.5 });
        let mesh = TriMesh::cuboid(lo - (lo + hi) * 0.5, hi - (lo + hi) * 0.5).unwrap();
        // The mesh's owner carries the box's own offset and turn.
        let pose = Pose { position: Vec3::new(0.5, -0.1, 0.2), orientation: Quat::from_euler_angles(-0.4, 0.1, 1.2) };
        let mesh_pose = Pose {
            position: pose.position + pose.orientation.transform_vector(&centre),
            orientation: pose.orientation * orientation,
        };
        let meshed = wall(WallShape::Mesh(Arc::new(mesh)));
        let (pb, pm) = (boxed.prepare(&pose), meshed.prepare(&mesh_pose));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let r = 0.0125;
        let (mut touching, mut inside) = (0, 0);
        for _ in 0..20_000 {
            let local = Vec3::new(
                rng.random_range(lo.x - r..hi.x + r),
                rng.random_range(lo.y - r..hi.y + r),
                rng.random_range(lo.z - r..hi.z + r),
            ) - (lo + hi) * 0.5;
            let c = mesh_pose.position + mesh_pose.orientation.transform_vector(&local);
            let (a, b) = (contacts(&pb, &c, r), contacts(&pm, &c, r));
            let h = (hi - lo) * 0.5;
            let depth = (h - local.abs()).min();
            if depth > 0.0 {
                inside += 1;
                if depth < r {
                    assert_eq!(a.len(), 1, "{local:?}");
                    let out = mesh_pose.orientation.inverse_transform_vector(&a[0].normal);
                    let k = (h - local.abs()).imin();
                    assert!((out[k] - local[k].signum()).abs() < 1e-12, "{local:?} {out:?}");
                    assert!((a[0].overlap - (r + depth)).abs() < 1e-12, "{local:?}");
                } else {
                    assert!(a.is_empty());
                }
                continue;
            }
            assert_eq!(a.len(), b.len(), "{local:?}: {a:?} vs {b:?}");
            assert!(a.len() <= 1);
            if let (Some(x), Some(y)) = (a.first(), b.first()) {
                assert!(close(x, y, r), "{local:?}: {x:?} vs {y:?}");
                touching += 1;
            }
        }
        assert!(touching > 5000 && inside > 1000, "{touching} touching, {inside} inside");
    }

    /// A rectangle is the two-triangle quad on both sides; edges that are not perpendicular or have
    /// no length are refused.
    #[test]
    fn rectangle_is_the_double_sided_quad() {
        let (corner, e1, e2) = (Vec3::new(0.1, 0.2, -0.3), Vec3::new(0.3, 0.4, 0.0), Vec3::new(0.0, 0.0, 0.2));
        let rect = wall(WallShape::rectangle(corner, e1, e2).unwrap());
        let v = vec![corner, corner + e1, corner + e1 + e2, corner + e2];
        let quad = wall(WallShape::Mesh(Arc::new(TriMesh::new(v, vec![[0, 1, 2], [0, 2, 3]]).unwrap())));
        let pose = Pose { position: Vec3::new(1.0, 2.0, 3.0), orientation: Quat::from_euler_angles(0.2, 0.5, -0.3) };
        let (pr, pq) = (rect.prepare(&pose), quad.prepare(&pose));
        let n = e1.cross(&e2).normalize();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let r = 0.02;
        let mut touching = 0;
        for _ in 0..20_000 {
            let (a, b, z) = (rng.random_range(-0.1..1.1), rng.random_range(-0.1..1.1), rng.random_range(-r..r));
            let local = corner + e1 * a + e2 * b + n * z;
            let c = pose.position + pose.orientation.transform_vector(&local);
            let (x, y) = (contacts(&pr, &c, r), contacts(&pq, &c, r));
            assert_eq!(x.len(), y.len(), "{a} {b} {z}");
            if let (Some(x), Some(y)) = (x.first(), y.first()) {
                // Exactly in the plane the normal's side is a convention: compare away from it.
                if z.abs() > 1e-9 {
                    assert!(close(x, y, r), "{a} {b} {z}: {x:?} vs {y:?}");
                }
                touching += 1;
            }
        }
        assert!(touching > 10_000, "{touching}");
        assert!(WallShape::rectangle(corner, e1, e1 + e2 * 0.01).is_none());
        assert!(WallShape::rectangle(corner, Vec3::zeros(), e2).is_none());
    }
}
