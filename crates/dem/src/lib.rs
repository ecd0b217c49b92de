//! # canetwin-dem
//!
//! The discrete element engine of canetwin: rigid multi-sphere clumps, EDEM's Hertz–Mindlin (no slip)
//! contact model with tangential history, Coulomb cap and rolling friction (types A and C), walls
//! (planes, cylinders, triangle meshes from STL), kinematic bodies with prescribed or externally
//! driven motion and the loads they receive, a Verlet-list neighbour search, particle factories, and
//! an observer through which results leave. It knows nothing of sugarcane, chains or iceoryx2.
//!
//! All quantities are SI (m, kg, s, N, Pa, rad). Same configuration and seed give bitwise-identical
//! results for any number of rayon threads.
//!
//! ```
//! use canetwin_dem::prelude::*;
//! let mut mats = MaterialTable::new();
//! let glass = mats.add(Material::from_youngs(4.8e10, 0.2, 2800.0));
//! mats.set_pair(glass, glass, PairParams { restitution: 0.9, static_friction: 0.3, rolling_friction: 0.0 });
//! let mut world = DemWorld::new(SimParams::new(1e-6), mats);
//! world.add_fixed_wall("floor", WallShape::Plane { point: Vec3::zeros(), normal: Vec3::z() }, glass);
//! let t = world.add_template(ClumpTemplate::sphere(0.01, 2800.0));
//! world.add_body(&BodySpec { template: t, material: glass, position: Vec3::new(0.0, 0.0, 0.0105),
//!     orientation: Quat::identity(), velocity: Vec3::zeros(), omega: Vec3::zeros() });
//! world.step();
//! assert_eq!(world.body_count(), 1);
//! ```

pub mod bench;
pub mod boundary;
pub mod config;
pub mod contact;
pub mod dynamics;
pub mod factory;
pub mod geometry;
pub mod io;
pub mod material;
pub mod math;
pub mod pipeline;
pub mod verify;

pub use pipeline::{BodyId, BodySpec, BodyState, DemWorld, Observer, SimParams, StepView};

/// The types most users need.
pub mod prelude {
    pub use crate::boundary::{KinematicBody, KinematicId, Motion, TriMesh, Wall, WallShape};
    pub use crate::dynamics::{ClumpTemplate, Integrator};
    pub use crate::factory::{ParticleFactory, ShapeSpec, TruncatedNormal};
    pub use crate::material::{ContactOptions, Material, MaterialTable, PairParams, RollingModel};
    pub use crate::math::{Aabb, Quat, Real, Vec3};
    pub use crate::pipeline::{BodyId, BodySpec, BodyState, DemWorld, Observer, SimParams, StepView};
}
