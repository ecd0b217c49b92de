//! `canetwin impact`: one verification impact.

use crate::output::{ensure_dir, write_atomic, write_json};
use anyhow::Result;
use canetwin_dem::config::Source;
use canetwin_dem::verify::{ImpactConfig, run_impact};
use std::fmt::Write as _;
use std::path::PathBuf;

/// Arguments of `canetwin impact`.
#[derive(clap::Args)]
pub struct Args {
    /// Impact config (TOML: [impact] kind, radius_m, speed_mps, angle_deg, spin_radps, time_step_s;
    /// [material] youngs_modulus_pa or shear_modulus_pa, poisson, density_kg_m3; [contact]
    /// restitution, static_friction, rolling_friction, clamp_normal_force). See config/impact/.
    #[arg(long)]
    config: PathBuf,
    /// Output folder: summary.json and history.csv (time_s, overlap_m, normal_force_n, tangential_force_n).
    #[arg(long)]
    out: PathBuf,
}

/// Runs the verb.
pub fn run(a: Args) -> Result<()> {
    let src = Source::read(&a.config)?;
    let cfg = ImpactConfig::from_source(&src)?;
    let r = run_impact(&cfg);
    ensure_dir(&a.out)?;
    let summary = serde_json::json!({
        "contact_time_s": r.contact_time_s,
        "max_overlap_m": r.max_overlap_m,
        "max_normal_force_n": r.max_normal_force_n,
        "restitution_normal": r.restitution_normal,
        "tangential_restitution": r.tangential_restitution,
        "rebound_angular_velocity_radps": r.rebound_angular_velocity_radps,
        "rebound_angle_deg": r.rebound_angle_deg,
        "normal_velocity_mps": r.normal_velocity_mps,
        "tangential_velocity_mps": r.tangential_velocity_mps,
        "contact_point_velocity_mps": r.contact_point_velocity_mps,
        "time_step_s": r.time_step_s,
        "analytic": r.analytic,
        "config": cfg,
    });
    let mut csv = String::from("time_s,overlap_m,normal_force_n,tangential_force_n\n");
    for h in &r.history {
        let _ = writeln!(csv, "{:e},{:e},{:e},{:e}", h.time_s, h.overlap_m, h.normal_force_n, h.tangential_force_n);
    }
    write_atomic(&a.out.join("history.csv"), csv.as_bytes())?;
    write_json(&a.out.join("summary.json"), &summary)?;
    println!(
        "contact time {:.4e} s (Hertz {:.4e}), max overlap {:.4e} m ({:.4e}), max force {:.4e} N ({:.4e}), e_n {:.4}",
        r.contact_time_s,
        r.analytic.contact_time_s,
        r.max_overlap_m,
        r.analytic.max_overlap_m,
        r.max_normal_force_n,
        r.analytic.max_normal_force_n,
        r.restitution_normal
    );
    Ok(())
}
