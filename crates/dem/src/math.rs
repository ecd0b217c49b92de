//! Scalar and vector types of the engine, named once so that a later `f32` build is one switch.

/// The engine's floating-point scalar (SI units throughout).
pub type Real = f64;
/// A 3-vector in metres, metres per second, newtons… depending on context.
pub type Vec3 = nalgebra::Vector3<Real>;
/// A 3×3 matrix (inertia tensors in kg·m², rotation matrices).
pub type Mat3 = nalgebra::Matrix3<Real>;
/// A unit quaternion: the orientation of a body (body frame → world frame).
pub type Quat = nalgebra::UnitQuaternion<Real>;

/// π as the engine's scalar.
pub const PI: Real = std::f64::consts::PI;

/// An axis-aligned box, corners in metres.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Aabb {
    /// Lower corner (m).
    pub min: [Real; 3],
    /// Upper corner (m).
    pub max: [Real; 3],
}

impl Aabb {
    /// Box from two corners (m).
    pub fn new(min: Vec3, max: Vec3) -> Self {
        Self { min: [min.x, min.y, min.z], max: [max.x, max.y, max.z] }
    }

    /// Lower corner as a vector (m).
    pub fn lo(&self) -> Vec3 {
        Vec3::from(self.min)
    }

    /// Upper corner as a vector (m).
    pub fn hi(&self) -> Vec3 {
        Vec3::from(self.max)
    }

    /// Whether the point lies inside or on the boundary.
    pub fn contains(&self, p: &Vec3) -> bool {
        (0..3).all(|k| p[k] >= self.min[k] && p[k] <= self.max[k])
    }

    /// Whether the box has positive extent along every axis.
    pub fn is_valid(&self) -> bool {
        (0..3).all(|k| self.max[k] > self.min[k] && self.min[k].is_finite() && self.max[k].is_finite())
    }
}
