//! Test helpers (core only): a Hall-sensor wheel that produces capture ticks control period by control period,
//! with the field faults of `spec/drive.md`, and a small deterministic random generator.

use crate::SensorFrame;
use crate::estimator::SpeedEstimator;

/// SplitMix64: deterministic, portable pseudo-random numbers.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(2.0 * core::f64::consts::PI * u2)
    }
}

/// Edge times of one control period.
pub struct Edges {
    pub ticks: [u32; 16],
    pub count: u32,
    pub now: u32,
}

/// A wheel with N magnets; its angle (in revolutions) is integrated from a speed given each sub-step.
pub struct Wheel {
    pub magnets: usize,
    pub timer_hz: f64,
    /// Added (wrapping) to every tick: start the timer anywhere, e.g. near `u32::MAX`.
    pub tick0: u32,
    /// Spacing error of each magnet, as a fraction of the nominal pitch 1/N.
    pub spacing: [f64; 64],
    /// This magnet makes no edge.
    pub missing: Option<usize>,
    /// Every `double_every`-th edge gets a spurious echo `double_delay_s` later (0 = none).
    pub double_every: u64,
    pub double_delay_s: f64,
    /// Timing jitter of each edge, σ in s.
    pub jitter_s: f64,
    pub t: f64,
    /// Angle in revolutions.
    pub angle: f64,
    /// Index of the next magnet position to pass (counts up forever).
    next: u64,
    edges_made: u64,
    echo: Option<f64>,
    rng: Rng,
}

impl Wheel {
    pub fn new(magnets: usize, phase: f64, seed: u64) -> Self {
        Self {
            magnets,
            timer_hz: 1e6,
            tick0: 0,
            spacing: [0.0; 64],
            missing: None,
            double_every: 0,
            double_delay_s: 0.0,
            jitter_s: 0.0,
            t: 0.0,
            angle: phase,
            next: 1,
            edges_made: 0,
            echo: None,
            rng: Rng(seed),
        }
    }

    fn position(&self, k: u64) -> f64 {
        let n = self.magnets as u64;
        (k as f64 + self.spacing[(k % n) as usize]) / n as f64
    }

    fn tick(&self, t: f64) -> u32 {
        (libm::floor(t * self.timer_hz) as u64 as u32).wrapping_add(self.tick0)
    }

    fn push(&self, out: &mut Edges, t: f64) {
        if (out.count as usize) < 16 {
            out.ticks[out.count as usize] = self.tick(t);
        }
        out.count += 1;
    }

    /// Advance by `period_s` with the speed `rpm(t)` (rpm), in sub-steps of `dt` s.
    pub fn run(&mut self, period_s: f64, dt: f64, rpm: &dyn Fn(f64) -> f64) -> Edges {
        let mut out = Edges { ticks: [0; 16], count: 0, now: 0 };
        let end = self.t + period_s;
        let steps = libm::ceil(period_s / dt - 1e-9) as usize;
        let h = period_s / steps as f64;
        for i in 0..steps {
            let t0 = self.t;
            let t1 = if i + 1 == steps { end } else { t0 + h };
            let a0 = self.angle;
            let a1 = a0 + 0.5 * (rpm(t0) + rpm(t1)) / 60.0 * (t1 - t0);
            while self.position(self.next) <= a1 {
                let x = self.position(self.next);
                let te = t0 + (t1 - t0) * (x - a0) / (a1 - a0).max(1e-300);
                let k = self.next;
                self.next += 1;
                if self.missing == Some((k % self.magnets as u64) as usize) {
                    continue;
                }
                if let Some(e) = self.echo.take_if(|e| *e <= te) {
                    self.push(&mut out, e);
                }
                let tj = te + self.jitter_s * self.rng.normal();
                self.push(&mut out, tj);
                self.edges_made += 1;
                if self.double_every > 0 && self.edges_made.is_multiple_of(self.double_every) {
                    self.echo = Some(tj + self.double_delay_s);
                }
            }
            if let Some(e) = self.echo.take_if(|e| *e <= t1) {
                self.push(&mut out, e);
            }
            self.angle = a1;
            self.t = t1;
        }
        out.now = self.tick(end);
        out
    }

    /// Feed one control period into an estimator; returns its update.
    pub fn feed(&mut self, est: &mut dyn SpeedEstimator, period_s: f64, rpm: &dyn Fn(f64) -> f64) -> f64 {
        let e = self.run(period_s, 1e-4, rpm);
        for &t in &e.ticks[..(e.count as usize).min(16)] {
            est.on_edge(t);
        }
        if e.count > 16 {
            est.on_lost_edges(e.count - 16);
        }
        est.update(e.now)
    }

    /// One control period as a sensor frame.
    pub fn frame(&mut self, seq: u64, period_s: f64, rpm: &dyn Fn(f64) -> f64) -> SensorFrame {
        let e = self.run(period_s, 1e-4, rpm);
        SensorFrame {
            seq,
            sim_time_ns: libm::round(self.t * 1e9) as u64,
            period_ns: libm::round(period_s * 1e9) as u64,
            timer_hz: self.timer_hz as u32,
            timer_now: e.now,
            edge_count: e.count,
            edge_ticks: e.ticks,
            ..Default::default()
        }
    }
}
