//! The chain loop: two equal sprockets joined by straight runs, the rake bars' path, and the source of
//! the chain's position (uniform speed now; the drive model later).

use canetwin_dem::math::{PI, Quat, Real, Vec3};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};

/// The chain's pitch-line loop in the world: lower sprocket axis at `origin`, upward run along `up`
/// (the chain angle θ from the horizontal), `normal` the unit normal of the upward run pointing into
/// the seed box. The loop is a stadium: upward run (box side), arc about the upper sprocket, return run
/// (behind the chain plate), arc about the lower sprocket. Arc length `s` starts at the lower tangent
/// point of the upward run and increases in the direction of chain motion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChainLoop {
    /// Point on the lower sprocket's axis (m, world frame).
    pub origin: Vec3,
    /// Unit direction of the upward run (chain motion on the box side).
    pub up: Vec3,
    /// Unit normal of the upward run's surface, into the box.
    pub normal: Vec3,
    /// Sprocket centre distance (m).
    pub centre_distance_m: Real,
    /// Sprocket pitch radius (m).
    pub radius_m: Real,
}

/// Position and frame of a point of the chain's pitch line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChainFrame {
    /// Point of the pitch line (m).
    pub point: Vec3,
    /// Unit tangent, in the direction of motion.
    pub tangent: Vec3,
    /// Unit outward normal (away from the loop's inside; into the box on the upward run).
    pub normal: Vec3,
    /// Whether the point is on a sprocket arc (turning) rather than a straight run.
    pub on_arc: bool,
}

impl ChainFrame {
    /// The across-chain unit vector completing the right-handed frame (across, tangent, normal).
    pub fn across(&self) -> Vec3 {
        self.tangent.cross(&self.normal)
    }

    /// Orientation that maps a body frame (x across, y along the tangent, z along the normal) onto
    /// this frame.
    pub fn orientation(&self) -> Quat {
        let m = Matrix3::from_columns(&[self.across(), self.tangent, self.normal]);
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
    }

    /// Coordinates (across, along, normal) (m) of world point `p` relative to this frame.
    pub fn local(&self, p: &Vec3) -> Vec3 {
        let d = p - self.point;
        Vec3::new(d.dot(&self.across()), d.dot(&self.tangent), d.dot(&self.normal))
    }
}

impl ChainLoop {
    /// A loop for chain angle `angle_deg` (degrees from the horizontal, on the box side; the box lies
    /// towards +y, the sprocket axes are along x, z is up).
    pub fn new(origin: Vec3, angle_deg: Real, centre_distance_m: Real, radius_m: Real) -> Self {
        let th = angle_deg.to_radians();
        Self {
            origin,
            up: Vec3::new(0.0, th.cos(), th.sin()),
            normal: Vec3::new(0.0, th.sin(), -th.cos()),
            centre_distance_m,
            radius_m,
        }
    }

    /// Length of the pitch-line loop (m): 2C + 2πR.
    pub fn length(&self) -> Real {
        2.0 * self.centre_distance_m + 2.0 * PI * self.radius_m
    }

    /// Centre of the upper sprocket (m).
    pub fn upper_centre(&self) -> Vec3 {
        self.origin + self.up * self.centre_distance_m
    }

    /// Frame at arc length `s` (m; taken modulo the loop length).
    pub fn frame(&self, s: Real) -> ChainFrame {
        let (c, r) = (self.centre_distance_m, self.radius_m);
        let s = s.rem_euclid(self.length());
        let (u, n) = (self.up, self.normal);
        let half = PI * r;
        let (a, b, t, nn, on_arc) = if s < c {
            (s, r, u, n, false)
        } else if s < c + half {
            let phi = (s - c) / r;
            let (sp, cp) = phi.sin_cos();
            (c + r * sp, r * cp, u * cp - n * sp, u * sp + n * cp, true)
        } else if s < 2.0 * c + half {
            (c - (s - c - half), -r, -u, -n, false)
        } else {
            let phi = (s - 2.0 * c - half) / r;
            let (sp, cp) = phi.sin_cos();
            (-r * sp, -r * cp, -u * cp + n * sp, -u * sp - n * cp, true)
        };
        ChainFrame { point: self.origin + u * a + n * b, tangent: t, normal: nn, on_arc }
    }

    /// Angular velocity (rad/s) of a body fixed to the chain at arc length `s` when the chain moves at
    /// `speed_mps`: v/R about the sprocket axis on the arcs, zero on the straight runs.
    pub fn omega(&self, s: Real, speed_mps: Real) -> Vec3 {
        let f = self.frame(s);
        if f.on_arc { -f.across() * (speed_mps / self.radius_m) } else { Vec3::zeros() }
    }

    /// Coordinates (along the upward run from the lower axis, along the normal) (m) of world point `p`
    /// in the chain plane's frame: the second is the height above the pitch line of the upward run
    /// plus R.
    pub fn plane_coords(&self, p: &Vec3) -> (Real, Real) {
        let d = p - self.origin;
        (d.dot(&self.up), d.dot(&self.normal))
    }
}

/// Where the chain is: distance travelled by the pitch line (m) and its speed (m/s).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ChainState {
    /// Distance travelled by any point of the chain since the start (m).
    pub travel_m: Real,
    /// Speed of the pitch line (m/s).
    pub speed_mps: Real,
}

impl ChainState {
    /// This state with a vibration of the chain along its path added at time `t_s` (s): displacement
    /// `amplitude_m` (m) · sin(2π f t) on the travel, its derivative `amplitude_m` · 2π f · cos(2π f t)
    /// (m/s) on the speed, f = `frequency_hz` (Hz).
    pub fn vibrated(self, amplitude_m: Real, frequency_hz: Real, t_s: Real) -> Self {
        let w = 2.0 * PI * frequency_hz;
        let (s, c) = (w * t_s).sin_cos();
        Self { travel_m: self.travel_m + amplitude_m * s, speed_mps: self.speed_mps + amplitude_m * w * c }
    }
}

/// A source of the chain's position over time: the paper's uniform speed here; a hydraulic drive
/// model implements it too.
pub trait ChainSource {
    /// Chain state at time `t_s` (s). Called with non-decreasing times.
    fn state_at(&mut self, t_s: Real) -> ChainState;
}

/// The chain moves at a constant speed from a start time (the paper's EDEM model).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UniformChain {
    /// Speed of the pitch line once started (m/s).
    pub speed_mps: Real,
    /// Start time (s).
    pub start_s: Real,
}

impl ChainSource for UniformChain {
    fn state_at(&mut self, t_s: Real) -> ChainState {
        if t_s <= self.start_s {
            ChainState::default()
        } else {
            ChainState { travel_m: self.speed_mps * (t_s - self.start_s), speed_mps: self.speed_mps }
        }
    }
}

/// The uniform chain of [`UniformChain`] driven through a sprocket's chordal action, at the same mean
/// speed: the drive wheel turns at the constant ω = `speed_mps` / (z p / 2π) (rad/s) from `start_s`
/// (before it the chain rests, as [`UniformChain`]'s), θ = ω (t − start). Within each tooth the engaged
/// link's pitch point is at φ = (θ mod 2π/z) − π/z ∈ [−π/z, π/z) from the sprocket's vertical, so the
/// chain's travel is x = p ⌊θ / (2π/z)⌋ + R_p (sin φ + sin(π/z)) (m) and its speed v = ω R_p cos φ
/// (m/s), R_p = p / (2 sin(π/z)) the pitch radius: one pitch p per tooth, mean speed `speed_mps`, a speed
/// ripple of 1 − cos(π/z) of the peak at the tooth frequency z ω / 2π.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChordalChain {
    /// Mean speed of the pitch line once started (m/s).
    pub speed_mps: Real,
    /// Start time (s).
    pub start_s: Real,
    /// Chain pitch p (m).
    pub pitch_m: Real,
    /// Teeth of the drive sprocket z.
    pub teeth: u32,
}

impl ChordalChain {
    /// Sprocket pitch radius R_p = p / (2 sin(π/z)) (m).
    pub fn pitch_radius_m(&self) -> Real {
        self.pitch_m / (2.0 * (PI / self.teeth as Real).sin())
    }

    /// Angular speed of the drive wheel ω = 2π v / (z p) (rad/s).
    pub fn omega_radps(&self) -> Real {
        2.0 * PI * self.speed_mps / (self.teeth as Real * self.pitch_m)
    }
}

impl ChainSource for ChordalChain {
    fn state_at(&mut self, t_s: Real) -> ChainState {
        if t_s <= self.start_s {
            return ChainState::default();
        }
        let z = self.teeth as Real;
        let (w, rp) = (self.omega_radps(), self.pitch_radius_m());
        let tooth = 2.0 * PI / z;
        let theta = w * (t_s - self.start_s);
        let k = (theta / tooth).floor();
        let phi = theta - k * tooth - PI / z;
        ChainState { travel_m: self.pitch_m * k + rp * (phi.sin() + (PI / z).sin()), speed_mps: w * rp * phi.cos() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn loop117() -> ChainLoop {
        ChainLoop::new(Vec3::zeros(), 117.0, 0.7366, 0.0902)
    }

    #[test]
    fn frame_is_continuous_and_orthonormal() {
        let l = loop117();
        let n = 4000;
        let ds = l.length() / n as Real;
        let mut prev = l.frame(0.0);
        for k in 1..=n {
            let f = l.frame(k as Real * ds);
            assert!((f.point - prev.point).norm() <= ds * 1.0001, "jump at {k}");
            assert!((f.tangent.norm() - 1.0).abs() < 1e-12 && f.tangent.dot(&f.normal).abs() < 1e-12);
            // The tangent is the derivative of the point.
            let fd = (f.point - prev.point) / ds;
            assert!((fd - 0.5 * (f.tangent + prev.tangent)).norm() < 1e-3);
            prev = f;
        }
        assert!((prev.point - l.frame(0.0).point).norm() < 1e-9);
    }

    #[test]
    fn omega_moves_the_frame() {
        // Finite difference of the orientation on the top arc equals the analytic angular velocity.
        let l = loop117();
        let v = 0.848;
        let s = l.centre_distance_m + 0.1;
        let dt = 1e-6;
        let q0 = l.frame(s).orientation();
        let q1 = l.frame(s + v * dt).orientation();
        let w = (q1 * q0.inverse()).scaled_axis() / dt;
        assert!((w - l.omega(s, v)).norm() < 1e-6 * v / l.radius_m + 1e-9, "{w} vs {}", l.omega(s, v));
        assert_eq!(l.omega(0.3, v), Vec3::zeros());
    }

    #[test]
    fn angle_geometry() {
        // θ = 117°: the upward run is a ramp at 63° from the horizontal, its normal points into the
        // box (+y) and upwards.
        let l = loop117();
        assert!((l.up.z.atan2(-l.up.y).to_degrees() - 63.0).abs() < 1e-9);
        assert!(l.normal.y > 0.0 && l.normal.z > 0.0);
        let f = l.frame(0.2);
        assert!((f.across() - Vec3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
        assert!((l.length() - (2.0 * 0.7366 + 2.0 * PI * 0.0902)).abs() < 1e-12);
    }
}
