//! The catalogue's candidates fitted to a view of the data, and the log-likelihood of a view under any set
//! of extensions, summed over the fill, Hall and drive parts the data has.

use crate::data::DriveSeries;
use crate::data::{Bar, Observed};
use crate::fill::{FillContext, log_likelihood};
use crate::signals::{
    BAR_LINE_REMOVED_HZ, BarPhase, HallStats, Spectrum, Tone, TonePeriodogram, bar_lines, hall_log_likelihood,
    hall_stats, leakage_estimate, pressure_level,
};
use crate::sim::Reference;
use canetwin_meter::extensions::{
    BilletShape, BoxVibration, ChainVibration, DefectiveRakeBar, Extensions, G, HallDoublePulse, HallMissingMagnet,
    MaterialParameters, MotorLeakage,
};
use canetwin_meter::surrogate::ReposeModel;
use std::collections::BTreeMap;

/// Builds the material extension of one variant from its factor.
type MaterialVariant = fn(f64) -> MaterialParameters;

/// Frequency reported for a box vibration where the pressure shows no line of it (Hz): only the peak
/// acceleration A (2πf)² acts on the fill in the model, so the counts alone cannot separate amplitude and
/// frequency.
pub const BOX_NOMINAL_HZ: f64 = 20.0;

/// The whole-record tone ([`View::tone`]) whose frequency a box vibration takes: significant at 0.1 %
/// over the band's bins.
pub const BOX_TONE_P: f64 = 1e-3;

/// Failing a tone at [`BOX_TONE_P`] and a Welch line ([`BOX_LINE_Z`]), a box vibration still takes its
/// frequency from the strongest tone where it is significant at this level over the band's bins: the
/// frequency is the candidate's parameter, not a test, and the band's best guess beats the nominal one.
pub const BOX_WEAK_TONE_P: f64 = 0.05;

/// Failing such a tone, how far above the reference runs (z, on the log scale of the line ratio) the Welch
/// spectrum's strongest line in the vibration band must stand to give a box vibration's frequency: over
/// the band's ~150 bins, a baseline run shows one that high about once in 200.
pub const BOX_LINE_Z: f64 = 4.0;

/// The data of one part of a trial (all of it, or a half for held-out checks).
#[derive(Clone, Debug)]
pub struct View {
    /// Counted bars.
    pub bars: Vec<Bar>,
    /// Hall intervals.
    pub hall: HallStats,
    /// Pressure spectrum.
    pub spectrum: Option<Spectrum>,
    /// Effective leakage (m³/(s·Pa)), its standard error, blocks.
    pub leakage: Option<(f64, f64, usize)>,
    /// Mean wheel speed (rpm).
    pub rpm: f64,
    /// The pressure's level (Pa), its standard error (Pa), blocks ([`crate::signals::pressure_level`]).
    pub level: Option<(f64, f64, usize)>,
    /// The bars' phase through this part ([`BarPhase`]: their lines are taken out of the tone search).
    pub bar_phase: Option<BarPhase>,
    /// The drive's log in this part (for the whole-record tone search, [`View::tone`]).
    pub drive: Option<DriveSeries>,
    /// The billets' measured angle of repose, one per repeat (degrees; the whole trial's in every part:
    /// it is not measured along the trial's time).
    pub repose_deg: Vec<f64>,
}

impl View {
    /// The view of `obs` between `from_s` and `to_s` (s).
    pub fn of(obs: &Observed, from_s: f64, to_s: f64, hydraulics: (f64, f64, f64)) -> Self {
        let mut o = obs.clone();
        o.bars.retain(|b| b.t_s >= from_s && b.t_s < to_s);
        o.hall_s.retain(|&t| t >= from_s && t < to_s);
        if let Some(d) = &mut o.drive {
            let keep: Vec<bool> = d.t_s.iter().map(|&t| t >= from_s && t < to_s).collect();
            let pick = |v: &[f64]| v.iter().zip(&keep).filter(|(_, k)| **k).map(|(x, _)| *x).collect::<Vec<_>>();
            d.pressure_pa = pick(&d.pressure_pa);
            d.valve = pick(&d.valve);
            d.rpm = pick(&d.rpm);
            d.t_s = pick(&d.t_s);
        }
        let spectrum = o.drive.as_ref().map(|d| Spectrum::welch(&d.pressure_pa, d.dt_s)).filter(|s| s.segments > 0);
        let leakage = o.drive.as_ref().map(|d| leakage_estimate(d, hydraulics.0, hydraulics.1)).filter(|l| l.2 >= 3);
        let level = o.drive.as_ref().and_then(pressure_level);
        let (times, indices): (Vec<f64>, Vec<u32>) = o.bars.iter().map(|b| (b.t_s, b.bar_index)).unzip();
        let bar_phase = BarPhase::of(&times, &indices, obs.rake_bars);
        Self {
            bar_phase,
            hall: hall_stats(&o),
            spectrum,
            leakage,
            level,
            rpm: o.mean_rpm(),
            bars: o.bars,
            drive: o.drive,
            repose_deg: o.repose_deg,
        }
    }

    /// The strongest pure tone in this part's pressure ([`TonePeriodogram`]), away from the bars' lines
    /// of `model`'s device and from `explained` (a line a candidate accounts for: [`Self::tone_avoid`]), the
    /// stalls left out.
    pub fn tone(&self, model: &Model<'_>, explained: Option<f64>) -> Option<Tone> {
        let pg = self.tone_periodogram()?;
        pg.best(&self.tone_avoid(model, &pg, explained))
    }

    /// The whole-record periodogram of this part's pressure, the stalls left out.
    pub fn tone_periodogram(&self) -> Option<TonePeriodogram> {
        TonePeriodogram::of(self.drive.as_ref()?, &self.hall.stalls, self.bar_phase.as_ref())
    }

    /// What a tone search of `pg` (this part's) leaves alone: the harmonics of the bars' passing
    /// ([`bar_lines`]; the tooth frequency among them). Where the counted bars give their phase, `pg` has
    /// their lines taken out and only ±[`BAR_LINE_REMOVED_HZ`] around them is left, at the bars' own mean
    /// rate; else ±0.05 Hz at the bar frequency `pg` shows (its line at the tooth frequency within 2 % of
    /// the speed's: at 90 rpm the twin's bars, DEM and surrogate alike, pass at 4.110 Hz, 0.4 % below
    /// z·n/60 over 4 links). And `explained` with its harmonics (folded into the band) and their sidebands at up
    /// to ± four bar frequencies, 0.05 Hz either side: the bars raking through a shaken bed modulate its
    /// ripple (DEM, 1.5 mm at 20 Hz: tones at 11.78, 15.89, 20.00 and 24.11 Hz, the lower ones raised by
    /// the drive's resonance near 11 Hz), so the strongest tone may be a sideband, and a fitted ripple
    /// accounts for all of them.
    pub fn tone_avoid(&self, model: &Model<'_>, pg: &TonePeriodogram, explained: Option<f64>) -> Vec<(f64, f64)> {
        let (bar_hz, mut avoid) = match &self.bar_phase {
            // The periodogram has the bars' lines taken out: only what a block's fit cannot tell from
            // them is left alone.
            Some(phase) => {
                let bar_hz = phase.mean_rate_hz();
                (bar_hz, bar_lines(bar_hz).into_iter().map(|(f, _)| (f, BAR_LINE_REMOVED_HZ)).collect())
            }
            None => {
                let nominal = bar_passing_hz(model, self.rpm);
                let links_per_bar = f64::from(model.links) / f64::from(model.rake_bars.max(1));
                let tooth = nominal * links_per_bar;
                let bar_hz = pg
                    .near(tooth, 0.02 * tooth)
                    .filter(|t| t.p_value < 1e-3)
                    .map_or(nominal, |t| t.f_hz / links_per_bar);
                (bar_hz, bar_lines(bar_hz))
            }
        };
        if let (Some(f0), Some(d)) = (explained, &self.drive) {
            let nyquist = 0.5 / d.dt_s;
            for h in 1..=8 {
                let folded = nyquist - ((f0 * h as f64) % (2.0 * nyquist) - nyquist).abs();
                avoid.extend((-4..=4).map(|k| (folded + f64::from(k) * bar_hz, 0.05)));
            }
        }
        avoid
    }

    /// Observations the likelihood counts (bars, Hall intervals, drive blocks), for BIC's ln n.
    pub fn observations(&self) -> usize {
        self.bars.len() + self.hall.intervals + self.leakage.map_or(0, |l| l.2)
    }
}

/// A fitted candidate.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// Catalogue name.
    pub mechanism: &'static str,
    /// Which form of it (e.g. `chordal_action`, `rig_vibration`, `billet_billet_friction`).
    pub variant: &'static str,
    /// The extension as fitted.
    pub ext: Extensions,
    /// Fitted parameters by name.
    pub parameters: BTreeMap<String, f64>,
    /// Their standard errors, where the likelihood's curvature gives one.
    pub uncertainty: BTreeMap<String, f64>,
    /// Free parameters k.
    pub k: usize,
    /// Log-likelihood gain over the baseline.
    pub delta_ll: f64,
    /// BIC's price of the parameters: ln n per continuous one (n of the part it is fitted to), 2 ln m per
    /// choice among m alternatives.
    pub penalty: f64,
    /// ΔBIC = −2 ΔLL + penalty (negative is better).
    pub score: f64,
    /// A fitted spectral line: (frequency (Hz), its log-ratio above the reference's).
    pub line: Option<(f64, f64)>,
}

/// Everything a likelihood needs besides the data.
pub struct Model<'a> {
    /// The count model.
    pub fill: FillContext<'a>,
    /// The baseline's drive and sensor statistics.
    pub reference: &'a Reference,
    /// Magnets on the Hall wheel.
    pub magnets: u32,
    /// Sprocket teeth.
    pub teeth: u32,
    /// Baseline leakage coefficient (m³/(s·Pa)).
    pub base_leakage: f64,
    /// Rake bars on the chain.
    pub rake_bars: u32,
    /// Chain links (the configuration's): with the rake bars, the bar spacing in pitches.
    pub links: u32,
    /// The baseline's bar height (m).
    pub bar_height_m: f64,
    /// The baseline's billet length (m).
    pub billet_length_m: f64,
}

/// The log-likelihood parts of a view under extensions `ext` with an optional spectral line.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Parts {
    /// Counts.
    pub fill: f64,
    /// Hall interval classes.
    pub hall: f64,
    /// Pressure spectrum (relative to the baseline's expectation).
    pub spectrum: f64,
    /// Effective leakage.
    pub leakage: f64,
}

impl Parts {
    /// Their sum.
    pub fn total(&self) -> f64 {
        self.fill + self.hall + self.spectrum + self.leakage
    }
}

impl Model<'_> {
    /// Log-likelihood parts of `view` under `ext` (and the spectral `line` it predicts: (Hz, power ratio)).
    pub fn parts(&self, view: &View, ext: &Extensions, line: Option<(f64, f64)>) -> Parts {
        let probs = self.fill.all_probabilities(&view.bars, ext);
        let fill = log_likelihood(&view.bars, &probs);
        let r = self.reference;
        let long =
            if ext.hall_missing_magnet.is_some() { 1.0 / f64::from(self.magnets.max(2) - 1) } else { r.long_rate };
        let short = match &ext.hall_double_pulse {
            Some(d) => (d.probability / (1.0 + d.probability)).max(r.short_rate),
            None => r.short_rate,
        };
        let hall = if view.hall.intervals > 0 { hall_log_likelihood(&view.hall, long, short) } else { 0.0 };
        // The spectrum: the line's bin on the log scale, Gaussian, relative to the baseline's expectation.
        let spectrum = match (&view.spectrum, line) {
            (Some(s), Some((f, extra_ln))) => s.bin_of(f).map_or(0.0, |j| {
                let (z0, z1) = (r.spectral_z(s, j, 0.0), r.spectral_z(s, j, extra_ln));
                0.5 * (z0 * z0 - z1 * z1)
            }),
            _ => 0.0,
        };
        let leakage = match (view.leakage, r.leakage) {
            (Some((c, se, _)), Some((c0, sd0))) => {
                let predicted =
                    c0 + ext.motor_leakage.as_ref().map_or(0.0, |l| l.leakage_m3_per_s_pa - self.base_leakage);
                let var = se * se + sd0 * sd0 + 1e-40;
                -0.5 * (c - predicted).powi(2) / var
            }
            _ => 0.0,
        };
        Parts { fill, hall, spectrum, leakage }
    }

    /// The log-likelihood of `view`'s counts under `ext`, with its angle of repose's
    /// ([`Model::repose_ll`]): what a fill candidate is fitted to.
    pub fn fill_ll(&self, view: &View, ext: &Extensions) -> f64 {
        log_likelihood(&view.bars, &self.fill.all_probabilities(&view.bars, ext)) + self.repose_ll(view, ext)
    }

    /// The log-likelihood of `view`'s measured angle of repose under `ext` (0 without one, or without a
    /// repose model in the surrogate file): the repeats' mean, Gaussian about the model's angle with the
    /// variance of one test's spread over the repeats plus the baseline angle's own standard error
    /// ([`ReposeModel`]). An extension that changes the billets in a way the model has no term for is
    /// scored at the baseline's angle: the repose neither supports nor contradicts it.
    pub fn repose_ll(&self, view: &View, ext: &Extensions) -> f64 {
        let Some(r) = &self.fill.model.repose else { return 0.0 };
        match repose_z(r, &view.repose_deg, ext, self.billet_length_m) {
            Some(z) => -0.5 * z * z,
            None => 0.0,
        }
    }
}

/// Maximises `f` over [lo, hi]: a grid of 25 points, then golden-section search around the best. Returns
/// (argmax, max, standard error from the curvature (NaN when flat)).
pub fn maximise(f: impl Fn(f64) -> f64, lo: f64, hi: f64) -> (f64, f64, f64) {
    let n = 25;
    let xs: Vec<f64> = (0..n).map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64).collect();
    let ys: Vec<f64> = xs.iter().map(|&x| f(x)).collect();
    let best = (0..n).max_by(|&a, &b| ys[a].total_cmp(&ys[b])).unwrap_or(0);
    let (mut a, mut b) = (xs[best.saturating_sub(1)], xs[(best + 1).min(n - 1)]);
    let g = 0.618_033_988_749_895;
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..40 {
        if fc > fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    let (x, y) = if fc > fd { (c, fc) } else { (d, fd) };
    let (x, y) = if ys[best] > y { (xs[best], ys[best]) } else { (x, y) };
    let h = ((hi - lo) * 1e-3).max(1e-12);
    let curv = (f(x + h) - 2.0 * y + f(x - h)) / (h * h);
    let se = if curv < 0.0 { (-1.0 / curv).sqrt() } else { f64::NAN };
    (x, y, se)
}

fn cand(
    mechanism: &'static str,
    variant: &'static str,
    ext: Extensions,
    params: &[(&str, f64, f64)],
    k: usize,
    delta_ll: f64,
    line: Option<(f64, f64)>,
) -> Candidate {
    Candidate {
        mechanism,
        variant,
        ext,
        parameters: params.iter().map(|(n, v, _)| (n.to_string(), *v)).collect(),
        uncertainty: params.iter().filter(|(_, _, u)| u.is_finite()).map(|(n, _, u)| (n.to_string(), *u)).collect(),
        k,
        delta_ll,
        penalty: 0.0,
        score: 0.0,
        line,
    }
}

/// Every catalogue candidate the data and the surrogate's calibration allow, fitted to `view`, each with its
/// best variant; scores use ln n of `view`.
pub fn fit_all(model: &Model<'_>, view: &View) -> Vec<Candidate> {
    let base_ext = Extensions::default();
    let base_fill = model.fill_ll(view, &base_ext);
    let effects = &model.fill.model.extensions;
    let bars = &view.bars;
    let mut out: Vec<Candidate> = Vec::new();
    let fill_gain = |e: &Extensions| model.fill_ll(view, e) - base_fill;

    // chain_vibration: chordal action (a switch, line at the tooth frequency) or rig vibration (a line
    // searched in the band, the fill's acceleration fitted).
    if effects.chain_vibration.is_some() && !bars.is_empty() {
        let tooth_hz = f64::from(model.teeth) * view.rpm / 60.0;
        let ext = Extensions {
            chain_vibration: Some(ChainVibration { chordal_action: true, ..Default::default() }),
            ..Default::default()
        };
        // When a bar comes every few links the tooth frequency is a bar-passing harmonic: with the bars'
        // lines in the data, the tooth line is no evidence of chordal action (only the counts are).
        let bar_hz = bar_passing_hz(model, view.rpm);
        let tooth_is_bars = view.spectrum.as_ref().is_some_and(|s| {
            bar_harmonic(tooth_hz, bar_hz, s.bin_hz()).is_some() && bar_lines_seen(s, model.reference, bar_hz)
        });
        let (line, gain) = if tooth_is_bars { (None, 0.0) } else { line_at(view, model.reference, tooth_hz) };
        out.push(cand(
            "chain_vibration",
            "chordal_action",
            ext,
            &[("chordal_action", 1.0, f64::NAN)],
            1,
            fill_gain(&Extensions {
                chain_vibration: Some(ChainVibration { chordal_action: true, ..Default::default() }),
                ..Default::default()
            }) + gain,
            line,
        ));
        let (f_hz, line, gain) = best_line(view, model.reference, tooth_hz, bar_hz);
        let f_hz = f_hz.unwrap_or(BOX_NOMINAL_HZ);
        let mk = |g: f64| Extensions {
            chain_vibration: Some(ChainVibration {
                chordal_action: false,
                amplitude_m: g * G / (std::f64::consts::TAU * f_hz).powi(2),
                frequency_hz: f_hz,
            }),
            ..Default::default()
        };
        let (g, ll, se) = maximise(|g| model.fill_ll(view, &mk(g)), 0.0, 8.0);
        let amp = g * G / (std::f64::consts::TAU * f_hz).powi(2);
        let amp_se = se * G / (std::f64::consts::TAU * f_hz).powi(2);
        out.push(cand(
            "chain_vibration",
            "rig_vibration",
            mk(g),
            &[("amplitude_m", amp, amp_se), ("frequency_hz", f_hz, f64::NAN), ("acceleration_g", g, se)],
            2,
            ll - base_fill + gain,
            line,
        ));
    }
    if let Some(effect) = effects.box_vibration.as_ref().filter(|_| !bars.is_empty()) {
        // A shaken box rakes a weak line into the pressure at its own frequency (the bed passes the box's
        // motion on to the bars: `[extensions.box_vibration.ripple]`). A line the data show clearly in the
        // band gives the frequency, and with it the amplitude of the peak acceleration the counts give;
        // whether its strength fits is the residual check's (the extended twin's runs carry the ripple).
        let f_hz = effect
            .ripple
            .and_then(|_| {
                let tone = view.tone(model, None);
                tone.filter(|t| t.p_value < BOX_TONE_P)
                    .map(|t| t.f_hz)
                    .or_else(|| {
                        let tooth_hz = f64::from(model.teeth) * view.rpm / 60.0;
                        let (f, _, gain) = best_line(view, model.reference, tooth_hz, bar_passing_hz(model, view.rpm));
                        f.filter(|_| gain > 0.5 * BOX_LINE_Z * BOX_LINE_Z)
                    })
                    .or_else(|| tone.filter(|t| t.p_value < BOX_WEAK_TONE_P).map(|t| t.f_hz))
            })
            .unwrap_or(BOX_NOMINAL_HZ);
        let w2 = (std::f64::consts::TAU * f_hz).powi(2);
        let mk = |g: f64| Extensions {
            box_vibration: Some(BoxVibration { amplitude_m: g * G / w2, frequency_hz: f_hz }),
            ..Default::default()
        };
        let (g, ll, se) = maximise(|g| model.fill_ll(view, &mk(g)), 0.0, 8.0);
        out.push(cand(
            "box_vibration",
            "base_excitation",
            mk(g),
            &[("acceleration_g", g, se), ("amplitude_m", g * G / w2, se * G / w2), ("frequency_hz", f_hz, f64::NAN)],
            1,
            ll - base_fill,
            None,
        ));
    }
    if effects.defective_rake_bar.is_some() && !bars.is_empty() {
        let hmax = model.bar_height_m * 0.95;
        let mut best: Option<(u32, f64, f64, f64)> = None;
        for b in 0..model.rake_bars {
            let mk = |h: f64| Extensions {
                defective_rake_bar: Some(DefectiveRakeBar { bar_index: b, height_loss_m: h }),
                ..Default::default()
            };
            let (h, ll, se) = maximise(|h| model.fill_ll(view, &mk(h)), 0.0, hmax);
            if best.is_none_or(|x| ll > x.2) {
                best = Some((b, h, ll, se));
            }
        }
        if let Some((b, h, ll, se)) = best {
            let ext = Extensions {
                defective_rake_bar: Some(DefectiveRakeBar { bar_index: b, height_loss_m: h }),
                ..Default::default()
            };
            out.push(cand(
                "defective_rake_bar",
                "shallow_pocket",
                ext,
                &[("bar_index", b as f64, f64::NAN), ("height_loss_m", h, se)],
                2,
                ll - base_fill,
                None,
            ));
        }
    }
    if view.hall.intervals > 0 {
        let r = model.reference;
        let base_hall = hall_log_likelihood(&view.hall, r.long_rate, r.short_rate);
        // hall_missing_magnet: the magnet under the sensor in the middle of most long intervals.
        let mut votes = vec![0usize; model.magnets.max(1) as usize];
        let nv = votes.len();
        for &k in &view.hall.long_magnets {
            votes[k as usize % nv] += 1;
        }
        let k = (0..votes.len()).max_by_key(|&i| votes[i]).unwrap_or(0) as u32;
        let ext = Extensions { hall_missing_magnet: Some(HallMissingMagnet { magnet_index: k }), ..Default::default() };
        let ll = hall_log_likelihood(&view.hall, 1.0 / f64::from(model.magnets.max(2) - 1), r.short_rate);
        out.push(cand(
            "hall_missing_magnet",
            "sensor_fault",
            ext,
            &[("magnet_index", f64::from(k), f64::NAN)],
            1,
            ll - base_hall,
            None,
        ));
        // hall_double_pulse: spurious edges per real edge p = λ/(1 − λ) from the short intervals' share λ.
        let lam = (view.hall.short as f64 / view.hall.intervals as f64).max(r.short_rate);
        let p = lam / (1.0 - lam);
        let se = (lam * (1.0 - lam) / view.hall.intervals as f64).sqrt() / (1.0 - lam).powi(2);
        let ext = Extensions { hall_double_pulse: Some(HallDoublePulse { probability: p }), ..Default::default() };
        let ll = hall_log_likelihood(&view.hall, r.long_rate, lam);
        out.push(cand("hall_double_pulse", "sensor_fault", ext, &[("probability", p, se)], 1, ll - base_hall, None));
    }
    if let (Some((c, se, _)), Some((c0, sd0))) = (view.leakage, model.reference.leakage) {
        let var = se * se + sd0 * sd0 + 1e-40;
        let leak = (model.base_leakage + (c - c0)).max(model.base_leakage);
        let gain = 0.5 * (c - c0).powi(2) / var * f64::from(c > c0);
        let ext = Extensions { motor_leakage: Some(MotorLeakage { leakage_m3_per_s_pa: leak }), ..Default::default() };
        out.push(cand("motor_leakage", "worn_motor", ext, &[("leakage_m3_per_s_pa", leak, var.sqrt())], 1, gain, None));
    }
    if effects.billet_shape.is_some() && !bars.is_empty() {
        let l0 = model.billet_length_m;
        let mk = |l: f64| Extensions {
            billet_shape: Some(BilletShape { length_m: l, ..Default::default() }),
            ..Default::default()
        };
        let (l, ll_l, se_l) = maximise(|l| model.fill_ll(view, &mk(l)), (l0 - 0.02).max(0.031), l0 + 0.03);
        let mkb = |f: f64| Extensions {
            billet_shape: Some(BilletShape { bent_fraction: f, bend_deg: 15.0, ..Default::default() }),
            ..Default::default()
        };
        let (f, ll_b, se_b) = maximise(|f| model.fill_ll(view, &mkb(f)), 0.0, 1.0);
        out.push(if ll_l >= ll_b {
            cand("billet_shape", "length", mk(l), &[("length_m", l, se_l)], 1, ll_l - base_fill, None)
        } else {
            cand(
                "billet_shape",
                "bent",
                mkb(f),
                &[("bent_fraction", f, se_b), ("bend_deg", 15.0, f64::NAN)],
                1,
                ll_b - base_fill,
                None,
            )
        });
    }
    if effects.material_parameters.is_some() && !bars.is_empty() {
        let variants: [(&'static str, MaterialVariant); 3] = [
            ("billet_billet_friction_factor", |x| MaterialParameters {
                billet_billet_friction_factor: x,
                ..Default::default()
            }),
            ("billet_steel_friction_factor", |x| MaterialParameters {
                billet_steel_friction_factor: x,
                ..Default::default()
            }),
            ("rolling_friction_factor", |x| MaterialParameters { rolling_friction_factor: x, ..Default::default() }),
        ];
        // Each factor alone; the best is the candidate, and the others' fits that do as well (within one
        // log-likelihood unit) are reported beside it: at one angle they act alike on the counts.
        let mut fits: Vec<Candidate> = Vec::new();
        for (name, mk) in variants {
            if !material_has(model, name) {
                continue;
            }
            let e = |lnx: f64| Extensions { material_parameters: Some(mk(lnx.exp())), ..Default::default() };
            let (lnx, ll, se) = maximise(|lnx| model.fill_ll(view, &e(lnx)), (0.3f64).ln(), (3.0f64).ln());
            let p = [(name, lnx.exp(), se * lnx.exp())];
            fits.push(cand("material_parameters", name, e(lnx), &p, 1, ll - base_fill, None));
        }
        if let Some(i) = (0..fits.len()).max_by(|&a, &b| fits[a].delta_ll.total_cmp(&fits[b].delta_ll)) {
            let mut c = fits[i].clone();
            for (j, f) in fits.iter().enumerate() {
                if j != i && c.delta_ll - f.delta_ll < 1.0 {
                    c.parameters.extend(f.parameters.clone());
                    c.uncertainty.extend(f.uncertainty.clone());
                }
            }
            out.push(c);
        }
    }
    for c in &mut out {
        c.delta_ll = c.delta_ll.max(0.0);
        c.penalty = penalty(c, view, model);
        c.score = -2.0 * c.delta_ll + c.penalty;
    }
    out.sort_by(|a, b| a.score.total_cmp(&b.score));
    out
}

/// BIC's price of a candidate's parameters: ln n per continuous parameter, with n the observations of
/// the likelihood part that parameter is fitted to (the counted bars for the fill's, the Hall intervals
/// for a pulse probability, the drive's 5-s blocks for a leakage: BIC's ln n comes from that part's
/// curvature), and 2 ln m for a choice among m discrete alternatives (which bar, which magnet, which line
/// of the spectrum), a uniform prior over them; no Laplace approximation applies to an index.
fn penalty(c: &Candidate, view: &View, model: &Model<'_>) -> f64 {
    let ln = |n: usize| (n.max(2) as f64).ln();
    let bars = ln(view.bars.len());
    match (c.mechanism, c.variant) {
        ("defective_rake_bar", _) => bars + 2.0 * ln(model.rake_bars as usize),
        ("hall_missing_magnet", _) => 2.0 * ln(model.magnets as usize),
        ("hall_double_pulse", _) => ln(view.hall.intervals),
        ("motor_leakage", _) => ln(view.leakage.map_or(2, |l| l.2)),
        ("chain_vibration", "rig_vibration") => bars + 2.0 * ln(view.spectrum.as_ref().map_or(2, |s| s.freqs_hz.len())),
        _ => c.k as f64 * bars,
    }
}

fn material_has(model: &Model<'_>, name: &str) -> bool {
    let Some(m) = &model.fill.model.extensions.material_parameters else { return false };
    let c = match name {
        "billet_billet_friction_factor" => m.billet_billet_friction,
        "billet_steel_friction_factor" => m.billet_steel_friction,
        _ => m.rolling_friction,
    };
    c != 0.0
}

/// The line at `f_hz`: (fitted line (Hz, extra log-ratio), log-likelihood gain ½ z² when above the reference).
fn line_at(view: &View, reference: &Reference, f_hz: f64) -> (Option<(f64, f64)>, f64) {
    let Some(s) = &view.spectrum else { return (None, 0.0) };
    let Some(j) = s.bin_of(f_hz) else { return (None, 0.0) };
    line_in_bin(s, reference, j)
}

fn line_in_bin(s: &Spectrum, reference: &Reference, j: usize) -> (Option<(f64, f64)>, f64) {
    let z = reference.spectral_z(s, j, 0.0);
    if z <= 0.0 {
        return (None, 0.0);
    }
    let extra = (s.power[j] / s.floor[j]).max(1e-12).ln() - reference.mean_ln_at(s.freqs_hz[j]);
    (Some((s.freqs_hz[j], extra)), 0.5 * z * z)
}

/// Where a rig vibration's line is searched (Hz): the catalogue's 10–30 Hz widened by the ±25 % its
/// parameters are recovered to. A line outside is not this mechanism.
pub const VIBRATION_SEARCH_HZ: (f64, f64) = (7.5, 37.5);

/// Bins either side of a bar-passing harmonic that count as on it: the line spreads over its neighbours as
/// the speed wanders (1.5 bins: 0.3 Hz at 0.2-Hz bins, 2 % of 12 Hz).
const BAR_LINE_BINS: f64 = 1.5;

/// Whether the spectrum shows the bars' own lines: their fundamental at `bar_hz` (below the vibration
/// search band, where no rig vibration of the catalogue puts a line) stands out from the reference (z > 3).
fn bar_lines_seen(s: &Spectrum, reference: &Reference, bar_hz: f64) -> bool {
    let df = s.bin_hz();
    (0..s.freqs_hz.len())
        .any(|j| bar_harmonic(s.freqs_hz[j], bar_hz, df) == Some(1) && reference.spectral_z(s, j, 0.0) > 3.0)
}

/// The bar-passing frequency (Hz) at drive-wheel speed `rpm`: chain speed over bar spacing, z · rpm/60 ·
/// bars / links.
pub fn bar_passing_hz(model: &Model<'_>, rpm: f64) -> f64 {
    f64::from(model.teeth) * rpm / 60.0 * f64::from(model.rake_bars) / f64::from(model.links.max(1))
}

/// The harmonic k ≥ 1 of the bar-passing frequency `bar_hz` (Hz) that `f_hz` lies on, within
/// [`BAR_LINE_BINS`] bins of width `bin_hz`; `None` when it lies on none (or either is not positive).
pub fn bar_harmonic(f_hz: f64, bar_hz: f64, bin_hz: f64) -> Option<u32> {
    if !(bar_hz > 0.0 && f_hz > 0.0) {
        return None;
    }
    let k = (f_hz / bar_hz).round();
    (k >= 1.0 && (f_hz - k * bar_hz).abs() <= BAR_LINE_BINS * bin_hz).then_some(k as u32)
}

/// The strongest line in [`VIBRATION_SEARCH_HZ`] away from the tooth frequency and, when the data show the
/// bars' fundamental line, from the harmonics of the bar-passing frequency `bar_hz` (chain speed over bar
/// spacing: 4.1 Hz at 90 rpm): the bars entering the bed load a real chain (and the DEM's) at those lines,
/// which are the bars and not a rig vibration; the surrogate has no such load, so they stay unexplained.
/// (The tooth frequency is the fourth harmonic when a bar comes every four links.) Returns (Hz, fitted
/// line, gain).
fn best_line(view: &View, reference: &Reference, tooth_hz: f64, bar_hz: f64) -> (Option<f64>, Option<(f64, f64)>, f64) {
    let Some(s) = &view.spectrum else { return (None, None, 0.0) };
    let df = s.bin_hz();
    // The line with the largest excess power over the reference among those well above it (the
    // fundamental: a clipped pressure's harmonics, and their aliases, are weaker).
    let excess = |j: usize| (s.power[j] / s.floor[j]).max(1e-12).ln() - reference.mean_ln_at(s.freqs_hz[j]);
    let bars_seen = bar_lines_seen(s, reference, bar_hz);
    let away = |j: &usize| {
        let f = s.freqs_hz[*j];
        (f - tooth_hz).abs() > 0.5 * df
            && (VIBRATION_SEARCH_HZ.0..=VIBRATION_SEARCH_HZ.1).contains(&f)
            && !(bars_seen && bar_harmonic(f, bar_hz, df).is_some())
    };
    let best = (0..s.freqs_hz.len())
        .filter(|j| away(j) && reference.spectral_z(s, *j, 0.0) > 3.0)
        .map(|j| (j, excess(j)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .or_else(|| {
            (0..s.freqs_hz.len())
                .filter(away)
                .map(|j| (j, reference.spectral_z(s, j, 0.0)))
                .max_by(|a, b| a.1.total_cmp(&b.1))
        });
    match best {
        Some((j0, _)) => {
            // The line's own bin: the largest power within two bins of the chosen one.
            let j = (j0.saturating_sub(2)..(j0 + 3).min(s.power.len()))
                .max_by(|&a, &b| s.power[a].total_cmp(&s.power[b]))
                .unwrap_or(j0);
            let (line, gain) = line_in_bin(s, reference, j);
            // The peak between bins: a parabola through the log powers of the bin and its neighbours.
            let f = if j > 0 && j + 1 < s.power.len() {
                let (a, b, c) =
                    (s.power[j - 1].max(1e-300).ln(), s.power[j].max(1e-300).ln(), s.power[j + 1].max(1e-300).ln());
                let den = a - 2.0 * b + c;
                let d = if den < 0.0 { (0.5 * (a - c) / den).clamp(-0.5, 0.5) } else { 0.0 };
                s.freqs_hz[j] + d * df
            } else {
                s.freqs_hz[j]
            };
            (Some(f), line.map(|(_, x)| (f, x)), gain)
        }
        None => (None, None, 0.0),
    }
}

/// How far the measured angle of repose (`angles_deg`, one per repeat; degrees) lies from `model`'s under
/// `ext` (baseline billet length `base_length_m`, m), in standard deviations of the repeats' mean: one
/// test's spread over the repeats and the baseline angle's standard error, in quadrature. `None` without
/// a measurement. An extension the model has no angle for is taken at the baseline's.
pub fn repose_z(model: &ReposeModel, angles_deg: &[f64], ext: &Extensions, base_length_m: f64) -> Option<f64> {
    if angles_deg.is_empty() {
        return None;
    }
    let n = angles_deg.len() as f64;
    let mean = angles_deg.iter().sum::<f64>() / n;
    let predicted = model.scored_angle_deg(ext, base_length_m);
    let var = model.sd_deg * model.sd_deg / n + model.angle_se_deg * model.angle_se_deg;
    Some((mean - predicted) / var.sqrt().max(1e-9))
}

#[cfg(test)]
mod tests {
    use super::bar_harmonic;

    /// At 90 rpm the default chain (11 teeth, 40 links, 10 bars) passes a bar 4.125 times a second; the DEM
    /// twin's pressure has lines at 4.10, 8.20, 12.3 and 16.4 Hz in 0.195-Hz bins.
    #[test]
    fn bar_harmonics_are_recognised_within_a_bin_and_a_half() {
        let (bar, bin) = (11.0 * 1.5 * 10.0 / 40.0, 100.0 / 512.0);
        assert_eq!(bar_harmonic(4.10, bar, bin), Some(1));
        assert_eq!(bar_harmonic(8.20, bar, bin), Some(2));
        assert_eq!(bar_harmonic(12.30, bar, bin), Some(3));
        assert_eq!(bar_harmonic(16.50, bar, bin), Some(4), "the tooth frequency");
        assert_eq!(bar_harmonic(20.0, bar, bin), None, "a 20-Hz rig vibration is not the bars");
        assert_eq!(bar_harmonic(10.3, bar, bin), None);
        assert_eq!(bar_harmonic(1.0, bar, bin), None, "below the fundamental");
        assert_eq!(bar_harmonic(8.2, 0.0, bin), None);
    }
}
