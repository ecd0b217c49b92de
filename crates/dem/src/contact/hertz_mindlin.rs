//! Hertz–Mindlin (no slip), exactly as EDEM defines it (and LIGGGHTS `model hertz tangential history`):
//!
//! ```text
//! F_n  = 4/3 E* √R* δ^{3/2}            S_n = 2 E* √(R* δ)
//! F_nd = −2 √(5/6) β √(S_n m*) v_n
//! S_t  = 8 G* √(R* δ)                   F_t = −S_t ξ,   F_td = −2 √(5/6) β √(S_t m*) v_t
//! |F_t| ≤ μs |F_n|
//! ```
//!
//! Coulomb cap semantics. LIGGGHTS (`tangential_model_history`) caps the spring: when |S_t ξ| exceeds
//! μs |F_n|, ξ is scaled back so that |S_t ξ| = μs |F_n| and the force is that capped spring alone, no
//! damping while sliding. We do exactly that, and in addition never let the total (spring + damping)
//! exceed μs |F_n| below the spring cap, where LIGGGHTS adds the damping unchecked: with e = 0.5 that
//! unchecked damping raises the friction impulse by ~17 % in Chung & Ooi test 6. The other variant
//! the spec names (cap spring + damping and back-solve ξ = −(F_t + γ_t v_t)/S_t, as DEM-Engine and
//! LAMMPS do) was tried and rejected: while S_t grows at the start of a contact the back-solved ξ
//! makes a sliding contact stick for a while, halving the slip reduction in test 6.
//!
//! ξ integrates the tangential relative velocity of the contact point, and before each increment is
//! projected onto the current tangent plane and rescaled to keep its length (a rotation of the
//! history with the contact frame).

use crate::material::{ContactOptions, PairConstants, RollingModel};
use crate::math::{Real, Vec3};

/// Tangential and rolling history of one contact, carried from step to step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactHistory {
    /// Accumulated tangential displacement ξ (m).
    pub xi: Vec3,
    /// Accumulated elastic rolling torque of the epsd model (N·m); zero for other models.
    pub roll: Vec3,
}

/// Geometry and kinematics of one contact, as seen from body i.
#[derive(Clone, Copy, Debug)]
pub struct ContactInput {
    /// Unit normal pointing from j (or the wall) towards i.
    pub normal: Vec3,
    /// Overlap δ > 0 (m).
    pub overlap: Real,
    /// Effective radius R* (m).
    pub r_eff: Real,
    /// Effective mass m* (kg).
    pub m_eff: Real,
    /// Velocity of i's material point at the contact minus j's (m/s).
    pub v_rel: Vec3,
    /// Angular velocity of body i (rad/s).
    pub omega_i: Vec3,
    /// Angular velocity of body j (rad/s); zero for a wall that does not rotate.
    pub omega_j: Vec3,
    /// Distance from the contact point to body i's centre of mass (m) (type-A rolling arm).
    pub arm_i: Real,
    /// Distance from the contact point to body j's centre of mass (m); unused for walls.
    pub arm_j: Real,
}

/// Result of one contact evaluation.
#[derive(Clone, Copy, Debug, Default)]
pub struct ContactOutput {
    /// Total contact force on i (N); j receives the opposite.
    pub force: Vec3,
    /// Normal force magnitude F_n (N, signed: negative in the attractive tail when not clamped).
    pub normal_force: Real,
    /// Rolling-resistance torque on i (N·m), in addition to the moment of `force`.
    pub roll_torque_i: Vec3,
    /// Rolling-resistance torque on j (N·m).
    pub roll_torque_j: Vec3,
    /// Whether the contact slid (Coulomb cap active) this step.
    pub sliding: bool,
}

/// Rotates a history vector onto the tangent plane of normal `n`, keeping its length.
#[inline]
fn onto_tangent_plane(v: Vec3, n: &Vec3) -> Vec3 {
    let vn = n.dot(&v);
    let p = v - n * vn;
    let len0_sq = v.norm_squared();
    // The length lost by projecting is (v·n)²/(2|v|²) relatively; below 1e-8 of |v|² (a turn of the
    // contact frame under 1e-4 rad in one step, i.e. nearly always) it is ≤ 5e-9 and the exact
    // rescale — a division and a square root on the kernel's critical path — is skipped.
    if vn * vn <= 1e-8 * len0_sq {
        return p;
    }
    let len1_sq = p.norm_squared();
    if len1_sq > 0.0 { p * (len0_sq / len1_sq).sqrt() } else { p }
}

/// Evaluates one contact and advances its history by `dt` (s).
#[inline(always)]
pub fn hertz_mindlin(
    c: &ContactInput,
    k: &PairConstants,
    opts: &ContactOptions,
    hist: &mut ContactHistory,
    dt: Real,
) -> ContactOutput {
    let n = c.normal;
    let sqrt_rd = (c.r_eff * c.overlap).sqrt();
    let s_n = 2.0 * k.e_star * sqrt_rd;
    // 4/3 E* √R* δ^{3/2} = (2/3) S_n δ
    let fn_elastic = (2.0 / 3.0) * s_n * c.overlap;
    let vn = c.v_rel.dot(&n);
    let gamma_n = k.damping * (s_n * c.m_eff).sqrt();
    let mut fn_total = fn_elastic - gamma_n * vn;
    if opts.clamp_normal_force && fn_total < 0.0 {
        fn_total = 0.0;
    }

    // Tangential: rotate the history onto the current tangent plane, keep its length, integrate v_t.
    let vt = c.v_rel - n * vn;
    let mut xi = onto_tangent_plane(hist.xi, &n);
    xi += vt * dt;
    let s_t = 8.0 * k.g_star * sqrt_rd;
    let f_spring = xi * (-s_t);
    let f_limit = k.mu_s * fn_total.abs();
    let spring_sq = f_spring.norm_squared();
    let lim_sq = f_limit * f_limit;
    let (ft, sliding) = if spring_sq > lim_sq {
        let ratio = f_limit / spring_sq.sqrt();
        xi *= ratio;
        (f_spring * ratio, true)
    } else {
        // γ_t = −2√(5/6) β √(S_t m*) = γ_n √(S_t/S_n), and S_t/S_n = 4 G*/E* is a pair constant.
        let gamma_t = gamma_n * k.tangential_damping_ratio;
        let f = f_spring - vt * gamma_t;
        let f_sq = f.norm_squared();
        if f_sq > lim_sq { (f * (f_limit / f_sq.sqrt()), true) } else { (f, false) }
    };
    hist.xi = xi;

    let mut out = ContactOutput {
        force: n * fn_total + ft,
        normal_force: fn_total,
        roll_torque_i: Vec3::zeros(),
        roll_torque_j: Vec3::zeros(),
        sliding,
    };

    if k.mu_r > 0.0 {
        match opts.rolling {
            RollingModel::None => {}
            RollingModel::ConstantTorque => {
                let fn_abs = fn_total.abs();
                let wi = c.omega_i.norm();
                if wi > 0.0 {
                    out.roll_torque_i = c.omega_i * (-k.mu_r * fn_abs * c.arm_i / wi);
                }
                let wj = c.omega_j.norm();
                if wj > 0.0 {
                    out.roll_torque_j = c.omega_j * (-k.mu_r * fn_abs * c.arm_j / wj);
                }
            }
            RollingModel::Epsd { damping_ratio } => {
                // Relative rolling angular velocity in the tangent plane.
                let wr = c.omega_i - c.omega_j;
                let wr_roll = wr - n * n.dot(&wr);
                let k_n = fn_elastic / c.overlap; // 4/3 E* √(R* δ)
                let k_r = 2.25 * k_n * k.mu_r * k.mu_r * c.r_eff * c.r_eff;
                let mut m = onto_tangent_plane(hist.roll, &n);
                m -= wr_roll * (k_r * dt);
                let m_limit = k.mu_r * c.r_eff * fn_total.abs();
                let m_sq = m.norm_squared();
                let torque = if m_sq > m_limit * m_limit {
                    m *= m_limit / m_sq.sqrt();
                    m
                } else {
                    let i_r = 1.4 * c.m_eff * c.r_eff * c.r_eff;
                    m - wr_roll * (2.0 * damping_ratio * (i_r * k_r).sqrt())
                };
                hist.roll = m;
                out.roll_torque_i = torque;
                out.roll_torque_j = -torque;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::{Material, PairParams};

    fn consts(e: Real, mu: Real) -> PairConstants {
        let m = Material::from_youngs(1e8, 0.3, 1000.0);
        PairConstants::new(&m, &m, &PairParams { restitution: e, static_friction: mu, rolling_friction: 0.0 })
    }

    fn input(v_rel: Vec3) -> ContactInput {
        ContactInput {
            normal: Vec3::z(),
            overlap: 1e-4,
            r_eff: 0.01,
            m_eff: 0.01,
            v_rel,
            omega_i: Vec3::zeros(),
            omega_j: Vec3::zeros(),
            arm_i: 0.01,
            arm_j: 0.01,
        }
    }

    #[test]
    fn static_normal_force_is_hertz() {
        let k = consts(1.0, 0.0);
        let mut h = ContactHistory::default();
        let out = hertz_mindlin(&input(Vec3::zeros()), &k, &ContactOptions::default(), &mut h, 1e-6);
        let expect = 4.0 / 3.0 * k.e_star * (0.01f64).sqrt() * (1e-4f64).powf(1.5);
        assert!((out.force.z - expect).abs() < 1e-12 * expect);
    }

    #[test]
    fn coulomb_cap_limits_tangential_force_and_history() {
        let k = consts(0.5, 0.2);
        let mut h = ContactHistory::default();
        let out = hertz_mindlin(&input(Vec3::new(100.0, 0.0, 0.0)), &k, &ContactOptions::default(), &mut h, 1e-3);
        assert!(out.sliding);
        let ft = (out.force - Vec3::z() * out.normal_force).norm();
        assert!((ft - 0.2 * out.normal_force.abs()).abs() < 1e-9 * ft);
        // The spring is capped too: |S_t ξ| = μs |F_n|.
        let s_t = 8.0 * k.g_star * (0.01f64 * 1e-4).sqrt();
        assert!((h.xi.norm() * s_t - ft).abs() < 1e-9 * ft);
        // Below the spring cap, spring + damping is capped as a whole.
        let mut h = ContactHistory::default();
        let out = hertz_mindlin(&input(Vec3::new(100.0, 0.0, 0.0)), &k, &ContactOptions::default(), &mut h, 1e-12);
        let ft = (out.force - Vec3::z() * out.normal_force).norm();
        assert!(ft <= 0.2 * out.normal_force.abs() * (1.0 + 1e-12));
    }

    #[test]
    fn history_is_rotated_onto_the_new_tangent_plane() {
        let k = consts(1.0, 10.0);
        let mut h = ContactHistory { xi: Vec3::new(1e-6, 0.0, 0.0), roll: Vec3::zeros() };
        let mut c = input(Vec3::zeros());
        c.normal = Vec3::new(1.0, 0.0, 1.0).normalize();
        hertz_mindlin(&c, &k, &ContactOptions::default(), &mut h, 1e-6);
        assert!(h.xi.dot(&c.normal).abs() < 1e-18);
        assert!((h.xi.norm() - 1e-6).abs() < 1e-15);
    }
}
