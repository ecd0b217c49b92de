//! `[drive]` configuration: defaults, TOML embedding, unknown keys and validation messages.

use canetwin_drive::{DriveConfig, PlantParams};
use serde::Deserialize;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Twin {
    #[serde(default)]
    drive: DriveConfig,
}

#[test]
fn defaults_are_valid_and_round_trip_through_toml() {
    let d = DriveConfig::default();
    d.validate().expect("defaults are valid");
    let text = toml::to_string(&d).unwrap();
    let back: DriveConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, d);
    let p = PlantParams::default();
    assert_eq!((p.sprocket_teeth, p.relief_pa, p.chordal_action), (11, 16e6, false));
    assert!((p.valve_max_flow_m3_s - 1.6667e-4).abs() < 1e-8);
    assert_eq!(d.hall.magnets, 12);
    assert_eq!(d.hall.timer_hz, 1e6);
    assert_eq!(d.hall.jitter_s, 20e-6);
}

#[test]
fn a_partial_drive_section_fills_in_defaults() {
    let twin: Twin = toml::from_str(
        r#"
        [drive.plant]
        inertia_kgm2 = 0.08
        chordal_action = true
        [drive.faults]
        leakage_factor = 10.0
        supply_loss_from_s = 30.0
        [drive.hall]
        seed = 42
        [drive.hall.faults]
        missing_magnet = 3
        "#,
    )
    .unwrap();
    let d = twin.drive;
    assert_eq!(d.plant.inertia_kgm2, 0.08);
    assert!(d.plant.chordal_action);
    assert_eq!(d.plant.displacement_m3_per_rev, 50e-6);
    assert_eq!(d.faults.leakage_factor, 10.0);
    assert_eq!(d.faults.supply_loss_from_s, Some(30.0));
    assert_eq!(d.faults.valve_stuck_from_s, None);
    assert_eq!((d.hall.seed, d.hall.faults.missing_magnet), (42, Some(3)));
    d.validate().unwrap();
    let empty: Twin = toml::from_str("").unwrap();
    assert_eq!(empty.drive, DriveConfig::default());
}

#[test]
fn unknown_keys_are_rejected() {
    let err = toml::from_str::<Twin>("[drive.plant]\ninertia = 0.08\n").unwrap_err().to_string();
    assert!(err.contains("inertia"), "{err}");
    let err = toml::from_str::<Twin>("[drive.hall.faults]\nmissing = 1\n").unwrap_err().to_string();
    assert!(err.contains("missing"), "{err}");
}

#[test]
fn validation_names_the_key() {
    let check = |text: &str, expected: &str| {
        let twin: Twin = toml::from_str(text).unwrap();
        let err = twin.drive.validate().unwrap_err();
        assert_eq!(err.to_string(), expected);
    };
    check("[drive.plant]\ninertia_kgm2 = -1.0\n", "drive.plant.inertia_kgm2 must be > 0 (got -1)");
    check("[drive.plant]\nbreakaway_ratio = 0.9\n", "drive.plant.breakaway_ratio must be >= 1 (got 0.9)");
    check("[drive.faults]\nvalve_dead_band = 1.0\n", "drive.faults.valve_dead_band must be in [0, 1) (got 1)");
    check("[drive.faults]\nleakage_factor = 0.0\n", "drive.faults.leakage_factor must be > 0 (got 0)");
    check("[drive.hall]\nmagnets = 0\n", "drive.hall.magnets must be >= 1 (got 0)");
    check(
        "[drive.hall.faults]\nmissing_magnet = 12\n",
        "drive.hall.faults.missing_magnet must be < drive.hall.magnets (got 12)",
    );
    check(
        "[drive.hall.faults]\nspacing_error_rad = 0.3\n",
        "drive.hall.faults.spacing_error_rad must be of magnitude < π/magnets (got 0.3)",
    );
    check(
        "[drive.hall.faults]\ndouble_pulse_probability = 1.5\n",
        "drive.hall.faults.double_pulse_probability must be in [0, 1] (got 1.5)",
    );
}
