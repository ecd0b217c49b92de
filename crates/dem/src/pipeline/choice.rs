//! Whether the thread team or the calling thread alone runs the steps, chosen by timing both now and
//! then.
//!
//! Why: a step of a few hundred spheres is tens of microseconds, and the team hands work between
//! cores three times a step. On a virtual machine whose two vCPUs the host places far apart (a
//! cache-line round trip of ~0.5 µs instead of ~0.1 µs; seen on this project's 2-vCPU machines for
//! minutes at a time) or whose second vCPU is busy with another process, two threads ran the
//! `box600` case at 10–16 M sphere-steps/s where one ran at 16 M. The results are the same bits
//! whichever runs (the engine's partition-independence, tested), so the choice is free to follow
//! the clock: it changes only the speed.
//!
//! How: every so often a probe runs interleaved blocks of [`BLOCK`] steps alone and with the team,
//! [`PROBE_BLOCKS`] each, and compares the median step times; one thread is chosen only when it is at
//! least [`MARGIN`] faster. The probes start [`FIRST_PROBE`] steps after the team first ran, and their
//! spacing doubles while the choice stays the same (from [`MIN_PERIOD`] to [`MAX_PERIOD`] steps), so
//! that a run that keeps its choice spends well under 1 % of its steps probing.

/// Steps in one probe block.
pub(crate) const BLOCK: u64 = 8;
/// Blocks of each kind in one probe.
pub(crate) const PROBE_BLOCKS: u64 = 8;
/// One thread is chosen only when its median step is at least this fraction faster than the team's.
pub(crate) const MARGIN: f64 = 0.05;
/// Steps before the first probe.
pub(crate) const FIRST_PROBE: u64 = 2048;
/// Shortest and longest spacing of probes (steps).
pub(crate) const MIN_PERIOD: u64 = 4096;
pub(crate) const MAX_PERIOD: u64 = 131_072;

/// The choice and its probe schedule.
#[derive(Clone, Debug)]
pub(crate) struct ThreadChoice {
    /// Probe at all (otherwise the team runs every step).
    pub(crate) enabled: bool,
    /// The current choice outside probes.
    serial: bool,
    /// Steps counted since the team first ran.
    steps: u64,
    next_probe: u64,
    period: u64,
    /// Step times (s) of the probe under way: alone, with the team.
    alone: Vec<f64>,
    team: Vec<f64>,
    /// Steps the team ran.
    team_steps: u64,
}

impl Default for ThreadChoice {
    fn default() -> Self {
        Self {
            enabled: true,
            serial: false,
            steps: 0,
            next_probe: FIRST_PROBE,
            period: MIN_PERIOD,
            alone: Vec::new(),
            team: Vec::new(),
            team_steps: 0,
        }
    }
}

impl ThreadChoice {
    /// Whether the coming step runs on one thread.
    pub(crate) fn serial_now(&self) -> bool {
        if !self.enabled {
            return false;
        }
        match self.probe_index() {
            // Blocks alternate, starting alone.
            Some(k) => (k / BLOCK).is_multiple_of(2),
            None => self.serial,
        }
    }

    /// Index of the coming step within the probe under way.
    fn probe_index(&self) -> Option<u64> {
        let k = self.steps.checked_sub(self.next_probe)?;
        (k < 2 * BLOCK * PROBE_BLOCKS).then_some(k)
    }

    /// Records the step just run (whether alone, and its wall time in s) and, at the end of a probe,
    /// makes the choice.
    pub(crate) fn record(&mut self, serial: bool, seconds: f64) {
        if !serial {
            self.team_steps += 1;
        }
        if !self.enabled {
            return;
        }
        if let Some(k) = self.probe_index() {
            if serial {
                self.alone.push(seconds)
            } else {
                self.team.push(seconds)
            }
            if k + 1 == 2 * BLOCK * PROBE_BLOCKS {
                let choose_serial = median(&mut self.alone) < (1.0 - MARGIN) * median(&mut self.team);
                self.period = if choose_serial == self.serial { (2 * self.period).min(MAX_PERIOD) } else { MIN_PERIOD };
                self.serial = choose_serial;
                self.alone.clear();
                self.team.clear();
                self.next_probe = self.steps + 1 + self.period;
            }
        }
        self.steps += 1;
    }

    /// Sets the choice outside probes (tests: a run that switches between one thread and the team).
    #[cfg(test)]
    pub(crate) fn force(&mut self, serial: bool) {
        self.serial = serial;
        self.next_probe = u64::MAX;
    }

    /// Steps the team ran since the world was made.
    pub(crate) fn team_steps(&self) -> u64 {
        self.team_steps
    }
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::INFINITY;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `n` steps where a step alone takes `alone` s and one with the team `team` s; returns the
    /// choice's record of which steps ran alone.
    fn drive(c: &mut ThreadChoice, n: u64, alone: f64, team: f64) -> Vec<bool> {
        (0..n)
            .map(|_| {
                let s = c.serial_now();
                c.record(s, if s { alone } else { team });
                s
            })
            .collect()
    }

    #[test]
    fn the_team_runs_until_the_first_probe_and_stays_when_faster() {
        let mut c = ThreadChoice::default();
        let s = drive(&mut c, FIRST_PROBE, 2.0, 1.0);
        assert!(s.iter().all(|&x| !x));
        // The probe: blocks alone and with the team, alternately.
        let p = drive(&mut c, 2 * BLOCK * PROBE_BLOCKS, 2.0, 1.0);
        assert_eq!(p.iter().filter(|&&x| x).count() as u64, BLOCK * PROBE_BLOCKS);
        assert!(p[..BLOCK as usize].iter().all(|&x| x) && p[BLOCK as usize..2 * BLOCK as usize].iter().all(|&x| !x));
        // The team stays; the next probe comes after twice the shortest spacing.
        let after = drive(&mut c, 2 * MIN_PERIOD, 2.0, 1.0);
        assert!(after.iter().all(|&x| !x));
        assert_eq!(c.period, 2 * MIN_PERIOD);
    }

    #[test]
    fn one_thread_is_chosen_when_clearly_faster_and_the_team_again_when_it_recovers() {
        let mut c = ThreadChoice::default();
        drive(&mut c, FIRST_PROBE + 2 * BLOCK * PROBE_BLOCKS, 1.0, 1.6);
        assert!(c.serial_now(), "one thread is 37 % faster");
        let between = drive(&mut c, MIN_PERIOD, 1.0, 1.6);
        assert!(between.iter().all(|&x| x));
        // The next probe finds the team faster again.
        drive(&mut c, 2 * BLOCK * PROBE_BLOCKS, 1.0, 0.6);
        assert!(!c.serial_now());
        assert_eq!(c.period, MIN_PERIOD);
    }

    #[test]
    fn a_small_gain_alone_keeps_the_team_and_disabled_means_always_the_team() {
        let mut c = ThreadChoice::default();
        drive(&mut c, FIRST_PROBE + 2 * BLOCK * PROBE_BLOCKS, 1.0, 1.02);
        assert!(!c.serial_now(), "2 % is within the margin");
        let mut d = ThreadChoice { enabled: false, ..Default::default() };
        let s = drive(&mut d, FIRST_PROBE + 4 * BLOCK * PROBE_BLOCKS, 1.0, 9.0);
        assert!(s.iter().all(|&x| !x));
        assert_eq!(d.team_steps(), FIRST_PROBE + 4 * BLOCK * PROBE_BLOCKS);
    }

    #[test]
    fn probes_thin_out_while_the_choice_holds() {
        let mut c = ThreadChoice::default();
        let s = drive(&mut c, 1_000_000, 2.0, 1.0);
        let alone = s.iter().filter(|&&x| x).count();
        assert!(c.period == MAX_PERIOD);
        assert!((alone as f64) < 0.005 * s.len() as f64, "{alone} steps alone of {}", s.len());
    }
}
