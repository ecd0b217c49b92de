//! canetwin's co-simulation: the seed meter (DEM), the hydraulic chain drive, the Hall sensor and the
//! controller on one clock (`shared/spec/drive.md`).
//!
//! - [`cosim`]: the clock, the two-way coupling, the control instants, real-time pacing ([`cosim::Twin`]).
//! - [`meter`]: the fill side behind [`meter::MeterModel`]: the DEM seed meter, or an empty chain;
//!   [`surrogate`]: the calibrated surrogate fill model.
//! - [`schedule`]: what the planter demands over time: a constant setpoint, steps, a replayed profile;
//!   the gearing between ground speed, chain and row.
//! - [`profile`]: reading speed profiles with a column mapping, gaps, interpolation.
//! - [`row`]: where the billets land, the row's spacing statistics (ISO 7256-1).
//! - [`linear`]: the speed loop's linearised model and step-response metrics.
//! - [`config`]: the configuration, `config/twin.toml`.
//! - [`setup`]: a twin assembled from the configuration; the trial folder of its outcome.
//!
//! Units are SI (s, m, m/s, Pa, N, N·m, rad) except where a name says otherwise (`_rpm`, `_kmh`).

pub mod config;
pub mod cosim;
pub mod linear;
pub mod meter;
pub mod profile;
pub mod row;
pub mod schedule;
pub mod setup;
pub mod surrogate;
