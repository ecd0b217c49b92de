//! The twin run at a trial's conditions (the surrogate fidelity, the same drive, Hall sensor and
//! controller), and the reference statistics of the baseline's own runs: what the drive and sensor data
//! look like when nothing is wrong, with the spread of the simulation itself.

use crate::DiagnoseError;
use crate::data::Observed;
use crate::signals::{HallStats, Spectrum, hall_stats, leakage_estimate, pressure_level};
use canetwin_meter::config::{FeedMode, Loaded, SeedFillingConfig};
use canetwin_meter::extensions::Extensions;
use canetwin_trial::Trial;
use canetwin_twin::config::{Fidelity, TwinConfig};
use canetwin_twin::cosim::NoSink;
use canetwin_twin::setup::{Prepared, sha256_hex};

/// The supply rate (billets/s) the runs use at least where the data show none: above what the bars take
/// at 90 rpm (about 14 billets/s at 117°), so that a box the data show at its level stays there.
pub const MIN_FEED_RATE_PER_S: f64 = 15.0;

/// The configurations the diagnosis simulates with.
#[derive(Clone, Debug)]
pub struct SimSetup {
    /// The twin's configuration (drive, Hall sensor, controller, surrogate).
    pub twin: Loaded<TwinConfig>,
    /// The seed meter's.
    pub meter: Loaded<SeedFillingConfig>,
}

impl SimSetup {
    /// The embedded default twin and seed meter.
    pub fn embedded() -> Result<Self, DiagnoseError> {
        use canetwin_meter::config::ScenarioConfig;
        let twin = TwinConfig::embedded();
        let meter = twin.config.meter(&twin.source).map_err(|e| DiagnoseError::Config(e.to_string()))?;
        Ok(Self { twin, meter })
    }

    /// The twin prepared for `obs`'s conditions (angle, billets, setpoint, chain start, duration, a feed
    /// when the trial counted more billets than it loaded, at the level and rate the data show:
    /// [`Observed::feed`]) with the extensions `ext` and `seed`.
    pub fn prepared(&self, obs: &Observed, ext: &Extensions, seed: u64) -> Result<Prepared, DiagnoseError> {
        let mut twin = self.twin.clone();
        let t = &mut twin.config.twin;
        t.fidelity = Fidelity::Surrogate;
        t.duration_s = obs.end_s + 0.5;
        t.chain_start_s = obs.chain_start_s;
        t.setpoint_rpm = obs.setpoint_rpm.unwrap_or_else(|| obs.mean_rpm());
        t.planting_rate_per_m = 0.0;
        let mut meter = self.meter.clone();
        let m = &mut meter.config;
        m.chain.angle_deg = obs.angle_deg;
        m.billets.count = obs.billets;
        m.simulation.seed = seed;
        m.simulation.end_time_s = t.duration_s;
        m.chain.start_s = obs.chain_start_s;
        if obs.was_fed() {
            // The supply the data show: a box the bars emptied faster than the supply could top it up sat
            // below its level, and a run topped up at another rate would carry another load.
            let (level, rate) = obs.feed();
            m.feed.mode = FeedMode::Level;
            m.feed.level = level.round().max(1.0) as u32;
            m.feed.rate_per_s = rate.unwrap_or(m.feed.rate_per_s.max(MIN_FEED_RATE_PER_S));
        }
        m.extensions = ext.clone();
        Prepared::new(twin, meter, None).map_err(|e| DiagnoseError::Simulation(e.to_string()))
    }

    /// A simulated trial at `obs`'s conditions.
    pub fn simulate(&self, obs: &Observed, ext: &Extensions, seed: u64) -> Result<Trial, DiagnoseError> {
        let p = self.prepared(obs, ext, seed)?;
        let mut c = p.builtin_controller();
        let o = p.run(&mut c, &mut NoSink).map_err(|e| DiagnoseError::Simulation(e.to_string()))?;
        Ok(p.trial(&o, &sha256_hex(&p.meter.source.text)))
    }

    /// Motor displacement (m³/rev), the valve's full flow (m³/s) and the baseline leakage (m³/(s·Pa)).
    pub fn hydraulics(&self) -> (f64, f64, f64) {
        let p = &self.twin.config.drive.plant;
        (p.displacement_m3_per_rev, p.valve_max_flow_m3_s, p.leakage_m3_per_s_pa)
    }
}

/// What the baseline's own runs give for the drive and sensor statistics.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Reference {
    /// Runs.
    pub runs: usize,
    /// Long Hall intervals per interval (Jeffreys estimate: (count + ½)/(intervals + 1)).
    pub long_rate: f64,
    /// Short Hall intervals per interval (same).
    pub short_rate: f64,
    /// Intervals over all runs.
    pub intervals: usize,
    /// Stalls per second of running (Jeffreys estimate: (stalls + ½)/span over all runs; 1/s).
    pub stall_rate_per_s: f64,
    /// Robust jitter of the interval ratio, mean over runs.
    pub jitter: f64,
    /// The pressure's line ratios (power over local floor) per bin over the runs.
    pub spectrum: Option<RefSpectrum>,
    /// The effective leakage (m³/(s·Pa)): mean over runs, and the runs' standard deviation.
    pub leakage: Option<(f64, f64)>,
    /// Variance over the runs of ln(jitter²) (0 with fewer than 2 runs): the jitter measures the speed's
    /// own wobble under the bed's load as well as the sensor's timing noise, which varies from run to run.
    pub jitter_ln_var: f64,
    /// The pressure's level ([`pressure_level`], Pa): mean over the runs, and the runs' standard deviation
    /// (0 with fewer than 2 runs).
    pub level: Option<(f64, f64)>,
    /// Degrees of freedom of the spreads over the runs (of the level, the leakage, the jitter and the
    /// spectrum): `runs − 1`, or more where they are pooled with another reference's
    /// ([`Self::pooled_spread`]).
    pub spread_df: usize,
}

impl Reference {
    /// Runs the baseline `runs` times (seeds `seed0`, `seed0 + 1`, …) at `obs`'s conditions.
    pub fn of_baseline(setup: &SimSetup, obs: &Observed, runs: usize, seed0: u64) -> Result<Self, DiagnoseError> {
        Self::of_extension(setup, obs, &Extensions::default(), runs, seed0)
    }

    /// Runs the twin with the extensions `ext` `runs` times at `obs`'s conditions.
    pub fn of_extension(
        setup: &SimSetup,
        obs: &Observed,
        ext: &Extensions,
        runs: usize,
        seed0: u64,
    ) -> Result<Self, DiagnoseError> {
        let (disp, qmax, _) = setup.hydraulics();
        let (pitch, teeth, magnets) = defaults(setup);
        let mut halls: Vec<HallStats> = Vec::new();
        let mut ratios: Vec<Vec<f64>> = Vec::new();
        let mut powers: Vec<Vec<f64>> = Vec::new();
        let mut freqs = Vec::new();
        let mut leaks = Vec::new();
        let mut levels = Vec::new();
        // The runs are independent (each its own seed): in parallel, reduced in seed order, so the result
        // is the same for any thread count.
        use rayon::prelude::*;
        let observed: Vec<Observed> = (0..runs)
            .into_par_iter()
            .map(|r| {
                setup.simulate(obs, ext, seed0 + r as u64).map(|t| Observed::from_trial(&t, teeth, pitch, magnets))
            })
            .collect::<Result<_, _>>()?;
        for o in observed {
            halls.push(hall_stats(&o));
            if let Some(d) = &o.drive {
                let s = Spectrum::welch(&d.pressure_pa, d.dt_s);
                if !s.power.is_empty() {
                    freqs = s.freqs_hz.clone();
                    ratios.push(s.ratios());
                    powers.push(s.power.iter().map(|p| p.max(1e-300).ln()).collect());
                }
                levels.extend(pressure_level(d).map(|l| l.0));
                let (c, _, m) = leakage_estimate(d, disp, qmax);
                if m >= 3 {
                    leaks.push(c);
                }
            }
        }
        let intervals: usize = halls.iter().map(|h| h.intervals).sum();
        let long: usize = halls.iter().map(|h| h.long).sum();
        let short: usize = halls.iter().map(|h| h.short).sum();
        let stalls: usize = halls.iter().map(|h| h.stalls.len()).sum();
        let span: f64 = halls.iter().map(|h| h.span_s).sum();
        let jit: Vec<f64> = halls.iter().filter(|h| h.intervals > 0).map(|h| h.jitter).collect();
        let spectrum = (!ratios.is_empty() && ratios.iter().all(|r| r.len() == freqs.len())).then(|| {
            let k = ratios.len() as f64;
            let lns: Vec<Vec<f64>> = ratios.iter().map(|r| r.iter().map(|x| x.max(1e-12).ln()).collect()).collect();
            let mean_ln: Vec<f64> = (0..freqs.len()).map(|j| lns.iter().map(|r| r[j]).sum::<f64>() / k).collect();
            let sd_ln = (0..freqs.len())
                .map(|j| {
                    if lns.len() < 2 {
                        return 0.0;
                    }
                    (lns.iter().map(|r| (r[j] - mean_ln[j]).powi(2)).sum::<f64>() / (k - 1.0)).sqrt()
                })
                .collect();
            let mean_ln_power = (0..freqs.len()).map(|j| powers.iter().map(|r| r[j]).sum::<f64>() / k).collect();
            RefSpectrum { freqs_hz: freqs.clone(), mean_ln, sd_ln, mean_ln_power }
        });
        let mean_sd = |v: &[f64]| {
            (!v.is_empty()).then(|| (v.iter().sum::<f64>() / v.len() as f64, canetwin_meter::stats::sample_sd(v)))
        };
        let leakage = mean_sd(&leaks);
        let level = mean_sd(&levels);
        Ok(Self {
            runs,
            long_rate: (long as f64 + 0.5) / (intervals as f64 + 1.0),
            short_rate: (short as f64 + 0.5) / (intervals as f64 + 1.0),
            intervals,
            stall_rate_per_s: (stalls as f64 + 0.5) / span.max(1.0),
            jitter: if jit.is_empty() { 0.0 } else { jit.iter().sum::<f64>() / jit.len() as f64 },
            spectrum,
            leakage,
            jitter_ln_var: {
                let l: Vec<f64> = jit.iter().filter(|j| **j > 0.0).map(|j| (j * j).ln()).collect();
                if l.len() < 2 { 0.0 } else { canetwin_meter::stats::sample_sd(&l).powi(2) }
            },
            level,
            spread_df: runs.saturating_sub(1),
        })
    }

    /// This reference with its spreads over the runs pooled with `other`'s (variances weighted by their
    /// degrees of freedom, which add): for a twin whose drive and sensor noise are `other`'s, where only the
    /// means differ (an extension acting on the fill alone against the baseline), its few runs then borrow
    /// the spread's precision from `other`'s. The two sets of runs must be independent (other seeds).
    pub fn pooled_spread(mut self, other: &Reference) -> Self {
        let (d1, d2) = (self.spread_df as f64, other.spread_df as f64);
        if d1 + d2 <= 0.0 {
            return self;
        }
        let pool = |s1: f64, s2: f64| ((d1 * s1 * s1 + d2 * s2 * s2) / (d1 + d2)).sqrt();
        if let (Some((m, s1)), Some((_, s2))) = (self.level, other.level) {
            self.level = Some((m, pool(s1, s2)));
        }
        if let (Some((m, s1)), Some((_, s2))) = (self.leakage, other.leakage) {
            self.leakage = Some((m, pool(s1, s2)));
        }
        self.jitter_ln_var = pool(self.jitter_ln_var.sqrt(), other.jitter_ln_var.sqrt()).powi(2);
        if let (Some(a), Some(b)) = (&mut self.spectrum, &other.spectrum)
            && a.freqs_hz == b.freqs_hz
        {
            for (s1, s2) in a.sd_ln.iter_mut().zip(&b.sd_ln) {
                *s1 = pool(*s1, *s2);
            }
        }
        self.spread_df += other.spread_df;
        self
    }

    /// How far the data's line ratio in bin `j` of `s` lies above the reference's (with `extra_ln` added to
    /// the reference's log-ratio there: a candidate's line), in standard errors: the data's own periodogram
    /// noise (1/M_eff on the log scale) and the reference runs' spread (at least that noise), inflated for
    /// the finite number of runs. 0 without a reference.
    pub fn spectral_z(&self, s: &Spectrum, j: usize, extra_ln: f64) -> f64 {
        self.spectral_z_df(s, j, extra_ln).0
    }

    /// [`Self::spectral_z`] with its degrees of freedom (Welch–Satterthwaite): the reference runs' spread,
    /// where it exceeds the periodogram noise, is estimated from `runs − 1` degrees of freedom, so a bin's
    /// z follows Student's t rather than the normal; infinite where the noise alone sets the variance.
    pub fn spectral_z_df(&self, s: &Spectrum, j: usize, extra_ln: f64) -> (f64, f64) {
        let Some((r, i)) = self.nearest_bin(s.freqs_hz[j]) else { return (0.0, f64::INFINITY) };
        let noise = 1.0 / s.effective_segments().max(1.0);
        let sd2 = r.sd_ln[i].powi(2);
        let spread = sd2.max(noise) * (1.0 + 1.0 / self.runs.max(1) as f64);
        let var = noise + spread;
        let x = (s.power[j] / s.floor[j]).max(1e-12).ln();
        let z = (x - r.mean_ln[i] - extra_ln) / var.sqrt();
        let df = if sd2 > noise && self.spread_df >= 1 {
            var * var / (spread * spread / self.spread_df as f64)
        } else {
            f64::INFINITY
        };
        (z, df)
    }

    /// The reference spectrum and its bin nearest `f_hz` (None without a reference).
    fn nearest_bin(&self, f_hz: f64) -> Option<(&RefSpectrum, usize)> {
        let r = self.spectrum.as_ref()?;
        (0..r.freqs_hz.len())
            .min_by(|&a, &b| (r.freqs_hz[a] - f_hz).abs().total_cmp(&(r.freqs_hz[b] - f_hz).abs()))
            .map(|i| (r, i))
    }

    /// The reference's mean log power at `f_hz` (ln Pa²; None without a reference).
    pub fn mean_ln_power_at(&self, f_hz: f64) -> Option<f64> {
        self.nearest_bin(f_hz).map(|(r, i)| r.mean_ln_power[i])
    }

    /// The reference's mean log line ratio at `f_hz` (0 without a reference).
    pub fn mean_ln_at(&self, f_hz: f64) -> f64 {
        self.nearest_bin(f_hz).map_or(0.0, |(r, i)| r.mean_ln[i])
    }
}

/// The reference runs' pressure spectrum: per bin the mean and standard deviation over the runs of the log
/// line ratio (power over local floor).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RefSpectrum {
    /// Bin frequencies (Hz).
    pub freqs_hz: Vec<f64>,
    /// Mean of ln(power/floor).
    pub mean_ln: Vec<f64>,
    /// Its standard deviation over the runs.
    pub sd_ln: Vec<f64>,
    /// Mean of ln(power) (power in Pa² per bin).
    pub mean_ln_power: Vec<f64>,
}

/// The device values a trial may leave out, from the setup: (chain pitch (m), sprocket teeth, magnets).
pub fn defaults(setup: &SimSetup) -> (f64, u32, u32) {
    let c = &setup.meter.config.chain;
    (c.pitch_m, c.sprocket_teeth, setup.twin.config.drive.hall.magnets)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pooled spreads: variances weighted by their degrees of freedom, which add; the means stay.
    #[test]
    fn pooled_spreads_weigh_variances_by_their_degrees_of_freedom() {
        let spectrum = |sd: f64| RefSpectrum {
            freqs_hz: vec![4.0, 5.0],
            mean_ln: vec![0.1, 0.2],
            sd_ln: vec![sd, 2.0 * sd],
            mean_ln_power: vec![1.0, 1.0],
        };
        let a = Reference {
            runs: 4,
            level: Some((410e3, 1000.0)),
            leakage: Some((5e-12, 1e-13)),
            jitter_ln_var: 0.04,
            spectrum: Some(spectrum(0.3)),
            spread_df: 3,
            ..Default::default()
        };
        let b = Reference {
            runs: 8,
            level: Some((416e3, 2000.0)),
            leakage: Some((6e-12, 3e-13)),
            jitter_ln_var: 0.09,
            spectrum: Some(spectrum(0.6)),
            spread_df: 7,
            ..Default::default()
        };
        let p = a.clone().pooled_spread(&b);
        let pooled = |s1: f64, s2: f64| ((3.0 * s1 * s1 + 7.0 * s2 * s2) / 10.0_f64).sqrt();
        assert_eq!(p.spread_df, 10);
        assert_eq!(p.runs, 4);
        let (m, sd) = p.level.unwrap();
        assert_eq!(m, 410e3);
        assert!((sd - pooled(1000.0, 2000.0)).abs() < 1e-9, "{sd}");
        assert!((sd - 1760.68).abs() < 0.01, "{sd}");
        let (m, sd) = p.leakage.unwrap();
        assert_eq!(m, 5e-12);
        assert!((sd - pooled(1e-13, 3e-13)).abs() < 1e-25);
        assert!((p.jitter_ln_var - (3.0 * 0.04 + 7.0 * 0.09) / 10.0).abs() < 1e-12);
        let s = p.spectrum.unwrap();
        assert_eq!(s.mean_ln, vec![0.1, 0.2]);
        assert!((s.sd_ln[1] - pooled(0.6, 1.2)).abs() < 1e-12);
        // Nothing to pool with: unchanged.
        let lone = Reference { spread_df: 0, ..Default::default() };
        assert_eq!(lone.clone().pooled_spread(&Reference::default()), lone);
    }
}
