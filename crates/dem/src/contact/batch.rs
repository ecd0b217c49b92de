//! Sphere–sphere contacts evaluated a batch at a time, one array per quantity (struct of arrays), so
//! that the compiler evaluates several contacts per instruction (SIMD).
//!
//! A contact's chain of square roots and divisions (distance, normal, √(R*δ), √(S_n m*), the Coulomb
//! cap) is long and serial; one contact at a time, the core waits on it. Here the phase that finds the
//! touching pairs gathers them into a [`PairBatch`]; [`PairBatch::evaluate`] then runs the geometry and
//! the law of [`hertz_mindlin`] lane by lane over the whole batch, with the branches of the scalar law
//! turned into selects, and the caller scatters the results back to the pairs in their list order.
//!
//! Every lane performs exactly the floating-point operations of the scalar law, in the same order (the
//! two sliding branches share one square root of whichever quantity their branch would have taken), so
//! the results are bitwise those of [`hertz_mindlin`]: the batch changes the speed, not the numbers.
//! On x86-64 the lane loops are compiled twice, for the baseline (SSE2, 2 lanes) and for AVX2 (4 lanes),
//! and the AVX2 copy is chosen at run time where the CPU has it; IEEE arithmetic is the same in both,
//! and Rust never contracts a multiply and an add into a fused one, so the choice cannot change a bit.
//!
//! The elastic–plastic rolling model (type C, `epsd`) carries a rolling history and runs through the
//! scalar [`hertz_mindlin`] per lane, after the batched geometry.

use super::hertz_mindlin::{ContactHistory, ContactInput, hertz_mindlin};
use crate::material::{ContactOptions, PairConstants, RollingModel};
use crate::math::{Real, Vec3};

/// Contacts per batch: enough to fill the vector lanes many times over, small enough (about 14 KB of
/// arrays) to stay in the first-level cache.
pub(crate) const BATCH: usize = 32;

type Lane = [Real; BATCH];
type Lane3 = [Lane; 3];

/// One sphere of a pair as the batch reads it.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PairSide<'a> {
    /// Velocity of the sphere's centre (m/s).
    pub v: &'a Vec3,
    /// Angular velocity of its body (rad/s).
    pub w: &'a Vec3,
    /// Lever arm from the body's centre of mass to the sphere's centre (m).
    pub arm: &'a Vec3,
    /// Radius (m).
    pub r: Real,
    /// Mass of its body (kg).
    pub m: Real,
}

/// Up to [`BATCH`] touching sphere pairs: their inputs, and after [`PairBatch::evaluate`] their forces
/// and torques.
#[derive(Clone, Debug)]
pub(crate) struct PairBatch {
    len: usize,
    /// The caller's row (first sphere) of each contact.
    pub row: [u32; BATCH],
    /// The caller's pair slot of each contact.
    pub slot: [u32; BATCH],
    d: Lane3,
    ri: Lane,
    rj: Lane,
    mi: Lane,
    mj: Lane,
    vi: Lane3,
    wi: Lane3,
    arm_i: Lane3,
    vj: Lane3,
    wj: Lane3,
    arm_j: Lane3,
    /// Tangential history ξ (m) before the step.
    xi: Lane3,
    /// Tangential history ξ (m) after the step (see [`PairBatch::xi`]).
    xi_out: Lane3,
    /// Whether the lane loop left the contact to [`PairBatch::rare_lanes`]: its history had to be
    /// rescaled, or it slid, or spring and damping together went over the Coulomb cap.
    rare: [bool; BATCH],
    /// Contacts of the last batch the common case did not cover (whichever law ran).
    rare_count: usize,
    /// Whether the next batch runs the full law in the lane loop (see [`PairBatch::law`]).
    full: bool,
    e_star: Lane,
    g_star: Lane,
    damping: Lane,
    tdr: Lane,
    mu_s: Lane,
    mu_r: Lane,
    /// The table index of lane 0's material constants, and those constants: while every contact
    /// pushed has the same index, the six constant lanes are filled at once before the law instead
    /// of one store each per push.
    key0: u32,
    k0: PairConstants,
    /// Whether the batch holds contacts of more than one material pair (constant lanes written
    /// per push).
    mixed: bool,
    // Geometry (evaluate's first pass).
    n: Lane3,
    delta: Lane,
    r_eff: Lane,
    m_eff: Lane,
    v_rel: Lane3,
    /// Force on the first sphere (N).
    pub f: Lane3,
    /// Torque on the first sphere's body about its centre of mass (N·m).
    pub ti: Lane3,
    /// Torque on the second sphere's body about its centre of mass (N·m).
    pub tj: Lane3,
    /// The rolling-resistance part of `tj` (N·m): written by the rolling models that have one
    /// (constant torque, `epsd`) and read by the wall contacts, whose wall takes it alone.
    roll_j: Lane3,
}

impl Default for PairBatch {
    fn default() -> Self {
        let z = [0.0; BATCH];
        let z3 = [z; 3];
        Self {
            len: 0,
            row: [0; BATCH],
            slot: [0; BATCH],
            d: z3,
            ri: z,
            rj: z,
            mi: z,
            mj: z,
            vi: z3,
            wi: z3,
            arm_i: z3,
            vj: z3,
            wj: z3,
            arm_j: z3,
            xi: z3,
            xi_out: z3,
            rare: [false; BATCH],
            rare_count: 0,
            full: false,
            e_star: z,
            g_star: z,
            damping: z,
            tdr: z,
            mu_s: z,
            mu_r: z,
            key0: 0,
            k0: PairConstants {
                e_star: 0.0,
                g_star: 0.0,
                damping: 0.0,
                tangential_damping_ratio: 0.0,
                mu_s: 0.0,
                mu_r: 0.0,
            },
            mixed: false,
            n: z3,
            delta: z,
            r_eff: z,
            m_eff: z,
            v_rel: z3,
            f: z3,
            ti: z3,
            tj: z3,
            roll_j: z3,
        }
    }
}

#[inline(always)]
fn set3(a: &mut Lane3, l: usize, v: &Vec3) {
    a[0][l] = v.x;
    a[1][l] = v.y;
    a[2][l] = v.z;
}

/// The tangential history after the batch, lane `l`.
#[inline(always)]
fn get3(a: &Lane3, l: usize) -> Vec3 {
    Vec3::new(a[0][l], a[1][l], a[2][l])
}

impl PairBatch {
    /// Contacts in the batch.
    #[inline]
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the batch holds [`BATCH`] contacts.
    #[inline]
    pub fn is_full(&self) -> bool {
        self.len == BATCH
    }

    /// Empties the batch (its arrays are overwritten by the next pushes).
    #[inline]
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Adds a touching pair: `d` = x_i − x_j (m), its tangential history `xi` (m) and its material
    /// constants `k` with their table index `key` ([`MaterialTable::constants_keyed`]).
    ///
    /// [`MaterialTable::constants_keyed`]: crate::material::MaterialTable::constants_keyed
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        row: u32,
        slot: u32,
        d: &Vec3,
        i: PairSide<'_>,
        j: PairSide<'_>,
        xi: &Vec3,
        key: u32,
        k: &PairConstants,
    ) {
        let l = self.len;
        self.row[l] = row;
        self.slot[l] = slot;
        set3(&mut self.d, l, d);
        self.ri[l] = i.r;
        self.rj[l] = j.r;
        self.mi[l] = i.m;
        self.mj[l] = j.m;
        set3(&mut self.vi, l, i.v);
        set3(&mut self.wi, l, i.w);
        set3(&mut self.arm_i, l, i.arm);
        set3(&mut self.vj, l, j.v);
        set3(&mut self.wj, l, j.w);
        set3(&mut self.arm_j, l, j.arm);
        set3(&mut self.xi, l, xi);
        self.push_constants(l, key, k);
        self.len = l + 1;
    }

    /// The material constants of new lane `l`.
    #[inline(always)]
    fn push_constants(&mut self, l: usize, key: u32, k: &PairConstants) {
        if l == 0 {
            (self.key0, self.k0, self.mixed) = (key, *k, false);
        } else if !self.mixed && key != self.key0 {
            self.mixed = true;
            let k0 = self.k0;
            for m in 0..l {
                self.set_constants(m, &k0);
            }
        }
        if self.mixed {
            self.set_constants(l, k);
        }
    }

    #[inline(always)]
    fn set_constants(&mut self, l: usize, k: &PairConstants) {
        self.e_star[l] = k.e_star;
        self.g_star[l] = k.g_star;
        self.damping[l] = k.damping;
        self.tdr[l] = k.tangential_damping_ratio;
        self.mu_s[l] = k.mu_s;
        self.mu_r[l] = k.mu_r;
    }

    /// Before the law: the constants of a batch of one material pair into every lane.
    #[inline(always)]
    fn fill_constants(&mut self) {
        if self.mixed {
            return;
        }
        let k = self.k0;
        self.e_star = [k.e_star; BATCH];
        self.g_star = [k.g_star; BATCH];
        self.damping = [k.damping; BATCH];
        self.tdr = [k.tangential_damping_ratio; BATCH];
        self.mu_s = [k.mu_s; BATCH];
        self.mu_r = [k.mu_r; BATCH];
    }

    /// Adds a sphere–wall contact whose geometry is already known, for [`PairBatch::evaluate_given`]:
    /// unit normal `n` from the wall towards the sphere, overlap `delta` (m), the sphere's radius and
    /// body mass as R* (m) and m* (kg), the contact point's velocity relative to the wall's `v_rel`
    /// (m/s), the sphere body's angular velocity `w` and the wall's `w_wall` (rad/s), the lever arm
    /// `arm` from the body's centre of mass to the contact point (m), the tangential history `xi` (m)
    /// and the material constants `k` with their table index `key`. The wall is the second side: its
    /// lever arm is zero.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn push_given(
        &mut self,
        row: u32,
        slot: u32,
        n: &Vec3,
        delta: Real,
        r: Real,
        m: Real,
        v_rel: &Vec3,
        w: &Vec3,
        w_wall: &Vec3,
        arm: &Vec3,
        xi: &Vec3,
        key: u32,
        k: &PairConstants,
    ) {
        let l = self.len;
        self.row[l] = row;
        self.slot[l] = slot;
        set3(&mut self.n, l, n);
        self.delta[l] = delta;
        self.r_eff[l] = r;
        self.m_eff[l] = m;
        set3(&mut self.v_rel, l, v_rel);
        set3(&mut self.wi, l, w);
        set3(&mut self.wj, l, w_wall);
        set3(&mut self.arm_i, l, arm);
        set3(&mut self.arm_j, l, &Vec3::zeros());
        set3(&mut self.xi, l, xi);
        self.push_constants(l, key, k);
        self.len = l + 1;
    }

    /// The rolling-resistance torque on the second side of contact `l` (N·m): zero unless the
    /// rolling model has one.
    #[inline]
    pub fn roll_j(&self, l: usize, opts: &ContactOptions) -> Vec3 {
        if matches!(opts.rolling, RollingModel::None) { Vec3::zeros() } else { get3(&self.roll_j, l) }
    }

    /// Force on the first sphere of contact `l` (N), after [`PairBatch::evaluate`].
    #[inline(always)]
    pub fn force(&self, l: usize) -> Vec3 {
        get3(&self.f, l)
    }

    /// Torque on the first sphere's body about its centre of mass, contact `l` (N·m).
    #[inline(always)]
    pub fn torque_i(&self, l: usize) -> Vec3 {
        get3(&self.ti, l)
    }

    /// Torque on the second sphere's body about its centre of mass, contact `l` (N·m).
    #[inline(always)]
    pub fn torque_j(&self, l: usize) -> Vec3 {
        get3(&self.tj, l)
    }

    /// The advanced tangential history of contact `l` (m).
    #[inline]
    pub fn xi(&self, l: usize) -> Vec3 {
        get3(&self.xi_out, l)
    }

    /// Evaluates every contact of the batch over the time step `dt` (s): fills [`PairBatch::f`],
    /// [`PairBatch::ti`], [`PairBatch::tj`] and advances the histories. ξ stays in the batch (see
    /// [`PairBatch::xi`]); `roll` is the caller's array of the `epsd` model's elastic rolling torques
    /// (N·m) indexed by [`PairBatch::slot`], which only that model reads or writes (the others may pass
    /// an empty slice).
    pub fn evaluate(&mut self, opts: &ContactOptions, dt: Real, roll: &mut [Vec3]) {
        self.evaluate_passes(opts, dt, roll, true);
    }

    /// [`PairBatch::evaluate`] for contacts added by [`PairBatch::push_given`]: the law alone, on the
    /// given normal, overlap, R*, m*, relative velocity and lever arms. [`hertz_mindlin`] with those
    /// inputs (the arm's length as `arm_i`, zero as `arm_j`) gives the same bits. Here `roll` holds the
    /// batch's `epsd` rolling torques by lane (at least [`PairBatch::len`] of them under that model),
    /// not by slot: a wall contact's slot numbers the caller's list of contacts, which outgrows a batch.
    pub fn evaluate_given(&mut self, opts: &ContactOptions, dt: Real, roll: &mut [Vec3]) {
        self.evaluate_passes(opts, dt, roll, false);
    }

    /// `roll` by slot with `geometry` ([`PairBatch::evaluate`]), by lane without.
    fn evaluate_passes(&mut self, opts: &ContactOptions, dt: Real, roll: &mut [Vec3], geometry: bool) {
        self.fill_constants();
        let type_a = matches!(opts.rolling, RollingModel::ConstantTorque);
        let passes = Passes {
            full: self.full,
            geometry,
            law: !matches!(opts.rolling, RollingModel::Epsd { .. }),
            clamp: opts.clamp_normal_force,
            type_a,
        };
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU was just found to support AVX2, the only requirement of `run_avx2`.
                #[allow(unsafe_code)]
                unsafe {
                    run_avx2(self, passes, dt)
                };
            } else {
                run(self, passes, dt);
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        run(self, passes, dt);
        if passes.law {
            if !passes.full {
                self.rare_lanes(opts, dt);
            }
            // The next batch takes the full law if a fifth or more of this one's contacts were rare.
            self.full = self.rare_count * 5 >= self.len.max(1);
        } else {
            self.scalar_law(opts, dt, roll, !geometry);
        }
    }

    /// Normal, overlap, effective radius and mass, relative velocity of the contact points, and the
    /// lever arms from each body's centre of mass to the contact point (stored back into `arm_i/j`).
    ///
    /// This pass and `law` run over all [`BATCH`] lanes, a fixed trip count that the
    /// compiler vectorises without a remainder loop; the lanes past `len` hold an earlier batch's inputs
    /// (or zeros) and their results are never read.
    #[inline(always)]
    fn geometry(&mut self) {
        for l in 0..BATCH {
            let (dx, dy, dz) = (self.d[0][l], self.d[1][l], self.d[2][l]);
            // |d|² and r_i + r_j as the contact scan computed them.
            let rs = self.ri[l] + self.rj[l];
            let dist = (dx * dx + dy * dy + dz * dz).sqrt();
            let (nx, ny, nz) = (dx / dist, dy / dist, dz / dist);
            let delta = rs - dist;
            let si = -(self.ri[l] - 0.5 * delta);
            let sj = self.rj[l] - 0.5 * delta;
            let (cix, ciy, ciz) = (nx * si, ny * si, nz * si);
            let (cjx, cjy, cjz) = (nx * sj, ny * sj, nz * sj);
            let (wix, wiy, wiz) = (self.wi[0][l], self.wi[1][l], self.wi[2][l]);
            let (wjx, wjy, wjz) = (self.wj[0][l], self.wj[1][l], self.wj[2][l]);
            let vix = self.vi[0][l] + (wiy * ciz - wiz * ciy);
            let viy = self.vi[1][l] + (wiz * cix - wix * ciz);
            let viz = self.vi[2][l] + (wix * ciy - wiy * cix);
            let vjx = self.vj[0][l] + (wjy * cjz - wjz * cjy);
            let vjy = self.vj[1][l] + (wjz * cjx - wjx * cjz);
            let vjz = self.vj[2][l] + (wjx * cjy - wjy * cjx);
            self.arm_i[0][l] += cix;
            self.arm_i[1][l] += ciy;
            self.arm_i[2][l] += ciz;
            self.arm_j[0][l] += cjx;
            self.arm_j[1][l] += cjy;
            self.arm_j[2][l] += cjz;
            self.n[0][l] = nx;
            self.n[1][l] = ny;
            self.n[2][l] = nz;
            self.delta[l] = delta;
            self.r_eff[l] = self.ri[l] * self.rj[l] / rs;
            self.m_eff[l] = self.mi[l] * self.mj[l] / (self.mi[l] + self.mj[l]);
            self.v_rel[0][l] = vix - vjx;
            self.v_rel[1][l] = viy - vjy;
            self.v_rel[2][l] = viz - vjz;
        }
    }

    /// [`hertz_mindlin`] without the `epsd` rolling model, lane by lane, branches as selects; then the
    /// torques about both bodies' centres of mass.
    ///
    /// Unless `FULL`, the common case only: a contact whose history must be rescaled onto the
    /// tangent plane (1.5 % of the contacts of `box600`'s settled bed), or that slides or goes over
    /// the Coulomb cap (6.7 %), is marked `rare` and evaluated again by [`PairBatch::rare_lanes`], so
    /// the lane loop carries neither of those two chains of a square root and a division, which bound
    /// its speed when every lane took them. Where many contacts are rare (a flowing bed: the filling
    /// device), `FULL` takes both cases in the lane loop as selects and leaves nothing to the scalar
    /// law. Both give the same bits; [`PairBatch::evaluate`] picks one per batch from the share of
    /// rare contacts in the batch before (`rare_count`).
    ///
    /// The options are constants of the compiled copy: as run-time flags the compiler kept the
    /// rolling block in the lane loop under a mask (three square roots and two divisions per lane,
    /// and masked loads and stores) even where no contact has rolling friction.
    #[inline(always)]
    fn law<const CLAMP: bool, const TYPE_A: bool, const FULL: bool>(&mut self, dt: Real) {
        let (clamp, type_a) = (CLAMP, TYPE_A);
        let mut rare_count = 0usize;
        for l in 0..BATCH {
            let (nx, ny, nz) = (self.n[0][l], self.n[1][l], self.n[2][l]);
            let (vx, vy, vz) = (self.v_rel[0][l], self.v_rel[1][l], self.v_rel[2][l]);
            let delta = self.delta[l];
            let sqrt_rd = (self.r_eff[l] * delta).sqrt();
            let s_n = 2.0 * self.e_star[l] * sqrt_rd;
            let fn_elastic = (2.0 / 3.0) * s_n * delta;
            let vn = vx * nx + vy * ny + vz * nz;
            let gamma_n = self.damping[l] * (s_n * self.m_eff[l]).sqrt();
            let mut fn_total = fn_elastic - gamma_n * vn;
            if clamp && fn_total < 0.0 {
                fn_total = 0.0;
            }
            let (vtx, vty, vtz) = (vx - nx * vn, vy - ny * vn, vz - nz * vn);
            // The history onto the tangent plane, its length kept (see `onto_tangent_plane`).
            let (hx, hy, hz) = (self.xi[0][l], self.xi[1][l], self.xi[2][l]);
            let hn = nx * hx + ny * hy + nz * hz;
            let (px, py, pz) = (hx - nx * hn, hy - ny * hn, hz - nz * hn);
            let len0_sq = hx * hx + hy * hy + hz * hz;
            let len1_sq = px * px + py * py + pz * pz;
            let keep = hn * hn <= 1e-8 * len0_sq || len1_sq <= 0.0;
            // Where `keep`, the rescale is 1, and p · 1 = p.
            let (px, py, pz) = if FULL {
                let rescale = if keep { 1.0 } else { (len0_sq / len1_sq).sqrt() };
                (px * rescale, py * rescale, pz * rescale)
            } else {
                (px, py, pz)
            };
            let (mut xx, mut xy, mut xz) = (px + vtx * dt, py + vty * dt, pz + vtz * dt);
            let s_t = 8.0 * self.g_star[l] * sqrt_rd;
            let (sx, sy, sz) = (xx * -s_t, xy * -s_t, xz * -s_t);
            let f_limit = self.mu_s[l] * fn_total.abs();
            let spring_sq = sx * sx + sy * sy + sz * sz;
            let lim_sq = f_limit * f_limit;
            let slide = spring_sq > lim_sq;
            let gamma_t = gamma_n * self.tdr[l];
            let (gx, gy, gz) = (sx - vtx * gamma_t, sy - vty * gamma_t, sz - vtz * gamma_t);
            let f_sq = gx * gx + gy * gy + gz * gz;
            let over = f_sq > lim_sq;
            let rare = !keep | slide | over;
            rare_count += (rare & (l < self.len)) as usize;
            let (ftx, fty, ftz) = if FULL {
                // Sliding on the spring alone, or spring + damping over the cap: one root serves both.
                let ratio = f_limit / (if slide { spring_sq } else { f_sq }).sqrt();
                if slide {
                    xx *= ratio;
                    xy *= ratio;
                    xz *= ratio;
                }
                if slide {
                    (sx * ratio, sy * ratio, sz * ratio)
                } else if over {
                    (gx * ratio, gy * ratio, gz * ratio)
                } else {
                    (gx, gy, gz)
                }
            } else {
                self.rare[l] = rare;
                // Neither sliding nor over the cap: the force is spring + damping, ξ as integrated.
                (gx, gy, gz)
            };
            self.xi_out[0][l] = xx;
            self.xi_out[1][l] = xy;
            self.xi_out[2][l] = xz;
            let fx = nx * fn_total + ftx;
            let fy = ny * fn_total + fty;
            let fz = nz * fn_total + ftz;
            // Type A rolling: a constant torque against each body's rotation.
            let (mut rix, mut riy, mut riz) = (0.0, 0.0, 0.0);
            let (mut rjx, mut rjy, mut rjz) = (0.0, 0.0, 0.0);
            if type_a {
                let mu_r = self.mu_r[l];
                let fn_abs = fn_total.abs();
                let (ax, ay, az) = (self.arm_i[0][l], self.arm_i[1][l], self.arm_i[2][l]);
                let (bx, by, bz) = (self.arm_j[0][l], self.arm_j[1][l], self.arm_j[2][l]);
                let arm_i = (ax * ax + ay * ay + az * az).sqrt();
                let arm_j = (bx * bx + by * by + bz * bz).sqrt();
                let (wix, wiy, wiz) = (self.wi[0][l], self.wi[1][l], self.wi[2][l]);
                let (wjx, wjy, wjz) = (self.wj[0][l], self.wj[1][l], self.wj[2][l]);
                let wi = (wix * wix + wiy * wiy + wiz * wiz).sqrt();
                let wj = (wjx * wjx + wjy * wjy + wjz * wjz).sqrt();
                let si = -mu_r * fn_abs * arm_i / wi;
                let sj = -mu_r * fn_abs * arm_j / wj;
                if mu_r > 0.0 && wi > 0.0 {
                    (rix, riy, riz) = (wix * si, wiy * si, wiz * si);
                }
                if mu_r > 0.0 && wj > 0.0 {
                    (rjx, rjy, rjz) = (wjx * sj, wjy * sj, wjz * sj);
                }
                self.roll_j[0][l] = rjx;
                self.roll_j[1][l] = rjy;
                self.roll_j[2][l] = rjz;
            }
            self.f[0][l] = fx;
            self.f[1][l] = fy;
            self.f[2][l] = fz;
            let (ax, ay, az) = (self.arm_i[0][l], self.arm_i[1][l], self.arm_i[2][l]);
            self.ti[0][l] = (ay * fz - az * fy) + rix;
            self.ti[1][l] = (az * fx - ax * fz) + riy;
            self.ti[2][l] = (ax * fy - ay * fx) + riz;
            let (bx, by, bz) = (self.arm_j[0][l], self.arm_j[1][l], self.arm_j[2][l]);
            let (mx, my, mz) = (-fx, -fy, -fz);
            self.tj[0][l] = (by * mz - bz * my) + rjx;
            self.tj[1][l] = (bz * mx - bx * mz) + rjy;
            self.tj[2][l] = (bx * my - by * mx) + rjz;
        }
        self.rare_count = rare_count;
    }

    /// The contacts the lane loop marked `rare`, by the scalar [`hertz_mindlin`] (the same bits as the
    /// lane loop's full law would give: test `batch_is_bitwise_the_scalar_law`).
    fn rare_lanes(&mut self, opts: &ContactOptions, dt: Real) {
        let type_a = matches!(opts.rolling, RollingModel::ConstantTorque);
        for l in 0..self.len {
            if !self.rare[l] {
                continue;
            }
            let k = self.constants(l);
            let arm_i = get3(&self.arm_i, l);
            let arm_j = get3(&self.arm_j, l);
            let (ai, aj) = if type_a && k.mu_r > 0.0 { (arm_i.norm(), arm_j.norm()) } else { (0.0, 0.0) };
            let input = ContactInput {
                normal: get3(&self.n, l),
                overlap: self.delta[l],
                r_eff: self.r_eff[l],
                m_eff: self.m_eff[l],
                v_rel: get3(&self.v_rel, l),
                omega_i: get3(&self.wi, l),
                omega_j: get3(&self.wj, l),
                arm_i: ai,
                arm_j: aj,
            };
            let mut h = ContactHistory { xi: get3(&self.xi, l), roll: Vec3::zeros() };
            let res = hertz_mindlin(&input, &k, opts, &mut h, dt);
            set3(&mut self.xi_out, l, &h.xi);
            set3(&mut self.f, l, &res.force);
            set3(&mut self.ti, l, &(arm_i.cross(&res.force) + res.roll_torque_i));
            set3(&mut self.tj, l, &(arm_j.cross(&(-res.force)) + res.roll_torque_j));
            set3(&mut self.roll_j, l, &res.roll_torque_j);
        }
    }

    /// The material constants of contact `l`.
    #[inline(always)]
    fn constants(&self, l: usize) -> PairConstants {
        PairConstants {
            e_star: self.e_star[l],
            g_star: self.g_star[l],
            damping: self.damping[l],
            tangential_damping_ratio: self.tdr[l],
            mu_s: self.mu_s[l],
            mu_r: self.mu_r[l],
        }
    }

    /// The scalar law per contact after the batched geometry (the `epsd` rolling model), with ξ from
    /// the batch and the contacts' rolling torques in `roll` by lane (`by_lane`) or by slot.
    fn scalar_law(&mut self, opts: &ContactOptions, dt: Real, roll: &mut [Vec3], by_lane: bool) {
        for l in 0..self.len {
            let arm_i = get3(&self.arm_i, l);
            let arm_j = get3(&self.arm_j, l);
            let k = self.constants(l);
            let input = ContactInput {
                normal: get3(&self.n, l),
                overlap: self.delta[l],
                r_eff: self.r_eff[l],
                m_eff: self.m_eff[l],
                v_rel: get3(&self.v_rel, l),
                omega_i: get3(&self.wi, l),
                omega_j: get3(&self.wj, l),
                // The epsd model reads no lever arm.
                arm_i: 0.0,
                arm_j: 0.0,
            };
            let at = if by_lane { l } else { self.slot[l] as usize };
            let mut h = ContactHistory { xi: get3(&self.xi, l), roll: roll[at] };
            let res = hertz_mindlin(&input, &k, opts, &mut h, dt);
            roll[at] = h.roll;
            set3(&mut self.xi_out, l, &h.xi);
            set3(&mut self.f, l, &res.force);
            set3(&mut self.ti, l, &(arm_i.cross(&res.force) + res.roll_torque_i));
            set3(&mut self.tj, l, &(arm_j.cross(&(-res.force)) + res.roll_torque_j));
            set3(&mut self.roll_j, l, &res.roll_torque_j);
        }
    }
}

/// What the lane passes compute.
#[derive(Clone, Copy, Debug)]
struct Passes {
    /// The full law in the lane loop, nothing left to the scalar law (see [`PairBatch::law`]).
    full: bool,
    /// Derive the geometry from the centres (else it was given, see [`PairBatch::push_given`]).
    geometry: bool,
    /// Run the batched law (else only the geometry; the `epsd` law then runs per contact).
    law: bool,
    /// Clamp the normal force at zero.
    clamp: bool,
    /// Type-A (constant torque) rolling resistance.
    type_a: bool,
}

/// The lane passes for the baseline instruction set.
#[inline(always)]
fn run(b: &mut PairBatch, passes: Passes, dt: Real) {
    if passes.geometry {
        b.geometry();
    }
    if passes.law {
        match (passes.clamp, passes.type_a, passes.full) {
            (false, false, false) => b.law::<false, false, false>(dt),
            (false, true, false) => b.law::<false, true, false>(dt),
            (true, false, false) => b.law::<true, false, false>(dt),
            (true, true, false) => b.law::<true, true, false>(dt),
            (false, false, true) => b.law::<false, false, true>(dt),
            (false, true, true) => b.law::<false, true, true>(dt),
            (true, false, true) => b.law::<true, false, true>(dt),
            (true, true, true) => b.law::<true, true, true>(dt),
        }
    }
}

/// The lane passes compiled with AVX2 enabled (4 lanes of f64 per instruction).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn run_avx2(b: &mut PairBatch, passes: Passes, dt: Real) {
    run(b, passes, dt)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::{Material, PairParams};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn v(rng: &mut ChaCha8Rng, s: Real) -> Vec3 {
        Vec3::new(rng.random_range(-s..s), rng.random_range(-s..s), rng.random_range(-s..s))
    }

    /// Every combination the tests run: the rolling model, one material pair for the whole batch (its
    /// constants filled at once) or one per contact, the clamp, and the full law forced or not.
    fn cases() -> impl Iterator<Item = (ContactOptions, bool, bool)> {
        let rollings = [RollingModel::None, RollingModel::ConstantTorque, RollingModel::Epsd { damping_ratio: 0.3 }];
        rollings.into_iter().flat_map(|rolling| {
            [false, true].into_iter().flat_map(move |uniform| {
                [(false, false), (false, true), (true, false), (true, true)]
                    .into_iter()
                    .map(move |(clamp, full)| (ContactOptions { rolling, clamp_normal_force: clamp }, uniform, full))
            })
        })
    }

    /// Unless the full law ran (or the `epsd` law, which has no lane loop), both the lane loop's
    /// common case, with a history, and its rare lanes were exercised.
    fn assert_both_lane_kinds(batch: &PairBatch, n: usize, hist: &[ContactHistory], opts: &ContactOptions, full: bool) {
        if full || matches!(opts.rolling, RollingModel::Epsd { .. }) {
            return;
        }
        let common = (0..n).filter(|&l| !batch.rare[l] && hist[l].xi != Vec3::zeros()).count();
        let rare = (0..n).filter(|&l| batch.rare[l]).count();
        assert!(common > 2 && rare > 2, "{common} common, {rare} rare lanes");
    }

    /// The batch gives the scalar law's bits, over random contacts that stick, slide, spin and roll,
    /// for every rolling model and with the normal-force clamp on and off.
    #[test]
    fn batch_is_bitwise_the_scalar_law() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let m1 = Material::from_youngs(3.0e7, 0.344, 1000.0);
        let m2 = Material::from_youngs(2.0e11, 0.3, 7800.0);
        for (opts, uniform, full) in cases() {
            let rolling = opts.rolling;
            let mut batch = PairBatch { full, ..PairBatch::default() };
            let mut hist = vec![ContactHistory::default(); BATCH];
            let mut roll = vec![Vec3::zeros(); BATCH];
            let mut expect = Vec::new();
            let mut sliding = 0;
            let shared = PairConstants::new(
                &m1,
                &m2,
                &PairParams { restitution: 0.4, static_friction: 0.3, rolling_friction: 0.05 },
            );
            for l in 0..BATCH - 3 {
                let e = rng.random_range(0.05..0.95);
                let mu_r = if l % 3 == 0 { 0.0 } else { rng.random_range(0.0..0.1) };
                let (key, k) = if uniform {
                    (7, shared)
                } else {
                    (
                        l as u32,
                        PairConstants::new(
                            &m1,
                            if l % 2 == 0 { &m1 } else { &m2 },
                            &PairParams {
                                restitution: e,
                                static_friction: rng.random_range(0.0..0.8),
                                rolling_friction: mu_r,
                            },
                        ),
                    )
                };
                let (ri, rj) = (rng.random_range(0.01..0.015), rng.random_range(0.01..0.015));
                let (mi, mj) = (rng.random_range(0.005..0.02), rng.random_range(0.005..0.02));
                let rs = ri + rj;
                let dir = v(&mut rng, 1.0).normalize();
                let d = dir * (rs * rng.random_range(0.97..0.9999));
                let dist2 = d.norm_squared();
                let (vi, vj) = (v(&mut rng, 2.0), v(&mut rng, 2.0));
                let (wi, wj) = if l % 5 == 0 {
                    (Vec3::zeros(), v(&mut rng, 50.0))
                } else {
                    (v(&mut rng, 50.0), v(&mut rng, 50.0))
                };
                // Slow sticking contacts, with their history in the tangent plane (below).
                let (vj, wi, wj) =
                    if l % 4 == 1 { (vi + v(&mut rng, 0.01), wi * 1e-3, wj * 1e-3) } else { (vj, wi, wj) };
                let (armi, armj) = (v(&mut rng, 0.02), v(&mut rng, 0.02));
                // Some histories lie in the tangent plane already (no rescale: the lane loop's
                // own case), some do not (rescaled: a rare lane).
                let xi = match l % 4 {
                    0 => Vec3::zeros(),
                    1 => {
                        let x = v(&mut rng, 1e-5);
                        x - dir * dir.dot(&x)
                    }
                    _ => v(&mut rng, 1e-4),
                };
                let h0 = ContactHistory { xi, roll: v(&mut rng, 1e-5) };
                hist[l] = h0;
                roll[l] = h0.roll;
                batch.push(
                    l as u32,
                    l as u32,
                    &d,
                    PairSide { v: &vi, w: &wi, arm: &armi, r: ri, m: mi },
                    PairSide { v: &vj, w: &wj, arm: &armj, r: rj, m: mj },
                    &h0.xi,
                    key,
                    &k,
                );
                // The scalar reference: the world's former per-pair code.
                let dist = dist2.sqrt();
                let nrm = d / dist;
                let delta = rs - dist;
                let ci = nrm * (-(ri - 0.5 * delta));
                let cj = nrm * (rj - 0.5 * delta);
                let arm_i = armi + ci;
                let arm_j = armj + cj;
                let type_a = matches!(rolling, RollingModel::ConstantTorque);
                let (ai, aj) = if type_a && k.mu_r > 0.0 { (arm_i.norm(), arm_j.norm()) } else { (0.0, 0.0) };
                let input = ContactInput {
                    normal: nrm,
                    overlap: delta,
                    r_eff: ri * rj / rs,
                    m_eff: mi * mj / (mi + mj),
                    v_rel: (vi + wi.cross(&ci)) - (vj + wj.cross(&cj)),
                    omega_i: wi,
                    omega_j: wj,
                    arm_i: ai,
                    arm_j: aj,
                };
                let mut h = h0;
                let res = hertz_mindlin(&input, &k, &opts, &mut h, 1e-5);
                sliding += res.sliding as usize;
                expect.push((
                    res.force,
                    arm_i.cross(&res.force) + res.roll_torque_i,
                    arm_j.cross(&(-res.force)) + res.roll_torque_j,
                    h,
                ));
            }
            // Both branches of the Coulomb cap are exercised.
            assert!(sliding > 2 && sliding < expect.len() - 2, "{sliding} of {} slide", expect.len());
            batch.evaluate(&opts, 1e-5, &mut roll);
            assert_both_lane_kinds(&batch, expect.len(), &hist, &opts, full);
            for (l, (f, ti, tj, h)) in expect.iter().enumerate() {
                let bits = |a: &Vec3| a.map(Real::to_bits);
                assert_eq!(bits(&get3(&batch.f, l)), bits(f), "force, lane {l}, {opts:?}, full {full}");
                assert_eq!(bits(&get3(&batch.ti, l)), bits(ti), "torque i, lane {l}, {opts:?}");
                assert_eq!(bits(&get3(&batch.tj, l)), bits(tj), "torque j, lane {l}, {opts:?}");
                assert_eq!(bits(&batch.xi(l)), bits(&h.xi), "history, lane {l}, {opts:?}");
                if matches!(rolling, RollingModel::Epsd { .. }) {
                    assert_eq!(bits(&roll[l]), bits(&h.roll), "rolling history, lane {l}");
                }
            }
        }
    }

    /// Contacts with their geometry given (the walls' way in) give the scalar law's bits too: force,
    /// torque on the sphere's body, the wall's rolling torque and both histories.
    #[test]
    fn given_geometry_is_bitwise_the_scalar_law() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let m1 = Material::from_youngs(3.0e7, 0.344, 1000.0);
        let steel = Material::from_youngs(2.0e11, 0.3, 7800.0);
        for (opts, uniform, full) in cases() {
            let rolling = opts.rolling;
            let mut batch = PairBatch { full, ..PairBatch::default() };
            let mut hist = vec![ContactHistory::default(); BATCH];
            let mut roll = vec![Vec3::zeros(); BATCH];
            let mut expect = Vec::new();
            let mut sliding = 0;
            let shared = PairConstants::new(
                &m1,
                &steel,
                &PairParams { restitution: 0.5, static_friction: 0.4, rolling_friction: 0.03 },
            );
            for l in 0..BATCH - 5 {
                let mu_r = if l % 3 == 0 { 0.0 } else { rng.random_range(0.0..0.1) };
                let (key, k) = if uniform {
                    (3, shared)
                } else {
                    let p = PairParams {
                        restitution: rng.random_range(0.05..0.95),
                        static_friction: rng.random_range(0.0..0.8),
                        rolling_friction: mu_r,
                    };
                    (l as u32, PairConstants::new(&m1, &steel, &p))
                };
                let (r, m) = (rng.random_range(0.01..0.015), rng.random_range(0.005..0.02));
                let n = v(&mut rng, 1.0).normalize();
                let delta = r * rng.random_range(1e-4..0.03);
                let v_rel = v(&mut rng, if l % 2 == 0 { 2.0 } else { 0.01 });
                let w = if l % 5 == 0 { Vec3::zeros() } else { v(&mut rng, 50.0) };
                let w_wall = if l % 2 == 0 { Vec3::zeros() } else { v(&mut rng, 5.0) };
                let arm = v(&mut rng, 0.02);
                let xi = match l % 4 {
                    0 => Vec3::zeros(),
                    1 => {
                        let x = v(&mut rng, 1e-6);
                        x - n * n.dot(&x)
                    }
                    _ => v(&mut rng, 1e-6),
                };
                let h0 = ContactHistory { xi, roll: v(&mut rng, 1e-5) };
                hist[l] = h0;
                roll[l] = h0.roll;
                // A wall contact's slot numbers the caller's contact list, beyond the batch's lanes;
                // its histories are given by lane.
                let slot = (1_000 + 7 * l) as u32;
                batch.push_given(l as u32, slot, &n, delta, r, m, &v_rel, &w, &w_wall, &arm, &h0.xi, key, &k);
                // The scalar reference: the world's former per-wall-contact code.
                let type_a = matches!(rolling, RollingModel::ConstantTorque);
                let input = ContactInput {
                    normal: n,
                    overlap: delta,
                    r_eff: r,
                    m_eff: m,
                    v_rel,
                    omega_i: w,
                    omega_j: w_wall,
                    arm_i: if type_a && k.mu_r > 0.0 { arm.norm() } else { 0.0 },
                    arm_j: 0.0,
                };
                let mut h = h0;
                let res = hertz_mindlin(&input, &k, &opts, &mut h, 1e-5);
                sliding += res.sliding as usize;
                expect.push((res.force, arm.cross(&res.force) + res.roll_torque_i, res.roll_torque_j, h));
            }
            assert!(sliding > 2 && sliding < expect.len() - 2, "{sliding} of {} slide", expect.len());
            batch.evaluate_given(&opts, 1e-5, &mut roll);
            assert_both_lane_kinds(&batch, expect.len(), &hist, &opts, full);
            for (l, (f, ti, roll_j, h)) in expect.iter().enumerate() {
                let bits = |a: &Vec3| a.map(Real::to_bits);
                assert_eq!(bits(&get3(&batch.f, l)), bits(f), "force, lane {l}, {opts:?}, full {full}");
                assert_eq!(bits(&get3(&batch.ti, l)), bits(ti), "torque, lane {l}, {opts:?}");
                assert_eq!(bits(&batch.roll_j(l, &opts)), bits(roll_j), "wall torque, lane {l}, {opts:?}");
                assert_eq!(bits(&batch.xi(l)), bits(&h.xi), "history, lane {l}, {opts:?}");
                if matches!(rolling, RollingModel::Epsd { .. }) {
                    assert_eq!(bits(&roll[l]), bits(&h.roll), "rolling history, lane {l}");
                }
            }
        }
    }
}
