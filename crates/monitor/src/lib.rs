//! The canetwin monitor (`spec/bus.md`): follows a twin's fill and drive streams on the bus, applies the alarm
//! rules of `canetwin_control::alarm`, prints alarms and summaries (JSON lines with `json`), publishes every
//! alarm on `canetwin/<instance>/alarm`, and watches for a silent (`stale`) or dead (`twin_lost`) twin.
//!
//! # How it waits
//!
//! One thread blocks in an iceoryx2 `WaitSet` on the fill stream's listener: the twin notifies it after every
//! fill event, so a bar is judged microseconds after it is sent. The drive stream has no event; the wait also
//! ends at the next of: the drain interval (default 50 ms, for the drive samples), the `stale` deadline
//! (default 0.5 s after the last message of a run), the next periodic summary. After every wake-up both
//! subscribers are drained completely (notifications coalesce) and the messages of both streams are processed
//! in the twin's send order (`mono_send_ns`). There is no busy polling.
//!
//! SIGINT and SIGTERM end the wait (iceoryx2's signal handling, with [`MonitorOptions::handle_signals`]): the
//! monitor prints the current run's summary and drops its ports and node, leaving nothing behind.
//!
//! # Runs
//!
//! Runs are told apart by `run_id`. A message of a new run ends the current one (summary) and starts
//! afresh, so a restarted twin is followed without restarting the monitor. `gap` is a jump in `seq` within a
//! run. While `stale` is raised the monitor looks (once per deadline) for the twin's node among dead nodes
//! and cleans it up; a dead twin gives `twin_lost` and ends the run. iceoryx2's notifier-dead event (someone
//! else cleaned the twin up) does the same.
//!
//! # Latency
//!
//! `latency_us` is CLOCK_MONOTONIC at detection minus the twin's `mono_send_ns` (the same clock in both
//! processes). The summary's percentiles are over every bar of the run sent after the monitor started (bars
//! delivered from the publisher's history are older than the monitor and would only measure its start-up).

mod engine;
mod record;

pub use record::{AlarmRecord, Summary, SummaryCause};

use anyhow::{Context, anyhow};
use canetwin_bus::iceoryx2::node::NodeView;
use canetwin_bus::iceoryx2::prelude::*;
use canetwin_bus::iceoryx2::waitset::WaitSetRunResult;
use canetwin_bus::service::{
    self, create_listener, create_node, create_notifier, create_publisher, create_subscriber, event_id,
    monitor_node_name, open_event, open_pubsub, twin_node_name,
};
use canetwin_bus::{Alarm, BusError, DriveSample, FillEvent, NO_BAR, Stream, mono_now_ns};
use canetwin_control::alarm::AlarmConfig;
use engine::{Emit, Engine, Msg};
use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Settings of [`run`].
#[derive(Clone, Debug)]
pub struct MonitorOptions {
    /// The bus instance (default `default`).
    pub instance: String,
    /// One JSON object per line (the keys of `spec/bus.md`); else text for a person.
    pub json: bool,
    /// The alarm rules' parameters (window N, thresholds, k, bar spacing, ...; default the spec's).
    pub alarm: AlarmConfig,
    /// `stale`: no message for this long before END_OF_RUN, on the monotonic clock (default 0.5 s).
    pub stale_after: Duration,
    /// Write the current run's summary this often (default never).
    pub summary_every: Option<Duration>,
    /// Longest wait between drains, for the drive stream, which has no event (default 50 ms).
    pub drain_interval: Duration,
    /// Chain speed per wheel rpm until the fill events teach the monitor better (m/s per rpm; default
    /// 11 teeth × 0.0508 m / 60 s = 0.00931, the twin's default sprocket): gives `no_fill` its chain speed.
    pub chain_mps_per_rpm: f64,
    /// Return after this many runs ended with END_OF_RUN (default: run until a signal or `stop`).
    pub max_runs: Option<u64>,
    /// Return when this becomes true (checked after every wake-up, so within `drain_interval`).
    pub stop: Option<Arc<AtomicBool>>,
    /// Let iceoryx2 catch SIGINT/SIGTERM (default true). Turn it off when the caller handles signals itself
    /// and sets `stop`.
    pub handle_signals: bool,
    /// Publish alarms on `canetwin/<instance>/alarm` (default true; one monitor per instance can).
    pub publish_alarms: bool,
}

impl Default for MonitorOptions {
    fn default() -> Self {
        Self {
            instance: canetwin_bus::DEFAULT_INSTANCE.to_owned(),
            json: false,
            alarm: AlarmConfig::default(),
            stale_after: Duration::from_millis(500),
            summary_every: None,
            drain_interval: Duration::from_millis(50),
            chain_mps_per_rpm: 11.0 * 0.0508 / 60.0,
            max_runs: None,
            stop: None,
            handle_signals: true,
            publish_alarms: true,
        }
    }
}

/// Why [`run`] returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExitReason {
    /// SIGINT or SIGTERM.
    Signal,
    /// [`MonitorOptions::stop`] was set.
    Stopped,
    /// [`MonitorOptions::max_runs`] runs ended.
    MaxRuns,
}

/// What [`run`] saw.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// Every summary written, in order (end of run, twin lost, replaced, exit; periodic ones are only printed).
    pub summaries: Vec<Summary>,
    /// Alarms reported.
    pub alarms: u64,
    /// Why it returned.
    pub exit: ExitReason,
}

/// Runs the monitor until a signal, [`MonitorOptions::stop`] or [`MonitorOptions::max_runs`]; alarm and summary
/// lines go to `out`, notes to stderr.
pub fn run(opts: &MonitorOptions, out: &mut dyn Write) -> anyhow::Result<Report> {
    let inst = opts.instance.as_str();
    service::check_instance(inst)?;
    let mut engine = Engine::new(opts.clone(), mono_now_ns)?;
    let node = create_node(&monitor_node_name(inst), opts.handle_signals)?;
    let fill_service = open_pubsub::<FillEvent>(&node, inst)?;
    let drive_service = open_pubsub::<DriveSample>(&node, inst)?;
    let fill_event = open_event(&node, inst, Stream::Fill)?;
    let fill_sub = create_subscriber(&fill_service, inst)?;
    let drive_sub = create_subscriber(&drive_service, inst)?;
    let listener = create_listener(&fill_event, inst, Stream::Fill)?;
    let ack = create_notifier(&fill_event, inst, Stream::Fill)?;
    let alarm_out = if opts.publish_alarms {
        let alarm_service = open_pubsub::<Alarm>(&node, inst)?;
        let publisher = create_publisher(&alarm_service, inst).map_err(|e| match e {
            BusError::PublisherTaken { service } => {
                anyhow!("{service} already has a publisher: another monitor runs on instance {inst:?}")
            }
            e => e.into(),
        })?;
        let alarm_event = open_event(&node, inst, Stream::Alarm)?;
        let notifier = create_notifier(&alarm_event, inst, Stream::Alarm)?;
        Some((publisher, notifier, alarm_service, alarm_event))
    } else {
        None
    };

    let mode =
        if opts.handle_signals { SignalHandlingMode::HandleTerminationRequests } else { SignalHandlingMode::Disabled };
    let waitset =
        WaitSetBuilder::new().signal_handling_mode(mode).create::<ipc::Service>().map_err(|e| anyhow!("{e:?}"))?;
    let _guard = waitset.attach_notification(&listener).map_err(|e| anyhow!("waitset: {e:?}"))?;
    eprintln!("monitor: following {}", canetwin_bus::service_name(inst, Stream::Fill));

    let mut emits: Vec<Emit> = Vec::new();
    let mut batch: Vec<Msg> = Vec::new();
    let mut report = Report { summaries: Vec::new(), alarms: 0, exit: ExitReason::Stopped };
    let mut next_summary = opts.summary_every.map(|every| mono_now_ns() + every.as_nanos() as u64);
    let twin_name = twin_node_name(inst);

    let mut flush = |emits: &mut Vec<Emit>, report: &mut Report| -> anyhow::Result<()> {
        for e in emits.drain(..) {
            match e {
                Emit::Alarm(a) => {
                    if let Some((publisher, notifier, _, _)) = &alarm_out {
                        let msg = Alarm {
                            seq: a.seq,
                            run_id: a.run_id,
                            sim_time_ns: a.sim_time_ns,
                            mono_send_ns: mono_now_ns(),
                            mono_detect_ns: a.mono_detect_ns,
                            fill_seq: a.fill_seq.unwrap_or(0),
                            kind: a.alarm_kind.code(),
                            state: a.alarm_state.code(),
                            bar_index: a.bar_index.unwrap_or(NO_BAR),
                            value: a.value as f32,
                            flags: a.flags,
                            _pad: 0,
                        };
                        // Losing an alarm on the bus must not stop the monitor: say so and go on.
                        if let Err(e) = publisher.send_copy(msg) {
                            eprintln!("monitor: alarm {} not published: {e:?}", a.seq);
                        }
                        let _ = notifier.notify_with_custom_event_id(event_id::SAMPLE);
                    }
                    write_line(out, opts.json, &a)?;
                    report.alarms += 1;
                }
                Emit::Summary(s) => {
                    write_line(out, opts.json, &s)?;
                    // Periodic ones are only printed: a monitor that runs for days keeps a bounded report.
                    if s.cause != SummaryCause::Periodic {
                        report.summaries.push(s);
                    }
                }
                Emit::EndAck => {
                    if let Err(e) = ack.notify_with_custom_event_id(event_id::END_ACK) {
                        eprintln!("monitor: cannot acknowledge END_OF_RUN: {e:?}");
                    }
                }
                Emit::Log(m) => eprintln!("monitor: {m}"),
            }
        }
        Ok(())
    };

    loop {
        let now = mono_now_ns();
        let mut wake = now + opts.drain_interval.as_nanos() as u64;
        if let Some(d) = engine.next_deadline_ns() {
            wake = wake.min(d);
        }
        if let Some(s) = next_summary {
            wake = wake.min(s);
        }
        let timeout = Duration::from_nanos(wake.saturating_sub(now).max(100_000));
        let result = waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            .map_err(|e| anyhow!("waitset: {e:?}"))?;
        if matches!(result, WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) {
            report.exit = ExitReason::Signal;
            break;
        }
        let mut notifier_dead = false;
        listener
            .try_wait(|a| notifier_dead |= a.id == event_id::NOTIFIER_DEAD)
            .map_err(|e| anyhow!("fill listener: {e:?}"))?;
        // Someone cleaned up a dead notifier of the fill service (a restarted twin's node creation does): the
        // silent current run's twin died. Judged before the drain, so that a restarted twin's first messages
        // are not taken for the dead run's, and only for a run silent for a drain interval (a dead notifier of
        // another kind, e.g. a crashed monitor's, does not end a twin that is sending).
        if notifier_dead && engine.silent_for(opts.drain_interval) {
            engine.on_twin_dead(&mut emits);
            flush(&mut emits, &mut report)?;
        }

        // Drain both streams completely, drive first so that no drive sample is processed ahead of an earlier
        // fill event (the fills drained after it are as new or newer); process each batch in send order.
        loop {
            while let Some(s) = drive_sub.receive().map_err(|e| anyhow!("drive: {e:?}"))? {
                batch.push(Msg::Drive(*s));
            }
            while let Some(s) = fill_sub.receive().map_err(|e| anyhow!("fill: {e:?}"))? {
                batch.push(Msg::Fill(*s));
            }
            if batch.is_empty() {
                break;
            }
            batch.sort_by_key(Msg::mono_send_ns);
            for m in batch.drain(..) {
                match m {
                    Msg::Fill(f) => engine.on_fill(&f, &mut emits),
                    Msg::Drive(d) => engine.on_drive(&d, &mut emits),
                }
            }
            flush(&mut emits, &mut report)?;
        }

        engine.on_tick(&mut emits);
        if engine.wants_dead_check() && find_dead_twin(&node, &twin_name) {
            engine.on_twin_dead(&mut emits);
        }
        if let (Some(at), Some(every)) = (next_summary, opts.summary_every)
            && mono_now_ns() >= at
        {
            if let Some(s) = engine.summary(SummaryCause::Periodic) {
                emits.push(Emit::Summary(s));
            }
            next_summary = Some(mono_now_ns() + every.as_nanos() as u64);
        }
        flush(&mut emits, &mut report)?;

        if opts.max_runs.is_some_and(|n| engine.runs_ended() >= n) {
            report.exit = ExitReason::MaxRuns;
            break;
        }
        if opts.stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed)) {
            report.exit = ExitReason::Stopped;
            break;
        }
    }
    engine.finish(&mut emits);
    flush(&mut emits, &mut report)?;
    Ok(report)
}

/// Looks for the twin's node among the dead nodes; cleans it up if found (which also frees its publisher
/// slot for a restarted twin).
fn find_dead_twin(node: &Node<ipc::Service>, twin_name: &str) -> bool {
    let mut found = false;
    let listed = Node::<ipc::Service>::list(node.config(), |state| {
        if let NodeState::Dead(view) = state
            && view.details().as_ref().is_some_and(|d| d.name().as_str() == twin_name)
        {
            found = true;
            if let Err(e) = view.try_remove_stale_resources() {
                eprintln!("monitor: cannot clean up the dead twin's node: {e:?}");
            }
        }
        CallbackProgression::Continue
    });
    if let Err(e) = listed {
        eprintln!("monitor: cannot list nodes: {e:?}");
    }
    found
}

fn write_line<T: serde::Serialize + std::fmt::Display>(
    out: &mut dyn Write,
    json: bool,
    value: &T,
) -> anyhow::Result<()> {
    if json {
        serde_json::to_writer(&mut *out, value).context("writing a JSON line")?;
        out.write_all(b"\n")?;
    } else {
        writeln!(out, "{value}")?;
    }
    out.flush().context("flushing the output")?;
    Ok(())
}
