//! What `canetwin diagnose` writes: `diagnosis.json` (`spec/diagnosis.md`'s keys), `report.md` in words,
//! `extension.toml` (the fitted mechanism as an overlay), and plots of the discrepancy before and the fit
//! after.

use crate::candidates::Candidate;
use crate::fill::{TIME_BINS, group_means};
use crate::signals::Spectrum;
use crate::{Diagnosis, Verdict};
use canetwin_plot::{Chart, Series, SeriesKind, write_svg};
use serde_json::{Value, json};
use std::fmt::Write as _;
use std::path::Path;

/// What data would separate two mechanisms (for an `ambiguous` verdict).
pub fn separating_data(a: &str, b: &str) -> String {
    let why = |m: &str| match m {
        "chain_vibration" => {
            "a pressure or torque log at 100 Hz or more (the line at the tooth or vibration frequency)"
        }
        "box_vibration" => {
            "an accelerometer on the box, trials at two chain angles (vibration grows with the angle), or a \
             longer pressure log at 100 Hz (the bed passes the box's motion on to the bars: a weak line at its \
             frequency)"
        }
        "defective_rake_bar" => "more revolutions (the misses concentrate on one bar index)",
        "hall_missing_magnet" | "hall_double_pulse" => "the Hall edge log (hall.csv)",
        "motor_leakage" => "valve command and pressure at two loads",
        "billet_shape" => {
            "billet length and bend measurements, an angle-of-repose test (`[repose]` in trial.toml), the count \
             histogram at a second angle, or a longer pressure log (a billet's mass is in the drive's load level)"
        }
        "material_parameters" => {
            "an angle-of-repose test (`[repose]` in trial.toml; more repeats where one was given), or the Sq at a \
             second chain angle"
        }
        _ => "more data",
    };
    format!("{a}: {}; {b}: {}", why(a), why(b))
}

fn candidate_json(c: &Candidate) -> Value {
    json!({"mechanism": c.mechanism, "variant": c.variant, "score": c.score, "delta_log_likelihood": c.delta_ll,
           "parameters": c.parameters, "uncertainty": c.uncertainty, "free_parameters": c.k, "penalty": c.penalty})
}

/// `diagnosis.json`.
pub fn to_json(d: &Diagnosis, extension_file: Option<&str>) -> Value {
    let cause = d.cause.as_ref().filter(|_| matches!(d.verdict, Verdict::CauseFound | Verdict::Ambiguous));
    let hall = crate::signals::hall_stats(&d.observed);
    json!({
        "verdict": d.verdict,
        "discrepancies": d.discrepancies,
        "cause": cause.map(|c| json!({"mechanism": c.mechanism, "variant": c.variant, "parameters": c.parameters,
            "uncertainty": c.uncertainty})),
        "alternative": d.alternative.as_ref().map(candidate_json),
        "alternatives": d.alternatives.iter().map(candidate_json).collect::<Vec<_>>(),
        "separating_data": d.alternative.as_ref().zip(cause).map(|(a, c)| separating_data(c.mechanism, a.mechanism)),
        "best_partial": (d.verdict == Verdict::UnexplainedDiscrepancy).then(|| d.cause.as_ref().map(candidate_json)).flatten(),
        "unexplained_dimensions": d.unexplained,
        "residual_discrepancies": d.residual,
        "rejected_candidates": d.rejected.iter().map(|r| json!({"mechanism": r.mechanism, "variant": r.variant,
            "score": r.score, "unexplained_dimensions": r.left})).collect::<Vec<_>>(),
        "candidates": d.candidates.iter().map(candidate_json).collect::<Vec<_>>(),
        "not_calibrated": d.not_calibrated,
        "extension": cause.and(extension_file),
        "gain": d.gain.as_ref().filter(|_| cause.is_some()),
        "bars": d.observed.bars.len(),
        "chain_stopped_at_s": d.observed.stopped_at_s,
        "hall_intervals": hall.intervals,
        "stalls": {"observed": hall.stalls.len(), "times_s": hall.stalls, "span_s": hall.span_s,
                   "baseline_rate_per_s": d.reference.stall_rate_per_s},
        "baseline_runs": d.reference.runs,
        "angle_of_repose": repose_json(d, cause),
    })
}

/// The measured angle of repose beside the model's for the baseline's and the cause's billets (null
/// without a measurement or a repose model).
fn repose_json(d: &Diagnosis, cause: Option<&Candidate>) -> Value {
    let o = &d.observed.repose_deg;
    let (Some(model), Some(mean)) = (&d.repose_model.0, repose_mean(o)) else { return Value::Null };
    json!({"observed_deg": o, "observed_mean_deg": mean, "one_test_sd_deg": model.sd_deg,
           "baseline_deg": model.angle_deg, "baseline_se_deg": model.angle_se_deg,
           "cause_deg": cause.and_then(|c| d.repose_deg(&c.ext))})
}

/// The mean of the measured repose angles (degrees); `None` without any.
fn repose_mean(angles_deg: &[f64]) -> Option<f64> {
    (!angles_deg.is_empty()).then(|| angles_deg.iter().sum::<f64>() / angles_deg.len() as f64)
}

fn fmt_params(c: &Candidate) -> String {
    c.parameters
        .iter()
        .map(|(k, v)| match c.uncertainty.get(k) {
            Some(u) => format!("{k} = {v:.4} ± {u:.2e}"),
            None => format!("{k} = {v:.4}"),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// `report.md`.
pub fn to_markdown(d: &Diagnosis, trial_name: &str, plots: &[String]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Diagnosis of `{trial_name}`\n");
    let verdict = serde_json::to_value(d.verdict).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default();
    let _ = writeln!(s, "**Verdict: `{verdict}`**\n");
    let o = &d.observed;
    let _ = writeln!(
        s,
        "{} counted bars at {:.1}° and {:.1} rpm (mean), {} billets loaded; compared with the baseline twin's surrogate \
         fill model conditioned on each bar's own speed, box level and previous count, and with {} baseline runs of the \
         drive, Hall sensor and controller at the same conditions.\n",
        o.bars.len(),
        o.angle_deg,
        o.mean_rpm(),
        o.billets,
        d.reference.runs
    );
    if o.was_fed() {
        let (level, rate) = o.feed();
        let _ = writeln!(
            s,
            "The box was fed (more billets counted than loaded): the runs top it up to {level:.0} billets, {}.\n",
            match rate {
                Some(r) =>
                    format!("at {r:.1} billets/s, the rate the counts show where the box stayed below that level"),
                None => format!(
                    "which the supply kept up with in the data (its rate does not show; the runs' is {} billets/s or \
                     the config's, if higher)",
                    crate::sim::MIN_FEED_RATE_PER_S
                ),
            }
        );
    }
    if let Some(t) = o.stopped_at_s {
        let _ = writeln!(
            s,
            "**The chain stopped for good at t = {t:.1} s** (a stall: a jam against the relief valve or the \
             controller's stall protection) while the log ran on; only the data before it are diagnosed, and a \
             stall itself is outside the catalogue.\n"
        );
    }
    let _ = writeln!(s, "## 1. What the baseline gets wrong\n");
    let _ = writeln!(s, "| dimension | statistic | df | p-value | significant |\n|---|---|---|---|---|");
    for x in &d.discrepancies {
        let _ = writeln!(
            s,
            "| `{}` | {:.2} | {} | {:.3e} | {} |",
            x.dimension,
            x.statistic,
            x.df,
            x.p_value,
            if x.significant { "**yes**" } else { "no" }
        );
    }
    let alpha = crate::FAMILY_ALPHA / d.discrepancies.len().max(1) as f64;
    let _ = writeln!(s, "\nEach test at {alpha:.4} (the family's 5 % over {} dimensions).\n", d.discrepancies.len());
    if let Some(x) = d.discrepancies.iter().find(|x| x.dimension == "drive_spectrum" && x.significant)
        && let Some(f) = x.line_hz
    {
        let _ = match x.bar_harmonic {
            Some(k) => writeln!(
                s,
                "The strongest `drive_spectrum` line, at {f:.2} Hz, is harmonic {k} of the bar-passing frequency \
                 (chain speed / bar spacing): the bars' own load as they enter the bed, stronger or weaker in \
                 the data than in the surrogate's periodic load for this angle and speed.\n"
            ),
            None => writeln!(s, "The strongest `drive_spectrum` line is at {f:.2} Hz.\n"),
        };
    }
    if d.discrepancies.iter().any(|x| x.dimension == crate::LOAD_LEVEL && x.significant)
        && let (Some((x, _, _)), Some((m, sd))) =
            (d.observed.drive.as_ref().and_then(crate::signals::pressure_level), d.reference.level)
    {
        let _ = writeln!(
            s,
            "The pressure's level over steady running is {:.1} kPa, against the baseline runs' {:.1} ± {:.1} kPa: \
             the bars' load follows what they carry, each billet by its mass.\n",
            x / 1e3,
            m / 1e3,
            sd / 1e3
        );
    }
    if let (Some(m), Some(mean)) = (&d.repose_model.0, repose_mean(&d.observed.repose_deg)) {
        let o = &d.observed.repose_deg;
        let _ = writeln!(
            s,
            "The billets' angle of repose measured beside the trial is {mean:.2}° (mean of {} repeats), against \
             {:.2}° ± {:.2}° for the baseline's billets (the surrogate's repose model, one test's spread {:.2}°).\n",
            o.len(),
            m.angle_deg,
            m.angle_se_deg,
            m.sd_deg
        );
    }
    let h = crate::signals::hall_stats(&d.observed);
    if !h.stalls.is_empty() {
        let _ = writeln!(
            s,
            "The chain stalled {} time(s) in {:.0} s of running (held still for a moment by the bed, then \
             surging), against {:.2} a minute in the baseline runs (the surrogate's bed does not jam; the DEM's \
             does now and then, shaken or not: `tools/box-ripple`).\n",
            h.stalls.len(),
            h.span_s,
            60.0 * d.reference.stall_rate_per_s
        );
    }
    let _ = writeln!(s, "## 2. Which cause\n");
    let _ = writeln!(s, "| mechanism | variant | score (ΔBIC) | parameters |\n|---|---|---|---|");
    for c in &d.candidates {
        let _ = writeln!(s, "| `{}` | {} | {:.1} | {} |", c.mechanism, c.variant, c.score, fmt_params(c));
    }
    if !d.not_calibrated.is_empty() {
        let _ = writeln!(s, "\nNot fitted (no calibrated effect in the surrogate): {}.", d.not_calibrated.join(", "));
    }
    let _ = writeln!(s);
    for r in &d.rejected {
        let _ = writeln!(
            s,
            "Set aside: `{}` ({}, ΔBIC {:.1}) fits the counts as well, but under it {} stays significant.\n",
            r.mechanism,
            r.variant,
            r.score,
            r.left.iter().map(|x| format!("`{x}`")).collect::<Vec<_>>().join(", ")
        );
    }
    match (d.verdict, &d.cause) {
        (Verdict::CauseFound, Some(c)) => {
            let _ = writeln!(
                s,
                "The cause is **`{}`** ({}), {}. It beats the runner-up the data do not contradict by {:.1} in \
                 ΔBIC and leaves no significant discrepancy (residual tests below).\n",
                c.mechanism,
                c.variant,
                fmt_params(c),
                d.candidates
                    .iter()
                    .filter(|r| r.mechanism != c.mechanism && !d.rejected.iter().any(|x| x.mechanism == r.mechanism))
                    .map(|r| r.score - c.score)
                    .next()
                    .unwrap_or(f64::INFINITY)
            );
        }
        (Verdict::Ambiguous, Some(c)) => {
            let a = d.alternative.as_ref().expect("ambiguous has an alternative");
            let _ = writeln!(
                s,
                "**Ambiguous**: `{}` ({}) and `{}` ({}) fit within ΔBIC {:.1}. What would separate them: {}.\n",
                c.mechanism,
                fmt_params(c),
                a.mechanism,
                fmt_params(a),
                a.score - c.score,
                separating_data(c.mechanism, a.mechanism)
            );
        }
        (Verdict::UnexplainedDiscrepancy, best) => {
            let _ = writeln!(
                s,
                "**Unexplained discrepancy** along {}: no catalogue mechanism explains it{}.\n",
                d.unexplained.iter().map(|x| format!("`{x}`")).collect::<Vec<_>>().join(", "),
                best.as_ref()
                    .map_or(String::new(), |b| format!(" (the best, `{}`, leaves it significant)", b.mechanism))
            );
        }
        _ => {
            let _ = writeln!(s, "No dimension differs significantly from the baseline.\n");
        }
    }
    if !d.residual.is_empty() {
        let _ = writeln!(s, "Under the fitted extension:\n\n| dimension | p-value | significant |\n|---|---|---|");
        for x in &d.residual {
            let _ = writeln!(
                s,
                "| `{}` | {:.3e} | {} |",
                x.dimension,
                x.p_value,
                if x.significant { "**yes**" } else { "no" }
            );
        }
        let _ = writeln!(s);
    }
    if let (Some(g), Some(_)) = (&d.gain, &d.cause) {
        let _ = writeln!(
            s,
            "## 3. The extension\n\n`extension.toml` (pass it to `fill`, `sweep` or `twin` with `--overlay`).\n"
        );
        let _ = writeln!(
            s,
            "## 4. The gain (fitted on one half of the trial, scored on the other, both ways)\n\n| metric | baseline | extended |\n|---|---|---|\n| {} | {:.4} | {:.4} |\n| held-out Sq abs. error | {:.4} | {:.4} |\n",
            g.metric, g.baseline, g.extended, g.sq_abs_error_baseline, g.sq_abs_error_extended
        );
    }
    if !plots.is_empty() {
        let _ = writeln!(s, "## Plots\n");
        for p in plots {
            let _ = writeln!(s, "![{p}]({p})\n");
        }
    }
    s
}

/// Plots of the fill dimensions and the drive and sensor signals; returns the file names written.
pub fn write_plots(d: &Diagnosis, dir: &Path) -> Result<Vec<String>, canetwin_plot::PlotError> {
    let mut out = Vec::new();
    let o = &d.observed;
    let (pb, pe) = (&d.probabilities.0, &d.probabilities.1);
    let named = d.cause.as_ref().map_or("extended", |c| c.mechanism);
    let mut chart =
        |name: &str, title: &str, xl: &str, groups: usize, f: &dyn Fn(usize, &crate::data::Bar) -> usize| {
            let gb = group_means(&o.bars, pb, f, groups);
            let ge = group_means(&o.bars, pe, f, groups);
            let mut c = Chart::new(title, xl, "mean billets per bar");
            c.series.push(Series::new(
                "measured",
                SeriesKind::Bars,
                gb.iter().enumerate().map(|(i, g)| (i as f64, g.0)).collect(),
            ));
            c.series.push(Series::new(
                "baseline",
                SeriesKind::LinePoints,
                gb.iter().enumerate().map(|(i, g)| (i as f64, g.1)).collect(),
            ));
            if d.cause.is_some() {
                c.series.push(Series::new(
                    named,
                    SeriesKind::LinePoints,
                    ge.iter().enumerate().map(|(i, g)| (i as f64, g.1)).collect(),
                ));
            }
            write_svg(&c, &dir.join(name))?;
            out.push(name.to_string());
            Ok::<(), canetwin_plot::PlotError>(())
        };
    let n = o.bars.len().max(1);
    chart("bar_index.svg", "Counts per rake bar", "bar index", o.rake_bars.max(1) as usize, &|_, b| {
        b.bar_index as usize
    })?;
    chart("time.svg", "Counts along the trial", "time bin (equal bars)", TIME_BINS, &|i, _| i * TIME_BINS / n)?;
    let z = o.teeth.max(2) as usize;
    chart("sprocket_phase.svg", "Counts against the drive wheel's phase", "wheel phase (tooth)", z, &|_, b| {
        ((b.wheel_phase * z as f64) as usize).min(z - 1)
    })?;
    let h = crate::signals::hall_stats(o);
    if !h.ratios.is_empty() {
        let mut c = Chart::new("Hall intervals over the local median", "time (s)", "interval ratio");
        c.series.push(Series::new("measured", SeriesKind::Points, h.ratios.clone()));
        write_svg(&c, &dir.join("hall_intervals.svg"))?;
        out.push("hall_intervals.svg".into());
    }
    if let Some(dr) = &o.drive {
        let s = Spectrum::welch(&dr.pressure_pa, dr.dt_s);
        if !s.power.is_empty() {
            let mut c = Chart::new("Pressure: power over the local floor", "frequency (Hz)", "ratio");
            c.series.push(Series::new(
                "measured",
                SeriesKind::Line,
                s.freqs_hz.iter().copied().zip(s.ratios()).collect(),
            ));
            if let Some(r) = &d.reference.spectrum {
                let pts = r.freqs_hz.iter().zip(&r.mean_ln).map(|(f, l)| (*f, l.exp())).collect();
                c.series.push(Series::new("baseline runs (geometric mean)", SeriesKind::Line, pts));
            }
            write_svg(&c, &dir.join("drive_spectrum.svg"))?;
            out.push("drive_spectrum.svg".into());
        }
    }
    Ok(out)
}
