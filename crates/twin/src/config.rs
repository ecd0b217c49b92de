//! `config/twin.toml`: the co-simulation's configuration (the seed meter's own file is referenced).

use crate::cosim::{ChainMode, Jam};
use crate::profile::{ColumnMap, SpeedUnit, TimeFormat};
use canetwin_dem::config::{ConfigError, Source};
use canetwin_drive::DriveConfig;
use canetwin_meter::config::{Loaded, ScenarioConfig, SeedFillingConfig};
use canetwin_meter::surrogate::SurrogateFile;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which fill side the twin runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fidelity {
    /// The DEM seed meter.
    Dem,
    /// No billets: the drive and the controller alone (plant and controller work).
    Empty,
    /// The calibrated surrogate fill model (`config/surrogate.toml`): hours of replay in seconds.
    Surrogate,
}

/// `[twin]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TwinSection {
    /// Fill side (default `dem`).
    pub fidelity: Fidelity,
    /// Simulated time (s; default 20).
    pub duration_s: f64,
    /// When the chain starts (s; default 4: the 200 billets are generated at 60/s and settle first).
    /// Overrides the seed meter's `[chain] start_s`.
    pub chain_start_s: f64,
    /// `closed`: the controller follows the setpoint through the hydraulics (default); `imposed`: the
    /// demanded rpm is imposed on the wheel (open loop).
    pub mode: ChainMode,
    /// Pace simulated time to the wall clock (default false: as fast as possible).
    pub realtime: bool,
    /// Keep a `drive.csv` row this often (s; default 0.01 = every control period).
    pub record_every_s: f64,
    /// Write every Hall edge to `hall.csv` (default true).
    pub keep_hall: bool,
    /// Chain setpoint without a profile (rpm; default 90).
    pub setpoint_rpm: f64,
    /// Ground speed without a profile (km/h; default 6.5).
    pub ground_speed_kmh: f64,
    /// Target planting rate (billets per metre of row; default 0 = off: the setpoint is given). When > 0
    /// the controller computes the setpoint from ground speed.
    pub planting_rate_per_m: f64,
    /// Billets a bar is expected to carry, for the planting rate and the row's nominal spacing (default 1.3).
    pub billets_per_bar: f64,
    /// Chain rpm per km/h for ground-speed profiles (default 13.85: 90 rpm at 6.5 km/h).
    pub ratio_rpm_per_kmh: f64,
    /// Time from leaving the top sprocket to landing on the row (s; default 0.25: the seeding channel).
    pub drop_delay_s: f64,
    /// The surrogate fidelity's calibrated model, relative to this file; empty (default): the embedded
    /// `config/surrogate.toml`, calibrated for the default seed meter.
    pub surrogate: String,
    /// Step of the surrogate fidelity (s; default 0.001: the drive sub-steps within it).
    pub surrogate_time_step_s: f64,
    /// Moving mass of the chain and its bars (kg; default 4: about two thirds of the drive's reflected
    /// inertia 0.05 kg·m² at the 0.0889-m lever). A `chain_vibration` of amplitude A at f loads the drive with
    /// this mass × A (2πf)² along the chain.
    pub chain_mass_kg: f64,
}

impl Default for TwinSection {
    fn default() -> Self {
        Self {
            fidelity: Fidelity::Dem,
            duration_s: 20.0,
            chain_start_s: 4.0,
            mode: ChainMode::Closed,
            realtime: false,
            record_every_s: 0.01,
            keep_hall: true,
            setpoint_rpm: 90.0,
            ground_speed_kmh: 6.5,
            planting_rate_per_m: 0.0,
            billets_per_bar: 1.3,
            ratio_rpm_per_kmh: 13.85,
            drop_delay_s: 0.25,
            surrogate: String::new(),
            surrogate_time_step_s: 0.001,
            chain_mass_kg: 4.0,
        }
    }
}

/// Speed estimator of the built-in controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorChoice {
    /// Period between edges.
    T,
    /// Edges per window.
    M,
    /// M/T method.
    Mt,
    /// T-method with each period judged against the prediction (missing and spurious edges repaired).
    Robust,
}

/// Anti-windup of the built-in PI.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AntiWindupChoice {
    /// Back-calculation with `tracking_gain_per_s`.
    BackCalculation,
    /// Conditional integration (clamping).
    Clamping,
}

/// `[controller]`: the built-in controller (`canetwin-control`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSection {
    /// Control period (s; default 0.01).
    pub period_s: f64,
    /// Speed estimator (default `robust`).
    pub estimator: EstimatorChoice,
    /// Proportional gain (valve fraction per rpm; default 0.0003 ≈ ki · τ_valve: the PI zero near the
    /// valve's pole).
    pub kp: f64,
    /// Integral gain (valve fraction per rpm·s; default 0.01: integral time constant 1/(200·ki) = 0.5 s).
    /// The feed-forward does the fast part; a faster integrator winds up on the tracking lag of a ramp
    /// and overshoots (the line's 11 Hz resonance has a damping ratio of only 0.15).
    pub ki: f64,
    /// Feed-forward (valve fraction per rpm of setpoint; default 0.005 = 1/200: full valve gives 200 rpm).
    pub feedforward_per_rpm: f64,
    /// Setpoint ramp limit (rpm/s; default 200, 0 = none): a setpoint step through the feed-forward would
    /// ring the line's resonance (47 % overshoot in the linear model).
    pub ramp_rpm_per_s: f64,
    /// Anti-windup (default `back_calculation`).
    pub anti_windup: AntiWindupChoice,
    /// Back-calculation tracking gain (1/s; default 33 = ki/kp).
    pub tracking_gain_per_s: f64,
    /// T-method and M/T timeout to zero speed (s; default 0.5).
    pub timeout_s: f64,
    /// M-method window (s; default 0.5).
    pub window_s: f64,
    /// The robust estimator averages the last revolution's periods (default false). Averaging cancels
    /// magnet spacing errors exactly but delays the estimate by half a revolution (0.33 s at 90 rpm),
    /// which makes the default loop (τ ≈ 0.17 s) oscillate; without it each period is used alone.
    pub average_revolution: bool,
    /// No Hall edge for this long with the valve open: safe state (s; default 1.0).
    pub stuck_timeout_s: f64,
    /// Setpoints below this stop the chain (rpm; default 10: the slowest speed the estimators can see,
    /// 60 / (12 magnets × 0.5 s timeout); slower, the estimate reads 0 and the safe state would trip).
    pub min_rpm: f64,
    /// Leave the safe state when the demand goes off (a headland), so that the next pass tries again
    /// (default true).
    pub rearm_when_off: bool,
}

impl Default for ControllerSection {
    fn default() -> Self {
        Self {
            period_s: 0.01,
            estimator: EstimatorChoice::Robust,
            kp: 0.0003,
            ki: 0.01,
            feedforward_per_rpm: 0.005,
            ramp_rpm_per_s: 200.0,
            anti_windup: AntiWindupChoice::BackCalculation,
            tracking_gain_per_s: 33.0,
            timeout_s: 0.5,
            window_s: 0.5,
            average_revolution: false,
            stuck_timeout_s: 1.0,
            min_rpm: 10.0,
            rearm_when_off: true,
        }
    }
}

/// `[profile]`: how a replayed profile (`--profile FILE`) is read and followed. Defaults read a
/// trial-format `profile.csv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProfileSection {
    /// Time column (default `t_s`).
    pub time_column: String,
    /// Its format (default `seconds`; or `datetime`, `YYYY-MM-DD HH:MM:SS`).
    pub time_format: TimeFormat,
    /// Speed column; empty (default): whichever of `rpm`, `ground_speed_kmh`, `ground_speed_mps` the file has.
    pub speed_column: String,
    /// Unit of a named speed column (default `rpm`; `kmh`, `mps`).
    pub speed_unit: SpeedUnit,
    /// State column; empty (default): `state` if the file has it, else every row is working.
    pub state_column: String,
    /// The state in which the meter runs (default `W`).
    pub active_state: String,
    /// Sampling intervals longer than this are gaps, held and reported (s; default 0 = 1.5 × the median).
    pub gap_s: f64,
    /// Profile time at the chain start (s; default 0): replay a slice from here.
    pub offset_s: f64,
}

impl Default for ProfileSection {
    fn default() -> Self {
        let m = ColumnMap::default();
        Self {
            time_column: m.time_column,
            time_format: m.time_format,
            speed_column: m.speed_column,
            speed_unit: m.speed_unit,
            state_column: m.state_column,
            active_state: m.active_state,
            gap_s: m.gap_s,
            offset_s: 0.0,
        }
    }
}

impl ProfileSection {
    /// The column mapping for [`crate::profile::SpeedProfile::read`].
    pub fn columns(&self) -> ColumnMap {
        ColumnMap {
            time_column: self.time_column.clone(),
            time_format: self.time_format,
            speed_column: self.speed_column.clone(),
            speed_unit: self.speed_unit,
            state_column: self.state_column.clone(),
            active_state: self.active_state.clone(),
            gap_s: self.gap_s,
        }
    }
}

/// The whole `twin.toml`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TwinConfig {
    /// The seed meter's configuration, relative to this file; empty (default): the embedded
    /// `seed_filling.toml`.
    pub meter_config: String,
    /// The run.
    pub twin: TwinSection,
    /// The built-in controller.
    pub controller: ControllerSection,
    /// Profile replay.
    pub profile: ProfileSection,
    /// The hydraulic drive and the Hall sensor (`canetwin-drive`).
    pub drive: DriveConfig,
    /// A jammed bar.
    pub jam: Jam,
}

fn check(src: &Source, ok: bool, key: &str, msg: &str) -> Result<(), ConfigError> {
    if ok { Ok(()) } else { Err(src.invalid(key, msg)) }
}

fn pos(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

fn nonneg(x: f64) -> bool {
    x.is_finite() && x >= 0.0
}

impl ScenarioConfig for TwinConfig {
    const EMBEDDED: (&'static str, &'static str) = ("config/twin.toml", include_str!("../../../config/twin.toml"));

    fn validate(&self, src: &Source) -> Result<(), ConfigError> {
        let t = &self.twin;
        check(src, pos(t.duration_s), "twin.duration_s", "must be > 0")?;
        check(src, nonneg(t.chain_start_s), "twin.chain_start_s", "must be >= 0")?;
        check(src, nonneg(t.record_every_s), "twin.record_every_s", "must be >= 0")?;
        // A constant setpoint of 0 would simulate a chain at rest and then fail to write its trial (whose
        // `run.setpoint_rpm` is > 0); a profile's rows may be 0 (headlands).
        check(
            src,
            pos(t.setpoint_rpm) && t.setpoint_rpm <= 1000.0,
            "twin.setpoint_rpm",
            "must be in (0, 1000] (a chain at rest: a profile with rpm 0)",
        )?;
        check(src, nonneg(t.ground_speed_kmh), "twin.ground_speed_kmh", "must be >= 0")?;
        check(src, nonneg(t.planting_rate_per_m), "twin.planting_rate_per_m", "must be >= 0")?;
        check(src, pos(t.billets_per_bar), "twin.billets_per_bar", "must be > 0")?;
        check(src, pos(t.ratio_rpm_per_kmh), "twin.ratio_rpm_per_kmh", "must be > 0")?;
        check(src, nonneg(t.drop_delay_s), "twin.drop_delay_s", "must be >= 0")?;
        check(src, nonneg(t.chain_mass_kg), "twin.chain_mass_kg", "must be >= 0")?;
        check(
            src,
            pos(t.surrogate_time_step_s) && t.surrogate_time_step_s <= 0.01,
            "twin.surrogate_time_step_s",
            "must be in (0, 0.01]",
        )?;
        let c = &self.controller;
        check(src, pos(c.period_s) && c.period_s <= 1.0, "controller.period_s", "must be in (0, 1]")?;
        check(src, (c.period_s * 1e9).fract().abs() < 1e-3, "controller.period_s", "must be whole nanoseconds")?;
        // The drive log is written at control instants: another interval would be rounded without a word.
        let periods = t.record_every_s / c.period_s;
        check(
            src,
            t.record_every_s == 0.0 || (periods >= 0.5 && (periods - periods.round()).abs() < 1e-6),
            "twin.record_every_s",
            &format!("must be 0 (every control period) or a multiple of controller.period_s ({} s)", c.period_s),
        )?;
        for (k, v) in [("kp", c.kp), ("ki", c.ki), ("feedforward_per_rpm", c.feedforward_per_rpm)] {
            check(src, nonneg(v), &format!("controller.{k}"), "must be >= 0")?;
        }
        check(src, nonneg(c.ramp_rpm_per_s), "controller.ramp_rpm_per_s", "must be >= 0 (0 = no limit)")?;
        check(src, nonneg(c.tracking_gain_per_s), "controller.tracking_gain_per_s", "must be >= 0")?;
        for (k, v) in [("timeout_s", c.timeout_s), ("window_s", c.window_s), ("stuck_timeout_s", c.stuck_timeout_s)] {
            check(src, pos(v), &format!("controller.{k}"), "must be > 0")?;
        }
        check(src, nonneg(c.min_rpm), "controller.min_rpm", "must be >= 0")?;
        check(src, nonneg(self.profile.offset_s), "profile.offset_s", "must be >= 0")?;
        check(src, nonneg(self.profile.gap_s), "profile.gap_s", "must be >= 0 (0 = 1.5 x the median interval)")?;
        check(src, !self.profile.time_column.is_empty(), "profile.time_column", "must not be empty")?;
        let j = &self.jam;
        check(src, j.at_s.is_finite(), "jam.at_s", "must be a number (negative: no jam)")?;
        check(src, pos(j.stiffness_n_per_m), "jam.stiffness_n_per_m", "must be > 0")?;
        check(src, nonneg(j.damping_n_s_per_m), "jam.damping_n_s_per_m", "must be >= 0")?;
        self.drive.validate().map_err(|e| src.invalid(e.key, e.message))?;
        Ok(())
    }
}

impl TwinConfig {
    /// The surrogate model: the file named by `[twin] surrogate` (relative to the twin config's folder),
    /// or the embedded `config/surrogate.toml`. Returns the model and its name.
    pub fn surrogate(&self, twin_source: &Source) -> Result<(SurrogateFile, String), ConfigError> {
        let (name, text) = if self.twin.surrogate.is_empty() {
            let (n, t) = crate::surrogate::EMBEDDED;
            (format!("{n} (embedded)"), t.to_string())
        } else {
            let base = Path::new(&twin_source.path).parent().unwrap_or(Path::new(""));
            let path = base.join(&self.twin.surrogate);
            let src = Source::read(&path)?;
            (src.path, src.text)
        };
        let file =
            SurrogateFile::parse(&name, &text).map_err(|message| twin_source.invalid("twin.surrogate", message))?;
        Ok((file, name))
    }

    /// The seed meter's configuration: the file named by `meter_config` (relative to the twin config's
    /// folder), or the embedded default; its chain start is the twin's.
    pub fn meter(&self, twin_source: &Source) -> Result<Loaded<SeedFillingConfig>, ConfigError> {
        let mut m = if self.meter_config.is_empty() {
            SeedFillingConfig::embedded()
        } else {
            let base = Path::new(&twin_source.path).parent().unwrap_or(Path::new(""));
            SeedFillingConfig::load(&base.join(&self.meter_config))?
        };
        m.config.chain.start_s = self.twin.chain_start_s;
        Ok(m)
    }
}
