//! `trial.toml`: what was run (format, kind, device, run settings, provenance).

use crate::TrialError;
use crate::atomic::write_atomic;
use serde::{Deserialize, Serialize};
use std::path::Path;
use toml::de::{DeTable, DeValue};

/// The only format this crate reads and writes: the value of `format` in `trial.toml`.
pub const FORMAT: &str = "canetwin-trial/1";

/// `[run] active_state` when it is absent: the meter runs where the profile's `state` equals this.
pub const DEFAULT_ACTIVE_STATE: &str = "W";

/// File names of a trial folder.
pub mod files {
    /// What was run (required).
    pub const TRIAL_TOML: &str = "trial.toml";
    /// One row per counted rake bar (required).
    pub const FILLS_CSV: &str = "fills.csv";
    /// Hall-sensor rising-edge times (optional).
    pub const HALL_CSV: &str = "hall.csv";
    /// Logged controller and hydraulic signals (optional).
    pub const DRIVE_CSV: &str = "drive.csv";
    /// The speed profile that was followed (optional), unless `[run] profile` names another file.
    pub const PROFILE_CSV: &str = "profile.csv";
    /// Where billets landed along the row (optional).
    pub const ROW_CSV: &str = "row.csv";
}

/// The `format` key: only `"canetwin-trial/1"` exists; any other value is a parse error.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Format {
    /// `"canetwin-trial/1"`, the format described in `shared/spec/trial-format.md`.
    #[default]
    #[serde(rename = "canetwin-trial/1")]
    V1,
}

/// The `kind` key: where the data came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrialKind {
    /// `"measured"`: on a rig or in the field.
    Measured,
    /// `"simulated"`: by the twin.
    Simulated,
}

/// The whole of `trial.toml`. Unknown keys anywhere are an error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialMeta {
    /// Always [`Format::V1`] (`format = "canetwin-trial/1"`); required.
    pub format: Format,
    /// Measured or simulated; required.
    pub kind: TrialKind,
    /// Free text, e.g. `"rig test, 117 deg, 200 billets"`; required (may be empty).
    pub description: String,
    /// `[device]`: the seed meter as run; required.
    pub device: Device,
    /// `[run]`: how it was driven; the section may be absent (then all defaults).
    #[serde(default)]
    pub run: Run,
    /// `[provenance]`: what produced a simulated trial; optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
    /// `[repose]`: the billets' angle of repose measured beside the trial; optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub repose: Option<Repose>,
}

/// `[repose]` of `trial.toml`: the angle of repose of the trial's billets, measured by the paper's
/// hollow-cylinder test (section 2.4: 800 billets in a 0.40-m steel cylinder on a steel floor, lifted at
/// 0.033 m/s, the pile's slope through its axis), one value per repeat.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Repose {
    /// The angle of each repeat (degrees, each in (0, 90)); at least one.
    pub angles_deg: Vec<f64>,
}

impl Repose {
    /// The repeats' mean (degrees).
    pub fn mean_deg(&self) -> f64 {
        self.angles_deg.iter().sum::<f64>() / self.angles_deg.len().max(1) as f64
    }
}

/// `[device]` of `trial.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Device {
    /// Inclination of the lifting chain, degrees (the paper's 97..127°); required, `0 < angle < 180`.
    pub chain_angle_deg: f64,
    /// Number of rake bars on the chain; `bar_index` runs `0..rake_bars_on_chain` in chain order; required,
    /// at least 1.
    pub rake_bars_on_chain: u32,
    /// Billets put in the box at the start, count; optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub billets_loaded: Option<u32>,
    /// Teeth of the drive sprocket, count; optional, at least 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sprocket_teeth: Option<u32>,
    /// Pitch radius of the drive sprocket, m; optional, > 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pitch_radius_m: Option<f64>,
    /// Chain pitch, m; optional, > 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chain_pitch_m: Option<f64>,
    /// Hall-sensor edges per revolution of the drive wheel when healthy, count; optional, at least 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hall_magnets: Option<u32>,
}

/// `[run]` of `trial.toml`. Every key is optional; `setpoint_rpm` and `profile` exclude each other (both
/// absent is allowed: a measured trial may not know its drive).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Run {
    /// Constant drive-wheel speed setpoint, rev/min (1 rev/min = 2π/60 rad/s); optional, > 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub setpoint_rpm: Option<f64>,
    /// File name (in the trial folder, no path) of the speed profile that was followed, e.g.
    /// `"profile.csv"`; optional. When given, that file must exist.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile: Option<String>,
    /// When the chain started, s on the trial's clock; defaults to 0 when absent.
    #[serde(default)]
    pub chain_start_s: f64,
    /// Chain speed per ground speed for ground-speed profiles, (rev/min) per (km/h); required when `profile`
    /// names a ground-speed profile, > 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ratio_rpm_per_kmh: Option<f64>,
    /// The profile `state` in which the meter runs; absent means [`DEFAULT_ACTIVE_STATE`] (`"W"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub active_state: Option<String>,
}

impl Run {
    /// `active_state`, or [`DEFAULT_ACTIVE_STATE`] when absent.
    pub fn active_state(&self) -> &str {
        self.active_state.as_deref().unwrap_or(DEFAULT_ACTIVE_STATE)
    }

    /// The profile file name: `profile` if given, else [`files::PROFILE_CSV`].
    pub fn profile_file(&self) -> &str {
        self.profile.as_deref().unwrap_or(files::PROFILE_CSV)
    }
}

/// `[provenance]` of `trial.toml`: what produced a simulated trial. Every key is optional.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// Configuration file used, e.g. `"config/seed_filling.toml"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config: Option<String>,
    /// SHA-256 of that file, 64 hexadecimal digits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config_sha256: Option<String>,
    /// Random seed of the run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Version of the program that produced the trial.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub version: Option<String>,
}

impl TrialMeta {
    /// Parses and validates `trial.toml` text; `path` names the file in errors.
    pub fn from_toml_str(path: &str, text: &str) -> Result<Self, TrialError> {
        let doc = DeTable::parse(text).ok();
        let root = doc.as_ref().map(|d| d.get_ref());
        let meta: Self = toml::from_str(text).map_err(|e| {
            let offset = e.span().map(|s| s.start);
            let (line, column) = offset.map(|o| line_col(text, o)).unwrap_or((1, 1));
            let message = e.message().trim().to_string();
            let mut key = match (root, offset) {
                (Some(r), Some(o)) => key_path_at(r, o, ""),
                _ => None,
            };
            if let Some(field) = message.strip_prefix("missing field `").and_then(|m| m.split('`').next()) {
                key = Some(match key {
                    Some(table) => format!("{table}.{field}"),
                    None => field.to_string(),
                });
            }
            TrialError::Toml { path: path.into(), line, column, key, message }
        })?;
        let loc = Locator { path, text, root };
        meta.validate(&loc)?;
        Ok(meta)
    }

    /// Reads and validates a `trial.toml` file.
    pub fn read(path: impl AsRef<Path>) -> Result<Self, TrialError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| {
            if source.kind() == std::io::ErrorKind::NotFound {
                TrialError::MissingFile { path: name.clone() }
            } else {
                TrialError::Io { path: name.clone(), action: "read", cause: source }
            }
        })?;
        Self::from_toml_str(&name, &text)
    }

    /// The `trial.toml` text. Fails (naming `trial.toml` and the key) if the values are not admissible or
    /// would not read back exactly.
    pub fn to_toml_string(&self) -> Result<String, TrialError> {
        self.to_toml_named(files::TRIAL_TOML)
    }

    pub(crate) fn to_toml_named(&self, path: &str) -> Result<String, TrialError> {
        let text = toml::to_string(self)
            .map_err(|e| TrialError::Inconsistent { path: path.into(), message: format!("cannot format TOML: {e}") })?;
        let back = Self::from_toml_str(path, &text)?;
        if &back != self {
            return Err(TrialError::Inconsistent {
                path: path.into(),
                message: format!("would read back as {back:?}, not as given {self:?}"),
            });
        }
        Ok(text)
    }

    /// Writes `trial.toml` to `path` atomically (see [`write_atomic`]).
    pub fn write(&self, path: impl AsRef<Path>) -> Result<(), TrialError> {
        let path = path.as_ref();
        let text = self.to_toml_named(&path.display().to_string())?;
        write_atomic(path, text.as_bytes())
    }

    fn validate(&self, loc: &Locator<'_>) -> Result<(), TrialError> {
        let d = &self.device;
        if !(d.chain_angle_deg.is_finite() && d.chain_angle_deg > 0.0 && d.chain_angle_deg < 180.0) {
            return Err(
                loc.invalid("device.chain_angle_deg", format!("{} is not in (0, 180) degrees", d.chain_angle_deg))
            );
        }
        if d.rake_bars_on_chain == 0 {
            return Err(loc.invalid("device.rake_bars_on_chain", "must be at least 1"));
        }
        if d.sprocket_teeth.is_some_and(|z| z < 3) {
            return Err(loc.invalid("device.sprocket_teeth", "must be at least 3"));
        }
        if d.hall_magnets == Some(0) {
            return Err(loc.invalid("device.hall_magnets", "must be at least 1"));
        }
        positive(loc, "device.pitch_radius_m", d.pitch_radius_m, "m")?;
        positive(loc, "device.chain_pitch_m", d.chain_pitch_m, "m")?;

        let r = &self.run;
        positive(loc, "run.setpoint_rpm", r.setpoint_rpm, "rev/min")?;
        if r.setpoint_rpm.is_some() && r.profile.is_some() {
            return Err(loc.invalid("run.profile", "give either `setpoint_rpm` or `profile`, not both"));
        }
        if let Some(p) = &r.profile
            && let Err(m) = check_profile_name(p)
        {
            return Err(loc.invalid("run.profile", m));
        }
        if !r.chain_start_s.is_finite() {
            return Err(loc.invalid("run.chain_start_s", format!("{} is not a finite time in s", r.chain_start_s)));
        }
        positive(loc, "run.ratio_rpm_per_kmh", r.ratio_rpm_per_kmh, "(rev/min)/(km/h)")?;
        if let Some(s) = &r.active_state
            && (s.is_empty() || s.trim() != s)
        {
            return Err(loc.invalid("run.active_state", "must be non-empty, without surrounding spaces"));
        }

        if let Some(r) = &self.repose {
            if r.angles_deg.is_empty() {
                return Err(loc.invalid("repose.angles_deg", "needs at least one angle"));
            }
            if let Some(a) = r.angles_deg.iter().find(|a| !(a.is_finite() && **a > 0.0 && **a < 90.0)) {
                return Err(loc.invalid("repose.angles_deg", format!("{a} is not in (0, 90) degrees")));
            }
        }
        if let Some(p) = &self.provenance
            && let Some(h) = &p.config_sha256
            && !(h.len() == 64 && h.bytes().all(|b| b.is_ascii_hexdigit()))
        {
            return Err(loc.invalid("provenance.config_sha256", "must be 64 hexadecimal digits"));
        }
        Ok(())
    }

    /// A validation error located at `key` of this trial's `trial.toml` text (used for cross-file checks).
    pub(crate) fn invalid_in(path: &str, text: &str, key: &str, message: impl Into<String>) -> TrialError {
        let doc = DeTable::parse(text).ok();
        let loc = Locator { path, text, root: doc.as_ref().map(|d| d.get_ref()) };
        loc.invalid(key, message)
    }
}

/// `[run] profile` must be a plain file name in the trial folder, and not one of the other files.
fn check_profile_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name == "." || name == ".." || name.contains(['/', '\\']) || name.contains('\0') {
        return Err(format!("`{name}` is not a plain file name in the trial folder"));
    }
    let taken = [files::TRIAL_TOML, files::FILLS_CSV, files::HALL_CSV, files::DRIVE_CSV, files::ROW_CSV];
    if taken.contains(&name) {
        return Err(format!("`{name}` is another file of the trial folder"));
    }
    Ok(())
}

fn positive(loc: &Locator<'_>, key: &str, v: Option<f64>, unit: &str) -> Result<(), TrialError> {
    match v {
        Some(x) if !(x.is_finite() && x > 0.0) => Err(loc.invalid(key, format!("{x} {unit} must be finite and > 0"))),
        _ => Ok(()),
    }
}

/// Locates keys of a TOML text for validation errors.
struct Locator<'a> {
    path: &'a str,
    text: &'a str,
    root: Option<&'a DeTable<'a>>,
}

impl Locator<'_> {
    fn invalid(&self, key: &str, message: impl Into<String>) -> TrialError {
        let offset = self.root.and_then(|r| key_offset(r, key));
        let (line, column) = offset.map(|o| line_col(self.text, o)).unwrap_or((1, 1));
        TrialError::InvalidMeta { path: self.path.into(), line, column, key: key.into(), message: message.into() }
    }
}

/// Byte offset of the dotted `key`, or of its deepest table present.
fn key_offset(root: &DeTable<'_>, key: &str) -> Option<usize> {
    let mut table = root;
    let mut found = None;
    for part in key.split('.') {
        let Some((k, v)) = table.iter().find(|(k, _)| k.get_ref() == part) else { break };
        found = Some(k.span().start);
        match v.get_ref() {
            DeValue::Table(t) => table = t,
            _ => break,
        }
    }
    found
}

/// The dotted key whose name or value contains byte `offset` (the deepest such), if any.
fn key_path_at(table: &DeTable<'_>, offset: usize, prefix: &str) -> Option<String> {
    for (k, v) in table.iter() {
        let path = if prefix.is_empty() { k.get_ref().to_string() } else { format!("{prefix}.{}", k.get_ref()) };
        if let DeValue::Table(t) = v.get_ref()
            && let Some(inner) = key_path_at(t, offset, &path)
        {
            return Some(inner);
        }
        if k.span().contains(&offset) || v.span().contains(&offset) {
            return Some(path);
        }
    }
    None
}

/// 1-based line and column (in characters) of byte `offset`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let mut o = offset.min(text.len());
    while !text.is_char_boundary(o) {
        o -= 1;
    }
    let before = &text[..o];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map(|l| l.chars().count()).unwrap_or(0) + 1;
    (line, col)
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "format = \"canetwin-trial/1\"\nkind = \"measured\"\ndescription = \"d\"\n\n[device]\n\
                        chain_angle_deg = 117.0\nrake_bars_on_chain = 10\n";

    #[test]
    fn minimal_parses_with_defaults() {
        let m = TrialMeta::from_toml_str("trial.toml", GOOD).unwrap();
        assert_eq!(m.run, Run::default());
        assert_eq!(m.run.chain_start_s, 0.0);
        assert_eq!(m.run.active_state(), "W");
        assert!(m.provenance.is_none());
    }

    #[test]
    fn missing_key_is_named_with_its_table() {
        let t = GOOD.replace("rake_bars_on_chain = 10\n", "");
        let e = TrialMeta::from_toml_str("trial.toml", &t).unwrap_err().to_string();
        assert!(e.starts_with("trial.toml:5:"), "{e}");
        assert!(e.contains("`device.rake_bars_on_chain`"), "{e}");
    }

    #[test]
    fn invalid_value_is_located_at_its_key() {
        let t = GOOD.replace("rake_bars_on_chain = 10", "rake_bars_on_chain = 0");
        let e = TrialMeta::from_toml_str("trial.toml", &t).unwrap_err().to_string();
        assert_eq!(e, "trial.toml:7:1: `device.rake_bars_on_chain`: must be at least 1");
    }

    #[test]
    fn dotted_keys_are_located_too() {
        let t = "format = \"canetwin-trial/1\"\nkind = \"simulated\"\ndescription = \"\"\n\
                 device = { chain_angle_deg = 117.0, rake_bars_on_chain = 10 }\nrun.setpoint_rpm = -1.0\n";
        let e = TrialMeta::from_toml_str("t.toml", t).unwrap_err().to_string();
        assert_eq!(e, "t.toml:5:5: `run.setpoint_rpm`: -1 rev/min must be finite and > 0");
    }

    #[test]
    fn bad_profile_names() {
        for bad in ["", "../x.csv", "a/b.csv", "fills.csv", ".."] {
            assert!(check_profile_name(bad).is_err(), "{bad}");
        }
        assert!(check_profile_name("speed.csv").is_ok());
    }
}
