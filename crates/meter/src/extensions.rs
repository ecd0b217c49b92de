//! Model extensions of the diagnosis catalogue (`spec/diagnosis.md`), and the config overlay that switches
//! them on.
//!
//! An overlay is a TOML file with one table per mechanism, named as in the catalogue:
//!
//! ```toml
//! format = "canetwin-overlay/1"          # optional
//! [defective_rake_bar]
//! bar_index = 7
//! height_loss_m = 0.012
//! ```
//!
//! `canetwin fill`, `sweep` and `twin` take `--overlay FILE`; `canetwin diagnose` writes one. The same
//! tables may also appear in a seed-filling configuration as `[extensions.<mechanism>]`. The fill-related
//! mechanisms act on the DEM device and, through calibrated effects, on the surrogate; `hall_missing_magnet`,
//! `hall_double_pulse` and `motor_leakage` act on the drive and the Hall sensor (the twin applies them).
//! Every table is optional; an absent table means the mechanism is off.

use canetwin_dem::config::{ConfigError, Source};
use canetwin_dem::math::Real;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Format tag of an overlay file.
pub const OVERLAY_FORMAT: &str = "canetwin-overlay/1";

/// The catalogue's mechanism names, in the catalogue's order (part of the interface).
pub const MECHANISMS: [&str; 8] = [
    "chain_vibration",
    "box_vibration",
    "defective_rake_bar",
    "hall_missing_magnet",
    "hall_double_pulse",
    "motor_leakage",
    "billet_shape",
    "material_parameters",
];

/// Standard gravity used to express vibration as peak acceleration in g (m/s²).
pub const G: Real = 9.81;

/// `chain_vibration`: the rake bars' motion is not the uniform chain's. Either the sprocket's chordal action
/// (`chordal_action = true`: the drive moves the chain at ω·R_p·cos φ, ripple at the tooth frequency z·n/60)
/// or a vibration of the chain along its path (rig vibration): displacement `amplitude_m`·sin(2π f t).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChainVibration {
    /// Chordal action of the drive sprocket on; default false.
    pub chordal_action: bool,
    /// Amplitude of the chain's displacement along its path (m); default 0.
    pub amplitude_m: Real,
    /// Frequency of that vibration (Hz); default 0.
    pub frequency_hz: Real,
}

impl ChainVibration {
    /// Peak acceleration of the along-chain vibration in g: A (2π f)² / g (dimensionless).
    pub fn vibration_g(&self) -> Real {
        vibration_g(self.amplitude_m, self.frequency_hz)
    }

    /// Peak along-chain acceleration of the chordal action in g at drive-wheel speed `rpm`:
    /// ω² R_p sin(π/z) / g for a sprocket of pitch radius `pitch_radius_m` (m) and `teeth` teeth; 0 when
    /// chordal action is off.
    pub fn chordal_g(&self, rpm: Real, pitch_radius_m: Real, teeth: u32) -> Real {
        if !self.chordal_action {
            return 0.0;
        }
        let w = rpm * std::f64::consts::TAU / 60.0;
        w * w * pitch_radius_m * (std::f64::consts::PI / Real::from(teeth)).sin() / G
    }
}

/// `box_vibration`: base excitation of the seed box (its walls and floor), vertical displacement
/// `amplitude_m`·sin(2π f t).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BoxVibration {
    /// Amplitude (m); default 0.
    pub amplitude_m: Real,
    /// Frequency (Hz); default 0.
    pub frequency_hz: Real,
}

impl BoxVibration {
    /// Peak acceleration in g: A (2π f)² / g (dimensionless).
    pub fn vibration_g(&self) -> Real {
        vibration_g(self.amplitude_m, self.frequency_hz)
    }
}

/// Peak acceleration in g of a sinusoidal displacement of amplitude `amplitude_m` (m) at `frequency_hz` (Hz).
pub fn vibration_g(amplitude_m: Real, frequency_hz: Real) -> Real {
    let w = std::f64::consts::TAU * frequency_hz;
    amplitude_m * w * w / G
}

/// `defective_rake_bar`: one bar's pocket made shallower (the bar bent or worn down).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DefectiveRakeBar {
    /// Which bar (0 … rake_bars − 1, in chain order); default 0.
    pub bar_index: u32,
    /// Loss of the bar's height above the chain surface (m); default 0.
    pub height_loss_m: Real,
}

/// `hall_missing_magnet`: one magnet of the Hall wheel gives no edge.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HallMissingMagnet {
    /// Magnet index (0 … N − 1; magnet k at 2πk/N of the wheel's angle from the start); default 0.
    pub magnet_index: u32,
}

/// `hall_double_pulse`: spurious second edges (EMI, a bouncing sensor).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HallDoublePulse {
    /// Probability per edge of a spurious second edge (0 … 1); default 0.
    pub probability: Real,
}

/// `motor_leakage`: a worn motor's internal leakage.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotorLeakage {
    /// Leakage coefficient C_leak (m³/(s·Pa)); replaces the drive's `leakage_m3_per_s_pa`; default 0 =
    /// unchanged.
    pub leakage_m3_per_s_pa: Real,
}

/// `billet_shape`: billets other than the baseline's straight 3-sphere clumps.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BilletShape {
    /// Billet length parameter (m; the config's `billets.length_m`); default 0 = unchanged.
    pub length_m: Real,
    /// Mean sphere diameter (m; `billets.diameter_mean_m`); default 0 = unchanged.
    pub diameter_mean_m: Real,
    /// Share of billets that are bent (0 … 1); default 0.
    pub bent_fraction: Real,
    /// Bend of a bent billet: angle between its two halves' axes (degrees); default 0.
    pub bend_deg: Real,
}

/// `material_parameters`: the billets' material and contact parameters as factors on the configuration's
/// values (1 = unchanged), and the billet density.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MaterialParameters {
    /// Factor on the billet–billet static friction; default 1.
    pub billet_billet_friction_factor: Real,
    /// Factor on the billet–steel static friction; default 1.
    pub billet_steel_friction_factor: Real,
    /// Factor on both rolling frictions; default 1.
    pub rolling_friction_factor: Real,
    /// Factor on both restitution coefficients; default 1.
    pub restitution_factor: Real,
    /// Billet density (kg/m³); default 0 = unchanged (the paper's 244.67 looks like a bulk density).
    pub billet_density_kg_m3: Real,
}

impl Default for MaterialParameters {
    fn default() -> Self {
        Self {
            billet_billet_friction_factor: 1.0,
            billet_steel_friction_factor: 1.0,
            rolling_friction_factor: 1.0,
            restitution_factor: 1.0,
            billet_density_kg_m3: 0.0,
        }
    }
}

/// The active model extensions (all off by default). As an overlay file it may carry `format`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Extensions {
    /// `canetwin-overlay/1` in an overlay file (optional).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    /// `[chain_vibration]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chain_vibration: Option<ChainVibration>,
    /// `[box_vibration]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub box_vibration: Option<BoxVibration>,
    /// `[defective_rake_bar]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub defective_rake_bar: Option<DefectiveRakeBar>,
    /// `[hall_missing_magnet]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hall_missing_magnet: Option<HallMissingMagnet>,
    /// `[hall_double_pulse]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hall_double_pulse: Option<HallDoublePulse>,
    /// `[motor_leakage]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub motor_leakage: Option<MotorLeakage>,
    /// `[billet_shape]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub billet_shape: Option<BilletShape>,
    /// `[material_parameters]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub material_parameters: Option<MaterialParameters>,
}

fn finite_nonneg(x: Real) -> bool {
    x.is_finite() && x >= 0.0
}

impl Extensions {
    /// Reads and validates an overlay file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::from_source(&Source::read(path)?)
    }

    /// Parses and validates an overlay's text.
    pub fn from_source(src: &Source) -> Result<Self, ConfigError> {
        let e: Self = src.parse()?;
        e.validate(src, "")?;
        Ok(e)
    }

    /// Whether no mechanism is on.
    pub fn is_empty(&self) -> bool {
        self.active().is_empty()
    }

    /// Names of the mechanisms present, in catalogue order.
    pub fn active(&self) -> Vec<&'static str> {
        let on = [
            self.chain_vibration.is_some(),
            self.box_vibration.is_some(),
            self.defective_rake_bar.is_some(),
            self.hall_missing_magnet.is_some(),
            self.hall_double_pulse.is_some(),
            self.motor_leakage.is_some(),
            self.billet_shape.is_some(),
            self.material_parameters.is_some(),
        ];
        MECHANISMS.iter().zip(on).filter(|(_, on)| *on).map(|(m, _)| *m).collect()
    }

    /// These extensions with `other`'s tables laid over them (a table in `other` replaces this one's).
    pub fn overlaid(&self, other: &Extensions) -> Extensions {
        Extensions {
            format: None,
            chain_vibration: other.chain_vibration.clone().or_else(|| self.chain_vibration.clone()),
            box_vibration: other.box_vibration.clone().or_else(|| self.box_vibration.clone()),
            defective_rake_bar: other.defective_rake_bar.clone().or_else(|| self.defective_rake_bar.clone()),
            hall_missing_magnet: other.hall_missing_magnet.clone().or_else(|| self.hall_missing_magnet.clone()),
            hall_double_pulse: other.hall_double_pulse.clone().or_else(|| self.hall_double_pulse.clone()),
            motor_leakage: other.motor_leakage.clone().or_else(|| self.motor_leakage.clone()),
            billet_shape: other.billet_shape.clone().or_else(|| self.billet_shape.clone()),
            material_parameters: other.material_parameters.clone().or_else(|| self.material_parameters.clone()),
        }
    }

    /// The overlay file's text (`format` first, then one table per active mechanism).
    pub fn to_toml(&self) -> String {
        let mut e = self.clone();
        e.format = Some(OVERLAY_FORMAT.into());
        toml::to_string(&e).expect("extensions serialise")
    }

    /// Checks every value; keys are reported under `prefix` (e.g. `extensions.` in a seed-filling config).
    pub fn validate(&self, src: &Source, prefix: &str) -> Result<(), ConfigError> {
        let bad = |key: &str, msg: &str| Err(src.invalid(&format!("{prefix}{key}"), msg));
        if let Some(f) = &self.format
            && f != OVERLAY_FORMAT
        {
            return bad("format", &format!("must be \"{OVERLAY_FORMAT}\" (got \"{f}\")"));
        }
        if let Some(c) = &self.chain_vibration {
            if !finite_nonneg(c.amplitude_m) || c.amplitude_m > 0.02 {
                return bad("chain_vibration.amplitude_m", "must be in [0, 0.02] m");
            }
            if !finite_nonneg(c.frequency_hz) || c.frequency_hz > 500.0 {
                return bad("chain_vibration.frequency_hz", "must be in [0, 500] Hz");
            }
            if c.amplitude_m > 0.0 && c.frequency_hz == 0.0 {
                return bad("chain_vibration.frequency_hz", "must be > 0 when amplitude_m > 0");
            }
        }
        if let Some(b) = &self.box_vibration {
            if !finite_nonneg(b.amplitude_m) || b.amplitude_m > 0.02 {
                return bad("box_vibration.amplitude_m", "must be in [0, 0.02] m");
            }
            if !finite_nonneg(b.frequency_hz) || b.frequency_hz > 500.0 {
                return bad("box_vibration.frequency_hz", "must be in [0, 500] Hz");
            }
            if b.amplitude_m > 0.0 && b.frequency_hz == 0.0 {
                return bad("box_vibration.frequency_hz", "must be > 0 when amplitude_m > 0");
            }
        }
        if let Some(d) = &self.defective_rake_bar
            && !finite_nonneg(d.height_loss_m)
        {
            return bad("defective_rake_bar.height_loss_m", "must be >= 0");
        }
        if let Some(d) = &self.hall_double_pulse
            && !(d.probability.is_finite() && (0.0..=1.0).contains(&d.probability))
        {
            return bad("hall_double_pulse.probability", "must be in [0, 1]");
        }
        if let Some(m) = &self.motor_leakage
            && !finite_nonneg(m.leakage_m3_per_s_pa)
        {
            return bad("motor_leakage.leakage_m3_per_s_pa", "must be >= 0");
        }
        if let Some(s) = &self.billet_shape {
            if !finite_nonneg(s.length_m) {
                return bad("billet_shape.length_m", "must be >= 0");
            }
            if !finite_nonneg(s.diameter_mean_m) {
                return bad("billet_shape.diameter_mean_m", "must be >= 0");
            }
            if !(s.bent_fraction.is_finite() && (0.0..=1.0).contains(&s.bent_fraction)) {
                return bad("billet_shape.bent_fraction", "must be in [0, 1]");
            }
            if !(s.bend_deg.is_finite() && (0.0..=90.0).contains(&s.bend_deg)) {
                return bad("billet_shape.bend_deg", "must be in [0, 90] degrees");
            }
        }
        if let Some(m) = &self.material_parameters {
            for (k, v) in [
                ("billet_billet_friction_factor", m.billet_billet_friction_factor),
                ("billet_steel_friction_factor", m.billet_steel_friction_factor),
                ("rolling_friction_factor", m.rolling_friction_factor),
                ("restitution_factor", m.restitution_factor),
            ] {
                if !(v.is_finite() && v > 0.0 && v <= 5.0) {
                    return bad(&format!("material_parameters.{k}"), "must be in (0, 5]");
                }
            }
            if !finite_nonneg(m.billet_density_kg_m3) {
                return bad("material_parameters.billet_density_kg_m3", "must be >= 0");
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlay_round_trips_and_names_bad_keys() {
        let text = "format = \"canetwin-overlay/1\"\n[defective_rake_bar]\nbar_index = 7\nheight_loss_m = 0.012\n";
        let e = Extensions::from_source(&Source::from_text("o.toml", text)).unwrap();
        assert_eq!(e.active(), vec!["defective_rake_bar"]);
        let back = Extensions::from_source(&Source::from_text("o.toml", &e.to_toml())).unwrap();
        assert_eq!(back.defective_rake_bar, e.defective_rake_bar);
        let err = Extensions::from_source(&Source::from_text("o.toml", "[hall_double_pulse]\nprobability = 2.0\n"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("o.toml") && err.contains("hall_double_pulse.probability") && err.contains("o.toml:2"),
            "{err}"
        );
        let err = Extensions::from_source(&Source::from_text("o.toml", "[box_vibration]\namplitude = 1\n"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("amplitude"), "{err}");
        assert!(Extensions::from_source(&Source::from_text("o.toml", "[warp_drive]\n")).is_err());
    }

    #[test]
    fn vibration_in_g() {
        // 1 mm at 20 Hz: 0.001 (40π)² / 9.81 = 1.61 g.
        assert!((vibration_g(0.001, 20.0) - 1.6095).abs() < 1e-3);
        let c = ChainVibration { chordal_action: true, ..Default::default() };
        // 90 rpm, R_p 0.0902, z 11: 9.4248² · 0.0902 · sin(π/11) / 9.81 = 0.2308 g.
        assert!((c.chordal_g(90.0, 0.0902, 11) - 0.2308).abs() < 1e-3);
    }
}
