//! Firmware-style seed-meter speed control for a planter ECU (`spec/drive.md`, "Controller side").
//!
//! The crate is what an ECU could run unchanged: it sees the Hall sensor only as 32-bit wrapping timer captures
//! of the rising edges, the control period is fixed (default 10 ms), and everything lives in fixed-size structs.
//!
//! - [`estimator`]: wheel-speed estimators fed with capture ticks (T-method, M-method, M/T and a robust T-method
//!   that repairs missing edges and discards spurious ones), plus the quantisation formulas.
//! - [`pi`]: the PI speed loop (feedforward, output limits, anti-windup, setpoint ramp) and the linear model's
//!   step-response prediction.
//! - [`builtin`]: [`builtin::BuiltinController`], the estimator + PI + setpoint source + safe state, behind the
//!   [`Controller`] trait that a user's own controller implements too.
//!
//! The frames mirror the bus payloads of `spec/bus.md` (`SensorFrame`, `ActuatorFrame`) without the transport
//! fields (`run_id`, `mono_send_ns`, padding); the twin or a bus adapter copies the fields across.
//!
//! # `no_std` and no allocation: how it is checked
//!
//! - This file starts with `#![no_std]`, and no source file of the library declares `extern crate alloc` or
//!   `extern crate std`; the unit tests (`#[cfg(test)]`) use core only as well. Without `alloc` no `Vec`, `Box`
//!   or `String` can be named, so the compiler itself proves there is no heap allocation.
//! - `cargo tree -p canetwin-control -e normal` lists only `libm` (pure-Rust, `no_std` float functions) below
//!   the crate.
//! - `tests/no_std.rs` re-checks both facts on every `cargo test -p canetwin-control`: it reads the sources and
//!   `Cargo.toml` and fails if `#![no_std]` is missing, if `alloc`/`std` appear in library code, or if a normal
//!   dependency other than `libm` is added. (A build for a bare-metal target such as `thumbv7em-none-eabihf`
//!   is the final proof; that target is not installed on the development machine.)
#![no_std]

pub mod alarm;
pub mod builtin;
pub mod estimator;
pub mod pi;
#[cfg(test)]
mod tests;

/// What the controller receives each control period (mirrors the bus payload `SensorFrame`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorFrame {
    /// Sequence number of the frame, +1 per control period.
    pub seq: u64,
    /// End of this control period on the simulated clock, in ns.
    pub sim_time_ns: u64,
    /// Control period in ns (default 10 ms = 10 000 000 ns).
    pub period_ns: u64,
    /// Frequency of the capture timer in Hz (default 1 MHz); the timer is 32-bit and wraps.
    pub timer_hz: u32,
    /// Capture-timer value at the end of the period, in ticks (the ECU reads its own timer).
    pub timer_now: u32,
    /// Hall rising edges in this period; may exceed 16, but only the first 16 are in `edge_ticks`.
    pub edge_count: u32,
    /// Timer captures (ticks) of this period's edges, oldest first; `min(edge_count, 16)` are valid.
    pub edge_ticks: [u32; 16],
    /// Line pressure at the motor, in Pa.
    pub pressure_pa: f32,
    /// Ground speed of the planter, in m/s.
    pub ground_speed_mps: f32,
    /// Chain-wheel setpoint from a replayed profile in rpm, else 0 (never NaN).
    pub setpoint_rpm: f32,
}

impl SensorFrame {
    /// Number of edge captures in a frame.
    pub const CAPTURE_SLOTS: usize = 16;

    /// Capture-timer value in ticks at simulated time `sim_time_ns` (ns) for a timer of `timer_hz` (Hz):
    /// `floor(t · f) mod 2^32`, i.e. the twin's timer reads 0 at simulated time 0. Exact integer arithmetic.
    pub fn timer_now_from_sim_time(sim_time_ns: u64, timer_hz: u32) -> u32 {
        (u128::from(sim_time_ns) * u128::from(timer_hz) / 1_000_000_000) as u32
    }

    /// The captured edge ticks of this frame (at most 16, oldest first).
    pub fn captured_edges(&self) -> &[u32] {
        &self.edge_ticks[..(self.edge_count as usize).min(Self::CAPTURE_SLOTS)]
    }

    /// Edges of this period that happened but were not captured (beyond the 16 slots).
    pub fn lost_edges(&self) -> u32 {
        self.edge_count.saturating_sub(Self::CAPTURE_SLOTS as u32)
    }
}

/// What the controller sends back each control period (mirrors the bus payload `ActuatorFrame`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActuatorFrame {
    /// `seq` of the [`SensorFrame`] this frame answers.
    pub sensor_seq: u64,
    /// Valve command, a fraction of full flow in 0..1 (dimensionless; 1 = Q_max).
    pub valve_command: f32,
    /// Controller state bits, see [`flags`].
    pub controller_flags: u32,
}

/// Bits of [`ActuatorFrame::controller_flags`] and [`Telemetry::flags`].
pub mod flags {
    /// The controller is latched in its safe state and commands the valve closed (0) until it is cleared
    /// explicitly (`BuiltinController::clear_fault`).
    pub const SAFE_STATE: u32 = 1;
    /// The speed sensor is judged faulty: no Hall edge (or a zero speed estimate) for the stuck timeout while
    /// the valve was open or a speed was demanded. Set together with [`SAFE_STATE`].
    pub const SENSOR_FAULT: u32 = 2;
    /// The PI output hit a limit (0 or 1) in this period: the loop cannot follow and anti-windup is active.
    pub const SATURATED: u32 = 4;
    /// An edge of this period was not used as captured: discarded as spurious, repaired as a missing edge's
    /// neighbour, or lost because more than 16 edges arrived in one period.
    pub const EDGE_REJECTED: u32 = 8;
}

/// What a controller reports for logging (drive.csv): not sent to the plant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Telemetry {
    /// Setpoint after the ramp limiter in rpm (0 while stopped or in the safe state).
    pub setpoint_rpm: f32,
    /// The estimator's wheel speed in rpm.
    pub estimated_rpm: f32,
    /// The valve command sent, a fraction 0..1.
    pub valve_command: f32,
    /// The [`flags`] sent with it.
    pub flags: u32,
}

/// A speed controller with a fixed period: sensor frame in, actuator frame out. Users implement it for their
/// own logic; the twin calls [`Controller::step`] once every [`Controller::period_ns`] of simulated time.
pub trait Controller {
    /// The control period in ns (the twin's default is 10 ms).
    fn period_ns(&self) -> u64;
    /// One control period: the frame of the period that just ended in, the valve command for the next out.
    fn step(&mut self, frame: &SensorFrame) -> ActuatorFrame;
    /// What the last [`Controller::step`] computed, for logging.
    fn telemetry(&self) -> Telemetry;
}
