//! Rigid bodies: clump templates with their mass properties, and the time integrators.

mod clump;
mod integrator;

pub use clump::{ClumpTemplate, MassProperties, mass_properties_of_union};
pub use integrator::{Integrator, omega_from_angular_momentum};
pub(crate) use integrator::{Rotation4, rotate as rotate_body};
