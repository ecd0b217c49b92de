//! The surrogate fidelity: calibrated for the shipped seed-meter configuration, deterministic by seed,
//! and writing trial folders with the same files and columns as the DEM fidelity.

use canetwin_meter::config::{ScenarioConfig, SeedFillingConfig};
use canetwin_twin::config::{Fidelity, TwinConfig};
use canetwin_twin::cosim::{NoSink, TwinOutcome};
use canetwin_twin::setup::Prepared;

fn prepared(fidelity: Fidelity, duration_s: f64, seed: u64) -> Prepared {
    let mut twin = TwinConfig::embedded();
    twin.config.twin.fidelity = fidelity;
    twin.config.twin.duration_s = duration_s;
    let mut meter = twin.config.meter(&twin.source).unwrap();
    meter.config.simulation.seed = seed;
    meter.config.simulation.end_time_s = duration_s;
    Prepared::new(twin, meter, None).unwrap()
}

fn run(p: &Prepared) -> TwinOutcome {
    let mut c = p.builtin_controller();
    p.run(&mut c, &mut NoSink).unwrap()
}

/// The shipped `config/surrogate.toml` was calibrated on the shipped `config/seed_filling.toml`: change
/// the seed meter's configuration and this fails until `canetwin calibrate` is run again.
#[test]
fn the_shipped_surrogate_is_calibrated_for_the_shipped_meter() {
    let (_, text) = SeedFillingConfig::EMBEDDED;
    let sha = canetwin_twin::setup::sha256_hex(text);
    let twin = TwinConfig::embedded();
    let (file, name) = twin.config.surrogate(&twin.source).unwrap();
    assert_eq!(
        file.config_sha256, sha,
        "{name} was calibrated on another config/seed_filling.toml: run `cargo run --release -- calibrate \
         --out config/surrogate.toml` and commit the new file"
    );
    assert!(file.fit.bars >= 1000, "calibrated on {} bars", file.fit.bars);
    assert!(prepared(Fidelity::Surrogate, 1.0, 1).surrogate_matches_meter().unwrap());
}

#[test]
fn deterministic_by_seed() {
    let (a, b, c) = (
        run(&prepared(Fidelity::Surrogate, 40.0, 3)),
        run(&prepared(Fidelity::Surrogate, 40.0, 3)),
        run(&prepared(Fidelity::Surrogate, 40.0, 4)),
    );
    assert!(a.fills.len() > 40, "{} bars", a.fills.len());
    assert_eq!(a.fills, b.fills);
    assert_eq!(a.drive, b.drive);
    assert_eq!(a.row, b.row);
    assert_ne!(a.fills, c.fills, "another seed, other draws");
}

/// The DEM and the surrogate write the same trial files with the same columns.
#[test]
fn dem_and_surrogate_trials_have_the_same_columns() {
    let header = |dir: &std::path::Path, f: &str| {
        std::fs::read_to_string(dir.join(f)).unwrap_or_default().lines().next().unwrap_or_default().to_string()
    };
    let dirs: Vec<tempfile::TempDir> = (0..2).map(|_| tempfile::tempdir().unwrap()).collect();
    for (fidelity, dir) in [(Fidelity::Dem, &dirs[0]), (Fidelity::Surrogate, &dirs[1])] {
        let p = prepared(fidelity, 6.0, 1);
        let o = run(&p);
        assert!(!o.fills.is_empty(), "{fidelity:?}: bars counted");
        p.trial(&o, &"0".repeat(64)).write(dir.path()).unwrap();
    }
    for f in ["fills.csv", "hall.csv", "drive.csv", "row.csv"] {
        let (a, b) = (header(dirs[0].path(), f), header(dirs[1].path(), f));
        assert!(!a.is_empty(), "{f} written");
        assert_eq!(a, b, "{f}");
    }
}

/// Standard deviation of `f` over the samples after 20 s (the box filled, the loop settled).
fn steady_sd(o: &TwinOutcome, f: impl Fn(&canetwin_twin::cosim::DriveSample) -> f64) -> f64 {
    let v: Vec<f64> = o.drive.iter().filter(|s| s.t_s > 20.0).map(f).collect();
    canetwin_meter::stats::sample_sd(&v)
}

/// The surrogate's load on the drive fluctuates as the DEM's does. The fluctuation is calibrated from the
/// DEM seed-filling runs' 0.1-s bar-force means only; the numbers it is checked against come from the
/// whole DEM twin at another condition (117°, 90 rpm, the box topped up to 80 billets, seed 21, 150 s:
/// `tools/dem-truth/run.sh runs/demtruth none`, then the `true_rpm` and `pressure_pa` columns of
/// `runs/demtruth/none/drive.csv` after 20 s): wheel speed sd 0.317 rpm, line pressure sd 15.4 kPa.
/// Tolerance ±20 %: both sds are set by the fast part of the load and vary little between seeds (the
/// surrogate's seeds 1–5: 0.311–0.320 rpm, 15.5–16.4 kPa), so what is left is the model's approximation of
/// the DEM's fast load as white over the surrogate's 1-ms step (measured: −2 % and +5 %). Without the
/// fluctuation the surrogate gives 0.004 rpm and 0.14 kPa.
#[test]
fn the_surrogate_loads_the_drive_as_the_dem_does() {
    let mut twin = TwinConfig::embedded();
    twin.config.twin.fidelity = Fidelity::Surrogate;
    twin.config.twin.duration_s = 150.0;
    twin.config.twin.setpoint_rpm = 90.0;
    let mut meter = twin.config.meter(&twin.source).unwrap();
    meter.config.simulation.seed = 21;
    meter.config.simulation.end_time_s = 150.0;
    meter.config.chain.angle_deg = 117.0;
    meter.config.feed.mode = canetwin_meter::config::FeedMode::Level;
    meter.config.feed.level = 80;
    meter.config.feed.rate_per_s = meter.config.feed.rate_per_s.max(15.0);
    let o = run(&Prepared::new(twin, meter, None).unwrap());
    let (rpm_sd, pressure_sd) = (steady_sd(&o, |s| s.true_rpm), steady_sd(&o, |s| s.pressure_pa));
    eprintln!("wheel speed sd {rpm_sd:.3} rpm, pressure sd {:.1} kPa", pressure_sd / 1e3);
    assert!((rpm_sd / 0.317 - 1.0).abs() < 0.20, "wheel speed sd {rpm_sd} rpm against the DEM's 0.317");
    assert!((pressure_sd / 15.4e3 - 1.0).abs() < 0.20, "pressure sd {pressure_sd} Pa against the DEM's 15.4 kPa");
}
