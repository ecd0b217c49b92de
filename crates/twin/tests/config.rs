//! `config/twin.toml` documents the defaults exactly; bad values name file, line and key.

use canetwin_dem::config::Source;
use canetwin_meter::config::ScenarioConfig;
use canetwin_twin::config::TwinConfig;
use canetwin_twin::setup::Prepared;

#[test]
fn the_shipped_file_is_the_defaults() {
    assert_eq!(TwinConfig::embedded().config, TwinConfig::default());
    let empty = TwinConfig::from_source(Source::from_text("empty.toml", "")).unwrap();
    assert_eq!(empty.config, TwinConfig::default());
}

fn err(text: &str) -> String {
    TwinConfig::from_source(Source::from_text("t.toml", text)).unwrap_err().to_string()
}

#[test]
fn errors_name_file_line_and_key() {
    let e = err("[twin]\n\nduration_s = -1\n");
    assert!(e.contains("t.toml:3") && e.contains("twin.duration_s"), "{e}");
    let e = err("[controller]\nkp = 1\nestimatr = \"t\"\n");
    assert!(e.contains("t.toml:3") && e.contains("estimatr"), "{e}");
    let e = err("[drive.plant]\ninertia_kgm2 = 0.0\n");
    assert!(e.contains("t.toml:2") && e.contains("drive.plant.inertia_kgm2"), "{e}");
    let e = err("[drive.hall.faults]\nmissing_magnet = 12\n");
    assert!(e.contains("t.toml:2") && e.contains("missing_magnet"), "{e}");
    let e = err("[profile]\ntime_format = \"iso\"\n");
    assert!(e.contains("t.toml:2") && e.contains("iso"), "{e}");
    let e = err("[controller]\nperiod_s = 0.0\n");
    assert!(e.contains("controller.period_s"), "{e}");
}

#[test]
fn the_drive_and_the_meter_must_agree_on_the_sprocket() {
    let twin = TwinConfig::from_source(Source::from_text("t.toml", "[drive.plant]\nsprocket_teeth = 12\n")).unwrap();
    let meter = twin.config.meter(&twin.source).unwrap();
    let e = Prepared::new(twin, meter, None).unwrap_err().to_string();
    assert!(e.contains("12 teeth") && e.contains("11 teeth"), "{e}");
}

#[test]
fn a_missing_meter_config_is_an_error_naming_it() {
    let twin = TwinConfig::from_source(Source::from_text("dir/t.toml", "meter_config = \"nope.toml\"\n")).unwrap();
    let e = twin.config.meter(&twin.source).unwrap_err().to_string();
    assert!(e.contains("nope.toml"), "{e}");
}
