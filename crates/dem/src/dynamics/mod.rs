//! Rigid bodies: clump templates with their mass properties, and the time integrators.

mod clump;
mod integrator;

pub use clump::{ClumpTemplate, MassProperties, mass_properties_of_union};
pub(crate) use integrator::rotate as rotate_body;
pub use integrator::{Integrator, omega_from_angular_momentum};
