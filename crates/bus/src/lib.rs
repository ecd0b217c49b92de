//! The iceoryx2 bus of canetwin (`spec/bus.md`): the `#[repr(C)]` payloads, the service names and their QoS,
//! and [`BusSink`], the twin's publisher.
//!
//! - [`payload`]: `FillEvent`, `DriveSample`, `Alarm`, `SensorFrame`, `ActuatorFrame` and the [`flags`] bits.
//! - [`service`]: `canetwin/<instance>/<stream>` names, per-stream [`Qos`], and the openers every process uses so
//!   that a service has the same settings whoever creates it.
//! - [`sink`]: [`BusSink`], a `canetwin_twin::cosim::TwinSink` that publishes fill events and drive samples.
//! - [`external`]: [`ExternalController`], a `canetwin_control::Controller` in another process, in lock-step
//!   over the `sensor` and `actuator` streams.
//! - [`clock`]: CLOCK_MONOTONIC (the clock of `mono_send_ns` and of the monitor's latencies) and run ids.
//!
//! Both ends must run as the same user and meet in the same iceoryx2 domain: the default configuration, or a
//! file loaded explicitly by path. Never leave a `config/iceoryx2.toml` in a working directory by accident
//! (iceoryx2 reads it from there first).

pub mod clock;
mod error;
pub mod external;
pub mod payload;
pub mod service;
pub mod sink;

pub use clock::{mono_now_ns, new_run_id};
pub use error::BusError;
pub use external::{ExternalController, ExternalError, LinkReport};
pub use payload::{ActuatorFrame, Alarm, DriveSample, FillEvent, Message, NO_BAR, SensorFrame, flags};
pub use service::{DEFAULT_INSTANCE, Qos, Stream, StreamPayload, event_id, service_name};
pub use sink::{BusSink, FinishReport, SinkOptions};

/// The iceoryx2 crate this bus is built on (for clients that need its types, e.g. the monitor).
pub use iceoryx2;
