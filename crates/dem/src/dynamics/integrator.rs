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
    omega_full_lanes(q, inv_inertia, l)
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
    rotate_lanes(q, inv_inertia, l, dt, isotropic)
}

/// Four bodies' orientations advanced at once, one per SIMD lane (see [`Rotation4`]).
pub(crate) type Lanes4 = simba::simd::AutoF64x4;

/// [`rotate`] and the body's new world angular velocity ω (rad/s) for four bodies of one kind
/// (all isotropic or none), lane by lane. The lanes run the very code of the one-body functions
/// (nalgebra's generic quaternion arithmetic instantiated on four-lane vectors, whose every
/// operation is the IEEE operation of each lane), so each lane's result is bitwise the one-body
/// result; what changes is that the square roots and divisions of four bodies overlap instead of
/// waiting on each other. Tested against the one-body functions.
pub(crate) struct Rotation4 {
    /// Orientations (in: at the start of the step; out: advanced).
    pub q: [Quat; 4],
    /// Inverse principal moments (1/(kg·m²)).
    pub inv_inertia: [Vec3; 4],
    /// World angular momenta (kg·m²/s).
    pub l: [Vec3; 4],
    /// Out: world angular velocities (rad/s).
    pub w: [Vec3; 4],
}

impl Rotation4 {
    /// Advances the four lanes over `dt` (s).
    #[inline(always)]
    pub(crate) fn run(&mut self, dt: Real, isotropic: bool) {
        use nalgebra::{Quaternion, UnitQuaternion, Vector3};
        let lanes = |f: &dyn Fn(usize) -> Real| Lanes4::from([f(0), f(1), f(2), f(3)]);
        let v3 = |a: &[Vec3; 4]| Vector3::new(lanes(&|k| a[k].x), lanes(&|k| a[k].y), lanes(&|k| a[k].z));
        let q = UnitQuaternion::new_unchecked(Quaternion::new(
            lanes(&|k| self.q[k].w),
            lanes(&|k| self.q[k].i),
            lanes(&|k| self.q[k].j),
            lanes(&|k| self.q[k].k),
        ));
        let inv = v3(&self.inv_inertia);
        let l = v3(&self.l);
        let q_new = rotate_lanes(&q, &inv, &l, Lanes4::splat(dt), isotropic);
        let w = if isotropic { l * inv.x } else { omega_full_lanes(&q_new, &inv, &l) };
        for k in 0..4 {
            let e = |x: Lanes4| x.extract(k);
            self.q[k] = Quat::new_unchecked(Quaternion::new(e(q_new.w), e(q_new.i), e(q_new.j), e(q_new.k)));
            self.w[k] = Vec3::new(e(w.x), e(w.y), e(w.z));
        }
    }
}

use simba::simd::{SimdRealField, SimdValue};

/// [`omega_from_angular_momentum_full`] for any lane type (one body: `Real`; four: [`Lanes4`]).
#[inline(always)]
fn omega_full_lanes<T: SimdRealField + Copy>(
    q: &nalgebra::UnitQuaternion<T>,
    inv_inertia: &nalgebra::Vector3<T>,
    l: &nalgebra::Vector3<T>,
) -> nalgebra::Vector3<T>
where
    T::Element: SimdRealField,
{
    let lb = q.inverse_transform_vector(l);
    q.transform_vector(&lb.component_mul(inv_inertia))
}

/// [`rotate`] for any lane type (one body: `Real`; four: [`Lanes4`]).
#[inline(always)]
fn rotate_lanes<T: SimdRealField + Copy>(
    q: &nalgebra::UnitQuaternion<T>,
    inv_inertia: &nalgebra::Vector3<T>,
    l: &nalgebra::Vector3<T>,
    dt: T,
    isotropic: bool,
) -> nalgebra::UnitQuaternion<T>
where
    T::Element: SimdRealField,
{
    let half = T::splat(nalgebra::convert(0.5));
    if isotropic {
        let w = l * inv_inertia.x;
        return exp_map(&(w * dt)) * q;
    }
    let w0 = omega_full_lanes(q, inv_inertia, l);
    let q_mid = exp_map(&(w0 * (half * dt))) * q;
    let w_mid = omega_full_lanes(&q_mid, inv_inertia, l);
    let q_new = exp_map(&(w_mid * dt)) * q;
    nalgebra::UnitQuaternion::new_normalize(q_new.into_inner())
}

/// Rotation by the rotation vector `v` (rad): normalise(1, v/2), which equals the exact exponential
/// to a relative angle error of |v|²/12 per step (≤ 1e-7 at the rotation rates and steps of DEM),
/// without trigonometric calls.
#[inline(always)]
fn exp_map<T: SimdRealField + Copy>(v: &nalgebra::Vector3<T>) -> nalgebra::UnitQuaternion<T>
where
    T::Element: SimdRealField,
{
    let half = T::splat(nalgebra::convert(0.5));
    nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(T::one(), half * v.x, half * v.y, half * v.z))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Four lanes give each body's one-at-a-time orientation and ω bit for bit, for isotropic and
    /// anisotropic bodies, fast and slow spins.
    #[test]
    fn four_lanes_are_bitwise_one_body_at_a_time() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut v = |s: Real| Vec3::new(rng.random_range(-s..s), rng.random_range(-s..s), rng.random_range(-s..s));
        for round in 0..200 {
            let isotropic = round % 2 == 0;
            let spin = if round % 3 == 0 { 1e-6 } else { 1e-3 };
            let mut r = Rotation4 {
                q: std::array::from_fn(|_| Quat::new_normalize(nalgebra::Quaternion::new(1.0, 0.0, 0.0, 0.0))),
                inv_inertia: [Vec3::zeros(); 4],
                l: [Vec3::zeros(); 4],
                w: [Vec3::zeros(); 4],
            };
            for k in 0..4 {
                let a = v(1.0);
                r.q[k] = Quat::new_normalize(nalgebra::Quaternion::new(a.x + 1.5, a.y, a.z, a.norm()));
                let i = v(1e4).abs() + Vec3::repeat(1e3);
                r.inv_inertia[k] = if isotropic { Vec3::repeat(i.x) } else { i };
                r.l[k] = v(spin);
            }
            let (q0, inv, l) = (r.q, r.inv_inertia, r.l);
            let dt = 4e-5;
            r.run(dt, isotropic);
            for k in 0..4 {
                let q1 = rotate(&q0[k], &inv[k], &l[k], dt, isotropic);
                let w1 = if isotropic { l[k] * inv[k].x } else { omega_from_angular_momentum(&q1, &inv[k], &l[k]) };
                let bits = |q: &Quat| q.coords.map(Real::to_bits);
                assert_eq!(bits(&r.q[k]), bits(&q1), "orientation, round {round}, lane {k}");
                assert_eq!(r.w[k].map(Real::to_bits), w1.map(Real::to_bits), "ω, round {round}, lane {k}");
            }
        }
    }
}
