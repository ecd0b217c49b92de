//! Materials, per-pair contact parameters and the constants of EDEM's Hertz–Mindlin (no slip) model
//! derived from them.

use crate::math::Real;
use serde::{Deserialize, Serialize};

/// Index of a material in a [`MaterialTable`].
pub type MaterialId = u16;

/// Elastic properties and density of a material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// Young's modulus E (Pa).
    pub youngs_modulus_pa: Real,
    /// Poisson's ratio ν (dimensionless, 0 ≤ ν < 0.5).
    pub poisson: Real,
    /// Density ρ (kg/m³); unused for walls.
    pub density_kg_m3: Real,
}

impl Material {
    /// Material from Young's modulus E (Pa), Poisson's ratio and density (kg/m³).
    pub fn from_youngs(youngs_modulus_pa: Real, poisson: Real, density_kg_m3: Real) -> Self {
        Self { youngs_modulus_pa, poisson, density_kg_m3 }
    }

    /// Material from shear modulus G (Pa), Poisson's ratio and density (kg/m³): E = 2G(1+ν).
    pub fn from_shear(shear_modulus_pa: Real, poisson: Real, density_kg_m3: Real) -> Self {
        Self::from_youngs(2.0 * shear_modulus_pa * (1.0 + poisson), poisson, density_kg_m3)
    }

    /// Shear modulus G = E / (2(1+ν)) (Pa).
    pub fn shear_modulus_pa(&self) -> Real {
        self.youngs_modulus_pa / (2.0 * (1.0 + self.poisson))
    }

    /// Checks physical admissibility; the error names the offending field.
    pub fn validate(&self) -> Result<(), InvalidField> {
        // Poisson's ratio first: at ν = −1 a modulus derived from the other is zero.
        if !(self.poisson.is_finite() && self.poisson > -1.0 && self.poisson < 0.5) {
            return Err(InvalidField::new("poisson", "must be in (-1, 0.5)", self.poisson));
        }
        if !(self.youngs_modulus_pa.is_finite() && self.youngs_modulus_pa > 0.0) {
            return Err(InvalidField::new("youngs_modulus_pa", "must be > 0", self.youngs_modulus_pa));
        }
        if !(self.density_kg_m3.is_finite() && self.density_kg_m3 > 0.0) {
            return Err(InvalidField::new("density_kg_m3", "must be > 0", self.density_kg_m3));
        }
        Ok(())
    }
}

/// Interaction parameters of one material pair, as EDEM asks for them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairParams {
    /// Coefficient of restitution e (0 < e ≤ 1).
    pub restitution: Real,
    /// Coefficient of static friction μs (Coulomb limit of the tangential force).
    pub static_friction: Real,
    /// Coefficient of rolling friction μr (dimensionless; a length ratio).
    #[serde(default)]
    pub rolling_friction: Real,
}

impl PairParams {
    /// Checks admissibility; the error names the offending field.
    pub fn validate(&self) -> Result<(), InvalidField> {
        if !(self.restitution.is_finite() && self.restitution > 0.0 && self.restitution <= 1.0) {
            return Err(InvalidField::new("restitution", "must be in (0, 1]", self.restitution));
        }
        if !(self.static_friction.is_finite() && self.static_friction >= 0.0) {
            return Err(InvalidField::new("static_friction", "must be >= 0", self.static_friction));
        }
        if !(self.rolling_friction.is_finite() && self.rolling_friction >= 0.0) {
            return Err(InvalidField::new("rolling_friction", "must be >= 0", self.rolling_friction));
        }
        Ok(())
    }
}

/// A field of [`Material`] or [`PairParams`] outside its admissible range; `Display` reads
/// "`field` must be … (got value)".
#[derive(Clone, Debug, PartialEq)]
pub struct InvalidField {
    /// The field's name, as in the configuration files (`poisson`, `restitution`, ...).
    pub field: &'static str,
    /// What is admitted and what was given.
    pub message: String,
}

impl InvalidField {
    fn new(field: &'static str, requirement: &str, got: Real) -> Self {
        Self { field, message: format!("{field} {requirement} (got {got})") }
    }
}

impl std::fmt::Display for InvalidField {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

/// Rolling resistance model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RollingModel {
    /// No rolling resistance.
    None,
    /// EDEM standard, "type A" constant directional torque: τ_i = −μr F_n R_i ω̂_i, with R_i the distance
    /// from the contact point to body i's centre of mass and ω̂_i body i's own unit angular velocity.
    #[default]
    ConstantTorque,
    /// Elastic–plastic spring–dashpot, "type C" (LIGGGHTS `rolling_model epsd`): k_r = 2.25 k_n μr² R*²,
    /// torque capped at μr R* |F_n|, viscous damping 2 η_r √(I_r k_r) only while below the cap,
    /// I_r = 1.4 m* R*².
    Epsd {
        /// Rolling viscous damping ratio η_r (dimensionless, LIGGGHTS `coefficientRollingViscousDamping`).
        damping_ratio: Real,
    },
}

/// Global options of the contact law.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactOptions {
    /// Rolling resistance model (default: EDEM's constant torque, type A).
    #[serde(default)]
    pub rolling: RollingModel,
    /// Enforce F_n ≥ 0 (no attractive tail at the end of a damped contact). Default `false`, as EDEM:
    /// with the tail the restitution comes out equal to the input e; clamped it comes out higher
    /// (input 0.5 → 0.550, 0.6 → 0.632, 0.7 → 0.718).
    #[serde(default)]
    pub clamp_normal_force: bool,
}

impl Default for ContactOptions {
    fn default() -> Self {
        Self { rolling: RollingModel::ConstantTorque, clamp_normal_force: false }
    }
}

/// √(5/6), the factor of EDEM's damping coefficients.
pub const SQRT_FIVE_SIXTHS: Real = 0.912_870_929_175_276_9;

/// Constants of one material pair, derived once from the two materials and the pair parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairConstants {
    /// Effective Young's modulus E*, 1/E* = (1−ν_i²)/E_i + (1−ν_j²)/E_j (Pa).
    pub e_star: Real,
    /// Effective shear modulus G*, 1/G* = (2−ν_i)/G_i + (2−ν_j)/G_j (Pa).
    pub g_star: Real,
    /// Damping factor −2 √(5/6) β ≥ 0, β = ln e / √(ln² e + π²) (dimensionless).
    pub damping: Real,
    /// √(S_t/S_n) = √(4 G*/E*): the tangential damping coefficient over the normal one.
    pub tangential_damping_ratio: Real,
    /// Static friction coefficient μs.
    pub mu_s: Real,
    /// Rolling friction coefficient μr.
    pub mu_r: Real,
}

impl PairConstants {
    /// Derives the constants of the pair (i, j) (a wall is just another material).
    pub fn new(mi: &Material, mj: &Material, p: &PairParams) -> Self {
        let e_star = 1.0
            / ((1.0 - mi.poisson * mi.poisson) / mi.youngs_modulus_pa
                + (1.0 - mj.poisson * mj.poisson) / mj.youngs_modulus_pa);
        let gi = mi.shear_modulus_pa();
        let gj = mj.shear_modulus_pa();
        let g_star = 1.0 / ((2.0 - mi.poisson) / gi + (2.0 - mj.poisson) / gj);
        let ln_e = p.restitution.ln();
        let beta = ln_e / (ln_e * ln_e + crate::math::PI * crate::math::PI).sqrt();
        Self {
            e_star,
            g_star,
            damping: -2.0 * SQRT_FIVE_SIXTHS * beta,
            tangential_damping_ratio: (4.0 * g_star / e_star).sqrt(),
            mu_s: p.static_friction,
            mu_r: p.rolling_friction,
        }
    }
}

/// The materials of a simulation and the parameters of every pair of them.
#[derive(Clone, Debug, Default)]
pub struct MaterialTable {
    materials: Vec<Material>,
    pairs: Vec<Option<PairParams>>,
    constants: Vec<PairConstants>,
}

impl MaterialTable {
    /// An empty table.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a material and returns its id.
    pub fn add(&mut self, m: Material) -> MaterialId {
        let n_old = self.materials.len();
        self.materials.push(m);
        let n = n_old + 1;
        let mut pairs = vec![None; n * n];
        for i in 0..n_old {
            for j in 0..n_old {
                pairs[i * n + j] = self.pairs[i * n_old + j];
            }
        }
        self.pairs = pairs;
        self.rebuild();
        n_old as MaterialId
    }

    /// Sets the interaction parameters of materials `a` and `b` (symmetric).
    pub fn set_pair(&mut self, a: MaterialId, b: MaterialId, p: PairParams) {
        let n = self.materials.len();
        self.pairs[a as usize * n + b as usize] = Some(p);
        self.pairs[b as usize * n + a as usize] = Some(p);
        self.rebuild();
    }

    /// Number of materials.
    pub fn len(&self) -> usize {
        self.materials.len()
    }

    /// Whether the table has no material.
    pub fn is_empty(&self) -> bool {
        self.materials.is_empty()
    }

    /// A material by id.
    pub fn material(&self, id: MaterialId) -> &Material {
        &self.materials[id as usize]
    }

    /// The parameters of a pair, if set.
    pub fn pair(&self, a: MaterialId, b: MaterialId) -> Option<&PairParams> {
        self.pairs[a as usize * self.materials.len() + b as usize].as_ref()
    }

    /// Derived constants of a pair. Pairs never set get e = 1, μs = μr = 0 constants; use
    /// [`MaterialTable::missing_pairs`] to reject such a table before running.
    #[inline]
    pub fn constants(&self, a: MaterialId, b: MaterialId) -> &PairConstants {
        &self.constants[a as usize * self.materials.len() + b as usize]
    }

    /// [`MaterialTable::constants`] with the pair's index in the table (equal indices, equal
    /// constants).
    #[inline]
    pub(crate) fn constants_keyed(&self, a: MaterialId, b: MaterialId) -> (u32, &PairConstants) {
        let k = a as usize * self.materials.len() + b as usize;
        (k as u32, &self.constants[k])
    }

    /// Pairs (a ≤ b) among `used` whose parameters were never set.
    pub fn missing_pairs(&self, used: &[MaterialId]) -> Vec<(MaterialId, MaterialId)> {
        let mut out = Vec::new();
        for (k, &a) in used.iter().enumerate() {
            for &b in &used[k..] {
                if self.pair(a, b).is_none() {
                    out.push((a.min(b), a.max(b)));
                }
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    fn rebuild(&mut self) {
        let n = self.materials.len();
        let frictionless = PairParams { restitution: 1.0, static_friction: 0.0, rolling_friction: 0.0 };
        self.constants = (0..n * n)
            .map(|k| {
                let (i, j) = (k / n, k % n);
                PairConstants::new(
                    &self.materials[i],
                    &self.materials[j],
                    self.pairs[k].as_ref().unwrap_or(&frictionless),
                )
            })
            .collect();
    }
}

/// Rayleigh time T_R = π R √(ρ/G) / (0.1631 ν + 0.8766) (s) of a sphere of radius R (m).
pub fn rayleigh_time_s(radius_m: Real, m: &Material) -> Real {
    crate::math::PI * radius_m * (m.density_kg_m3 / m.shear_modulus_pa()).sqrt() / (0.1631 * m.poisson + 0.8766)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_billet_time_step_is_about_40_us() {
        // spec/physics.md: R = 12.5 mm, ρ = 244.67, G = 1.08e7, ν = 0.344 → dt = 20 % T_R ≈ 40 µs.
        let m = Material::from_shear(1.08e7, 0.344, 244.67);
        let dt = 0.2 * rayleigh_time_s(0.0125, &m);
        assert!((dt - 40e-6).abs() < 1.5e-6, "dt = {dt}");
    }

    #[test]
    fn beta_of_unit_restitution_is_zero() {
        let m = Material::from_youngs(1e9, 0.3, 1000.0);
        let p = PairParams { restitution: 1.0, static_friction: 0.3, rolling_friction: 0.0 };
        let c = PairConstants::new(&m, &m, &p);
        assert_eq!(c.damping, 0.0);
        // Equal materials: E* = E / (2(1−ν²)), G* = G / (2(2−ν)).
        assert!((c.e_star - 1e9 / (2.0 * (1.0 - 0.09))).abs() < 1e-3);
        let g = m.shear_modulus_pa();
        assert!((c.g_star - g / (2.0 * 1.7)).abs() < 1e-3);
    }
}
