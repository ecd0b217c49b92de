//! # canetwin-meter
//!
//! The seed-metering device of canetwin on the DEM engine: the parametric seed box with its sloped
//! floor, the rake-bar chain loop turned to the chain angle, the rake bars as kinematic bodies moved by a
//! chain position source, 3-sphere billets, the fill counter (per-bar counts at the counting line, fill
//! events, Sq/Se/Sm with Wilson intervals), and the paper's two experiments: seed filling and the
//! angle of repose (Wang et al., Agriculture 2022, 12, 983). It knows nothing of hydraulics or
//! iceoryx2. SI units throughout.

pub mod bar_phase;
pub mod carried_load;
pub mod chain;
pub mod config;
pub mod counter;
pub mod device;
pub mod extensions;
pub mod filling;
pub mod repose;
pub mod stats;
pub mod surrogate;

pub use chain::{ChainLoop, ChainSource, ChainState, UniformChain};
pub use config::{ReposeConfig, ScenarioConfig, SeedFillingConfig};
pub use counter::{FillCounter, FillEvent, Pocket, Rate, Rates};
pub use device::Device;
pub use extensions::Extensions;
pub use filling::{FillHooks, FillOutcome, NoHooks, SeedFilling, run_seed_filling};
