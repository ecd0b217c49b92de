//! `canetwin twin --controller external` with `canetwin-example-controller` as a real second process, in
//! lock-step over iceoryx2 on a unique instance per test:
//!
//! - the plant runs exactly as with `--controller builtin`: fills.csv, hall.csv and row.csv are byte-identical,
//!   and so is every drive.csv column that comes from the plant or from the valve command. The two columns
//!   that come from the controller's telemetry cannot be: the actuator frame carries only the valve command
//!   and the flags (`spec/bus.md`), so with an external controller `setpoint_rpm` is the demand before the
//!   ramp and `estimated_rpm` is unknown (NaN, an empty cell, so the trial writer leaves the column out);
//! - no controller: the twin fails within `--controller-timeout` with a clear message;
//! - a controller stopped by SIGTERM ends cleanly (exit 0) and the twin reports at once that it left; one that
//!   hangs (SIGSTOP) makes the twin report the unanswered frame after the timeout. Neither writes a trial.
//!
//! The `canetwin` binary is a different package's: it is taken from beside this package's binary (the same
//! target folder and profile; `cargo test --workspace` builds it), and built with cargo if missing.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

fn controller_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_canetwin-example-controller"))
}

/// target/<profile>/canetwin, built with `cargo build [--release] -p canetwin-cli` if it is not there.
fn canetwin_bin() -> PathBuf {
    static BUILT: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    BUILT
        .get_or_init(|| {
            let me = controller_bin();
            let bin = me.with_file_name(format!("canetwin{}", std::env::consts::EXE_SUFFIX));
            if bin.exists() {
                return bin;
            }
            let profile_dir = me.parent().expect("target/<profile>");
            let target_dir = profile_dir.parent().expect("target");
            let cargo = std::env::var_os("CARGO").unwrap_or_else(|| env!("CARGO").into());
            let mut cmd = Command::new(cargo);
            cmd.args(["build", "-p", "canetwin-cli", "--bin", "canetwin", "--target-dir"]).arg(target_dir);
            match profile_dir.file_name().and_then(|n| n.to_str()) {
                Some("release") => {
                    cmd.arg("--release");
                }
                Some("debug") => {}
                Some(p) => {
                    cmd.args(["--profile", p]);
                }
                None => panic!("cannot tell the profile of {}", me.display()),
            }
            let st = cmd.current_dir(env!("CARGO_MANIFEST_DIR")).status().expect("cannot run cargo");
            assert!(st.success() && bin.exists(), "cannot build {}", bin.display());
            bin
        })
        .clone()
}

fn instance(name: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!("test-ext-{name}-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed))
}

fn out_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("external-controller-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The controller process; killed and reaped on drop (a failing test leaves no process and, after the next
/// node creation's cleanup, no iceoryx2 resources behind).
struct Controller(Child);

impl Controller {
    fn start(instance: &str) -> Self {
        let child = Command::new(controller_bin())
            .args(["--instance", instance])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("cannot start canetwin-example-controller");
        Self(child)
    }

    /// Waits for the process to end by itself; its exit status and stderr.
    fn wait(mut self, within: Duration) -> (std::process::ExitStatus, String) {
        let t0 = Instant::now();
        let status = loop {
            if let Some(s) = self.0.try_wait().unwrap() {
                break s;
            }
            assert!(t0.elapsed() < within, "the controller did not exit within {within:?}");
            std::thread::sleep(Duration::from_millis(10));
        };
        let mut err = String::new();
        if let Some(mut e) = self.0.stderr.take() {
            std::io::Read::read_to_string(&mut e, &mut err).unwrap();
        }
        (status, err)
    }

    fn signal(&self, sig: &str) {
        let st = Command::new("kill").args([sig, &self.0.id().to_string()]).status().expect("kill");
        assert!(st.success());
    }
}

impl Drop for Controller {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn twin(args: &[&str], out: &Path) -> (Output, Duration) {
    let t0 = Instant::now();
    let o = Command::new(canetwin_bin())
        .args(["twin", "--fidelity", "surrogate"])
        .args(args)
        .arg("--trial-out")
        .arg(out)
        .output()
        .expect("cannot run canetwin");
    (o, t0.elapsed())
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A CSV file as its header and rows of text cells (no quoting in the trial files).
fn csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let head: Vec<String> = lines.next().expect("a header").split(',').map(str::to_owned).collect();
    let rows = lines.map(|l| l.split(',').map(str::to_owned).collect()).collect();
    (head, rows)
}

fn column(head: &[String], rows: &[Vec<String>], name: &str) -> Vec<String> {
    let k = head.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name} in {head:?}"));
    rows.iter().map(|r| r[k].clone()).collect()
}

#[test]
fn external_controller_runs_the_plant_exactly_as_the_builtin_one() {
    canetwin_bin(); // found or built before any clock starts
    let inst = instance("same");
    let (a, b) = (out_dir("same-external"), out_dir("same-builtin"));
    let ctl = Controller::start(&inst);
    let (o, wall_ext) = twin(&["--duration", "20", "--controller", "external", "--instance", &inst], &a);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("2000 frames in lock-step"), "{}", stderr(&o));
    // The END_OF_RUN frame ends the controller by itself.
    let (status, log) = ctl.wait(Duration::from_secs(10));
    assert!(status.success(), "{log}");
    assert!(log.contains("2000 frames answered"), "{log}");
    let (o, wall_builtin) = twin(&["--duration", "20"], &b);
    assert!(o.status.success(), "{}", stderr(&o));
    eprintln!("20 s simulated: external {wall_ext:?}, builtin {wall_builtin:?} (whole process)");

    for f in ["fills.csv", "hall.csv", "row.csv"] {
        let (x, y) = (std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap());
        assert!(!y.is_empty() && x == y, "{f} differs");
    }
    let (ha, ra) = csv(&a.join("drive.csv"));
    let (hb, rb) = csv(&b.join("drive.csv"));
    assert_eq!(ra.len(), 2000);
    assert_eq!(ra.len(), rb.len());
    // The plant's trajectory and the commands that drove it: the same text, row for row.
    for c in
        ["t_s", "true_rpm", "pressure_pa", "valve_command", "load_torque_nm", "chain_speed_mps", "ground_speed_mps"]
    {
        assert_eq!(column(&ha, &ra, c), column(&hb, &rb, c), "drive.csv column {c}");
    }
    // What only the controller knows: no estimate at all, and the demand instead of the ramped setpoint.
    assert!(hb.iter().any(|h| h == "estimated_rpm"));
    assert!(!ha.iter().any(|h| h == "estimated_rpm"), "{ha:?}");
    assert_eq!(ha.len(), hb.len() - 1);
    let num = |v: Vec<String>| -> Vec<f64> { v.iter().map(|s| s.parse().unwrap()).collect() };
    let (sa, sb) = (num(column(&ha, &ra, "setpoint_rpm")), num(column(&hb, &rb, "setpoint_rpm")));
    assert!(sa.iter().zip(&sb).all(|(d, r)| r <= d), "the ramped setpoint never exceeds the demand");
    assert!(sa.iter().zip(&sb).filter(|(d, r)| d != r).count() < 100, "they differ only during the ramp");
    assert_eq!(sa.last(), sb.last());
    // The trial with the missing column still reads.
    let t = canetwin_trial::Trial::read(&a).expect("the external run's trial reads");
    assert_eq!(t.drive.as_ref().map(Vec::len), Some(2000));
}

#[test]
fn no_controller_fails_within_the_timeout() {
    let inst = instance("none");
    let out = out_dir("none");
    let (o, wall) =
        twin(&["--duration", "20", "--controller", "external", "--controller-timeout", "1", "--instance", &inst], &out);
    let err = stderr(&o);
    assert!(!o.status.success(), "{err}");
    assert!(err.contains("no external controller connected") && err.contains("within 1.0 s"), "{err}");
    assert!(wall < Duration::from_secs(4), "{wall:?}");
    assert!(!out.join("drive.csv").exists());
}

#[test]
fn a_controller_stopped_by_sigterm_exits_cleanly_and_the_twin_says_it_left() {
    canetwin_bin(); // found or built before any clock starts
    let inst = instance("term");
    let out = out_dir("term");
    let ctl = Controller::start(&inst);
    // Real time, so that the run is still going when the signal comes.
    let args = ["--duration", "6", "--realtime", "--controller", "external", "--controller-timeout", "3"];
    let run = std::thread::spawn({
        let (inst, out) = (inst.clone(), out.clone());
        move || {
            let mut a: Vec<&str> = args.to_vec();
            a.extend(["--instance", &inst]);
            twin(&a, &out)
        }
    });
    std::thread::sleep(Duration::from_millis(1500));
    ctl.signal("-TERM");
    let (status, log) = ctl.wait(Duration::from_secs(5));
    assert!(status.success(), "SIGTERM ends the controller cleanly: {status:?} {log}");
    assert!(log.contains("stopped by a signal"), "{log}");
    let (o, wall) = run.join().unwrap();
    let err = stderr(&o);
    assert!(!o.status.success(), "{err}");
    assert!(err.contains("the external controller left") && err.contains("before answering sensor frame"), "{err}");
    // Noticed at once, not after the 3 s timeout nor at the end of the 6 s run.
    assert!(wall < Duration::from_millis(4000), "{wall:?}");
    assert!(!out.join("drive.csv").exists());
}

#[test]
fn a_hung_controller_is_reported_after_the_timeout() {
    canetwin_bin(); // found or built before any clock starts
    let inst = instance("hung");
    let out = out_dir("hung");
    let ctl = Controller::start(&inst);
    let args = ["--duration", "8", "--realtime", "--controller", "external", "--controller-timeout", "1"];
    let run = std::thread::spawn({
        let (inst, out) = (inst.clone(), out.clone());
        move || {
            let mut a: Vec<&str> = args.to_vec();
            a.extend(["--instance", &inst]);
            twin(&a, &out)
        }
    });
    std::thread::sleep(Duration::from_millis(1500));
    // SIGSTOP: the process and its ports live on, the answers just stop (a killed one may be cleaned up by
    // another node's creation and is then reported as having left, as above).
    ctl.signal("-STOP");
    let hung = Instant::now();
    let (o, _) = run.join().unwrap();
    let after = hung.elapsed();
    let err = stderr(&o);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("the external controller did not answer sensor frame") && err.contains("within 1.0 s"),
        "{err}"
    );
    assert!(after >= Duration::from_millis(900) && after < Duration::from_secs(4), "{after:?}");
    assert!(!out.join("drive.csv").exists());
    drop(ctl); // SIGKILL and reap
}
