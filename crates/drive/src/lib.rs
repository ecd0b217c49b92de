//! The chain drive of canetwin's seed meter (`spec/drive.md`): a pressure-compensated proportional valve
//! feeds an orbital motor through a compressible line; the motor turns the drive sprocket of the rake-bar
//! chain against its friction and the bars' forces (from the DEM), and a Hall sensor on the wheel reports
//! its speed as timer-captured edges. Plant and sensor faults are switchable.
//!
//! - [`Plant`]: valve, line, motor, chain; [`Plant::step`] advances it by the caller's step (any dt up to
//!   ~1 ms, sub-stepped internally with an implicit trapezoidal rule).
//! - [`steady_state`], [`natural_frequency_hz`]: the analytic steady state and linearised mode.
//! - [`HallSensor`]: edges from the wheel's angle trajectory, with jitter and faults.
//! - [`DriveConfig`]: the `[drive]` section of the twin's TOML.
//!
//! All quantities are SI (m, s, rad, Pa, m³/s, N·m) unless the name says otherwise (`rpm`).

mod config;
mod hall;
mod plant;

pub use config::{DriveConfig, DriveConfigError, HallConfig, HallFaults, PlantFaults, PlantParams};
pub use hall::{HallEdge, HallSensor};
pub use plant::{
    MAX_SUBSTEP_S, NaturalFrequency, Plant, SteadyState, natural_frequency_hz, steady_pressure_pa, steady_speed_rad_s,
    steady_state,
};
