//! Output of particle states for visualisation.

pub mod vtk;
