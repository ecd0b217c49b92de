//! `canetwin fill`: one seed-filling run (DEM), its summary, its simulated trial folder, its plot and,
//! optionally, VTK snapshots and recorded billet states for `canetwin analyze`.

use crate::output::{ensure_dir, write_atomic, write_json};
use crate::progress;
use anyhow::{Context, Result, bail};
use canetwin_dem::config::Source;
use canetwin_dem::math::Real;
use canetwin_meter::Device;
use canetwin_meter::config::{Loaded, ScenarioConfig, SeedFillingConfig};
use canetwin_meter::extensions::Extensions;
use canetwin_meter::filling::{FillHooks, FillOutcome, SeedFilling, chain_source};
use canetwin_plot::{Chart, Series, SeriesKind};
use canetwin_trial::{Trial, TrialKind, TrialMeta};
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `canetwin fill`.
#[derive(clap::Args, Clone)]
pub struct Args {
    /// Seed-filling configuration (TOML); default: the embedded config/seed_filling.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Chain angle θ from the horizontal (degrees, 90–135); overrides [chain] angle_deg.
    #[arg(long)]
    pub angle: Option<Real>,
    /// Billets generated into the box; overrides [billets] count.
    #[arg(long)]
    pub billets: Option<u32>,
    /// Random seed; overrides [simulation] seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Simulated time (s); overrides [simulation] end_time_s.
    #[arg(long = "end-time")]
    pub end_time: Option<Real>,
    /// Output folder: summary.json, trial.toml, fills.csv, fill.svg (and vtk/, states.csv).
    #[arg(long, default_value = "runs/fill")]
    pub out: PathBuf,
    /// Write VTK particle snapshots for ParaView every this many simulated seconds (vtk/).
    #[arg(long = "vtk")]
    pub vtk_every: Option<Real>,
    /// Record billet states every this many simulated seconds (states.csv) for `canetwin analyze`.
    #[arg(long = "record")]
    pub record_every: Option<Real>,
    /// Model extensions (spec/diagnosis.md) as a TOML overlay, laid over the configuration's
    /// [extensions] (what `canetwin diagnose` writes).
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Worker threads of the DEM; default: all cores.
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The configuration with the command-line overrides applied and checked.
pub fn load_config(
    path: Option<&Path>,
    angle: Option<Real>,
    billets: Option<u32>,
    seed: Option<u64>,
    end: Option<Real>,
) -> Result<Loaded<SeedFillingConfig>> {
    let mut l = match path {
        Some(p) => SeedFillingConfig::load(p)?,
        None => SeedFillingConfig::embedded(),
    };
    if let Some(a) = angle {
        if !(90.0..=135.0).contains(&a) {
            bail!("--angle must be in [90, 135] degrees (got {a})");
        }
        l.config.chain.angle_deg = a;
    }
    if let Some(b) = billets {
        l.config.billets.count = b;
    }
    if let Some(s) = seed {
        l.config.simulation.seed = s;
    }
    if let Some(e) = end {
        if !(e.is_finite() && e > 0.0) {
            bail!("--end-time must be > 0 s (got {e})");
        }
        l.config.simulation.end_time_s = e;
    }
    l.config.validate(&l.source)?;
    Ok(l)
}

/// The configuration with the overlay file at `path` (model extensions, `canetwin-overlay/1`) laid over its
/// `[extensions]` and checked against the device; unchanged without a path. Errors name the overlay file,
/// line and key.
pub fn apply_overlay(mut l: Loaded<SeedFillingConfig>, path: Option<&Path>) -> Result<Loaded<SeedFillingConfig>> {
    if let Some(p) = path {
        // What `Extensions::load` does, keeping the source for the checks against the device.
        let src = Source::read(p)?;
        let ext = Extensions::from_source(&src)?;
        l.config = l.config.with_overlay(&ext, &src)?;
    }
    Ok(l)
}

pub use canetwin_twin::setup::sha256_hex;

/// VTK snapshots: folder, interval (s), next time (s), next file number.
struct Vtk {
    dir: PathBuf,
    every: Real,
    next: Real,
    n: usize,
}

/// Progress, recorded states, VTK snapshots and Ctrl-C (`fill` and `sweep`).
struct Hooks {
    pb: indicatif::ProgressBar,
    states: Option<std::io::BufWriter<std::fs::File>>,
    vtk: Option<Vtk>,
    error: Option<anyhow::Error>,
    interrupted: bool,
    steps: u64,
    /// The run's start and the wall time (s since it) at which each whole second of simulated time was
    /// passed: the pacing of the run, from which `summary.json`'s window real-time factor comes.
    started: Instant,
    wall_at_second: Vec<Real>,
}

impl FillHooks for Hooks {
    fn progress(&mut self, t_s: Real, _end_s: Real, bars: usize) {
        self.pb.set_position((t_s * 10.0).round() as u64);
        self.pb.set_message(format!("{bars} bars"));
    }

    fn after_step(&mut self, world: &canetwin_dem::DemWorld) -> bool {
        self.steps += 1;
        while world.time() + 0.5 * world.params.time_step_s >= (self.wall_at_second.len() + 1) as Real {
            self.wall_at_second.push(self.started.elapsed().as_secs_f64());
        }
        if let Some(v) = self.vtk.as_mut()
            && self.error.is_none()
            && world.time() + 0.5 * world.params.time_step_s >= v.next
        {
            let text = canetwin_dem::io::vtk::spheres_polydata(world);
            if let Err(e) = write_atomic(&v.dir.join(format!("billets_{:05}.vtk", v.n)), text.as_bytes()) {
                self.error = Some(e);
            }
            v.n += 1;
            v.next += v.every;
        }
        if self.steps.is_multiple_of(256) && progress::interrupted() {
            self.interrupted = true;
        }
        self.error.is_none() && !self.interrupted
    }

    fn snapshot(&mut self, world: &canetwin_dem::DemWorld, _device: &Device) {
        if self.error.is_some() {
            return;
        }
        if let Some(w) = self.states.as_mut() {
            let t = world.time();
            let mut r = Ok(());
            for k in 0..world.body_count() {
                let s = world.body_state_at(k);
                // Total force: contact + gravity (zero for a billet carried at constant velocity).
                let (p, v, f) = (s.position, s.velocity, s.contact_force + world.gravity() * s.mass);
                r = writeln!(
                    w,
                    "{t:.6},{},{:.6},{:.6},{:.6},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5}",
                    s.id, p.x, p.y, p.z, v.x, v.y, v.z, f.x, f.y, f.z
                );
                if r.is_err() {
                    break;
                }
            }
            if let Err(e) = r {
                self.error = Some(anyhow::Error::new(e).context("cannot write states.csv"));
            }
        }
    }
}

/// What a finished (or interrupted) run reports.
pub struct RunReport {
    /// The outcome.
    pub outcome: FillOutcome,
    /// Wall time (s).
    pub wall_s: Real,
    /// Threads.
    pub threads: usize,
    /// Whether Ctrl-C stopped it early.
    pub interrupted: bool,
    /// Wall time (s from the start, the world's set-up included) at which simulated second k + 1 was
    /// passed, for k = 0, 1, …
    pub wall_at_second: Vec<Real>,
}

impl RunReport {
    /// The real-time factor over simulated time [`from_s`, `to_s`] (whole seconds), if the run passed
    /// `to_s`: simulated seconds per wall second in that stretch (the performance spec's t = 4–20 s
    /// window of `fill117`, the box still full).
    pub fn window_real_time_factor(&self, from_s: usize, to_s: usize) -> Option<Real> {
        let at = |s: usize| if s == 0 { Some(0.0) } else { self.wall_at_second.get(s - 1).copied() };
        let (a, b) = (at(from_s)?, at(to_s)?);
        (b > a).then(|| (to_s - from_s) as Real / (b - a))
    }
}

/// Runs one seed-filling simulation into `out` (summary.json, trial folder, fill.svg; VTK and states
/// if asked), inside a rayon pool of `threads`.
pub fn run_into(
    loaded: &Loaded<SeedFillingConfig>,
    out: &Path,
    threads: Option<usize>,
    vtk_every: Option<Real>,
    record_every: Option<Real>,
    quiet: bool,
) -> Result<RunReport> {
    let mut cfg = loaded.config.clone();
    if let Some(r) = record_every {
        if !(r.is_finite() && r > 0.0) {
            bail!("--record must be > 0 s (got {r})");
        }
        cfg.record.every_s = r;
    }
    let vtk_every = match vtk_every {
        Some(v) if !(v.is_finite() && v > 0.0) => bail!("--vtk must be > 0 s (got {v})"),
        v => v,
    };
    ensure_dir(out)?;
    let pool = progress::rayon_pool(threads)?;
    let threads = pool.current_num_threads();
    progress::install_stop_handler();
    let end = cfg.simulation.end_time_s;
    let pb = progress::bar((end * 10.0).round() as u64, quiet, &format!("fill {:.0}°", cfg.chain.angle_deg), "ds");
    let states_part = out.join("states.csv.part");
    let record_states = record_every.is_some();
    let states = if record_states {
        let f =
            std::fs::File::create(&states_part).with_context(|| format!("cannot create {}", states_part.display()))?;
        let mut w = std::io::BufWriter::new(f);
        writeln!(w, "t_s,id,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,fx_n,fy_n,fz_n")?;
        Some(w)
    } else {
        None
    };
    let vtk_dir = out.join("vtk");
    if vtk_every.is_some() {
        ensure_dir(&vtk_dir)?;
    }
    let t0 = Instant::now();
    type Ran = (FillOutcome, bool, Option<anyhow::Error>, Vec<Real>);
    let (outcome, interrupted, hooks_err, wall_at_second) = pool.install(|| -> Result<Ran> {
        let run = SeedFilling::new(&cfg)?;
        let mut chain = chain_source(&cfg);
        let vtk = vtk_every.map(|every| Vtk { dir: vtk_dir.clone(), every, next: 0.0, n: 0 });
        let mut hooks = Hooks {
            pb: pb.clone(),
            states,
            vtk,
            error: None,
            interrupted: false,
            steps: 0,
            started: t0,
            wall_at_second: Vec::new(),
        };
        let outcome = run.run(chain.as_mut(), &mut hooks);
        if let Some(w) = hooks.states.as_mut() {
            w.flush()?;
        }
        Ok((outcome, hooks.interrupted, hooks.error.take(), std::mem::take(&mut hooks.wall_at_second)))
    })?;
    pb.finish_and_clear();
    if let Some(e) = hooks_err {
        return Err(e);
    }
    if record_states {
        std::fs::rename(&states_part, out.join("states.csv")).context("cannot finish states.csv")?;
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let report = RunReport { outcome, wall_s, threads, interrupted, wall_at_second };
    write_outputs(loaded, &cfg, &report, out)?;
    Ok(report)
}

fn rate_json(r: &canetwin_meter::Rate) -> serde_json::Value {
    json!([r.lo, r.hi])
}

/// The summary.json of a run.
pub fn summary_json(loaded: &Loaded<SeedFillingConfig>, cfg: &SeedFillingConfig, r: &RunReport) -> serde_json::Value {
    let o = &r.outcome;
    let rates = &o.rates;
    json!({
        "angle_deg": cfg.chain.angle_deg,
        "billets": cfg.billets.count,
        "seed": cfg.simulation.seed,
        "bars_counted": rates.bars,
        "sq": rates.sq.value,
        "se": rates.se.value,
        "sm": rates.sm.value,
        "count_histogram": rates.histogram,
        "sim_time_s": o.sim_time_s,
        "wall_time_s": r.wall_s,
        "real_time_factor": o.sim_time_s / r.wall_s,
        "sphere_steps_per_s": o.sphere_steps as Real / r.wall_s,
        "sq_ci95": rate_json(&rates.sq),
        "se_ci95": rate_json(&rates.se),
        "sm_ci95": rate_json(&rates.sm),
        "count_histogram_bins": ["0", "1", "2", "3", "4+"],
        "window_closed_s": o.window_closed_s,
        "billets_generated": o.billets_generated,
        "billets_thrown": o.billets_thrown,
        "box_remaining_end": o.box_remaining_end,
        "time_step_s": o.time_step_s,
        "steps": o.steps,
        "threads": r.threads,
        "interrupted": r.interrupted,
        "chain_speed_mps": cfg.chain.speed_mps,
        "config": loaded.source.path,
        "config_sha256": sha256_hex(&loaded.source.text),
        "version": env!("CARGO_PKG_VERSION"),
        "extensions": cfg.extensions.active(),
        "real_time_factor_4_20_s": r.window_real_time_factor(4, 20),
        "wall_time_at_sim_second_s": r.wall_at_second,
    })
}

/// Writes summary.json, the trial (trial.toml, fills.csv) and fill.svg.
pub fn write_outputs(
    loaded: &Loaded<SeedFillingConfig>,
    cfg: &SeedFillingConfig,
    r: &RunReport,
    out: &Path,
) -> Result<()> {
    let o = &r.outcome;
    let c = &cfg.chain;
    let meta = TrialMeta {
        format: Default::default(),
        kind: TrialKind::Simulated,
        description: format!(
            "canetwin fill: DEM, {} deg, {} billets, seed {}",
            c.angle_deg, cfg.billets.count, cfg.simulation.seed
        ),
        device: canetwin_trial::Device {
            chain_angle_deg: c.angle_deg,
            rake_bars_on_chain: c.rake_bars,
            billets_loaded: Some(o.billets_loaded),
            sprocket_teeth: Some(c.sprocket_teeth),
            pitch_radius_m: Some(c.pitch_radius_m()),
            chain_pitch_m: Some(c.pitch_m),
            hall_magnets: None,
        },
        run: canetwin_trial::Run { setpoint_rpm: Some(c.paper_rpm()), chain_start_s: c.start_s, ..Default::default() },
        provenance: Some(canetwin_trial::Provenance {
            config: Some(loaded.source.path.clone()),
            config_sha256: Some(sha256_hex(&loaded.source.text)),
            seed: Some(cfg.simulation.seed),
            version: Some(env!("CARGO_PKG_VERSION").to_string()),
        }),
        repose: None,
    };
    let fills = canetwin_twin::setup::fill_rows(&o.events);
    let trial = Trial { meta, fills, hall: None, drive: None, profile: None, row: None };
    trial.write(out)?;
    write_json(&out.join("summary.json"), &summary_json(loaded, cfg, r))?;
    fill_plot(o, c.angle_deg, &out.join("fill.svg"))?;
    Ok(())
}

fn fill_plot(o: &FillOutcome, angle: Real, path: &Path) -> Result<()> {
    let pts: Vec<(f64, f64)> = o.events.iter().map(|e| (e.t_s, e.count as f64)).collect();
    let mut avg = Vec::new();
    for k in 0..pts.len() {
        let lo = k.saturating_sub(9);
        let m = pts[lo..=k].iter().map(|p| p.1).sum::<f64>() / (k - lo + 1) as f64;
        avg.push((pts[k].0, m));
    }
    let left: Vec<(f64, f64)> = o.box_series.iter().map(|&(t, n)| (t, n as f64 / 20.0)).collect();
    let mut chart =
        Chart::new(format!("Billets per rake bar at the counting line, {angle:.0}°"), "time (s)", "billets per bar");
    chart.series.push(Series::new("count per bar", SeriesKind::Points, pts));
    chart.series.push(Series::new("mean of the last 10 bars", SeriesKind::Line, avg));
    chart.series.push(Series::new("billets in the box / 20", SeriesKind::Line, left));
    chart.y_range = Some((0.0, o.events.iter().map(|e| e.count).max().unwrap_or(4).max(10) as f64 + 0.5));
    canetwin_plot::write_svg(&chart, path)?;
    Ok(())
}

/// Runs the verb.
pub fn run(a: Args) -> Result<()> {
    let loaded = load_config(a.config.as_deref(), a.angle, a.billets, a.seed, a.end_time)?;
    let loaded = apply_overlay(loaded, a.overlay.as_deref())?;
    let r = run_into(&loaded, &a.out, a.threads, a.vtk_every, a.record_every, a.quiet)?;
    let rates = &r.outcome.rates;
    println!(
        "fill {:.0}°, seed {}: {} bars counted, Sq {:.3} [{:.3}, {:.3}], Se {:.3}, Sm {:.3}; histogram 0/1/2/3/4+ = {:?}",
        loaded.config.chain.angle_deg,
        loaded.config.simulation.seed,
        rates.bars,
        rates.sq.value,
        rates.sq.lo,
        rates.sq.hi,
        rates.se.value,
        rates.sm.value,
        rates.histogram
    );
    println!(
        "{:.1} s simulated in {:.1} s on {} threads: real-time factor {:.2}; results in {}",
        r.outcome.sim_time_s,
        r.wall_s,
        r.threads,
        r.outcome.sim_time_s / r.wall_s,
        a.out.display()
    );
    if r.interrupted {
        bail!("interrupted at t = {:.2} s; what was computed is in {}", r.outcome.sim_time_s, a.out.display());
    }
    Ok(())
}
