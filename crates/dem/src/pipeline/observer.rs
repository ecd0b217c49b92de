//! The observer: how contacts, body forces and kinematic-body loads leave the engine. The engine calls
//! [`Observer::after_step`] once per step with a read-only [`StepView`]; what the observer does not ask
//! for is never computed.

use super::world::{BodyId, BodyState, DemWorld};
use crate::boundary::{KinematicId, WallId};
use crate::math::{Real, Vec3};

/// What a contact is between.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ContactKind {
    /// Two spheres of different bodies.
    Pair {
        /// First body.
        body_i: BodyId,
        /// Second body.
        body_j: BodyId,
    },
    /// A sphere and a wall.
    Wall {
        /// The body.
        body: BodyId,
        /// The wall.
        wall: WallId,
    },
}

/// One active contact after a step.
#[derive(Clone, Copy, Debug)]
pub struct ContactReport {
    /// Who touches whom.
    pub kind: ContactKind,
    /// Contact point (m).
    pub point: Vec3,
    /// Unit normal towards the first body.
    pub normal: Vec3,
    /// Overlap (m).
    pub overlap: Real,
    /// Force on the first body (N).
    pub force: Vec3,
}

/// Read-only view of the world right after a step.
pub struct StepView<'a> {
    pub(crate) world: &'a DemWorld,
}

impl StepView<'_> {
    /// Simulated time (s).
    pub fn time(&self) -> Real {
        self.world.time()
    }

    /// The world itself, for anything else.
    pub fn world(&self) -> &DemWorld {
        self.world
    }

    /// Every active contact (sphere pairs first, in list order, then wall contacts by sphere), or
    /// `None` unless the world keeps them ([`DemWorld::set_contact_reports`](super::DemWorld::set_contact_reports)
    /// before the step).
    pub fn contacts(&self) -> Option<Vec<ContactReport>> {
        self.world.contact_reports()
    }

    /// Force (N) and torque about its reference point (N·m) the kinematic body received this step.
    pub fn kinematic_load(&self, id: KinematicId) -> (Vec3, Vec3) {
        self.world.kinematic_load(id)
    }

    /// Bodies with their state and the contact force and torque they received this step.
    pub fn bodies(&self) -> impl Iterator<Item = BodyState> + '_ {
        (0..self.world.body_count()).map(|k| self.world.body_state_at(k))
    }
}

/// Receives results from the engine.
pub trait Observer {
    /// Called after every step.
    fn after_step(&mut self, view: &StepView<'_>) {
        let _ = view;
    }
    /// Called when bodies were inserted by a factory (their ids).
    fn bodies_inserted(&mut self, time_s: Real, ids: &[BodyId]) {
        let _ = (time_s, ids);
    }
    /// Called when bodies left the domain and were removed (their last states).
    fn bodies_removed(&mut self, time_s: Real, removed: &[BodyState]) {
        let _ = (time_s, removed);
    }
}

/// An observer that ignores everything.
pub struct NullObserver;

impl Observer for NullObserver {}
