//! Orchestration: the world, its step, and the observer through which results leave the engine.

mod choice;
mod observer;
mod par;
mod team;
mod world;

pub use observer::{ContactKind, ContactReport, NullObserver, Observer, StepView};
pub use world::{BodyId, BodySpec, BodyState, DemWorld, SimParams, StageTimers, StepStats, TemplateId};
