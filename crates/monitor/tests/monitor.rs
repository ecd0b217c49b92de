//! The monitor end to end against a publisher on the bus: in-process (the monitor on its own thread) and with
//! real processes for what needs one (a twin killed with SIGKILL, a monitor ended with SIGTERM). Every test has
//! its own instance (pid + counter). The helper "tests" `child_*` do nothing unless the parent test starts the
//! test binary again with their environment variable set.

use canetwin_bus::iceoryx2::node::NodeView;
use canetwin_bus::iceoryx2::prelude::*;
use canetwin_bus::service::{
    create_listener, create_node, create_notifier, create_publisher, create_subscriber, event_id, monitor_node_name,
    open_event, open_pubsub,
};
use canetwin_bus::{Alarm, BusSink, FillEvent, SinkOptions, Stream, flags};
use canetwin_meter::counter;
use canetwin_monitor::{ExitReason, MonitorOptions, Report, SummaryCause, run};
use canetwin_twin::cosim::{self, TwinSink};
use serde_json::Value;
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The tests of this file run one at a time: creating a node cleans up every dead node of the domain, so a
/// test that creates one would take the killed twin of another test away before its monitor finds it stale.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: Mutex<()> = Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn instance() -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!("test-mon-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed))
}

/// The monitor's output, readable while it runs.
#[derive(Clone, Default)]
struct SharedOut(Arc<Mutex<Vec<u8>>>);

impl Write for SharedOut {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl SharedOut {
    fn lines(&self) -> Vec<Value> {
        let text = String::from_utf8(self.0.lock().unwrap().clone()).unwrap();
        text.lines().map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON: {l:?}: {e}"))).collect()
    }
    fn wait_for(&self, what: &str, timeout: Duration, pred: impl Fn(&[Value]) -> bool) -> Vec<Value> {
        let start = Instant::now();
        loop {
            let lines = self.lines();
            if pred(&lines) {
                return lines;
            }
            assert!(start.elapsed() < timeout, "timed out waiting for {what}; output: {lines:#?}");
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

struct Monitor {
    handle: JoinHandle<Report>,
    out: SharedOut,
    stop: Arc<AtomicBool>,
}

fn start_monitor(inst: &str, max_runs: Option<u64>) -> Monitor {
    start_monitor_with(inst, max_runs, |_| ())
}

fn start_monitor_with(inst: &str, max_runs: Option<u64>, f: impl FnOnce(&mut MonitorOptions)) -> Monitor {
    let out = SharedOut::default();
    let stop = Arc::new(AtomicBool::new(false));
    let mut opts = MonitorOptions {
        instance: inst.to_owned(),
        json: true,
        max_runs,
        stop: Some(stop.clone()),
        handle_signals: false,
        ..MonitorOptions::default()
    };
    f(&mut opts);
    let mut w = out.clone();
    let handle = std::thread::spawn(move || run(&opts, &mut w).expect("monitor"));
    Monitor { handle, out, stop }
}

/// Waits until the monitor has subscribed to the fill and the drive stream.
fn wait_for_subscriber(sink: &BusSink) {
    let start = Instant::now();
    while !sink.subscribed() {
        assert!(start.elapsed() < Duration::from_secs(10), "the monitor never subscribed");
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn of_kind<'a>(lines: &'a [Value], kind: &str) -> Vec<&'a Value> {
    lines.iter().filter(|l| l["kind"] == kind).collect()
}

fn bar(i: u64, count: u32) -> counter::FillEvent {
    counter::FillEvent {
        sequence: i,
        t_s: 2.0 + i as f64 * 0.25,
        bar_index: (i % 23) as u32,
        count,
        chain_speed_mps: 0.8128,
        box_remaining: 1000,
    }
}

fn period(t_s: f64) -> cosim::DriveSample {
    let rpm = 0.8128 / (11.0 * 0.0508 / 60.0);
    cosim::DriveSample {
        t_s,
        setpoint_rpm: rpm,
        estimated_rpm: rpm,
        true_rpm: rpm,
        pressure_pa: 4.0e6,
        valve_command: 0.45,
        load_torque_nm: 10.0,
        chain_speed_mps: 0.8128,
        ground_speed_mps: 1.8,
        controller_flags: 0,
        counting_active: true,
    }
}

/// 10 % misses, 5 % multiples, scattered (a fixed pseudo-random pattern).
fn count_of(i: u64) -> u32 {
    match (i * 7919 + 13) % 100 {
        0..=9 => 0,
        10..=14 => 3,
        15..=54 => 1,
        _ => 2,
    }
}

#[test]
fn every_miss_is_flagged_once_and_nothing_is_lost() {
    let _serial = serial();
    const BARS: u64 = 5000;
    let inst = instance();
    // A client of the alarm stream, as an HMI would be.
    let node = create_node("test-hmi", false).unwrap();
    let alarm_service = open_pubsub::<Alarm>(&node, &inst).unwrap();
    let alarm_sub = create_subscriber(&alarm_service, &inst).unwrap();

    let mon = start_monitor(&inst, Some(1));
    let mut sink = BusSink::open(&inst, SinkOptions::default()).unwrap();
    wait_for_subscriber(&sink);
    let counts: Vec<u32> = (0..BARS).map(count_of).collect();
    let mut hmi_alarms = Vec::new();
    for (i, &c) in counts.iter().enumerate() {
        let t = 2.0 + i as f64 * 0.25;
        for j in (0..3).rev() {
            sink.drive(&period(t - j as f64 * 0.25 / 3.0));
        }
        sink.fill(&bar(i as u64, c), true);
        // About 10 000 bars per second: far faster than a real meter, slow enough for 2 cores.
        std::thread::sleep(Duration::from_micros(50));
        if i % 500 == 0 {
            while let Some(a) = alarm_sub.receive().unwrap() {
                hmi_alarms.push(*a.payload());
            }
        }
    }
    let finish = sink.finish().unwrap();
    assert!(finish.acknowledged, "the monitor acknowledges END_OF_RUN: {finish:?}");
    let report = mon.handle.join().unwrap();
    assert_eq!(report.exit, ExitReason::MaxRuns);
    while let Some(a) = alarm_sub.receive().unwrap() {
        hmi_alarms.push(*a.payload());
    }

    let lines = mon.out.lines();
    // (Value's map sorts its keys; the order on the line is checked in the unit tests of record.rs.)
    let mut alarm_keys =
        ["kind", "state", "seq", "run_id", "fill_seq", "bar_index", "sim_time_s", "value", "unit", "latency_us"];
    alarm_keys.sort();
    let mut summary_keys = [
        "kind",
        "run_id",
        "bars",
        "sq",
        "se",
        "sm",
        "misses",
        "lost",
        "latency_p50_us",
        "latency_p99_us",
        "latency_max_us",
    ];
    summary_keys.sort();
    for l in &lines {
        let keys: Vec<&str> = l.as_object().unwrap().keys().map(String::as_str).collect();
        if l["kind"] == "summary" {
            assert_eq!(keys, summary_keys);
        } else {
            assert_eq!(keys, alarm_keys, "{l}");
            assert_eq!(l["run_id"], finish.run_id);
        }
    }

    // Every empty bar flagged exactly once, by its fill event, and nothing else flagged a miss.
    let expected_misses: Vec<u64> = (0..BARS).filter(|&i| counts[i as usize] == 0).map(|i| i + 1).collect();
    let misses = of_kind(&lines, "miss");
    let miss_seqs: Vec<u64> = misses.iter().map(|l| l["fill_seq"].as_u64().unwrap()).collect();
    assert_eq!(miss_seqs, expected_misses);
    for l in &misses {
        let i = l["fill_seq"].as_u64().unwrap() - 1;
        assert_eq!(
            (l["state"].as_str(), l["value"].as_f64(), l["unit"].as_str()),
            (Some("event"), Some(0.0), Some("billets"))
        );
        assert_eq!(l["bar_index"], (i % 23) as u32);
        assert!((l["sim_time_s"].as_f64().unwrap() - (2.0 + i as f64 * 0.25)).abs() < 1e-9);
        assert!(l["latency_us"].as_f64().unwrap() > 0.0);
    }
    // Multiples likewise; consecutive misses raised once per run of two or more and cleared after it.
    let multiples: Vec<u64> = of_kind(&lines, "multiple").iter().map(|l| l["fill_seq"].as_u64().unwrap()).collect();
    assert_eq!(multiples, (0..BARS).filter(|&i| counts[i as usize] >= 3).map(|i| i + 1).collect::<Vec<_>>());
    let mut runs = 0;
    let mut len = 0;
    for &c in &counts {
        if c == 0 {
            len += 1;
            runs += usize::from(len == 2);
        } else {
            len = 0;
        }
    }
    let consecutive = of_kind(&lines, "consecutive_misses");
    assert_eq!(consecutive.len(), 2 * runs, "{consecutive:?}");
    assert!(consecutive.iter().enumerate().all(|(k, l)| l["state"] == if k % 2 == 0 { "raised" } else { "cleared" }));
    for quiet in ["gap", "stale", "twin_lost", "speed_deviation", "no_fill"] {
        assert!(of_kind(&lines, quiet).is_empty(), "{quiet}: {:?}", of_kind(&lines, quiet));
    }

    // The summary at END_OF_RUN.
    let summaries = of_kind(&lines, "summary");
    assert_eq!(summaries.len(), 1);
    let s = summaries[0];
    let n = |k: u32| counts.iter().filter(|&&c| c == k).count() as f64;
    let zeros = n(0);
    let multi = counts.iter().filter(|&&c| c >= 3).count() as f64;
    assert_eq!(
        (s["run_id"].as_u64(), s["bars"].as_u64(), s["lost"].as_u64()),
        (Some(finish.run_id), Some(BARS), Some(0))
    );
    assert_eq!(s["misses"].as_f64(), Some(zeros));
    let frac = |x: f64| (x / BARS as f64 * 1e6).round() / 1e6;
    assert_eq!(s["se"].as_f64(), Some(frac(zeros)));
    assert_eq!(s["sm"].as_f64(), Some(frac(multi)));
    assert_eq!(s["sq"].as_f64(), Some(frac(n(1) + n(2))));
    let (p50, p99, max) = (
        s["latency_p50_us"].as_f64().unwrap(),
        s["latency_p99_us"].as_f64().unwrap(),
        s["latency_max_us"].as_f64().unwrap(),
    );
    assert!(0.0 < p50 && p50 <= p99 && p99 <= max, "{s}");
    assert_eq!(report.summaries[0].cause, SummaryCause::EndOfRun);
    assert_eq!(report.summaries[0].latency_samples, BARS as usize);
    eprintln!("fill-to-detection latency over {BARS} bars: p50 {p50} µs, p99 {p99} µs, max {max} µs");

    // The same alarms on the bus, in order, with the payload's fields.
    assert_eq!(hmi_alarms.len() as u64, report.alarms);
    assert!(hmi_alarms.iter().enumerate().all(|(k, a)| a.seq == k as u64 + 1));
    let bus_misses: Vec<u64> = hmi_alarms.iter().filter(|a| a.kind == 1).map(|a| a.fill_seq).collect();
    assert_eq!(bus_misses, expected_misses);
    assert!(hmi_alarms.iter().filter(|a| a.kind == 1).all(|a| a.state == 3 && a.mono_detect_ns <= a.mono_send_ns));
}

#[test]
fn gaps_are_counted_and_a_new_run_is_not_a_gap() {
    let _serial = serial();
    let inst = instance();
    let mon = start_monitor(&inst, Some(1));
    // A hand-driven publisher, to lose messages on purpose.
    let node = create_node("test-raw-twin", false).unwrap();
    let fill = open_pubsub::<FillEvent>(&node, &inst).unwrap();
    let events = open_event(&node, &inst, Stream::Fill).unwrap();
    let publisher = create_publisher(&fill, &inst).unwrap();
    let notifier = create_notifier(&events, &inst, Stream::Fill).unwrap();
    let listener = create_listener(&events, &inst, Stream::Fill).unwrap();
    let start = Instant::now();
    while fill.dynamic_config().number_of_subscribers() == 0 {
        assert!(start.elapsed() < Duration::from_secs(10));
        std::thread::sleep(Duration::from_millis(2));
    }
    let send = |run_id: u64, seq: u64, flags_: u32| {
        let msg = FillEvent {
            seq,
            run_id,
            sim_time_ns: seq * 250_000_000,
            mono_send_ns: canetwin_bus::mono_now_ns(),
            bar_index: if flags_ & flags::END_OF_RUN != 0 { canetwin_bus::NO_BAR } else { (seq % 5) as u32 },
            bar_pass: seq as u32,
            count: 1,
            box_remaining: 10,
            chain_speed_mps: 0.8,
            flags: flags_,
        };
        publisher.send_copy(msg).unwrap();
        notifier.notify_with_custom_event_id(event_id::SAMPLE).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    };
    for seq in [1, 2, 3, 7, 8] {
        send(1111, seq, flags::COUNTING_ACTIVE);
    }
    // The twin restarts under a new run id and counts from 1 again.
    for seq in 1..=5 {
        send(2222, seq, flags::COUNTING_ACTIVE);
    }
    send(2222, 6, flags::END_OF_RUN);
    let report = mon.handle.join().unwrap();
    assert_eq!(report.exit, ExitReason::MaxRuns);
    let lines = mon.out.lines();
    let gaps = of_kind(&lines, "gap");
    assert_eq!(gaps.len(), 1, "{lines:#?}");
    assert_eq!(
        (gaps[0]["value"].as_f64(), gaps[0]["fill_seq"].as_u64(), gaps[0]["run_id"].as_u64()),
        (Some(3.0), Some(7), Some(1111))
    );
    assert_eq!(gaps[0]["unit"], "messages");
    let s = of_kind(&lines, "summary");
    assert_eq!(s.len(), 2);
    assert_eq!((s[0]["run_id"].as_u64(), s[0]["bars"].as_u64(), s[0]["lost"].as_u64()), (Some(1111), Some(5), Some(3)));
    assert_eq!((s[1]["run_id"].as_u64(), s[1]["bars"].as_u64(), s[1]["lost"].as_u64()), (Some(2222), Some(5), Some(0)));
    assert_eq!(
        report.summaries.iter().map(|s| s.cause).collect::<Vec<_>>(),
        [SummaryCause::Replaced, SummaryCause::EndOfRun]
    );
    // The monitor acknowledged the END_OF_RUN on the fill event service.
    let mut acked = false;
    listener.try_wait(|a| acked |= a.id == event_id::END_ACK).unwrap();
    assert!(acked);
}

#[test]
fn child_twin_process() {
    // Helper for `a_killed_twin_is_stale_then_lost_and_a_restarted_one_is_followed`: a twin that publishes ten
    // empty bars and then hangs until it is killed.
    let Ok(inst) = std::env::var("CANETWIN_TEST_CHILD_TWIN") else { return };
    let mut sink = BusSink::open(&inst, SinkOptions::default()).unwrap();
    wait_for_subscriber(&sink);
    for i in 0..10 {
        sink.drive(&period(2.0 + i as f64 * 0.25));
        sink.fill(&bar(i, 0), true);
    }
    std::thread::sleep(Duration::from_secs(120));
}

#[test]
fn a_killed_twin_is_stale_then_lost_and_a_restarted_one_is_followed() {
    let _serial = serial();
    let inst = instance();
    let mon = start_monitor(&inst, Some(1));
    let mut child = spawn_child_twin(&inst);
    mon.out.wait_for("the child's ten misses", Duration::from_secs(30), |l| of_kind(l, "miss").len() == 10);
    child.kill().unwrap(); // SIGKILL: the node is left behind, dead.
    child.wait().unwrap();
    let killed = Instant::now();
    let lines = mon.out.wait_for("twin_lost", Duration::from_secs(10), |l| !of_kind(l, "twin_lost").is_empty());
    let detected = killed.elapsed();
    let kinds: Vec<(&str, &str)> = lines
        .iter()
        .filter(|l| l["kind"] != "miss")
        .map(|l| (l["kind"].as_str().unwrap(), l["state"].as_str().unwrap_or("")))
        .collect();
    assert_eq!(
        kinds,
        [
            ("consecutive_misses", "raised"),
            ("stale", "raised"),
            ("twin_lost", "event"),
            ("consecutive_misses", "cleared"),
            ("stale", "cleared"),
            ("summary", ""),
        ],
        "{lines:#?}"
    );
    let lost_run = of_kind(&lines, "twin_lost")[0]["run_id"].as_u64().unwrap();
    assert!(of_kind(&lines, "stale")[0]["latency_us"].is_null());
    eprintln!("twin killed → twin_lost in {detected:?}");

    // A restarted twin on the same instance (its publisher slot was freed by the monitor's cleanup).
    let mut sink = BusSink::open(&inst, SinkOptions::default()).unwrap();
    assert_ne!(sink.run_id(), lost_run);
    for i in 0..20 {
        sink.drive(&period(2.0 + i as f64 * 0.25));
        sink.fill(&bar(i, 1), true);
    }
    let finish = sink.finish().unwrap();
    assert!(finish.acknowledged);
    let report = mon.handle.join().unwrap();
    assert_eq!(report.exit, ExitReason::MaxRuns);
    let s: Vec<_> = report.summaries.iter().map(|s| (s.run_id, s.bars, s.misses, s.cause)).collect();
    assert_eq!(s, [(lost_run, 10, 10, SummaryCause::TwinLost), (finish.run_id, 20, 0, SummaryCause::EndOfRun)]);
    mon.stop.store(true, Ordering::Relaxed);
}

fn spawn_child_twin(inst: &str) -> std::process::Child {
    Command::new(std::env::current_exe().unwrap())
        .args(["child_twin_process", "--exact", "--nocapture", "--test-threads=1"])
        .env("CANETWIN_TEST_CHILD_TWIN", inst)
        .stdout(Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn a_twin_cleaned_up_by_its_successor_is_lost_before_it_is_stale() {
    let _serial = serial();
    // The stale deadline is far away: only iceoryx2's notifier-dead event can tell the monitor here.
    let inst = instance();
    let mon = start_monitor_with(&inst, Some(1), |o| o.stale_after = Duration::from_secs(30));
    let mut child = spawn_child_twin(&inst);
    mon.out.wait_for("the child's ten misses", Duration::from_secs(30), |l| of_kind(l, "miss").len() == 10);
    child.kill().unwrap();
    child.wait().unwrap();
    std::thread::sleep(Duration::from_millis(100));
    // The restarted twin's node creation cleans the dead node up, which wakes the monitor's listener.
    let mut sink = BusSink::open(&inst, SinkOptions::default()).unwrap();
    let lines = mon.out.wait_for("twin_lost", Duration::from_secs(10), |l| !of_kind(l, "twin_lost").is_empty());
    assert!(of_kind(&lines, "stale").is_empty(), "{lines:#?}");
    let lost_run = of_kind(&lines, "twin_lost")[0]["run_id"].as_u64().unwrap();
    for i in 0..5 {
        sink.fill(&bar(i, 1), true);
    }
    let finish = sink.finish().unwrap();
    let report = mon.handle.join().unwrap();
    let s: Vec<_> = report.summaries.iter().map(|s| (s.run_id, s.bars, s.cause)).collect();
    assert_eq!(s, [(lost_run, 10, SummaryCause::TwinLost), (finish.run_id, 5, SummaryCause::EndOfRun)]);
    assert_eq!(of_kind(&mon.out.lines(), "twin_lost").len(), 1);
}

#[test]
fn child_monitor_process() {
    // Helper for `sigterm_ends_the_monitor_cleanly`: the monitor with iceoryx2's signal handling, JSON on stdout.
    let Ok(inst) = std::env::var("CANETWIN_TEST_CHILD_MONITOR") else { return };
    let opts = MonitorOptions {
        instance: inst,
        json: true,
        summary_every: Some(Duration::from_millis(200)),
        ..MonitorOptions::default()
    };
    let report = run(&opts, &mut std::io::stdout()).unwrap();
    assert_eq!(report.exit, ExitReason::Signal);
}

/// `child_monitor_process` as a separate monitor process on `inst`, its stdout piped.
fn spawn_child_monitor(inst: &str) -> std::process::Child {
    Command::new(std::env::current_exe().unwrap())
        .args(["child_monitor_process", "--exact", "--nocapture", "--test-threads=1", "-q"])
        .env("CANETWIN_TEST_CHILD_MONITOR", inst)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn sigterm_ends_the_monitor_cleanly_with_a_summary() {
    let _serial = serial();
    let inst = instance();
    let mut child = spawn_child_monitor(&inst);
    let (tx, rx) = std::sync::mpsc::channel::<Value>();
    let stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let line = line.unwrap();
            // The test harness prints its own lines around the JSON; only JSON objects are the monitor's.
            if let Ok(v) = serde_json::from_str::<Value>(&line) {
                let _ = tx.send(v);
            }
        }
    });
    let mut sink = BusSink::open(&inst, SinkOptions::default()).unwrap();
    wait_for_subscriber(&sink);
    for i in 0..3 {
        sink.fill(&bar(i, 0), true);
    }
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let start = Instant::now();
    while seen.get("miss").copied().unwrap_or(0) < 3 || seen.get("summary").copied().unwrap_or(0) < 1 {
        let v = rx.recv_timeout(Duration::from_secs(10)).expect("monitor output");
        *seen.entry(v["kind"].as_str().unwrap().to_owned()).or_default() += 1;
        assert!(start.elapsed() < Duration::from_secs(20));
    }
    // Periodic summaries are coming; now SIGTERM.
    let status = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    let exit = child.wait().unwrap();
    reader.join().unwrap();
    assert!(exit.success(), "the monitor exits 0 on SIGTERM: {exit:?}");
    let rest: Vec<Value> = rx.try_iter().collect();
    let last = rest.last().expect("a summary at exit");
    assert_eq!(
        (last["kind"].as_str(), last["bars"].as_u64(), last["misses"].as_u64()),
        (Some("summary"), Some(3), Some(3))
    );
    // Nothing left behind: the monitor's node is gone, neither alive nor dead.
    let node = create_node("test-inspector", false).unwrap();
    let mut monitors = 0;
    Node::<ipc::Service>::list(node.config(), |state| {
        let name = match &state {
            NodeState::Alive(v) => v.details().as_ref().map(|d| d.name().as_str().to_owned()),
            NodeState::Dead(v) => v.details().as_ref().map(|d| d.name().as_str().to_owned()),
            _ => None,
        };
        monitors += usize::from(name.as_deref() == Some(monitor_node_name(&inst).as_str()));
        CallbackProgression::Continue
    })
    .unwrap();
    assert_eq!(monitors, 0);
    sink.finish().unwrap();
}

/// A burst of 100,000 fill events at full speed (no pause, far beyond the 4096-message buffers): the
/// monitor's count is exact whatever it could keep up with: bars seen + lost = bars sent, and the misses
/// it reports are exactly the empty bars among those it saw.
#[test]
fn a_burst_of_100k_events_is_counted_exactly() {
    let _serial = serial();
    const BARS: u64 = 100_000;
    let inst = instance();
    let mon = start_monitor(&inst, Some(1));
    let mut sink = BusSink::open(&inst, SinkOptions::default()).unwrap();
    wait_for_subscriber(&sink);
    for i in 0..BARS {
        sink.fill(&bar(i, count_of(i)), true);
    }
    let _ = sink.finish().unwrap();
    let report = mon.handle.join().unwrap();
    assert_eq!(report.exit, ExitReason::MaxRuns);
    let lines = mon.out.lines();
    let summary = of_kind(&lines, "summary").last().copied().expect("a summary").clone();
    let (bars, lost) = (summary["bars"].as_u64().unwrap(), summary["lost"].as_u64().unwrap());
    eprintln!("burst of {BARS}: {bars} seen, {lost} lost");
    assert_eq!(bars + lost, BARS, "{summary}");
    // Every miss reported is an empty bar (by its seq), each at most once.
    let mut seen = std::collections::HashSet::new();
    for m in of_kind(&lines, "miss") {
        let seq = m["fill_seq"].as_u64().unwrap();
        assert_eq!(count_of(seq - 1), 0, "seq {seq} was not empty");
        assert!(seen.insert(seq), "seq {seq} flagged twice");
    }
    assert_eq!(summary["misses"].as_u64().unwrap() as usize, seen.len());
}

/// kill -9 of the monitor leaves a dead node holding its ports; a new monitor cleans it up when it creates
/// its node, connects to the running twin and reports (the twin is never disturbed).
#[test]
fn a_killed_monitor_is_replaced_by_a_new_one() {
    let _serial = serial();
    let inst = instance();
    let mut child = spawn_child_monitor(&inst);
    let mut sink = BusSink::open(&inst, SinkOptions::default()).unwrap();
    wait_for_subscriber(&sink);
    for i in 0..3 {
        sink.fill(&bar(i, 1), true);
    }
    // Running: its periodic summary has come (every 200 ms).
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let start = Instant::now();
    while !lines.next().and_then(Result::ok).is_some_and(|l| l.contains("\"summary\"")) {
        assert!(start.elapsed() < Duration::from_secs(10), "the first monitor never reported");
    }
    let status = Command::new("kill").args(["-KILL", &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    let _ = child.wait();
    // The new monitor (it publishes alarms too: the dead one's alarm publisher must have been cleaned up).
    let mon = start_monitor(&inst, Some(1));
    let start = Instant::now();
    let mut i = 3;
    // Keep sending empty bars until the new monitor flags one.
    while of_kind(&mon.out.lines(), "miss").is_empty() {
        assert!(start.elapsed() < Duration::from_secs(10), "the new monitor never connected");
        sink.fill(&bar(i, 0), true);
        i += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
    sink.finish().unwrap();
    let report = mon.handle.join().unwrap();
    assert_eq!(report.exit, ExitReason::MaxRuns);
    let lines = mon.out.lines();
    let summary = of_kind(&lines, "summary").last().copied().expect("a summary").clone();
    // Everything the twin sent is either seen or counted as lost (the new monitor joined mid-run).
    assert_eq!(summary["bars"].as_u64().unwrap() + summary["lost"].as_u64().unwrap(), i, "{summary}");
}
