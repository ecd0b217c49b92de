//! The angle-of-repose test (paper section 2.4): billets generated in a bottomless steel cylinder on a
//! steel floor settle; the cylinder is lifted and the billets flow out into a pile; when the pile is at
//! rest its angle is measured two ways: atan(H / R_b) from height and base radius (the paper's physical
//! method) and EDEM's slice method (straight lines fitted to the surface profile of a slice through
//! the pile's axis, both sides, averaged).

use crate::config::{Measure, ReposeConfig};
use crate::filling::material_table;
use crate::stats::fit_line;
use canetwin_dem::DemWorld;
use canetwin_dem::boundary::{KinematicBody, Motion, Wall, WallShape};
use canetwin_dem::factory::ParticleFactory;
use canetwin_dem::math::{Aabb, Real, Vec3};
use serde::Serialize;

/// Errors of the test and of the measurement.
#[derive(Debug, thiserror::Error)]
pub enum ReposeError {
    /// The pile did not come to rest in time.
    #[error("{0}")]
    NotAtRest(String),
    /// Too few profile points to fit a side of the pile.
    #[error("slice method: {0}")]
    Profile(String),
}

/// One side of the pile's slice profile.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SideProfile {
    /// Profile points: (distance from the axis (m), surface height (m)), one per bin.
    pub points: Vec<(Real, Real)>,
    /// The points used for the fit (between toe and cap).
    pub fitted: Vec<(Real, Real)>,
    /// Fitted line z = intercept + slope · r: (intercept (m), slope).
    pub line: (Real, Real),
    /// Angle of the fitted line (degrees).
    pub angle_deg: Real,
}

/// The measured pile.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PileMeasure {
    /// Slice-fit angle (degrees): mean over the left and right profiles of every slice.
    pub angle_deg: Real,
    /// Sample standard deviation of those profile angles (degrees).
    pub angle_sd_deg: Real,
    /// The paper's single slice (the x–z plane through the axis): mean of its two sides (degrees).
    pub angle_single_slice_deg: Real,
    /// Mean of the left (−) sides of the slices (degrees).
    pub left_angle_deg: Real,
    /// Mean of the right (+) sides (degrees).
    pub right_angle_deg: Real,
    /// (left, right) angle of each slice, by azimuth (degrees).
    pub slice_angles_deg: Vec<(Real, Real)>,
    /// atan(H / R_b) (degrees).
    pub angle_height_radius_deg: Real,
    /// Pile height H: highest sphere top (m).
    pub pile_height_m: Real,
    /// Base radius R_b (m): the `base_quantile` of the spheres' outer radial extent.
    pub pile_radius_m: Real,
    /// Left side (x < 0) of the first slice (the x–z plane).
    pub left: SideProfile,
    /// Right side (x > 0) of the first slice.
    pub right: SideProfile,
}

fn quantile(v: &mut [Real], q: Real) -> Real {
    v.sort_by(|a, b| a.total_cmp(b));
    let k = ((q * v.len() as Real).ceil() as usize).clamp(1, v.len()) - 1;
    v[k]
}

/// Measures a pile about the vertical axis through `axis_xy` from its billets: for each billet, its
/// centre of mass and its spheres (centre, radius) (m).
pub fn measure_pile(
    billets: &[(Vec3, Vec<(Vec3, Real)>)],
    axis_xy: (Real, Real),
    m: &Measure,
) -> Result<PileMeasure, ReposeError> {
    let spheres: Vec<(Vec3, Real)> = billets.iter().flat_map(|(_, s)| s.iter().copied()).collect();
    if spheres.is_empty() {
        return Err(ReposeError::Profile("no billets".into()));
    }
    let rel = |p: &Vec3| (p.x - axis_xy.0, p.y - axis_xy.1);
    let height = spheres.iter().map(|(c, r)| c.z + r).fold(Real::NEG_INFINITY, Real::max);
    let mut extents: Vec<Real> = spheres
        .iter()
        .map(|(c, r)| {
            let (x, y) = rel(c);
            x.hypot(y) + r
        })
        .collect();
    let radius = quantile(&mut extents, m.base_quantile);
    // Slices through the axis at `slices` azimuths (0°, 180°/n, …): billets whose centre of mass lies
    // within half the thickness of the slice's mid-plane; each slice gives a left and a right profile.
    let half = 0.5 * m.slice_thickness_m;
    let n_slices = m.slices.max(1);
    let mut slices = Vec::new();
    for k in 0..n_slices {
        let phi = canetwin_dem::math::PI * k as Real / n_slices as Real;
        let (sp, cp) = phi.sin_cos();
        let mut bins: std::collections::BTreeMap<i64, Real> = std::collections::BTreeMap::new();
        for (com, sph) in billets {
            let (x, y) = rel(com);
            if (-sp * x + cp * y).abs() > half {
                continue;
            }
            for (c, r) in sph {
                let (x, y) = rel(c);
                let u = cp * x + sp * y;
                let k = (u / m.bin_width_m).floor() as i64;
                let e = bins.entry(k).or_insert(Real::NEG_INFINITY);
                *e = e.max(c.z + r);
            }
        }
        let side = |left: bool| -> Result<SideProfile, ReposeError> {
            let points: Vec<(Real, Real)> = bins
                .iter()
                .filter(|(k, _)| if left { **k < 0 } else { **k >= 0 })
                .map(|(k, z)| (((*k as Real) + 0.5).abs() * m.bin_width_m, *z))
                .collect();
            let fitted: Vec<(Real, Real)> = points
                .iter()
                .copied()
                .filter(|(_, z)| *z >= m.toe_fraction * height && *z <= m.cap_fraction * height)
                .collect();
            let name = format!("slice at {:.0}°, {} side", phi.to_degrees(), if left { "left" } else { "right" });
            if fitted.len() < 3 {
                return Err(ReposeError::Profile(format!(
                    "{name}: {} profile points between toe and cap (need 3)",
                    fitted.len()
                )));
            }
            let line = fit_line(&fitted).ok_or_else(|| ReposeError::Profile(format!("{name}: degenerate profile")))?;
            Ok(SideProfile { angle_deg: (-line.1).atan().to_degrees(), points, fitted, line })
        };
        slices.push((side(true)?, side(false)?));
    }
    let angles: Vec<Real> = slices.iter().flat_map(|(l, r)| [l.angle_deg, r.angle_deg]).collect();
    let lefts: Vec<Real> = slices.iter().map(|(l, _)| l.angle_deg).collect();
    let rights: Vec<Real> = slices.iter().map(|(_, r)| r.angle_deg).collect();
    let slice_angles_deg = slices.iter().map(|(l, r)| (l.angle_deg, r.angle_deg)).collect();
    let (left, right) = slices.swap_remove(0);
    Ok(PileMeasure {
        angle_deg: crate::stats::mean(&angles),
        angle_sd_deg: crate::stats::sample_sd(&angles),
        angle_single_slice_deg: 0.5 * (left.angle_deg + right.angle_deg),
        left_angle_deg: crate::stats::mean(&lefts),
        right_angle_deg: crate::stats::mean(&rights),
        slice_angles_deg,
        angle_height_radius_deg: (height / radius).atan().to_degrees(),
        pile_height_m: height,
        pile_radius_m: radius,
        left,
        right,
    })
}

/// Result of the test.
#[derive(Clone, Debug, Serialize)]
pub struct ReposeOutcome {
    /// The measurement.
    pub pile: PileMeasure,
    /// Billets in the pile.
    pub billets: u32,
    /// When the cylinder started to lift (s).
    pub lift_start_s: Real,
    /// When the pile was found at rest (s).
    pub sim_time_s: Real,
    /// Time step (s).
    pub time_step_s: Real,
    /// Steps.
    pub steps: u64,
    /// Sphere-steps.
    pub sphere_steps: u64,
    /// Kinetic energy at the end (J).
    pub kinetic_energy_j: Real,
}

/// Billets of a world: centre of mass and spheres.
pub fn billets_of(world: &DemWorld) -> Vec<(Vec3, Vec<(Vec3, Real)>)> {
    (0..world.body_count()).map(|k| (world.body_state_at(k).position, world.body_spheres(k).collect())).collect()
}

/// Runs the test; `progress(t_s, phase)` is called about every 0.05 s of simulated time. Returns the
/// outcome, or why there is none (the pile not at rest by `measure.max_time_s`, or too small to
/// measure), and in either case the final world (the pile as far as it got, worth keeping).
pub fn run_repose(
    cfg: &ReposeConfig,
    progress: &mut dyn FnMut(Real, &str),
) -> (Result<ReposeOutcome, ReposeError>, DemWorld) {
    let (materials, contacts) = (cfg.effective_materials(), cfg.effective_contacts());
    let (mats, ids) = material_table(&materials, &contacts);
    let domain = Aabb::new(Vec3::new(-5.0, -5.0, -1.0), Vec3::new(5.0, 5.0, 5.0));
    let mut world = DemWorld::new(cfg.simulation.world_params(cfg.time_step_s(), domain), mats);
    world.add_fixed_wall("floor", WallShape::Plane { point: Vec3::zeros(), normal: Vec3::z() }, ids.steel);
    let c = &cfg.cylinder;
    let radius = 0.5 * c.inner_diameter_m;
    let mut cyl = KinematicBody::new("cylinder", Motion::Translation { velocity_mps: [0.0, 0.0, c.lift_speed_mps] });
    cyl.start_time_s = Real::INFINITY;
    let cyl_id = world.add_kinematic(cyl);
    world.add_wall(Wall {
        name: "cylinder".into(),
        shape: WallShape::Cylinder {
            point: Vec3::zeros(),
            axis: Vec3::z(),
            radius,
            inside: true,
            extent: Some([0.0, c.height_m]),
        },
        material: ids.steel,
        body: cyl_id,
    });
    let b = &cfg.effective_billets();
    let shape = cfg.billet_shape();
    let half = radius / 2.0_f64.sqrt() - 0.002;
    let region = Aabb::new(Vec3::new(-half, -half, 0.01), Vec3::new(half, half, c.height_m - 0.02));
    let mut factory = ParticleFactory::new(
        shape,
        b.diameter(),
        materials.billet.density_kg_m3,
        ids.billet,
        region,
        b.rate_per_s,
        b.count as usize,
        cfg.simulation.seed,
    );
    let dt = world.params.time_step_s;
    let m = &cfg.measure;
    let check_every = ((0.01 / dt).round() as u64).max(1);
    let mut last_insert = 0.0;
    let mut lift_start: Option<Real> = None;
    let mut released_at: Option<Real> = None;
    let mut sphere_steps = 0u64;
    let mut next_progress = 0.0;
    let mut ids_buf = Vec::new();
    loop {
        let t = world.time();
        if world.steps().is_multiple_of(check_every) {
            if !factory.done() {
                if factory.insert_due(&mut world, &mut ids_buf) > 0 {
                    last_insert = t;
                }
            } else if lift_start.is_none() {
                if t - last_insert >= m.min_settle_s && world.kinetic_energy() < m.rest_kinetic_energy_j {
                    let k = world.kinematic_mut(cyl_id);
                    k.start_time_s = t;
                    lift_start = Some(t);
                }
            } else if let Some(t0) = lift_start {
                let bottom = c.lift_speed_mps * (t - t0);
                let top = (0..world.body_count())
                    .flat_map(|k| world.body_spheres(k).map(|(p, r)| p.z + r).collect::<Vec<_>>())
                    .fold(0.0, Real::max);
                if released_at.is_none() && bottom > top {
                    released_at = Some(t);
                }
                if let Some(tr) = released_at
                    && t - tr >= m.min_settle_s
                    && world.kinetic_energy() < m.rest_kinetic_energy_j
                {
                    break;
                }
            }
            if t > m.max_time_s {
                let e = ReposeError::NotAtRest(format!(
                    "the pile was not at rest after {:.1} s (kinetic energy {:.3e} J, threshold {:.3e} J): raise measure.max_time_s or measure.rest_kinetic_energy_j",
                    t,
                    world.kinetic_energy(),
                    m.rest_kinetic_energy_j
                ));
                return (Err(e), world);
            }
        }
        world.step();
        sphere_steps += world.sphere_count() as u64;
        if world.time() >= next_progress {
            let phase = match (lift_start, released_at) {
                (None, _) => "filling",
                (Some(_), None) => "lifting",
                (Some(_), Some(_)) => "settling",
            };
            progress(world.time(), phase);
            next_progress += 0.05;
        }
    }
    let billets = billets_of(&world);
    let pile = match measure_pile(&billets, (0.0, 0.0), m) {
        Ok(p) => p,
        Err(e) => return (Err(e), world),
    };
    let outcome = ReposeOutcome {
        pile,
        billets: billets.len() as u32,
        lift_start_s: lift_start.unwrap_or(0.0),
        sim_time_s: world.time(),
        time_step_s: dt,
        steps: world.steps(),
        sphere_steps,
        kinetic_energy_j: world.kinetic_energy(),
    };
    (Ok(outcome), world)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Spheres filling a cone of base radius `rb` and slope `alpha_deg` on a hexagonal-ish grid, as
    /// one-sphere "billets".
    fn cone(rb: Real, alpha_deg: Real, r: Real) -> Vec<(Vec3, Vec<(Vec3, Real)>)> {
        let t = alpha_deg.to_radians().tan();
        let mut out = Vec::new();
        let step = 2.0 * r;
        let n = (rb / step).ceil() as i64 + 1;
        for i in -n..=n {
            for j in -n..=n {
                let (x, y) = (i as Real * step, j as Real * step);
                let rho = x.hypot(y);
                let surface = (rb - rho) * t;
                let mut z = r;
                while z + r <= surface + 1e-12 {
                    let c = Vec3::new(x, y, z);
                    out.push((c, vec![(c, r)]));
                    z += step;
                }
            }
        }
        out
    }

    #[test]
    fn synthetic_cone_angles() {
        for alpha in [25.0, 30.51, 36.0] {
            let pile = cone(0.3, alpha, 0.004);
            let m = Measure { base_quantile: 1.0, bin_width_m: 0.008, slice_thickness_m: 0.01, ..Measure::default() };
            let p = measure_pile(&pile, (0.0, 0.0), &m).unwrap();
            // The profile of stacked spheres under a cone lies within one grid step below its surface;
            // the fitted slope is unbiased up to that staircase, about 2 % here.
            assert!((p.angle_deg - alpha).abs() < 1.0, "slice {alpha}: {}", p.angle_deg);
            assert!((p.left.angle_deg - p.right.angle_deg).abs() < 1.0);
            assert!((p.angle_single_slice_deg - alpha).abs() < 1.0 && p.slice_angles_deg.len() == 4);
            assert!(p.angle_sd_deg < 1.0);
            assert!((p.angle_height_radius_deg - alpha).abs() < 1.5, "H/R {alpha}: {}", p.angle_height_radius_deg);
        }
    }

    #[test]
    fn too_small_a_pile_is_an_error() {
        let pile = cone(0.02, 30.0, 0.004);
        assert!(measure_pile(&pile, (0.0, 0.0), &Measure::default()).is_err());
    }
}
