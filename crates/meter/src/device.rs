//! The seed-metering device in the DEM world: seed box (side walls, back wall, sloped floor), chain
//! plate, the moving chain with its two sprockets, and the rake bars as kinematic bodies driven by a
//! chain position.
//!
//! World frame: x across the chain (box width), y horizontal from the chain into the box, z up; the
//! lower sprocket's axis is the x axis, at the height of the floor's lowest point. The box stays where
//! it is when the chain angle changes; the chain turns about the lower sprocket's axis.

use crate::chain::{ChainFrame, ChainLoop, ChainState};
use crate::config::{SeedFillingConfig, StlDevice};
use canetwin_dem::DemWorld;
use canetwin_dem::boundary::{KinematicBody, KinematicId, Motion, TriMesh, Wall, WallShape};
use canetwin_dem::material::MaterialId;
use canetwin_dem::math::{Quat, Real, Vec3};
use std::sync::Arc;

/// Errors of building the device.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// An STL file could not be used.
    #[error("device STL: {0}")]
    Mesh(#[from] canetwin_dem::boundary::MeshError),
    /// A fill-related extension is on that the surrogate has no calibrated effect for.
    #[error(transparent)]
    Uncalibrated(#[from] crate::surrogate::Uncalibrated),
}

/// `m` with every vertex's z (m) multiplied by `factor` (a bar made lower along its normal).
pub fn scaled_z(m: &TriMesh, factor: Real) -> TriMesh {
    let v = m.vertices.iter().map(|p| Vec3::new(p.x, p.y, p.z * factor)).collect();
    TriMesh::new(v, m.triangles.clone()).expect("a mesh scaled by a positive factor keeps its area")
}

/// The rectangle `corner + i·e1 + j·e2` (i, j ∈ [0, 1]; e1 ⟂ e2, m) as an analytic wall.
fn rectangle(corner: Vec3, e1: Vec3, e2: Vec3) -> WallShape {
    WallShape::rectangle(corner, e1, e2).expect("the device's plates have perpendicular edges of some length")
}

/// The floor as a triangle mesh without valley lines: z = √((a·x')² + (b·y')²) with a = tan(side slope),
/// b = tan(back slope), x' = max(|x| − flat/2, 0), y' = max(y − R, 0). Along x it has the side slope,
/// along y the back slope, and in between it turns smoothly (an elliptic cone with its apex at the chain
/// foot), where two planes would meet in a valley shallower than either (26° for two 35° faces).
/// Extends from 0.25 m in front of the chain foot to the back wall, 1 cm cells.
pub fn rounded_floor(b: &crate::config::SeedBox, r: Real, half_width: Real, back_y: Real) -> TriMesh {
    let (ta, tb) = (b.floor_side_slope_deg.to_radians().tan(), b.floor_back_slope_deg.to_radians().tan());
    let fw = 0.5 * b.floor_flat_width_m;
    let (y0, y1) = (r - 0.25, back_y + 0.02);
    let (x0, x1) = (-half_width - 0.02, half_width + 0.02);
    let (nx, ny) = (((x1 - x0) / 0.01).ceil() as usize, ((y1 - y0) / 0.01).ceil() as usize);
    let mut m = TriMesh::grid_rectangle([x0, y0], [x1, y1], 0.0, nx, ny);
    for v in &mut m.vertices {
        let xp = (v.x.abs() - fw).max(0.0);
        let yp = (v.y - r).max(0.0);
        v.z = ((ta * xp).powi(2) + (tb * yp).powi(2)).sqrt();
    }
    TriMesh::new(m.vertices, m.triangles).expect("the floor has area")
}

/// The device's geometry and its kinematic bodies in a world.
#[derive(Clone, Debug)]
pub struct Device {
    /// The chain's pitch-line loop.
    pub chain: ChainLoop,
    /// Rake bars: kinematic bodies, in chain order (`bar_index` 0..).
    pub bars: Vec<KinematicId>,
    /// Arc length between successive bars (m).
    pub bar_spacing_m: Real,
    /// Arc length of bar 0's upper face at zero travel (m).
    pub bar_phase_m: Real,
    /// Arc length of the counting line (m).
    pub counting_s_m: Real,
    /// Chain width (m).
    pub chain_width_m: Real,
    /// Bar height above the chain surface (m).
    pub bar_height_m: Real,
    /// The kinematic body that carries the seed box's walls and floor and the fixed chain plates when
    /// `[extensions.box_vibration]` is on (vertical displacement A sin(2π f t)); `None`: they are fixed.
    pub box_body: Option<KinematicId>,
    /// The moving chain strip of the upward run, and the two sprockets (lower, upper).
    chain_body: KinematicId,
    surface_moves: bool,
    sprockets: [KinematicId; 2],
    /// Box volume: |x| ≤ half width, y ≤ back, z ≤ top.
    half_width_m: Real,
    back_y_m: Real,
    top_z_m: Real,
}

impl Device {
    /// Builds the device into `world` with walls of material `steel`, the bars at zero travel.
    pub fn build(cfg: &SeedFillingConfig, world: &mut DemWorld, steel: MaterialId) -> Result<Self, DeviceError> {
        let c = &cfg.chain;
        let b = &cfg.seed_box;
        let r = c.pitch_radius_m();
        let cd = c.centre_distance_m();
        let chain = ChainLoop::new(Vec3::zeros(), c.angle_deg, cd, r);
        let (hw, cw) = (0.5 * b.width_m, 0.5 * c.width_m);
        // The chain plane at its foot for θ = 90° is y = R: the box depth is measured from there.
        let back_y = r + b.depth_m;
        let mut top_z = b.height_m;
        let mut half_width = hw;
        let mut back = back_y;
        // The box's walls, floor and the fixed chain plates: each on a fixed body of its own, or all on
        // one body vibrating vertically (`[extensions.box_vibration]`).
        let box_body = cfg.extensions.box_vibration.as_ref().map(|v| {
            world.add_kinematic(KinematicBody::new(
                "seed box",
                Motion::Vibration {
                    amplitude_m: [0.0, 0.0, v.amplitude_m],
                    frequency_hz: v.frequency_hz,
                    phase_rad: 0.0,
                },
            ))
        });
        let add_box_wall = |world: &mut DemWorld, name: &str, shape: WallShape| match box_body {
            None => {
                world.add_fixed_wall(name, shape, steel);
            }
            Some(body) => {
                world.add_wall(Wall { name: name.into(), shape, material: steel, body });
            }
        };
        match &cfg.stl {
            None => {
                let plane = |n: Vec3, p: Vec3| WallShape::Plane { point: p, normal: n.normalize() };
                add_box_wall(world, "box side -x", plane(Vec3::x(), Vec3::new(-hw, 0.0, 0.0)));
                add_box_wall(world, "box side +x", plane(-Vec3::x(), Vec3::new(hw, 0.0, 0.0)));
                add_box_wall(world, "box back", plane(-Vec3::y(), Vec3::new(0.0, back_y, 0.0)));
                if b.floor_rounded {
                    let m = rounded_floor(b, r, hw, back_y);
                    add_box_wall(world, "floor", WallShape::Mesh(Arc::new(m)));
                } else {
                    let (sb, cb) = b.floor_back_slope_deg.to_radians().sin_cos();
                    add_box_wall(world, "floor back slope", plane(Vec3::new(0.0, -sb, cb), Vec3::new(0.0, r, 0.0)));
                    let (ss, cs) = b.floor_side_slope_deg.to_radians().sin_cos();
                    let fw = 0.5 * b.floor_flat_width_m;
                    add_box_wall(world, "floor side +x", plane(Vec3::new(-ss, 0.0, cs), Vec3::new(fw, 0.0, 0.0)));
                    add_box_wall(world, "floor side -x", plane(Vec3::new(ss, 0.0, cs), Vec3::new(-fw, 0.0, 0.0)));
                }
            }
            Some(StlDevice { seed_box, scale, .. }) => {
                let m = TriMesh::from_stl(seed_box, *scale)?;
                let lo = m.vertices.iter().fold(Vec3::repeat(Real::INFINITY), |a, v| a.inf(v));
                let hi = m.vertices.iter().fold(Vec3::repeat(Real::NEG_INFINITY), |a, v| a.sup(v));
                half_width = hi.x.max(-lo.x);
                back = hi.y;
                top_z = hi.z;
                add_box_wall(world, "seed box", WallShape::Mesh(Arc::new(m)));
            }
        }
        // The fixed plate beside the chain, recessed behind the chain surface; it reaches below the
        // floor so that nothing passes between them.
        let plate_b = r - c.plate_recess_m;
        let (u, n, x) = (chain.up, chain.normal, Vec3::x());
        let a_lo = -0.2;
        match cfg.stl.as_ref().and_then(|s| s.chain_plate.as_ref().map(|p| (p, s.scale))) {
            Some((path, scale)) => {
                let m = TriMesh::from_stl(path, scale)?;
                add_box_wall(world, "chain plate", WallShape::Mesh(Arc::new(m)));
            }
            None if hw > cw => {
                for (name, x0) in [("chain plate +x", cw), ("chain plate -x", -hw)] {
                    let corner = chain.origin + u * a_lo + n * plate_b + x * x0;
                    add_box_wall(world, name, rectangle(corner, u * (cd - a_lo), x * (hw - cw)));
                }
            }
            None => {}
        }
        // The chain strip of the upward run: fixed in place, its surface moving at the chain speed.
        let chain_body = world.add_kinematic(KinematicBody::new("chain", Motion::External));
        world.add_wall(Wall {
            name: "chain".into(),
            shape: rectangle(chain.origin + n * r - x * cw, u * cd, x * c.width_m),
            material: steel,
            body: chain_body,
        });
        // The sprockets with the chain on them: cylinders of the pitch radius, turning.
        let mut sprockets = [0; 2];
        for (k, (name, centre)) in
            [("lower sprocket", chain.origin), ("upper sprocket", chain.upper_centre())].into_iter().enumerate()
        {
            let body = world.add_kinematic(KinematicBody::with_pose(name, Motion::External, centre, Quat::identity()));
            let shape = WallShape::Cylinder {
                point: Vec3::zeros(),
                axis: x,
                radius: r,
                inside: false,
                extent: Some([-cw, cw]),
            };
            world.add_wall(Wall { name: name.into(), shape, material: steel, body });
            sprockets[k] = body;
        }
        // Rake bars: x across, y along the chain (upper face at y = 0), z normal (chain surface at 0);
        // analytic cuboids, or the STL bar's mesh.
        let stl_bar = cfg
            .stl
            .as_ref()
            .and_then(|s| s.rake_bar.as_ref().map(|p| TriMesh::from_stl(p, s.scale).map(Arc::new)))
            .transpose()?;
        let bar_shape = |height: Real| match &stl_bar {
            // `[extensions.defective_rake_bar]`: a lower bar; an STL bar scaled along its normal z by the
            // ratio of the heights.
            Some(m) if height != c.bar_height_m => WallShape::Mesh(Arc::new(scaled_z(m, height / c.bar_height_m))),
            Some(m) => WallShape::Mesh(m.clone()),
            None => WallShape::cuboid(Vec3::new(-cw, -c.bar_thickness_m, 0.0), Vec3::new(cw, 0.0, height)),
        };
        let defect = cfg.extensions.defective_rake_bar.as_ref();
        let spacing = chain.length() / c.rake_bars as Real;
        let mut bars = Vec::new();
        for i in 0..c.rake_bars {
            let body = world.add_kinematic(KinematicBody::new(format!("rake bar {i}"), Motion::External));
            let height = match defect {
                Some(d) if d.bar_index == i => c.bar_height_m - d.height_loss_m,
                _ => c.bar_height_m,
            };
            world.add_wall(Wall { name: format!("rake bar {i}"), shape: bar_shape(height), material: steel, body });
            bars.push(body);
        }
        let dev = Self {
            chain,
            bars,
            bar_spacing_m: spacing,
            bar_phase_m: c.bar_phase_m,
            counting_s_m: cd - cfg.counting.line_below_top_m,
            chain_width_m: c.width_m,
            bar_height_m: c.bar_height_m,
            box_body,
            chain_body,
            surface_moves: c.surface_moves,
            sprockets,
            half_width_m: half_width,
            back_y_m: back,
            top_z_m: top_z,
        };
        dev.set_chain(world, ChainState::default());
        Ok(dev)
    }

    /// Arc length (m, unwrapped) of bar `i`'s upper face after the chain travelled `travel_m`.
    pub fn bar_arc_m(&self, i: usize, travel_m: Real) -> Real {
        self.bar_phase_m - i as Real * self.bar_spacing_m + travel_m
    }

    /// Frame of bar `i` (its upper face on the pitch line) at chain travel `travel_m`.
    pub fn bar_frame(&self, i: usize, travel_m: Real) -> ChainFrame {
        self.chain.frame(self.bar_arc_m(i, travel_m))
    }

    /// Moves the bars, the chain strip and the sprockets to the chain state (for the coming step).
    pub fn set_chain(&self, world: &mut DemWorld, st: ChainState) {
        for (i, &k) in self.bars.iter().enumerate() {
            let s = self.bar_arc_m(i, st.travel_m);
            let f = self.chain.frame(s);
            world.set_kinematic_state(
                k,
                f.point,
                f.orientation(),
                f.tangent * st.speed_mps,
                self.chain.omega(s, st.speed_mps),
            );
        }
        let k = &world.kinematic_bodies()[self.chain_body];
        let (p, q) = (k.position, k.orientation);
        let v = if self.surface_moves { st.speed_mps } else { 0.0 };
        world.set_kinematic_state(self.chain_body, p, q, self.chain.up * v, Vec3::zeros());
        let w = Vec3::x() * (st.speed_mps / self.chain.radius_m);
        for &sp in &self.sprockets {
            let k = &world.kinematic_bodies()[sp];
            let (p, q) = (k.position, k.orientation);
            world.set_kinematic_state(sp, p, q, Vec3::zeros(), w);
        }
    }

    /// Whether a billet centre (m) is inside the seed box: between the side walls, in front of the
    /// back wall and of the chain, below the top of the box (billets on the chain above the box are not
    /// in it).
    pub fn in_box(&self, p: &Vec3) -> bool {
        let (_, b) = self.chain.plane_coords(p);
        p.x.abs() <= self.half_width_m && p.y <= self.back_y_m && p.z <= self.top_z_m && b >= self.chain.radius_m - 0.01
    }

    /// Whether a billet centre (m) has gone over the top of the chain into the seeding channel (past
    /// the upper sprocket's centre and behind the upward run), or fallen out of the device.
    pub fn thrown_out(&self, p: &Vec3) -> bool {
        let (a, b) = self.chain.plane_coords(p);
        (a >= self.chain.centre_distance_m && b < 0.0) || p.z < -1.0 || p.x.abs() > 2.0 * self.half_width_m + 1.0
    }

    /// Whether a billet centre (m) has gone over the top into the seeding channel (the part of
    /// [`Device::thrown_out`] that delivers a billet to the row, not a billet fallen out of the device).
    pub fn discharged(&self, p: &Vec3) -> bool {
        let (a, b) = self.chain.plane_coords(p);
        a >= self.chain.centre_distance_m && b < 0.0
    }

    /// Axis-aligned region (m) into which new billets are generated: the upper part of the box, clear
    /// of the chain and its bars at every chain angle.
    pub fn insertion_region(&self) -> canetwin_dem::math::Aabb {
        let front = self.chain.radius_m + self.bar_height_m + 0.03;
        canetwin_dem::math::Aabb::new(
            Vec3::new(-self.half_width_m + 0.005, front, 0.45 * self.top_z_m),
            Vec3::new(self.half_width_m - 0.005, self.back_y_m - 0.005, self.top_z_m - 0.005),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SeedBox;

    #[test]
    fn rounded_floor_has_the_slopes_and_no_valley() {
        let b = SeedBox { floor_side_slope_deg: 35.0, floor_back_slope_deg: 35.0, ..SeedBox::default() };
        let r = 0.0902;
        let m = rounded_floor(&b, r, 0.18, r + 0.30);
        let t = 35f64.to_radians().tan();
        let (mut along_x, mut along_y, mut diagonal) = (0, 0, 0);
        for v in &m.vertices {
            let (x, y) = (v.x.abs(), v.y - r);
            if y <= 0.0 && x > 0.02 {
                // In front of the foot: the side slope alone.
                assert!((v.z - t * x).abs() < 1e-12);
                along_x += 1;
            } else if x < 1e-9 && y > 0.02 {
                // On the centre line: the back slope alone.
                assert!((v.z - t * y).abs() < 1e-12);
                along_y += 1;
            } else if (x - y).abs() < 0.006 && x > 0.02 {
                // Between them the floor still rises at 35° from the foot; two 35° planes would meet in a
                // valley of atan(tan 35° / √2) = 26.3° here.
                let slope = v.z / x.hypot(y);
                assert!((slope - t).abs() < 1e-12, "{slope}");
                assert!(slope > 26.4f64.to_radians().tan());
                diagonal += 1;
            }
        }
        assert!(along_x > 10 && along_y > 10 && diagonal > 10, "{along_x} {along_y} {diagonal}");
    }
}
