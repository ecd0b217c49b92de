//! Configuration of the drive, embedded by the twin as the `[drive]` section of its TOML: `[drive.plant]`,
//! `[drive.faults]`, `[drive.hall]` and `[drive.hall.faults]`. Every field has a default (`spec/drive.md`'s);
//! unknown keys are rejected; [`DriveConfig::validate`] names the offending key.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::fmt::Display;

/// `[drive]`: the hydraulic plant, its faults and the Hall sensor.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveConfig {
    /// `[drive.plant]`: valve, line, motor, friction, chain and sprocket; default `spec/drive.md`'s table.
    pub plant: PlantParams,
    /// `[drive.faults]`: faults of the plant; default none.
    pub faults: PlantFaults,
    /// `[drive.hall]`: the Hall speed sensor and its faults; default 12 magnets, 1 MHz timer, 20 µs jitter.
    pub hall: HallConfig,
}

/// `[drive.plant]`: parameters of the valve, hydraulic line, orbital motor and chain (SI units).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantParams {
    /// Motor displacement D (m³/rev); default 50e-6 (50 cm³/rev). D_r = D/2π per radian.
    pub displacement_m3_per_rev: f64,
    /// Internal leakage coefficient C_leak (m³/(s·Pa)), leakage flow C_leak·p; default 5e-12.
    pub leakage_m3_per_s_pa: f64,
    /// Coulomb friction of the motor at zero pressure T_c0 (N·m); default 1.5.
    pub coulomb_nm: f64,
    /// Pressure share of the Coulomb friction c_f (dimensionless despite the suffix): the motor's Coulomb
    /// friction is T_c = T_c0 + c_f·D_r·p; default 0.01.
    pub coulomb_per_pressure_nm: f64,
    /// Viscous friction of the motor b (N·m·s/rad); default 0.05. Must be > 0.
    pub viscous_nms_per_rad: f64,
    /// Static (breakaway) friction as a multiple of the Coulomb friction of the motor (≥ 1); default 1.3.
    pub breakaway_ratio: f64,
    /// Stribeck speed ω_s (rad/s): the breakaway excess decays as exp(−|ω|/ω_s); default 0.5 (≈ 5 rpm, so
    /// it is gone at the 90 rpm operating point: exp(−18.8) ≈ 7e-9).
    pub stribeck_speed_rad_s: f64,
    /// Volume of the line between valve and motor V (m³); default 2e-4.
    pub line_volume_m3: f64,
    /// Effective bulk modulus of oil, hose and entrained air β_e (Pa); default 0.8e9.
    pub bulk_modulus_pa: f64,
    /// Flow of the fully open valve Q_max (m³/s); default 1.6667e-4 (10 L/min).
    pub valve_max_flow_m3_s: f64,
    /// Bandwidth of the spool f_v (Hz): first-order lag with τ_v = 1/(2π f_v); default 5.
    pub valve_bandwidth_hz: f64,
    /// Relief-valve pressure p_relief (Pa): an ideal relief caps the line pressure there; default 16e6.
    pub relief_pa: f64,
    /// Supply pressure p_s at the valve's inlet (Pa); default 20e6 (above the relief, so it never limits
    /// the healthy plant). See `compensator_margin_pa`.
    pub supply_pa: f64,
    /// Pressure margin of the valve's compensator Δp_m (Pa); default 1e6. The pressure-compensated valve
    /// delivers its spool flow q_v while p ≤ p_s − Δp_m; above, the flow falls linearly to 0 at p = p_s:
    /// Q_in = q_v · clamp((p_s − p)/Δp_m, 0, 1) (no reverse flow into the supply).
    pub compensator_margin_pa: f64,
    /// Inertia reflected to the motor shaft J (motor, sprockets, chain, bars) (kg·m²); default 0.05.
    pub inertia_kgm2: f64,
    /// Coulomb friction of the chain on its guides and the idler, at the drive sprocket (N·m); default 1.0.
    pub chain_coulomb_nm: f64,
    /// Viscous friction of the chain at the drive sprocket (N·m·s/rad); default 0.02.
    pub chain_viscous_nms_per_rad: f64,
    /// Teeth of the drive sprocket z; default 11.
    pub sprocket_teeth: u32,
    /// Chain pitch p (m); default 0.0508 (pitch radius p/(2 sin(π/z)) = 0.0902 m).
    pub chain_pitch_m: f64,
    /// Chordal action of the sprocket (chain speed ω·R_p·cos φ, a ≈ 4 % ripple at z = 11); default false:
    /// the baseline moves the chain uniformly at ω·z·p/(2π), like the paper's model.
    pub chordal_action: bool,
}

impl Default for PlantParams {
    fn default() -> Self {
        Self {
            displacement_m3_per_rev: 50e-6,
            leakage_m3_per_s_pa: 5e-12,
            coulomb_nm: 1.5,
            coulomb_per_pressure_nm: 0.01,
            viscous_nms_per_rad: 0.05,
            breakaway_ratio: 1.3,
            stribeck_speed_rad_s: 0.5,
            line_volume_m3: 2e-4,
            bulk_modulus_pa: 0.8e9,
            valve_max_flow_m3_s: 10e-3 / 60.0,
            valve_bandwidth_hz: 5.0,
            relief_pa: 16e6,
            supply_pa: 20e6,
            compensator_margin_pa: 1e6,
            inertia_kgm2: 0.05,
            chain_coulomb_nm: 1.0,
            chain_viscous_nms_per_rad: 0.02,
            sprocket_teeth: 11,
            chain_pitch_m: 0.0508,
            chordal_action: false,
        }
    }
}

impl PlantParams {
    /// Displacement per radian D_r = D/2π (m³/rad); 7.958e-6 at the defaults.
    pub fn displacement_m3_per_rad(&self) -> f64 {
        self.displacement_m3_per_rev / (2.0 * PI)
    }

    /// Pitch radius of the sprocket R_p = p/(2 sin(π/z)) (m); 0.0902 at the defaults.
    pub fn pitch_radius_m(&self) -> f64 {
        self.chain_pitch_m / (2.0 * (PI / f64::from(self.sprocket_teeth)).sin())
    }

    /// Mean lever of the chain on the wheel z·p/(2π) (m): chain travel per radian, 0.0889 at the defaults.
    pub fn mean_lever_m(&self) -> f64 {
        f64::from(self.sprocket_teeth) * self.chain_pitch_m / (2.0 * PI)
    }

    /// Time constant of the spool τ_v = 1/(2π f_v) (s); 31.8 ms at the defaults.
    pub fn valve_time_constant_s(&self) -> f64 {
        1.0 / (2.0 * PI * self.valve_bandwidth_hz)
    }
}

/// `[drive.faults]`: faults of the plant (the Hall sensor's are in `[drive.hall.faults]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantFaults {
    /// Sticking spool: a command u (fraction of Q_max) below this does not move the spool (target flow 0);
    /// at or above it the spool goes to u·Q_max. In [0, 1); default 0 (none).
    pub valve_dead_band: f64,
    /// Frozen spool: from this time (s) the spool flow stays where it was, whatever the command; default
    /// none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub valve_stuck_from_s: Option<f64>,
    /// Supply loss: from this time (s) the supply pressure is `supply_loss_pa`; default none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub supply_loss_from_s: Option<f64>,
    /// Supply pressure after the loss (Pa); default 0 (the tractor's supply gone).
    pub supply_loss_pa: f64,
    /// Worn motor: the leakage is this multiple of `leakage_m3_per_s_pa` (a worn motor is 5–20×); default 1.
    pub leakage_factor: f64,
}

impl Default for PlantFaults {
    fn default() -> Self {
        Self {
            valve_dead_band: 0.0,
            valve_stuck_from_s: None,
            supply_loss_from_s: None,
            supply_loss_pa: 0.0,
            leakage_factor: 1.0,
        }
    }
}

impl PlantFaults {
    /// The parameters the plant sees at time `t_s` (s) under these faults: leakage × `leakage_factor`, the
    /// supply pressure after a loss that has begun. For the analytic helpers ([`crate::steady_state`] …).
    pub fn effective_params(&self, params: &PlantParams, t_s: f64) -> PlantParams {
        let mut p = params.clone();
        p.leakage_m3_per_s_pa *= self.leakage_factor;
        if self.supply_lost(t_s) {
            p.supply_pa = self.supply_loss_pa;
        }
        p
    }

    /// Whether the supply loss has begun at time `t_s` (s).
    pub fn supply_lost(&self, t_s: f64) -> bool {
        self.supply_loss_from_s.is_some_and(|t| t_s >= t)
    }

    /// Whether the spool is frozen at time `t_s` (s).
    pub fn valve_stuck(&self, t_s: f64) -> bool {
        self.valve_stuck_from_s.is_some_and(|t| t_s >= t)
    }
}

/// `[drive.hall]`: the Hall sensor on the drive wheel and its capture timer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HallConfig {
    /// Magnets N on the wheel, evenly spaced (magnet k at 2πk/N rad); default 12.
    pub magnets: u32,
    /// Frequency of the free-running 32-bit capture timer (Hz); default 1e6 (wraps after 2³² µs ≈ 71.6 min).
    pub timer_hz: f64,
    /// Timing jitter of an edge, Gaussian σ (s); default 20e-6.
    pub jitter_s: f64,
    /// Seed of the sensor's random stream (jitter, double pulses; ChaCha8); default 1.
    pub seed: u64,
    /// `[drive.hall.faults]`: faults of the sensor; default none.
    pub faults: HallFaults,
}

impl Default for HallConfig {
    fn default() -> Self {
        Self { magnets: 12, timer_hz: 1e6, jitter_s: 20e-6, seed: 1, faults: HallFaults::default() }
    }
}

/// `[drive.hall.faults]`: field faults of the Hall sensor, each switchable.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HallFaults {
    /// Index (0 … N−1) of a magnet whose edge never comes; default none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub missing_magnet: Option<u32>,
    /// Probability per edge of a spurious second edge (EMI), in [0, 1]; default 0.
    pub double_pulse_probability: f64,
    /// Delay of the spurious edge after the real one's latched time (s), fixed; default 0.5e-3.
    pub double_pulse_delay_s: f64,
    /// Stuck sensor: no edge latched at or after this time (s); default none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stuck_from_s: Option<f64>,
    /// Magnet spacing error (rad): magnet k sits at 2πk/N + (−1)^k·e, so that intervals alternate long and
    /// short by 2e (the worst pattern for a period-based estimator); |e| < π/N; default 0.
    pub spacing_error_rad: f64,
}

impl Default for HallFaults {
    fn default() -> Self {
        Self {
            missing_magnet: None,
            double_pulse_probability: 0.0,
            double_pulse_delay_s: 0.5e-3,
            stuck_from_s: None,
            spacing_error_rad: 0.0,
        }
    }
}

/// An invalid value in `[drive]`: the full key (e.g. `drive.plant.inertia_kgm2`) and what it must be.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{key} {message}")]
pub struct DriveConfigError {
    /// Full key of the value, e.g. `drive.plant.inertia_kgm2`.
    pub key: &'static str,
    /// The requirement and the value found, e.g. `must be > 0 (got -1)`.
    pub message: String,
}

fn check(ok: bool, key: &'static str, requirement: &str, value: impl Display) -> Result<(), DriveConfigError> {
    if ok { Ok(()) } else { Err(DriveConfigError { key, message: format!("must be {requirement} (got {value})") }) }
}

fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

fn non_negative(x: f64) -> bool {
    x.is_finite() && x >= 0.0
}

fn time(t: Option<f64>) -> bool {
    t.is_none_or(f64::is_finite)
}

impl DriveConfig {
    /// Checks every value; the error names the first offending key.
    pub fn validate(&self) -> Result<(), DriveConfigError> {
        let p = &self.plant;
        for (x, key) in [
            (p.displacement_m3_per_rev, "drive.plant.displacement_m3_per_rev"),
            (p.viscous_nms_per_rad, "drive.plant.viscous_nms_per_rad"),
            (p.stribeck_speed_rad_s, "drive.plant.stribeck_speed_rad_s"),
            (p.line_volume_m3, "drive.plant.line_volume_m3"),
            (p.bulk_modulus_pa, "drive.plant.bulk_modulus_pa"),
            (p.valve_max_flow_m3_s, "drive.plant.valve_max_flow_m3_s"),
            (p.valve_bandwidth_hz, "drive.plant.valve_bandwidth_hz"),
            (p.relief_pa, "drive.plant.relief_pa"),
            (p.supply_pa, "drive.plant.supply_pa"),
            (p.compensator_margin_pa, "drive.plant.compensator_margin_pa"),
            (p.inertia_kgm2, "drive.plant.inertia_kgm2"),
            (p.chain_pitch_m, "drive.plant.chain_pitch_m"),
        ] {
            check(positive(x), key, "> 0", x)?;
        }
        for (x, key) in [
            (p.leakage_m3_per_s_pa, "drive.plant.leakage_m3_per_s_pa"),
            (p.coulomb_nm, "drive.plant.coulomb_nm"),
            (p.chain_coulomb_nm, "drive.plant.chain_coulomb_nm"),
            (p.chain_viscous_nms_per_rad, "drive.plant.chain_viscous_nms_per_rad"),
        ] {
            check(non_negative(x), key, ">= 0", x)?;
        }
        let cf = p.coulomb_per_pressure_nm;
        check(non_negative(cf) && cf < 1.0, "drive.plant.coulomb_per_pressure_nm", "in [0, 1)", cf)?;
        check(p.breakaway_ratio >= 1.0 && p.breakaway_ratio.is_finite(), "drive.plant.breakaway_ratio", ">= 1", {
            p.breakaway_ratio
        })?;
        check(p.sprocket_teeth >= 3, "drive.plant.sprocket_teeth", ">= 3", p.sprocket_teeth)?;

        let f = &self.faults;
        let db = f.valve_dead_band;
        check(non_negative(db) && db < 1.0, "drive.faults.valve_dead_band", "in [0, 1)", db)?;
        check(
            time(f.valve_stuck_from_s),
            "drive.faults.valve_stuck_from_s",
            "finite",
            format!("{:?}", f.valve_stuck_from_s),
        )?;
        check(
            time(f.supply_loss_from_s),
            "drive.faults.supply_loss_from_s",
            "finite",
            format!("{:?}", f.supply_loss_from_s),
        )?;
        check(non_negative(f.supply_loss_pa), "drive.faults.supply_loss_pa", ">= 0", f.supply_loss_pa)?;
        check(positive(f.leakage_factor), "drive.faults.leakage_factor", "> 0", f.leakage_factor)?;

        let h = &self.hall;
        check(h.magnets >= 1, "drive.hall.magnets", ">= 1", h.magnets)?;
        check(positive(h.timer_hz), "drive.hall.timer_hz", "> 0", h.timer_hz)?;
        check(non_negative(h.jitter_s), "drive.hall.jitter_s", ">= 0", h.jitter_s)?;
        let hf = &h.faults;
        if let Some(k) = hf.missing_magnet {
            check(k < h.magnets, "drive.hall.faults.missing_magnet", "< drive.hall.magnets", k)?;
        }
        let pd = hf.double_pulse_probability;
        check((0.0..=1.0).contains(&pd), "drive.hall.faults.double_pulse_probability", "in [0, 1]", pd)?;
        let d = hf.double_pulse_delay_s;
        check(positive(d), "drive.hall.faults.double_pulse_delay_s", "> 0", d)?;
        check(time(hf.stuck_from_s), "drive.hall.faults.stuck_from_s", "finite", format!("{:?}", hf.stuck_from_s))?;
        let e = hf.spacing_error_rad;
        let max = PI / f64::from(h.magnets.max(1));
        check(e.abs() < max, "drive.hall.faults.spacing_error_rad", "of magnitude < π/magnets", e)?;
        Ok(())
    }
}
