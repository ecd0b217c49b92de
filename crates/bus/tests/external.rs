//! [`ExternalController`] in one process, with a controller on another thread and node (iceoryx2 ports are not
//! `Send`; each thread opens its own): answers are matched by `sensor_seq` and run id, older ones discarded,
//! the fields cross unchanged, END_OF_RUN ends the run; a missing answer gives the safe command, latches the
//! failure and is reported by `finish`; no controller fails `open` after its timeout. Each test uses its own
//! instance.

use canetwin_bus::external::{answer_frame, controller_node_name, to_control_frame};
use canetwin_bus::service::{
    create_listener, create_node, create_notifier, create_publisher, create_subscriber, event_id, open_event,
    open_pubsub,
};
use canetwin_bus::{ActuatorFrame, ExternalController, ExternalError, Message, SensorFrame, Stream, flags};
use canetwin_control::{self as control, Controller};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

fn instance() -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!("test-ext-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed))
}

/// A controller thread: answers frames `1..=answer_up_to` with valve = pressure / 1e7 and flags 8, each after
/// a stale answer (the previous `sensor_seq`) and another run's; then stays connected, silent, until the
/// END_OF_RUN frame. Returns every frame it received.
fn serve(instance: String, answer_up_to: u64, ready: mpsc::Sender<()>) -> Vec<SensorFrame> {
    let inst = instance.as_str();
    let node = create_node(&controller_node_name(inst), false).unwrap();
    let sensor = open_pubsub::<SensorFrame>(&node, inst).unwrap();
    let actuator = open_pubsub::<ActuatorFrame>(&node, inst).unwrap();
    let sensor_event = open_event(&node, inst, Stream::Sensor).unwrap();
    let actuator_event = open_event(&node, inst, Stream::Actuator).unwrap();
    let listener = create_listener(&sensor_event, inst, Stream::Sensor).unwrap();
    let publisher = create_publisher(&actuator, inst).unwrap();
    let notifier = create_notifier(&actuator_event, inst, Stream::Actuator).unwrap();
    let subscriber = create_subscriber(&sensor, inst).unwrap();
    ready.send(()).unwrap();
    let mut got = Vec::new();
    let mut n = 0;
    loop {
        while let Some(s) = subscriber.receive().unwrap() {
            let f = *s.payload();
            got.push(f);
            if f.is_end_of_run() {
                return got;
            }
            if f.seq > answer_up_to {
                continue;
            }
            let c = to_control_frame(&f);
            let act = control::ActuatorFrame {
                sensor_seq: c.seq,
                valve_command: c.pressure_pa / 1e7,
                controller_flags: control::flags::EDGE_REJECTED,
            };
            for (seq, run_id) in [(f.seq - 1, f.run_id), (f.seq, f.run_id ^ 1), (f.seq, f.run_id)] {
                n += 1;
                let to = SensorFrame { seq, run_id, ..f };
                publisher.send_copy(answer_frame(n, &to, &act)).unwrap();
                notifier.notify_with_custom_event_id(event_id::SAMPLE).unwrap();
            }
        }
        listener.timed_wait(|_| {}, Duration::from_millis(50)).unwrap();
    }
}

fn frame(k: u64) -> control::SensorFrame {
    let sim_time_ns = (k + 1) * 10_000_000;
    let mut edge_ticks = [0u32; 16];
    edge_ticks[0] = 1234 + k as u32;
    edge_ticks[1] = 5678 + k as u32;
    control::SensorFrame {
        seq: k,
        sim_time_ns,
        period_ns: 10_000_000,
        timer_hz: 1_000_000,
        timer_now: control::SensorFrame::timer_now_from_sim_time(sim_time_ns, 1_000_000),
        edge_count: 2,
        edge_ticks,
        pressure_pa: 4.0e6 + k as f32 * 1000.0,
        ground_speed_mps: 1.5,
        setpoint_rpm: 90.0,
    }
}

fn start(answer_up_to: u64) -> (String, std::thread::JoinHandle<Vec<SensorFrame>>) {
    let inst = instance();
    let (tx, rx) = mpsc::channel();
    let t = std::thread::spawn({
        let inst = inst.clone();
        move || serve(inst, answer_up_to, tx)
    });
    rx.recv_timeout(Duration::from_secs(10)).expect("the controller thread is ready");
    (inst, t)
}

#[test]
fn answers_are_matched_and_the_fields_cross_unchanged() {
    let (inst, t) = start(u64::MAX);
    let mut ext = ExternalController::open(&inst, 10_000_000, Duration::from_secs(5)).unwrap();
    ext.set_run_id(0x5eed);
    assert_eq!(ext.period_ns(), 10_000_000);
    let sent: Vec<control::SensorFrame> = (0..5).map(frame).collect();
    for f in &sent {
        let a = ext.step(f);
        assert_eq!(
            a,
            control::ActuatorFrame { sensor_seq: f.seq, valve_command: f.pressure_pa / 1e7, controller_flags: 8 }
        );
        let tel = ext.telemetry();
        assert_eq!((tel.valve_command, tel.flags, tel.setpoint_rpm), (a.valve_command, 8, 90.0));
        assert!(tel.estimated_rpm.is_nan(), "the actuator frame carries no estimate");
    }
    assert!(!ext.failed() && ext.error().is_none());
    let r = ext.finish().unwrap();
    assert_eq!((r.run_id, r.frames, r.discarded), (0x5eed, 5, 10));
    assert!(r.round_trip_max >= r.round_trip_mean() && r.round_trip_mean() > Duration::ZERO);
    let got = t.join().unwrap();
    assert_eq!(got.len(), 6);
    for (k, (g, f)) in got.iter().zip(&sent).enumerate() {
        assert_eq!((g.seq, g.run_id, g.flags), (k as u64 + 1, 0x5eed, 0), "bus seq from 1");
        assert!(g.mono_send_ns > 0);
        assert_eq!(control::SensorFrame { seq: f.seq, ..to_control_frame(g) }, *f, "frame {k}");
    }
    let end = got[5];
    assert!(end.is_end_of_run());
    assert_eq!((end.seq, end.sim_time_ns, end.edge_count), (6, sent[4].sim_time_ns, 0));
}

#[test]
fn a_missing_answer_gives_the_safe_command_and_fails_the_run() {
    let (inst, t) = start(2);
    let timeout = Duration::from_millis(300);
    let mut ext = ExternalController::open(&inst, 10_000_000, timeout).unwrap();
    let flag = ext.failure_flag();
    for k in 0..2 {
        assert_eq!(ext.step(&frame(k)).controller_flags, 8);
    }
    let t0 = Instant::now();
    let a = ext.step(&frame(2));
    let waited = t0.elapsed();
    assert!(waited >= timeout && waited < timeout + Duration::from_secs(2), "{waited:?}");
    assert_eq!((a.valve_command, a.controller_flags), (0.0, flags_safe()));
    assert_eq!((ext.telemetry().valve_command, ext.telemetry().flags), (0.0, flags_safe()));
    assert!(ext.failed() && flag.load(Ordering::SeqCst));
    // Latched: no more waiting, no more frames.
    let t0 = Instant::now();
    assert_eq!(ext.step(&frame(3)).controller_flags, flags_safe());
    assert!(t0.elapsed() < Duration::from_millis(50));
    let e = ext.finish().unwrap_err();
    assert!(matches!(e, ExternalError::Timeout { seq: 3, .. }), "{e:?}");
    let msg = e.to_string();
    assert!(msg.contains("did not answer sensor frame 3") && msg.contains("within 0.3 s"), "{msg}");
    let got = t.join().unwrap();
    assert_eq!(got.iter().map(|f| f.seq).collect::<Vec<_>>(), [1, 2, 3, 4], "frame 4 is the END_OF_RUN marker");
    assert!(got[3].flags & flags::END_OF_RUN != 0);
}

fn flags_safe() -> u32 {
    control::flags::SAFE_STATE
}

#[test]
fn no_controller_fails_open_after_the_timeout() {
    let t0 = Instant::now();
    let e = ExternalController::open(&instance(), 10_000_000, Duration::from_millis(200)).err().expect("no controller");
    assert!(t0.elapsed() >= Duration::from_millis(200));
    assert!(matches!(e, ExternalError::NotConnected { .. }), "{e:?}");
    assert!(e.to_string().contains("no external controller connected"), "{e}");
}
