//! Service names, QoS and openers: every process opens a service through these functions, so that whichever
//! process creates it, the service has the same settings (iceoryx2 fixes them at creation).

use crate::error::{BusError, detail};
use crate::payload::{ActuatorFrame, Alarm, DriveSample, FillEvent, Message, SensorFrame};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

/// The default instance.
pub const DEFAULT_INSTANCE: &str = "default";

/// Event ids on the event services (`fill`, `alarm`, `sensor`, `actuator`).
pub mod event_id {
    use iceoryx2::prelude::EventId;
    /// A message was published on the publish-subscribe service of the same name.
    pub const SAMPLE: EventId = EventId::new(1);
    /// A subscriber has taken the END_OF_RUN marker (the monitor's acknowledgement, which the twin waits for
    /// before it drops its ports).
    pub const END_ACK: EventId = EventId::new(2);
    /// Emitted by iceoryx2 when a notifier's node was found dead and cleaned up (the twin died).
    pub const NOTIFIER_DEAD: EventId = EventId::new(3);
}

/// The streams of an instance.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stream {
    /// `canetwin/<instance>/fill`: [`FillEvent`], publish-subscribe + event, twin → monitor and clients.
    Fill,
    /// `canetwin/<instance>/drive`: [`DriveSample`], publish-subscribe, twin → monitor and clients.
    Drive,
    /// `canetwin/<instance>/alarm`: [`Alarm`], publish-subscribe + event, monitor → clients.
    Alarm,
    /// `canetwin/<instance>/sensor`: [`SensorFrame`], publish-subscribe + event, twin → external controller.
    Sensor,
    /// `canetwin/<instance>/actuator`: [`ActuatorFrame`], publish-subscribe + event, controller → twin.
    Actuator,
}

/// The QoS a stream's service is created with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// Each subscriber's buffer (messages). Overflow is safe: the oldest message is dropped, the publisher
    /// never blocks, the subscriber finds the loss in `seq`.
    pub buffer: usize,
    /// Messages a subscriber that connects late receives at once (also covers a subscriber that the
    /// publisher meets only after its first sends).
    pub history: usize,
    /// Publishers at most: one twin (or one monitor) per instance, so that `seq` is one sequence.
    pub max_publishers: usize,
    /// Subscribers at most (the monitor, clients).
    pub max_subscribers: usize,
}

impl Stream {
    /// Every stream.
    pub const ALL: [Stream; 5] = [Stream::Fill, Stream::Drive, Stream::Alarm, Stream::Sensor, Stream::Actuator];

    /// The last part of the service name.
    pub const fn suffix(self) -> &'static str {
        match self {
            Stream::Fill => "fill",
            Stream::Drive => "drive",
            Stream::Alarm => "alarm",
            Stream::Sensor => "sensor",
            Stream::Actuator => "actuator",
        }
    }

    /// Whether the stream has an event service of the same name beside its publish-subscribe service.
    pub const fn has_event(self) -> bool {
        !matches!(self, Stream::Drive)
    }

    /// The stream's QoS.
    pub const fn qos(self) -> Qos {
        match self {
            // About 4096 bars or 41 s of control periods: the monitor may stall that long without loss.
            Stream::Fill | Stream::Drive => Qos { buffer: 4096, history: 64, max_publishers: 1, max_subscribers: 8 },
            Stream::Alarm => Qos { buffer: 1024, history: 64, max_publishers: 1, max_subscribers: 8 },
            // Lock-step: one frame in flight, a few spare.
            Stream::Sensor | Stream::Actuator => Qos { buffer: 16, history: 0, max_publishers: 1, max_subscribers: 2 },
        }
    }
}

/// Checks an instance name: 1 to 64 of `A-Z a-z 0-9 _ - .`.
pub fn check_instance(instance: &str) -> Result<(), BusError> {
    let ok = !instance.is_empty()
        && instance.len() <= 64
        && instance.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.');
    if ok { Ok(()) } else { Err(BusError::Instance(instance.to_owned())) }
}

/// `canetwin/<instance>/<stream>`.
pub fn service_name(instance: &str, stream: Stream) -> String {
    format!("canetwin/{instance}/{}", stream.suffix())
}

/// The name of the twin's node for an instance (the monitor's `twin_lost` looks for it among dead nodes).
pub fn twin_node_name(instance: &str) -> String {
    format!("canetwin-twin/{instance}")
}

/// The name of the monitor's node for an instance.
pub fn monitor_node_name(instance: &str) -> String {
    format!("canetwin-monitor/{instance}")
}

/// The publish-subscribe service of a stream, the payload type's.
pub type PubSub<T> = publish_subscribe::PortFactory<ipc::Service, T, ()>;
/// An event service.
pub type EventService = event::PortFactory<ipc::Service>;

/// Creates a node named `name`; with `handle_signals` iceoryx2 catches SIGINT/SIGTERM for it (the monitor),
/// without (the twin, whose CLI handles Ctrl-C itself) it registers no handler.
pub fn create_node(name: &str, handle_signals: bool) -> Result<Node<ipc::Service>, BusError> {
    let node_name = NodeName::new(name).map_err(|e| BusError::Node { name: name.to_owned(), detail: detail(e) })?;
    let mode =
        if handle_signals { SignalHandlingMode::HandleTerminationRequests } else { SignalHandlingMode::Disabled };
    // iceoryx2 warns on stderr that it runs on its built-in default config (which this project wants: see
    // spec/bus.md on config files); errors still show, and IOX2_LOG_LEVEL overrides.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(mode)
        .create::<ipc::Service>()
        .map_err(|e| BusError::Node { name: name.to_owned(), detail: detail(e) })
}

fn iox_service_name(instance: &str, stream: Stream) -> Result<(String, ServiceName), BusError> {
    check_instance(instance)?;
    let name = service_name(instance, stream);
    let service =
        ServiceName::new(&name).map_err(|e| BusError::Service { service: name.clone(), detail: detail(e) })?;
    Ok((name, service))
}

/// Opens (or creates) a stream's publish-subscribe service with the stream's [`Qos`]. `T` must be the
/// stream's payload (see [`StreamPayload`]).
pub fn open_pubsub<T: StreamPayload>(node: &Node<ipc::Service>, instance: &str) -> Result<PubSub<T>, BusError> {
    let (name, service) = iox_service_name(instance, T::STREAM)?;
    let qos = T::STREAM.qos();
    node.service_builder(&service)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(qos.buffer)
        .history_size(qos.history)
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .subscriber_max_borrowed_samples(2)
        .open_or_create()
        .map_err(|e| BusError::Service { service: name, detail: detail(e) })
}

/// Opens (or creates) a stream's event service; iceoryx2 emits [`event_id::NOTIFIER_DEAD`] on it when a
/// notifier's node is cleaned up as dead.
pub fn open_event(node: &Node<ipc::Service>, instance: &str, stream: Stream) -> Result<EventService, BusError> {
    let (name, service) = iox_service_name(instance, stream)?;
    node.service_builder(&service)
        .event()
        .max_notifiers(16)
        .max_listeners(16)
        .notifier_dead_event(event_id::NOTIFIER_DEAD)
        .open_or_create()
        .map_err(|e| BusError::Service { service: name, detail: detail(e) })
}

/// A payload and the stream it travels on.
pub trait StreamPayload: Message {
    /// The stream.
    const STREAM: Stream;
}

impl StreamPayload for FillEvent {
    const STREAM: Stream = Stream::Fill;
}
impl StreamPayload for DriveSample {
    const STREAM: Stream = Stream::Drive;
}
impl StreamPayload for Alarm {
    const STREAM: Stream = Stream::Alarm;
}
impl StreamPayload for SensorFrame {
    const STREAM: Stream = Stream::Sensor;
}
impl StreamPayload for ActuatorFrame {
    const STREAM: Stream = Stream::Actuator;
}

/// A publisher on a stream's service: never blocks (full subscriber buffers drop their oldest message).
pub fn create_publisher<T: StreamPayload>(
    service: &PubSub<T>,
    instance: &str,
) -> Result<Publisher<ipc::Service, T, ()>, BusError> {
    let port = |e: &dyn core::fmt::Debug| BusError::Port {
        service: service_name(instance, T::STREAM),
        port: "publisher",
        detail: detail(e),
    };
    match service.publisher_builder().backpressure_strategy(BackpressureStrategy::DiscardData).create() {
        Ok(p) => Ok(p),
        Err(iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers) => {
            Err(BusError::PublisherTaken { service: service_name(instance, T::STREAM) })
        }
        Err(e) => Err(port(&e)),
    }
}

/// A subscriber on a stream's service with the stream's full buffer and history.
pub fn create_subscriber<T: StreamPayload>(
    service: &PubSub<T>,
    instance: &str,
) -> Result<Subscriber<ipc::Service, T, ()>, BusError> {
    let qos = T::STREAM.qos();
    service.subscriber_builder().buffer_size(qos.buffer).history_request(qos.history).create().map_err(|e| {
        BusError::Port { service: service_name(instance, T::STREAM), port: "subscriber", detail: detail(e) }
    })
}

/// A notifier on an event service.
pub fn create_notifier(
    service: &EventService,
    instance: &str,
    stream: Stream,
) -> Result<Notifier<ipc::Service>, BusError> {
    service.notifier_builder().default_event_id(event_id::SAMPLE).create().map_err(|e| BusError::Port {
        service: service_name(instance, stream),
        port: "notifier",
        detail: detail(e),
    })
}

/// A listener on an event service.
pub fn create_listener(
    service: &EventService,
    instance: &str,
    stream: Stream,
) -> Result<Listener<ipc::Service>, BusError> {
    service.listener_builder().create().map_err(|e| BusError::Port {
        service: service_name(instance, stream),
        port: "listener",
        detail: detail(e),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_follow_the_spec() {
        assert_eq!(service_name("default", Stream::Fill), "canetwin/default/fill");
        let all: Vec<String> = Stream::ALL.iter().map(|&s| service_name("x", s)).collect();
        assert_eq!(
            all,
            ["canetwin/x/fill", "canetwin/x/drive", "canetwin/x/alarm", "canetwin/x/sensor", "canetwin/x/actuator"]
        );
        assert!(Stream::Fill.has_event() && !Stream::Drive.has_event() && Stream::Alarm.has_event());
    }

    #[test]
    fn instance_names_are_checked() {
        assert!(check_instance("default").is_ok());
        assert!(check_instance("test-1234_5.a").is_ok());
        for bad in ["", "a/b", "a b", "ü", &"x".repeat(65)] {
            assert!(check_instance(bad).is_err(), "{bad:?}");
        }
    }
}
