//! The configuration files document the defaults exactly, and bad values are reported with file, line
//! and key.

use canetwin_dem::config::Source;
use canetwin_meter::config::{ReposeConfig, ScenarioConfig, SeedFillingConfig};

#[test]
fn the_shipped_files_are_the_defaults() {
    assert_eq!(SeedFillingConfig::embedded().config, SeedFillingConfig::default());
    assert_eq!(ReposeConfig::embedded().config, ReposeConfig::default());
    // An empty file is the defaults too (every key is optional).
    let empty = SeedFillingConfig::from_source(Source::from_text("empty.toml", "")).unwrap();
    assert_eq!(empty.config, SeedFillingConfig::default());
}

#[test]
fn errors_name_file_line_and_key() {
    let e = SeedFillingConfig::from_source(Source::from_text("a.toml", "[chain]\n\nangle_deg = 150.0\n"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("a.toml:3") && e.contains("chain.angle_deg"), "{e}");
    let e =
        SeedFillingConfig::from_source(Source::from_text("b.toml", "[box]\nwidht_m = 0.3\n")).unwrap_err().to_string();
    assert!(e.contains("b.toml:2") && e.contains("widht_m"), "{e}");
    let e = ReposeConfig::from_source(Source::from_text("c.toml", "[measure]\nslices = 0\n")).unwrap_err().to_string();
    assert!(e.contains("c.toml:2") && e.contains("measure.slices"), "{e}");
    let e = SeedFillingConfig::from_source(Source::from_text(
        "d.toml",
        "[simulation]\ncontact_law = { rolling = { kind = \"epsd\", damping_ratio = -1.0 } }\n",
    ))
    .unwrap_err()
    .to_string();
    assert!(e.contains("d.toml:2") && e.contains("contact_law"), "{e}");
    // A chain at rest is refused before the run: it counts no bar, and its trial (set point 0 rev/min)
    // could not be written after the whole run had been simulated.
    let e = SeedFillingConfig::from_source(Source::from_text("e.toml", "[chain]\nspeed_mps = 0.0\n"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("e.toml:2") && e.contains("chain.speed_mps"), "{e}");
    // A material or contact error names the field that is wrong, at its line.
    let e = SeedFillingConfig::from_source(Source::from_text(
        "f.toml",
        "[materials.billet]\npoisson = 0.3\ndensity_kg_m3 = -1.0\nshear_modulus_pa = 1e7\n",
    ))
    .unwrap_err()
    .to_string();
    assert!(e.contains("f.toml:3") && e.contains("materials.billet.density_kg_m3"), "{e}");
    let e = ReposeConfig::from_source(Source::from_text(
        "g.toml",
        "[contact.billet_steel]\nrestitution = 0.5\nstatic_friction = -0.1\nrolling_friction = 0.01\n",
    ))
    .unwrap_err()
    .to_string();
    assert!(e.contains("g.toml:3") && e.contains("contact.billet_steel.static_friction"), "{e}");
}
