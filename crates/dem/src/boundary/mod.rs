//! Boundaries: walls (planes, cylinders, triangle meshes) owned by kinematic bodies.

mod kinematic;
mod mesh;

pub use kinematic::{KinematicBody, KinematicId, Motion};
pub use mesh::{MeshContact, MeshError, TriMesh};

use crate::material::MaterialId;
use crate::math::{Quat, Real, Vec3};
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
    /// A rigid triangle mesh.
    Mesh(Arc<TriMesh>),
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

impl Wall {
    /// Contacts of a sphere (world centre `c`, radius `r`) with this wall, given its owner's pose.
    pub(crate) fn sphere_contacts(
        &self,
        pose: &Pose,
        c: &Vec3,
        r: Real,
        scratch: &mut Vec<(Real, u32, Vec3)>,
        mesh_out: &mut Vec<MeshContact>,
        out: &mut Vec<WallHit>,
    ) {
        let local = pose.orientation.inverse_transform_vector(&(c - pose.position));
        match &self.shape {
            WallShape::Plane { point, normal } => {
                let d = (local - point).dot(normal);
                if d < r && d > -r {
                    let n = pose.orientation.transform_vector(normal);
                    out.push(WallHit {
                        point: c - n * d,
                        normal: n,
                        overlap: r - d,
                    });
                }
            }
            WallShape::Cylinder {
                point,
                axis,
                radius,
                inside,
                extent,
            } => {
                let rel = local - point;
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
                let (d, n_local) = if *inside { (radius - rho, -u) } else { (rho - radius, u) };
                if d < r && d > -r {
                    let n = pose.orientation.transform_vector(&n_local);
                    out.push(WallHit {
                        point: c - n * d,
                        normal: n,
                        overlap: r - d,
                    });
                }
            }
            WallShape::Mesh(m) => {
                mesh_out.clear();
                m.sphere_contacts(&local, r, scratch, mesh_out);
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

    /// Signed clearance of a sphere from this wall (m): negative when it overlaps; `INFINITY` when out
    /// of reach. Used by particle factories to insert without overlap.
    pub(crate) fn clearance(&self, pose: &Pose, c: &Vec3, r: Real) -> Real {
        let mut scratch = Vec::new();
        let mut mesh_out = Vec::new();
        let mut out = Vec::new();
        self.sphere_contacts(pose, c, r, &mut scratch, &mut mesh_out, &mut out);
        out.iter().map(|h| -h.overlap).fold(Real::INFINITY, Real::min)
    }
}
