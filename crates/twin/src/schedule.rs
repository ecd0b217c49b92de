//! What the planter asks of the meter over time: the chain setpoint and the ground speed, constant, in
//! steps, or replayed from a profile.

use crate::profile::{SpeedProfile, SpeedUnit};

/// Gearing between ground speed, the chain and the row (`shared/spec/drive.md`, "Ground speed and the
/// planting rate").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gearing {
    /// Chain drive-wheel rpm per km/h of ground speed for ground-speed profiles (default 13.85: 90 rpm at
    /// 6.5 km/h).
    pub ratio_rpm_per_kmh: f64,
    /// Rake bars per revolution of the drive wheel: sprocket teeth / links per bar (11 / 4 = 2.75).
    pub bars_per_rev: f64,
    /// Billets a bar is expected to carry (default 1.3).
    pub billets_per_bar: f64,
}

impl Gearing {
    /// Nominal spacing of the row (m) at chain speed `rpm` and ground speed `ground_mps` (m/s): the ground
    /// covered per expected billet.
    pub fn nominal_spacing_m(&self, rpm: f64, ground_mps: f64) -> f64 {
        let billets_per_s = rpm / 60.0 * self.bars_per_rev * self.billets_per_bar;
        if billets_per_s > 0.0 { ground_mps / billets_per_s } else { 0.0 }
    }

    /// Chain rpm that plants `billets_per_m` (1/m) at ground speed `ground_mps` (m/s).
    pub fn planting_rpm(&self, billets_per_m: f64, ground_mps: f64) -> f64 {
        60.0 * billets_per_m * ground_mps / self.billets_per_bar / self.bars_per_rev
    }
}

/// What the planter demands at one time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Demand {
    /// Chain drive-wheel setpoint (rpm): what the controller is given as `setpoint_rpm` (0 when the
    /// controller derives it from the ground speed and a planting rate, or when the meter is off).
    pub setpoint_rpm: f64,
    /// Ground speed of the tractor (m/s): the row advances by it.
    pub ground_speed_mps: f64,
    /// Whether the meter runs (working state; chain started).
    pub active: bool,
}

/// How a replayed profile drives the chain.
#[derive(Clone, Debug)]
pub struct Replay {
    /// The profile.
    pub profile: SpeedProfile,
    /// Twin time (s) at which the replay starts (the chain start: billets settle before).
    pub start_s: f64,
    /// Profile time (s) at the replay's start (to replay a slice).
    pub offset_s: f64,
    /// Gearing (the ratio turns ground speed into rpm).
    pub gearing: Gearing,
    /// Ground speed (m/s) when the profile gives rpm (the row still needs one).
    pub ground_speed_mps: f64,
    /// `Some(billets/m)`: the controller derives the setpoint from ground speed and this rate, and the
    /// twin gives it no rpm setpoint.
    pub planting_rate_per_m: Option<f64>,
}

/// The demand over time.
#[derive(Clone, Debug)]
pub enum Schedule {
    /// Nothing until `start_s`, then a constant setpoint and ground speed.
    Constant {
        /// Chain start (s).
        start_s: f64,
        /// Setpoint (rpm); ignored with a planting rate.
        rpm: f64,
        /// Ground speed (m/s).
        ground_speed_mps: f64,
        /// As in [`Replay::planting_rate_per_m`].
        planting_rate_per_m: Option<f64>,
    },
    /// Piecewise constant setpoints: `(from t (s), rpm)` in time order, 0 rpm before the first.
    Steps {
        /// The steps.
        steps: Vec<(f64, f64)>,
        /// Ground speed (m/s) throughout.
        ground_speed_mps: f64,
    },
    /// A replayed profile.
    Replay(Replay),
}

impl Schedule {
    /// The demand at twin time `t` (s).
    pub fn at(&self, t: f64) -> Demand {
        match self {
            Self::Constant { start_s, rpm, ground_speed_mps, planting_rate_per_m } => {
                let on = t >= *start_s;
                Demand {
                    setpoint_rpm: if on && planting_rate_per_m.is_none() { *rpm } else { 0.0 },
                    ground_speed_mps: if on { *ground_speed_mps } else { 0.0 },
                    active: on,
                }
            }
            Self::Steps { steps, ground_speed_mps } => {
                let k = steps.partition_point(|s| s.0 <= t);
                let rpm = if k == 0 { 0.0 } else { steps[k - 1].1 };
                Demand { setpoint_rpm: rpm, ground_speed_mps: *ground_speed_mps, active: rpm > 0.0 }
            }
            Self::Replay(r) => {
                if t < r.start_s {
                    return Demand::default();
                }
                let s = r.profile.sample(t - r.start_s + r.offset_s);
                let (rpm, ground) = match r.profile.unit {
                    SpeedUnit::Rpm => (s.speed, r.ground_speed_mps),
                    SpeedUnit::Kmh => (r.gearing.ratio_rpm_per_kmh * s.speed, s.speed / 3.6),
                    SpeedUnit::Mps => (r.gearing.ratio_rpm_per_kmh * s.speed * 3.6, s.speed),
                };
                let setpoint = if !s.active || r.planting_rate_per_m.is_some() { 0.0 } else { rpm };
                Demand { setpoint_rpm: setpoint, ground_speed_mps: ground, active: s.active }
            }
        }
    }

    /// The rpm the chain should run at `t` (s) for the row's nominal spacing and the open-loop mode: the
    /// setpoint, or the planting-rate rpm.
    pub fn target_rpm(&self, t: f64, gearing: &Gearing) -> f64 {
        let d = self.at(t);
        let rate = match self {
            Self::Constant { planting_rate_per_m, .. } => *planting_rate_per_m,
            Self::Replay(r) => r.planting_rate_per_m,
            Self::Steps { .. } => None,
        };
        match rate {
            Some(b) if d.active => gearing.planting_rpm(b, d.ground_speed_mps),
            _ => d.setpoint_rpm,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::ColumnMap;

    const G: Gearing = Gearing { ratio_rpm_per_kmh: 13.85, bars_per_rev: 2.75, billets_per_bar: 1.3 };

    #[test]
    fn gearing_numbers() {
        // 90 rpm at 6.5 km/h: 4.125 bars/s, 5.36 billets/s over 1.806 m/s -> 0.337 m.
        let x = G.nominal_spacing_m(90.0, 6.5 / 3.6);
        assert!((x - 6.5 / 3.6 / (1.5 * 2.75 * 1.3)).abs() < 1e-12);
        assert!((x - 0.3367).abs() < 1e-4, "{x}");
        // The spec's example of the planting rate: 4 billets/m at 1.8 m/s.
        assert!((G.planting_rpm(4.0, 1.8) - 60.0 * 4.0 * 1.8 / 1.3 / 2.75).abs() < 1e-12);
    }

    #[test]
    fn replay_converts_and_gates() {
        let text = "t_s,ground_speed_kmh,state\n0,6.5,W\n10,6.5,T\n20,0,T\n";
        let profile = SpeedProfile::parse("p.csv", text.as_bytes(), &ColumnMap::default()).unwrap();
        let r = Replay {
            profile,
            start_s: 4.0,
            offset_s: 0.0,
            gearing: G,
            ground_speed_mps: 0.0,
            planting_rate_per_m: None,
        };
        let s = Schedule::Replay(r);
        assert_eq!(s.at(3.9), Demand::default());
        let d = s.at(5.0);
        assert!((d.setpoint_rpm - 90.025).abs() < 1e-9 && d.active);
        assert!((d.ground_speed_mps - 6.5 / 3.6).abs() < 1e-12);
        let d = s.at(15.0);
        assert_eq!((d.setpoint_rpm, d.active), (0.0, false), "headland: the meter is off");
        assert!(d.ground_speed_mps > 0.0, "the tractor still moves");
    }
}
