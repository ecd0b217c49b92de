//! The Python client (`tools/clients/python/subscriber.py`, package `iceoryx2` 0.10.0 with ctypes mirrors of
//! the payloads) against the real twin: it receives exactly the bars of the twin's fills.csv, in order, and
//! the END_OF_RUN marker, which shows that `FillEvent` and `DriveSample` are language-neutral (spec/bus.md).
//!
//! It needs `python3` with `iceoryx2` 0.10.0 installed and fails (it does not skip) without them.

use std::io::Read;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// `FillEvent::flags` bit of the last message of a run.
const END_OF_RUN: u64 = 2;
/// `bar_index` of the END_OF_RUN marker.
const NO_BAR: u64 = u32::MAX as u64;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("canetwin-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A child process that is killed and reaped if the test fails before it ends.
struct Reaped(Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

/// Reads a pipe to its end on a thread (a full pipe would stall the child).
fn read_all(mut r: impl Read + Send + 'static) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut s = String::new();
        let _ = r.read_to_string(&mut s);
        s
    })
}

/// Fails with how to install the client's dependency when `python3 -c "import iceoryx2"` does not work.
fn require_iceoryx2_python() {
    let how = "install the Python package with `python3 -m pip install iceoryx2==0.10.0` \
               (add --break-system-packages on an externally managed Python)";
    let o = Command::new("python3")
        .args(["-c", "import iceoryx2"])
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}): install Python 3, then {how}"));
    assert!(o.status.success(), "python3 cannot import iceoryx2: {how}\n{}", String::from_utf8_lossy(&o.stderr).trim());
}

/// Waits for a child for at most `limit`, then kills it; its exit status, or `None` if it was killed.
fn wait_for(child: &mut Reaped, limit: Duration) -> Option<std::process::ExitStatus> {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.0.try_wait().unwrap() {
            return Some(s);
        }
        if t0.elapsed() > limit {
            let _ = child.0.kill();
            let _ = child.0.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The client, started before the twin (which waits for it), prints one JSON line per fill event: exactly the
/// rows of the twin's fills.csv in order (bar, count, time, box, chain speed), seq 1, 2, ... of one run, then
/// the END_OF_RUN marker; with `--drive` also the drive samples, ending with the drive stream's marker.
#[test]
fn python_client_receives_every_fill_of_the_twin() {
    require_iceoryx2_python();
    let script = root().join("tools/clients/python/subscriber.py");
    assert!(script.is_file(), "{} is missing", script.display());
    let out = tmp("pyclient");
    let instance = format!("pyclient-{}", std::process::id());

    let mut client = Reaped(
        Command::new("python3")
            .arg(&script)
            .args(["--instance", &instance, "--json", "--drive", "--timeout", "30"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("cannot start python3"),
    );
    let stdout = read_all(client.0.stdout.take().unwrap());
    let stderr = read_all(client.0.stderr.take().unwrap());

    let twin = Command::new(env!("CARGO_BIN_EXE_canetwin"))
        .args(["twin", "--fidelity", "surrogate", "--duration", "60", "--feed-level", "150", "--quiet"])
        .args(["--publish", "--wait-subscriber", "20", "--instance", &instance, "--trial-out"])
        .arg(&out)
        .output()
        .unwrap();
    let status = wait_for(&mut client, Duration::from_secs(60));
    let text = stdout.join().unwrap();
    let err = stderr.join().unwrap();
    assert!(twin.status.success(), "twin failed:\n{}\nclient stderr:\n{err}", String::from_utf8_lossy(&twin.stderr));
    let status = status.unwrap_or_else(|| panic!("the Python client did not end within 60 s; stderr:\n{err}"));
    assert!(status.success(), "the Python client failed ({status}):\n{err}");

    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not a JSON line ({e}): {l}")))
        .collect();
    let (drive, fill): (Vec<&serde_json::Value>, Vec<&serde_json::Value>) =
        lines.iter().partition(|l| l.get("stream").is_some_and(|s| s == "drive"));
    let u = |l: &serde_json::Value, k: &str| l[k].as_u64().unwrap_or_else(|| panic!("no integer `{k}` in {l}"));
    let f = |l: &serde_json::Value, k: &str| l[k].as_f64().unwrap_or_else(|| panic!("no number `{k}` in {l}"));

    let t = canetwin_trial::Trial::read(&out).unwrap();
    assert!(t.fills.len() > 100, "{} bars", t.fills.len());
    let (marker, bars) = fill.split_last().expect("the client printed no fill event");
    assert_eq!(bars.len(), t.fills.len(), "one fill event per fills.csv row\nclient stderr:\n{err}");
    let run_id = u(marker, "run_id");
    for (k, (l, row)) in bars.iter().zip(&t.fills).enumerate() {
        for key in [
            "seq",
            "run_id",
            "sim_time_s",
            "bar_index",
            "bar_pass",
            "count",
            "box_remaining",
            "chain_speed_mps",
            "flags",
        ] {
            assert!(l.get(key).is_some(), "fill line without `{key}`: {l}");
        }
        assert_eq!(u(l, "seq"), k as u64 + 1, "{l}");
        assert_eq!(u(l, "run_id"), run_id, "{l}");
        assert_eq!(u(l, "flags") & END_OF_RUN, 0, "END_OF_RUN before the last message: {l}");
        assert_eq!(u(l, "bar_pass"), k as u64 + 1, "{l}");
        assert_eq!(u(l, "bar_index"), u64::from(row.bar_index), "row {}: {l}", k + 1);
        assert_eq!(u(l, "count"), u64::from(row.count), "row {}: {l}", k + 1);
        // The later fields too, so that a shifted field in the ctypes mirror cannot pass.
        assert!((f(l, "sim_time_s") - row.t_s).abs() < 1e-6, "row {}: {l} vs t_s {}", k + 1, row.t_s);
        if let Some(b) = row.box_remaining {
            assert_eq!(u(l, "box_remaining"), u64::from(b), "row {}: {l}", k + 1);
        }
        if let Some(v) = row.chain_speed_mps {
            assert!((f(l, "chain_speed_mps") - v).abs() <= 1e-6 * v.abs().max(1.0), "row {}: {l} vs {v}", k + 1);
        }
    }
    assert_eq!(u(marker, "flags") & END_OF_RUN, END_OF_RUN, "the last line is not END_OF_RUN: {marker}");
    assert_eq!(u(marker, "bar_index"), NO_BAR, "{marker}");
    assert_eq!(u(marker, "seq"), t.fills.len() as u64 + 1, "{marker}");
    assert_eq!(u(marker, "bar_pass"), t.fills.len() as u64, "{marker}");
    assert_eq!(u(marker, "count"), 0, "{marker}");

    // DriveSample crossed too (the buffer may drop the oldest under load, so no count is required): seq
    // increases within the run and the stream ends with its END_OF_RUN marker.
    let (drive_end, samples) = drive.split_last().expect("the client printed no drive sample");
    assert!(!samples.is_empty(), "only the drive marker arrived");
    assert!(drive.windows(2).all(|w| u(w[0], "seq") < u(w[1], "seq")), "drive seq does not increase");
    assert!(drive.iter().all(|l| u(l, "run_id") == run_id), "drive samples of another run");
    assert_eq!(u(drive_end, "flags") & END_OF_RUN, END_OF_RUN, "{drive_end}");
    let running = samples.iter().filter(|l| f(l, "setpoint_rpm") > 0.0 && f(l, "true_rpm") > 0.0).count();
    assert!(running > samples.len() / 2, "drive samples look wrong (setpoint/true rpm mostly 0): {}", samples[0]);
    let _ = std::fs::remove_dir_all(&out);
}
