//! `canetwin repose`: the hollow-cylinder angle-of-repose test (paper section 2.4), both measuring
//! methods, the pile profile plot and the final pile for ParaView.

use crate::output::{ensure_dir, write_atomic, write_json};
use crate::progress;
use crate::twin::OVERLAY_FILE;
use anyhow::{Result, bail};
use canetwin_dem::config::Source;
use canetwin_dem::math::Real;
use canetwin_meter::config::{ReposeConfig, ScenarioConfig};
use canetwin_meter::extensions::Extensions;
use canetwin_meter::repose::{PileMeasure, run_repose};
use canetwin_plot::{Chart, Series, SeriesKind};
use canetwin_trial::reference::WANG2022;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `canetwin repose`.
#[derive(clap::Args)]
pub struct Args {
    /// Angle-of-repose configuration (TOML); default: the embedded config/angle_of_repose.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Random seed; overrides [simulation] seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Billets; overrides [billets] count.
    #[arg(long)]
    billets: Option<u32>,
    /// Worker threads of the DEM; default: all cores.
    #[arg(long)]
    threads: Option<usize>,
    /// Model extensions that change the billets (`billet_shape`, `material_parameters`) as a TOML
    /// overlay (`canetwin-overlay/1`, as `diagnose` writes), laid over the configuration's `[extensions]`;
    /// the extensions in force are also written to the output folder as `overlay.toml`.
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// Output folder: summary.json, pile_profile.svg, pile.vtk (and overlay.toml with extensions on).
    #[arg(long, default_value = "runs/repose")]
    out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// Runs the verb.
pub fn run(a: Args) -> Result<()> {
    let mut l = match &a.config {
        Some(p) => ReposeConfig::load(p)?,
        None => ReposeConfig::embedded(),
    };
    if let Some(s) = a.seed {
        l.config.simulation.seed = s;
    }
    if let Some(b) = a.billets {
        if b == 0 {
            bail!("--billets must be at least 1");
        }
        l.config.billets.count = b;
    }
    l.config.validate(&l.source)?;
    if let Some(p) = &a.overlay {
        let src = Source::read(p)?;
        let ext = Extensions::from_source(&src)?;
        l.config = l.config.with_overlay(&ext, &src)?;
    }
    let cfg = &l.config;
    ensure_dir(&a.out)?;
    let overlay_path = a.out.join(OVERLAY_FILE);
    if cfg.extensions.is_empty() {
        // A stale overlay from an earlier run in the folder would say these billets were changed.
        if overlay_path.exists() {
            std::fs::remove_file(&overlay_path)?;
        }
    } else {
        write_atomic(&overlay_path, cfg.extensions.to_toml().as_bytes())?;
    }
    let pool = progress::rayon_pool(a.threads)?;
    let threads = pool.current_num_threads();
    let pb = progress::bar((cfg.measure.max_time_s * 10.0) as u64, a.quiet, "repose", "ds simulated");
    let t0 = Instant::now();
    let out = pool.install(|| {
        run_repose(cfg, &mut |t, phase| {
            pb.set_position((t * 10.0) as u64);
            pb.set_message(phase.to_string());
        })
    });
    pb.finish_and_clear();
    let (out, world) = out;
    // The pile as far as it got is kept even when it cannot be measured (not at rest in time, too small):
    // it is what shows why.
    write_atomic(&a.out.join("pile.vtk"), canetwin_dem::io::vtk::spheres_polydata(&world).as_bytes())?;
    let out = match out {
        Ok(o) => o,
        Err(e) => {
            // An earlier run's results in the folder would describe another pile.
            for stale in ["summary.json", "pile_profile.svg"] {
                let p = a.out.join(stale);
                if p.exists() {
                    std::fs::remove_file(&p)?;
                }
            }
            bail!("{e} (the pile as far as it got: {})", a.out.join("pile.vtk").display());
        }
    };
    let wall = t0.elapsed().as_secs_f64();
    let p = &out.pile;
    let edem = WANG2022.angle_of_repose.edem_deg;
    let edem_mean = edem.iter().sum::<Real>() / edem.len() as Real;
    let phys = WANG2022.angle_of_repose.physical_deg;
    let phys_mean = phys.iter().sum::<Real>() / phys.len() as Real;
    let summary = json!({
        "angle_deg": p.angle_deg,
        "angle_height_radius_deg": p.angle_height_radius_deg,
        "pile_height_m": p.pile_height_m,
        "pile_radius_m": p.pile_radius_m,
        "left_angle_deg": p.left_angle_deg,
        "right_angle_deg": p.right_angle_deg,
        "angle_sd_deg": p.angle_sd_deg,
        "angle_single_slice_deg": p.angle_single_slice_deg,
        "slice_angles_deg": p.slice_angles_deg,
        "slices": cfg.measure.slices,
        "billets": out.billets,
        "seed": cfg.simulation.seed,
        "lift_start_s": out.lift_start_s,
        "sim_time_s": out.sim_time_s,
        "kinetic_energy_j": out.kinetic_energy_j,
        "time_step_s": out.time_step_s,
        "steps": out.steps,
        "wall_time_s": wall,
        "real_time_factor": out.sim_time_s / wall,
        "sphere_steps_per_s": out.sphere_steps as Real / wall,
        "threads": threads,
        "paper_edem_mean_deg": edem_mean,
        "paper_physical_mean_deg": phys_mean,
        "slice_minus_edem_deg": p.angle_deg - edem_mean,
        "height_radius_minus_physical_deg": p.angle_height_radius_deg - phys_mean,
        "extensions": cfg.extensions.active(),
        "config": l.source.path,
        "config_sha256": crate::fill::sha256_hex(&l.source.text),
    });
    write_json(&a.out.join("summary.json"), &summary)?;
    profile_plot(p, &a.out.join("pile_profile.svg"))?;
    println!(
        "angle of repose, seed {}: slice method {:.2}° ± {:.2}° over {} slices (left {:.2}°, right {:.2}°; single slice {:.2}°; paper EDEM mean {:.2}°), atan(H/R) {:.2}° (H {:.3} m, R {:.3} m; paper physical mean {:.2}°)",
        cfg.simulation.seed,
        p.angle_deg,
        p.angle_sd_deg,
        cfg.measure.slices,
        p.left_angle_deg,
        p.right_angle_deg,
        p.angle_single_slice_deg,
        edem_mean,
        p.angle_height_radius_deg,
        p.pile_height_m,
        p.pile_radius_m,
        phys_mean
    );
    println!("{:.1} s simulated in {:.1} s on {threads} threads; results in {}", out.sim_time_s, wall, a.out.display());
    Ok(())
}

fn profile_plot(p: &PileMeasure, path: &Path) -> Result<()> {
    let mirror = |v: &[(Real, Real)], left: bool| -> Vec<(Real, Real)> {
        v.iter().map(|&(r, z)| (if left { -r } else { r }, z)).collect()
    };
    let mut chart = Chart::new(
        format!(
            "Pile profile, slice x–z (50 mm): {:.1}°/{:.1}°; all slices {:.1}° ± {:.1}°",
            p.left.angle_deg, p.right.angle_deg, p.angle_deg, p.angle_sd_deg
        ),
        "x (m)",
        "surface height (m)",
    );
    let mut all = mirror(&p.left.points, true);
    all.extend(mirror(&p.right.points, false));
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    chart.series.push(Series::new("slice profile", SeriesKind::Points, all).with_color((150, 150, 150)));
    let mut fitted = mirror(&p.left.fitted, true);
    fitted.extend(mirror(&p.right.fitted, false));
    chart.series.push(
        Series::new("points fitted (toe and cap left out)", SeriesKind::Points, fitted).with_color((31, 119, 180)),
    );
    for (side, left) in [(&p.left, true), (&p.right, false)] {
        let (a, b) = side.line;
        let rs: Vec<Real> = side.fitted.iter().map(|q| q.0).collect();
        let (lo, hi) = rs.iter().fold((Real::INFINITY, Real::NEG_INFINITY), |(l, h), &r| (l.min(r), h.max(r)));
        let line = mirror(&[(lo, a + b * lo), (hi, a + b * hi)], left);
        chart.series.push(
            Series::new(if left { "fitted lines" } else { "" }, SeriesKind::Line, line).with_color((214, 39, 40)),
        );
    }
    canetwin_plot::write_svg(&chart, path)?;
    Ok(())
}
