//! The twin's publisher: a [`TwinSink`] that puts every counted bar on `canetwin/<instance>/fill` (and wakes the
//! subscribers through the event service of the same name) and every control period on
//! `canetwin/<instance>/drive`.

use crate::clock::{mono_now_ns, new_run_id, sim_ns};
use crate::error::{BusError, detail};
use crate::payload::{DriveSample, FillEvent, NO_BAR, flags};
use crate::service::{
    EventService, PubSub, Stream, create_listener, create_node, create_notifier, create_publisher, event_id,
    open_event, open_pubsub, service_name, twin_node_name,
};
use canetwin_meter::counter;
use canetwin_twin::cosim::{self, TwinSink};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};

/// Settings of a [`BusSink`].
#[derive(Clone, Debug, PartialEq)]
pub struct SinkOptions {
    /// Set [`flags::REALTIME`] on every message (the twin paces to the wall clock).
    pub realtime: bool,
    /// How long [`BusSink::finish`] waits at most for a subscriber to take the END_OF_RUN marker (default 1 s;
    /// it returns at once when no one subscribes).
    pub finish_timeout: Duration,
}

impl Default for SinkOptions {
    fn default() -> Self {
        Self { realtime: false, finish_timeout: Duration::from_secs(1) }
    }
}

/// What [`BusSink::finish`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FinishReport {
    /// The run.
    pub run_id: u64,
    /// Fill messages sent, the END_OF_RUN marker included.
    pub fill_messages: u64,
    /// Drive messages sent, the END_OF_RUN marker included.
    pub drive_messages: u64,
    /// Bars published.
    pub bars: u32,
    /// Subscribers of the fill stream at the end.
    pub subscribers: usize,
    /// Whether a subscriber acknowledged the END_OF_RUN marker in time.
    pub acknowledged: bool,
    /// How long it waited for that.
    pub waited: Duration,
    /// Messages that could not be sent during the run.
    pub send_errors: u64,
}

/// Publishes a twin run on the bus. Create it with [`BusSink::open`], hand it to `Twin::run` as the sink, and
/// end the run with [`BusSink::finish`] (which sends END_OF_RUN; a sink dropped without it ends the run
/// silently, and the monitor reports the twin `stale`).
///
/// Publishing never blocks the twin: subscriber buffers overflow safely (the oldest message goes, the
/// subscriber sees the loss in `seq`), and a failed send is counted ([`BusSink::send_errors`]), not fatal.
pub struct BusSink {
    instance: String,
    run_id: u64,
    options: SinkOptions,
    fill_seq: u64,
    drive_seq: u64,
    bars: u32,
    last_sim_ns: u64,
    last_box_remaining: u32,
    send_errors: u64,
    first_error: Option<BusError>,
    // Ports first, then services, the node last (fields drop in order).
    fill_publisher: Publisher<ipc::Service, FillEvent, ()>,
    drive_publisher: Publisher<ipc::Service, DriveSample, ()>,
    fill_notifier: Notifier<ipc::Service>,
    fill_listener: Listener<ipc::Service>,
    fill_service: PubSub<FillEvent>,
    drive_service: PubSub<DriveSample>,
    _fill_event: EventService,
    _node: Node<ipc::Service>,
}

impl BusSink {
    /// Opens the fill (publish-subscribe + event) and drive services of `instance` under a new random run id.
    /// The node is named [`twin_node_name`] and registers no signal handler (the twin's CLI handles Ctrl-C).
    pub fn open(instance: &str, options: SinkOptions) -> Result<Self, BusError> {
        crate::service::check_instance(instance)?;
        let node = create_node(&twin_node_name(instance), false)?;
        let fill_service = open_pubsub::<FillEvent>(&node, instance)?;
        let drive_service = open_pubsub::<DriveSample>(&node, instance)?;
        let fill_event = open_event(&node, instance, Stream::Fill)?;
        let fill_publisher = match create_publisher(&fill_service, instance) {
            // A crashed twin's port may still hold the slot: clean dead nodes up once and retry.
            Err(BusError::PublisherTaken { .. }) if node.try_cleanup_dead_nodes().cleanups > 0 => {
                create_publisher(&fill_service, instance)?
            }
            r => r?,
        };
        let drive_publisher = create_publisher(&drive_service, instance)?;
        let fill_notifier = create_notifier(&fill_event, instance, Stream::Fill)?;
        let fill_listener = create_listener(&fill_event, instance, Stream::Fill)?;
        Ok(Self {
            instance: instance.to_owned(),
            run_id: new_run_id(),
            options,
            fill_seq: 0,
            drive_seq: 0,
            bars: 0,
            last_sim_ns: 0,
            last_box_remaining: 0,
            send_errors: 0,
            first_error: None,
            fill_publisher,
            drive_publisher,
            fill_notifier,
            fill_listener,
            fill_service,
            drive_service,
            _fill_event: fill_event,
            _node: node,
        })
    }

    /// The run's id (random, non-zero).
    pub fn run_id(&self) -> u64 {
        self.run_id
    }

    /// The instance.
    pub fn instance(&self) -> &str {
        &self.instance
    }

    /// Subscribers of the fill stream now.
    pub fn fill_subscribers(&self) -> usize {
        self.fill_service.dynamic_config().number_of_subscribers()
    }

    /// Subscribers of the drive stream now.
    pub fn drive_subscribers(&self) -> usize {
        self.drive_service.dynamic_config().number_of_subscribers()
    }

    /// Whether both streams have a subscriber. A monitor subscribes to them one after the other; a twin
    /// that starts when only the fill stream has one can publish more drive samples than the drive
    /// stream's history holds before the second subscriber exists, and the monitor then reports them lost.
    pub fn subscribed(&self) -> bool {
        self.fill_subscribers() > 0 && self.drive_subscribers() > 0
    }

    /// Messages that could not be sent so far.
    pub fn send_errors(&self) -> u64 {
        self.send_errors
    }

    /// The first send error, if any.
    pub fn first_error(&self) -> Option<&BusError> {
        self.first_error.as_ref()
    }

    fn base_flags(&self, counting_active: bool) -> u32 {
        (if counting_active { flags::COUNTING_ACTIVE } else { 0 })
            | (if self.options.realtime { flags::REALTIME } else { 0 })
    }

    fn send_fill(&mut self, mut msg: FillEvent) -> Result<(), BusError> {
        self.fill_seq += 1;
        msg.seq = self.fill_seq;
        msg.run_id = self.run_id;
        msg.mono_send_ns = mono_now_ns();
        self.last_sim_ns = self.last_sim_ns.max(msg.sim_time_ns);
        let service = || service_name(&self.instance, Stream::Fill);
        self.fill_publisher.send_copy(msg).map_err(|e| BusError::Transfer {
            service: service(),
            action: "send",
            detail: detail(e),
        })?;
        self.fill_notifier.notify_with_custom_event_id(event_id::SAMPLE).map_err(|e| BusError::Transfer {
            service: service(),
            action: "notify",
            detail: detail(e),
        })?;
        Ok(())
    }

    fn send_drive(&mut self, mut msg: DriveSample) -> Result<(), BusError> {
        self.drive_seq += 1;
        msg.seq = self.drive_seq;
        msg.run_id = self.run_id;
        msg.mono_send_ns = mono_now_ns();
        self.last_sim_ns = self.last_sim_ns.max(msg.sim_time_ns);
        self.drive_publisher.send_copy(msg).map(|_| ()).map_err(|e| BusError::Transfer {
            service: service_name(&self.instance, Stream::Drive),
            action: "send",
            detail: detail(e),
        })
    }

    /// Publishes one counted bar (`bar_pass` counts it) and notifies the fill event.
    pub fn publish_fill(&mut self, event: &counter::FillEvent, counting_active: bool) -> Result<(), BusError> {
        self.bars = self.bars.saturating_add(1);
        self.last_box_remaining = event.box_remaining;
        let msg = FillEvent {
            sim_time_ns: sim_ns(event.t_s),
            bar_index: event.bar_index,
            bar_pass: self.bars,
            count: event.count,
            box_remaining: event.box_remaining,
            chain_speed_mps: event.chain_speed_mps as f32,
            flags: self.base_flags(counting_active),
            ..FillEvent::default()
        };
        self.send_fill(msg)
    }

    /// Publishes one control period.
    pub fn publish_drive(&mut self, sample: &cosim::DriveSample) -> Result<(), BusError> {
        let msg = DriveSample {
            sim_time_ns: sim_ns(sample.t_s),
            setpoint_rpm: sample.setpoint_rpm as f32,
            estimated_rpm: sample.estimated_rpm as f32,
            true_rpm: sample.true_rpm as f32,
            pressure_pa: sample.pressure_pa as f32,
            valve_command: sample.valve_command as f32,
            load_torque_nm: sample.load_torque_nm as f32,
            ground_speed_mps: sample.ground_speed_mps as f32,
            flags: self.base_flags(sample.counting_active),
            ..DriveSample::default()
        };
        self.send_drive(msg)
    }

    fn record(&mut self, r: Result<(), BusError>) {
        if let Err(e) = r {
            self.send_errors += 1;
            self.first_error.get_or_insert(e);
        }
    }

    /// Ends the run: sends the END_OF_RUN marker on the drive and then the fill stream, notifies, waits (at
    /// most [`SinkOptions::finish_timeout`], not at all without subscribers) until a subscriber acknowledges
    /// the marker with [`event_id::END_ACK`], and drops the ports. Messages already in a subscriber's buffer
    /// stay receivable after the drop.
    pub fn finish(mut self) -> Result<FinishReport, BusError> {
        // Counted before the marker goes out: a monitor may take it, acknowledge and leave at once.
        let subscribers = self.fill_subscribers();
        let end = flags::END_OF_RUN | self.base_flags(false);
        let sim = self.last_sim_ns;
        self.send_drive(DriveSample { sim_time_ns: sim, flags: end, ..DriveSample::default() })?;
        let marker = FillEvent {
            sim_time_ns: sim,
            bar_index: NO_BAR,
            bar_pass: self.bars,
            box_remaining: self.last_box_remaining,
            flags: end,
            ..FillEvent::default()
        };
        self.send_fill(marker)?;
        let start = Instant::now();
        let mut acknowledged = false;
        while subscribers > 0 && !acknowledged {
            let left = self.options.finish_timeout.saturating_sub(start.elapsed());
            if left.is_zero() {
                break;
            }
            self.fill_listener.timed_wait(|a| acknowledged |= a.id == event_id::END_ACK, left).map_err(|e| {
                BusError::Transfer {
                    service: service_name(&self.instance, Stream::Fill),
                    action: "wait",
                    detail: detail(e),
                }
            })?;
        }
        Ok(FinishReport {
            run_id: self.run_id,
            fill_messages: self.fill_seq,
            drive_messages: self.drive_seq,
            bars: self.bars,
            subscribers,
            acknowledged,
            waited: start.elapsed(),
            send_errors: self.send_errors,
        })
    }
}

impl TwinSink for BusSink {
    fn fill(&mut self, event: &counter::FillEvent, counting_active: bool) {
        let r = self.publish_fill(event, counting_active);
        self.record(r);
    }

    fn drive(&mut self, sample: &cosim::DriveSample) {
        let r = self.publish_drive(sample);
        self.record(r);
    }
}
