//! The standard benchmark cases of `spec/performance.md`, built identically to the LIGGGHTS peer
//! inputs in `tools/bench/`: a closed box of 6 planes, gravity −z, spheres (or 3-sphere clumps, all
//! along x) on a jittered lattice at rest, settled, then timed.

use crate::boundary::WallShape;
use crate::dynamics::ClumpTemplate;
use crate::material::{ContactOptions, Material, MaterialTable, PairParams, RollingModel};
use crate::math::{Quat, Real, Vec3};
use crate::pipeline::{BodySpec, DemWorld, SimParams};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A benchmark case.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BenchCase {
    /// 600 spheres, d ~ U(25, 30) mm, in a 0.4 × 0.3 × 0.3 m box.
    Box600,
    /// 200 rigid 3-sphere clumps (d 25 mm, centres 12.5 mm apart) in the same box.
    Clump200,
    /// 20,000 spheres, box enlarged to 2.309 × 1.732 × 0.3 m to keep the bed height.
    Box20k,
}

impl BenchCase {
    /// All cases.
    pub const ALL: [BenchCase; 3] = [BenchCase::Box600, BenchCase::Clump200, BenchCase::Box20k];

    /// Case name as the CLI and the peer script use it.
    pub fn name(self) -> &'static str {
        match self {
            BenchCase::Box600 => "box600",
            BenchCase::Clump200 => "clump200",
            BenchCase::Box20k => "box20k",
        }
    }

    /// Case by name.
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == s)
    }

    /// Default (settling steps, timed steps). box20k times 10,000 steps instead of 50,000 so that a run
    /// stays within minutes (its rate over 10,000 steps matches 50,000 within ~2 %); it settles for the
    /// full 25,000 (after 10,000 its bed is still collapsing).
    pub fn default_steps(self) -> (u64, u64) {
        match self {
            BenchCase::Box600 | BenchCase::Clump200 => (25_000, 50_000),
            BenchCase::Box20k => (25_000, 10_000),
        }
    }

    /// Builds the world of the case with the given seed (lattice jitter and diameters).
    pub fn build(self, seed: u64) -> DemWorld {
        match self {
            BenchCase::Box600 => Self::build_spheres(600, seed),
            BenchCase::Box20k => Self::build_spheres(20_000, seed),
            // box600's box.
            BenchCase::Clump200 => self.build_in(Self::box_for_spheres(600), 200, seed),
        }
    }

    /// The box of the sphere cases for `n` spheres (m): 0.3 m high, its floor 4:3 and 2e-4 m² per
    /// sphere (box600's), so that the settled bed keeps box600's height (about five layers); each side
    /// rounded to the millimetre. 600 spheres give box600's 0.4 × 0.3 m, 20,000 box20k's 2.309 × 1.732 m.
    pub fn box_for_spheres(n: usize) -> (Real, Real, Real) {
        let lx = (n as Real * 2e-4 * 4.0 / 3.0).sqrt();
        let mm = |x: Real| (x * 1000.0).round() / 1000.0;
        (mm(lx), mm(0.75 * lx), 0.3)
    }

    /// Smallest number of spheres [`BenchCase::build_spheres`] accepts (fewer would not fit the lattice
    /// below the lid: the floor's rows round down).
    pub const MIN_SPHERES: usize = 100;

    /// Largest number of spheres [`BenchCase::build_spheres`] accepts (its world needs about 3.5 KB a
    /// sphere, measured: 3.5 GB at the limit).
    pub const MAX_SPHERES: usize = 1_000_000;

    /// Layers of the starting lattice for `n` spheres in the box of [`BenchCase::box_for_spheres`].
    pub fn lattice_layers(n: usize) -> usize {
        let (lx, ly, _) = Self::box_for_spheres(n);
        let (nx, ny) = lattice_rows(lx, ly);
        n.div_ceil((nx * ny).max(1))
    }

    /// The sphere case (box600, box20k) at any size: `n` spheres on the same 32-mm lattice in the box
    /// of [`BenchCase::box_for_spheres`], with the same materials, walls and seed use. `n = 600` is
    /// box600 and `n = 20,000` box20k, bit for bit. For the benchmark's scaling with N.
    ///
    /// # Panics
    /// If `n` is outside [`BenchCase::MIN_SPHERES`]`..=`[`BenchCase::MAX_SPHERES`] (the CLI checks
    /// before).
    pub fn build_spheres(n: usize, seed: u64) -> DemWorld {
        assert!(
            (Self::MIN_SPHERES..=Self::MAX_SPHERES).contains(&n),
            "sphere count {n} outside {}..={}",
            Self::MIN_SPHERES,
            Self::MAX_SPHERES
        );
        // (Box600 and Box20k build alike: the size decides.)
        BenchCase::Box20k.build_in(Self::box_for_spheres(n), n, seed)
    }

    fn build_in(self, (lx, ly, lz): (Real, Real, Real), n: usize, seed: u64) -> DemWorld {
        let mut mats = MaterialTable::new();
        let m = mats.add(Material::from_youngs(3.0e7, 0.344, 1000.0));
        mats.set_pair(m, m, PairParams { restitution: 0.668, static_friction: 0.352, rolling_friction: 0.0 });
        let mut params = SimParams::new(4e-5);
        params.contact = ContactOptions { rolling: RollingModel::None, clamp_normal_force: false };
        // The peer's neighbour skin.
        params.skin_m = Some(0.0075);
        let mut w = DemWorld::new(params, mats);
        let planes = [
            (Vec3::zeros(), Vec3::x()),
            (Vec3::new(lx, 0.0, 0.0), -Vec3::x()),
            (Vec3::zeros(), Vec3::y()),
            (Vec3::new(0.0, ly, 0.0), -Vec3::y()),
            (Vec3::zeros(), Vec3::z()),
            (Vec3::new(0.0, 0.0, lz), -Vec3::z()),
        ];
        for (k, (p, n)) in planes.into_iter().enumerate() {
            w.add_fixed_wall(&format!("wall{k}"), WallShape::Plane { point: p, normal: n }, m);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let jitter = 0.0009;
        let jit = |rng: &mut ChaCha8Rng| {
            Vec3::new(
                rng.random_range(-jitter..jitter),
                rng.random_range(-jitter..jitter),
                rng.random_range(-jitter..jitter),
            )
        };
        match self {
            BenchCase::Box600 | BenchCase::Box20k => {
                let (nx, ny) = lattice_rows(lx, ly);
                for s in 0..n {
                    let (i, j, k) = (s % nx, (s / nx) % ny, s / (nx * ny));
                    let d: Real = rng.random_range(0.025..0.030);
                    let t = w.add_template(ClumpTemplate::sphere(0.5 * d, 1000.0));
                    let p = Vec3::new(0.016 + 0.032 * i as Real, 0.016 + 0.032 * j as Real, 0.016 + 0.032 * k as Real)
                        + jit(&mut rng);
                    w.add_body(&BodySpec {
                        template: t,
                        material: m,
                        position: p,
                        orientation: Quat::identity(),
                        velocity: Vec3::zeros(),
                        omega: Vec3::zeros(),
                    });
                }
            }
            BenchCase::Clump200 => {
                let t = w.add_template(ClumpTemplate::row(3, 0.025, 0.05, 1000.0, 96));
                // Clumps along x on a 7 × 8 × 4 lattice (55 × 32 × 32 mm), every centre at least a
                // bounding radius (25 mm) from the walls: LIGGGHTS inserts a multisphere body only
                // there, and the peer (`tools/bench/liggghts/in.clump`) starts from this lattice too.
                let (nx, ny) = (7usize, 8usize);
                for s in 0..n {
                    let (i, j, k) = (s % nx, (s / nx) % ny, s / (nx * ny));
                    let p = Vec3::new(0.0275 + 0.055 * i as Real, 0.026 + 0.032 * j as Real, 0.026 + 0.032 * k as Real)
                        + jit(&mut rng);
                    w.add_body(&BodySpec {
                        template: t,
                        material: m,
                        position: p,
                        orientation: Quat::identity(),
                        velocity: Vec3::zeros(),
                        omega: Vec3::zeros(),
                    });
                }
            }
        }
        w
    }
}

/// Sites of the sphere cases' 32-mm starting lattice along x and y in a floor of `lx` × `ly` (m).
fn lattice_rows(lx: Real, ly: Real) -> (usize, usize) {
    ((lx / 0.032_f64).floor() as usize, (ly / 0.032_f64).floor() as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scaled_box_passes_through_box600_and_box20k() {
        assert_eq!(BenchCase::box_for_spheres(600), (0.4, 0.3, 0.3));
        assert_eq!(BenchCase::box_for_spheres(20_000), (2.309, 1.732, 0.3));
        // Floor area per sphere stays box600's within the millimetre rounding.
        for n in [1_000, 5_000, 100_000] {
            let (lx, ly, _) = BenchCase::box_for_spheres(n);
            assert!((lx * ly / n as Real / 2e-4 - 1.0).abs() < 0.02, "{n}: {lx} x {ly}");
        }
    }

    #[test]
    fn every_allowed_size_starts_below_the_lid() {
        // Nine layers of the 32-mm lattice fit under the 0.3-m lid (top centre 0.272 m, r ≤ 15.9 mm).
        let sizes = (BenchCase::MIN_SPHERES..=30_000).chain((30_000..=BenchCase::MAX_SPHERES).step_by(997));
        for n in sizes.chain([BenchCase::MAX_SPHERES]) {
            let layers = BenchCase::lattice_layers(n);
            assert!((1..=9).contains(&layers), "{n} spheres: {layers} layers");
        }
    }

    #[test]
    fn a_scaled_box_has_the_spheres_asked_for() {
        for n in [BenchCase::MIN_SPHERES, 1_234] {
            let w = BenchCase::build_spheres(n, 3);
            assert_eq!(w.sphere_count(), n);
            assert_eq!(w.body_count(), n);
        }
        assert_eq!(BenchCase::Clump200.build(1).body_count(), 200);
    }
}
