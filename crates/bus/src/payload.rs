//! The payloads of `spec/bus.md`: `#[repr(C)]`, fixed size, every field named (the padding too), a type name
//! equal to the struct name, so that a C, C++ or Python (ctypes) client can mirror them field for field.
//!
//! Every payload starts with the common head `seq: u64`, `run_id: u64`, `sim_time_ns: u64`, `mono_send_ns: u64`
//! and ends with `flags: u32` plus, where the size would not be a multiple of 8, an explicit `_pad: u32`. No
//! payload has implicit padding; the tests check every offset and size.
//!
//! `seq` starts at 1 on every stream of a run, so that 0 can mean "none" (`Alarm::fill_seq`).

use iceoryx2::prelude::ZeroCopySend;

/// Bits of every payload's `flags`.
pub mod flags {
    /// The counting window is open (bars are being counted).
    pub const COUNTING_ACTIVE: u32 = 1;
    /// The last message of a run (on the twin's streams a marker, not a bar or a control period).
    pub const END_OF_RUN: u32 = 2;
    /// The twin paces itself to the wall clock.
    pub const REALTIME: u32 = 4;
}

/// `bar_index` of a message that is not a bar (the END_OF_RUN marker, alarms no bar caused).
pub const NO_BAR: u32 = u32::MAX;

/// What every payload has: the common head and the flags.
pub trait Message: Copy + core::fmt::Debug + ZeroCopySend + 'static {
    /// +1 per message of the stream, from 1.
    fn seq(&self) -> u64;
    /// The twin run (random per run).
    fn run_id(&self) -> u64;
    /// Simulated time (ns).
    fn sim_time_ns(&self) -> u64;
    /// The sender's CLOCK_MONOTONIC at send (ns).
    fn mono_send_ns(&self) -> u64;
    /// [`flags`] bits.
    fn flags(&self) -> u32;
    /// Whether [`flags::END_OF_RUN`] is set.
    fn is_end_of_run(&self) -> bool {
        self.flags() & flags::END_OF_RUN != 0
    }
    /// Whether [`flags::COUNTING_ACTIVE`] is set.
    fn counting_active(&self) -> bool {
        self.flags() & flags::COUNTING_ACTIVE != 0
    }
}

macro_rules! message {
    ($t:ty) => {
        impl Message for $t {
            fn seq(&self) -> u64 {
                self.seq
            }
            fn run_id(&self) -> u64 {
                self.run_id
            }
            fn sim_time_ns(&self) -> u64 {
                self.sim_time_ns
            }
            fn mono_send_ns(&self) -> u64 {
                self.mono_send_ns
            }
            fn flags(&self) -> u32 {
                self.flags
            }
        }
    };
}

/// A counted rake bar (`canetwin/<instance>/fill`), or with [`flags::END_OF_RUN`] the end-of-run marker
/// (`bar_index` = [`NO_BAR`], `count` 0, `bar_pass` = the bars of the run).
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("FillEvent")]
#[repr(C)]
pub struct FillEvent {
    /// +1 per message, from 1.
    pub seq: u64,
    /// The twin run.
    pub run_id: u64,
    /// When the bar's upper face crossed the counting line, simulated ns.
    pub sim_time_ns: u64,
    /// The twin's CLOCK_MONOTONIC at send (ns).
    pub mono_send_ns: u64,
    /// Bar index on the chain (0 .. bars − 1), [`NO_BAR`] on the END_OF_RUN marker.
    pub bar_index: u32,
    /// Bars counted so far in the run, this one included.
    pub bar_pass: u32,
    /// Billets in the bar's pocket.
    pub count: u32,
    /// Billets left in the seed box.
    pub box_remaining: u32,
    /// Chain speed at the crossing (m/s).
    pub chain_speed_mps: f32,
    /// [`flags`] bits.
    pub flags: u32,
}
message!(FillEvent);

/// One control period of the drive (`canetwin/<instance>/drive`), or with [`flags::END_OF_RUN`] the end-of-run
/// marker (all values 0).
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("DriveSample")]
#[repr(C)]
pub struct DriveSample {
    /// +1 per message, from 1.
    pub seq: u64,
    /// The twin run.
    pub run_id: u64,
    /// End of the control period, simulated ns.
    pub sim_time_ns: u64,
    /// The twin's CLOCK_MONOTONIC at send (ns).
    pub mono_send_ns: u64,
    /// Setpoint after the controller's ramp (rpm).
    pub setpoint_rpm: f32,
    /// The controller's speed estimate (rpm).
    pub estimated_rpm: f32,
    /// The wheel's true speed (rpm).
    pub true_rpm: f32,
    /// Line pressure (Pa); NaN with the chain imposed.
    pub pressure_pa: f32,
    /// Valve command (0..1).
    pub valve_command: f32,
    /// Load torque on the motor (N·m).
    pub load_torque_nm: f32,
    /// Ground speed (m/s).
    pub ground_speed_mps: f32,
    /// [`flags`] bits.
    pub flags: u32,
}
message!(DriveSample);

/// An alarm from the monitor (`canetwin/<instance>/alarm`). The head's `seq` counts the alarms, `run_id` and
/// `sim_time_ns` are the twin run's and the triggering message's, `mono_send_ns` the monitor's send time.
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("Alarm")]
#[repr(C)]
pub struct Alarm {
    /// +1 per alarm, from 1.
    pub seq: u64,
    /// The twin run the alarm is about.
    pub run_id: u64,
    /// Simulated time of the message that fired it (ns).
    pub sim_time_ns: u64,
    /// The monitor's CLOCK_MONOTONIC at send (ns).
    pub mono_send_ns: u64,
    /// The monitor's CLOCK_MONOTONIC when it detected the alarm (ns).
    pub mono_detect_ns: u64,
    /// `seq` of the fill event that fired it, 0 if none.
    pub fill_seq: u64,
    /// `canetwin_control::alarm::AlarmKind` code (1 miss .. 10 twin_lost).
    pub kind: u32,
    /// 1 raised, 2 cleared, 3 event.
    pub state: u32,
    /// The bar that fired it, [`NO_BAR`] if none.
    pub bar_index: u32,
    /// The rule's value (unit per kind, see `AlarmKind::unit`).
    pub value: f32,
    /// [`flags`] bits of the triggering message.
    pub flags: u32,
    /// Explicit padding to a multiple of 8 bytes (0).
    pub _pad: u32,
}
message!(Alarm);

/// What the twin sends a lock-step external controller each control period (`canetwin/<instance>/sensor`).
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("SensorFrame")]
#[repr(C)]
pub struct SensorFrame {
    /// +1 per frame, from 1.
    pub seq: u64,
    /// The twin run.
    pub run_id: u64,
    /// End of the control period, simulated ns.
    pub sim_time_ns: u64,
    /// The twin's CLOCK_MONOTONIC at send (ns).
    pub mono_send_ns: u64,
    /// Control period (ns).
    pub period_ns: u64,
    /// Capture-timer frequency (Hz); the timer is 32-bit and wraps.
    pub timer_hz: u32,
    /// Hall rising edges in this period (may exceed 16).
    pub edge_count: u32,
    /// Timer captures of this period's edges, oldest first; `min(edge_count, 16)` are valid.
    pub edge_ticks: [u32; 16],
    /// Line pressure (Pa).
    pub pressure_pa: f32,
    /// Ground speed (m/s).
    pub ground_speed_mps: f32,
    /// Setpoint from a profile (rpm), else 0.
    pub setpoint_rpm: f32,
    /// [`flags`] bits.
    pub flags: u32,
}
message!(SensorFrame);

/// What a lock-step external controller answers (`canetwin/<instance>/actuator`).
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("ActuatorFrame")]
#[repr(C)]
pub struct ActuatorFrame {
    /// +1 per frame, from 1.
    pub seq: u64,
    /// The twin run it answers.
    pub run_id: u64,
    /// Simulated time of the sensor frame it answers (ns).
    pub sim_time_ns: u64,
    /// The controller's CLOCK_MONOTONIC at send (ns).
    pub mono_send_ns: u64,
    /// `seq` of the sensor frame it answers.
    pub sensor_seq: u64,
    /// Valve command, a fraction of full flow (0..1).
    pub valve_command: f32,
    /// The controller's state bits (`canetwin_control::flags`).
    pub controller_flags: u32,
    /// [`flags`] bits.
    pub flags: u32,
    /// Explicit padding to a multiple of 8 bytes (0).
    pub _pad: u32,
}
message!(ActuatorFrame);

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{offset_of, size_of};

    /// Each field's offset is the end of the previous one (no implicit padding) and the size is their sum.
    macro_rules! layout {
        ($t:ty, $size:expr, [$($field:ident : $bytes:expr),* $(,)?]) => {{
            let mut end = 0usize;
            $(
                assert_eq!(offset_of!($t, $field), end, "{}.{}", stringify!($t), stringify!($field));
                end += $bytes;
            )*
            assert_eq!(end, size_of::<$t>(), "{}: fields cover the whole struct", stringify!($t));
            assert_eq!(size_of::<$t>(), $size, stringify!($t));
            assert_eq!(size_of::<$t>() % 8, 0);
            assert_eq!(core::mem::align_of::<$t>(), 8);
        }};
    }

    #[test]
    fn layouts_have_no_implicit_padding() {
        layout!(FillEvent, 56, [seq: 8, run_id: 8, sim_time_ns: 8, mono_send_ns: 8, bar_index: 4, bar_pass: 4,
            count: 4, box_remaining: 4, chain_speed_mps: 4, flags: 4]);
        layout!(DriveSample, 64, [seq: 8, run_id: 8, sim_time_ns: 8, mono_send_ns: 8, setpoint_rpm: 4,
            estimated_rpm: 4, true_rpm: 4, pressure_pa: 4, valve_command: 4, load_torque_nm: 4, ground_speed_mps: 4,
            flags: 4]);
        layout!(Alarm, 72, [seq: 8, run_id: 8, sim_time_ns: 8, mono_send_ns: 8, mono_detect_ns: 8, fill_seq: 8,
            kind: 4, state: 4, bar_index: 4, value: 4, flags: 4, _pad: 4]);
        layout!(SensorFrame, 128, [seq: 8, run_id: 8, sim_time_ns: 8, mono_send_ns: 8, period_ns: 8, timer_hz: 4,
            edge_count: 4, edge_ticks: 64, pressure_pa: 4, ground_speed_mps: 4, setpoint_rpm: 4, flags: 4]);
        layout!(ActuatorFrame, 56, [seq: 8, run_id: 8, sim_time_ns: 8, mono_send_ns: 8, sensor_seq: 8,
            valve_command: 4, controller_flags: 4, flags: 4, _pad: 4]);
    }

    #[test]
    fn flags_are_the_spec_bits() {
        assert_eq!((flags::COUNTING_ACTIVE, flags::END_OF_RUN, flags::REALTIME), (1, 2, 4));
        let e = FillEvent { flags: flags::END_OF_RUN | flags::REALTIME, ..Default::default() };
        assert!(e.is_end_of_run() && !e.counting_active());
    }
}
