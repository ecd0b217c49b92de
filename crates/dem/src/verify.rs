//! Single-impact verification runs (Chung & Ooi 2011, tests 1–7): one sphere on a rigid plane, or two
//! equal spheres head on, through the full engine (world, walls, contact law, integrator), with the
//! contact's history recorded and the analytic Hertz values beside it.

use crate::boundary::WallShape;
use crate::config::{ConfigError, Source};
use crate::dynamics::ClumpTemplate;
use crate::material::{ContactOptions, Material, MaterialTable, PairParams, RollingModel};
use crate::math::{PI, Quat, Real, Vec3};
use crate::pipeline::{BodySpec, DemWorld, SimParams};
use serde::{Deserialize, Serialize};

/// Which impact.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImpactKind {
    /// A sphere on a rigid plane.
    SpherePlane,
    /// Two equal spheres with equal and opposite velocities (and opposite spins).
    SphereSphere,
}

/// `[impact]` of an impact config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImpactSetup {
    /// Kind of impact.
    pub kind: ImpactKind,
    /// Sphere radius (m).
    pub radius_m: Real,
    /// Speed of each sphere before impact (m/s).
    pub speed_mps: Real,
    /// Incidence angle from the contact normal (degrees, 0 ≤ θ < 90); default 0.
    #[serde(default)]
    pub angle_deg: Real,
    /// Initial spin about the axis normal to the plane of incidence (rad/s); sphere_sphere: the
    /// second sphere spins the opposite way. Default 0.
    #[serde(default)]
    pub spin_radps: Real,
    /// Time step (s); 0 (default) = automatic, t_c/2000 of the analytic Hertz contact time.
    #[serde(default)]
    pub time_step_s: Real,
}

/// `[material]`: give `youngs_modulus_pa` or `shear_modulus_pa`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Young's modulus (Pa).
    #[serde(default)]
    pub youngs_modulus_pa: Option<Real>,
    /// Shear modulus (Pa).
    #[serde(default)]
    pub shear_modulus_pa: Option<Real>,
    /// Poisson's ratio.
    pub poisson: Real,
    /// Density (kg/m³).
    pub density_kg_m3: Real,
}

/// `[contact]` of an impact config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImpactContact {
    /// Coefficient of restitution.
    pub restitution: Real,
    /// Static friction coefficient; default 0.
    #[serde(default)]
    pub static_friction: Real,
    /// Rolling friction coefficient; default 0.
    #[serde(default)]
    pub rolling_friction: Real,
    /// Enforce F_n ≥ 0 (see [`ContactOptions::clamp_normal_force`]); default false.
    #[serde(default)]
    pub clamp_normal_force: bool,
}

/// A whole impact config file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImpactConfig {
    /// The impact.
    pub impact: ImpactSetup,
    /// The sphere material (the plane is rigid).
    pub material: MaterialSpec,
    /// Contact parameters.
    pub contact: ImpactContact,
}

impl ImpactConfig {
    /// Parses and validates a config; errors name file, line and key.
    pub fn from_source(src: &Source) -> Result<Self, ConfigError> {
        let c: Self = src.parse()?;
        let i = &c.impact;
        let pos = |v: Real| v.is_finite() && v > 0.0;
        if !pos(i.radius_m) {
            return Err(src.invalid("impact.radius_m", "must be > 0"));
        }
        if !pos(i.speed_mps) {
            return Err(src.invalid("impact.speed_mps", "must be > 0"));
        }
        if !(i.angle_deg.is_finite() && (0.0..90.0).contains(&i.angle_deg)) {
            return Err(src.invalid("impact.angle_deg", "must be in [0, 90)"));
        }
        if !i.spin_radps.is_finite() {
            return Err(src.invalid("impact.spin_radps", "must be finite"));
        }
        if !(i.time_step_s.is_finite() && i.time_step_s >= 0.0) {
            return Err(src.invalid("impact.time_step_s", "must be >= 0 (0 = automatic)"));
        }
        match (c.material.youngs_modulus_pa, c.material.shear_modulus_pa) {
            (Some(_), Some(_)) => {
                return Err(
                    src.invalid("material.shear_modulus_pa", "give youngs_modulus_pa or shear_modulus_pa, not both")
                );
            }
            (None, None) => return Err(src.invalid("material", "needs youngs_modulus_pa or shear_modulus_pa")),
            _ => {}
        }
        if let Err(e) = c.sphere_material().validate() {
            // E stands for the G it came from.
            let field = match e.field {
                "youngs_modulus_pa" if c.material.youngs_modulus_pa.is_none() => "shear_modulus_pa",
                f => f,
            };
            return Err(src.invalid(&format!("material.{field}"), e.message));
        }
        if let Err(e) = c.pair_params().validate() {
            return Err(src.invalid(&format!("contact.{}", e.field), e.message));
        }
        Ok(c)
    }

    /// The sphere's material.
    pub fn sphere_material(&self) -> Material {
        let m = &self.material;
        match (m.youngs_modulus_pa, m.shear_modulus_pa) {
            (Some(e), _) => Material::from_youngs(e, m.poisson, m.density_kg_m3),
            (None, Some(g)) => Material::from_shear(g, m.poisson, m.density_kg_m3),
            (None, None) => Material::from_youngs(Real::NAN, m.poisson, m.density_kg_m3),
        }
    }

    /// The pair parameters.
    pub fn pair_params(&self) -> PairParams {
        PairParams {
            restitution: self.contact.restitution,
            static_friction: self.contact.static_friction,
            rolling_friction: self.contact.rolling_friction,
        }
    }
}

/// Analytic Hertz values of a normal impact.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct HertzAnalytic {
    /// Contact duration t_c = 2.868 (m*² / (R* E*² v0))^{1/5} (s).
    pub contact_time_s: Real,
    /// Maximum overlap δ_max = (15 m* v0² / (16 E* √R*))^{2/5} (m).
    pub max_overlap_m: Real,
    /// Maximum force F_max = 4/3 E* √R* δ_max^{3/2} (N).
    pub max_normal_force_n: Real,
}

impl HertzAnalytic {
    /// For effective mass m* (kg), radius R* (m), modulus E* (Pa) and normal approach speed v0 (m/s).
    pub fn new(m_eff: Real, r_eff: Real, e_star: Real, v0: Real) -> Self {
        let d = (15.0 * m_eff * v0 * v0 / (16.0 * e_star * r_eff.sqrt())).powf(0.4);
        Self {
            contact_time_s: 2.868 * (m_eff * m_eff / (r_eff * e_star * e_star * v0)).powf(0.2),
            max_overlap_m: d,
            max_normal_force_n: 4.0 / 3.0 * e_star * r_eff.sqrt() * d.powf(1.5),
        }
    }
}

/// One recorded step of the contact.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct HistoryRow {
    /// Time since the start of the run (s).
    pub time_s: Real,
    /// Overlap (m; negative = gap).
    pub overlap_m: Real,
    /// Normal force on sphere 1 (N).
    pub normal_force_n: Real,
    /// Magnitude of the tangential force on sphere 1 (N).
    pub tangential_force_n: Real,
}

/// Outcome of an impact run (velocities of sphere 1; the normal points from the plane or the second
/// sphere towards sphere 1; the tangential direction is the incidence direction).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ImpactResult {
    /// Measured contact duration, zero crossings of the overlap interpolated (s).
    pub contact_time_s: Real,
    /// Largest overlap (m).
    pub max_overlap_m: Real,
    /// Largest normal force (N).
    pub max_normal_force_n: Real,
    /// Normal coefficient of restitution −v_n'/v_n of the relative centre velocity.
    pub restitution_normal: Real,
    /// Centre-of-mass tangential velocity after / before (`None` when the incidence is normal).
    pub tangential_restitution: Option<Real>,
    /// Angular velocity of sphere 1 after the impact, about the spin axis (rad/s).
    pub rebound_angular_velocity_radps: Real,
    /// Rebound angle of sphere 1's centre velocity from the normal (deg).
    pub rebound_angle_deg: Real,
    /// Normal velocity of sphere 1 before and after (m/s; sign: along the normal).
    pub normal_velocity_mps: [Real; 2],
    /// Tangential velocity of sphere 1 before and after (m/s).
    pub tangential_velocity_mps: [Real; 2],
    /// Tangential velocity of sphere 1's contact point before and after (m/s): v_t − R ω (plane).
    pub contact_point_velocity_mps: [Real; 2],
    /// The analytic Hertz values for this impact (normal component of the approach speed).
    pub analytic: HertzAnalytic,
    /// Time step used (s).
    pub time_step_s: Real,
    /// The contact, step by step (from a little before first touch to release).
    #[serde(skip)]
    pub history: Vec<HistoryRow>,
}

/// Runs one impact through the engine.
pub fn run_impact(c: &ImpactConfig) -> ImpactResult {
    let i = &c.impact;
    let r = i.radius_m;
    let mat = c.sphere_material();
    let mut mats = MaterialTable::new();
    let sphere = mats.add(mat.clone());
    // A rigid plane: E → ∞ makes its compliance vanish in E* and G*.
    let rigid = mats.add(Material::from_youngs(1e40, mat.poisson, 1.0));
    let pp = c.pair_params();
    mats.set_pair(sphere, sphere, pp);
    mats.set_pair(sphere, rigid, pp);
    let theta = i.angle_deg.to_radians();
    let vn = i.speed_mps * theta.cos();
    let vt = i.speed_mps * theta.sin();
    let tpl = ClumpTemplate::sphere(r, mat.density_kg_m3);
    let m = tpl.mass_kg;
    let (m_eff, r_eff, e_star, v0) = match i.kind {
        ImpactKind::SpherePlane => (m, r, mats.constants(sphere, rigid).e_star, vn),
        ImpactKind::SphereSphere => (0.5 * m, 0.5 * r, mats.constants(sphere, sphere).e_star, 2.0 * vn),
    };
    let analytic = HertzAnalytic::new(m_eff, r_eff, e_star, v0);
    let dt = if i.time_step_s > 0.0 { i.time_step_s } else { analytic.contact_time_s / 2000.0 };
    let mut params = SimParams::new(dt);
    params.gravity_mps2 = [0.0; 3];
    params.contact = ContactOptions {
        rolling: if c.contact.rolling_friction > 0.0 { RollingModel::ConstantTorque } else { RollingModel::None },
        clamp_normal_force: c.contact.clamp_normal_force,
    };
    params.skin_m = Some(0.5 * r);
    let mut w = DemWorld::new(params, mats);
    let t = w.add_template(tpl);
    // Start a few steps before the touch.
    let gap = v0 * 20.0 * dt;
    let spin = Vec3::new(0.0, i.spin_radps, 0.0);
    // Normal = +z for sphere 1; tangential = +x.
    match i.kind {
        ImpactKind::SpherePlane => {
            w.add_fixed_wall("plane", WallShape::Plane { point: Vec3::zeros(), normal: Vec3::z() }, rigid);
            w.add_body(&BodySpec {
                template: t,
                material: sphere,
                position: Vec3::new(0.0, 0.0, r + gap),
                orientation: Quat::identity(),
                velocity: Vec3::new(vt, 0.0, -vn),
                omega: spin,
            });
        }
        ImpactKind::SphereSphere => {
            let h = r + 0.5 * gap;
            w.add_body(&BodySpec {
                template: t,
                material: sphere,
                position: Vec3::new(0.0, 0.0, h),
                orientation: Quat::identity(),
                velocity: Vec3::new(vt, 0.0, -vn),
                omega: spin,
            });
            w.add_body(&BodySpec {
                template: t,
                material: sphere,
                position: Vec3::new(0.0, 0.0, -h),
                orientation: Quat::identity(),
                velocity: Vec3::new(-vt, 0.0, vn),
                omega: -spin,
            });
        }
    }
    // Bodies by id (0 = sphere 1, 1 = sphere 2): indices are the engine's to reorder.
    let state = |w: &DemWorld, id: u64| w.body_state(id).expect("impact bodies are never removed");
    let overlap = |w: &DemWorld| -> Real {
        let a = state(w, 0).position;
        match i.kind {
            ImpactKind::SpherePlane => r - a.z,
            ImpactKind::SphereSphere => 2.0 * r - (a - state(w, 1).position).norm(),
        }
    };
    let mut history = Vec::new();
    let mut touched = false;
    let mut prev = (0.0, overlap(&w));
    let (mut t_start, mut t_end) = (Real::NAN, Real::NAN);
    let max_steps = (200.0 * analytic.contact_time_s / dt) as u64 + 10_000;
    let s0 = state(&w, 0);
    for _ in 0..max_steps {
        w.step();
        let d = overlap(&w);
        let s = state(&w, 0);
        let f = s.contact_force;
        history.push(HistoryRow {
            time_s: w.time(),
            overlap_m: d,
            normal_force_n: f.z,
            tangential_force_n: (f.x * f.x + f.y * f.y).sqrt(),
        });
        if !touched && d > 0.0 {
            touched = true;
            t_start = prev.0 + (w.time() - prev.0) * (-prev.1) / (d - prev.1);
        } else if touched && d <= 0.0 {
            t_end = prev.0 + (w.time() - prev.0) * prev.1 / (prev.1 - d);
            break;
        }
        prev = (w.time(), d);
    }
    // One more step so that the last force (if any) is applied and the velocities are final.
    w.step();
    let s1 = state(&w, 0);
    let rel_n = |s: &crate::pipeline::BodyState, other: Option<crate::pipeline::BodyState>| match other {
        Some(o) => s.velocity.z - o.velocity.z,
        None => s.velocity.z,
    };
    let other0 = (i.kind == ImpactKind::SphereSphere).then(|| Vec3::new(-vt, 0.0, vn));
    let vrel_before = match other0 {
        Some(o) => s0.velocity.z - o.z,
        None => s0.velocity.z,
    };
    let other1 = (i.kind == ImpactKind::SphereSphere).then(|| state(&w, 1));
    let vrel_after = rel_n(&s1, other1);
    let max_overlap = history.iter().map(|h| h.overlap_m).fold(Real::NEG_INFINITY, Real::max);
    let max_fn = history.iter().map(|h| h.normal_force_n).fold(Real::NEG_INFINITY, Real::max);
    // Tangential contact-point velocity of sphere 1: v_x + (ω × (−R ẑ))_x = v_x − R ω_y.
    let cp = |s: &crate::pipeline::BodyState| s.velocity.x - r * s.omega.y;
    ImpactResult {
        contact_time_s: t_end - t_start,
        max_overlap_m: max_overlap,
        max_normal_force_n: max_fn,
        restitution_normal: -vrel_after / vrel_before,
        tangential_restitution: (vt.abs() > 0.0).then(|| s1.velocity.x / s0.velocity.x),
        rebound_angular_velocity_radps: s1.omega.y,
        rebound_angle_deg: s1.velocity.x.atan2(s1.velocity.z).to_degrees(),
        normal_velocity_mps: [s0.velocity.z, s1.velocity.z],
        tangential_velocity_mps: [s0.velocity.x, s1.velocity.x],
        contact_point_velocity_mps: [cp(&s0), cp(&s1)],
        analytic,
        time_step_s: dt,
        history,
    }
}

/// Convenience: an impact config in code.
pub fn impact_config(
    kind: ImpactKind,
    radius_m: Real,
    speed_mps: Real,
    angle_deg: Real,
    material: Material,
    contact: ImpactContact,
) -> ImpactConfig {
    ImpactConfig {
        impact: ImpactSetup { kind, radius_m, speed_mps, angle_deg, spin_radps: 0.0, time_step_s: 0.0 },
        material: MaterialSpec {
            youngs_modulus_pa: Some(material.youngs_modulus_pa),
            shear_modulus_pa: None,
            poisson: material.poisson,
            density_kg_m3: material.density_kg_m3,
        },
        contact,
    }
}

/// Rigid-body sliding expectation of Chung & Ooi test 4: tangential restitution 1 − μ(1+e)/tan θ and
/// rebound spin 5 μ (1+e) v_n / (2R) (rad/s), valid in gross sliding.
pub fn sliding_expectation(mu: Real, e: Real, angle_deg: Real, speed_mps: Real, radius_m: Real) -> (Real, Real) {
    let th = angle_deg.to_radians();
    let vn = speed_mps * th.cos();
    (1.0 - mu * (1.0 + e) / th.tan(), 5.0 * mu * (1.0 + e) * vn / (2.0 * radius_m))
}

/// Angle (deg) above which a sphere slides throughout an impact on a plane: tan θ = 3.5 μ (1+e).
pub fn sliding_threshold_deg(mu: Real, e: Real) -> Real {
    (3.5 * mu * (1.0 + e)).atan() * 180.0 / PI
}
