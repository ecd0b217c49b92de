//! Condition tables (`spec/trial-format.md`): published results given only as Sq per condition, as the paper's
//! physical Sq at 97°, 117° and 127°. Three numbers cannot separate many causes, so (`spec/diagnosis.md`):
//! compare on Sq only; treat each measured Sq as a binomial rate over an assumed number of bars equal to what
//! the simulation counts at that angle; fit each fill-related candidate's one parameter; select by ΔBIC; and
//! judge the gain by leave-one-angle-out error (fit on the other angles, predict the left-out one).

use crate::candidates::BOX_NOMINAL_HZ;
use crate::{AMBIGUOUS_BIC, DiagnoseError, Discrepancy, FAMILY_ALPHA, STRONG_BIC, Verdict};
use canetwin_meter::extensions::{
    BilletShape, BoxVibration, ChainVibration, DefectiveRakeBar, Extensions, G, MaterialParameters,
};
use canetwin_trial::ConditionRow;
use serde::Serialize;

/// What a simulator gives for one angle and extension: Sq (fraction, the mean of the runs') and bars counted per run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SimSq {
    /// Sq: the mean of the runs' Sq (fraction).
    pub sq: f64,
    /// Mean bars counted per run.
    pub bars_per_run: f64,
}

/// One measured condition with the baseline's prediction.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AngleRow {
    /// Chain angle (degrees).
    pub angle_deg: f64,
    /// Measured Sq (fraction).
    pub sq_measured: f64,
    /// Bars assumed behind the measured rate (the simulation's count at this angle × the repeats).
    pub bars_assumed: f64,
    /// The baseline's Sq.
    pub sq_baseline: f64,
    /// Another source's Sq at this angle (the paper's EDEM), where the table has it.
    pub sq_other: Option<f64>,
}

/// A candidate fitted to the table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TableCandidate {
    /// Catalogue name.
    pub mechanism: &'static str,
    /// Variant (which parameter).
    pub variant: &'static str,
    /// Parameter name and fitted value.
    pub parameter: (&'static str, f64),
    /// ΔBIC against the baseline (negative is better).
    pub score: f64,
    /// Sq per angle at the fitted value.
    pub sq: Vec<f64>,
    /// Sq per angle predicted with the parameter fitted on the other angles.
    pub sq_left_out: Vec<f64>,
    /// Parameter fitted without each angle.
    pub parameter_left_out: Vec<f64>,
    /// RMSE of `sq_left_out` against the measured Sq (fraction).
    pub loao_rmse: f64,
}

/// The diagnosis of a condition table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TableDiagnosis {
    /// The verdict.
    pub verdict: Verdict,
    /// The source diagnosed.
    pub source: String,
    /// The other source compared beside it, if any.
    pub other_source: Option<String>,
    /// Per angle.
    pub rows: Vec<AngleRow>,
    /// The `conditions` test of the baseline.
    pub discrepancy: Discrepancy,
    /// Candidates, best first.
    pub candidates: Vec<TableCandidate>,
    /// The baseline's RMSE (fraction); with nothing fitted it is also its leave-one-angle-out RMSE.
    pub baseline_rmse: f64,
    /// The other source's RMSE against the measured Sq.
    pub other_rmse: Option<f64>,
    /// Runs per angle and evaluation.
    pub runs: usize,
    /// The fidelity that simulated.
    pub fidelity: String,
}

/// A one-parameter family of extensions: name, variant, parameter, range, builder.
pub struct Family {
    /// Catalogue name.
    pub mechanism: &'static str,
    /// Variant.
    pub variant: &'static str,
    /// Parameter.
    pub parameter: &'static str,
    /// Grid the parameter is evaluated on.
    pub grid: Vec<f64>,
    /// The parameter's value that leaves the baseline unchanged (evaluated as the baseline itself).
    pub neutral: f64,
    /// The extension at a parameter value.
    pub make: fn(f64) -> Extensions,
}

/// The fill-related candidates of the catalogue as one-parameter families (what an Sq table can fit).
pub fn families(bar_height_m: f64, length_m: f64) -> Vec<Family> {
    let lin = |a: f64, b: f64, n: usize| (0..n).map(|i| a + (b - a) * i as f64 / (n - 1) as f64).collect::<Vec<_>>();
    let _ = bar_height_m;
    vec![
        Family {
            mechanism: "chain_vibration",
            variant: "rig_vibration_20hz",
            parameter: "acceleration_g",
            grid: lin(0.0, 6.0, 7),
            neutral: 0.0,
            make: |g| Extensions {
                chain_vibration: Some(ChainVibration {
                    chordal_action: false,
                    amplitude_m: g * G / (std::f64::consts::TAU * BOX_NOMINAL_HZ).powi(2),
                    frequency_hz: BOX_NOMINAL_HZ,
                }),
                ..Default::default()
            },
        },
        Family {
            mechanism: "box_vibration",
            variant: "base_excitation_20hz",
            parameter: "acceleration_g",
            grid: lin(0.0, 6.0, 7),
            neutral: 0.0,
            make: |g| Extensions {
                box_vibration: Some(BoxVibration {
                    amplitude_m: g * G / (std::f64::consts::TAU * BOX_NOMINAL_HZ).powi(2),
                    frequency_hz: BOX_NOMINAL_HZ,
                }),
                ..Default::default()
            },
        },
        Family {
            mechanism: "defective_rake_bar",
            variant: "bar_0",
            parameter: "height_loss_m",
            grid: lin(0.0, 0.03, 7),
            neutral: 0.0,
            make: |h| Extensions {
                defective_rake_bar: Some(DefectiveRakeBar { bar_index: 0, height_loss_m: h }),
                ..Default::default()
            },
        },
        Family {
            mechanism: "billet_shape",
            variant: "length",
            parameter: "length_m",
            grid: lin(length_m - 0.015, length_m + 0.03, 7),
            neutral: length_m,
            make: |l| Extensions {
                billet_shape: Some(BilletShape { length_m: l, ..Default::default() }),
                ..Default::default()
            },
        },
        Family {
            mechanism: "billet_shape",
            variant: "bent_15deg",
            parameter: "bent_fraction",
            grid: lin(0.0, 1.0, 6),
            neutral: 0.0,
            make: |f| Extensions {
                billet_shape: Some(BilletShape { bent_fraction: f, bend_deg: 15.0, ..Default::default() }),
                ..Default::default()
            },
        },
        Family {
            mechanism: "material_parameters",
            variant: "billet_billet_friction",
            parameter: "billet_billet_friction_factor",
            grid: vec![0.4, 0.6, 0.8, 1.0, 1.3, 1.7, 2.2],
            neutral: 1.0,
            make: |x| Extensions {
                material_parameters: Some(MaterialParameters {
                    billet_billet_friction_factor: x,
                    ..Default::default()
                }),
                ..Default::default()
            },
        },
        Family {
            mechanism: "material_parameters",
            variant: "billet_steel_friction",
            parameter: "billet_steel_friction_factor",
            grid: vec![0.4, 0.6, 0.8, 1.0, 1.3, 1.7, 2.2],
            neutral: 1.0,
            make: |x| Extensions {
                material_parameters: Some(MaterialParameters { billet_steel_friction_factor: x, ..Default::default() }),
                ..Default::default()
            },
        },
        Family {
            mechanism: "material_parameters",
            variant: "rolling_friction",
            parameter: "rolling_friction_factor",
            grid: vec![0.3, 0.5, 0.75, 1.0, 1.5, 2.2, 3.0],
            neutral: 1.0,
            make: |x| Extensions {
                material_parameters: Some(MaterialParameters { rolling_friction_factor: x, ..Default::default() }),
                ..Default::default()
            },
        },
    ]
}

/// The families the DEM evaluates for a condition table (each DEM point is three seeded runs per angle, so
/// the grids are short): the billet length, the two friction coefficients, and the two vibrations, each
/// from neutral to well past the size the catalogue's ranges give (the chain's vibration to 7 g: the paper's data
/// put its best fit at the 4-g end of a shorter grid).
pub fn dem_families(length_m: f64) -> Vec<Family> {
    let all = families(0.0, length_m);
    let pick = |variant: &str, grid: Vec<f64>| {
        let f = all.iter().find(|f| f.variant == variant).expect("a family of `families`");
        Family {
            mechanism: f.mechanism,
            variant: f.variant,
            parameter: f.parameter,
            grid,
            neutral: f.neutral,
            make: f.make,
        }
    };
    vec![
        pick("length", vec![length_m, length_m + 0.01, length_m + 0.02]),
        pick("billet_steel_friction", vec![1.0, 1.4, 2.0]),
        pick("billet_billet_friction", vec![1.0, 1.4, 2.0]),
        pick("rig_vibration_20hz", vec![0.0, 1.5, 4.0, 7.0]),
        pick("base_excitation_20hz", vec![0.0, 1.5, 4.0]),
    ]
}

/// Binomial log-likelihood of measured rates `q` over `n` bars under model rates `p`.
fn binom_ll(q: &[f64], n: &[f64], p: &[f64]) -> f64 {
    q.iter()
        .zip(n)
        .zip(p)
        .map(|((q, n), p)| {
            let p = p.clamp(1e-6, 1.0 - 1e-6);
            n * (q * p.ln() + (1.0 - q) * (1.0 - p).ln())
        })
        .sum()
}

/// Sq at parameter `x` by piecewise-linear interpolation of the grid values.
fn interp(grid: &[f64], values: &[f64], x: f64) -> f64 {
    let i = grid.partition_point(|g| *g <= x).clamp(1, grid.len() - 1);
    let (a, b) = (grid[i - 1], grid[i]);
    let w = ((x - a) / (b - a)).clamp(0.0, 1.0);
    values[i - 1] + w * (values[i] - values[i - 1])
}

/// The parameter maximising the binomial likelihood on the angles `keep`, searched on a fine subdivision of
/// the grid.
fn fit(grid: &[f64], sq: &[Vec<f64>], q: &[f64], n: &[f64], keep: &[usize]) -> (f64, f64) {
    let (lo, hi) = (grid[0], grid[grid.len() - 1]);
    let mut best = (grid[0], f64::NEG_INFINITY);
    for i in 0..=400 {
        let x = lo + (hi - lo) * i as f64 / 400.0;
        let p: Vec<f64> = keep.iter().map(|&a| interp(grid, &sq[a], x)).collect();
        let qq: Vec<f64> = keep.iter().map(|&a| q[a]).collect();
        let nn: Vec<f64> = keep.iter().map(|&a| n[a]).collect();
        let ll = binom_ll(&qq, &nn, &p);
        if ll > best.1 {
            best = (x, ll);
        }
    }
    best
}

fn rmse(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len().max(1) as f64).sqrt()
}

/// Diagnoses the rows of the table's first source (the measured data) with `simulate` (angle, extension) →
/// Sq; a second source (the paper's EDEM) is reported beside it. `repeats` scale the assumed bars.
pub fn diagnose_table(
    table: &[ConditionRow],
    families: &[Family],
    runs: usize,
    fidelity: &str,
    simulate: &mut dyn FnMut(f64, &Extensions) -> Result<SimSq, DiagnoseError>,
    progress: &mut dyn FnMut(&str),
) -> Result<TableDiagnosis, DiagnoseError> {
    let source = table
        .first()
        .map(|r| r.source.clone())
        .ok_or_else(|| DiagnoseError::Data("the condition table has no rows".into()))?;
    let measured: Vec<&ConditionRow> = table.iter().filter(|r| r.source == source && r.sq.is_some()).collect();
    if measured.len() < 2 {
        return Err(DiagnoseError::Data(format!(
            "source `{source}` has {} rows with an Sq; the table diagnosis needs at least 2 angles",
            measured.len()
        )));
    }
    for (k, a) in measured.iter().enumerate() {
        if let Some(b) = measured[..k].iter().find(|b| b.angle_deg == a.angle_deg) {
            return Err(DiagnoseError::Data(format!(
                "source `{source}` has two rows with an Sq at {}° (Sq {} and {}); the leave-one-angle-out \
                 diagnosis needs one row per angle (pool repeats into one row with their `repeats`)",
                a.angle_deg,
                b.sq.unwrap_or(f64::NAN),
                a.sq.unwrap_or(f64::NAN)
            )));
        }
    }
    let other_source = table.iter().find(|r| r.source != source && r.sq.is_some()).map(|r| r.source.clone());
    let angles: Vec<f64> = measured.iter().map(|r| r.angle_deg).collect();
    let q: Vec<f64> = measured.iter().map(|r| r.sq.unwrap_or(0.0)).collect();
    progress("baseline");
    let mut base = Vec::new();
    for &a in &angles {
        base.push(simulate(a, &Extensions::default())?);
    }
    // Assumed bars: what the simulation counts at that angle, times the table's repeats (1 if not given),
    // unless the table states its bars.
    let n: Vec<f64> = measured
        .iter()
        .zip(&base)
        .map(|(r, b)| r.bars.map_or(b.bars_per_run * f64::from(r.repeats.unwrap_or(1).max(1)), f64::from))
        .collect();
    let p0: Vec<f64> = base.iter().map(|b| b.sq).collect();
    let x2: f64 = q.iter().zip(&p0).zip(&n).map(|((q, p), n)| (q - p).powi(2) / (p * (1.0 - p) / n).max(1e-12)).sum();
    let discrepancy = Discrepancy::new("conditions", x2, angles.len() as u32, FAMILY_ALPHA);
    let ll0 = binom_ll(&q, &n, &p0);
    let ln_n = n.iter().sum::<f64>().max(2.0).ln();
    let mut candidates = Vec::new();
    for fam in families {
        progress(&format!("{} ({})", fam.mechanism, fam.variant));
        let mut sq = vec![vec![0.0; fam.grid.len()]; angles.len()];
        for (g, &x) in fam.grid.iter().enumerate() {
            let ext = if (x - fam.neutral).abs() < 1e-12 { Extensions::default() } else { (fam.make)(x) };
            for (a, &ang) in angles.iter().enumerate() {
                sq[a][g] = simulate(ang, &ext)?.sq;
            }
        }
        let all: Vec<usize> = (0..angles.len()).collect();
        let (x, ll) = fit(&fam.grid, &sq, &q, &n, &all);
        let mut left = Vec::new();
        let mut xs = Vec::new();
        for a in 0..angles.len() {
            let keep: Vec<usize> = all.iter().copied().filter(|&b| b != a).collect();
            let (xa, _) = fit(&fam.grid, &sq, &q, &n, &keep);
            xs.push(xa);
            left.push(interp(&fam.grid, &sq[a], xa));
        }
        candidates.push(TableCandidate {
            mechanism: fam.mechanism,
            variant: fam.variant,
            parameter: (fam.parameter, x),
            score: -2.0 * (ll - ll0).max(0.0) + ln_n,
            sq: (0..angles.len()).map(|a| interp(&fam.grid, &sq[a], x)).collect(),
            loao_rmse: rmse(&left, &q),
            sq_left_out: left,
            parameter_left_out: xs,
        });
    }
    candidates.sort_by(|a, b| a.score.total_cmp(&b.score));
    // One entry per mechanism for the verdict (its best variant).
    let mut seen = Vec::new();
    let distinct: Vec<&TableCandidate> = candidates
        .iter()
        .filter(|c| {
            let new = !seen.contains(&c.mechanism);
            seen.push(c.mechanism);
            new
        })
        .collect();
    let verdict = if !discrepancy.significant {
        Verdict::NoSignificantDiscrepancy
    } else {
        match (distinct.first(), distinct.get(1)) {
            (Some(b), _) if b.score >= STRONG_BIC => Verdict::UnexplainedDiscrepancy,
            (Some(b), Some(s)) if s.score - b.score < AMBIGUOUS_BIC => Verdict::Ambiguous,
            (Some(_), _) => Verdict::CauseFound,
            _ => Verdict::UnexplainedDiscrepancy,
        }
    };
    let other: Option<Vec<f64>> = other_source.as_ref().map(|s| {
        angles
            .iter()
            .map(|a| {
                table
                    .iter()
                    .find(|r| &r.source == s && (r.angle_deg - a).abs() < 1e-9)
                    .and_then(|r| r.sq)
                    .unwrap_or(f64::NAN)
            })
            .collect()
    });
    let rows = angles
        .iter()
        .enumerate()
        .map(|(i, &a)| AngleRow {
            angle_deg: a,
            sq_measured: q[i],
            bars_assumed: n[i],
            sq_baseline: p0[i],
            sq_other: other.as_ref().map(|o| o[i]).filter(|x| x.is_finite()),
        })
        .collect();
    Ok(TableDiagnosis {
        verdict,
        source,
        other_rmse: other.as_ref().map(|o| rmse(o, &q)),
        other_source,
        rows,
        discrepancy,
        candidates,
        baseline_rmse: rmse(&p0, &q),
        runs,
        fidelity: fidelity.into(),
    })
}
