//! The seed-filling run (paper section 2.5): billets generated into the box, the chain starts, the
//! bars carry billets past the counting line, the box empties; fill events and rates come out.

use crate::chain::{ChainSource, ChainState, ChordalChain, UniformChain};
use crate::config::{FeedMode, SeedFillingConfig};
use crate::counter::{FillCounter, FillEvent, Pocket, Rates};
use crate::device::{Device, DeviceError};
use canetwin_dem::DemWorld;
use canetwin_dem::factory::ParticleFactory;
use canetwin_dem::material::{MaterialId, MaterialTable};
use canetwin_dem::math::{Aabb, Real, Vec3};

/// What a seed-filling run reports while it runs. Every method has a no-op default.
pub trait FillHooks {
    /// Called about every 0.05 s of simulated time with the time (s), the end time (s) and the number
    /// of bars counted so far.
    fn progress(&mut self, t_s: Real, end_s: Real, bars_counted: usize) {
        let _ = (t_s, end_s, bars_counted);
    }
    /// Called for every counted bar as it crosses the counting line.
    fn fill(&mut self, event: &FillEvent) {
        let _ = event;
    }
    /// Called every `record.every_s` (and at t = 0 of the chain) with the world, for snapshots;
    /// `device` gives the bar poses.
    fn snapshot(&mut self, world: &DemWorld, device: &Device) {
        let _ = (world, device);
    }
    /// Called after every step of [`SeedFilling::run`]; returning `false` ends the run there (an
    /// interrupted run still returns what it computed).
    fn after_step(&mut self, world: &DemWorld) -> bool {
        let _ = world;
        true
    }
}

/// Hooks that ignore everything.
pub struct NoHooks;
impl FillHooks for NoHooks {}

/// Materials of the device: billets and steel.
#[derive(Clone, Copy, Debug)]
pub struct DeviceMaterials {
    /// Billet material id.
    pub billet: MaterialId,
    /// Steel material id.
    pub steel: MaterialId,
}

/// The material table of Table 1 (billet, steel and their pairs). A seed-filling run builds it from
/// [`SeedFillingConfig::effective_materials`] and [`SeedFillingConfig::effective_contacts`] (with
/// `[extensions.material_parameters]` applied).
pub fn material_table(m: &crate::config::Materials, c: &crate::config::Contacts) -> (MaterialTable, DeviceMaterials) {
    let mut t = MaterialTable::new();
    let billet = t.add(m.billet.material());
    let steel = t.add(m.steel.material());
    t.set_pair(billet, billet, c.billet_billet);
    t.set_pair(billet, steel, c.billet_steel);
    t.set_pair(steel, steel, c.billet_steel);
    (t, DeviceMaterials { billet, steel })
}

/// Interval of the box-level and bar-force series of a run (s).
pub const SERIES_EVERY_S: Real = 0.1;

/// The result of a seed-filling run.
#[derive(Clone, Debug)]
pub struct FillOutcome {
    /// Every counted bar, in order.
    pub events: Vec<FillEvent>,
    /// Rates over the counted bars.
    pub rates: Rates,
    /// Simulated time (s).
    pub sim_time_s: Real,
    /// Time step (s).
    pub time_step_s: Real,
    /// Steps taken.
    pub steps: u64,
    /// Sum over steps of the spheres in the world.
    pub sphere_steps: u64,
    /// Billets generated (initial fill and feed).
    pub billets_generated: u32,
    /// Billets of the initial fill generated: `billets.count`, or fewer when the run ended before the
    /// factory had placed them all.
    pub billets_loaded: u32,
    /// Billets thrown over the top (removed).
    pub billets_thrown: u32,
    /// Billets left in the box at the end.
    pub box_remaining_end: u32,
    /// When the counting window ended because fewer than `stop_remaining` billets were left in the box
    /// (s); `None` when it lasted to the end time.
    pub window_closed_s: Option<Real>,
    /// Billets in the box over time: (t (s), count), every [`SERIES_EVERY_S`].
    pub box_series: Vec<(Real, u32)>,
    /// The billets' force on the rake bars along the chain (N, all bars together, positive opposing the
    /// motion), averaged over each [`SERIES_EVERY_S`]: (t (s), billets in the box, mean force (N)).
    pub bar_force_series: Vec<(Real, u32, Real)>,
    /// The same force by chain phase while the chain runs: its mean over each [`PHASE_BINS`]th of a bar
    /// spacing of travel ([`crate::bar_phase`]), for the surrogate's periodic load.
    ///
    /// [`PHASE_BINS`]: crate::bar_phase::PHASE_BINS
    pub bar_phase_samples: Vec<crate::bar_phase::PhaseSample>,
}

/// A seed-filling run, step by step (the twin drives it with its own chain source).
pub struct SeedFilling {
    /// The configuration.
    pub config: SeedFillingConfig,
    /// The DEM world.
    pub world: DemWorld,
    /// The device in it.
    pub device: Device,
    /// The fill counter.
    pub counter: FillCounter,
    factory: ParticleFactory,
    feed: Option<ParticleFactory>,
    feed_tokens: Real,
    chain_state: ChainState,
    /// `[extensions.chain_vibration]`'s along-chain vibration: amplitude (m), frequency (Hz); `None` when
    /// off or of zero amplitude.
    vibration: Option<(Real, Real)>,
    /// Largest chain travel so far (m): with the vibration on, a bar is counted when it first passes the
    /// counting line, not again when it swings back and forth across it.
    max_travel_m: Real,
    box_remaining: u32,
    generated: u32,
    thrown: u32,
    sphere_steps: u64,
    box_series: Vec<(Real, u32)>,
    next_record_s: Real,
    next_progress_s: Real,
    next_series_s: Real,
    discharged: Vec<Real>,
    force_acc: (Real, u32),
    last_bar_force: Real,
    bar_force_series: Vec<(Real, u32, Real)>,
    phase: crate::bar_phase::PhaseSampler,
}

/// The DEM world with the device in it (no billets yet), the device, its fill counter and the material
/// ids: what a seed-filling run starts from, and the geometry (bars, counting line) a model without
/// billets needs.
pub fn build_device(
    config: &SeedFillingConfig,
) -> Result<(DemWorld, Device, FillCounter, DeviceMaterials), DeviceError> {
    let (mats, ids) = material_table(&config.effective_materials(), &config.effective_contacts());
    // Anything far outside the device has escaped (a billet thrown sideways): remove it.
    let domain = Aabb::new(Vec3::new(-3.0, -3.0, -2.0), Vec3::new(3.0, 3.0, 3.0));
    let mut world = DemWorld::new(config.simulation.world_params(config.time_step_s(), domain), mats);
    let device = Device::build(config, &mut world, ids.steel)?;
    let k = &config.counting;
    let pocket = Pocket {
        length_m: k.pocket_length_m,
        height_m: k.pocket_height_m,
        half_width_m: 0.5 * config.chain.width_m + k.pocket_side_margin_m,
        speed_tolerance: k.speed_tolerance,
    };
    let counter = FillCounter::new(&device, pocket);
    Ok((world, device, counter, ids))
}

/// Steps between housekeeping passes (removal of thrown billets, box count, feed): 1 ms at 40 µs.
const HOUSEKEEPING_STEPS: u64 = 25;

impl SeedFilling {
    /// Builds the world, the device, the billet generator and the counter.
    pub fn new(config: &SeedFillingConfig) -> Result<Self, DeviceError> {
        let config = config.clone();
        let (world, device, counter, ids) = build_device(&config)?;
        let b = &config.effective_billets();
        let shape = config.billet_shape();
        let region = device.insertion_region();
        let density = config.effective_materials().billet.density_kg_m3;
        let seed = config.simulation.seed;
        let factory = ParticleFactory::new(
            shape.clone(),
            b.diameter(),
            density,
            ids.billet,
            region,
            b.rate_per_s,
            b.count as usize,
            seed,
        );
        let feed = (config.feed.mode != FeedMode::Off).then(|| {
            ParticleFactory::new(shape, b.diameter(), density, ids.billet, region, 0.0, 0, seed ^ 0x9e37_79b9_7f4a_7c15)
        });
        let vibration = config
            .extensions
            .chain_vibration
            .as_ref()
            .filter(|v| v.amplitude_m > 0.0)
            .map(|v| (v.amplitude_m, v.frequency_hz));
        Ok(Self {
            config,
            world,
            device,
            counter,
            factory,
            feed,
            feed_tokens: 0.0,
            chain_state: ChainState::default(),
            vibration,
            max_travel_m: 0.0,
            box_remaining: 0,
            generated: 0,
            thrown: 0,
            sphere_steps: 0,
            box_series: Vec::new(),
            next_record_s: 0.0,
            next_progress_s: 0.0,
            next_series_s: 0.0,
            discharged: Vec::new(),
            force_acc: (0.0, 0),
            last_bar_force: 0.0,
            bar_force_series: Vec::new(),
            phase: Default::default(),
        })
    }

    /// Billets in the box at the last housekeeping pass.
    pub fn box_remaining(&self) -> u32 {
        self.box_remaining
    }

    /// Takes the times (s) at which billets left over the top into the seeding channel since the last call
    /// (found at the housekeeping passes, every 25 steps: 1 ms at 40 µs).
    pub fn take_discharged(&mut self) -> Vec<Real> {
        std::mem::take(&mut self.discharged)
    }

    /// The billets' contact forces on the rake bars along the chain's direction of motion, each bar's
    /// positive when it opposes the motion (N), from the last step.
    pub fn bar_forces_n(&self) -> Vec<Real> {
        self.bar_force_terms().collect()
    }

    fn bar_force_terms(&self) -> impl Iterator<Item = Real> + '_ {
        let (dev, st) = (&self.device, self.chain_state);
        dev.bars
            .iter()
            .enumerate()
            .map(move |(i, &id)| -self.world.kinematic_load(id).0.dot(&dev.bar_frame(i, st.travel_m).tangent))
    }

    /// [`SeedFilling::bar_forces_n`] summed over the bars, from the last step (N).
    pub fn bar_force_n(&self) -> Real {
        self.last_bar_force
    }

    /// Sum over the steps so far of the spheres in the world (the DEM's cost measure).
    pub fn sphere_steps(&self) -> u64 {
        self.sphere_steps
    }

    /// The chain state of the last step.
    pub fn chain_state(&self) -> ChainState {
        self.chain_state
    }

    fn generate(&mut self) {
        let mut ids = Vec::new();
        let t = self.world.time();
        self.generated += self.factory.insert_due(&mut self.world, &mut ids) as u32;
        let Some(feed) = self.feed.as_mut() else { return };
        let f = &self.config.feed;
        if t < self.config.chain.start_s {
            return;
        }
        let dt = HOUSEKEEPING_STEPS as Real * self.world.params.time_step_s;
        self.feed_tokens = (self.feed_tokens + f.rate_per_s * dt).min(f.rate_per_s.max(1.0));
        let want = match f.mode {
            FeedMode::Off => 0,
            FeedMode::Rate => self.feed_tokens.floor() as usize,
            FeedMode::Level => {
                (f.level.saturating_sub(self.box_remaining) as usize).min(self.feed_tokens.floor() as usize)
            }
        };
        if want > 0 {
            let placed = feed.insert_now(&mut self.world, want, &mut ids);
            self.feed_tokens -= placed as Real;
            self.generated += placed as u32;
        }
    }

    fn housekeeping(&mut self) {
        let dev = &self.device;
        let n = self.world.body_count();
        if (0..n).any(|k| dev.thrown_out(&self.world.body_state_at(k).position)) {
            let removed = self.world.remove_bodies_where(|s| dev.thrown_out(&s.position));
            self.thrown += removed.len() as u32;
            let t = self.world.time();
            self.discharged.extend(removed.iter().filter(|s| self.device.discharged(&s.position)).map(|_| t));
        }
        let dev = &self.device;
        self.box_remaining =
            (0..self.world.body_count()).filter(|&k| dev.in_box(&self.world.body_state_at(k).position)).count() as u32;
        self.generate();
        let t = self.world.time();
        let all_in = self.factory.inserted() >= self.config.billets.count as usize;
        if self.feed.is_none()
            && all_in
            && t >= self.config.chain.start_s
            && self.box_remaining < self.config.counting.stop_remaining
        {
            self.counter.close(t);
        }
    }

    /// Moves the chain to `state` instantly, without simulating the motion (to start mid-way, or to set
    /// up a test): bars that pass the lower tangent point are armed, no bar is counted. `state` is taken as
    /// it is (no `[extensions.chain_vibration]` added).
    pub fn jump_chain(&mut self, state: ChainState) {
        let before = self.chain_state;
        let _ = self.counter.crossings(&self.device, &before, &state);
        self.device.set_chain(&mut self.world, state);
        self.chain_state = state;
        self.max_travel_m = state.travel_m;
    }

    /// Billets in bar `bar`'s pocket now, with the chain at `state`.
    pub fn count_bar(&self, bar: usize, state: &ChainState) -> u32 {
        self.counter.pocket.count(&self.device.bar_frame(bar, state.travel_m), state.speed_mps, &self.billets())
    }

    /// Centre (m) and velocity (m/s) of every billet.
    fn billets(&self) -> Vec<(Vec3, Vec3)> {
        (0..self.world.body_count())
            .map(|k| {
                let s = self.world.body_state_at(k);
                (s.position, s.velocity)
            })
            .collect()
    }

    /// The chain state the device takes for the source's `state` at time `t_s` (s): with
    /// `[extensions.chain_vibration]` of amplitude A > 0 the vibration along the chain
    /// ([`ChainState::vibrated`]) added, otherwise `state` itself.
    pub fn device_chain_state(&self, state: ChainState, t_s: Real) -> ChainState {
        match self.vibration {
            Some((a, f)) => state.vibrated(a, f, t_s),
            None => state,
        }
    }

    /// Advances one step with the chain at `state` at the end of the step; reports fills to `hooks`.
    /// With `[extensions.chain_vibration]` the bars, the chain strip, the sprockets and the counter see
    /// [`SeedFilling::device_chain_state`] (the source's state with the vibration at the step's end time),
    /// and [`SeedFilling::chain_state`] returns that.
    pub fn step(&mut self, state: ChainState, hooks: &mut dyn FillHooks) {
        if self.world.steps() == 0 {
            self.housekeeping();
        }
        let state = self.device_chain_state(state, self.world.time() + self.world.params.time_step_s);
        let before = self.chain_state;
        self.device.set_chain(&mut self.world, state);
        self.world.step();
        self.sphere_steps += self.world.sphere_count() as u64;
        self.chain_state = state;
        let t = self.world.time();
        let dt = self.world.params.time_step_s;
        let crossings = if self.vibration.is_some() {
            // Only travel beyond the furthest so far can carry a bar across the line for the first time.
            let from = ChainState { travel_m: self.max_travel_m, ..before };
            self.max_travel_m = self.max_travel_m.max(state.travel_m);
            self.counter.crossings(&self.device, &from, &state)
        } else {
            self.counter.crossings(&self.device, &before, &state)
        };
        if !crossings.is_empty() {
            let billets = self.billets();
            for (bar, frac) in crossings {
                let frame = self.device.bar_frame(bar, state.travel_m);
                let count = self.counter.pocket.count(&frame, state.speed_mps, &billets);
                let tc = t - dt + frac * dt;
                if let Some(e) = self.counter.record(tc, bar, count, state.speed_mps, self.box_remaining) {
                    hooks.fill(&e);
                }
            }
        }
        if self.world.steps().is_multiple_of(HOUSEKEEPING_STEPS) {
            self.housekeeping();
        }
        self.last_bar_force = self.bar_force_terms().sum::<Real>();
        self.force_acc.0 += self.last_bar_force;
        self.force_acc.1 += 1;
        self.phase.push(
            self.device.bar_arc_m(0, state.travel_m),
            self.device.bar_spacing_m,
            state.speed_mps > 1e-3 && t > self.config.chain.start_s,
            self.box_remaining,
            self.last_bar_force,
        );
        if t + 0.5 * dt >= self.next_series_s {
            self.box_series.push((t, self.box_remaining));
            let (sum, n) = std::mem::take(&mut self.force_acc);
            self.bar_force_series.push((t, self.box_remaining, if n > 0 { sum / n as Real } else { 0.0 }));
            self.next_series_s += SERIES_EVERY_S;
        }
        let every = self.config.record.every_s;
        if every > 0.0 && t + 0.5 * dt >= self.next_record_s {
            hooks.snapshot(&self.world, &self.device);
            self.next_record_s += every;
        }
        if t + 0.5 * dt >= self.next_progress_s {
            hooks.progress(t, self.config.simulation.end_time_s, self.counter.events().len());
            self.next_progress_s += 0.05;
        }
    }

    /// Runs to the end time (or the end of the counting window if so configured) with `source`
    /// moving the chain.
    pub fn run(mut self, source: &mut dyn ChainSource, hooks: &mut dyn FillHooks) -> FillOutcome {
        let dt = self.world.params.time_step_s;
        let end = self.config.simulation.end_time_s;
        let steps = (end / dt).round() as u64;
        for k in 0..steps {
            let t_new = (k + 1) as Real * dt;
            let st = source.state_at(t_new);
            self.step(st, hooks);
            if !hooks.after_step(&self.world) || (self.config.counting.stop_at_window_end && !self.counter.is_open()) {
                break;
            }
        }
        self.housekeeping();
        self.finish()
    }

    /// Ends the run: closes the window and returns the outcome.
    pub fn finish(mut self) -> FillOutcome {
        let t = self.world.time();
        // The window closed early only if the box rule closed it before the run ended.
        let window = self.counter.closed_at_s();
        self.counter.close(t);
        let events = self.counter.into_events();
        FillOutcome {
            rates: Rates::from_counts(events.iter().map(|e| e.count)),
            events,
            sim_time_s: t,
            time_step_s: self.world.params.time_step_s,
            steps: self.world.steps(),
            sphere_steps: self.sphere_steps,
            billets_generated: self.generated,
            billets_loaded: self.factory.inserted().min(self.config.billets.count as usize) as u32,
            billets_thrown: self.thrown,
            box_remaining_end: self.box_remaining,
            window_closed_s: window,
            box_series: self.box_series,
            bar_force_series: self.bar_force_series,
            bar_phase_samples: self.phase.samples,
        }
    }
}

/// The chain source of a seed-filling run without a drive model (`canetwin fill`, `sweep`): the paper's
/// uniform chain at `[chain] speed_mps` from `start_s` ([`UniformChain`]), or with
/// `[extensions.chain_vibration] chordal_action = true` the same mean speed through the drive sprocket's
/// chordal action ([`ChordalChain`], `[chain]` pitch and sprocket teeth).
pub fn chain_source(config: &SeedFillingConfig) -> Box<dyn ChainSource + Send> {
    let c = &config.chain;
    match &config.extensions.chain_vibration {
        Some(v) if v.chordal_action => Box::new(ChordalChain {
            speed_mps: c.speed_mps,
            start_s: c.start_s,
            pitch_m: c.pitch_m,
            teeth: c.sprocket_teeth,
        }),
        _ => Box::new(UniformChain { speed_mps: c.speed_mps, start_s: c.start_s }),
    }
}

/// Runs the seed-filling experiment with the paper's uniform chain speed (or its chordal action,
/// [`chain_source`]).
pub fn run_seed_filling(config: &SeedFillingConfig, hooks: &mut dyn FillHooks) -> Result<FillOutcome, DeviceError> {
    let run = SeedFilling::new(config)?;
    let mut chain = chain_source(config);
    Ok(run.run(chain.as_mut(), hooks))
}
