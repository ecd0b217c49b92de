//! A lock-step external controller (`spec/bus.md`, services `sensor` and `actuator`; `spec/drive.md`,
//! "Controller side"): [`ExternalController`] is a `canetwin_control::Controller` whose logic runs in another
//! process.
//!
//! Each control period the twin publishes the period's [`SensorFrame`] on `canetwin/<instance>/sensor`,
//! notifies the sensor event, and blocks (on the actuator event's listener, never spinning) until the
//! [`ActuatorFrame`] whose `sensor_seq` is that frame's `seq` arrives on `canetwin/<instance>/actuator`. The
//! simulated clock does not move meanwhile, so a run with an external controller is as deterministic as one
//! with an in-process controller: the same frames in, the same commands out.
//!
//! If no answer comes within the timeout (or the controller leaves), the controller is *failed*: that step and
//! every later one return the safe command (valve 0, [`flags::SAFE_STATE`]) at once, the error is kept
//! ([`ExternalController::error`], [`ExternalController::finish`]), and [`ExternalController::failure_flag`]
//! is raised so that the twin's sink can stop the run. A failed run must be reported as failed, never
//! passed off as a result.
//!
//! The controller side: [`to_control_frame`] turns a received frame into the controller's
//! `canetwin_control::SensorFrame` (the timer reading at the end of the period is
//! `SensorFrame::timer_now_from_sim_time(sim_time_ns, timer_hz)`, as the twin computes it), and
//! [`answer_frame`] builds the reply; `tools/controller` (`canetwin-example-controller`) is a complete one.

use crate::clock::mono_now_ns;
use crate::error::{BusError, detail};
use crate::payload::{ActuatorFrame, SensorFrame, flags as bus_flags};
use crate::service::{
    EventService, PubSub, Stream, check_instance, create_listener, create_node, create_notifier, create_publisher,
    create_subscriber, event_id, open_event, open_pubsub, service_name,
};
use canetwin_control::{self as control, Controller, Telemetry, flags};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The longest single block while waiting: between slices the twin checks that the controller is still
/// subscribed, so that a controller that exits is noticed at once rather than after the whole timeout.
const WAIT_SLICE: Duration = Duration::from_millis(50);

/// Poll interval while waiting for a controller to connect (iceoryx2 has no event for a new port).
const CONNECT_POLL: Duration = Duration::from_millis(5);

/// The name of the twin's node for the lock-step link of an instance (beside the publishing node
/// `canetwin-twin/<instance>`).
pub fn link_node_name(instance: &str) -> String {
    format!("canetwin-twin/{instance}/controller-link")
}

/// The name of an external controller process's node for an instance.
pub fn controller_node_name(instance: &str) -> String {
    format!("canetwin-controller/{instance}")
}

/// Why the lock-step link failed.
#[derive(Debug, thiserror::Error)]
pub enum ExternalError {
    /// A bus operation failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// No controller process subscribed to the sensor stream (and published on the actuator stream) in time.
    #[error(
        "no external controller connected to canetwin/{instance}/sensor within {:.1} s (start one first, e.g. \
         `canetwin-example-controller --instance {instance}`)",
        timeout.as_secs_f64()
    )]
    NotConnected {
        /// The instance.
        instance: String,
        /// How long the twin waited.
        timeout: Duration,
    },
    /// The controller did not answer a sensor frame in time.
    #[error(
        "the external controller did not answer sensor frame {seq} (t = {:.3} s simulated) on \
         canetwin/{instance}/actuator within {:.1} s",
        *sim_time_ns as f64 * 1e-9,
        timeout.as_secs_f64()
    )]
    Timeout {
        /// The instance.
        instance: String,
        /// `seq` of the unanswered frame.
        seq: u64,
        /// Its simulated time (ns).
        sim_time_ns: u64,
        /// The timeout.
        timeout: Duration,
    },
    /// The controller's subscriber left the sensor stream (the process ended) before answering.
    #[error(
        "the external controller left canetwin/{instance}/sensor before answering sensor frame {seq} (t = {:.3} s \
         simulated)",
        *sim_time_ns as f64 * 1e-9
    )]
    Disconnected {
        /// The instance.
        instance: String,
        /// `seq` of the unanswered frame.
        seq: u64,
        /// Its simulated time (ns).
        sim_time_ns: u64,
    },
}

/// What [`ExternalController::finish`] reports about a lock-step run that succeeded.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkReport {
    /// The run id on the sensor frames.
    pub run_id: u64,
    /// Sensor frames answered (the END_OF_RUN marker not counted).
    pub frames: u64,
    /// Answers discarded as stale (an older `sensor_seq` or another run's).
    pub discarded: u64,
    /// Wall time from publishing a frame to taking its answer, summed over the frames.
    pub round_trip_total: Duration,
    /// The longest such round trip.
    pub round_trip_max: Duration,
}

impl LinkReport {
    /// The mean round trip (zero without frames).
    pub fn round_trip_mean(&self) -> Duration {
        if self.frames == 0 { Duration::ZERO } else { self.round_trip_total / self.frames as u32 }
    }
}

/// The control-crate frame of a received bus frame: the fields copied, `timer_now` computed from the
/// simulated time the way the twin does (`SensorFrame::timer_now_from_sim_time`).
pub fn to_control_frame(f: &SensorFrame) -> control::SensorFrame {
    control::SensorFrame {
        seq: f.seq,
        sim_time_ns: f.sim_time_ns,
        period_ns: f.period_ns,
        timer_hz: f.timer_hz,
        timer_now: control::SensorFrame::timer_now_from_sim_time(f.sim_time_ns, f.timer_hz),
        edge_count: f.edge_count,
        edge_ticks: f.edge_ticks,
        pressure_pa: f.pressure_pa,
        ground_speed_mps: f.ground_speed_mps,
        setpoint_rpm: f.setpoint_rpm,
    }
}

/// The bus answer to sensor frame `to`: `seq` is the answer's own (+1 per answer, from 1), `run_id` and
/// `sim_time_ns` are the frame's, `sensor_seq` its `seq`, `mono_send_ns` now.
pub fn answer_frame(seq: u64, to: &SensorFrame, act: &control::ActuatorFrame) -> ActuatorFrame {
    ActuatorFrame {
        seq,
        run_id: to.run_id,
        sim_time_ns: to.sim_time_ns,
        mono_send_ns: mono_now_ns(),
        sensor_seq: to.seq,
        valve_command: act.valve_command,
        controller_flags: act.controller_flags,
        flags: 0,
        _pad: 0,
    }
}

/// A `Controller` in another process, in lock-step over the bus (see the module documentation).
///
/// Telemetry: the actuator frame carries the valve command and the controller's flags only (the payload is
/// fixed by `spec/bus.md`), so [`Controller::telemetry`] reports those, the frame's `setpoint_rpm` as the
/// setpoint (the demand before any ramp; 0 when the controller computes it from ground speed), and NaN as the
/// estimated speed: unknown, like the pressure with the chain imposed. drive.csv then has no `estimated_rpm`
/// column (the trial writer leaves out a column that is empty throughout), the twin's tracking statistics
/// compare the true speed with the demand, and the monitor does not judge `speed_deviation` (it skips a
/// non-finite estimate).
///
/// iceoryx2 ports are not `Send`: create it on the thread that runs the twin.
pub struct ExternalController {
    instance: String,
    run_id: u64,
    period_ns: u64,
    timeout: Duration,
    /// `seq` of the last frame published.
    seq: u64,
    last_sim_ns: u64,
    telemetry: Telemetry,
    error: Option<ExternalError>,
    failed: Arc<AtomicBool>,
    report: LinkReport,
    // Ports first, then services, the node last (fields drop in order).
    sensor_publisher: Publisher<ipc::Service, SensorFrame, ()>,
    sensor_notifier: Notifier<ipc::Service>,
    actuator_subscriber: Subscriber<ipc::Service, ActuatorFrame, ()>,
    actuator_listener: Listener<ipc::Service>,
    sensor_service: PubSub<SensorFrame>,
    sensor_event: EventService,
    actuator_service: PubSub<ActuatorFrame>,
    actuator_event: EventService,
    _node: Node<ipc::Service>,
}

impl ExternalController {
    /// Opens the lock-step link of `instance` for a control period of `period_ns` under a new random run id,
    /// and waits up to `timeout` for a controller process to connect (a subscriber on the sensor stream and a
    /// listener on its event, a publisher on the actuator stream and a notifier on its event). `timeout` is
    /// also the longest wait for each answer.
    pub fn open(instance: &str, period_ns: u64, timeout: Duration) -> Result<Self, ExternalError> {
        check_instance(instance)?;
        let node = create_node(&link_node_name(instance), false)?;
        let sensor_service = open_pubsub::<SensorFrame>(&node, instance)?;
        let actuator_service = open_pubsub::<ActuatorFrame>(&node, instance)?;
        let sensor_event = open_event(&node, instance, Stream::Sensor)?;
        let actuator_event = open_event(&node, instance, Stream::Actuator)?;
        let sensor_publisher = match create_publisher(&sensor_service, instance) {
            // A crashed twin's port may still hold the slot: clean dead nodes up once and retry.
            Err(BusError::PublisherTaken { .. }) if node.try_cleanup_dead_nodes().cleanups > 0 => {
                create_publisher(&sensor_service, instance)?
            }
            r => r?,
        };
        let sensor_notifier = create_notifier(&sensor_event, instance, Stream::Sensor)?;
        let actuator_subscriber = create_subscriber(&actuator_service, instance)?;
        let actuator_listener = create_listener(&actuator_event, instance, Stream::Actuator)?;
        let link = Self {
            instance: instance.to_owned(),
            run_id: crate::clock::new_run_id(),
            period_ns,
            timeout,
            seq: 0,
            last_sim_ns: 0,
            telemetry: Telemetry::default(),
            error: None,
            failed: Arc::new(AtomicBool::new(false)),
            report: LinkReport::default(),
            sensor_publisher,
            sensor_notifier,
            actuator_subscriber,
            actuator_listener,
            sensor_service,
            sensor_event,
            actuator_service,
            actuator_event,
            _node: node,
        };
        link.wait_connected()?;
        Ok(link)
    }

    fn controller_connected(&self) -> bool {
        self.sensor_service.dynamic_config().number_of_subscribers() > 0
            && self.sensor_event.dynamic_config().number_of_listeners() > 0
            && self.actuator_service.dynamic_config().number_of_publishers() > 0
            && self.actuator_event.dynamic_config().number_of_notifiers() > 0
    }

    fn wait_connected(&self) -> Result<(), ExternalError> {
        let start = Instant::now();
        while !self.controller_connected() {
            if start.elapsed() >= self.timeout {
                return Err(ExternalError::NotConnected { instance: self.instance.clone(), timeout: self.timeout });
            }
            std::thread::sleep(CONNECT_POLL);
        }
        Ok(())
    }

    /// The instance.
    pub fn instance(&self) -> &str {
        &self.instance
    }

    /// The run id on the sensor frames (random, non-zero).
    pub fn run_id(&self) -> u64 {
        self.run_id
    }

    /// Uses `run_id` on the sensor frames instead of the random one, e.g. the twin's `BusSink::run_id`, so that
    /// every stream of the twin run carries the same id. Only before the first step (later calls are ignored:
    /// a run keeps one id); 0 is ignored too.
    pub fn set_run_id(&mut self, run_id: u64) {
        if self.seq == 0 && run_id != 0 {
            self.run_id = run_id;
        }
    }

    /// The timeout for the connection and for each answer.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// Whether the link has failed (a timeout or a lost controller): every step since returned the safe command.
    pub fn failed(&self) -> bool {
        self.failed.load(Ordering::Relaxed)
    }

    /// The failure, if any.
    pub fn error(&self) -> Option<&ExternalError> {
        self.error.as_ref()
    }

    /// Takes the failure out (later calls return `None`; [`ExternalController::failed`] stays true).
    pub fn take_error(&mut self) -> Option<ExternalError> {
        self.error.take()
    }

    /// A flag that is raised when the link fails: a `TwinSink` can return `false` from `progress` on it to end
    /// the run early instead of simulating on with the valve closed.
    pub fn failure_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.failed)
    }

    /// What the link did so far.
    pub fn report(&self) -> LinkReport {
        LinkReport { run_id: self.run_id, ..self.report }
    }

    fn fail(&mut self, e: ExternalError) {
        self.error.get_or_insert(e);
        self.failed.store(true, Ordering::SeqCst);
    }

    fn transfer(&self, stream: Stream, action: &'static str, e: impl core::fmt::Debug) -> ExternalError {
        ExternalError::Bus(BusError::Transfer {
            service: service_name(&self.instance, stream),
            action,
            detail: detail(e),
        })
    }

    fn publish(&self, msg: SensorFrame) -> Result<usize, ExternalError> {
        let delivered = self.sensor_publisher.send_copy(msg).map_err(|e| self.transfer(Stream::Sensor, "send", e))?;
        self.sensor_notifier
            .notify_with_custom_event_id(event_id::SAMPLE)
            .map_err(|e| self.transfer(Stream::Sensor, "notify", e))?;
        Ok(delivered)
    }

    /// Publishes `frame` as sensor frame `seq` and waits for its answer.
    fn exchange(&mut self, frame: &control::SensorFrame) -> Result<ActuatorFrame, ExternalError> {
        debug_assert_eq!(
            frame.timer_now,
            control::SensorFrame::timer_now_from_sim_time(frame.sim_time_ns, frame.timer_hz),
            "the bus frame carries no timer reading: the controller side recomputes it from the simulated time"
        );
        self.seq += 1;
        let seq = self.seq;
        let sim_time_ns = frame.sim_time_ns;
        self.last_sim_ns = self.last_sim_ns.max(sim_time_ns);
        let sent = Instant::now();
        let msg = SensorFrame {
            seq,
            run_id: self.run_id,
            sim_time_ns,
            mono_send_ns: mono_now_ns(),
            period_ns: frame.period_ns,
            timer_hz: frame.timer_hz,
            edge_count: frame.edge_count,
            edge_ticks: frame.edge_ticks,
            pressure_pa: frame.pressure_pa,
            ground_speed_mps: frame.ground_speed_mps,
            setpoint_rpm: frame.setpoint_rpm,
            flags: 0,
        };
        let gone = |instance: &str| ExternalError::Disconnected { instance: instance.to_owned(), seq, sim_time_ns };
        if self.publish(msg)? == 0 {
            return Err(gone(&self.instance));
        }
        let deadline = sent + self.timeout;
        loop {
            // Drain completely (notifications coalesce); older answers and other runs' are discarded.
            while let Some(s) =
                self.actuator_subscriber.receive().map_err(|e| self.transfer(Stream::Actuator, "receive", e))?
            {
                let a = *s.payload();
                if a.run_id == self.run_id && a.sensor_seq == seq {
                    let rtt = sent.elapsed();
                    self.report.frames += 1;
                    self.report.round_trip_total += rtt;
                    self.report.round_trip_max = self.report.round_trip_max.max(rtt);
                    return Ok(a);
                }
                self.report.discarded += 1;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(ExternalError::Timeout {
                    instance: self.instance.clone(),
                    seq,
                    sim_time_ns,
                    timeout: self.timeout,
                });
            }
            if self.sensor_service.dynamic_config().number_of_subscribers() == 0 {
                return Err(gone(&self.instance));
            }
            self.actuator_listener
                .timed_wait(|_| {}, left.min(WAIT_SLICE))
                .map_err(|e| self.transfer(Stream::Actuator, "wait", e))?;
        }
    }

    /// Ends the run: publishes the END_OF_RUN sensor frame (next `seq`, the last frame's simulated time,
    /// [`bus_flags::END_OF_RUN`], all else 0; sent after a failure too, so that a controller still listening
    /// stops), then returns the recorded failure if the link failed, else what it did. The frame is in the
    /// controller's buffer when this returns; a controller process ends on it.
    pub fn finish(mut self) -> Result<LinkReport, ExternalError> {
        self.seq += 1;
        let marker = SensorFrame {
            seq: self.seq,
            run_id: self.run_id,
            sim_time_ns: self.last_sim_ns,
            mono_send_ns: mono_now_ns(),
            period_ns: self.period_ns,
            flags: bus_flags::END_OF_RUN,
            ..SensorFrame::default()
        };
        let sent = self.publish(marker);
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        sent?;
        Ok(self.report())
    }
}

impl Controller for ExternalController {
    fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// One lock-step exchange; after a failure (now or earlier) the safe command: valve 0 with
    /// [`flags::SAFE_STATE`].
    fn step(&mut self, frame: &control::SensorFrame) -> control::ActuatorFrame {
        let answer = if self.failed() {
            None
        } else {
            match self.exchange(frame) {
                Ok(a) => Some(a),
                Err(e) => {
                    self.fail(e);
                    None
                }
            }
        };
        let (valve_command, controller_flags) = match answer {
            Some(a) => (a.valve_command, a.controller_flags),
            None => (0.0, flags::SAFE_STATE),
        };
        self.telemetry = Telemetry {
            setpoint_rpm: frame.setpoint_rpm,
            estimated_rpm: f32::NAN,
            valve_command,
            flags: controller_flags,
        };
        control::ActuatorFrame { sensor_seq: frame.seq, valve_command, controller_flags }
    }

    fn telemetry(&self) -> Telemetry {
        self.telemetry
    }
}
