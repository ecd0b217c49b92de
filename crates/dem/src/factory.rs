//! Particle factories: insert clumps at a rate in a region, with truncated-normal sizes, random
//! orientations, no initial overlap, from a seeded ChaCha stream (the same numbers on every platform).

use crate::dynamics::ClumpTemplate;
use crate::material::MaterialId;
use crate::math::{Aabb, Quat, Real, Vec3};
use crate::pipeline::{BodyId, BodySpec, DemWorld};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The shape of the bodies a factory makes, scaled by the drawn diameter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeSpec {
    /// A single sphere of the drawn diameter.
    Sphere,
    /// `spheres` equal spheres of the drawn diameter in a row, outer centres ±(length − d)/2 apart
    /// from the middle (the paper's billet: 3 spheres, 0.05 m).
    Row {
        /// Number of spheres.
        spheres: usize,
        /// Overall length (m).
        length_m: Real,
    },
    /// A row like `Row`, bent at its middle: each half tilted by `bend_deg`/2 from the straight axis, in
    /// one plane, so that the two halves' axes meet at `bend_deg` ([`ClumpTemplate::bent_row`]).
    BentRow {
        /// Number of spheres.
        spheres: usize,
        /// Overall length of the straight row (m): outer centres (length − d)/2 from the middle.
        length_m: Real,
        /// Angle between the two halves' axes (degrees).
        bend_deg: Real,
    },
    /// A mix of shapes: each body takes one of `parts`, part k with probability weight_k / Σ weights,
    /// drawn from the factory's seeded stream before the body's diameter.
    Mix {
        /// The shapes and their weights.
        parts: Vec<ShapePart>,
    },
}

/// One shape of a [`ShapeSpec::Mix`] and its weight.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShapePart {
    /// Relative weight (≥ 0; dimensionless).
    pub weight: Real,
    /// The shape.
    pub shape: ShapeSpec,
}

impl ShapeSpec {
    /// Checks the parameters: at least one sphere, finite lengths and angles, and a mix with parts of
    /// weights ≥ 0 summing to > 0.
    pub fn validate(&self) -> Result<(), String> {
        match self {
            ShapeSpec::Sphere => Ok(()),
            ShapeSpec::Row { spheres, length_m } if *spheres == 0 || !length_m.is_finite() => {
                Err(format!("row shape needs >= 1 sphere and a finite length (got {self:?})"))
            }
            ShapeSpec::Row { .. } => Ok(()),
            ShapeSpec::BentRow { spheres, length_m, bend_deg }
                if *spheres == 0 || !length_m.is_finite() || !bend_deg.is_finite() =>
            {
                Err(format!("bent row shape needs >= 1 sphere, a finite length and bend (got {self:?})"))
            }
            ShapeSpec::BentRow { .. } => Ok(()),
            ShapeSpec::Mix { parts } => {
                if parts.iter().any(|p| !(p.weight.is_finite() && p.weight >= 0.0))
                    || parts.iter().map(|p| p.weight).sum::<Real>() <= 0.0
                {
                    return Err("shape mix needs weights >= 0 with a positive sum".into());
                }
                parts.iter().try_for_each(|p| p.shape.validate())
            }
        }
    }

    /// The shape a body takes: itself, or for a mix one part drawn by weight from `rng` (one uniform
    /// number per mix level; none for a plain shape).
    pub fn choose(&self, rng: &mut impl Rng) -> &ShapeSpec {
        let ShapeSpec::Mix { parts } = self else { return self };
        let total: Real = parts.iter().map(|p| p.weight).sum();
        let u = rng.random::<Real>() * total;
        let mut acc = 0.0;
        for p in parts {
            acc += p.weight;
            if u < acc {
                return p.shape.choose(rng);
            }
        }
        parts.last().expect("a mix has parts").shape.choose(rng)
    }
}

/// A normal distribution truncated to [min, max] (m).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruncatedNormal {
    /// Mean (m).
    pub mean: Real,
    /// Standard deviation before truncation (m); 0 gives the mean.
    pub sd: Real,
    /// Lower bound (m).
    pub min: Real,
    /// Upper bound (m).
    pub max: Real,
}

impl TruncatedNormal {
    /// Draws one value by rejection (the bounds must straddle a reasonable part of the mass).
    pub fn sample(&self, rng: &mut impl Rng) -> Real {
        if self.sd <= 0.0 {
            return self.mean.clamp(self.min, self.max);
        }
        let d = rand_distr::Normal::new(self.mean, self.sd).expect("sd > 0");
        for _ in 0..10_000 {
            let x: Real = rand_distr::Distribution::sample(&d, rng);
            if x >= self.min && x <= self.max {
                return x;
            }
        }
        self.mean.clamp(self.min, self.max)
    }

    /// Checks that min ≤ mean-ish ≤ max and sd ≥ 0.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.min > 0.0 && self.max >= self.min && self.sd >= 0.0 && self.mean.is_finite()) {
            return Err(format!("size distribution needs 0 < min <= max and sd >= 0 (got {self:?})"));
        }
        Ok(())
    }
}

/// Inserts bodies at `rate_per_s` inside `region` until `count` have been inserted.
#[derive(Clone, Debug)]
pub struct ParticleFactory {
    /// Shape of the bodies.
    pub shape: ShapeSpec,
    /// Diameter distribution (m).
    pub diameter: TruncatedNormal,
    /// Density (kg/m³).
    pub density_kg_m3: Real,
    /// Material id.
    pub material: MaterialId,
    /// Insertion region: body centres are drawn uniformly in it, shrunk by the bounding radius.
    pub region: Aabb,
    /// Insertion rate (bodies per second).
    pub rate_per_s: Real,
    /// Total number to insert.
    pub count: usize,
    /// Time the factory starts (s).
    pub start_time_s: Real,
    /// Initial velocity of inserted bodies (m/s).
    pub velocity_mps: Vec3,
    /// Placement attempts per body per step before it is deferred to the next step.
    pub attempts: usize,
    /// Grid resolution for the mass properties of each new template.
    pub mass_resolution: usize,
    inserted: usize,
    rng: ChaCha8Rng,
}

impl ParticleFactory {
    /// A factory with a seed; other fields as given, 50 attempts, mass grid 64.
    pub fn new(
        shape: ShapeSpec,
        diameter: TruncatedNormal,
        density_kg_m3: Real,
        material: MaterialId,
        region: Aabb,
        rate_per_s: Real,
        count: usize,
        seed: u64,
    ) -> Self {
        Self {
            shape,
            diameter,
            density_kg_m3,
            material,
            region,
            rate_per_s,
            count,
            start_time_s: 0.0,
            velocity_mps: Vec3::zeros(),
            attempts: 50,
            mass_resolution: 64,
            inserted: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Bodies inserted so far.
    pub fn inserted(&self) -> usize {
        self.inserted
    }

    /// Whether all bodies have been inserted.
    pub fn done(&self) -> bool {
        self.inserted >= self.count
    }

    /// The template of a body of (plain) shape `shape` and diameter `d` (m).
    fn template(&self, shape: &ShapeSpec, d: Real) -> ClumpTemplate {
        match *shape {
            ShapeSpec::Sphere => ClumpTemplate::sphere(0.5 * d, self.density_kg_m3),
            ShapeSpec::Row { spheres, length_m } => {
                ClumpTemplate::row(spheres, d, length_m, self.density_kg_m3, self.mass_resolution)
            }
            ShapeSpec::BentRow { spheres, length_m, bend_deg } => {
                ClumpTemplate::bent_row(spheres, d, length_m, bend_deg, self.density_kg_m3, self.mass_resolution)
            }
            ShapeSpec::Mix { .. } => unreachable!("a mix is resolved to one of its parts first"),
        }
    }

    /// Draws the next body's shape (a part of a mix) and diameter (m) from the factory's stream, as
    /// [`ParticleFactory::insert_now`] does before placing it (for statistics of the generated bodies).
    pub fn sample_shape(&mut self) -> (ShapeSpec, Real) {
        let shape = self.shape.choose(&mut self.rng).clone();
        let d = self.diameter.sample(&mut self.rng);
        (shape, d)
    }

    /// Inserts the bodies due by the world's current time (one at the start time, then `rate_per_s`,
    /// up to `count`); their ids are appended to `ids`. Returns how many were placed. The world calls
    /// this for its own factories; a scenario that owns its factory calls it directly.
    pub fn insert_due(&mut self, world: &mut DemWorld, ids: &mut Vec<BodyId>) -> usize {
        let t = world.time();
        if t < self.start_time_s || self.done() {
            return 0;
        }
        let due = (((t - self.start_time_s) * self.rate_per_s).floor() as usize + 1).min(self.count);
        if due > self.inserted { self.insert_now(world, due - self.inserted, ids) } else { 0 }
    }

    /// Inserts up to `n` bodies now, regardless of rate, start time and `count` (a feed that tops the
    /// bed up calls this); returns how many were placed: fewer when the region is too crowded for
    /// `attempts` random placements without overlap. Their ids are appended to `ids`.
    pub fn insert_now(&mut self, world: &mut DemWorld, n: usize, ids: &mut Vec<BodyId>) -> usize {
        let mut placed_count = 0;
        while placed_count < n {
            let (shape, d) = self.sample_shape();
            let tpl = self.template(&shape, d);
            let bound = tpl.bounding_radius();
            let lo = self.region.lo() + Vec3::repeat(bound);
            let hi = self.region.hi() - Vec3::repeat(bound);
            let mut placed = None;
            for _ in 0..self.attempts {
                let p = Vec3::new(
                    sample_between(&mut self.rng, lo.x, hi.x),
                    sample_between(&mut self.rng, lo.y, hi.y),
                    sample_between(&mut self.rng, lo.z, hi.z),
                );
                let q = random_rotation(&mut self.rng);
                let body_q = q * tpl.to_design;
                let clear = tpl
                    .offsets
                    .iter()
                    .zip(&tpl.radii)
                    .all(|(o, &r)| world.clearance(&(p + body_q.transform_vector(o)), r) >= 0.0);
                if clear {
                    placed = Some((p, q));
                    break;
                }
            }
            let Some((p, q)) = placed else { break };
            let tid = world.add_template(tpl);
            let id = world.add_body(&BodySpec {
                template: tid,
                material: self.material,
                position: p,
                orientation: q,
                velocity: self.velocity_mps,
                omega: Vec3::zeros(),
            });
            ids.push(id);
            self.inserted += 1;
            placed_count += 1;
        }
        placed_count
    }
}

fn sample_between(rng: &mut impl Rng, a: Real, b: Real) -> Real {
    if b <= a { 0.5 * (a + b) } else { a + (b - a) * rng.random::<Real>() }
}

/// A uniformly distributed random rotation (Shoemake's method).
pub fn random_rotation(rng: &mut impl Rng) -> Quat {
    let u1: Real = rng.random();
    let u2: Real = rng.random::<Real>() * 2.0 * crate::math::PI;
    let u3: Real = rng.random::<Real>() * 2.0 * crate::math::PI;
    let a = (1.0 - u1).sqrt();
    let b = u1.sqrt();
    Quat::from_quaternion(nalgebra::Quaternion::new(a * u2.sin(), a * u2.cos(), b * u3.sin(), b * u3.cos()))
}
