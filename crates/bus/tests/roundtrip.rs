//! The bus end to end in one process: every field of every payload round-trips through iceoryx2, the END_OF_RUN
//! handshake, safe overflow, one twin per instance, type checks between processes, and nothing left in
//! iceoryx2's folder after the ports are dropped. Each test uses its own instance (pid + counter), so parallel
//! tests never meet.

use canetwin_bus::iceoryx2::node::NodeView;
use canetwin_bus::iceoryx2::port::subscriber::Subscriber;
use canetwin_bus::iceoryx2::prelude::*;
use canetwin_bus::service::{
    self, PubSub, create_listener, create_node, create_notifier, create_publisher, create_subscriber, event_id,
    open_event, open_pubsub, twin_node_name,
};
use canetwin_bus::{
    ActuatorFrame, Alarm, BusError, BusSink, DriveSample, FillEvent, Message, NO_BAR, SensorFrame, SinkOptions, Stream,
    StreamPayload, flags,
};
use canetwin_meter::counter;
use canetwin_twin::cosim::{self, TwinSink};
use std::path::Path;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// The tests of this file run one at a time, so that `nothing_is_left_behind_after_drop` can compare the shared
/// folders before and after without other tests' files coming and going.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn instance() -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!("test-bus-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed))
}

fn drain<T: StreamPayload>(sub: &Subscriber<ipc::Service, T, ()>) -> Vec<T> {
    let mut out = Vec::new();
    while let Some(s) = sub.receive().expect("receive") {
        out.push(*s.payload());
    }
    out
}

fn bar(i: u64, count: u32) -> counter::FillEvent {
    counter::FillEvent {
        sequence: i,
        t_s: 1.25 + i as f64 * 0.2425,
        bar_index: (i % 23) as u32,
        count,
        chain_speed_mps: 0.8378 + i as f64 * 1e-3,
        box_remaining: 500u32.saturating_sub(i as u32),
    }
}

fn period(k: u64) -> cosim::DriveSample {
    cosim::DriveSample {
        t_s: k as f64 * 0.01,
        setpoint_rpm: 90.0,
        estimated_rpm: 89.5 + k as f64 * 0.01,
        true_rpm: 90.25,
        pressure_pa: if k == 2 { f64::NAN } else { 4.5e6 + k as f64 },
        valve_command: 0.45,
        load_torque_nm: 12.5,
        chain_speed_mps: 0.84,
        ground_speed_mps: 1.805,
        controller_flags: 4,
        counting_active: k != 1,
    }
}

#[test]
fn fill_and_drive_round_trip_every_field() {
    let _serial = serial();
    let inst = instance();
    let node = create_node("test-subscriber", true).unwrap();
    let fill_service = open_pubsub::<FillEvent>(&node, &inst).unwrap();
    let drive_service = open_pubsub::<DriveSample>(&node, &inst).unwrap();
    let fill_sub = create_subscriber(&fill_service, &inst).unwrap();
    let drive_sub = create_subscriber(&drive_service, &inst).unwrap();
    let listener = create_listener(&open_event(&node, &inst, Stream::Fill).unwrap(), &inst, Stream::Fill).unwrap();

    // The services carry the spec's type names and sizes (what a C or Python client is checked against).
    let details = fill_service.static_config().message_type_details();
    assert_eq!(details.payload.type_name().to_string(), "FillEvent");
    assert_eq!(details.payload.size(), 56);
    assert_eq!(drive_service.static_config().message_type_details().payload.type_name().to_string(), "DriveSample");
    assert!(fill_service.static_config().has_safe_overflow());
    assert_eq!(fill_service.static_config().subscriber_max_buffer_size(), 4096);
    assert_eq!(fill_service.static_config().history_size(), 64);

    let before = canetwin_bus::mono_now_ns();
    let mut sink = BusSink::open(&inst, SinkOptions { realtime: true, finish_timeout: Duration::ZERO }).unwrap();
    let run_id = sink.run_id();
    assert_ne!(run_id, 0);
    assert_eq!(sink.fill_subscribers(), 1);
    // The subscriber meets the new publisher (its data segment) while the publisher lives.
    assert!(drain(&fill_sub).is_empty() && drain(&drive_sub).is_empty());
    let bars: Vec<_> = (0..5).map(|i| bar(i, [1, 0, 2, 3, 1][i as usize])).collect();
    for (i, b) in bars.iter().enumerate() {
        sink.fill(b, i != 4);
    }
    for k in 0..3 {
        sink.drive(&period(k));
    }
    // Each fill woke the listener (notifications coalesce: at least one activation of SAMPLE).
    let mut woke = 0;
    listener.try_wait(|a| woke += u64::from(a.id == event_id::SAMPLE) * a.count).unwrap();
    assert!(woke >= 1);
    let report = sink.finish().unwrap();
    let after = canetwin_bus::mono_now_ns();
    assert_eq!((report.fill_messages, report.drive_messages, report.bars, report.send_errors), (6, 4, 5, 0));
    assert!(!report.acknowledged, "nobody acknowledges in this test");

    // Received after the publisher is gone: what was delivered stays receivable for a subscriber that had met
    // the publisher (above). One that had not (never received while the publisher lived) finds nothing, which
    // is why finish() waits for the monitor's acknowledgement.
    let fills = drain(&fill_sub);
    assert_eq!(fills.len(), 6);
    for (i, (f, b)) in fills.iter().zip(&bars).enumerate() {
        let want = FillEvent {
            seq: i as u64 + 1,
            run_id,
            sim_time_ns: (b.t_s * 1e9).round() as u64,
            mono_send_ns: f.mono_send_ns,
            bar_index: b.bar_index,
            bar_pass: i as u32 + 1,
            count: b.count,
            box_remaining: b.box_remaining,
            chain_speed_mps: b.chain_speed_mps as f32,
            flags: flags::REALTIME | if i != 4 { flags::COUNTING_ACTIVE } else { 0 },
        };
        assert_eq!(*f, want);
        assert!(f.mono_send_ns >= before && f.mono_send_ns <= after);
    }
    assert!(fills.windows(2).all(|w| w[0].mono_send_ns <= w[1].mono_send_ns));
    let end = fills[5];
    assert!(end.is_end_of_run() && !end.counting_active());
    assert_eq!((end.seq, end.bar_index, end.bar_pass, end.count, end.box_remaining), (6, NO_BAR, 5, 0, 496));
    assert_eq!(end.sim_time_ns, fills[4].sim_time_ns);

    let drives = drain(&drive_sub);
    assert_eq!(drives.len(), 4);
    for (k, d) in drives.iter().take(3).enumerate() {
        let s = period(k as u64);
        assert_eq!((d.seq, d.run_id, d.sim_time_ns), (k as u64 + 1, run_id, k as u64 * 10_000_000));
        assert_eq!(
            [d.setpoint_rpm, d.estimated_rpm, d.true_rpm, d.valve_command, d.load_torque_nm, d.ground_speed_mps],
            [s.setpoint_rpm, s.estimated_rpm, s.true_rpm, s.valve_command, s.load_torque_nm, s.ground_speed_mps]
                .map(|x| x as f32)
        );
        if k == 2 {
            assert!(d.pressure_pa.is_nan(), "NaN pressure (imposed chain) goes through as NaN");
        } else {
            assert_eq!(d.pressure_pa, s.pressure_pa as f32);
        }
        assert_eq!(d.flags, flags::REALTIME | if k != 1 { flags::COUNTING_ACTIVE } else { 0 });
    }
    assert!(drives[3].is_end_of_run());
    assert_eq!((drives[3].seq, drives[3].setpoint_rpm, drives[3].sim_time_ns), (4, 0.0, fills[4].sim_time_ns));
}

#[test]
fn alarm_sensor_and_actuator_payloads_round_trip() {
    let _serial = serial();
    fn round_trip<T: StreamPayload + PartialEq>(inst: &str, msgs: &[T]) {
        let node = create_node("test-generic", true).unwrap();
        let service: PubSub<T> = open_pubsub::<T>(&node, inst).unwrap();
        let sub = create_subscriber(&service, inst).unwrap();
        let publisher = create_publisher(&service, inst).unwrap();
        for m in msgs {
            publisher.send_copy(*m).unwrap();
        }
        assert_eq!(drain(&sub), msgs, "{:?}", T::STREAM);
    }
    let inst = instance();
    let alarm = Alarm {
        seq: 17,
        run_id: 88123,
        sim_time_ns: 12_340_000_000,
        mono_send_ns: 5,
        mono_detect_ns: 4,
        fill_seq: 512,
        kind: 1,
        state: 3,
        bar_index: 3,
        value: 0.25,
        flags: flags::COUNTING_ACTIVE,
        _pad: 0,
    };
    round_trip(&inst, &[alarm, Alarm { seq: 18, kind: 10, state: 3, bar_index: NO_BAR, ..alarm }]);
    let mut edge_ticks = [0u32; 16];
    for (i, t) in edge_ticks.iter_mut().enumerate() {
        *t = (u32::MAX - 2000).wrapping_add(i as u32 * 997);
    }
    let frame = SensorFrame {
        seq: 1,
        run_id: 9,
        sim_time_ns: 10_000_000,
        mono_send_ns: 11,
        period_ns: 10_000_000,
        timer_hz: 1_000_000,
        edge_count: 18,
        edge_ticks,
        pressure_pa: 4.2e6,
        ground_speed_mps: 1.8,
        setpoint_rpm: 90.0,
        flags: flags::REALTIME,
    };
    round_trip(&inst, &[frame]);
    let act = ActuatorFrame {
        seq: 1,
        run_id: 9,
        sim_time_ns: 10_000_000,
        mono_send_ns: 12,
        sensor_seq: 1,
        valve_command: 0.47,
        controller_flags: 5,
        flags: 0,
        _pad: 0,
    };
    round_trip(&inst, &[act, ActuatorFrame { seq: 2, sensor_seq: 2, valve_command: 0.0, ..act }]);
}

#[test]
fn finish_waits_for_the_subscribers_acknowledgement() {
    let _serial = serial();
    let inst = instance();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let inst2 = inst.clone();
    // A monitor-like subscriber on its own thread (and node): takes the END_OF_RUN marker and acknowledges it.
    let acker = std::thread::spawn(move || {
        let node = create_node("test-acker", false).unwrap();
        let fill = open_pubsub::<FillEvent>(&node, &inst2).unwrap();
        let sub = create_subscriber(&fill, &inst2).unwrap();
        let events = open_event(&node, &inst2, Stream::Fill).unwrap();
        let listener = create_listener(&events, &inst2, Stream::Fill).unwrap();
        let notifier = create_notifier(&events, &inst2, Stream::Fill).unwrap();
        ready_tx.send(()).unwrap();
        let mut got = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            listener.timed_wait(|_| (), Duration::from_millis(100)).unwrap();
            got.extend(drain(&sub));
            if got.last().is_some_and(|f: &FillEvent| f.is_end_of_run()) {
                std::thread::sleep(Duration::from_millis(50)); // the twin really waits
                notifier.notify_with_custom_event_id(event_id::END_ACK).unwrap();
                break;
            }
        }
        got.len()
    });
    ready_rx.recv().unwrap();
    let mut sink =
        BusSink::open(&inst, SinkOptions { finish_timeout: Duration::from_secs(5), ..Default::default() }).unwrap();
    for i in 0..100 {
        sink.fill(&bar(i, 1), true);
    }
    let report = sink.finish().unwrap();
    assert!(report.acknowledged, "{report:?}");
    assert!(report.waited >= Duration::from_millis(40) && report.waited < Duration::from_secs(5), "{report:?}");
    assert_eq!(acker.join().unwrap(), 101);

    // Without subscribers finish does not wait at all.
    let sink = BusSink::open(&inst, SinkOptions::default()).unwrap();
    let report = sink.finish().unwrap();
    assert_eq!(report.subscribers, 0);
    assert!(report.waited < Duration::from_millis(100), "{report:?}");
}

#[test]
fn overflow_drops_the_oldest_and_never_blocks_the_twin() {
    let _serial = serial();
    let inst = instance();
    let node = create_node("test-slow-subscriber", true).unwrap();
    let fill = open_pubsub::<FillEvent>(&node, &inst).unwrap();
    let sub = create_subscriber(&fill, &inst).unwrap();
    let mut sink = BusSink::open(&inst, SinkOptions { finish_timeout: Duration::ZERO, ..Default::default() }).unwrap();
    assert!(drain(&sub).is_empty(), "connects to the publisher");
    let start = Instant::now();
    for i in 0..10_000 {
        sink.fill(&bar(i, 1), true);
    }
    let elapsed = start.elapsed();
    assert_eq!(sink.send_errors(), 0, "{:?}", sink.first_error());
    sink.finish().unwrap();
    let got = drain(&sub);
    // The buffer keeps the newest 4096 (the END_OF_RUN marker is the last); the jump in seq shows the loss.
    assert_eq!(got.len(), 4096);
    assert_eq!(got.last().unwrap().seq, 10_001);
    assert_eq!(got[0].seq, 10_001 - 4095);
    assert!(got.windows(2).all(|w| w[1].seq == w[0].seq + 1));
    assert!(elapsed < Duration::from_secs(5), "10 000 sends took {elapsed:?}");
}

#[test]
fn one_twin_per_instance() {
    let _serial = serial();
    let inst = instance();
    let first = BusSink::open(&inst, SinkOptions::default()).unwrap();
    match BusSink::open(&inst, SinkOptions::default()) {
        Err(BusError::PublisherTaken { service }) => assert!(service.ends_with("/fill"), "{service}"),
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("a second twin opened the same instance"),
    }
    let r1 = first.run_id();
    first.finish().unwrap();
    // Once the first is gone a restarted twin opens the instance under a new run id.
    let second = BusSink::open(&inst, SinkOptions::default()).unwrap();
    assert_ne!(second.run_id(), r1);
    assert!(matches!(BusSink::open("bad/name", SinkOptions::default()), Err(BusError::Instance(_))));
}

/// The right type name but without the trailing `flags` (like a short ctypes struct): 52 bytes pad to 56.
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[type_name("FillEvent")]
#[repr(C)]
struct FillEventWithoutFlags {
    head: [u64; 4],
    bar_index: u32,
    bar_pass: u32,
    count: u32,
    box_remaining: u32,
    chain_speed_mps: f32,
}

/// The right type name, two fields short: 48 bytes.
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[type_name("FillEvent")]
#[repr(C)]
struct FillEventTwoShort {
    head: [u64; 4],
    bar_index: u32,
    bar_pass: u32,
    count: u32,
    box_remaining: u32,
}

/// The right layout under another name.
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[type_name("BarEvent")]
#[repr(C)]
struct Renamed {
    bytes: [u64; 7],
}

#[test]
fn iceoryx2_checks_type_name_and_size_only() {
    let _serial = serial();
    let inst = instance();
    let node = create_node("test-layout", true).unwrap();
    let _fill = open_pubsub::<FillEvent>(&node, &inst).unwrap();
    let name = ServiceName::new(&service::service_name(&inst, Stream::Fill)).unwrap();
    let err = node.service_builder(&name).publish_subscribe::<FillEventTwoShort>().open().unwrap_err();
    assert!(format!("{err:?}").contains("IncompatibleTypes"), "{err:?}");
    let err = node.service_builder(&name).publish_subscribe::<Renamed>().open().unwrap_err();
    assert!(format!("{err:?}").contains("IncompatibleTypes"), "{err:?}");
    // The pitfall of spec/bus.md: a struct short of its trailing u32 pads to the same size and is accepted, so a
    // client must compare its sizes and offsets with payload.rs's (the Python client's test does).
    assert_eq!(std::mem::size_of::<FillEventWithoutFlags>(), std::mem::size_of::<FillEvent>());
    assert!(node.service_builder(&name).publish_subscribe::<FillEventWithoutFlags>().open().is_ok());
}

fn files_under(dir: &Path, out: &mut Vec<String>) {
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let p = e.path();
            out.push(p.display().to_string());
            if p.is_dir() {
                files_under(&p, out);
            }
        }
    }
}

#[test]
fn nothing_is_left_behind_after_drop() {
    let _serial = serial();
    let inst = instance();
    // iceoryx2 keeps static configs under /tmp/iceoryx2 and shared memory (data segments, dynamic configs) in
    // /dev/shm; its one global management segment per domain and version stays by design.
    let snapshot = || {
        let mut files = Vec::new();
        files_under(Path::new("/tmp/iceoryx2"), &mut files);
        files_under(Path::new("/dev/shm"), &mut files);
        files.retain(|f| f.contains("iox2_") && !f.ends_with(".global_mgmt"));
        files.sort();
        files
    };
    let before = snapshot();
    let (hashes, node_ids) = {
        let node = create_node("test-cleanup", true).unwrap();
        let fill = open_pubsub::<FillEvent>(&node, &inst).unwrap();
        let drive = open_pubsub::<DriveSample>(&node, &inst).unwrap();
        let events = open_event(&node, &inst, Stream::Fill).unwrap();
        let _sub = create_subscriber(&fill, &inst).unwrap();
        let _listener = create_listener(&events, &inst, Stream::Fill).unwrap();
        let mut sink =
            BusSink::open(&inst, SinkOptions { finish_timeout: Duration::ZERO, ..Default::default() }).unwrap();
        sink.fill(&bar(0, 0), true);
        sink.drive(&period(0));
        let hashes: Vec<String> = [fill.service_hash(), drive.service_hash(), events.service_hash()]
            .iter()
            .map(|h| h.as_str().to_owned())
            .collect();
        let mut node_ids = vec![node.id().value()];
        Node::<ipc::Service>::list(node.config(), |state| {
            if let NodeState::Alive(view) = &state
                && view.details().as_ref().is_some_and(|d| d.name().as_str() == twin_node_name(&inst))
            {
                node_ids.push(view.id().value());
            }
            CallbackProgression::Continue
        })
        .unwrap();
        assert_eq!(node_ids.len(), 2, "the twin's node is listed under its name");
        let mut files = Vec::new();
        files_under(Path::new("/tmp/iceoryx2"), &mut files);
        assert!(files.iter().any(|f| f.contains(&hashes[0])), "the live service has files under /tmp/iceoryx2");
        assert!(snapshot().len() > before.len() + 5, "the live ports have shared memory");
        sink.finish().unwrap();
        (hashes, node_ids)
    };
    let config = Config::global_config();
    for stream in [Stream::Fill, Stream::Drive] {
        let name = ServiceName::new(&service::service_name(&inst, stream)).unwrap();
        let exists = ipc::Service::does_exist(&name, config, MessagingPattern::PublishSubscribe);
        assert!(!exists.unwrap(), "{stream:?} still exists");
    }
    let mut files = Vec::new();
    files_under(Path::new("/tmp/iceoryx2"), &mut files);
    for h in &hashes {
        let left: Vec<_> = files.iter().filter(|f| f.contains(h.as_str())).collect();
        assert!(left.is_empty(), "service files left: {left:?}");
    }
    for id in node_ids {
        let (dec, hex) = (id.to_string(), format!("{id:x}"));
        let left: Vec<_> = files.iter().filter(|f| f.contains(&dec) || f.contains(&hex)).collect();
        assert!(left.is_empty(), "node files left: {left:?}");
    }
    assert_eq!(snapshot(), before, "files left in /tmp/iceoryx2 or /dev/shm");
}
