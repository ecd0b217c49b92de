//! Does a friction coefficient change the rake bars' load beyond what they carry? One DEM seed-filling
//! run at the diagnosis's design (90 rpm, the box topped up to 80 billets at up to 15 billets/s) with the
//! billet–billet and billet–steel friction scaled by BB and BS; prints, over the bars counted after
//! 15 s, the mean count, the bars' mean load (N, all bars together) and its standard deviation over the
//! 0.1-s averages, and the mean box level. The load per carried billet is the ratio of the two means.
//!
//! `cargo run --release -p canetwin-meter --example friction_load -- ANGLE SEED BB BS [END_S]`
use canetwin_meter::config::{FeedMode, ScenarioConfig, SeedFillingConfig};
use canetwin_meter::extensions::MaterialParameters;
use canetwin_meter::filling::{NoHooks, run_seed_filling};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    const USAGE: &str = "usage: friction_load ANGLE_DEG SEED BILLET_BILLET_FACTOR BILLET_STEEL_FACTOR [END_S]";
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse::<f64>().map_err(|e| format!("`{s}`: {e}; {USAGE}")))
        .collect::<Result<_, _>>()?;
    if !(4..=5).contains(&a.len()) || a.iter().any(|x| !x.is_finite()) || a[1] < 0.0 || a[2] <= 0.0 || a[3] <= 0.0 {
        return Err(USAGE.into());
    }
    let (angle, seed, bb, bs) = (a[0], a[1] as u64, a[2], a[3]);
    if !(90.0..=135.0).contains(&angle) {
        return Err(format!("ANGLE_DEG {angle} is outside the chain's 90-135 degrees").into());
    }
    let end = a.get(4).copied().unwrap_or(60.0);
    if end <= 16.0 {
        return Err(format!("END_S {end} leaves no bars after 15 s; {USAGE}").into());
    }
    let mut c = SeedFillingConfig::embedded().config;
    c.chain.angle_deg = angle;
    c.chain.speed_mps = 90.0 / 60.0 * c.chain.sprocket_teeth as f64 * c.chain.pitch_m;
    c.simulation.seed = seed;
    c.counting.stop_at_window_end = true;
    c.feed.mode = FeedMode::Level;
    c.feed.level = 80;
    c.feed.rate_per_s = c.feed.rate_per_s.max(15.0);
    c.simulation.end_time_s = end;
    c.extensions.material_parameters = Some(MaterialParameters {
        billet_billet_friction_factor: bb,
        billet_steel_friction_factor: bs,
        ..Default::default()
    });
    let o = run_seed_filling(&c, &mut NoHooks)?;
    let t0 = 15.0;
    let ev: Vec<_> = o.events.iter().filter(|e| e.t_s > t0).collect();
    if ev.is_empty() {
        return Err("no bar was counted after 15 s".into());
    }
    let mean_c = ev.iter().map(|e| e.count as f64).sum::<f64>() / ev.len() as f64;
    let f: Vec<_> = o.bar_force_series.iter().filter(|s| s.0 > t0).collect();
    let mean_f = f.iter().map(|s| s.2).sum::<f64>() / f.len() as f64;
    let sd_f = (f.iter().map(|s| (s.2 - mean_f).powi(2)).sum::<f64>() / f.len() as f64).sqrt();
    let lvl = f.iter().map(|s| s.1 as f64).sum::<f64>() / f.len() as f64;
    println!(
        "angle {angle} seed {seed} bb {bb} bs {bs}: bars {} mean count {mean_c:.3} force {mean_f:.3} N sd {sd_f:.3} level {lvl:.1}",
        ev.len()
    );
    Ok(())
}
