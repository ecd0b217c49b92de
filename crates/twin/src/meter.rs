//! The fill side of the twin: what moves with the chain and loads it. The DEM seed meter now; the
//! surrogate fill model implements the same trait later.

use canetwin_meter::chain::ChainState;
use canetwin_meter::config::SeedFillingConfig;
use canetwin_meter::counter::FillEvent;
use canetwin_meter::device::DeviceError;
use canetwin_meter::filling::{FillHooks, SeedFilling};

/// What the fill side produced in one step.
#[derive(Clone, Debug, Default)]
pub struct MeterEvents {
    /// Bars counted at the counting line.
    pub fills: Vec<FillEvent>,
    /// Times (s) at which billets left over the top into the seeding channel.
    pub discharged: Vec<f64>,
}

impl MeterEvents {
    fn clear(&mut self) {
        self.fills.clear();
        self.discharged.clear();
    }
}

/// The part of the twin that the chain moves: it advances one step of its own with the chain at a given
/// state and reports the force of the billets on the rake bars along the chain.
pub trait MeterModel {
    /// The step (s); the twin's clock advances by it.
    fn time_step_s(&self) -> f64;
    /// Simulated time (s) after the last step.
    fn time_s(&self) -> f64;
    /// Advances one step with the chain at `chain` at the end of the step; `events` is cleared and filled.
    fn step(&mut self, chain: ChainState, events: &mut MeterEvents);
    /// Σ over the rake bars of the billets' contact force along the chain's direction of motion, positive
    /// when it opposes the motion (N), from the last step.
    fn bar_force_n(&self) -> f64;
    /// Billets in the box now.
    fn box_remaining(&self) -> u32;
    /// Whether the counting window is open.
    fn counting_open(&self) -> bool;
    /// Rake bars on the chain.
    fn rake_bars(&self) -> u32;
    /// Sphere-steps so far (the DEM's cost measure; 0 for models without spheres).
    fn sphere_steps(&self) -> u64 {
        0
    }
}

/// The DEM seed meter ([`SeedFilling`]) as the twin's fill side.
pub struct DemMeter {
    /// The seed-filling run (world, device, counter).
    pub run: SeedFilling,
}

struct Collect<'a>(&'a mut Vec<FillEvent>);
impl FillHooks for Collect<'_> {
    fn fill(&mut self, event: &FillEvent) {
        self.0.push(*event);
    }
}

impl DemMeter {
    /// Builds the device and the billets from a seed-filling configuration (its `[chain] speed_mps` and
    /// `start_s` are not used: the drive moves the chain).
    pub fn new(config: &SeedFillingConfig) -> Result<Self, DeviceError> {
        Ok(Self { run: SeedFilling::new(config)? })
    }

    /// The billets' force on each bar along the chain (N, positive opposing the motion), from the last step.
    pub fn bar_forces_n(&self) -> Vec<f64> {
        self.run.bar_forces_n()
    }
}

impl MeterModel for DemMeter {
    fn time_step_s(&self) -> f64 {
        self.run.world.params.time_step_s
    }
    fn time_s(&self) -> f64 {
        self.run.world.time()
    }
    fn step(&mut self, chain: ChainState, events: &mut MeterEvents) {
        events.clear();
        self.run.step(chain, &mut Collect(&mut events.fills));
        events.discharged.extend(self.run.take_discharged());
    }
    fn bar_force_n(&self) -> f64 {
        self.run.bar_force_n()
    }
    fn box_remaining(&self) -> u32 {
        self.run.box_remaining()
    }
    fn counting_open(&self) -> bool {
        self.run.counter.is_open()
    }
    fn rake_bars(&self) -> u32 {
        self.run.device.bars.len() as u32
    }
    fn sphere_steps(&self) -> u64 {
        self.run.sphere_steps()
    }
}

/// An empty chain: no billets, no bars' load, no fills. The drive and the controller alone (plant tests,
/// controller development); `time_step_s` is free.
#[derive(Clone, Debug)]
pub struct EmptyMeter {
    dt: f64,
    t: f64,
    steps: u64,
    bars: u32,
}

impl EmptyMeter {
    /// An empty chain stepping at `time_step_s` (s) with `rake_bars` bars.
    pub fn new(time_step_s: f64, rake_bars: u32) -> Self {
        Self { dt: time_step_s, t: 0.0, steps: 0, bars: rake_bars }
    }
}

impl MeterModel for EmptyMeter {
    fn time_step_s(&self) -> f64 {
        self.dt
    }
    fn time_s(&self) -> f64 {
        self.t
    }
    fn step(&mut self, _chain: ChainState, events: &mut MeterEvents) {
        events.clear();
        self.steps += 1;
        self.t = self.steps as f64 * self.dt;
    }
    fn bar_force_n(&self) -> f64 {
        0.0
    }
    fn box_remaining(&self) -> u32 {
        0
    }
    fn counting_open(&self) -> bool {
        false
    }
    fn rake_bars(&self) -> u32 {
        self.bars
    }
}
