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
