//! `canetwin calibrate`: a designed set of DEM seed-filling runs (chain angles × chain speeds × seeds, in
//! parallel), the surrogate fill model fitted to their fill events, and its held-out validation.

use crate::fill::{load_config, run_into, sha256_hex};
use crate::output::{ensure_dir, write_atomic, write_json};
use crate::progress;
use anyhow::{Context, Result, bail};
use canetwin_meter::bar_phase::{BarPhaseLoad, PhasePoint, PhaseSample};
use canetwin_meter::carried_load::{LoadInputs, LoadSample, carried_counts};
use canetwin_meter::config::SeedFillingConfig;
use canetwin_meter::stats::{chi_square_sf, cluster_ratio_se, rao_scott_factor, sample_sd};
use canetwin_meter::surrogate::{
    AngleFluctuation, BarForceModel, CALIBRATED_FEATURES, CALIBRATED_ZERO_FEATURES, CATEGORIES, DesignPoint, FORMAT,
    FedLatch, FillInputs, FillModel, FitReport, LoadFluctuation, SurrogateFile,
};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Arguments of `canetwin calibrate`.
#[derive(clap::Args)]
pub struct Args {
    /// Seed-filling configuration of the DEM runs; default: the embedded config/seed_filling.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The calibrated surrogate file to write (TOML).
    #[arg(long, default_value = "runs/calibrate/surrogate.toml")]
    out: PathBuf,
    /// Chain angles of the design (degrees).
    #[arg(long, value_delimiter = ',', default_value = "97,107,117,127")]
    angles: Vec<f64>,
    /// Chain speeds of the design (drive-wheel rpm; chain speed = rpm/60 · teeth · pitch).
    #[arg(long, value_delimiter = ',', default_value = "60,90,120")]
    rpm: Vec<f64>,
    /// Seeds per design point (seed k = first seed + k).
    #[arg(long, default_value_t = 2)]
    repeats: u32,
    /// Feed levels of the fed design points (billets; a feed tops the box up to the level, as in the field):
    /// each angle at `--feed-rpm` with `--repeats` seeds, for `--fed-end-time`. `--feed-levels none`: no
    /// fed runs (the fed terms are then not fitted).
    #[arg(long = "feed-levels", value_delimiter = ',', default_value = "60,120", value_parser = feed_level)]
    feed_levels: Vec<Option<u32>>,
    /// Drive-wheel speed of the fed design points (rpm).
    #[arg(long = "feed-rpm", default_value_t = 90.0)]
    feed_rpm: f64,
    /// Simulated time of a fed run (s); a fed box never empties, so its runs stop here.
    #[arg(long = "fed-end-time", default_value_t = 40.0)]
    fed_end_time: f64,
    /// Features of the count model (for model selection on held-out runs); default: the calibrated set
    /// (`CALIBRATED_FEATURES` in crates/meter/src/surrogate.rs; the `fed*` ones only with fed runs).
    #[arg(long, value_delimiter = ',')]
    features: Vec<String>,
    /// Features of the empty-bar hurdle; default: `CALIBRATED_ZERO_FEATURES`; `none`: no hurdle.
    #[arg(long = "hurdle-features", value_delimiter = ',')]
    hurdle_features: Vec<String>,
    /// First seed (default 1000: apart from the seeds other runs use).
    #[arg(long, default_value_t = 1000)]
    seed: u64,
    /// Runs at a time (each gets cores / jobs threads); default: the number of cores.
    #[arg(long)]
    jobs: Option<usize>,
    /// Billets per run; overrides [billets] count (smaller designs for tests).
    #[arg(long)]
    billets: Option<u32>,
    /// Simulated time per run (s); overrides [simulation] end_time_s (runs stop when the box is empty).
    #[arg(long = "end-time")]
    end_time: Option<f64>,
    /// Folder for the runs' trial folders.
    #[arg(long = "runs-dir", default_value = "runs/calibrate/runs")]
    runs_dir: PathBuf,
    /// Only validate an existing surrogate file (`--out`) against `--validate` folders; no DEM runs.
    #[arg(long = "validate-only")]
    validate_only: bool,
    /// Held-out DEM runs to validate against: trial folders, or folders whose `runs/` (or any
    /// subfolder) holds trial folders; grouped by chain angle and speed.
    #[arg(long)]
    validate: Vec<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Calibrate the effects of the fill-related model extensions (`[extensions.*]`) into the surrogate file
    /// `--out`, which must already hold the base model: DEM runs with each extension on at
    /// `--extension-angles`, 90 rpm, `--extension-seeds` seeds from `--seed`, the base model held fixed.
    #[arg(long)]
    extensions: bool,
    /// Chain angles of the extension runs (degrees).
    #[arg(long = "extension-angles", value_delimiter = ',', default_value = "107,127")]
    extension_angles: Vec<f64>,
    /// Seeds per extension and angle.
    #[arg(long = "extension-seeds", default_value_t = 2)]
    extension_seeds: u32,
    /// Box of the extension runs: a feed tops it up to this many billets for `--fed-end-time` (a fed box
    /// rarely jams, so a jam's empty bars do not pass for the extension's effect); `none`: draining boxes,
    /// each run until the counting window closes (the design before this option).
    #[arg(long = "extension-feed-level", default_value = "80", value_parser = feed_level)]
    // Fully qualified so that clap takes the parser's `Option` as the value, not as an optional flag.
    extension_feed_level: std::option::Option<u32>,
    /// Calibrate the load ripple of a shaken box into the surrogate file `--out` (its
    /// `[extensions.box_vibration]`) from these trial folders of the DEM twin (`tools/box-ripple/run.sh`):
    /// each one's pressure line at the box's frequency, the box vibration read from the `overlay.toml` the
    /// twin wrote in it (the folders without one are reported, not fitted). No DEM runs.
    #[arg(long = "box-ripple", value_name = "TRIAL_DIR", num_args = 1..)]
    box_ripple: Vec<PathBuf>,
    /// Calibrate the billets' angle of repose into the surrogate file `--out` (its `[repose]`) from these
    /// output folders of `canetwin repose` (`tools/repose-design/run.sh`): each one's `summary.json` angle
    /// (the slice method) and the extensions in its `overlay.toml` (none: the baseline billets). No DEM runs.
    #[arg(long, value_name = "REPOSE_DIR", num_args = 1..)]
    repose: Vec<PathBuf>,
}

/// `--feed-levels` values: a level of at least 1 billet, or `none`.
fn feed_level(s: &str) -> std::result::Result<Option<u32>, String> {
    if s.trim() == "none" {
        return Ok(None);
    }
    match s.trim().parse::<u32>() {
        Ok(v) if v >= 1 => Ok(Some(v)),
        _ => Err(format!("`{s}` is not a feed level (billets, at least 1) or `none`")),
    }
}

/// A run's bars with their inputs, its load samples (billets in the box, mean bar force (N)) and its load
/// by chain phase.
type RunData = (Vec<(FillInputs, u32)>, Vec<(f64, f64)>, Vec<PhaseSample>, Vec<(f64, u32)>);

/// The bars' load samples of a calibration run (billets in the box, mean force (N) over 0.1 s, while the
/// chain runs), written beside its trial folder so that the run can be reused.
const BAR_FORCE_CSV: &str = "bar_force.csv";

/// The bars' load by chain phase of a calibration run ([`PhaseSample`]s: bin along the chain, billets in the
/// box, mean force (N)), written beside its trial folder as [`BAR_FORCE_CSV`] is.
const BAR_PHASE_CSV: &str = "bar_phase.csv";

/// Fewest billets in the box for a phase sample to enter the periodic load's fit: a nearly empty box has
/// no bed for the bars to enter.
const PHASE_MIN_BOX: u32 = 20;

/// Writes a run's phase samples as [`BAR_PHASE_CSV`] in its folder `dir`.
pub fn write_phase_csv(dir: &Path, samples: &[PhaseSample]) -> Result<()> {
    let mut csv = String::from("bin,box_remaining,bar_force_n\n");
    for p in samples {
        csv.push_str(&format!("{},{},{}\n", p.bin, p.box_remaining, p.force_n));
    }
    write_atomic(&dir.join(BAR_PHASE_CSV), csv.as_bytes())
}

/// The samples of a [`BAR_PHASE_CSV`] text, `path` naming it in errors.
fn parse_phase_csv(path: &Path, text: &str) -> Result<Vec<PhaseSample>> {
    let mut lines = text.lines();
    if lines.next().map(str::trim) != Some("bin,box_remaining,bar_force_n") {
        bail!("{}:1: the header is not `bin,box_remaining,bar_force_n`", path.display());
    }
    let mut out = Vec::new();
    for (k, line) in lines.enumerate() {
        let mut it = line.split(',');
        let bad = || anyhow::anyhow!("{}:{}: not `bin,box_remaining,bar_force_n`", path.display(), k + 2);
        let bin = it.next().and_then(|x| x.trim().parse::<i64>().ok()).ok_or_else(bad)?;
        let box_remaining = it.next().and_then(|x| x.trim().parse::<u32>().ok()).ok_or_else(bad)?;
        let force_n = it.next().and_then(|x| x.trim().parse::<f64>().ok()).filter(|f| f.is_finite()).ok_or_else(bad)?;
        if it.next().is_some() || out.last().is_some_and(|p: &PhaseSample| p.bin >= bin) {
            return Err(bad());
        }
        out.push(PhaseSample { bin, box_remaining, force_n });
    }
    Ok(out)
}

/// A finished calibration run in `dir` for this design point (its trial reads back, same angle, chain
/// speed and seed): its bars and load samples, so that an interrupted or extended calibration does not
/// run it again. `None` when it has to be run.
fn reuse(dir: &Path, angle: f64, rpm: f64, seed: u64, cfg: &SeedFillingConfig) -> Result<Option<RunData>> {
    let fed = FedLatch::of(&cfg.feed);
    let Ok(t) = canetwin_trial::Trial::read(dir) else { return Ok(None) };
    let same_seed = t.meta.provenance.as_ref().and_then(|p| p.seed) == Some(seed);
    let same_speed = t.fills.iter().all(|f| f.chain_speed_mps.is_some_and(|v| (rpm_of(cfg, v) - rpm).abs() < 1e-6));
    if t.meta.device.chain_angle_deg != angle || !same_seed || !same_speed || t.fills.is_empty() {
        return Ok(None);
    }
    let data = run_data(angle, rpm, fed, t.fills.iter().map(|f| (f.count, f.box_remaining.unwrap_or(0))));
    let mut force = Vec::new();
    if let Ok(text) = std::fs::read_to_string(dir.join(BAR_FORCE_CSV)) {
        for (k, line) in text.lines().enumerate().skip(1) {
            let mut it = line.split(',').map(str::parse::<f64>);
            match (it.next(), it.next()) {
                (Some(Ok(n)), Some(Ok(f))) => force.push((n, f)),
                _ => bail!("{}:{}: not `box_remaining,bar_force_n`", dir.join(BAR_FORCE_CSV).display(), k + 1),
            }
        }
    }
    let phase_path = dir.join(BAR_PHASE_CSV);
    let phase = match std::fs::read_to_string(&phase_path) {
        Ok(text) => parse_phase_csv(&phase_path, &text)?,
        Err(_) => Vec::new(),
    };
    let bars = t.fills.iter().map(|f| (f.t_s, f.count)).collect();
    Ok(Some((data, force, phase, bars)))
}

/// One bar of a run, with what the model conditions on (`fed`: the run's feed).
fn run_data(angle: f64, rpm: f64, mut fed: FedLatch, rows: impl Iterator<Item = (u32, u32)>) -> Vec<(FillInputs, u32)> {
    let mut prev = None;
    rows.map(|(count, box_remaining)| {
        let n = box_remaining as f64;
        let x = FillInputs { angle_deg: angle, rpm, box_remaining: n, prev_count: prev, fed: fed.update(n) };
        prev = Some(count);
        (x, count)
    })
    .collect()
}

/// The configuration of one design run: `base` at chain angle `angle` (degrees), drive-wheel speed `rpm`
/// and `seed`, stopping when the counting window closes.
pub fn design_run(
    base: &canetwin_meter::config::Loaded<SeedFillingConfig>,
    angle: f64,
    rpm: f64,
    seed: u64,
) -> canetwin_meter::config::Loaded<SeedFillingConfig> {
    let mut l = base.clone();
    let c = &mut l.config;
    c.chain.angle_deg = angle;
    c.chain.speed_mps = rpm / 60.0 * c.chain.sprocket_teeth as f64 * c.chain.pitch_m;
    c.simulation.seed = seed;
    c.counting.stop_at_window_end = true;
    l
}

/// A fed design run: [`design_run`] with a feed topping the box up to `level` billets (at up to 15
/// billets/s, which keeps up with the bars, as the diagnosis's fed runs) for `end_s` of simulated time.
pub fn fed_design_run(
    base: &canetwin_meter::config::Loaded<SeedFillingConfig>,
    angle: f64,
    rpm: f64,
    seed: u64,
    level: u32,
    end_s: f64,
) -> canetwin_meter::config::Loaded<SeedFillingConfig> {
    let mut l = design_run(base, angle, rpm, seed);
    let c = &mut l.config;
    c.feed.mode = canetwin_meter::config::FeedMode::Level;
    c.feed.level = level;
    c.feed.rate_per_s = c.feed.rate_per_s.max(15.0);
    c.simulation.end_time_s = end_s;
    l
}

/// One calibration run's result: (angle (degrees), rpm, seed, feed level), its bars, its 0.1-s load
/// samples (billets in the box, force (N)), whether it was reused, its load by chain phase, and its
/// counted bars' (time (s), count).
type RunResult =
    ((f64, f64, u64, Option<u32>), Vec<(FillInputs, u32)>, Vec<(f64, f64)>, bool, Vec<PhaseSample>, Vec<(f64, u32)>);

/// The time (s) of a run's `k`-th load sample in `bar_force.csv`: the samples are the 0.1-s means from
/// one second after the chain's start (`chain_start_s`), so the k-th one is centred 0.1 (k + ½) s after
/// that, within half a window (the file has no time column; whether the first window ends a step
/// before or after that second is a rounding of the step times).
fn load_sample_time(chain_start_s: f64, k: usize) -> f64 {
    chain_start_s + 1.0 + canetwin_meter::filling::SERIES_EVERY_S * (k as f64 + 0.5)
}

/// A run's load samples with what the carried-load model conditions on (`fed`: each sample's feed,
/// `bars`: the counted bars over which the carried count is averaged); the samples before the first
/// counted bar are left out.
fn load_samples(r: &RunResult, fed: &[bool], chain_start_s: f64, bars: usize) -> Vec<LoadSample> {
    let ((angle, rpm, ..), _, force, _, _, counted) = r;
    let times: Vec<f64> = (0..force.len()).map(|k| load_sample_time(chain_start_s, k)).collect();
    let carried = carried_counts(counted, &times, bars);
    force
        .iter()
        .zip(fed)
        .zip(carried)
        .filter_map(|((&(n, f), &fed), c)| {
            let inputs =
                LoadInputs { angle_deg: *angle, rpm: *rpm, box_remaining: n, fed, carried: c?, mass_ratio: 1.0 };
            Some(LoadSample { inputs, force_n: f })
        })
        .collect()
}

/// Refits the load's fluctuation, pooled and at each angle, to the runs that recorded their load by chain
/// phase, about the mean load times its periodic part: the 0.1-s means alone cannot tell the bars'
/// passing (4.1 Hz at 90 rpm, which decorrelates within a window or two) from white noise, so a
/// fluctuation fitted to them counts the periodic part twice once the model has it. The phase samples'
/// residuals are averaged over the bins nearest [`SERIES_EVERY_S`] at each run's speed (within a few per
/// cent of it) for the slow part, fitted as before; the white part is the median over the runs of
/// [`white_intensity`](canetwin_meter::bar_phase::white_intensity), the spectrum's floor between the
/// bars' lines. Angles without such runs keep the fit from the 0.1-s means.
///
/// [`SERIES_EVERY_S`]: canetwin_meter::filling::SERIES_EVERY_S
fn refit_fluctuation(
    bar_force: &mut BarForceModel,
    results: &[RunResult],
    angles: &[f64],
    base: &canetwin_meter::config::Loaded<SeedFillingConfig>,
) {
    let window = canetwin_meter::filling::SERIES_EVERY_S;
    let c = &base.config.chain;
    let spacing = c.pitch_m * c.links as f64 / c.rake_bars as f64;
    // (angle, residual windows, white intensities of the runs)
    let mut by_angle: Vec<(f64, Vec<Vec<f64>>, Vec<f64>)> =
        angles.iter().map(|&a| (a, Vec::new(), Vec::new())).collect();
    // The mean load as fitted (the loop below refits only the fluctuation).
    let model = &bar_force.clone();
    for r in results.iter().filter(|r| !r.4.is_empty()) {
        let ((angle, rpm, _, level), _, _, _, samples, counted) = r;
        let Some(profile) = model.phase_at(*angle, *rpm) else { continue };
        let speed = rpm / 60.0 * c.sprocket_teeth as f64 * c.pitch_m;
        let bin_s = spacing / canetwin_meter::bar_phase::PHASE_BINS as f64 / speed;
        let bins = ((window / bin_s).round() as usize).max(1);
        // A bin's time (s): the chain runs at one speed from its start, where the sampling begins (the
        // first whole bin is the second entered).
        let first = samples[0].bin;
        let time_of = move |bin: i64| c.start_s + ((bin - first) as f64 + 1.5) * bin_s;
        let mean_of = || {
            let mut latch = level.map_or(FedLatch::OFF, |v| FedLatch::level(v as f64));
            move |p: &PhaseSample| {
                let n = f64::from(p.box_remaining);
                let fed = latch.update(n);
                if p.box_remaining == 0 {
                    return 0.0;
                }
                let carried = carried_counts(counted, &[time_of(p.bin)], model.carried_bars)[0];
                // Before the first counted bar, the level's surface; `mean_n` falls back to it too in a
                // model without the carried load.
                match carried {
                    Some(carried) => {
                        let x = LoadInputs {
                            angle_deg: *angle,
                            rpm: *rpm,
                            box_remaining: n,
                            fed,
                            carried,
                            mass_ratio: 1.0,
                        };
                        model.mean_n(&x)
                    }
                    _ => model.force_fed_n(n, *angle, fed),
                }
            }
        };
        let series = canetwin_meter::bar_phase::residual_windows(samples, &profile, mean_of(), bins);
        let white = canetwin_meter::bar_phase::white_intensity(samples, &profile, mean_of(), bin_s);
        if let Some(slot) = by_angle.iter_mut().find(|x| x.0 == *angle) {
            slot.1.extend(series);
            slot.2.extend(white);
        }
    }
    let all: Vec<Vec<f64>> = by_angle.iter().flat_map(|x| x.1.iter().cloned()).collect();
    if all.is_empty() {
        return;
    }
    // The white part from the bins (the median over runs: a jammed run's is far off), the slow part
    // from the windows.
    let with_white = |mut f: LoadFluctuation, q: &[f64]| {
        if !q.is_empty() {
            f.white_n2_s = canetwin_meter::stats::median(q);
        }
        f
    };
    let all_q: Vec<f64> = by_angle.iter().flat_map(|x| x.2.iter().copied()).collect();
    bar_force.fluctuation = with_white(LoadFluctuation::fit(&all, window), &all_q);
    for (angle, series, q) in by_angle.into_iter().filter(|x| !x.1.is_empty()) {
        let fluctuation = with_white(LoadFluctuation::fit(&series, window), &q);
        match bar_force.fluctuation_by_angle.iter_mut().find(|f| f.angle_deg == angle) {
            Some(f) => f.fluctuation = fluctuation,
            None => bar_force.fluctuation_by_angle.push(AngleFluctuation { angle_deg: angle, fluctuation }),
        }
    }
    bar_force.fluctuation_by_angle.sort_by(|a, b| a.angle_deg.total_cmp(&b.angle_deg));
}

/// [`design_run`], or with `level` [`fed_design_run`] for `fed_end_s` (s), and the part of its run
/// folder's name that says so (`_feed<level>`, or empty for a draining box).
pub fn design_run_at(
    base: &canetwin_meter::config::Loaded<SeedFillingConfig>,
    angle: f64,
    rpm: f64,
    seed: u64,
    level: Option<u32>,
    fed_end_s: f64,
) -> (canetwin_meter::config::Loaded<SeedFillingConfig>, String) {
    match level {
        None => (design_run(base, angle, rpm, seed), String::new()),
        Some(v) => (fed_design_run(base, angle, rpm, seed, v, fed_end_s), format!("_feed{v}")),
    }
}

/// Drive-wheel rpm of a chain speed (m/s).
fn rpm_of(cfg: &SeedFillingConfig, speed_mps: f64) -> f64 {
    speed_mps * 60.0 / (cfg.chain.sprocket_teeth as f64 * cfg.chain.pitch_m)
}

/// Runs the verb.
pub fn run(a: Args) -> Result<()> {
    let base = load_config(a.config.as_deref(), None, a.billets, Some(a.seed), a.end_time)?;
    if !(a.fed_end_time.is_finite() && a.fed_end_time > base.config.chain.start_s) {
        bail!("--fed-end-time: {} s is not after the chain's start ({} s)", a.fed_end_time, base.config.chain.start_s);
    }
    if !a.box_ripple.is_empty() {
        return crate::calibrate_ext::calibrate_box_ripple(&a.out, &a.box_ripple);
    }
    if !a.repose.is_empty() {
        return crate::calibrate_ext::calibrate_repose(&a.out, &a.repose, base.config.billets.length_m);
    }
    if a.extensions {
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        return crate::calibrate_ext::calibrate_extensions(
            &base,
            &a.out,
            &a.runs_dir.join("extensions"),
            &crate::calibrate_ext::ExtensionDesign {
                angles: &a.extension_angles,
                seeds: a.extension_seeds,
                seed0: a.seed,
                feed_level: a.extension_feed_level,
                fed_end_s: a.fed_end_time,
            },
            a.jobs.unwrap_or(cores).max(1),
            a.quiet,
        );
    }
    if a.validate_only && a.validate.is_empty() {
        bail!("--validate-only needs trial folders to validate against (--validate DIR...)");
    }
    if !a.validate_only {
        calibrate(&a, &base)?;
    }
    if !a.validate.is_empty() {
        let text = std::fs::read_to_string(&a.out).with_context(|| format!("cannot read {}", a.out.display()))?;
        let file = SurrogateFile::parse(&a.out.display().to_string(), &text).map_err(anyhow::Error::msg)?;
        let report = validate(&file, &base.config, &a.validate)?;
        let path = a.out.with_extension("validation.json");
        write_json(&path, &report)?;
        println!("{}", validation_table(&report));
        println!("validation written to {}", path.display());
    }
    Ok(())
}

fn calibrate(a: &Args, base: &canetwin_meter::config::Loaded<SeedFillingConfig>) -> Result<()> {
    if a.angles.is_empty() || a.rpm.is_empty() || a.repeats == 0 {
        bail!("the design needs at least one angle, one speed and one repeat");
    }
    for &ang in &a.angles {
        if !(90.0..=135.0).contains(&ang) {
            bail!("--angles: {ang} is outside [90, 135] degrees");
        }
    }
    for &r in &a.rpm {
        if !(r.is_finite() && r > 0.0 && r <= 300.0) {
            bail!("--rpm: {r} is outside (0, 300]");
        }
    }
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let jobs = a.jobs.unwrap_or(cores).max(1);
    let threads = (cores / jobs).max(1);
    if !(a.feed_rpm.is_finite() && a.feed_rpm > 0.0 && a.feed_rpm <= 300.0) {
        bail!("--feed-rpm: {} is outside (0, 300]", a.feed_rpm);
    }
    // (angle, rpm, seed, feed level)
    let mut work = Vec::new();
    for &angle in &a.angles {
        for &rpm in &a.rpm {
            for k in 0..a.repeats {
                work.push((angle, rpm, a.seed + k as u64, None));
            }
        }
    }
    for &level in a.feed_levels.iter().flatten() {
        for &angle in &a.angles {
            for k in 0..a.repeats {
                work.push((angle, a.feed_rpm, a.seed + k as u64, Some(level)));
            }
        }
    }
    ensure_dir(&a.runs_dir)?;
    progress::install_stop_handler();
    let pb = progress::bar(work.len() as u64, a.quiet, "calibrate", "runs");
    let t0 = std::time::Instant::now();
    let results = crate::pool::run_parallel(work.clone(), jobs, &pb, |(angle, rpm, seed, level)| {
        let (l, feed) = design_run_at(base, angle, rpm, seed, level, a.fed_end_time);
        let dir = a.runs_dir.join(format!("{angle}deg_{rpm}rpm{feed}_s{seed}"));
        if let Some(reused) = reuse(&dir, angle, rpm, seed, &l.config)? {
            return Ok(Some(((angle, rpm, seed, level), reused.0, reused.1, true, reused.2, reused.3)));
        }
        let r = run_into(&l, &dir, Some(threads), None, None, true).map_err(|e| {
            let fed = level.map_or(String::new(), |v| format!(", fed to {v}"));
            e.context(format!("run {angle} deg, {rpm} rpm, seed {seed}{fed}"))
        })?;
        if r.interrupted {
            return Ok(None);
        }
        let start = l.config.chain.start_s + 1.0;
        let force: Vec<(f64, f64)> = r
            .outcome
            .bar_force_series
            .iter()
            .filter(|(t, n, _)| *t > start && *n > 0)
            .map(|&(_, n, f)| (n as f64, f))
            .collect();
        let mut csv = String::from("box_remaining,bar_force_n\n");
        for (n, f) in &force {
            csv.push_str(&format!("{n},{f}\n"));
        }
        write_atomic(&dir.join(BAR_FORCE_CSV), csv.as_bytes())?;
        let phase = r.outcome.bar_phase_samples.clone();
        write_phase_csv(&dir, &phase)?;
        let fed = FedLatch::of(&l.config.feed);
        let data = run_data(angle, rpm, fed, r.outcome.events.iter().map(|e| (e.count, e.box_remaining)));
        let counted = r.outcome.events.iter().map(|e| (e.t_s, e.count)).collect();
        Ok(Some(((angle, rpm, seed, level), data, force, false, phase, counted)))
    })?;
    pb.finish_and_clear();
    if progress::interrupted() {
        bail!("interrupted: {} of {} calibration runs finished; nothing written", results.len(), work.len());
    }
    let mut results = results;
    results.sort_by(|x, y| {
        (x.0.3.is_some(), x.0.3)
            .cmp(&(y.0.3.is_some(), y.0.3))
            .then(x.0.0.total_cmp(&y.0.0))
            .then(x.0.1.total_cmp(&y.0.1))
            .then(x.0.2.cmp(&y.0.2))
    });
    let data: Vec<(FillInputs, u32)> = results.iter().flat_map(|r| r.1.iter().copied()).collect();
    let force: Vec<(f64, f64)> = results.iter().flat_map(|r| r.2.iter().copied()).collect();
    if force.is_empty() {
        bail!("no run has the bars' load (bar_force.csv): run at least one design point afresh");
    }
    // The fed terms only with fed bars in the data (a column of zeros has no coefficient).
    let any_fed = data.iter().any(|(x, _)| x.fed);
    let chosen = |given: &[String], default: &[&'static str]| -> Vec<String> {
        let v: Vec<String> =
            if given.is_empty() { default.iter().map(|f| f.to_string()).collect() } else { given.to_vec() };
        v.into_iter().filter(|f| f != "none" && (any_fed || !f.starts_with("fed"))).collect()
    };
    let features = chosen(&a.features, &CALIBRATED_FEATURES);
    let zero_features = chosen(&a.hurdle_features, &CALIBRATED_ZERO_FEATURES);
    let features: Vec<&str> = features.iter().map(String::as_str).collect();
    let zero_features: Vec<&str> = zero_features.iter().map(String::as_str).collect();
    let (model, iterations) =
        FillModel::fit_with_hurdle(&features, &zero_features, &data).map_err(anyhow::Error::msg)?;
    let without: Vec<&str> = features.iter().copied().filter(|f| !f.starts_with("prev")).collect();
    let zero_without: Vec<&str> = zero_features.iter().copied().filter(|f| !f.contains("prev")).collect();
    let (m0, _) = FillModel::fit_with_hurdle(&without, &zero_without, &data).map_err(anyhow::Error::msg)?;
    let tail: Vec<f64> = data.iter().filter(|d| d.1 >= 4).map(|d| (d.1 - 4) as f64).collect();
    let tail_mean = if tail.is_empty() { 0.0 } else { tail.iter().sum::<f64>() / tail.len() as f64 };
    // The load's mean by box level, draining and fed (a fed run's samples from its feed's start on), and
    // its fluctuation about that mean from each run's own series.
    let fed_flags: Vec<Vec<bool>> = results
        .iter()
        .map(|r| {
            let mut latch = r.0.3.map_or(FedLatch::OFF, |v| FedLatch::level(v as f64));
            r.2.iter().map(|&(n, _)| latch.update(n)).collect()
        })
        .collect();
    let split = |want: bool| -> Vec<(f64, f64, f64)> {
        let mut v = Vec::new();
        for (r, fl) in results.iter().zip(&fed_flags) {
            v.extend(r.2.iter().zip(fl).filter(|x| *x.1 == want).map(|(&(n, f), _)| (n, r.0.0, f)));
        }
        v
    };
    let mut bar_force = BarForceModel::fit_with_fed(&split(false), &split(true));
    // The mean load in what the bars carry, and the residuals about it (from each run's first counted bar).
    let start = base.config.chain.start_s;
    let bars = base.config.chain.rake_bars as usize;
    let samples: Vec<Vec<LoadSample>> =
        results.iter().zip(&fed_flags).map(|(r, fl)| load_samples(r, fl, start, bars)).collect();
    let all: Vec<LoadSample> = samples.iter().flatten().copied().collect();
    bar_force.carried = canetwin_meter::carried_load::fit(&all);
    bar_force.carried_bars = if bar_force.carried.is_empty() { 0 } else { bars };
    let residuals: Vec<Vec<f64>> =
        samples.iter().map(|v| v.iter().map(|s| s.force_n - bar_force.mean_n(&s.inputs)).collect()).collect();
    let window = canetwin_meter::filling::SERIES_EVERY_S;
    bar_force.fluctuation = LoadFluctuation::fit(&residuals, window);
    let mut angles: Vec<f64> = results.iter().map(|r| r.0.0).collect();
    angles.sort_by(f64::total_cmp);
    angles.dedup();
    if angles.len() > 1 {
        for &angle in &angles {
            let at: Vec<Vec<f64>> =
                results.iter().zip(&residuals).filter(|(r, _)| r.0.0 == angle).map(|(_, v)| v.clone()).collect();
            let fluctuation = LoadFluctuation::fit(&at, window);
            bar_force.fluctuation_by_angle.push(AngleFluctuation { angle_deg: angle, fluctuation });
        }
    }
    // The load's periodic part at each angle and speed (draining and fed runs together), from the runs
    // that recorded it (runs older than it have none), while the box holds at least PHASE_MIN_BOX
    // billets.
    let mut speeds: Vec<f64> = results.iter().map(|r| r.0.1).collect();
    speeds.sort_by(f64::total_cmp);
    speeds.dedup();
    for &rpm in &speeds {
        for &angle in &angles {
            let runs: Vec<Vec<PhaseSample>> = results
                .iter()
                .filter(|r| r.0.0 == angle && r.0.1 == rpm && !r.4.is_empty())
                .map(|r| r.4.clone())
                .collect();
            if let Some(phase) = BarPhaseLoad::fit(&runs, PHASE_MIN_BOX) {
                bar_force.phase_by_design.push(PhasePoint { angle_deg: angle, rpm, phase });
            }
        }
    }
    if !bar_force.phase_by_design.is_empty() {
        refit_fluctuation(&mut bar_force, &results, &angles, base);
    }
    let mut design: Vec<DesignPoint> = Vec::new();
    for r in &results {
        let (angle, rpm, seed, feed_level) = r.0;
        match design.iter_mut().find(|d| d.angle_deg == angle && d.rpm == rpm && d.feed_level == feed_level) {
            Some(d) => {
                d.seeds.push(seed);
                d.bars += r.1.len();
            }
            None => design.push(DesignPoint { angle_deg: angle, rpm, seeds: vec![seed], bars: r.1.len(), feed_level }),
        }
    }
    let file = SurrogateFile {
        format: FORMAT.into(),
        config_sha256: sha256_hex(&base.source.text),
        version: env!("CARGO_PKG_VERSION").into(),
        billets: base.config.billets.count,
        tail_mean,
        fit: FitReport {
            bars: data.len(),
            log_likelihood: model.log_likelihood(&data),
            log_likelihood_without_prev: m0.log_likelihood(&data),
            iterations,
        },
        model,
        bar_force,
        design,
        extensions: Default::default(),
        repose: None,
    };
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        ensure_dir(dir)?;
    }
    let header = format!(
        "# canetwin surrogate fill model, calibrated by `canetwin calibrate` from {} DEM runs ({} bars) of {}\n\
         # ({} of them run by this calibration, the others reused from its runs folder; {:.0} s).\n\
         # Regenerate it when the seed-filling configuration changes (its SHA-256 is below).\n",
        results.len(),
        data.len(),
        base.source.path,
        results.iter().filter(|r| !r.3).count(),
        t0.elapsed().as_secs_f64()
    );
    write_atomic(&a.out, format!("{header}{}", file.to_toml()).as_bytes())?;
    let lr = 2.0 * (file.fit.log_likelihood - file.fit.log_likelihood_without_prev);
    let df = (features.len() + zero_features.len() - without.len() - zero_without.len()) as u32;
    println!(
        "calibrated from {} runs, {} bars in {:.0} s: log-likelihood {:.1}; the previous bar's count adds {:.1} \
         (likelihood-ratio χ² = {lr:.1}, {df} df, p = {:.2e}); the bars' load fluctuates by {:.2} N over {:.1} s \
         plus {:.4} N²·s white; written to {}",
        results.len(),
        data.len(),
        t0.elapsed().as_secs_f64(),
        file.fit.log_likelihood,
        file.fit.log_likelihood - file.fit.log_likelihood_without_prev,
        chi_square_sf(lr.max(0.0), df),
        file.bar_force.fluctuation.sd_n,
        file.bar_force.fluctuation.tau_s,
        file.bar_force.fluctuation.white_n2_s,
        a.out.display()
    );
    Ok(())
}

/// Trial folders under `dirs` (a trial folder itself, or any folder below).
fn trial_dirs(dirs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    fn walk(p: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
        if p.join("trial.toml").is_file() {
            out.push(p.to_path_buf());
            return Ok(());
        }
        let mut entries: Vec<PathBuf> = std::fs::read_dir(p)
            .with_context(|| format!("cannot read {}", p.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_dir())
            .collect();
        entries.sort();
        for e in entries {
            walk(&e, out)?;
        }
        Ok(())
    }
    let mut out = Vec::new();
    for d in dirs {
        walk(d, &mut out)?;
    }
    if out.is_empty() {
        bail!(
            "no trial folders (with trial.toml) under {}",
            dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", ")
        );
    }
    Ok(out)
}

/// Held-out validation: per condition (angle, rpm), the DEM's pooled Sq, Se, Sm and count histogram
/// against the surrogate's, each bar predicted from its own inputs (box level, previous count).
///
/// Bars of one DEM run are not independent (a run that jams gives a long stretch of empty bars, and
/// which runs jam varies with the seed), so besides the binomial standard error every rate gets the
/// clustered one (runs as clusters, [`cluster_ratio_se`]), and the histogram's chi-square the Rao–Scott
/// correction for that clustering. Both verdicts are reported; the clustered one is the honest test of
/// the surrogate against pooled runs. The between-run spread of the rates is compared as well: the
/// surrogate's own count sequences are drawn along each DEM run's box levels.
pub fn validate(file: &SurrogateFile, cfg: &SeedFillingConfig, dirs: &[PathBuf]) -> Result<Value> {
    // (angle, rpm, feed level) and the bars of each of its runs.
    type Group = ((f64, f64, Option<u32>), Vec<Vec<(FillInputs, u32)>>);
    let mut groups: Vec<Group> = Vec::new();
    for dir in trial_dirs(dirs)? {
        let t = canetwin_trial::Trial::read(&dir)?;
        let speeds: Vec<f64> = t.fills.iter().filter_map(|f| f.chain_speed_mps).collect();
        if speeds.is_empty() || t.fills.iter().any(|f| f.box_remaining.is_none()) {
            bail!("{}: validation needs fills.csv with chain_speed_mps and box_remaining", dir.display());
        }
        let rpm = (rpm_of(cfg, speeds.iter().sum::<f64>() / speeds.len() as f64) * 10.0).round() / 10.0;
        let angle = t.meta.device.chain_angle_deg;
        // A run that counted more billets than it loaded was fed, to its median box level (as the diagnosis
        // reads a measured trial).
        let loaded = t.meta.device.billets_loaded.unwrap_or(u32::MAX);
        let (fed, level) =
            FedLatch::of_record(loaded, t.fills.iter().map(|f| (f.count, f.box_remaining.unwrap_or(0) as f64)));
        let level = level.map(|v| v as u32);
        let data = run_data(angle, rpm, fed, t.fills.iter().map(|f| (f.count, f.box_remaining.unwrap_or(0))));
        // Runs fed to about the same level (a median of 80 or 81) are one condition.
        let key = (angle, rpm, level.map(|v| (v + 5) / 10 * 10));
        match groups.iter_mut().find(|g| g.0 == key) {
            Some(g) => g.1.push(data),
            None => groups.push((key, vec![data])),
        }
    }
    groups
        .sort_by(|a, b| (a.0.2, a.0.0, a.0.1).partial_cmp(&(b.0.2, b.0.0, b.0.1)).unwrap_or(std::cmp::Ordering::Equal));
    let mut rows = Vec::new();
    for ((angle, rpm, level), runs) in &groups {
        let mut row = validate_condition(&file.model, *angle, *rpm, runs);
        row["feed_level"] = json!(level);
        rows.push(row);
    }
    Ok(json!({
        "surrogate_config_sha256": file.config_sha256,
        "criteria": "rates within max(3 points, 2 standard errors); histogram chi-square p >= 0.05 (bins merged to expected >= 5); at least 1000 bars per condition. The verdict uses the clustered standard errors and the Rao-Scott corrected chi-square (runs as clusters); the binomial ones are reported beside them",
        "conditions": rows,
    }))
}

/// Replicates of the surrogate's own count sequence per DEM run, for the between-run spread.
const SPREAD_REPLICATES: u64 = 40;

/// Category counts (0, 1, 2, 3, 4+).
type Hist = [f64; CATEGORIES];

/// One condition of [`validate`]: its runs' bars against the model.
fn validate_condition(model: &FillModel, angle: f64, rpm: f64, runs: &[Vec<(FillInputs, u32)>]) -> Value {
    use rand::{Rng, SeedableRng};
    // Per run: observed and expected category counts, and its bars.
    let per_run: Vec<(Hist, Hist, f64)> = runs
        .iter()
        .map(|run| {
            let (mut o, mut e) = ([0.0; CATEGORIES], [0.0; CATEGORIES]);
            for (x, c) in run {
                o[(*c).min(4) as usize] += 1.0;
                for (ek, pk) in e.iter_mut().zip(model.probabilities(x)) {
                    *ek += pk;
                }
            }
            (o, e, run.len() as f64)
        })
        .collect();
    let sizes: Vec<f64> = per_run.iter().map(|r| r.2).collect();
    let n: f64 = sizes.iter().sum();
    let mut obs = [0.0; CATEGORIES];
    let mut exp = [0.0; CATEGORIES];
    for (o, e, _) in &per_run {
        for k in 0..CATEGORIES {
            obs[k] += o[k];
            exp[k] += e[k];
        }
    }
    let sum = |h: &Hist, ks: &[usize]| ks.iter().map(|&k| h[k]).sum::<f64>();
    // The clustered SE of (DEM − surrogate) for the categories `ks`.
    let clustered = |ks: &[usize]| {
        let a: Vec<f64> = per_run.iter().map(|(o, e, _)| sum(o, ks) - sum(e, ks)).collect();
        cluster_ratio_se(&a, &sizes)
    };
    let binomial = |p: f64| (p * (1.0 - p) / n).sqrt();
    // Per-run rates of a draw or of the DEM, for the spread.
    let rates_of = |counts: &[u32]| -> [f64; 3] {
        let m = counts.len().max(1) as f64;
        let c = |f: &dyn Fn(u32) -> bool| counts.iter().filter(|&&k| f(k)).count() as f64 / m;
        [c(&|k| k == 1 || k == 2), c(&|k| k == 0), c(&|k| k >= 3)]
    };
    let dem_runs: Vec<[f64; 3]> =
        runs.iter().map(|run| rates_of(&run.iter().map(|(_, c)| *c).collect::<Vec<_>>())).collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(20_261_214);
    let mut sur_runs: Vec<[f64; 3]> = Vec::new();
    for run in runs {
        for _ in 0..SPREAD_REPLICATES {
            let mut prev = None;
            let counts: Vec<u32> = run
                .iter()
                .map(|(x, _)| {
                    let k = model.draw_category(&FillInputs { prev_count: prev, ..*x }, rng.random::<f64>());
                    prev = Some(k);
                    k
                })
                .collect();
            sur_runs.push(rates_of(&counts));
        }
    }
    let spread = |v: &[[f64; 3]], i: usize| sample_sd(&v.iter().map(|r| r[i]).collect::<Vec<_>>());
    let mut rates = serde_json::Map::new();
    let (mut agree_binomial, mut agree_clustered) = (true, true);
    for (i, (name, ks)) in [("sq", &[1usize, 2][..]), ("se", &[0][..]), ("sm", &[3, 4][..])].into_iter().enumerate() {
        let (d, s) = (sum(&obs, ks) / n, sum(&exp, ks) / n);
        let (se_b, se_c) = (binomial(s), clustered(ks));
        let tol_b = (0.03f64).max(2.0 * se_b);
        // Never more lenient than the binomial test (a clustered SE from few runs can come out small).
        let tol_c = (0.03f64).max(2.0 * se_c.max(se_b));
        agree_binomial &= (d - s).abs() <= tol_b;
        agree_clustered &= (d - s).abs() <= tol_c;
        rates.insert(
            name.into(),
            json!({
                "dem": d, "surrogate": s, "difference": d - s,
                "se_binomial": se_b, "se_clustered": se_c,
                "tolerance_binomial": tol_b, "tolerance_clustered": tol_c,
                "between_run_sd_dem": spread(&dem_runs, i), "between_run_sd_surrogate": spread(&sur_runs, i),
            }),
        );
    }
    // χ² over the categories, neighbours merged until every expected count is at least 5.
    let mut bins: Vec<Vec<usize>> = Vec::new();
    let (mut cur, mut acc_e) = (Vec::new(), 0.0);
    for k in 0..CATEGORIES {
        cur.push(k);
        acc_e += exp[k];
        let rest: f64 = exp[k + 1..].iter().sum();
        if acc_e >= 5.0 && (rest >= 5.0 || k == CATEGORIES - 1) {
            bins.push(std::mem::take(&mut cur));
            acc_e = 0.0;
        }
    }
    if !cur.is_empty() {
        match bins.last_mut() {
            Some(last) => last.extend(cur),
            None => bins.push(cur),
        }
    }
    let chi2: f64 = bins
        .iter()
        .map(|b| {
            let (o, e) = (sum(&obs, b), sum(&exp, b));
            if e > 0.0 { (o - e) * (o - e) / e } else { 0.0 }
        })
        .sum();
    let p_bins: Vec<f64> = bins.iter().map(|b| sum(&exp, b) / n).collect();
    let deff: Vec<f64> = bins
        .iter()
        .zip(&p_bins)
        .map(|(b, &p)| {
            let v = binomial(p).powi(2);
            if v > 0.0 { clustered(b).powi(2) / v } else { 1.0 }
        })
        .collect();
    let delta = rao_scott_factor(&p_bins, &deff);
    let df = (bins.len() as u32).saturating_sub(1).max(1);
    let p_value = chi_square_sf(chi2, df);
    let p_rs = chi_square_sf(chi2 / delta, df);
    json!({
        "angle_deg": angle, "rpm": rpm, "runs": runs.len(), "bars": n as usize,
        "dem": {"sq": rates["sq"]["dem"], "se": rates["se"]["dem"], "sm": rates["sm"]["dem"], "histogram": obs},
        "surrogate": {"sq": rates["sq"]["surrogate"], "se": rates["se"]["surrogate"], "sm": rates["sm"]["surrogate"], "histogram": exp},
        "tolerance": {"sq": rates["sq"]["tolerance_clustered"], "se": rates["se"]["tolerance_clustered"], "sm": rates["sm"]["tolerance_clustered"]},
        "rates": rates,
        "rates_agree": agree_clustered,
        "rates_agree_binomial": agree_binomial,
        "chi_square": chi2, "chi_square_df": df, "chi_square_p": p_value,
        "design_effect": delta, "chi_square_rao_scott_p": p_rs,
        "histogram_passes": p_rs >= 0.05,
        "histogram_passes_binomial": p_value >= 0.05,
        "pooled_enough": n >= 1000.0,
    })
}

fn validation_table(v: &Value) -> String {
    let mut s = String::from(
        "angle  rpm  fed  runs  bars   Sq DEM/sur (tol)     Se DEM/sur (tol)     Sm DEM/sur (tol)     chi2 (df) p  p(RS)  \
         run sd Se DEM/sur  verdict (binomial)\n",
    );
    let pass = |r: &Value, rates: &str, hist: &str| match (r[rates].as_bool(), r[hist].as_bool()) {
        (Some(true), Some(true)) if r["pooled_enough"].as_bool() == Some(true) => "pass",
        (Some(true), Some(true)) => "pass (under 1000 bars)",
        _ => "FAIL",
    };
    for r in v["conditions"].as_array().into_iter().flatten() {
        let pct = |k: &str, m: &str| r["rates"][k][m].as_f64().unwrap_or(f64::NAN) * 100.0;
        let rate = |k: &str| {
            format!("{:5.1}/{:5.1} ({:4.1})", pct(k, "dem"), pct(k, "surrogate"), pct(k, "tolerance_clustered"))
        };
        s.push_str(&format!(
            "{:5.1} {:5.1} {:>4} {:4} {:5}   {}   {}   {}   {:6.2} ({}) {:.3} {:.3}  {:4.1}/{:4.1}        {} ({})\n",
            r["angle_deg"].as_f64().unwrap_or(0.0),
            r["rpm"].as_f64().unwrap_or(0.0),
            r["feed_level"].as_u64().map_or("-".to_string(), |v| v.to_string()),
            r["runs"],
            r["bars"],
            rate("sq"),
            rate("se"),
            rate("sm"),
            r["chi_square"].as_f64().unwrap_or(0.0),
            r["chi_square_df"],
            r["chi_square_p"].as_f64().unwrap_or(0.0),
            r["chi_square_rao_scott_p"].as_f64().unwrap_or(0.0),
            pct("se", "between_run_sd_dem"),
            pct("se", "between_run_sd_surrogate"),
            pass(r, "rates_agree", "histogram_passes"),
            pass(r, "rates_agree_binomial", "histogram_passes_binomial"),
        ));
    }
    s
}
