//! One clock for the fill side, the drive, the Hall sensor and the controller.
//!
//! The fill side (the DEM) sets the step dt. Each step the drive advances from t to t + dt with the
//! valve command in force and the billets' bar force of the previous step (a staggered two-way coupling:
//! the DEM's contact forces load the motor, the motor's chain position moves the bars). A control
//! instant k·T_c that falls inside a step splits the drive's step there, so the controller sees exactly
//! the Hall edges latched before its instant and its new command acts from that instant on. Hall edges
//! come at their interpolated times. Everything is sequential and seeded: the same configuration and
//! seed give bitwise the same trial for any number of DEM threads.

use crate::meter::{MeterEvents, MeterModel};
use crate::schedule::{Gearing, Schedule};
use canetwin_control::{ActuatorFrame, Controller, SensorFrame, Telemetry};
use canetwin_drive::{HallEdge, HallSensor, Plant};
use canetwin_meter::chain::ChainState;
use canetwin_meter::counter::FillEvent;
use std::collections::VecDeque;
use std::f64::consts::PI;
use std::time::{Duration, Instant};

/// How the chain is driven.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ChainMode {
    /// The controller closes the loop through the hydraulic plant (the setpoint is followed).
    Closed,
    /// The demanded rpm is imposed on the drive wheel directly (open loop): no hydraulics, the Hall sensor
    /// and the fill side still run.
    Imposed,
}

/// A fixed obstacle in a bar's way (a jammed bar): from `at_s` the chain meets a stiff stop.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Jam {
    /// When the bar jams (s); negative: never (default −1).
    pub at_s: f64,
    /// Stiffness of the stop along the chain (N/m; default 1e6: 1.4 mm at the relief torque).
    pub stiffness_n_per_m: f64,
    /// Damping of the stop (N·s/m; default 2000, about critical for the drive's 6 kg reflected mass).
    pub damping_n_s_per_m: f64,
}

impl Default for Jam {
    fn default() -> Self {
        Self { at_s: -1.0, stiffness_n_per_m: 1e6, damping_n_s_per_m: 2000.0 }
    }
}

/// One logged sample of the drive and the controller (a row of `drive.csv`, a `DriveSample` on the bus).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DriveSample {
    /// Time (s).
    pub t_s: f64,
    /// Setpoint after the controller's ramp (rpm).
    pub setpoint_rpm: f64,
    /// The controller's speed estimate (rpm).
    pub estimated_rpm: f64,
    /// The wheel's true speed (rpm).
    pub true_rpm: f64,
    /// Line pressure (Pa); NaN with the chain imposed.
    pub pressure_pa: f64,
    /// Valve command (0..1).
    pub valve_command: f64,
    /// Load torque on the motor: bars' lever × bar force + chain friction (N·m).
    pub load_torque_nm: f64,
    /// Chain speed (m/s).
    pub chain_speed_mps: f64,
    /// Ground speed (m/s).
    pub ground_speed_mps: f64,
    /// The controller's flags (`canetwin_control::flags`).
    pub controller_flags: u32,
    /// Whether the fill counter's window is open (bars are being counted).
    pub counting_active: bool,
}

/// A billet on the row.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Landing {
    /// Landing time (s).
    pub t_s: f64,
    /// Position along the row (m): ground distance travelled by then.
    pub position_m: f64,
}

/// Where the twin's results go while it runs (the trial writer, the bus publisher, a progress bar).
/// Every method has a no-op default.
pub trait TwinSink {
    /// A bar was counted; `counting_active` says whether the counting window is still open.
    fn fill(&mut self, event: &FillEvent, counting_active: bool) {
        let _ = (event, counting_active);
    }
    /// A control period ended.
    fn drive(&mut self, sample: &DriveSample) {
        let _ = sample;
    }
    /// About every 0.05 s of simulated time; returning `false` stops the run there (Ctrl-C).
    fn progress(&mut self, t_s: f64, end_s: f64) -> bool {
        let _ = (t_s, end_s);
        true
    }
}

/// A sink that keeps nothing.
pub struct NoSink;
impl TwinSink for NoSink {}

/// Real-time pacing statistics.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Pacing {
    /// Whether the twin paced itself to the wall clock.
    pub realtime: bool,
    /// Control periods that ended later on the wall clock than on the simulated clock by more than one
    /// period (overruns), count.
    pub overruns: u64,
    /// Largest lag of simulated time behind the wall clock: how far the twin fell behind (s).
    pub max_lag_s: f64,
    /// Lag at the end (s).
    pub final_lag_s: f64,
}

/// What a twin run produced.
#[derive(Clone, Debug, Default)]
pub struct TwinOutcome {
    /// Counted bars.
    pub fills: Vec<FillEvent>,
    /// Drive samples, every `record_every_s`.
    pub drive: Vec<DriveSample>,
    /// Hall edges: latched time (s).
    pub hall_s: Vec<f64>,
    /// Billets on the row, in landing order.
    pub row: Vec<Landing>,
    /// Billets still falling through the seeding channel at the end, count.
    pub in_flight: usize,
    /// Simulated time (s).
    pub sim_time_s: f64,
    /// Wall time (s).
    pub wall_time_s: f64,
    /// Steps of the fill side.
    pub steps: u64,
    /// Sphere-steps of the DEM.
    pub sphere_steps: u64,
    /// Largest |T_load − (lever · F_bars + T_chain)| over every step (N·m): the torque identity's residual.
    pub torque_identity_max_err_nm: f64,
    /// Largest load torque on the motor (N·m).
    pub max_load_torque_nm: f64,
    /// Largest line pressure (Pa).
    pub max_pressure_pa: f64,
    /// Real-time pacing.
    pub pacing: Pacing,
    /// Whether the run stopped early (Ctrl-C).
    pub interrupted: bool,
    /// Ground distance travelled (m).
    pub ground_distance_m: f64,
}

/// Settings of a twin run besides its parts.
#[derive(Clone, Debug)]
pub struct RunSettings {
    /// Simulated time to run (s).
    pub duration_s: f64,
    /// How the chain is driven.
    pub mode: ChainMode,
    /// Keep a drive sample this often (s; a multiple of the control period; 0 = every period).
    pub record_every_s: f64,
    /// Pace to the wall clock.
    pub realtime: bool,
    /// Drop delay from leaving the top sprocket to landing on the row (s).
    pub drop_delay_s: f64,
    /// A jammed bar.
    pub jam: Jam,
    /// Gearing (planting-rate arithmetic, the open loop's rpm).
    pub gearing: Gearing,
    /// Keep every Hall edge in the outcome.
    pub keep_hall: bool,
    /// A vibration of the chain along its path (`chain_vibration`): its inertial load on the drive.
    pub chain_shake: ChainShake,
}

/// The drive's load from a chain vibrating along its path with displacement A sin(2πft): the chain's
/// moving mass m accelerated at −A (2πf)² sin(2πft) needs the force m A (2πf)² sin(2πft) (N) along the
/// chain, on top of the billets' load, while the chain runs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ChainShake {
    /// Amplitude A (m); 0 = none.
    pub amplitude_m: f64,
    /// Frequency f (Hz).
    pub frequency_hz: f64,
    /// Moving mass m (kg).
    pub mass_kg: f64,
}

impl ChainShake {
    /// The force (N) at time `t_s` (s) with the chain moving at `speed_mps` (m/s).
    pub fn force_n(&self, t_s: f64, speed_mps: f64) -> f64 {
        if self.amplitude_m <= 0.0 || speed_mps.abs() < 1e-3 {
            return 0.0;
        }
        let w = std::f64::consts::TAU * self.frequency_hz;
        self.mass_kg * self.amplitude_m * w * w * (w * t_s).sin()
    }
}

/// The wheel: the hydraulic plant, or a wheel turned at the imposed speed.
enum Wheel {
    Hydraulic(Box<Plant>),
    Imposed { theta: f64, omega: f64, travel_per_rad: f64 },
}

impl Wheel {
    fn theta(&self) -> f64 {
        match self {
            Self::Hydraulic(p) => p.wheel_angle_rad(),
            Self::Imposed { theta, .. } => *theta,
        }
    }
    fn omega(&self) -> f64 {
        match self {
            Self::Hydraulic(p) => p.omega_rad_s(),
            Self::Imposed { omega, .. } => *omega,
        }
    }
    fn chain(&self) -> ChainState {
        match self {
            Self::Hydraulic(p) => ChainState { travel_m: p.chain_travel_m(), speed_mps: p.chain_speed_mps() },
            Self::Imposed { theta, omega, travel_per_rad } => {
                ChainState { travel_m: theta * travel_per_rad, speed_mps: omega * travel_per_rad }
            }
        }
    }
}

/// The twin: a fill side, the drive, the Hall sensor, a controller and the demand schedule.
pub struct Twin<'a, M: MeterModel> {
    /// The fill side.
    pub meter: M,
    wheel: Wheel,
    hall: HallSensor,
    controller: &'a mut dyn Controller,
    schedule: Schedule,
    settings: RunSettings,
}

fn rpm(omega: f64) -> f64 {
    omega * 60.0 / (2.0 * PI)
}

impl<'a, M: MeterModel> Twin<'a, M> {
    /// Assembles a twin. With [`ChainMode::Imposed`] the plant is not simulated; `plant` still gives the
    /// chain's travel per radian of the wheel.
    pub fn new(
        meter: M,
        plant: Plant,
        hall: HallSensor,
        controller: &'a mut dyn Controller,
        schedule: Schedule,
        settings: RunSettings,
    ) -> Self {
        let wheel = match settings.mode {
            ChainMode::Closed => Wheel::Hydraulic(Box::new(plant)),
            ChainMode::Imposed => {
                Wheel::Imposed { theta: 0.0, omega: 0.0, travel_per_rad: plant.params().mean_lever_m() }
            }
        };
        Self { meter, wheel, hall, controller, schedule, settings }
    }

    /// Runs for the configured duration (or until the sink stops it).
    pub fn run(&mut self, sink: &mut dyn TwinSink) -> TwinOutcome {
        let wall0 = Instant::now();
        let dt = self.meter.time_step_s();
        let tc = self.controller.period_ns() as f64 * 1e-9;
        let end = self.settings.duration_s;
        // Whole steps until the duration is reached (the last may end up to one step past it), so every
        // control instant up to the duration happens.
        let steps = (end / dt - 1e-9).ceil().max(1.0) as u64;
        let record_every = (self.settings.record_every_s / tc).round().max(1.0) as u64;
        let timer_hz = self.hall.config().timer_hz as u32;
        let jam = self.settings.jam;

        let mut out = TwinOutcome {
            pacing: Pacing { realtime: self.settings.realtime, ..Pacing::default() },
            ..Default::default()
        };
        let mut events = MeterEvents::default();
        let mut edges: Vec<HallEdge> = Vec::new();
        let mut frame_edges: Vec<u32> = Vec::new();
        let mut u = 0.0f64;
        let mut ctrl_k: u64 = 0; // control instants done
        let mut seq: u64 = 0;
        let mut jam_at: Option<f64> = None;
        let mut ground_x = 0.0f64;
        let mut pending: VecDeque<f64> = VecDeque::new(); // landing times
        let mut next_progress = 0.0f64;
        let mut t_cur = 0.0f64;

        for k in 0..steps {
            let t1 = (k + 1) as f64 * dt;
            let demand = self.schedule.at(t_cur);
            // The bars' load from the last DEM step, plus a jammed bar's stop.
            let chain = self.wheel.chain();
            if jam.at_s >= 0.0 && t_cur >= jam.at_s && jam_at.is_none() {
                jam_at = Some(chain.travel_m);
            }
            let jam_force = |c: &ChainState| match jam_at {
                Some(x0) if c.travel_m > x0 => {
                    (jam.stiffness_n_per_m * (c.travel_m - x0) + jam.damping_n_s_per_m * c.speed_mps).max(0.0)
                }
                _ => 0.0,
            };
            let force = self.meter.bar_force_n()
                + jam_force(&chain)
                + self.settings.chain_shake.force_n(t_cur, chain.speed_mps);

            // The drive from t_cur to t1, split at control instants.
            loop {
                let t_ctrl = (ctrl_k + 1) as f64 * tc;
                let t_to = if t_ctrl <= t1 + 1e-12 * t1.max(1.0) { t_ctrl.min(t1) } else { t1 };
                let (th0, h) = (self.wheel.theta(), t_to - t_cur);
                if h > 0.0 {
                    self.advance_wheel(t_cur, h, u, force, demand.setpoint_rpm, &mut out);
                }
                edges.clear();
                self.hall.advance(t_cur, th0, t_to, self.wheel.theta(), &mut edges);
                for e in &edges {
                    frame_edges.push(e.ticks);
                    if self.settings.keep_hall {
                        out.hall_s.push(e.t_s);
                    }
                }
                t_cur = t_to;
                if t_to < t_ctrl - 1e-12 * t1.max(1.0) {
                    break;
                }
                // A control instant.
                ctrl_k += 1;
                let d = self.schedule.at(t_cur);
                let pressure = match &self.wheel {
                    Wheel::Hydraulic(p) => p.pressure_pa(),
                    Wheel::Imposed { .. } => f64::NAN,
                };
                let mut ticks = [0u32; 16];
                for (slot, &tk) in ticks.iter_mut().zip(&frame_edges) {
                    *slot = tk;
                }
                let sim_ns = (ctrl_k as u128 * self.controller.period_ns() as u128) as u64;
                let frame = SensorFrame {
                    seq,
                    sim_time_ns: sim_ns,
                    period_ns: self.controller.period_ns(),
                    timer_hz,
                    timer_now: SensorFrame::timer_now_from_sim_time(sim_ns, timer_hz),
                    edge_count: frame_edges.len() as u32,
                    edge_ticks: ticks,
                    pressure_pa: if pressure.is_finite() { pressure as f32 } else { 0.0 },
                    ground_speed_mps: if d.active { d.ground_speed_mps as f32 } else { 0.0 },
                    setpoint_rpm: d.setpoint_rpm as f32,
                };
                frame_edges.clear();
                let act: ActuatorFrame = self.controller.step(&frame);
                seq += 1;
                u = f64::from(act.valve_command).clamp(0.0, 1.0);
                if !u.is_finite() {
                    u = 0.0;
                }
                let telemetry = self.controller.telemetry();
                let sample = self.sample(t_cur, &telemetry, u, force, d.ground_speed_mps, act.controller_flags);
                sink.drive(&sample);
                if ctrl_k.is_multiple_of(record_every) {
                    out.drive.push(sample);
                }
                if self.settings.realtime {
                    self.pace(wall0, t_cur, tc, &mut out.pacing);
                }
                if t_cur >= t1 - 1e-12 * t1.max(1.0) {
                    break;
                }
            }
            t_cur = t1;

            // The fill side with the chain where the drive put it.
            let chain = self.wheel.chain();
            self.meter.step(chain, &mut events);
            let open = self.meter.counting_open();
            for e in &events.fills {
                sink.fill(e, open);
                out.fills.push(*e);
            }
            for &td in &events.discharged {
                pending.push_back(td + self.settings.drop_delay_s);
            }
            ground_x += demand.ground_speed_mps * dt;
            while pending.front().is_some_and(|&tl| tl <= t1) {
                let tl = pending.pop_front().expect("checked");
                out.row.push(Landing { t_s: tl, position_m: ground_x - demand.ground_speed_mps * (t1 - tl) });
            }
            if t1 >= next_progress {
                next_progress += 0.05;
                if !sink.progress(t1, end) {
                    out.interrupted = true;
                    out.steps = k + 1;
                    break;
                }
            }
            out.steps = k + 1;
        }
        out.in_flight = pending.len();
        out.sim_time_s = t_cur;
        out.wall_time_s = wall0.elapsed().as_secs_f64();
        out.sphere_steps = self.meter.sphere_steps();
        out.ground_distance_m = ground_x;
        if out.pacing.realtime {
            out.pacing.final_lag_s = (out.wall_time_s - out.sim_time_s).max(0.0);
        }
        out
    }

    fn advance_wheel(&mut self, t: f64, h: f64, u: f64, force: f64, setpoint_rpm: f64, out: &mut TwinOutcome) {
        match &mut self.wheel {
            Wheel::Hydraulic(p) => {
                p.step(t, h, u, force);
                let identity = p.lever_m() * force + p.chain_friction_nm();
                out.torque_identity_max_err_nm =
                    out.torque_identity_max_err_nm.max((p.load_torque_nm() - identity).abs());
                out.max_load_torque_nm = out.max_load_torque_nm.max(p.load_torque_nm());
                out.max_pressure_pa = out.max_pressure_pa.max(p.pressure_pa());
            }
            Wheel::Imposed { theta, omega, .. } => {
                let target = self.schedule.target_rpm(t, &self.settings.gearing).max(0.0);
                let _ = setpoint_rpm;
                *omega = target * 2.0 * PI / 60.0;
                *theta += *omega * h;
            }
        }
    }

    fn sample(&self, t: f64, tel: &Telemetry, u: f64, force: f64, ground: f64, flags: u32) -> DriveSample {
        let chain = self.wheel.chain();
        let (pressure, load) = match &self.wheel {
            Wheel::Hydraulic(p) => (p.pressure_pa(), p.load_torque_nm()),
            Wheel::Imposed { travel_per_rad, .. } => (f64::NAN, travel_per_rad * force),
        };
        DriveSample {
            t_s: t,
            setpoint_rpm: f64::from(tel.setpoint_rpm),
            estimated_rpm: f64::from(tel.estimated_rpm),
            true_rpm: rpm(self.wheel.omega()),
            pressure_pa: pressure,
            valve_command: u,
            load_torque_nm: load,
            chain_speed_mps: chain.speed_mps,
            ground_speed_mps: ground,
            controller_flags: flags,
            counting_active: self.meter.counting_open(),
        }
    }

    fn pace(&self, wall0: Instant, t_sim: f64, tc: f64, pacing: &mut Pacing) {
        let wall = wall0.elapsed().as_secs_f64();
        if wall < t_sim {
            std::thread::sleep(Duration::from_secs_f64(t_sim - wall));
        } else {
            let lag = wall - t_sim;
            pacing.max_lag_s = pacing.max_lag_s.max(lag);
            if lag > tc {
                pacing.overruns += 1;
            }
        }
    }
}
