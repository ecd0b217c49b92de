//! `canetwin twin`: the co-simulation of the seed meter (DEM), the hydraulic chain drive, the Hall sensor
//! and the speed controller; a simulated trial folder, summary.json and drive.svg.

use crate::fill::sha256_hex;
use crate::output::{ensure_dir, write_json};
use crate::progress;
use anyhow::{Context, Result, bail};
use canetwin_control::Controller;
use canetwin_meter::config::{FeedMode, ScenarioConfig};
use canetwin_plot::{Chart, Series, SeriesKind};
use canetwin_twin::config::{Fidelity, TwinConfig};
use canetwin_twin::cosim::{ChainMode, DriveSample, TwinOutcome, TwinSink};
use canetwin_twin::profile::{SpeedUnit, TimeFormat};
use canetwin_twin::setup::Prepared;
use serde_json::json;
use std::path::{Path, PathBuf};

/// Arguments of `canetwin twin`.
#[derive(clap::Args, Clone)]
pub struct Args {
    /// Twin configuration (TOML); default: the embedded config/twin.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Chain angle θ from the horizontal (degrees, 90–135); overrides the meter's [chain] angle_deg.
    #[arg(long)]
    pub angle: Option<f64>,
    /// Billets generated into the box; overrides the meter's [billets] count.
    #[arg(long)]
    pub billets: Option<u32>,
    /// Random seed (billets and Hall jitter); overrides the meter's [simulation] seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Simulated time (s); overrides [twin] duration_s.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Speed profile to replay (CSV: time and rpm or ground speed, optional state); see --time-column etc.
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// Profile: the time column (default [profile] time_column, `t_s`).
    #[arg(long = "time-column")]
    pub time_column: Option<String>,
    /// Profile: the time format, `seconds` or `datetime` (YYYY-MM-DD HH:MM:SS).
    #[arg(long = "time-format", value_parser = ["seconds", "datetime"])]
    pub time_format: Option<String>,
    /// Profile: the speed column (default: whichever of rpm, ground_speed_kmh, ground_speed_mps it has).
    #[arg(long = "speed-column")]
    pub speed_column: Option<String>,
    /// Profile: the unit of --speed-column: `rpm`, `kmh` or `mps`.
    #[arg(long = "speed-unit", value_parser = ["rpm", "kmh", "mps"])]
    pub speed_unit: Option<String>,
    /// Profile: the state column (default `state` if present).
    #[arg(long = "state-column")]
    pub state_column: Option<String>,
    /// Profile: the state in which the meter runs (default `W`).
    #[arg(long = "active-state")]
    pub active_state: Option<String>,
    /// Profile: start the replay this far into the profile (s), to replay a slice.
    #[arg(long = "profile-offset")]
    pub profile_offset: Option<f64>,
    /// Chain rpm per km/h of ground speed (ground-speed profiles; default 13.85).
    #[arg(long = "ratio-rpm-per-kmh")]
    pub ratio_rpm_per_kmh: Option<f64>,
    /// Target billets per metre of row: the controller sets the chain from ground speed.
    #[arg(long = "planting-rate")]
    pub planting_rate: Option<f64>,
    /// Constant chain setpoint (rpm) without a profile; overrides [twin] setpoint_rpm.
    #[arg(long)]
    pub setpoint: Option<f64>,
    /// Impose the demanded speed on the wheel (open loop) instead of following it through the controller.
    #[arg(long = "open-loop")]
    pub open_loop: bool,
    /// The controller: `builtin` (the firmware-style PI of crates/control) or `external` (another process in
    /// lock-step over iceoryx2 on `canetwin/<instance>/sensor` and `actuator`, e.g.
    /// `canetwin-example-controller --instance <instance>`, started first).
    #[arg(long, default_value = "builtin", value_parser = ["builtin", "external"])]
    pub controller: String,
    /// With `--controller external`: how long (s) to wait for the controller to connect, and for each
    /// answer; a late answer fails the run.
    #[arg(long = "controller-timeout", default_value_t = 5.0)]
    pub controller_timeout: f64,
    /// Fill side: `dem` (the DEM seed meter), `surrogate` (the calibrated fill model) or `empty` (no
    /// billets: the drive and controller alone).
    #[arg(long, value_parser = ["dem", "surrogate", "empty"])]
    pub fidelity: Option<String>,
    /// Keep the box supplied: top it up to this many billets (the meter's [feed] level mode, at up to
    /// max(15, [feed] rate_per_s) billets/s).
    #[arg(long = "feed-level")]
    pub feed_level: Option<u32>,

    /// Model extensions to switch on (a `canetwin-overlay/1` TOML file, as `canetwin diagnose` writes).
    #[arg(long, value_name = "FILE")]
    pub overlay: Option<PathBuf>,
    /// A drive.csv row this often (s, a multiple of the control period); overrides [twin] record_every_s.
    #[arg(long = "record-every")]
    pub record_every: Option<f64>,
    /// Publish every fill event and drive sample on the iceoryx2 bus (`canetwin/<instance>/fill`, `drive`).
    #[arg(long)]
    pub publish: bool,
    /// The bus instance (default `default`; with --with-monitor and no instance, a fresh one per run); also
    /// the external controller's.
    #[arg(long)]
    pub instance: Option<String>,
    /// Start the monitor (`canetwin monitor`) as a child process on the same instance, show its alarms,
    /// and publish to it: the whole system in one command.
    #[arg(long = "with-monitor")]
    pub with_monitor: bool,
    /// With --publish: wait up to this long (s) for a subscriber (e.g. a monitor started just before)
    /// before running, so that it sees the run from its first bar.
    #[arg(long = "wait-subscriber")]
    pub wait_subscriber: Option<f64>,
    /// With --with-monitor: the monitor prints JSON lines.
    #[arg(long = "monitor-json")]
    pub monitor_json: bool,
    /// Pace simulated time to the wall clock; lag and overruns are reported.
    #[arg(long)]
    pub realtime: bool,
    /// Worker threads of the DEM; default: all cores.
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar and no summary line.
    #[arg(long)]
    pub quiet: bool,
    /// Output folder: the trial (trial.toml, fills.csv, hall.csv, drive.csv, row.csv, profile.csv),
    /// summary.json, drive.svg.
    #[arg(long = "trial-out", default_value = "runs/twin")]
    pub trial_out: PathBuf,
}

/// The twin's configuration with the command-line overrides, resolved.
pub fn prepare(a: &Args) -> Result<Prepared> {
    let mut l = match a.config.as_deref() {
        Some(p) => TwinConfig::load(p)?,
        None => TwinConfig::embedded(),
    };
    let c = &mut l.config;
    if let Some(d) = a.duration {
        c.twin.duration_s = d;
    }
    if let Some(f) = &a.fidelity {
        c.twin.fidelity = match f.as_str() {
            "dem" => Fidelity::Dem,
            "surrogate" => Fidelity::Surrogate,
            _ => Fidelity::Empty,
        };
    }
    if a.open_loop {
        c.twin.mode = ChainMode::Imposed;
    }
    if a.realtime {
        c.twin.realtime = true;
    }
    if let Some(r) = a.record_every {
        c.twin.record_every_s = r;
    }
    if let Some(s) = a.setpoint {
        c.twin.setpoint_rpm = s;
    }
    if let Some(r) = a.ratio_rpm_per_kmh {
        c.twin.ratio_rpm_per_kmh = r;
    }
    if let Some(r) = a.planting_rate {
        c.twin.planting_rate_per_m = r;
    }
    let m = &mut c.profile;
    if let Some(v) = &a.time_column {
        m.time_column = v.clone();
    }
    if let Some(v) = &a.time_format {
        m.time_format = if v == "datetime" { TimeFormat::Datetime } else { TimeFormat::Seconds };
    }
    if let Some(v) = &a.speed_column {
        m.speed_column = v.clone();
    }
    if let Some(v) = &a.speed_unit {
        m.speed_unit = match v.as_str() {
            "kmh" => SpeedUnit::Kmh,
            "mps" => SpeedUnit::Mps,
            _ => SpeedUnit::Rpm,
        };
    }
    if let Some(v) = &a.state_column {
        m.state_column = v.clone();
    }
    if let Some(v) = &a.active_state {
        m.active_state = v.clone();
    }
    if let Some(o) = a.profile_offset {
        c.profile.offset_s = o;
    }
    l.config.validate(&l.source).context("after the command-line overrides")?;
    let mut meter = l.config.meter(&l.source)?;
    let mc = &mut meter.config;
    if let Some(angle) = a.angle {
        if !(90.0..=135.0).contains(&angle) {
            bail!("--angle must be in [90, 135] degrees (got {angle})");
        }
        mc.chain.angle_deg = angle;
    }
    if let Some(b) = a.billets {
        mc.billets.count = b;
    }
    if let Some(s) = a.seed {
        mc.simulation.seed = s;
    }
    if let Some(n) = a.feed_level {
        mc.feed.mode = FeedMode::Level;
        mc.feed.level = n;
        // The meter takes up to ~10 billets/s at 90 rpm; the supply must keep up.
        mc.feed.rate_per_s = mc.feed.rate_per_s.max(15.0);
    }
    // The DEM runs as long as the twin.
    mc.simulation.end_time_s = l.config.twin.duration_s;
    meter.config.validate(&meter.source).context("the seed meter's configuration after the overrides")?;
    if let Some(path) = &a.overlay {
        let src = canetwin_dem::config::Source::read(path)?;
        let ext = canetwin_meter::extensions::Extensions::from_source(&src)?;
        // The drive-side mechanisms against this twin's drive, the overlay named (not the meter's file).
        canetwin_twin::setup::apply_drive_extensions(&mut l.config.drive.clone(), &ext)
            .map_err(|m| anyhow::anyhow!("{}: {m}", path.display()))?;
        meter.config = meter.config.with_overlay(&ext, &src)?;
    }
    Ok(Prepared::new(l, meter, a.profile.as_deref())?)
}

/// Progress bar, Ctrl-C, and the bus when publishing.
struct Progress {
    pb: indicatif::ProgressBar,
    bars: usize,
    bus: Option<canetwin_bus::BusSink>,
    /// Raised when the external controller failed: the run stops there.
    controller_failed: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

impl TwinSink for Progress {
    fn fill(&mut self, e: &canetwin_meter::counter::FillEvent, open: bool) {
        self.bars += 1;
        if let Some(b) = self.bus.as_mut() {
            b.fill(e, open);
        }
    }
    fn drive(&mut self, s: &DriveSample) {
        if let Some(b) = self.bus.as_mut() {
            b.drive(s);
        }
    }
    fn progress(&mut self, t_s: f64, _end_s: f64) -> bool {
        self.pb.set_position((t_s * 10.0).round() as u64);
        self.pb.set_message(format!("{} bars", self.bars));
        let failed = self.controller_failed.as_ref().is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed));
        !progress::interrupted() && !failed
    }
}

/// Runs the verb.
pub fn run(a: Args) -> Result<()> {
    let p = prepare(&a)?;
    if p.twin.config.twin.fidelity == Fidelity::Surrogate && !p.surrogate_matches_meter()? {
        eprintln!(
            "warning: the surrogate model was calibrated on another seed-meter configuration than {} \
             (SHA-256 differs): recalibrate with `canetwin calibrate`",
            p.meter.source.path
        );
    }
    let out = &a.trial_out;
    ensure_dir(out)?;
    // The DEM's threads come from rayon's global pool: the run stays on this thread, which holds the bus
    // ports (iceoryx2's ports are not `Send`).
    let threads = progress::global_pool(a.threads)?;
    progress::install_stop_handler();
    let wait_subscriber =
        a.wait_subscriber.map(|w| crate::output::duration_flag("--wait-subscriber", w)).transpose()?;
    let end = p.twin.config.twin.duration_s;
    let pb = progress::bar((end * 10.0).round() as u64, a.quiet, "twin", "ds");
    let mut builtin = p.builtin_controller();
    let instance = match (&a.instance, a.with_monitor) {
        (Some(i), _) => i.clone(),
        (None, true) => format!("twin-{}", std::process::id()),
        (None, false) => canetwin_bus::DEFAULT_INSTANCE.to_string(),
    };
    // Before the monitor starts, so that a missing controller leaves no child behind.
    let mut external = if a.controller == "external" {
        let timeout = crate::output::duration_flag("--controller-timeout", a.controller_timeout)?;
        if !a.quiet {
            eprintln!("twin: waiting up to {} s for an external controller on `{instance}`", a.controller_timeout);
        }
        let period = Controller::period_ns(&builtin);
        Some(
            canetwin_bus::ExternalController::open(&instance, period, timeout)
                .with_context(|| format!("external controller on bus instance `{instance}`"))?,
        )
    } else {
        None
    };
    let bus = if a.publish || a.with_monitor {
        let opts = canetwin_bus::SinkOptions { realtime: p.twin.config.twin.realtime, ..Default::default() };
        Some(canetwin_bus::BusSink::open(&instance, opts).with_context(|| format!("bus instance `{instance}`"))?)
    } else {
        None
    };
    let mut monitor = None;
    if a.with_monitor {
        let mut cmd = std::process::Command::new(std::env::current_exe().context("cannot find this program")?);
        cmd.args(["monitor", "--instance", &instance, "--runs", "1"]);
        if a.monitor_json {
            cmd.arg("--json");
        }
        monitor = Some(cmd.spawn().context("cannot start the monitor")?);
        // Publish only once the monitor listens, so that it sees the run from its first bar.
        let t0 = std::time::Instant::now();
        while bus.as_ref().is_some_and(|b| !b.subscribed()) {
            if t0.elapsed() > std::time::Duration::from_secs(10) {
                if let Some(mut m) = monitor.take() {
                    let _ = m.kill();
                    let _ = m.wait();
                }
                bail!("the monitor did not connect to `{instance}` within 10 s");
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }
    if let (Some(limit), Some(b)) = (wait_subscriber, bus.as_ref()) {
        let w = limit.as_secs_f64();
        let t0 = std::time::Instant::now();
        // A subscriber on both streams: a monitor opens the fill one first (see `BusSink::subscribed`).
        while !b.subscribed() && t0.elapsed() < limit {
            if progress::interrupted() {
                bail!("interrupted while waiting for a subscriber on `{instance}` (--wait-subscriber)");
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        if !b.subscribed() {
            bail!(
                "no subscriber on both the fill and the drive stream of `{instance}` within {w} s (--wait-subscriber)"
            );
        }
    }
    // One run id on every stream of the run.
    if let (Some(e), Some(b)) = (external.as_mut(), bus.as_ref()) {
        e.set_run_id(b.run_id());
    }
    let controller_failed = external.as_ref().map(|e| e.failure_flag());
    let mut sink = Progress { pb: pb.clone(), bars: 0, bus, controller_failed };
    let o = match external.as_mut() {
        Some(e) => p.run(e, &mut sink),
        None => p.run(&mut builtin, &mut sink),
    };
    pb.finish_and_clear();
    // END_OF_RUN to the external controller; its failure, if any.
    let link = external.take().map(|e| e.finish());
    let finished = sink.bus.take().map(|b| b.finish());
    if let Some(mut m) = monitor {
        // The monitor ends after the run's END_OF_RUN; give it a moment, then stop it.
        let t0 = std::time::Instant::now();
        while m.try_wait().ok().flatten().is_none() && t0.elapsed() < std::time::Duration::from_secs(5) {
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        if m.try_wait().ok().flatten().is_none() {
            let _ = m.kill();
        }
        let _ = m.wait();
    }
    let o = o?;
    if let Some(l) = link {
        let l = l.map_err(|e| {
            anyhow::anyhow!("{e}; the run stopped at t = {:.2} s simulated, nothing is written", o.sim_time_s)
        })?;
        if !a.quiet {
            eprintln!(
                "twin: external controller on `{instance}`: {} frames in lock-step, round trip {:.1} us mean, {:.1} us max",
                l.frames,
                l.round_trip_mean().as_secs_f64() * 1e6,
                l.round_trip_max.as_secs_f64() * 1e6
            );
        }
    }
    if let Some(r) = finished {
        let r = r.context("closing the bus")?;
        if !a.quiet {
            eprintln!("twin: published run {:016x} on `{instance}`", r.run_id);
        }
    }
    write_outputs(&p, &o, out, threads)?;
    if !a.quiet {
        let r = p.row_stats(&o);
        let rates = canetwin_meter::counter::Rates::from_counts(o.fills.iter().map(|e| e.count));
        let track = tracking(&p, &o);
        eprintln!(
            "twin: {:.1} s simulated in {:.1} s (real-time factor {:.2}); {} bars, Sq {:.1} % Se {:.1} % Sm {:.1} %; \
             speed error {:.2} % rms in steady running; row {:.2} billets/m, CV {:.2}, gaps {} doubles {}; {}",
            o.sim_time_s,
            o.wall_time_s,
            o.sim_time_s / o.wall_time_s,
            rates.bars,
            100.0 * rates.sq.value,
            100.0 * rates.se.value,
            100.0 * rates.sm.value,
            100.0 * track.rms_rel,
            r.billets_per_m,
            r.spacing_cv,
            r.gaps,
            r.doubles,
            out.display()
        );
        if o.interrupted {
            eprintln!("twin: interrupted at t = {:.2} s; what was computed is written", o.sim_time_s);
        }
    }
    Ok(())
}

/// How well the wheel followed the demand while running steadily: samples where the ramped setpoint
/// has held for at least 1 s (the loop has settled), the meter is active and the setpoint is above 5 rpm.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Tracking {
    /// Samples used.
    pub samples: usize,
    /// RMS of (true − setpoint) / setpoint.
    pub rms_rel: f64,
    /// Largest |true − setpoint| / setpoint.
    pub max_rel: f64,
    /// Mean (true − setpoint) / setpoint.
    pub mean_rel: f64,
    /// Largest |estimated − true| / true.
    pub estimate_max_rel: f64,
}

/// Tracking statistics of a run.
pub fn tracking(_p: &Prepared, o: &TwinOutcome) -> Tracking {
    let d = &o.drive;
    let mut last_change = f64::NEG_INFINITY;
    let mut prev = f64::NAN;
    let mut errs = Vec::new();
    let mut est_max: f64 = 0.0;
    for s in d {
        if (s.setpoint_rpm - prev).abs() > 0.01 * s.setpoint_rpm.abs().max(1.0) {
            last_change = s.t_s;
        }
        prev = s.setpoint_rpm;
        if s.setpoint_rpm > 5.0 && s.t_s - last_change >= 1.0 {
            errs.push((s.true_rpm - s.setpoint_rpm) / s.setpoint_rpm);
            if s.true_rpm > 1.0 {
                est_max = est_max.max(((s.estimated_rpm - s.true_rpm) / s.true_rpm).abs());
            }
        }
    }
    let n = errs.len();
    if n == 0 {
        return Tracking::default();
    }
    Tracking {
        samples: n,
        rms_rel: (errs.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt(),
        max_rel: errs.iter().fold(0.0f64, |m, e| m.max(e.abs())),
        mean_rel: errs.iter().sum::<f64>() / n as f64,
        estimate_max_rel: est_max,
    }
}

fn series(d: &[DriveSample], f: impl Fn(&DriveSample) -> f64) -> Vec<(f64, f64)> {
    // At most ~4000 points per series keeps the SVG light.
    let step = (d.len() / 4000).max(1);
    d.iter().step_by(step).map(|s| (s.t_s, f(s))).filter(|p| p.1.is_finite()).collect()
}

/// drive.svg (and drive.png): speeds, pressure and load torque over time.
fn drive_plot(o: &TwinOutcome, path: &Path) -> Result<()> {
    let d = &o.drive;
    let mut speed = Chart::new("Chain drive wheel speed", "time (s)", "rpm");
    speed.series.push(Series::new("setpoint (after the ramp)", SeriesKind::Line, series(d, |s| s.setpoint_rpm)));
    speed.series.push(Series::new("estimated (Hall sensor)", SeriesKind::Line, series(d, |s| s.estimated_rpm)));
    speed.series.push(Series::new("true", SeriesKind::Line, series(d, |s| s.true_rpm)));
    let mut pressure = Chart::new("Line pressure", "time (s)", "MPa");
    pressure.series.push(Series::new("pressure", SeriesKind::Line, series(d, |s| s.pressure_pa * 1e-6)));
    let mut torque = Chart::new("Load torque on the motor (bars' load + chain friction)", "time (s)", "N·m");
    torque.series.push(Series::new("load torque", SeriesKind::Line, series(d, |s| s.load_torque_nm)));
    let mut charts = vec![speed];
    if pressure.series[0].points.len() > 1 {
        charts.push(pressure);
    }
    charts.push(torque);
    for c in &mut charts {
        c.height = 300;
        c.x_range = Some((0.0, o.sim_time_s.max(1e-3)));
    }
    canetwin_plot::write_stack_svg(&charts, path)?;
    canetwin_plot::write_stack_png(&charts, &path.with_extension("png"))?;
    Ok(())
}

/// The extensions a simulated trial ran with, in its folder (`canetwin-overlay/1`).
pub const OVERLAY_FILE: &str = "overlay.toml";

/// Writes the trial folder (with [`OVERLAY_FILE`] when extensions were on), summary.json and drive.svg.
pub fn write_outputs(p: &Prepared, o: &TwinOutcome, out: &Path, threads: usize) -> Result<()> {
    let sha = sha256_hex(&p.twin.source.text);
    let trial = p.trial(o, &sha);
    trial.write(out)?;
    // What the twin had on, beside the trial (provenance; not a trial file, which readers leave alone):
    // `canetwin calibrate --box-ripple` reads it.
    let ext = &p.meter.config.extensions;
    if !ext.is_empty() {
        crate::output::write_atomic(&out.join(OVERLAY_FILE), ext.to_toml().as_bytes())?;
    }
    let rates = canetwin_meter::counter::Rates::from_counts(o.fills.iter().map(|e| e.count));
    let row = p.row_stats(o);
    let c = &p.twin.config;
    let m = &p.meter.config;
    let profile = p.profile.as_ref().map(|pr| {
        json!({
            "path": pr.path,
            "unit": pr.unit.to_string(),
            "rows": pr.t_s.len(),
            "duration_s": pr.duration_s(),
            "gap_threshold_s": pr.gap_threshold_s,
            "gaps": pr.gaps.len(),
            "gap_time_s": pr.gap_time_s(),
            "longest_gap_s": pr.gaps.iter().map(|g| g.duration_s()).fold(0.0, f64::max),
            "duplicate_times": pr.duplicate_times,
            "active_passes": pr.active_passes(),
            "active_time_s": pr.active_time_s(),
            "offset_s": c.profile.offset_s,
            "gaps_in_replay": pr.gaps.iter().filter(|g| g.to_s > c.profile.offset_s
                && g.from_s < c.profile.offset_s + (o.sim_time_s - c.twin.chain_start_s).max(0.0)).count(),
        })
    });
    let summary = json!({
        "angle_deg": m.chain.angle_deg,
        "billets": m.billets.count,
        "seed": m.simulation.seed,
        "fidelity": c.twin.fidelity,
        "mode": c.twin.mode,
        "bars_counted": rates.bars,
        "sq": rates.sq.value,
        "se": rates.se.value,
        "sm": rates.sm.value,
        "count_histogram": rates.histogram,
        "sq_ci95": [rates.sq.lo, rates.sq.hi],
        "sim_time_s": o.sim_time_s,
        "wall_time_s": o.wall_time_s,
        "real_time_factor": o.sim_time_s / o.wall_time_s,
        "sphere_steps_per_s": o.sphere_steps as f64 / o.wall_time_s,
        "steps": o.steps,
        "threads": threads,
        "interrupted": o.interrupted,
        "tracking": tracking(p, o),
        "torque_identity_max_err_nm": o.torque_identity_max_err_nm,
        "max_load_torque_nm": o.max_load_torque_nm,
        "max_pressure_pa": o.max_pressure_pa,
        "hall_edges": o.hall_s.len(),
        "row": row,
        "row_per_pass": p.row_stats_per_pass(o).iter().map(|((a, b), r)| json!({"from_s": a, "to_s": b, "row": r})).collect::<Vec<_>>(),
        "billets_in_flight_at_end": o.in_flight,
        "ground_distance_m": o.ground_distance_m,
        "pacing": o.pacing,
        "profile": profile,
        "config": p.twin.source.path,
        "config_sha256": sha,
        "meter_config": p.meter.source.path,
        "surrogate_calibrated_for_this_meter": if c.twin.fidelity == Fidelity::Surrogate {
            Some(p.surrogate_matches_meter()?)
        } else {
            None
        },
        "meter_config_sha256": sha256_hex(&p.meter.source.text),
        "version": env!("CARGO_PKG_VERSION"),
    });
    write_json(&out.join("summary.json"), &summary)?;
    drive_plot(o, &out.join("drive.svg"))?;
    Ok(())
}
