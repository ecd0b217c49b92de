//! Kinematic bodies: rigid bodies whose motion is prescribed (a function of time) or set by a caller
//! each step, and which receive but do not respond to contact forces. Every wall belongs to one; a
//! fixed wall belongs to a body with [`Motion::Fixed`].

use crate::math::{PI, Quat, Real, Vec3};
use serde::{Deserialize, Serialize};

/// Index of a kinematic body in the world.
pub type KinematicId = usize;

/// Prescribed motion of a kinematic body, relative to its initial pose, starting at `start_time_s`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Motion {
    /// Does not move.
    Fixed,
    /// Constant velocity (m/s).
    Translation {
        /// Velocity of translation (m/s).
        velocity_mps: [Real; 3],
    },
    /// Rotation at a constant rate about a fixed axis.
    Rotation {
        /// A point on the axis (m, world frame).
        axis_point_m: [Real; 3],
        /// Axis direction (normalised internally; right-hand rule).
        axis: [Real; 3],
        /// Angular speed (rad/s).
        omega_radps: Real,
    },
    /// The reference point follows a polyline at constant speed; optionally the body turns with the
    /// path tangent (minimal rotation from the first segment's direction).
    Path {
        /// Polyline vertices (m, world frame); the body's reference point is offset from the first.
        points_m: Vec<[Real; 3]>,
        /// Speed along the path (m/s).
        speed_mps: Real,
        /// Whether the path closes back to its first point (loops forever); otherwise the body stops at
        /// the end.
        closed: bool,
        /// Whether the orientation follows the path tangent.
        orient: bool,
    },
    /// Sinusoidal vibration x = x₀ + A sin(2π f t + φ).
    Vibration {
        /// Amplitude vector A (m).
        amplitude_m: [Real; 3],
        /// Frequency f (Hz).
        frequency_hz: Real,
        /// Phase φ (rad).
        #[serde(default)]
        phase_rad: Real,
    },
    /// Pose and velocities set by the caller before each step ([`crate::DemWorld::set_kinematic_state`]).
    External,
}

/// A kinematic body and its current state.
#[derive(Clone, Debug)]
pub struct KinematicBody {
    /// Name for reports.
    pub name: String,
    /// Prescribed motion.
    pub motion: Motion,
    /// Time (s) at which the motion starts; before it the body rests at its initial pose.
    pub start_time_s: Real,
    /// Initial position of the reference point (m).
    pub initial_position: Vec3,
    /// Initial orientation.
    pub initial_orientation: Quat,
    /// Current position of the reference point (m).
    pub position: Vec3,
    /// Current orientation (body → world).
    pub orientation: Quat,
    /// Current velocity of the reference point (m/s).
    pub velocity: Vec3,
    /// Current angular velocity (rad/s).
    pub omega: Vec3,
}

impl KinematicBody {
    /// A body at the origin with the identity orientation.
    pub fn new(name: impl Into<String>, motion: Motion) -> Self {
        Self::with_pose(name, motion, Vec3::zeros(), Quat::identity())
    }

    /// A body with an initial pose.
    pub fn with_pose(name: impl Into<String>, motion: Motion, position: Vec3, orientation: Quat) -> Self {
        Self {
            name: name.into(),
            motion,
            start_time_s: 0.0,
            initial_position: position,
            initial_orientation: orientation,
            position,
            orientation,
            velocity: Vec3::zeros(),
            omega: Vec3::zeros(),
        }
    }

    /// Checks the motion's parameters; the error says which is wrong.
    pub fn validate(&self) -> Result<(), String> {
        match &self.motion {
            Motion::Rotation { axis, omega_radps, .. }
                if Vec3::from(*axis).norm() == 0.0 || !omega_radps.is_finite() =>
            {
                return Err(format!("kinematic body `{}`: rotation axis must be non-zero", self.name));
            }
            Motion::Path { points_m, speed_mps, .. } => {
                if points_m.len() < 2 || !speed_mps.is_finite() {
                    return Err(format!("kinematic body `{}`: a path needs at least 2 points", self.name));
                }
                let len: Real = points_m.windows(2).map(|w| (Vec3::from(w[1]) - Vec3::from(w[0])).norm()).sum();
                if len <= 0.0 {
                    return Err(format!("kinematic body `{}`: path has zero length", self.name));
                }
            }
            Motion::Vibration { frequency_hz, .. } if !(frequency_hz.is_finite() && *frequency_hz >= 0.0) => {
                return Err(format!("kinematic body `{}`: frequency_hz must be >= 0", self.name));
            }
            _ => {}
        }
        Ok(())
    }

    /// Sets pose and velocities from the prescribed motion at time `t` (s). External bodies are left
    /// as the caller set them.
    pub fn update(&mut self, t: Real) {
        let tau = (t - self.start_time_s).max(0.0);
        let moving = t >= self.start_time_s;
        match &self.motion {
            Motion::Fixed => {
                self.position = self.initial_position;
                self.orientation = self.initial_orientation;
                self.velocity = Vec3::zeros();
                self.omega = Vec3::zeros();
            }
            Motion::External => {}
            Motion::Translation { velocity_mps } => {
                let v = Vec3::from(*velocity_mps);
                self.position = self.initial_position + v * tau;
                self.orientation = self.initial_orientation;
                self.velocity = if moving { v } else { Vec3::zeros() };
                self.omega = Vec3::zeros();
            }
            Motion::Rotation { axis_point_m, axis, omega_radps } => {
                let a = Vec3::from(*axis).normalize();
                let c = Vec3::from(*axis_point_m);
                let rot = Quat::from_scaled_axis(a * (omega_radps * tau));
                self.position = c + rot.transform_vector(&(self.initial_position - c));
                self.orientation = rot * self.initial_orientation;
                self.omega = if moving { a * *omega_radps } else { Vec3::zeros() };
                self.velocity = self.omega.cross(&(self.position - c));
            }
            Motion::Path { points_m, speed_mps, closed, orient } => {
                let pts: Vec<Vec3> = points_m.iter().map(|p| Vec3::from(*p)).collect();
                let (p, dir, at_end) = path_point(&pts, *closed, speed_mps * tau);
                self.position = self.initial_position + (p - pts[0]);
                let first_dir = (pts[1] - pts[0]).normalize();
                self.orientation = if *orient {
                    Quat::rotation_between(&first_dir, &dir).unwrap_or_else(|| {
                        Quat::from_axis_angle(&nalgebra::Unit::new_normalize(perpendicular(&first_dir)), PI)
                    }) * self.initial_orientation
                } else {
                    self.initial_orientation
                };
                self.velocity = if moving && !at_end { dir * *speed_mps } else { Vec3::zeros() };
                // Turning happens at the polyline's vertices; between them the angular velocity is zero.
                self.omega = Vec3::zeros();
            }
            Motion::Vibration { amplitude_m, frequency_hz, phase_rad } => {
                let a = Vec3::from(*amplitude_m);
                let w = 2.0 * PI * frequency_hz;
                let arg = w * tau + phase_rad;
                self.position = self.initial_position + a * (arg.sin() - phase_rad.sin());
                self.orientation = self.initial_orientation;
                self.velocity = if moving { a * (w * arg.cos()) } else { Vec3::zeros() };
                self.omega = Vec3::zeros();
            }
        }
    }

    /// Velocity (m/s) of the body's material point at world position `p` (m): v + ω × (p − x).
    #[inline]
    pub fn point_velocity(&self, p: &Vec3) -> Vec3 {
        self.velocity + self.omega.cross(&(p - self.position))
    }
}

fn perpendicular(v: &Vec3) -> Vec3 {
    let t = if v.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
    v.cross(&t).normalize()
}

/// Point at arc length `s` on a polyline, the unit tangent there, and whether the end was reached.
fn path_point(pts: &[Vec3], closed: bool, s: Real) -> (Vec3, Vec3, bool) {
    let mut segs: Vec<(Vec3, Vec3, Real)> = pts.windows(2).map(|w| (w[0], w[1], (w[1] - w[0]).norm())).collect();
    if closed {
        let (a, b) = (pts[pts.len() - 1], pts[0]);
        segs.push((a, b, (b - a).norm()));
    }
    segs.retain(|s| s.2 > 0.0);
    let total: Real = segs.iter().map(|s| s.2).sum();
    let mut s = if closed { s.rem_euclid(total) } else { s.clamp(0.0, total) };
    let at_end = !closed && s >= total;
    for (a, b, len) in &segs {
        if s <= *len {
            let d = (b - a) / *len;
            return (a + d * s, d, at_end);
        }
        s -= len;
    }
    let (a, b, len) = segs[segs.len() - 1];
    (b, (b - a) / len, at_end)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_moves_reference_point_on_a_circle() {
        let mut k = KinematicBody::with_pose(
            "arm",
            Motion::Rotation { axis_point_m: [0.0, 0.0, 0.0], axis: [0.0, 0.0, 1.0], omega_radps: PI },
            Vec3::new(1.0, 0.0, 0.0),
            Quat::identity(),
        );
        k.update(0.5);
        assert!((k.position - Vec3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
        assert!((k.velocity - Vec3::new(-PI, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn closed_path_wraps() {
        let mut k = KinematicBody::new(
            "bar",
            Motion::Path {
                points_m: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
                speed_mps: 1.0,
                closed: true,
                orient: true,
            },
        );
        k.update(4.5);
        assert!((k.position - Vec3::new(0.5, 0.0, 0.0)).norm() < 1e-12);
        k.update(1.5);
        assert!((k.position - Vec3::new(1.0, 0.5, 0.0)).norm() < 1e-12);
        assert!((k.orientation.transform_vector(&Vec3::x()) - Vec3::y()).norm() < 1e-12);
    }
}

#[cfg(test)]
mod motion_tests {
    use super::*;

    #[test]
    fn translation_and_vibration_follow_their_formulas() {
        let mut k = KinematicBody::new("t", Motion::Translation { velocity_mps: [1.0, 2.0, 0.0] });
        k.start_time_s = 1.0;
        k.update(0.5);
        assert_eq!(k.position, Vec3::zeros());
        assert_eq!(k.velocity, Vec3::zeros());
        k.update(3.0);
        assert!((k.position - Vec3::new(2.0, 4.0, 0.0)).norm() < 1e-12);
        let mut v = KinematicBody::new(
            "v",
            Motion::Vibration { amplitude_m: [0.0, 0.0, 0.002], frequency_hz: 50.0, phase_rad: 0.0 },
        );
        v.update(0.005); // quarter period
        assert!((v.position.z - 0.002).abs() < 1e-12);
        assert!(v.velocity.z.abs() < 1e-9);
        v.update(0.0);
        assert!((v.velocity.z - 0.002 * 2.0 * PI * 50.0).abs() < 1e-9);
    }

    #[test]
    fn invalid_motions_are_rejected() {
        let k = KinematicBody::new("r", Motion::Rotation { axis_point_m: [0.0; 3], axis: [0.0; 3], omega_radps: 1.0 });
        assert!(k.validate().is_err());
        let k = KinematicBody::new(
            "p",
            Motion::Path { points_m: vec![[0.0; 3]], speed_mps: 1.0, closed: false, orient: false },
        );
        assert!(k.validate().is_err());
    }
}
