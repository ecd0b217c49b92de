//! `canetwin-example-controller`: an external controller process for `canetwin twin --controller external`
//! (`spec/bus.md`, services `sensor` and `actuator`; `spec/drive.md`, "Controller side").
//!
//! It runs the twin's own built-in controller (`canetwin_control::builtin::BuiltinController`), configured
//! from the same twin configuration the twin reads (`--config`, default the embedded `config/twin.toml`;
//! `--planting-rate` as on the twin), so that a run with it gives the same plant trajectory as
//! `--controller builtin`: a template and a reference for a controller of one's own.
//!
//! Each sensor frame on `canetwin/<instance>/sensor` is turned into the controller's frame (the timer reading
//! at the end of the period from the simulated time, as the twin computes it), stepped, and answered on
//! `canetwin/<instance>/actuator` with `sensor_seq` = the frame's `seq`, then the actuator event is notified.
//! The process blocks in an iceoryx2 `WaitSet` on the sensor event between frames, and ends cleanly on the
//! END_OF_RUN frame or on SIGINT/SIGTERM (exit 0 both; 1 on an error).
//!
//! Start it before the twin: `canetwin-example-controller --instance X &` then
//! `canetwin twin --controller external --instance X`.

use anyhow::{Context, Result, anyhow, bail};
use canetwin_bus::external::{answer_frame, controller_node_name, to_control_frame};
use canetwin_bus::iceoryx2::prelude::*;
use canetwin_bus::iceoryx2::waitset::WaitSetRunResult;
use canetwin_bus::service::{
    create_listener, create_node, create_notifier, create_publisher, create_subscriber, event_id, open_event,
    open_pubsub,
};
use canetwin_bus::{ActuatorFrame, BusError, Message, SensorFrame, Stream, service_name};
use canetwin_control::Controller;
use canetwin_control::builtin::BuiltinController;
use canetwin_meter::config::ScenarioConfig;
use canetwin_twin::config::TwinConfig;
use canetwin_twin::setup::Prepared;
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// An external controller for `canetwin twin --controller external`: the built-in controller in lock-step
/// over iceoryx2.
#[derive(Parser)]
#[command(name = "canetwin-example-controller", version, about, long_about = None)]
struct Args {
    /// The bus instance (the twin's `--instance`).
    #[arg(long, default_value = canetwin_bus::DEFAULT_INSTANCE)]
    instance: String,
    /// Twin configuration (TOML) whose `[controller]`, `[drive.hall]` and gearing configure the controller;
    /// default: the embedded config/twin.toml. Pass the twin's `--config`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Target billets per metre of row: the setpoint from ground speed (pass the twin's `--planting-rate`).
    #[arg(long = "planting-rate")]
    planting_rate: Option<f64>,
    /// No log lines on stderr.
    #[arg(long)]
    quiet: bool,
}

/// The twin's built-in controller, built exactly as `canetwin twin` builds it from the same configuration.
fn builtin_controller(a: &Args) -> Result<BuiltinController> {
    let mut l = match a.config.as_deref() {
        Some(p) => TwinConfig::load(p)?,
        None => TwinConfig::embedded(),
    };
    if let Some(r) = a.planting_rate {
        l.config.twin.planting_rate_per_m = r;
    }
    l.config.validate(&l.source).context("after the command-line overrides")?;
    let meter = l.config.meter(&l.source)?;
    Ok(Prepared::new(l, meter, None)?.builtin_controller())
}

/// Serves one run: until its END_OF_RUN frame, or SIGINT/SIGTERM.
fn run(a: &Args) -> Result<()> {
    let inst = a.instance.as_str();
    let mut controller = builtin_controller(a)?;
    let node = create_node(&controller_node_name(inst), true)?;
    let sensor_service = open_pubsub::<SensorFrame>(&node, inst)?;
    let actuator_service = open_pubsub::<ActuatorFrame>(&node, inst)?;
    let sensor_event = open_event(&node, inst, Stream::Sensor)?;
    let actuator_event = open_event(&node, inst, Stream::Actuator)?;
    // The sensor subscriber last: the twin starts once it sees it, and everything else exists by then.
    let listener = create_listener(&sensor_event, inst, Stream::Sensor)?;
    let publisher = match create_publisher(&actuator_service, inst) {
        // A crashed controller's port may still hold the slot: clean dead nodes up once and retry.
        Err(BusError::PublisherTaken { .. }) if node.try_cleanup_dead_nodes().cleanups > 0 => {
            create_publisher(&actuator_service, inst)?
        }
        Err(BusError::PublisherTaken { service }) => {
            bail!("{service} already has a publisher: another controller serves instance {inst:?}")
        }
        r => r?,
    };
    let notifier = create_notifier(&actuator_event, inst, Stream::Actuator)?;
    let subscriber = create_subscriber(&sensor_service, inst)?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("waitset: {e:?}"))?;
    let _guard = waitset.attach_notification(&listener).map_err(|e| anyhow!("waitset: {e:?}"))?;
    let log = |m: String| {
        if !a.quiet {
            eprintln!("controller: {m}");
        }
    };
    log(format!("serving {} (period {} ms)", service_name(inst, Stream::Sensor), controller.period_ns() as f64 * 1e-6));

    let mut run_id: Option<u64> = None;
    let (mut last_seq, mut answers) = (0u64, 0u64);
    loop {
        // Drain completely: notifications coalesce. In lock-step there is one frame at a time.
        while let Some(s) = subscriber.receive().map_err(|e| anyhow!("receive: {e:?}"))? {
            let f = *s.payload();
            drop(s);
            if run_id != Some(f.run_id) {
                if let Some(old) = run_id {
                    // A new twin run without the old one's END_OF_RUN (the twin died): start afresh.
                    log(format!("run {old:016x} ended without END_OF_RUN; new run {:016x}", f.run_id));
                    controller = builtin_controller(a)?;
                }
                run_id = Some(f.run_id);
                last_seq = f.seq.saturating_sub(1);
            }
            if f.seq != last_seq + 1 {
                log(format!("sensor frames {} to {} lost", last_seq + 1, f.seq.saturating_sub(1)));
            }
            last_seq = f.seq;
            if f.is_end_of_run() {
                log(format!("run {:016x} ended: {answers} frames answered", f.run_id));
                return Ok(());
            }
            if f.period_ns != controller.period_ns() {
                log(format!(
                    "warning: the twin's control period is {} ns, this controller's {} ns (another --config?)",
                    f.period_ns,
                    controller.period_ns()
                ));
            }
            let act = controller.step(&to_control_frame(&f));
            answers += 1;
            publisher.send_copy(answer_frame(answers, &f, &act)).map_err(|e| anyhow!("send: {e:?}"))?;
            notifier.notify_with_custom_event_id(event_id::SAMPLE).map_err(|e| anyhow!("notify: {e:?}"))?;
        }
        let r = waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, Duration::from_millis(200))
            .map_err(|e| anyhow!("waitset: {e:?}"))?;
        if matches!(r, WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) {
            log(format!("stopped by a signal after {answers} frames"));
            return Ok(());
        }
        // Take the notifications, so that the WaitSet blocks again until the next one.
        listener.try_wait(|_| {}).map_err(|e| anyhow!("listener: {e:?}"))?;
    }
}

fn main() -> ExitCode {
    let a = Args::parse();
    match run(&a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
