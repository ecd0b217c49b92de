//! A twin assembled from its configuration, and the trial folder of what it produced.

use crate::config::{AntiWindupChoice, ControllerSection, EstimatorChoice, Fidelity, TwinConfig};
use crate::cosim::{ChainShake, RunSettings, Twin, TwinOutcome, TwinSink};
use crate::meter::{DemMeter, EmptyMeter};
use crate::profile::{ProfileError, SpeedProfile};
use crate::row::{RowStats, row_stats};
use crate::schedule::{Gearing, Replay, Schedule};
use canetwin_control::Controller;
use canetwin_control::builtin::{BuiltinConfig, BuiltinController, SetpointSource};
use canetwin_control::estimator::{
    AnyEstimator, MMethod, MMethodConfig, MtMethod, MtMethodConfig, Robust, RobustConfig, TMethod, TMethodConfig,
};
use canetwin_control::pi::{AntiWindup, PiConfig};
use canetwin_dem::config::ConfigError;
use canetwin_drive::{DriveConfig, HallConfig, HallSensor, Plant};
use canetwin_meter::config::{Loaded, SeedFillingConfig};
use canetwin_meter::counter::FillEvent;
use canetwin_meter::device::DeviceError;
use canetwin_meter::extensions::Extensions;
use canetwin_trial::{
    DriveRow, FillRow, HallRow, LandingRow, Profile, ProfileQuantity, ProfileRow, Trial, TrialKind, TrialMeta,
};
use std::path::Path;

/// A problem assembling the twin.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// A configuration value.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The profile.
    #[error(transparent)]
    Profile(#[from] ProfileError),
    /// The device could not be built.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// The twin's and the meter's configurations disagree.
    #[error("{0}")]
    Mismatch(String),
}

/// Applies the drive-side model extensions to the drive's configuration: `hall_missing_magnet` and
/// `hall_double_pulse` become Hall-sensor faults, `motor_leakage` the motor's leakage coefficient,
/// `chain_vibration`'s chordal action the sprocket's.
pub fn apply_drive_extensions(drive: &mut DriveConfig, ext: &Extensions) -> Result<(), String> {
    if let Some(m) = &ext.hall_missing_magnet {
        if m.magnet_index >= drive.hall.magnets {
            return Err(format!(
                "hall_missing_magnet.magnet_index = {} but the wheel has {} magnets",
                m.magnet_index, drive.hall.magnets
            ));
        }
        drive.hall.faults.missing_magnet = Some(m.magnet_index);
    }
    if let Some(d) = &ext.hall_double_pulse {
        drive.hall.faults.double_pulse_probability = d.probability;
    }
    if let Some(l) = &ext.motor_leakage
        && l.leakage_m3_per_s_pa > 0.0
    {
        drive.plant.leakage_m3_per_s_pa = l.leakage_m3_per_s_pa;
    }
    if let Some(c) = &ext.chain_vibration
        && c.chordal_action
    {
        drive.plant.chordal_action = true;
    }
    Ok(())
}

/// Everything a twin run needs, resolved: both configurations, the profile, the schedule.
#[derive(Clone, Debug)]
pub struct Prepared {
    /// The twin's configuration.
    pub twin: Loaded<TwinConfig>,
    /// The seed meter's (with the twin's chain start).
    pub meter: Loaded<SeedFillingConfig>,
    /// The replayed profile, if any.
    pub profile: Option<SpeedProfile>,
    /// What the planter demands.
    pub schedule: Schedule,
    /// Gearing.
    pub gearing: Gearing,
}

impl Prepared {
    /// Resolves a twin configuration: the meter's configuration (already overridden by the caller if
    /// wanted) and an optional profile file.
    pub fn new(
        mut twin: Loaded<TwinConfig>,
        meter: Loaded<SeedFillingConfig>,
        profile_path: Option<&Path>,
    ) -> Result<Self, SetupError> {
        apply_drive_extensions(&mut twin.config.drive, &meter.config.extensions)
            .map_err(|m| SetupError::Mismatch(format!("{}: {m}", meter.source.path)))?;
        let t = &twin.config;
        let plant = &t.drive.plant;
        let chain = &meter.config.chain;
        if plant.sprocket_teeth != chain.sprocket_teeth || (plant.chain_pitch_m - chain.pitch_m).abs() > 1e-12 {
            return Err(SetupError::Mismatch(format!(
                "{}: drive.plant has {} teeth and pitch {} m but the meter's [chain] has {} teeth and pitch {} m",
                twin.source.path, plant.sprocket_teeth, plant.chain_pitch_m, chain.sprocket_teeth, chain.pitch_m
            )));
        }
        let links_per_bar = chain.links as f64 / chain.rake_bars as f64;
        let gearing = Gearing {
            ratio_rpm_per_kmh: t.twin.ratio_rpm_per_kmh,
            bars_per_rev: chain.sprocket_teeth as f64 / links_per_bar,
            billets_per_bar: t.twin.billets_per_bar,
        };
        let rate = (t.twin.planting_rate_per_m > 0.0).then_some(t.twin.planting_rate_per_m);
        let ground = t.twin.ground_speed_kmh / 3.6;
        let profile = profile_path.map(|p| SpeedProfile::read(p, &t.profile.columns())).transpose()?;
        let schedule = match &profile {
            None => Schedule::Constant {
                start_s: t.twin.chain_start_s,
                rpm: t.twin.setpoint_rpm,
                ground_speed_mps: ground,
                planting_rate_per_m: rate,
            },
            Some(p) => {
                if t.profile.offset_s >= p.duration_s() {
                    return Err(SetupError::Mismatch(format!(
                        "profile.offset_s = {} s is past the end of {} ({} s)",
                        t.profile.offset_s,
                        p.path,
                        p.duration_s()
                    )));
                }
                Schedule::Replay(Replay {
                    profile: p.clone(),
                    start_s: t.twin.chain_start_s,
                    offset_s: t.profile.offset_s,
                    gearing,
                    ground_speed_mps: ground,
                    planting_rate_per_m: rate,
                })
            }
        };
        Ok(Self { twin, meter, profile, schedule, gearing })
    }

    /// The built-in controller configured by `[controller]` (its setpoint from the frame, or from ground
    /// speed with a planting rate).
    pub fn builtin_controller(&self) -> BuiltinController {
        let t = &self.twin.config;
        let c = &t.controller;
        let magnets = t.drive.hall.magnets;
        let timer_hz = t.drive.hall.timer_hz as u32;
        let setpoint = if t.twin.planting_rate_per_m > 0.0 {
            SetpointSource::PlantingRate {
                billets_per_m: t.twin.planting_rate_per_m,
                billets_per_bar: self.gearing.billets_per_bar,
                bars_per_rev: self.gearing.bars_per_rev,
            }
        } else {
            SetpointSource::Frame
        };
        let cfg = BuiltinConfig {
            period_ns: (c.period_s * 1e9).round() as u64,
            magnets,
            estimator: match c.estimator {
                EstimatorChoice::T => canetwin_control::estimator::EstimatorKind::T,
                EstimatorChoice::M => canetwin_control::estimator::EstimatorKind::M,
                EstimatorChoice::Mt => canetwin_control::estimator::EstimatorKind::Mt,
                EstimatorChoice::Robust => canetwin_control::estimator::EstimatorKind::Robust,
            },
            pi: pi_config(c),
            setpoint,
            stuck_timeout_s: c.stuck_timeout_s,
            min_rpm: c.min_rpm,
            rearm_when_off: c.rearm_when_off,
            ..BuiltinConfig::default()
        };
        BuiltinController::with_estimator(cfg, estimator(c, magnets, timer_hz))
    }

    /// The Hall sensor, its seed mixed with the meter's so that another seed gives other jitter.
    pub fn hall(&self) -> HallSensor {
        let mut h: HallConfig = self.twin.config.drive.hall.clone();
        h.seed = h.seed.wrapping_add(self.meter.config.simulation.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        HallSensor::new(h)
    }

    /// The plant.
    pub fn plant(&self) -> Plant {
        Plant::from_config(&self.twin.config.drive)
    }

    /// Run settings from `[twin]` and `[jam]`.
    pub fn settings(&self) -> RunSettings {
        let t = &self.twin.config.twin;
        RunSettings {
            duration_s: t.duration_s,
            mode: t.mode,
            record_every_s: t.record_every_s,
            realtime: t.realtime,
            drop_delay_s: t.drop_delay_s,
            jam: self.twin.config.jam,
            gearing: self.gearing,
            keep_hall: t.keep_hall,
            chain_shake: match &self.meter.config.extensions.chain_vibration {
                Some(c) => {
                    ChainShake { amplitude_m: c.amplitude_m, frequency_hz: c.frequency_hz, mass_kg: t.chain_mass_kg }
                }
                None => ChainShake::default(),
            },
        }
    }

    /// Runs the twin with `controller` (the built-in one, or a user's) at the configured fidelity.
    pub fn run(&self, controller: &mut dyn Controller, sink: &mut dyn TwinSink) -> Result<TwinOutcome, SetupError> {
        let (plant, hall, schedule, settings) = (self.plant(), self.hall(), self.schedule.clone(), self.settings());
        Ok(match self.twin.config.twin.fidelity {
            Fidelity::Dem => {
                let meter = DemMeter::new(&self.meter.config)?;
                Twin::new(meter, plant, hall, controller, schedule, settings).run(sink)
            }
            Fidelity::Surrogate => {
                let (file, _) = self.twin.config.surrogate(&self.twin.source)?;
                let meter = crate::surrogate::SurrogateMeter::new(
                    file,
                    &self.meter.config,
                    self.twin.config.twin.surrogate_time_step_s,
                )?;
                Twin::new(meter, plant, hall, controller, schedule, settings).run(sink)
            }
            Fidelity::Empty => {
                let meter = EmptyMeter::new(self.meter.config.time_step_s(), self.meter.config.chain.rake_bars);
                Twin::new(meter, plant, hall, controller, schedule, settings).run(sink)
            }
        })
    }

    /// Whether the surrogate model was calibrated on this seed meter's configuration (SHA-256 of its text).
    pub fn surrogate_matches_meter(&self) -> Result<bool, SetupError> {
        let (file, _) = self.twin.config.surrogate(&self.twin.source)?;
        Ok(file.config_sha256 == sha256_hex(&self.meter.source.text))
    }

    /// The nominal spacing of the row (m) at the configured setpoint and ground speed (or the planting
    /// rate's), for the row statistics.
    pub fn nominal_spacing_m(&self) -> f64 {
        let t = &self.twin.config.twin;
        if t.planting_rate_per_m > 0.0 {
            return 1.0 / t.planting_rate_per_m;
        }
        match &self.profile {
            // With a ratio, spacing = v / (ratio · 3.6 v / 60 · bars/rev · billets/bar): speed-independent.
            Some(p) if p.unit.is_ground_speed() => self.gearing.nominal_spacing_m(t.ratio_rpm_per_kmh * 3.6, 1.0),
            _ => self.gearing.nominal_spacing_m(t.setpoint_rpm, t.ground_speed_kmh / 3.6),
        }
    }

    /// The row's statistics.
    pub fn row_stats(&self, o: &TwinOutcome) -> RowStats {
        let p: Vec<f64> = o.row.iter().map(|l| l.position_m).collect();
        row_stats(&p, self.nominal_spacing_m())
    }

    /// The working passes of a replayed profile on the twin's clock, (from (s), to (s)), within the run.
    pub fn working_passes(&self, o: &TwinOutcome) -> Vec<(f64, f64)> {
        let (Some(p), Schedule::Replay(r)) = (&self.profile, &self.schedule) else { return Vec::new() };
        let to_twin = |t: f64| t - r.offset_s + r.start_s;
        let mut out = Vec::new();
        let mut start: Option<f64> = None;
        for (k, &t) in p.t_s.iter().enumerate() {
            match (p.active[k], start) {
                (true, None) => start = Some(t),
                (false, Some(s0)) => {
                    out.push((to_twin(s0), to_twin(t)));
                    start = None;
                }
                _ => {}
            }
        }
        if let Some(s0) = start {
            out.push((to_twin(s0), to_twin(p.duration_s())));
        }
        out.into_iter().map(|(a, b)| (a.max(r.start_s), b.min(o.sim_time_s))).filter(|(a, b)| b > a).collect()
    }

    /// The row's statistics per working pass: billets that landed from the pass's start to its end plus
    /// the drop delay.
    pub fn row_stats_per_pass(&self, o: &TwinOutcome) -> Vec<((f64, f64), RowStats)> {
        let delay = self.twin.config.twin.drop_delay_s;
        self.working_passes(o)
            .into_iter()
            .map(|(a, b)| {
                let p: Vec<f64> =
                    o.row.iter().filter(|l| l.t_s >= a && l.t_s < b + delay).map(|l| l.position_m).collect();
                ((a, b), row_stats(&p, self.nominal_spacing_m()))
            })
            .collect()
    }

    /// The simulated trial folder of an outcome: trial.toml, fills.csv, hall.csv, drive.csv, row.csv, and
    /// profile.csv (the profile as followed, on the twin's clock) when a profile was replayed.
    pub fn trial(&self, o: &TwinOutcome, sha256: &str) -> Trial {
        let m = &self.meter.config;
        let t = &self.twin.config;
        let c = &m.chain;
        let (setpoint_rpm, profile_file, ratio) = match &self.profile {
            Some(p) => {
                (None, Some("profile.csv".to_string()), p.unit.is_ground_speed().then_some(t.twin.ratio_rpm_per_kmh))
            }
            None => (Some(t.twin.setpoint_rpm).filter(|_| t.twin.planting_rate_per_m <= 0.0), None, None),
        };
        let meta = TrialMeta {
            format: Default::default(),
            kind: TrialKind::Simulated,
            description: format!(
                "canetwin twin: {:?} fidelity, {:?} loop, {} deg, {} billets, seed {}",
                t.twin.fidelity, t.twin.mode, c.angle_deg, m.billets.count, m.simulation.seed
            )
            .to_lowercase(),
            device: canetwin_trial::Device {
                chain_angle_deg: c.angle_deg,
                rake_bars_on_chain: c.rake_bars,
                billets_loaded: Some(m.billets.count),
                sprocket_teeth: Some(c.sprocket_teeth),
                pitch_radius_m: Some(c.pitch_radius_m()),
                chain_pitch_m: Some(c.pitch_m),
                hall_magnets: Some(t.drive.hall.magnets),
            },
            run: canetwin_trial::Run {
                setpoint_rpm,
                profile: profile_file,
                chain_start_s: t.twin.chain_start_s,
                ratio_rpm_per_kmh: ratio,
                active_state: self.profile.as_ref().map(|_| t.profile.active_state.clone()),
            },
            provenance: Some(canetwin_trial::Provenance {
                config: Some(self.twin.source.path.clone()),
                config_sha256: Some(sha256.to_string()),
                seed: Some(m.simulation.seed),
                version: Some(env!("CARGO_PKG_VERSION").to_string()),
            }),
            repose: None,
        };
        let fills = fill_rows(&o.fills);
        let finite = |x: f64| x.is_finite().then_some(x);
        let drive = o
            .drive
            .iter()
            .map(|s| DriveRow {
                t_s: s.t_s,
                setpoint_rpm: finite(s.setpoint_rpm),
                estimated_rpm: finite(s.estimated_rpm),
                true_rpm: finite(s.true_rpm),
                pressure_pa: finite(s.pressure_pa),
                valve_command: finite(s.valve_command),
                load_torque_nm: finite(s.load_torque_nm),
                chain_speed_mps: finite(s.chain_speed_mps),
                ground_speed_mps: finite(s.ground_speed_mps),
            })
            .collect();
        let hall = t.twin.keep_hall.then(|| o.hall_s.iter().map(|&t_s| HallRow { t_s }).collect());
        let row =
            o.row.iter().map(|l| LandingRow { position_m: l.position_m, t_s: Some(l.t_s), bar_index: None }).collect();
        Trial { meta, fills, hall, drive: Some(drive), profile: self.followed_profile(o), row: Some(row) }
    }

    /// The replayed profile on the twin's clock, over the run: the rows of the source inside the replayed
    /// slice, shifted by the chain start, in the source's quantity.
    fn followed_profile(&self, o: &TwinOutcome) -> Option<Profile> {
        let Some(p) = &self.profile else { return None };
        let Schedule::Replay(r) = &self.schedule else { return None };
        let quantity = match p.unit {
            crate::profile::SpeedUnit::Rpm => ProfileQuantity::Rpm,
            crate::profile::SpeedUnit::Kmh => ProfileQuantity::GroundSpeedKmh,
            crate::profile::SpeedUnit::Mps => ProfileQuantity::GroundSpeedMps,
        };
        let (from, to) = (r.offset_s, r.offset_s + (o.sim_time_s - r.start_s).max(0.0));
        let rows = p
            .t_s
            .iter()
            .enumerate()
            .filter(|(_, t)| **t >= from && **t <= to)
            .map(|(k, t)| ProfileRow {
                t_s: t - from + r.start_s,
                value: p.speed[k],
                state: p.state.as_ref().map(|s| s[k].clone()),
            })
            .collect();
        Some(Profile { quantity, rows })
    }
}

/// SHA-256 of a text (a configuration file), 64 lowercase hexadecimal digits: the provenance of a trial
/// and the key that ties a surrogate to the seed-meter configuration it was calibrated on.
pub fn sha256_hex(text: &str) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(text.as_bytes()).iter().map(|b| format!("{b:02x}")).collect()
}

/// Counted bars as `fills.csv` rows (with chain speed and billets left).
pub fn fill_rows(events: &[FillEvent]) -> Vec<FillRow> {
    events
        .iter()
        .map(|e| FillRow {
            t_s: e.t_s,
            bar_index: e.bar_index,
            count: e.count,
            chain_speed_mps: Some(e.chain_speed_mps),
            box_remaining: Some(e.box_remaining),
        })
        .collect()
}

fn pi_config(c: &ControllerSection) -> PiConfig {
    PiConfig {
        kp: c.kp,
        ki: c.ki,
        ramp_rpm_per_s: c.ramp_rpm_per_s,
        feedforward_per_rpm: c.feedforward_per_rpm,
        anti_windup: match c.anti_windup {
            AntiWindupChoice::BackCalculation => {
                AntiWindup::BackCalculation { tracking_gain_per_s: c.tracking_gain_per_s }
            }
            AntiWindupChoice::Clamping => AntiWindup::Clamping,
        },
        ..PiConfig::default()
    }
}

fn estimator(c: &ControllerSection, magnets: u32, timer_hz: u32) -> AnyEstimator {
    match c.estimator {
        EstimatorChoice::T => {
            AnyEstimator::T(TMethod::new(TMethodConfig { magnets, timer_hz, timeout_s: c.timeout_s }))
        }
        EstimatorChoice::M => {
            AnyEstimator::M(MMethod::new(MMethodConfig { magnets, window_s: c.window_s, period_s: c.period_s }))
        }
        EstimatorChoice::Mt => AnyEstimator::Mt(MtMethod::new(MtMethodConfig {
            magnets,
            timer_hz,
            timeout_s: c.timeout_s,
            ..MtMethodConfig::default()
        })),
        EstimatorChoice::Robust => AnyEstimator::Robust(Robust::new(RobustConfig {
            magnets,
            timer_hz,
            timeout_s: c.timeout_s,
            average_revolution: c.average_revolution,
            ..RobustConfig::default()
        })),
    }
}
