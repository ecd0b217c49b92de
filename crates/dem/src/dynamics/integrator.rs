//! Time integration of rigid bodies.
//!
//! Translation: velocity Verlet (default; LIGGGHTS `nve/sphere` ordering: half kick, drift, forces at
//! the new positions with the half-step velocities, half kick) or EDEM's first-order symplectic Euler.
//!
//! Rotation: the angular momentum L is integrated in the world frame (torque-free → L is constant
//! exactly), and ω = R I_b⁻¹ Rᵀ L is recomputed from the current orientation, which carries the
//! gyroscopic term ω × (I ω) implicitly. The orientation is advanced with an implicit-midpoint
//! rotation: ω is evaluated at the orientation half a step ahead (one fixed-point pass), which makes
//! the update second order and keeps |L| exact and the kinetic energy bounded without secular drift.

use crate::math::{Quat, Real, Vec3};
use serde::{Deserialize, Serialize};

/// Time integration scheme.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// Second-order velocity Verlet (default): as fast as Euler here, and energy-conserving.
    #[default]
    VelocityVerlet,
    /// EDEM's default first-order (symplectic) Euler: v += a dt, then x += v dt.
    Euler,
}

/// World-frame angular velocity ω = R diag(1/I) Rᵀ L (rad/s) of a body with orientation `q`,
/// inverse principal moments `inv_inertia` (1/(kg·m²)) and world angular momentum `l` (kg·m²/s).
#[inline]
pub fn omega_from_angular_momentum_full(q: &Quat, inv_inertia: &Vec3, l: &Vec3) -> Vec3 {
    let lb = q.inverse_transform_vector(l);
    q.transform_vector(&lb.component_mul(inv_inertia))
}

/// As [`omega_from_angular_momentum_full`], with the isotropic shortcut ω = L / I.
#[inline]
pub fn omega_from_angular_momentum(q: &Quat, inv_inertia: &Vec3, l: &Vec3) -> Vec3 {
    if inv_inertia.x == inv_inertia.y && inv_inertia.y == inv_inertia.z {
        l * inv_inertia.x
    } else {
        omega_from_angular_momentum_full(q, inv_inertia, l)
    }
}

/// Advances the orientation over `dt` (s) at fixed angular momentum `l` with the implicit-midpoint
/// rotation described in the module docs. For an isotropic body ω does not depend on q and a single
/// exact exponential step is taken.
#[inline(always)]
pub(crate) fn rotate(q: &Quat, inv_inertia: &Vec3, l: &Vec3, dt: Real, isotropic: bool) -> Quat {
    if isotropic {
        let w = l * inv_inertia.x;
        return exp_map(&(w * dt)) * q;
    }
    let w0 = omega_from_angular_momentum_full(q, inv_inertia, l);
    let q_mid = exp_map(&(w0 * (0.5 * dt))) * q;
    let w_mid = omega_from_angular_momentum_full(&q_mid, inv_inertia, l);
    let q_new = exp_map(&(w_mid * dt)) * q;
    Quat::new_normalize(q_new.into_inner())
}

/// Rotation by the rotation vector `v` (rad): normalise(1, v/2), which equals the exact exponential
/// to a relative angle error of |v|²/12 per step (≤ 1e-7 at the rotation rates and steps of DEM),
/// without trigonometric calls.
#[inline(always)]
fn exp_map(v: &Vec3) -> Quat {
    Quat::new_normalize(nalgebra::Quaternion::new(1.0, 0.5 * v.x, 0.5 * v.y, 0.5 * v.z))
}
