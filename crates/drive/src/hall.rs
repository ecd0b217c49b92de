//! The Hall sensor on the drive wheel: N magnets, a free-running 32-bit capture timer, Gaussian timing
//! jitter and the field faults (missing magnet, double pulses, stuck sensor, spacing error).
//!
//! Magnet k sits at angle a_k = 2πk/N + (−1)^k·e (e: the spacing error). A rising edge happens when the
//! wheel angle crosses a_k + 2πm forwards; its time is interpolated linearly in θ within the caller's step
//! (exact to far below the jitter at 40 µs steps), then the timer latches it at that time plus a Gaussian
//! jitter. Per crossing the random stream (ChaCha8, seeded) draws the jitter and one uniform for the
//! double pulse, whatever the faults, so that switching a fault does not reshuffle the other edges.
//!
//! Ordering: an edge is held until the call whose interval [t0, t1) contains its latched time and then
//! emitted, so every call's edges lie before its t1 and come out in time order. An edge whose negative
//! jitter reaches back before the step in which the magnet passed cannot be emitted in the past; it comes
//! out in that step's call with its true latched time, which is before that call's t0 (like a capture
//! register read at the next poll). Latched times are made non-decreasing over all edges (a later edge is
//! never stamped before one already emitted; this only matters when edges come within a few σ of each
//! other) and are at least 0.

use crate::config::HallConfig;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::f64::consts::PI;

/// floor(t·f) mod 2³² for time `t` (s) and timer frequency `hz` (Hz).
fn ticks(t: f64, hz: f64) -> u32 {
    (t * hz).floor().rem_euclid(4_294_967_296.0) as u32
}

/// One rising edge as the capture timer saw it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HallEdge {
    /// Simulated time at which the timer latched the edge (s).
    pub t_s: f64,
    /// Latched timer value floor(t·f) mod 2³² (ticks of 1/f s; the timer reads 0 at t = 0).
    pub ticks: u32,
    /// Index of the magnet that made the edge (0 … N−1).
    pub magnet: u32,
    /// Whether the edge is a spurious (double-pulse) one.
    pub spurious: bool,
}

/// The Hall sensor: turns the wheel's angle trajectory into timer-captured edges.
#[derive(Clone, Debug)]
pub struct HallSensor {
    config: HallConfig,
    rng: ChaCha8Rng,
    /// Edges latched but not yet emitted, sorted by time.
    pending: Vec<HallEdge>,
    /// Latched time of the last emitted edge (s).
    last_t: f64,
}

impl HallSensor {
    /// A sensor with the configuration's magnets, timer, jitter, seed and faults (assumed validated).
    pub fn new(config: HallConfig) -> Self {
        let rng = ChaCha8Rng::seed_from_u64(config.seed);
        Self { config, rng, pending: Vec::new(), last_t: 0.0 }
    }

    /// The sensor's configuration.
    pub fn config(&self) -> &HallConfig {
        &self.config
    }

    /// Angle of magnet `k` on the wheel (rad): 2πk/N + (−1)^k·e.
    pub fn magnet_angle_rad(&self, k: u32) -> f64 {
        let n = self.config.magnets;
        let sign = if k.is_multiple_of(2) { 1.0 } else { -1.0 };
        2.0 * PI * f64::from(k % n) / f64::from(n) + sign * self.config.faults.spacing_error_rad
    }

    /// Timer reading at time `t_s` (s): floor(t·f) mod 2³².
    pub fn ticks_at(&self, t_s: f64) -> u32 {
        ticks(t_s, self.config.timer_hz)
    }

    /// Edges latched but not yet emitted (their time is at or after the last call's t1).
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Advances the sensor over the step [`t0_s`, `t1_s`) (s) in which the wheel turned from `theta0_rad` to
    /// `theta1_rad` (rad), and appends to `out`, in time order, the edges latched before `t1_s`. Only forward
    /// motion makes edges: a magnet at angle a counts when θ0 ≤ a < θ1. An edge latched at or after `t1_s` is
    /// held for the call whose interval contains it; one whose negative jitter reaches before `t0_s` comes
    /// out in this call with its (earlier) latched time; see the module's notes on ordering.
    pub fn advance(&mut self, t0_s: f64, theta0_rad: f64, t1_s: f64, theta1_rad: f64, out: &mut Vec<HallEdge>) {
        let n = self.config.magnets;
        if theta1_rad > theta0_rad && n > 0 {
            let slot = 2.0 * PI / f64::from(n);
            // |e| < slot/2 keeps the magnet angles increasing in the global index j; start one slot early.
            let mut j = (theta0_rad / slot).floor() as i64 - 1;
            loop {
                let k = j.rem_euclid(i64::from(n)) as u32;
                let rev = j.div_euclid(i64::from(n)) as f64;
                let a = 2.0 * PI * rev + self.magnet_angle_rad(k);
                if a >= theta1_rad {
                    break;
                }
                if a >= theta0_rad {
                    let t = t0_s + (a - theta0_rad) / (theta1_rad - theta0_rad) * (t1_s - t0_s);
                    self.crossing(t, k);
                }
                j += 1;
            }
        }
        let ready = self.pending.partition_point(|e| e.t_s < t1_s);
        let hz = self.config.timer_hz;
        for mut e in self.pending.drain(..ready) {
            e.t_s = e.t_s.max(self.last_t);
            e.ticks = ticks(e.t_s, hz);
            self.last_t = e.t_s;
            out.push(e);
        }
    }

    /// A magnet `k` passed the sensor at time `t` (s): latch the edge (and a spurious one) unless faulted.
    fn crossing(&mut self, t: f64, k: u32) {
        let z: f64 = self.rng.sample(StandardNormal);
        let u: f64 = self.rng.random();
        let f = &self.config.faults;
        if f.missing_magnet == Some(k) {
            return;
        }
        let t_l = (t + self.config.jitter_s * z).max(0.0);
        let spurious = (u < f.double_pulse_probability).then_some(t_l + f.double_pulse_delay_s);
        for (t_e, spurious) in [(Some(t_l), false), (spurious, true)] {
            let Some(t_e) = t_e else { continue };
            if f.stuck_from_s.is_some_and(|ts| t_e >= ts) {
                continue;
            }
            let edge = HallEdge { t_s: t_e, ticks: 0, magnet: k, spurious };
            let at = self.pending.partition_point(|e| e.t_s <= t_e);
            self.pending.insert(at, edge);
        }
    }
}
