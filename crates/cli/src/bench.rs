//! `canetwin bench`: throughput of the DEM on the standard cases of spec/performance.md.

use anyhow::{Result, bail};
use canetwin_dem::bench::BenchCase;
use indicatif::{ProgressBar, ProgressStyle};
use std::time::Instant;

/// Arguments of `canetwin bench`.
#[derive(clap::Args)]
pub struct Args {
    /// Case: box600, clump200 or box20k; repeat for several. Default: all (with `--spheres`, the sphere
    /// case at each size).
    #[arg(long = "case")]
    cases: Vec<String>,
    /// Worker threads (rayon); default: all cores.
    #[arg(long)]
    threads: Option<usize>,
    /// One JSON line per case (case, threads, spheres, steps, sphere_steps_per_s, contacts_per_sphere,
    /// wall_s, real_time_factor, peak_rss_bytes, team_step_fraction, and with more than one thread
    /// core_round_trip_ns, measured before and after the timed steps and averaged) instead of a table.
    #[arg(long)]
    json: bool,
    /// Timed steps (default: 50,000; box20k 10,000).
    #[arg(long)]
    steps: Option<u64>,
    /// Settling steps before timing (default: 25,000).
    #[arg(long)]
    settle: Option<u64>,
    /// Also print where the time of the timed phase went (integration, neighbour lists, contacts,
    /// other) on stderr.
    #[arg(long)]
    profile: bool,
    /// Keep the thread team on every step: no timing of one thread against it now and then (by
    /// default a world with more than one thread runs on one while that measures 5 % faster).
    #[arg(long)]
    fixed_threads: bool,
    /// Seed of the lattice jitter and the diameters.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Run the sphere case at these sizes instead (comma-separated or repeated; 100–1,000,000): box600's
    /// bed in a box whose floor grows with N, as box20k's (600 is box600, 20,000 box20k). For the
    /// scaling with N; with `--case box600` or `box20k` only.
    #[arg(long, value_delimiter = ',')]
    spheres: Vec<usize>,
    /// Also plot the sphere case's runs (sphere-steps per second against sphere count) to this SVG file
    /// and a PNG beside it: with `--spheres`, the scaling with N, and where 600 is among the sizes the
    /// spec's bound for the larger ones (box600's cost per sphere-step + 20 %).
    #[arg(long)]
    plot: Option<std::path::PathBuf>,
}

/// What one benchmark run builds: a standard case, or the sphere case at another size.
#[derive(Clone, Copy)]
enum Run {
    Case(BenchCase),
    Spheres(usize),
}

impl Run {
    fn case(self) -> BenchCase {
        match self {
            Run::Case(c) => c,
            Run::Spheres(600) => BenchCase::Box600,
            Run::Spheres(_) => BenchCase::Box20k,
        }
    }

    fn build(self, seed: u64) -> canetwin_dem::DemWorld {
        match self {
            Run::Case(c) => c.build(seed),
            Run::Spheres(n) => BenchCase::build_spheres(n, seed),
        }
    }
}

/// The runs the arguments ask for, in order: each case, or with `--spheres` each size.
fn runs(a: &Args) -> Result<Vec<Run>> {
    let mut cases: Vec<BenchCase> = a
        .cases
        .iter()
        .map(|n| {
            BenchCase::from_name(n)
                .ok_or_else(|| anyhow::anyhow!("unknown case `{n}` (known: box600, clump200, box20k)"))
        })
        .collect::<Result<_>>()?;
    if a.spheres.is_empty() {
        if cases.is_empty() {
            cases = BenchCase::ALL.to_vec();
        }
        return Ok(cases.into_iter().map(Run::Case).collect());
    }
    if let Some(c) = cases.iter().find(|c| **c == BenchCase::Clump200) {
        bail!("--spheres sizes the sphere case (box600, box20k), not `{}`", c.name());
    }
    let (lo, hi) = (BenchCase::MIN_SPHERES, BenchCase::MAX_SPHERES);
    if let Some(n) = a.spheres.iter().find(|n| !(lo..=hi).contains(*n)) {
        bail!("--spheres {n}: the sphere case takes {lo} to {hi} spheres");
    }
    Ok(a.spheres.iter().map(|&n| Run::Spheres(n)).collect())
}

/// Median time (ns) of a cache-line round trip between two threads (100,000 trips, in 100 chunks):
/// 0.05–0.12 µs where a host keeps a machine's two vCPUs close, 0.4–0.6 µs where it places them far
/// apart, which is when two DEM threads gain little over one (README, "Two threads and the host's two
/// modes"). Reported with every benchmark of more than one thread, so that its figures say which.
pub fn core_round_trip_ns() -> f64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    let flag = std::sync::Arc::new(AtomicU64::new(0));
    let (chunks, per) = (100u64, 1000u64);
    let n = chunks * per;
    let other = flag.clone();
    let echo = std::thread::spawn(move || {
        for i in 0..n {
            while other.load(Ordering::Acquire) != 2 * i + 1 {
                std::hint::spin_loop();
            }
            other.store(2 * i + 2, Ordering::Release);
        }
    });
    let mut times = Vec::with_capacity(chunks as usize);
    for c in 0..chunks {
        let t = Instant::now();
        for i in c * per..(c + 1) * per {
            flag.store(2 * i + 1, Ordering::Release);
            while flag.load(Ordering::Acquire) != 2 * i + 2 {
                std::hint::spin_loop();
            }
        }
        times.push(t.elapsed().as_secs_f64() * 1e9 / per as f64);
    }
    let _ = echo.join();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// Peak resident set size of this process (bytes), from /proc/self/status (VmHWM).
pub fn peak_rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Runs the verb.
pub fn run(a: Args) -> Result<()> {
    let runs = runs(&a)?;
    if let Some(path) = &a.plot {
        // Checked before minutes of benchmarking, not after.
        let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
        if !dir.is_dir() {
            bail!("--plot {}: no directory {}", path.display(), dir.display());
        }
    }
    let threads = a.threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    if threads == 0 {
        bail!("--threads must be at least 1");
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    if !a.json {
        println!(
            "{:<9} {:>7} {:>7} {:>8} {:>14} {:>9} {:>8} {:>8}",
            "case", "threads", "spheres", "steps", "sphere-steps/s", "contacts", "wall_s", "rt"
        );
    }
    let mut measured: Vec<(usize, f64)> = Vec::new();
    for run in runs {
        // Each run's own peak: "5" resets the process's peak RSS (VmHWM) to its current RSS (Linux
        // 4.0 on; elsewhere the peak stays the process's so far).
        let _ = std::fs::write("/proc/self/clear_refs", "5");
        let case = run.case();
        let (settle0, timed0) = case.default_steps();
        let settle = a.settle.unwrap_or(settle0);
        let timed = a.steps.unwrap_or(timed0);
        if timed == 0 {
            bail!("--steps must be at least 1");
        }
        let mut w = run.build(a.seed);
        w.set_adaptive_threads(!a.fixed_threads);
        let bar = ProgressBar::new(settle + timed);
        bar.set_style(ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} steps {eta}")?);
        bar.set_prefix(case.name());
        let (wall, contacts, team_steps, round_trip) = pool.install(|| {
            for k in 0..settle {
                w.step();
                if k % 1000 == 0 {
                    bar.set_position(k);
                }
            }
            w.reset_timers();
            let rt0 = (threads > 1).then(core_round_trip_ns);
            let team0 = w.team_steps();
            let t0 = Instant::now();
            let mut contacts = 0.0;
            for k in 0..timed {
                w.step();
                let s = w.stats();
                contacts += (2 * s.pair_contacts + s.wall_contacts) as f64;
                if k % 1000 == 0 {
                    bar.set_position(settle + k);
                }
            }
            let wall = t0.elapsed().as_secs_f64();
            let rt = rt0.map(|a| 0.5 * (a + core_round_trip_ns()));
            (wall, contacts, w.team_steps() - team0, rt)
        });
        bar.finish_and_clear();
        let n = w.sphere_count();
        let ssps = n as f64 * timed as f64 / wall;
        let cps = contacts / (timed as f64 * n as f64);
        let rtf = timed as f64 * w.params.time_step_s / wall;
        let rss = peak_rss_bytes();
        if case != BenchCase::Clump200 {
            measured.push((n, ssps));
        }
        if a.profile {
            let t = w.timers();
            let per = |x: f64| x / t.steps as f64 * 1e6;
            eprintln!(
                "{} threads {threads}: per step integrate {:.1} µs (first half {:.1}), neighbour lists {:.1} µs, contacts {:.1} µs, other {:.1} µs",
                case.name(),
                per(t.integrate_s),
                per(t.first_half_s),
                per(t.neighbor_s),
                per(t.contacts_s),
                per(t.other_s)
            );
        }
        if a.json {
            println!(
                "{}",
                serde_json::json!({
                    "case": case.name(), "threads": threads, "spheres": n, "steps": timed,
                    "sphere_steps_per_s": ssps, "contacts_per_sphere": cps, "wall_s": wall,
                    "real_time_factor": rtf, "peak_rss_bytes": rss,
                    "team_step_fraction": team_steps as f64 / timed as f64,
                    "core_round_trip_ns": round_trip,
                })
            );
        } else {
            println!(
                "{:<9} {:>7} {:>7} {:>8} {:>14.3e} {:>9.2} {:>8.2} {:>8.3}",
                case.name(),
                threads,
                n,
                timed,
                ssps,
                cps,
                wall,
                rtf
            );
        }
    }
    if let Some(path) = &a.plot {
        let chart = scaling_chart(&measured, threads);
        canetwin_plot::write_svg(&chart, path)?;
        canetwin_plot::write_png(&chart, &path.with_extension("png"))?;
    }
    Ok(())
}

/// The runs' speed (M sphere-steps/s) against their sphere count, and the bound for "cost per
/// sphere-step within 20 % of box600's" where a 600-sphere run is among them.
fn scaling_chart(runs: &[(usize, f64)], threads: usize) -> canetwin_plot::Chart {
    use canetwin_plot::{Chart, Series, SeriesKind};
    let mut pts: Vec<(f64, f64)> = runs.iter().map(|&(n, r)| (n as f64, r / 1e6)).collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut c = Chart::new(
        format!("DEM speed against size, {threads} thread{}", if threads == 1 { "" } else { "s" }),
        "spheres",
        "million sphere-steps per second",
    );
    let x_max = pts.last().map_or(1.0, |p| p.0);
    if let Some(&(_, r600)) = pts.iter().find(|p| p.0 == 600.0) {
        let bound = r600 / 1.2;
        c.series.push(
            Series::new(
                "box600's cost + 20 % (the spec's bound)",
                SeriesKind::Line,
                vec![(0.0, bound), (x_max, bound)],
            )
            .with_color((150, 150, 150)),
        );
    }
    c.series.push(Series::new("canetwin", SeriesKind::LinePoints, pts));
    let y_max = c.series.iter().flat_map(|s| s.points.iter().map(|p| p.1)).fold(0.0, f64::max);
    c.x_range = Some((0.0, x_max * 1.05));
    c.y_range = Some((0.0, y_max * 1.1));
    c
}
