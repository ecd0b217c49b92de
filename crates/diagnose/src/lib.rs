//! # canetwin-diagnose
//!
//! Given measured data (a trial folder, `spec/trial-format.md`), what the twin gets wrong, why, the model
//! extension that fixes it and how much better the extended model predicts data it was not fitted to
//! (`spec/diagnosis.md`).
//!
//! 1. **Discrepancies.** The baseline twin is run at the trial's conditions (angle, billets, setpoint, chain
//!    start; a feed when the trial counted more billets than it loaded) with the surrogate fill model, the
//!    drive, the Hall sensor and the built-in controller, several seeds, so that the simulation's own spread
//!    is known. Each counted bar's count distribution is the surrogate's, conditioned on that bar's own inputs
//!    (speed, billets in the box, the previous count), so the fill tests are exact; the drive and sensor
//!    tests compare with the baseline runs (and `drive_spectrum` also looks for a pure tone over the whole
//!    record, the bars' own lines taken out in their phase: [`signals::TonePeriodogram`],
//!    [`signals::BarPhase`]). Dimensions: `totals`, `bar_index`, `time`, `sprocket_phase`,
//!    `hall_intervals`, `drive_spectrum`, `speed_vs_load`, `load_level` (the pressure's level: the load of what
//!    the bars carry; an addition to the spec's list), `angle_of_repose` (the billets' angle of repose
//!    measured beside the trial, `[repose]` of `trial.toml`, against the surrogate's repose model; also an
//!    addition, and part of a billet candidate's likelihood) and `conditions` for condition tables. Each test's
//!    level is the family's 5 % split over the dimensions tested (Bonferroni).
//! 2. **Candidates.** Every catalogue mechanism ([`canetwin_meter::extensions::MECHANISMS`]) is fitted by
//!    maximum likelihood (the fill-related ones through the effects calibrated from DEM runs with the
//!    extension on); `score` = ΔBIC = −2 ΔLL + k ln n against the baseline, negative is better. A box
//!    vibration whose frequency a tone gave takes its peak acceleration from the counts and the tone's
//!    strength together (`refine_box_vibration`); its score stays the counts'.
//! 3. **Verdict.** `no_significant_discrepancy` when no test is significant; `unexplained_discrepancy` when
//!    no candidate is strongly supported (ΔBIC < −6), or when the best leaves a significant discrepancy
//!    (named); `ambiguous` when the runner-up is within ΔBIC 2; else `cause_found`.
//! 4. **Gain.** The mechanism is fitted on one half of the trial (in time) and scored on the other, both
//!    ways: the held-out log-likelihood per observation of the baseline and of the extension, and the
//!    held-out Sq error.

pub mod candidates;
pub mod data;
pub mod fill;
pub mod hidden;
pub mod report;
pub mod signals;
pub mod sim;
pub mod table;

use crate::candidates::{Candidate, Model, View, fit_all};
use crate::data::Observed;
use crate::fill::FillContext;
use crate::signals::poisson_upper;
use crate::sim::{Reference, SimSetup, defaults};
use canetwin_meter::extensions::Extensions;
use canetwin_meter::stats::{chi_square_sf, gamma_q};
use canetwin_meter::surrogate::{Baseline, SurrogateFile};
use canetwin_trial::Trial;
use serde::Serialize;

/// Family-wise significance level of the discrepancy tests.
pub const FAMILY_ALPHA: f64 = 0.05;
/// ΔBIC a cause needs to be named (strong evidence on Kass and Raftery's scale).
pub const STRONG_BIC: f64 = -6.0;
/// How far (ΔBIC) behind the best a candidate may be and still be checked when better ones are
/// contradicted by the data ([`Diagnosis::rejected`]).
pub const CHECK_BIC: f64 = 10.0;

/// Runner-up within this ΔBIC of the best: `ambiguous` (`spec/diagnosis.md`).
pub const AMBIGUOUS_BIC: f64 = 2.0;
/// The dimension of the pressure's level ([`signals::pressure_level`]): the load the bars put on the drive,
/// which follows what they carry and each billet's mass, so that a shorter billet and a vibration that fill
/// the bars alike load the drive differently.
pub const LOAD_LEVEL: &str = "load_level";
/// The dimension of the billets' angle of repose measured beside the trial (`[repose]` of `trial.toml`)
/// against the surrogate's repose model for the billets a candidate implies.
pub const ANGLE_OF_REPOSE: &str = "angle_of_repose";

/// The model's own uncertainty in the pressure's level (Pa), added in quadrature to the sampling errors: the
/// root mean square of the difference between the DEM truths' levels (`tools/dem-truth`: none, a defective
/// bar, a box vibration, 40-mm billets, a lower steel friction; 117°, fed to 80, 150 s) and the
/// surrogate's with the true mechanism (4 seeds each) is 0.98 kPa, the surrogate lower by 0.2–1.3 kPa.
pub const LEVEL_TOLERANCE_PA: f64 = 1000.0;

/// The mechanisms that change how the bars fill (the surrogate's calibrated fill effects).
pub const FILL_MECHANISMS: [&str; 5] =
    ["chain_vibration", "box_vibration", "defective_rake_bar", "billet_shape", "material_parameters"];

/// The fill mechanisms that act on the fill alone: in the twin the drive and the Hall sensor see them only
/// through what the bars carry (a chain vibration also shakes the chain, and with it the drive).
pub const FILL_ONLY: [&str; 4] = ["box_vibration", "defective_rake_bar", "billet_shape", "material_parameters"];

/// The dimensions of the counts themselves (the rest are the drive's and the Hall sensor's).
pub const FILL_DIMENSIONS: [&str; 4] = ["totals", "bar_index", "time", "sprocket_phase"];
/// Seed of the `time` test's parametric bootstrap (fixed: the same data give the same p-value).
pub const TIME_NULL_SEED: u64 = 0x71AE;

/// A diagnosis that could not be made.
#[derive(Debug, thiserror::Error)]
pub enum DiagnoseError {
    /// A configuration problem.
    #[error("{0}")]
    Config(String),
    /// The simulation of the trial's conditions failed.
    #[error("simulating the trial's conditions: {0}")]
    Simulation(String),
    /// The data cannot be diagnosed.
    #[error("{0}")]
    Data(String),
}

/// One dimension's test.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Discrepancy {
    /// Dimension name (`spec/diagnosis.md`).
    pub dimension: &'static str,
    /// Test statistic (chi-square scale).
    pub statistic: f64,
    /// Its degrees of freedom.
    pub df: u32,
    /// p-value.
    pub p_value: f64,
    /// Below the per-dimension level.
    pub significant: bool,
    /// `drive_spectrum`: the frequency of the most significant line (Hz).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub line_hz: Option<f64>,
    /// `drive_spectrum`: which harmonic of the bar-passing frequency (chain speed / bar spacing) that line
    /// sits on, if any: the bars' own load on the chain, which the surrogate does not model.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bar_harmonic: Option<u32>,
}

impl Discrepancy {
    /// A chi-square test result.
    pub fn new(dimension: &'static str, statistic: f64, df: u32, alpha: f64) -> Self {
        let p = chi_square_sf(statistic.max(0.0), df.max(1));
        Self { dimension, statistic, df, p_value: p, significant: p < alpha, line_hz: None, bar_harmonic: None }
    }

    fn with_p(dimension: &'static str, statistic: f64, df: u32, p: f64, alpha: f64) -> Self {
        let p = p.clamp(0.0, 1.0);
        Self { dimension, statistic, df, p_value: p, significant: p < alpha, line_hz: None, bar_harmonic: None }
    }
}

/// The verdict (`spec/diagnosis.md`'s names).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// One mechanism explains the discrepancies.
    CauseFound,
    /// Two mechanisms fit within ΔBIC 2.
    Ambiguous,
    /// Nothing significant.
    NoSignificantDiscrepancy,
    /// A significant discrepancy no candidate explains.
    UnexplainedDiscrepancy,
}

/// Held-out gain of the extension.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Gain {
    /// Metric name.
    pub metric: String,
    /// Baseline's held-out value.
    pub baseline: f64,
    /// Extension's held-out value.
    pub extended: f64,
    /// Held-out |Sq(data) − Sq(model)| of the baseline.
    pub sq_abs_error_baseline: f64,
    /// Same for the extension.
    pub sq_abs_error_extended: f64,
}

/// Options of a diagnosis.
#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// Baseline runs for the drive and sensor references (default 8).
    pub runs: usize,
    /// Runs of the extended twin for each candidate's residual check (default 4, seeds after the
    /// baseline's): the baseline's runs set the tests that decide whether anything is wrong (its false
    /// alarms); a candidate's decide whether the drive and sensor data contradict it. A candidate acting on
    /// the fill alone borrows the spread over the runs from the baseline's ([`Reference::pooled_spread`]:
    /// its drive and sensor noise are the baseline's), so its tests keep the baseline's precision.
    pub check_runs: usize,
    /// The baseline runs' first seed (default 9000); the candidates' runs follow them.
    pub seed: u64,
}

impl Default for Options {
    fn default() -> Self {
        Self { runs: 8, check_runs: 4, seed: 9000 }
    }
}

/// A whole diagnosis.
#[derive(Clone, Debug)]
pub struct Diagnosis {
    /// The verdict.
    pub verdict: Verdict,
    /// Every dimension's test against the baseline.
    pub discrepancies: Vec<Discrepancy>,
    /// Under the best candidate (the residual check).
    pub residual: Vec<Discrepancy>,
    /// Candidates, best first.
    pub candidates: Vec<Candidate>,
    /// The named cause (cause_found), or the best (ambiguous).
    pub cause: Option<Candidate>,
    /// The runner-up when ambiguous.
    pub alternative: Option<Candidate>,
    /// Every other mechanism within ΔBIC 2 of the best when ambiguous (the runner-up first).
    pub alternatives: Vec<Candidate>,
    /// Dimensions left unexplained.
    pub unexplained: Vec<&'static str>,
    /// Candidates within ΔBIC 2 of the best that the residual check contradicted (set aside).
    pub rejected: Vec<Rejected>,
    /// Held-out gain of the cause.
    pub gain: Option<Gain>,
    /// The data reduced.
    pub observed: Observed,
    /// The baseline's references.
    pub reference: Reference,
    /// Fill-related mechanisms the surrogate has no calibrated effect for (not fitted).
    pub not_calibrated: Vec<&'static str>,
    /// Per-bar probabilities under the baseline and the cause (for plots).
    pub probabilities: (Vec<[f64; 5]>, Vec<[f64; 5]>),
    /// The surrogate's repose model (absent: not calibrated) and the baseline billet length (m), for the
    /// angle of repose of the baseline's and the cause's billets ([`Diagnosis::repose_deg`]).
    pub repose_model: (Option<canetwin_meter::surrogate::ReposeModel>, f64),
}

impl Diagnosis {
    /// The angle of repose (degrees) of the billets `ext` implies, by the surrogate's repose model (the
    /// baseline's for an extension it has no angle for); `None` without a repose model.
    pub fn repose_deg(&self, ext: &Extensions) -> Option<f64> {
        let (m, l) = &self.repose_model;
        m.as_ref().map(|m| m.scored_angle_deg(ext, *l))
    }
}

/// The model pieces for a setup and surrogate.
fn model<'a>(setup: &SimSetup, surrogate: &'a SurrogateFile, obs: &Observed, reference: &'a Reference) -> Model<'a> {
    let m = &setup.meter.config;
    Model {
        fill: FillContext { model: surrogate, baseline: Baseline::of(m), angle_deg: obs.angle_deg },
        reference,
        magnets: obs.magnets,
        teeth: obs.teeth,
        base_leakage: setup.hydraulics().2,
        rake_bars: obs.rake_bars,
        links: m.chain.links,
        bar_height_m: m.chain.bar_height_m,
        billet_length_m: m.billets.length_m,
    }
}

/// The tests of every dimension of `view`: the counts under the extension `fill_ext`, the drive and sensor
/// data against the model's reference runs.
/// `explained_line`: a fitted spectral line (Hz) whose neighbourhood and harmonics (aliased into the band)
/// the spectrum test leaves out: the extension explains the line, its exact power and leakage pattern are a
/// matter of the parameters' precision.
fn tests(
    model: &Model<'_>,
    obs: &Observed,
    view: &View,
    fill_ext: &Extensions,
    explained_line: Option<f64>,
) -> Vec<Discrepancy> {
    // One-step-ahead distributions (conditioned on the observed previous count): their residuals are
    // martingale differences, uncorrelated under the model even though successive bars are not
    // independent (runs of empty bars when the bed jams), so the grouped tests keep their level.
    let probs = model.fill.all_probabilities(&view.bars, fill_ext);
    let marginal = model.fill.marginal_probabilities(&view.bars, fill_ext);
    let r = model.reference;
    let null = model.fill.time_null(&view.bars, &marginal, fill_ext, fill::TIME_REPLICATES, TIME_NULL_SEED);
    let mut dims = fill::discrepancies(&view.bars, &probs, &marginal, Some(&null), obs.rake_bars, obs.teeth, 1.0);
    if view.hall.intervals > 0 {
        let n = view.hall.intervals as f64;
        // The drive and sensor side is compared with the model's own runs (`reference`): its rates are the
        // model's, whatever extension it was run with.
        let (long, short) = (r.long_rate, r.short_rate);
        let two_sided = |k: usize, mu: f64| {
            let lower = gamma_q(k as f64 + 1.0, mu.max(1e-12));
            (2.0 * poisson_upper(k, mu).min(lower)).min(1.0)
        };
        let p_long = two_sided(view.hall.long, n * long);
        let p_short = two_sided(view.hall.short, n * short);
        let p_jit = if r.jitter > 0.0 && view.hall.jitter > 0.0 {
            // ln of a squared MAD: variance 4 × 1.36/n for Gaussian ratios (the MAD's efficiency is 37 %),
            // or the reference runs' own spread where that is larger (the speed's wobble under the bed's
            // load varies from run to run), then Student's t on the runs' degrees of freedom.
            let sampling = 5.44 / n;
            let per_run = r.jitter_ln_var.max(sampling);
            let var = per_run * (1.0 + 1.0 / r.runs.max(1) as f64);
            let z = (view.hall.jitter.powi(2) / r.jitter.powi(2)).ln() / var.sqrt();
            let df = if r.jitter_ln_var > sampling && r.spread_df >= 1 { r.spread_df as f64 } else { f64::INFINITY };
            2.0 * t_sf(z.abs(), df)
        } else {
            1.0
        };
        // Stalls: more than the model's runs give (one-sided: a smoother run is no evidence of anything).
        let p_stall = poisson_upper(view.hall.stalls.len(), r.stall_rate_per_s * view.hall.span_s);
        let p = (4.0 * p_long.min(p_short).min(p_jit).min(p_stall)).min(1.0);
        // On the chi-square scale of the smallest p: −2 ln p.
        let stat = -2.0 * p.max(1e-300).ln();
        dims.push(Discrepancy::with_p("hall_intervals", stat, 1, p, 1.0));
    }
    if let Some(s) = &view.spectrum
        && r.spectrum.is_some()
    {
        let df = s.bin_hz();
        let nyquist = 0.5 / obs.drive.as_ref().map_or(0.01, |d| d.dt_s);
        let near_line = |f: f64| {
            explained_line.is_some_and(|f0| {
                (1..=8).any(|h| {
                    let fh = f0 * h as f64;
                    // The harmonic, folded about the Nyquist frequency into [0, Nyquist].
                    let folded = (fh % (2.0 * nyquist) - nyquist).abs();
                    let folded = nyquist - folded;
                    (f - folded).abs() <= 3.5 * df
                })
            })
        };
        // The most significant bin (one-sided: a line above the reference's), Bonferroni over the bins.
        let (z, p_bin, f_line) = (0..s.freqs_hz.len())
            .filter(|&j| !near_line(s.freqs_hz[j]))
            .map(|j| {
                let (z, df) = r.spectral_z_df(s, j, 0.0);
                (z, t_sf(z, df), s.freqs_hz[j])
            })
            .fold((0.0f64, 1.0f64, f64::NAN), |a, b| if b.1 < a.1 { b } else { a });
        let p = (s.freqs_hz.len() as f64 * p_bin).min(1.0);
        let bar_hz = candidates::bar_passing_hz(model, view.rpm);
        // And the whole record's strongest pure tone away from the bars' lines (a shaken
        // box's ripple, phase-locked to the box, is too weak for 5-s segments): the smaller p, doubled.
        let tone = view.tone(model, explained_line).filter(|t| t.p_value < p);
        dims.push(match tone {
            Some(t) => {
                let p = (2.0 * t.p_value).min(1.0);
                Discrepancy {
                    line_hz: Some(t.f_hz),
                    ..Discrepancy::with_p("drive_spectrum", -2.0 * p.max(1e-300).ln(), 1, p, 1.0)
                }
            }
            None => Discrepancy {
                line_hz: f_line.is_finite().then_some(f_line),
                bar_harmonic: candidates::bar_harmonic(f_line, bar_hz, df),
                ..Discrepancy::with_p("drive_spectrum", z * z, 1, (2.0 * p).min(1.0), 1.0)
            },
        });
    }
    if let (Some((c, se, _)), Some((c0, sd0))) = (view.leakage, r.leakage) {
        let predicted = c0;
        // A 5 % model tolerance: the estimate is so precise that a vibration's pressure ripple or a slightly
        // wrong parameter would otherwise count as a discrepancy of its own.
        let z2 = (c - predicted).powi(2) / (se * se + sd0 * sd0 + (0.05 * c0).powi(2) + 1e-40);
        dims.push(Discrepancy::new("speed_vs_load", z2, 1, 1.0));
    }
    if let (Some((x, se, _)), Some((m, sd))) = (view.level, r.level) {
        // The pressure's level: what the bars carry, each billet by its mass. A run's sampling error is the
        // data's own (its blocks) or the reference runs' spread, whichever is larger (the bed's jams move a
        // run's level more than its blocks show), for the data and the runs' mean alike; Student's t on the
        // runs' degrees of freedom where their spread sets it.
        let per_run = (sd * sd).max(se * se);
        let var = per_run * (1.0 + 1.0 / r.runs.max(1) as f64) + LEVEL_TOLERANCE_PA * LEVEL_TOLERANCE_PA;
        let z = (x - m) / var.sqrt().max(1e-9);
        let df = if sd > se && r.spread_df >= 1 { r.spread_df as f64 } else { f64::INFINITY };
        dims.push(Discrepancy::with_p(LOAD_LEVEL, z * z, 1, (2.0 * t_sf(z.abs(), df)).min(1.0), 1.0));
    }
    if let Some(r) = &model.fill.model.repose
        && let Some(z) = candidates::repose_z(r, &view.repose_deg, fill_ext, model.billet_length_m)
    {
        // The billets' angle of repose, measured beside the trial, against the model's for these billets.
        dims.push(Discrepancy::with_p(ANGLE_OF_REPOSE, z * z, 1, (2.0 * t_sf(z.abs(), f64::INFINITY)).min(1.0), 1.0));
    }
    let alpha = FAMILY_ALPHA / dims.len().max(1) as f64;
    for d in &mut dims {
        d.significant = d.p_value < alpha;
    }
    dims
}

/// P(T > t) for Student's t with `df` degrees of freedom (the normal when `df` is infinite).
pub fn t_sf(t: f64, df: f64) -> f64 {
    use statrs::distribution::{ContinuousCDF, Normal, StudentsT};
    if !t.is_finite() {
        return if t > 0.0 { 0.0 } else { 1.0 };
    }
    if df.is_finite() && df > 0.0 {
        StudentsT::new(0.0, 1.0, df).map_or(1.0, |d| d.sf(t))
    } else {
        Normal::standard().sf(t)
    }
}

/// The dimensions a mechanism's signature shows in (`spec/diagnosis.md`'s catalogue, and what the twin's
/// drive does with it: a shaken chain also shakes the Hall intervals and the valve's flow).
pub fn signature(mechanism: &str) -> &'static [&'static str] {
    match mechanism {
        "chain_vibration" => {
            &["totals", "sprocket_phase", "drive_spectrum", "hall_intervals", "speed_vs_load", LOAD_LEVEL]
        }
        "box_vibration" | "billet_shape" | "material_parameters" => &["totals"],
        "defective_rake_bar" => &["bar_index", "totals", "sprocket_phase"],
        "hall_missing_magnet" | "hall_double_pulse" => &["hall_intervals", "drive_spectrum"],
        "motor_leakage" => &["speed_vs_load", "drive_spectrum", LOAD_LEVEL],
        _ => &[],
    }
}

/// Which log-likelihood part a mechanism's gain is measured in, and its metric name.
fn gain_part(mechanism: &str) -> (&'static str, &'static str) {
    match mechanism {
        "hall_missing_magnet" | "hall_double_pulse" => ("hall", "held_out_log_likelihood_per_interval"),
        "motor_leakage" => ("leakage", "held_out_log_likelihood_per_block"),
        _ => ("fill", "held_out_log_likelihood_per_bar"),
    }
}

/// The trial's device against the one the references simulate: the chain's bars, sprocket and pitch
/// and the Hall sensor's magnets set the bars' and the drive's frequencies and what a bar's count is
/// compared with, so a trial of another device would be compared with the wrong one (or, with
/// thousands of bars, run for hours). A key the trial leaves out is taken from the setup.
fn same_device(trial: &Trial, setup: &SimSetup) -> Result<(), DiagnoseError> {
    let d = &trial.meta.device;
    let c = &setup.meter.config.chain;
    let magnets = setup.twin.config.drive.hall.magnets;
    let mut differ = Vec::new();
    if d.rake_bars_on_chain != c.rake_bars {
        differ.push(format!(
            "rake_bars_on_chain = {} against the model's {} ([chain] rake_bars)",
            d.rake_bars_on_chain, c.rake_bars
        ));
    }
    if let Some(z) = d.sprocket_teeth.filter(|&z| z != c.sprocket_teeth) {
        differ.push(format!("sprocket_teeth = {z} against {} ([chain] sprocket_teeth)", c.sprocket_teeth));
    }
    if let Some(p) = d.chain_pitch_m.filter(|&p| (p - c.pitch_m).abs() > 1e-6 * c.pitch_m) {
        differ.push(format!("chain_pitch_m = {p} against {} ([chain] pitch_m)", c.pitch_m));
    }
    if let Some(m) = d.hall_magnets.filter(|&m| m != magnets) {
        differ.push(format!("hall_magnets = {m} against {magnets} ([drive.hall] magnets)"));
    }
    if differ.is_empty() {
        Ok(())
    } else {
        Err(DiagnoseError::Data(format!(
            "the trial's device is not the model's: {}; give `--config` a twin configuration of this device",
            differ.join("; ")
        )))
    }
}

/// Diagnoses a trial with the surrogate (`setup`'s drive, sensor, controller; `surrogate`'s fill model).
pub fn diagnose_trial(
    trial: &Trial,
    setup: &SimSetup,
    surrogate: &SurrogateFile,
    opts: &Options,
) -> Result<Diagnosis, DiagnoseError> {
    let (pitch, teeth, magnets) = defaults(setup);
    data::check_record(trial)?;
    let obs = Observed::from_trial(trial, teeth, pitch, magnets);
    if obs.bars.len() < 20 {
        return Err(DiagnoseError::Data(format!(
            "{} counted bars are too few to diagnose (at least 20)",
            obs.bars.len()
        )));
    }
    if !(90.0..=135.0).contains(&obs.angle_deg) {
        return Err(DiagnoseError::Data(format!(
            "chain_angle_deg = {} is outside the device's 90–135°",
            obs.angle_deg
        )));
    }
    same_device(trial, setup)?;
    let reference = Reference::of_baseline(setup, &obs, opts.runs, opts.seed)?;
    let model = model(setup, surrogate, &obs, &reference);
    let hyd = setup.hydraulics();
    let view = View::of(&obs, f64::NEG_INFINITY, f64::INFINITY, hyd);
    let base = Extensions::default();
    let discrepancies = tests(&model, &obs, &view, &base, None);
    let candidates = fit_all(&model, &view);
    let not_calibrated: Vec<&'static str> = {
        let e = &surrogate.extensions;
        // In FILL_MECHANISMS' order.
        let missing = [
            e.chain_vibration.is_none(),
            e.box_vibration.is_none(),
            e.defective_rake_bar.is_none(),
            e.billet_shape.is_none(),
            e.material_parameters.is_none(),
        ];
        FILL_MECHANISMS.into_iter().zip(missing).filter(|x| x.1).map(|x| x.0).collect()
    };
    let significant: Vec<&'static str> = discrepancies.iter().filter(|d| d.significant).map(|d| d.dimension).collect();
    let base_probs = model.fill.all_probabilities(&view.bars, &base);
    let mut d = Diagnosis {
        verdict: Verdict::NoSignificantDiscrepancy,
        discrepancies,
        residual: Vec::new(),
        rejected: Vec::new(),
        candidates: candidates.clone(),
        cause: None,
        alternative: None,
        alternatives: Vec::new(),
        unexplained: Vec::new(),
        gain: None,
        observed: obs.clone(),
        reference: reference.clone(),
        not_calibrated,
        probabilities: (base_probs.clone(), base_probs),
        repose_model: (surrogate.repose.clone(), model.billet_length_m),
    };
    if significant.is_empty() {
        return Ok(d);
    }
    // A rig vibration that leads is refined from its pressure line and scored again at the refined
    // amplitude: the fill must agree with the line it claims (a line of another origin, with no fill effect
    // to match, loses its lead).
    let mut candidates = candidates;
    if candidates.first().is_some_and(|c| c.variant == "rig_vibration") {
        let before = candidates[0].clone();
        let mut c = before.clone();
        refine_rig_vibration(setup, &obs, &view, &mut c, opts)?;
        let fill_ll = |e: &Extensions| fill::log_likelihood(&view.bars, &model.fill.all_probabilities(&view.bars, e));
        let base_ll = fill::log_likelihood(&view.bars, &d.probabilities.0);
        let line_gain = before.delta_ll - (fill_ll(&before.ext) - base_ll).max(0.0);
        c.delta_ll = (fill_ll(&c.ext) - base_ll + line_gain).max(0.0);
        c.score = -2.0 * c.delta_ll + c.penalty;
        candidates[0] = c;
        candidates.sort_by(|a, b| a.score.total_cmp(&b.score));
    }
    // A box vibration whose frequency a line gave: the line's strength measures its amplitude as well.
    for c in candidates.iter_mut().filter(|c| c.mechanism == "box_vibration") {
        refine_box_vibration(setup, &model, &obs, &view, c, opts)?;
    }
    d.candidates = candidates.clone();
    let Some(best) = candidates.first().filter(|c| c.score < STRONG_BIC).cloned() else {
        d.verdict = Verdict::UnexplainedDiscrepancy;
        d.unexplained = significant;
        return Ok(d);
    };
    // The residual check: the counts under a candidate's fitted extension, the drive and sensor data
    // against runs of the extended twin itself. A candidate that leaves a significant discrepancy
    // unexplained is contradicted by the data and set aside (the counts alone may not tell a box vibration
    // from a billet length, but the load they put on the drive, and with it the Hall jitter, can). The
    // mechanisms are checked in the order of their scores, within ΔBIC CHECK_BIC of the best, until one
    // stands, and then those within ΔBIC 2 of it.
    let mut window: Vec<Candidate> = Vec::new();
    for c in candidates.iter().filter(|c| c.score < STRONG_BIC && c.score - best.score < CHECK_BIC) {
        if !window.iter().any(|w| w.mechanism == c.mechanism) {
            window.push(c.clone());
        }
    }
    let mut checked: Vec<(Candidate, Vec<Discrepancy>, Vec<&'static str>)> = Vec::new();
    let mut first_standing: Option<f64> = None;
    for c in window {
        if first_standing.is_some_and(|f| c.score - f >= AMBIGUOUS_BIC) {
            break;
        }
        let (residual, left) = residual_check(setup, surrogate, &obs, &view, opts, &d, &significant, &c)?;
        if left.is_empty() && first_standing.is_none() {
            first_standing = Some(c.score);
        }
        checked.push((c, residual, left));
    }
    let standing: Vec<usize> = (0..checked.len()).filter(|&i| checked[i].2.is_empty()).collect();
    d.rejected = checked
        .iter()
        .filter(|x| !x.2.is_empty())
        .map(|x| Rejected { mechanism: x.0.mechanism, variant: x.0.variant, score: x.0.score, left: x.2.clone() })
        .collect();
    let Some(&first) = standing.first() else {
        let (best, residual, left) = checked.swap_remove(0);
        d.probabilities.1 = model.fill.all_probabilities(&view.bars, &best.ext);
        d.gain = Some(held_out_gain(&model, &obs, &best, hyd));
        d.residual = residual;
        d.cause = Some(best);
        d.verdict = Verdict::UnexplainedDiscrepancy;
        d.unexplained = left;
        return Ok(d);
    };
    let cause = checked[first].0.clone();
    d.residual = checked[first].1.clone();
    d.probabilities.1 = model.fill.all_probabilities(&view.bars, &cause.ext);
    d.gain = Some(held_out_gain(&model, &obs, &cause, hyd));
    d.cause = Some(cause);
    // The other standing mechanisms within ΔBIC 2 of the best make the verdict ambiguous.
    let others: Vec<Candidate> = standing.iter().skip(1).map(|&i| checked[i].0.clone()).collect();
    if let Some(second) = others.first() {
        d.verdict = Verdict::Ambiguous;
        d.alternative = Some(second.clone());
        d.alternatives = others;
        return Ok(d);
    }
    d.verdict = Verdict::CauseFound;
    Ok(d)
}

/// A candidate the residual check contradicted.
#[derive(Clone, Debug, PartialEq)]
pub struct Rejected {
    /// Its mechanism.
    pub mechanism: &'static str,
    /// Its variant.
    pub variant: &'static str,
    /// Its score (ΔBIC).
    pub score: f64,
    /// The dimensions it left significant and unexplained.
    pub left: Vec<&'static str>,
}

/// The residual check of candidate `c`: every dimension's test under its fitted extension (the counts
/// under the extension, the drive and sensor data against runs of the extended twin), and the dimensions
/// it leaves unexplained: still significant, significant before (`significant`), and outside its own
/// signature (the catalogue's). Within its signature the score decides; what remains there after the fit
/// is the parameters' precision (a strong vibration's exact ripple, the Hall intervals it shakes). The
/// counts' own dimensions are fitted directly, though: there the fit must take at least half the evidence
/// away (−ln p halved), or a cause that leaves the counts as wrong as the baseline did (a spectral line
/// fitted with no effect on the counts) would pass for their explanation.
#[allow(clippy::too_many_arguments)]
fn residual_check(
    setup: &SimSetup,
    surrogate: &SurrogateFile,
    obs: &Observed,
    view: &View,
    opts: &Options,
    d: &Diagnosis,
    significant: &[&'static str],
    c: &Candidate,
) -> Result<(Vec<Discrepancy>, Vec<&'static str>), DiagnoseError> {
    // Seeds after the baseline's, so that the two sets of runs are independent where their spreads pool.
    let seed = opts.seed.wrapping_add(opts.runs as u64);
    let mut ext_reference = Reference::of_extension(setup, obs, &c.ext, opts.check_runs, seed)?;
    if FILL_ONLY.contains(&c.mechanism) {
        ext_reference = ext_reference.pooled_spread(&d.reference);
    }
    let ext_model = crate::model(setup, surrogate, obs, &ext_reference);
    let line = c.ext.chain_vibration.as_ref().and_then(|v| {
        if v.amplitude_m > 0.0 {
            Some(v.frequency_hz)
        } else if v.chordal_action {
            Some(f64::from(obs.teeth) * obs.mean_rpm() / 60.0)
        } else {
            None
        }
    });
    // A shaken box's ripple: the extended twin's runs carry it at the fitted frequency.
    let line = line.or_else(|| c.ext.box_vibration.as_ref().map(|b| b.frequency_hz));
    let residual = tests(&ext_model, obs, view, &c.ext, line);
    // The bars' own lines: a mechanism that changes how the bars fill changes how strongly their passing
    // loads the drive, which the surrogate's calibrated periodic part does not follow (in the DEM, 40-mm
    // billets raise the pressure's 4.1-Hz line over its floor 3.3 ×, a 30 % lower steel friction 2 ×). A
    // line on a harmonic of the bar passing that is not one of the tooth frequency's (a chain's) is
    // within a fill mechanism's signature.
    let fill_mechanism = FILL_MECHANISMS.contains(&c.mechanism);
    let bars_line = |r: &Discrepancy| {
        r.dimension == "drive_spectrum"
            && fill_mechanism
            && r.bar_harmonic
                .is_some_and(|k| !(k * obs.rake_bars).is_multiple_of(setup.meter.config.chain.links.max(1)))
    };
    let left = residual
        .iter()
        .filter(|r| {
            let own = signature(c.mechanism).contains(&r.dimension);
            let counts = FILL_DIMENSIONS.contains(&r.dimension);
            let before = d.discrepancies.iter().find(|x| x.dimension == r.dimension).map_or(1.0, |x| x.p_value);
            let explained = !counts || -r.p_value.max(1e-300).ln() < 0.5 * -before.max(1e-300).ln();
            // The load's level follows the counts: a candidate that fits them predicts it anew, and a level
            // the data contradict counts against it even where the baseline's happened to match.
            // So does the angle of repose follow the billets a candidate implies.
            let tested =
                significant.contains(&r.dimension) || r.dimension == LOAD_LEVEL || r.dimension == ANGLE_OF_REPOSE;
            r.significant && tested && !(own && explained) && !bars_line(r)
        })
        .map(|r| r.dimension)
        .collect();
    Ok((residual, left))
}

/// A rig vibration's amplitude from its line in the pressure: the ripple grows with it (linearly until
/// the pressure clips), so the extended twin's line power against the data's rescales the estimate, a few
/// times on two runs each, until it settles within 2 %.
fn refine_rig_vibration(
    setup: &SimSetup,
    obs: &Observed,
    view: &View,
    best: &mut Candidate,
    opts: &Options,
) -> Result<(), DiagnoseError> {
    // Start from the fill's estimate where it is within the ripple's linear range, else from 1 mm: a
    // tiny start gives the probe no line above the floor to scale from (a DEM trial whose fill the
    // surrogate misreads, say).
    if let Some(cv) = best.ext.chain_vibration.clone()
        && !(0.0003..=0.003).contains(&cv.amplitude_m)
        && view.spectrum.is_some()
    {
        best.ext.chain_vibration =
            Some(canetwin_meter::extensions::ChainVibration { amplitude_m: 0.001, ..cv.clone() });
        best.parameters.insert("amplitude_m".into(), 0.001);
        best.parameters
            .insert("acceleration_g".into(), canetwin_meter::extensions::vibration_g(0.001, cv.frequency_hz));
    }
    let mut probe = Reference::of_extension(setup, obs, &best.ext, 2, opts.seed)?;
    for _ in 0..6 {
        let (Some(s), Some(cv)) = (&view.spectrum, best.ext.chain_vibration.clone()) else { break };
        let Some(j) = s.bin_of(cv.frequency_hz) else { break };
        let excess = probe.mean_ln_power_at(s.freqs_hz[j]).map_or(0.0, |lp| s.power[j].max(1e-300).ln() - lp);
        let amp = (cv.amplitude_m * (0.5 * excess).exp()).min(0.02);
        if !(amp.is_finite() && amp > 0.0) {
            break;
        }
        best.ext.chain_vibration = Some(canetwin_meter::extensions::ChainVibration { amplitude_m: amp, ..cv.clone() });
        best.parameters.insert("amplitude_m".into(), amp);
        best.parameters.insert("acceleration_g".into(), canetwin_meter::extensions::vibration_g(amp, cv.frequency_hz));
        if (amp / cv.amplitude_m).ln().abs() < 0.02 {
            break;
        }
        probe = Reference::of_extension(setup, obs, &best.ext, 2, opts.seed)?;
    }
    Ok(())
}

/// Runs of the extended twin that measure a box vibration's line ([`refine_box_vibration`]).
pub const BOX_PROBE_RUNS: usize = 4;

/// A box vibration's peak acceleration from the counts and its line together. Its ripple's force grows
/// with the amplitude, and so with Γ at the fitted frequency, so the line's strength in the extended
/// twin at the counts' Γ (the mean over [`BOX_PROBE_RUNS`] runs, on seeds after the checks', of the
/// lock-in's power less its noise's) sets what Γ each line strength implies, and the data's line
/// (Rician: its amplitude over the noise of the lock-in ([`signals::tone`])) adds its likelihood to the
/// counts'. The score stays the counts' (the ranking among the fill mechanisms, which have no line, is
/// theirs); only Γ, the amplitude and Γ's uncertainty are refined. Nothing changes where the frequency
/// is the nominal one (no line gave it) or the twin's runs show no line.
fn refine_box_vibration(
    setup: &SimSetup,
    model: &Model<'_>,
    obs: &Observed,
    view: &View,
    c: &mut Candidate,
    opts: &Options,
) -> Result<(), DiagnoseError> {
    use canetwin_meter::extensions::{BoxVibration, vibration_g};
    use rayon::prelude::*;
    let Some(bv) = c.ext.box_vibration.clone() else { return Ok(()) };
    let g_fit = vibration_g(bv.amplitude_m, bv.frequency_hz);
    if bv.frequency_hz == candidates::BOX_NOMINAL_HZ || g_fit.is_nan() || g_fit <= 0.0 {
        return Ok(());
    }
    let f = bv.frequency_hz;
    let Some((line_pa, noise_pa)) = view.drive.as_ref().and_then(|d| signals::tone(d, f, &view.hall.stalls)) else {
        return Ok(());
    };
    let (pitch, teeth, magnets) = defaults(setup);
    let seed0 = opts.seed.wrapping_add((opts.runs + opts.check_runs) as u64);
    let probes: Vec<Option<(f64, f64)>> = (0..BOX_PROBE_RUNS)
        .into_par_iter()
        .map(|r| {
            let t = setup.simulate(obs, &c.ext, seed0 + r as u64)?;
            let o = Observed::from_trial(&t, teeth, pitch, magnets);
            Ok(o.drive.as_ref().and_then(|d| signals::tone(d, f, &signals::hall_stats(&o).stalls)))
        })
        .collect::<Result<_, DiagnoseError>>()?;
    let probes: Vec<(f64, f64)> = probes.into_iter().flatten().collect();
    if probes.is_empty() {
        return Ok(());
    }
    let nu2 = probes.iter().map(|(a, n)| a * a - n * n).sum::<f64>() / probes.len() as f64;
    if !(nu2 > 0.0 && noise_pa > 0.0) {
        return Ok(());
    }
    let per_g = nu2.sqrt() / g_fit;
    let sigma = noise_pa / std::f64::consts::SQRT_2;
    let w2 = (std::f64::consts::TAU * f).powi(2);
    let mk = |g: f64| Extensions {
        box_vibration: Some(BoxVibration { amplitude_m: g * canetwin_meter::extensions::G / w2, frequency_hz: f }),
        ..Default::default()
    };
    let (g, _, se) = candidates::maximise(
        |g| model.fill_ll(view, &mk(g)) + signals::rice_ln_pdf(line_pa, per_g * g, sigma),
        0.0,
        8.0,
    );
    c.ext = mk(g);
    c.parameters.insert("acceleration_g".into(), g);
    c.parameters.insert("amplitude_m".into(), g * canetwin_meter::extensions::G / w2);
    c.uncertainty.insert("acceleration_g".into(), se);
    c.uncertainty.insert("amplitude_m".into(), se * canetwin_meter::extensions::G / w2);
    Ok(())
}

/// Fits `best`'s mechanism and variant on each half of the trial and scores it on the other.
fn held_out_gain(model: &Model<'_>, obs: &Observed, best: &Candidate, hyd: (f64, f64, f64)) -> Gain {
    let t0 = obs.bars.first().map_or(obs.chain_start_s, |b| b.t_s);
    let t1 = obs.bars.last().map_or(obs.end_s, |b| b.t_s) + 1e-6;
    let mid = 0.5 * (t0 + t1);
    let halves = [View::of(obs, f64::NEG_INFINITY, mid, hyd), View::of(obs, mid, f64::INFINITY, hyd)];
    let (part, metric) = gain_part(best.mechanism);
    let pick = |p: &candidates::Parts| match part {
        "hall" => p.hall,
        "leakage" => p.leakage,
        _ => p.fill + p.spectrum,
    };
    let count = |v: &View| match part {
        "hall" => v.hall.intervals,
        "leakage" => v.leakage.map_or(0, |l| l.2),
        _ => v.bars.len(),
    };
    let (mut lb, mut le, mut n) = (0.0, 0.0, 0usize);
    let (mut eb, mut ee, mut nb) = (0.0, 0.0, 0usize);
    for (fit_on, test_on) in [(&halves[0], &halves[1]), (&halves[1], &halves[0])] {
        let fitted = fit_all(model, fit_on)
            .into_iter()
            .find(|c| c.mechanism == best.mechanism && c.variant == best.variant)
            .unwrap_or_else(|| best.clone());
        lb += pick(&model.parts(test_on, &Extensions::default(), None));
        le += pick(&model.parts(test_on, &fitted.ext, fitted.line));
        n += count(test_on);
        let pb = model.fill.all_probabilities(&test_on.bars, &Extensions::default());
        let pe = model.fill.all_probabilities(&test_on.bars, &fitted.ext);
        let (ob, xb) = fill::rates(&test_on.bars, &pb);
        let (_, xe) = fill::rates(&test_on.bars, &pe);
        let w = test_on.bars.len();
        eb += (ob[0] - xb[0]).abs() * w as f64;
        ee += (ob[0] - xe[0]).abs() * w as f64;
        nb += w;
    }
    let n = n.max(1) as f64;
    let nb = nb.max(1) as f64;
    Gain {
        metric: metric.into(),
        baseline: lb / n,
        extended: le / n,
        sq_abs_error_baseline: eb / nb,
        sq_abs_error_extended: ee / nb,
    }
}
