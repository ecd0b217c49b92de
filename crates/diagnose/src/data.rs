//! What a trial folder gives the diagnosis: the counted bars with the inputs the fill model is conditioned
//! on, the Hall intervals, and the drive samples of steady running.

use canetwin_meter::surrogate::FedLatch;
use canetwin_trial::Trial;

/// One counted bar.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bar {
    /// Time it crossed the counting line (s, the trial's clock).
    pub t_s: f64,
    /// Which bar (0 … rake_bars − 1).
    pub bar_index: u32,
    /// Billets counted.
    pub count: u32,
    /// Drive-wheel speed (rpm) when it crossed.
    pub rpm: f64,
    /// Billets in the box (the `box_remaining` column, or loaded minus those counted before).
    pub box_remaining: f64,
    /// The previous counted bar's count.
    pub prev: Option<u32>,
    /// Phase of the drive wheel's revolution when it crossed (0 … 1).
    pub wheel_phase: f64,
    /// Whether a feed was topping the box up: in a trial that counted more billets than it loaded,
    /// from the first bar at or below the median box level on ([`FedLatch::of_record`]).
    pub fed: bool,
}

/// Steady-running drive samples.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DriveSeries {
    /// Sample interval (s).
    pub dt_s: f64,
    /// Times (s).
    pub t_s: Vec<f64>,
    /// Line pressure (Pa).
    pub pressure_pa: Vec<f64>,
    /// Valve command (0 … 1).
    pub valve: Vec<f64>,
    /// Wheel speed (rpm): the true speed where logged, else the estimate.
    pub rpm: Vec<f64>,
}

/// The trial reduced to what the diagnosis tests.
#[derive(Clone, Debug, PartialEq)]
pub struct Observed {
    /// Chain angle (degrees).
    pub angle_deg: f64,
    /// Rake bars on the chain.
    pub rake_bars: u32,
    /// Billets loaded.
    pub billets: u32,
    /// Setpoint (rpm), when the trial ran at one.
    pub setpoint_rpm: Option<f64>,
    /// When the chain started (s).
    pub chain_start_s: f64,
    /// Sprocket teeth z.
    pub teeth: u32,
    /// Magnets N on the Hall wheel.
    pub magnets: u32,
    /// Chain travel per wheel revolution z·p (m).
    pub travel_per_rev_m: f64,
    /// Counted bars in time order.
    pub bars: Vec<Bar>,
    /// Hall edges (s).
    pub hall_s: Vec<f64>,
    /// Drive samples after the start-up.
    pub drive: Option<DriveSeries>,
    /// End of the data (s).
    pub end_s: f64,
    /// Revolutions of the drive wheel since the trial's start, against time: (s, revolutions).
    pub wheel_revs: Vec<(f64, f64)>,
    /// When the chain stopped for good before the log ended (s): a stall (a jam against the relief
    /// valve, the controller's stall protection). The data end there: the drive and Hall statistics and
    /// the baseline's runs cover the running part only.
    pub stopped_at_s: Option<f64>,
    /// The billets' angle of repose measured beside the trial, one per repeat (degrees; empty: none).
    pub repose_deg: Vec<f64>,
}

/// Below this wheel speed (rpm) the chain counts as stopped.
pub const STOPPED_RPM: f64 = 1.0;
/// A stop counts as a stall when the log runs on this long after it (s).
pub const STALL_MIN_S: f64 = 2.0;
/// Drive samples this long before a stall are left out: the jam's build-up is not steady running (s).
pub const STALL_MARGIN_S: f64 = 1.0;

/// When the wheel stopped for good (speed below [`STOPPED_RPM`] from then to the end of `speed_t`, at
/// least [`STALL_MIN_S`] before the end), after `after_s`.
fn stopped_at(speed_t: &[(f64, f64)], after_s: f64) -> Option<f64> {
    let end = speed_t.last()?.0;
    let i = speed_t.iter().rposition(|&(_, v)| v.abs() >= STOPPED_RPM)?;
    let t = speed_t.get(i + 1)?.0;
    (t > after_s && end - t >= STALL_MIN_S).then_some(t)
}

/// Samples of the first seconds after the chain starts are left out of the drive and Hall statistics
/// (the speed loop's start-up transient) (s).
pub const SETTLE_S: f64 = 3.0;

impl Observed {
    /// Reduces a trial read through `canetwin-trial`. `default_teeth`, `default_pitch_m` and
    /// `default_magnets` stand in for device keys the trial leaves out.
    pub fn from_trial(trial: &Trial, default_teeth: u32, default_pitch_m: f64, default_magnets: u32) -> Self {
        let m = &trial.meta;
        let teeth = m.device.sprocket_teeth.unwrap_or(default_teeth);
        let pitch = m.device.chain_pitch_m.unwrap_or(default_pitch_m);
        let travel_per_rev = f64::from(teeth) * pitch;
        let setpoint = m.run.setpoint_rpm;
        let start = m.run.chain_start_s;
        // Wheel speed over time: the drive log's true speed (else estimate, else chain speed), else the
        // bars' chain speeds, else the setpoint.
        let mut speed_t: Vec<(f64, f64)> = Vec::new();
        if let Some(d) = &trial.drive {
            for r in d {
                let v = r.true_rpm.or(r.chain_speed_mps.map(|v| v * 60.0 / travel_per_rev)).or(r.estimated_rpm);
                if let Some(v) = v {
                    speed_t.push((r.t_s, v));
                }
            }
        }
        let logged = speed_t.clone();
        let rpm_of_bar = |f: &canetwin_trial::FillRow| -> f64 {
            if let Some(v) = f.chain_speed_mps {
                return v * 60.0 / travel_per_rev;
            }
            interpolate(&logged, f.t_s).or(setpoint).unwrap_or(90.0)
        };
        if speed_t.is_empty() {
            speed_t = trial.fills.iter().map(|f| (f.t_s, rpm_of_bar(f))).collect();
            let first = speed_t.first().map_or(0.0, |s| s.1);
            speed_t.insert(0, (start, first));
        }
        // Revolutions of the wheel since the start, by the trapezoid rule over the speed samples.
        let mut revs = Vec::with_capacity(speed_t.len());
        let mut acc = 0.0;
        for (i, &(t, v)) in speed_t.iter().enumerate() {
            if i > 0 {
                let (t0, v0) = speed_t[i - 1];
                acc += 0.5 * (v + v0) / 60.0 * (t - t0);
            }
            revs.push((t, acc));
        }
        let loaded = m.device.billets_loaded.unwrap_or(200);
        let mut taken = 0u64;
        let mut prev = None;
        let mut bars: Vec<Bar> = trial
            .fills
            .iter()
            .map(|f| {
                let b = Bar {
                    t_s: f.t_s,
                    bar_index: f.bar_index,
                    count: f.count,
                    rpm: rpm_of_bar(f),
                    box_remaining: f.box_remaining.map_or((loaded as f64 - taken as f64).max(0.0), f64::from),
                    prev,
                    wheel_phase: interpolate(&revs, f.t_s).unwrap_or(0.0).rem_euclid(1.0),
                    fed: false,
                };
                taken += u64::from(f.count);
                prev = Some(f.count);
                b
            })
            .collect();
        let (mut latch, _) = FedLatch::of_record(loaded, bars.iter().map(|b| (b.count, b.box_remaining)));
        for b in &mut bars {
            b.fed = latch.update(b.box_remaining);
        }
        let stopped_at_s = if trial.drive.is_some() { stopped_at(&speed_t, start + SETTLE_S) } else { None };
        let until = stopped_at_s.map_or(f64::INFINITY, |t| t - STALL_MARGIN_S);
        let hall_s: Vec<f64> =
            trial.hall.as_ref().map(|h| h.iter().map(|r| r.t_s).filter(|&t| t < until).collect()).unwrap_or_default();
        let drive = trial.drive.as_ref().and_then(|d| {
            let rows: Vec<_> = d
                .iter()
                .filter(|r| r.t_s >= start + SETTLE_S && r.t_s < until)
                .filter_map(|r| Some((r.t_s, r.pressure_pa?, r.valve_command?, r.true_rpm.or(r.estimated_rpm)?)))
                .collect();
            if rows.len() < 64 {
                return None;
            }
            let dt = (rows[rows.len() - 1].0 - rows[0].0) / (rows.len() - 1) as f64;
            Some(DriveSeries {
                dt_s: dt,
                t_s: rows.iter().map(|r| r.0).collect(),
                pressure_pa: rows.iter().map(|r| r.1).collect(),
                valve: rows.iter().map(|r| r.2).collect(),
                rpm: rows.iter().map(|r| r.3).collect(),
            })
        });
        let end_s = trial
            .fills
            .last()
            .map(|f| f.t_s)
            .into_iter()
            .chain(hall_s.last().copied())
            .chain(trial.drive.as_ref().and_then(|d| d.last().map(|r| r.t_s)))
            .fold(start, f64::max)
            .min(stopped_at_s.unwrap_or(f64::INFINITY));
        Self {
            angle_deg: m.device.chain_angle_deg,
            rake_bars: m.device.rake_bars_on_chain,
            billets: loaded,
            setpoint_rpm: setpoint,
            chain_start_s: start,
            teeth,
            magnets: m.device.hall_magnets.unwrap_or(default_magnets),
            travel_per_rev_m: travel_per_rev,
            bars,
            hall_s,
            drive,
            end_s,
            wheel_revs: revs,
            stopped_at_s,
            repose_deg: trial.meta.repose.as_ref().map(|r| r.angles_deg.clone()).unwrap_or_default(),
        }
    }

    /// Mean wheel speed of the counted bars (rpm).
    pub fn mean_rpm(&self) -> f64 {
        if self.bars.is_empty() {
            return self.setpoint_rpm.unwrap_or(90.0);
        }
        self.bars.iter().map(|b| b.rpm).sum::<f64>() / self.bars.len() as f64
    }

    /// Whether more billets were counted than loaded (the box was refilled).
    pub fn was_fed(&self) -> bool {
        self.bars.iter().map(|b| u64::from(b.count)).sum::<u64>() > u64::from(self.billets)
    }

    /// The supply as the counts show it, for a fed trial (the twin's level feed, [`FeedMode::Level`]):
    /// the level it topped the box up to, and the rate (billets/s) at which it added billets where it
    /// could not keep up, or None where the data do not show that rate.
    ///
    /// Each bar's `box_remaining` is the box before it took its billets, and between two bars only the
    /// supply changes the box. After the box first came down to its median (the billets loaded drain
    /// first), a supply that keeps up holds the box at its level: the median is within 3 billets (or 5 %)
    /// of the box's 95th percentile, and the median is the level, with no rate to see (a DEM supply drops
    /// billets in lumps that overshoot the level by a few). Otherwise the box sat below the level, which
    /// is the most it held; where the box before the next bar was still more than 3 billets below that,
    /// the supply ran at its full rate all the way between the two bars, and the rate is what it added over
    /// those intervals per second of them, given at least 10 s of them.
    ///
    /// [`FeedMode::Level`]: canetwin_meter::config::FeedMode::Level
    pub fn feed(&self) -> (f64, Option<f64>) {
        let median = self.median_box();
        let Some(first) = self.bars.iter().position(|b| b.box_remaining <= median) else {
            return (median, None);
        };
        let after = &self.bars[first..];
        let mut levels: Vec<f64> = after.iter().map(|b| b.box_remaining).collect();
        levels.sort_by(f64::total_cmp);
        let top = levels[((levels.len() - 1) as f64 * 0.95).round() as usize];
        if median >= top - (0.05 * top).max(3.0) {
            return (median, None);
        }
        let level = levels[levels.len() - 1];
        let (mut added, mut dt) = (0.0, 0.0);
        for w in after.windows(2) {
            let left = w[0].box_remaining - f64::from(w[0].count);
            if w[1].box_remaining < level - 3.0 && w[1].t_s > w[0].t_s {
                added += (w[1].box_remaining - left).max(0.0);
                dt += w[1].t_s - w[0].t_s;
            }
        }
        (level, (dt >= 10.0).then(|| added / dt))
    }

    /// Median billets in the box over the counted bars.
    pub fn median_box(&self) -> f64 {
        let mut v: Vec<f64> = self.bars.iter().map(|b| b.box_remaining).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::from(self.billets))
    }
}

/// Linear interpolation in time-ordered samples; clamped at the ends; None without samples.
pub fn interpolate(s: &[(f64, f64)], t: f64) -> Option<f64> {
    let first = s.first()?;
    if t <= first.0 {
        return Some(first.1);
    }
    let i = s.partition_point(|p| p.0 <= t);
    if i >= s.len() {
        return Some(s[s.len() - 1].1);
    }
    let (a, b) = (s[i - 1], s[i]);
    let w = if b.0 > a.0 { (t - a.0) / (b.0 - a.0) } else { 1.0 };
    Some(a.1 + w * (b.1 - a.1))
}

/// The most a drive-log step may differ from the log's median step (as a share of it): the spectra and
/// the lock-in read the log as evenly sampled.
pub const DRIVE_STEP_TOLERANCE: f64 = 0.5;

/// How long after the drive log's last sample (s) a Hall edge or a counted bar may come: the files are
/// one run's record.
pub const RECORD_END_TOLERANCE_S: f64 = 1.0;

/// Checks that `trial`'s files can be read as one evenly logged run, which the diagnosis assumes: the
/// drive log's samples evenly spaced (each step within [`DRIVE_STEP_TOLERANCE`] of the median step),
/// and no Hall edge or counted bar more than [`RECORD_END_TOLERANCE_S`] after the log's end (without a
/// drive log: the Hall edges and the bars ending within a minute of each other). A gap or a stray late
/// time would otherwise put false lines in the spectra or stretch the simulated run to it.
pub fn check_record(trial: &Trial) -> Result<(), crate::DiagnoseError> {
    let err = |m: String| Err(crate::DiagnoseError::Data(m));
    let hall_end = trial.hall.as_ref().and_then(|h| h.last().map(|r| (h.len(), r.t_s)));
    let fills_end = trial.fills.last().map(|f| (trial.fills.len(), f.t_s));
    if let Some(d) = trial.drive.as_ref().filter(|d| d.len() >= 3) {
        let mut steps: Vec<f64> = d.windows(2).map(|w| w[1].t_s - w[0].t_s).collect();
        steps.sort_by(f64::total_cmp);
        let median = steps[steps.len() / 2];
        if median.is_nan() || median <= 0.0 {
            return err(format!("drive.csv: the samples' median step is {median} s; the log needs a positive step"));
        }
        for (k, w) in d.windows(2).enumerate() {
            let step = w[1].t_s - w[0].t_s;
            if (step - median).abs() > DRIVE_STEP_TOLERANCE * median {
                return err(format!(
                    "drive.csv: row {} (t = {} s) comes {step:.6} s after the one before, where the log's step is \
                     {median:.6} s; the diagnosis needs an evenly sampled drive log (no gaps)",
                    k + 2,
                    w[1].t_s
                ));
            }
        }
        let end = d[d.len() - 1].t_s;
        for (file, last) in [("hall.csv", hall_end), ("fills.csv", fills_end)] {
            if let Some((row, t)) = last
                && t > end + RECORD_END_TOLERANCE_S
            {
                return err(format!(
                    "{file}: row {row} (t = {t} s) is after the drive log's end ({end} s); the files are not one run's record"
                ));
            }
        }
    } else if let (Some((hr, ht)), Some((fr, ft))) = (hall_end, fills_end)
        && (ht - ft).abs() > 60.0
    {
        let (file, row, t, other) = if ht > ft { ("hall.csv", hr, ht, ft) } else { ("fills.csv", fr, ft, ht) };
        return err(format!(
            "{file}: row {row} (t = {t} s) is more than a minute after the other file's last time ({other} s); the \
             files are not one run's record"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stall_is_the_last_stop_with_the_log_running_on() {
        // Runs at 90 rpm, stops at 10 s, the log goes on to 20 s.
        let s: Vec<(f64, f64)> =
            (0..=200).map(|i| i as f64 * 0.1).map(|t| (t, if t < 10.0 { 90.0 } else { 0.0 })).collect();
        let t = stopped_at(&s, 3.0).unwrap();
        assert!((t - 10.0).abs() < 0.11, "{t}");
        // A stop at the very end (the run's own end) or a pause it recovers from is not a stall.
        let end: Vec<(f64, f64)> = (0..=200).map(|i| (i as f64 * 0.1, if i < 195 { 90.0 } else { 0.0 })).collect();
        assert_eq!(stopped_at(&end, 3.0), None);
        let pause: Vec<(f64, f64)> =
            (0..=200).map(|i| (i as f64 * 0.1, if (80..120).contains(&i) { 0.0 } else { 90.0 })).collect();
        assert_eq!(stopped_at(&pause, 3.0), None);
        // Never running: not a stall after the settling time either.
        let never: Vec<(f64, f64)> = (0..=200).map(|i| (i as f64 * 0.1, 0.0)).collect();
        assert_eq!(stopped_at(&never, 3.0), None);
    }
}
