//! `canetwin analyze`: the paper's section 3.3 analyses from a run's recorded billet states
//! (`canetwin fill --record EVERY_S`): time-averaged velocity fields in a front and a side slice (the
//! circulation cells), trajectories of chosen billets, and the velocity and total force of one billet
//! over time.

use crate::output::{ensure_dir, write_json};
use anyhow::{Context, Result, bail};
use canetwin_dem::math::Real;
use canetwin_plot::{Chart, Quiver, Series, SeriesKind};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Arguments of `canetwin analyze`.
#[derive(clap::Args)]
pub struct Args {
    /// A `canetwin fill` output folder with states.csv (run it with `--record 0.02`).
    #[arg(long)]
    run: PathBuf,
    /// Billet ids to follow (comma separated); default: the four carried longest by a rake bar.
    #[arg(long, value_delimiter = ',')]
    billets: Vec<u64>,
    /// Averaging window start (s); default: the chain start.
    #[arg(long)]
    from: Option<Real>,
    /// Averaging window end (s); default: the end of the record.
    #[arg(long)]
    to: Option<Real>,
    /// Distance (m) of the front slice's mid-plane from the chain surface: a 0.05 m thick slab parallel
    /// to the upward run, seen face on (across the chain × along it).
    #[arg(long = "front-n", default_value_t = 0.05)]
    front_n: Real,
    /// Grid cell of the velocity fields (m).
    #[arg(long, default_value_t = 0.02)]
    cell: Real,
    /// Output folder; default: <run>/analysis.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// One recorded billet state.
#[derive(Clone, Copy, Debug)]
struct State {
    t: Real,
    id: u64,
    p: [Real; 3],
    v: [Real; 3],
    f: [Real; 3],
}

fn read_states(path: &Path) -> Result<Vec<State>> {
    let text = std::fs::read_to_string(path).with_context(|| {
        format!("cannot read {} (record states with `canetwin fill --record 0.02`)", path.display())
    })?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("");
    let expect = "t_s,id,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,fx_n,fy_n,fz_n";
    if header.trim() != expect {
        bail!("{}:1: header must be `{expect}`", path.display());
    }
    let mut out = Vec::new();
    for (n, line) in lines.enumerate() {
        let cols: Vec<&str> = line.split(',').collect();
        if cols.len() != 11 {
            bail!("{}:{}: expected 11 columns, found {}", path.display(), n + 2, cols.len());
        }
        let mut x = [0.0; 11];
        let column = |k: usize| expect.split(',').nth(k).unwrap_or("?");
        for (k, c) in cols.iter().enumerate() {
            x[k] = c.trim().parse::<Real>().ok().filter(|v| v.is_finite()).ok_or_else(|| {
                anyhow::anyhow!("{}:{}: column `{}`: not a finite number: `{c}`", path.display(), n + 2, column(k))
            })?;
        }
        if x[1] < 0.0 || x[1].fract() != 0.0 {
            bail!("{}:{}: column `id`: `{}` is not a billet id (a whole number >= 0)", path.display(), n + 2, cols[1]);
        }
        if let Some(prev) = out.last().map(|s: &State| s.t)
            && x[0] < prev
        {
            bail!("{}:{}: column `t_s`: time goes backwards ({} s after {prev} s)", path.display(), n + 2, x[0]);
        }
        out.push(State {
            t: x[0],
            id: x[1] as u64,
            p: [x[2], x[3], x[4]],
            v: [x[5], x[6], x[7]],
            f: [x[8], x[9], x[10]],
        });
    }
    if out.is_empty() {
        bail!("{}: no states recorded", path.display());
    }
    Ok(out)
}

fn norm(v: &[Real; 3]) -> Real {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Arrows of a 2-D field: (origin, vector), each (a, b) (m, m/s).
type Arrows = Vec<((Real, Real), (Real, Real))>;

/// Time-averaged velocity field on a grid of the plane spanned by coordinates (a, b) of billets in a slab.
fn field(
    states: &[&State],
    a: usize,
    b: usize,
    cell: Real,
    keep: impl Fn(&State) -> bool,
) -> Vec<((Real, Real), (Real, Real))> {
    let mut acc: BTreeMap<(i64, i64), (Real, Real, usize)> = BTreeMap::new();
    for s in states.iter().filter(|s| keep(s)) {
        let key = ((s.p[a] / cell).floor() as i64, (s.p[b] / cell).floor() as i64);
        let e = acc.entry(key).or_insert((0.0, 0.0, 0));
        e.0 += s.v[a];
        e.1 += s.v[b];
        e.2 += 1;
    }
    acc.into_iter()
        .filter(|(_, (_, _, n))| *n >= 3)
        .map(|((i, j), (va, vb, n))| {
            (((i as Real + 0.5) * cell, (j as Real + 0.5) * cell), (va / n as Real, vb / n as Real))
        })
        .collect()
}

/// Writes a quiver plot (SVG and PNG); arrows are scaled so that the 90th-percentile speed spans 0.9 of a
/// cell and capped at 1.5 cells (the fast billets on the chain would otherwise hide the slow bed).
/// Returns the 90th-percentile speed (m/s).
fn quiver(title: &str, xl: &str, yl: &str, f: &Arrows, cell: Real, path: &Path) -> Result<Real> {
    let mut speeds: Vec<Real> = f.iter().map(|(_, v)| v.0.hypot(v.1)).collect();
    speeds.sort_by(|a, b| a.total_cmp(b));
    let vmax = speeds.get((speeds.len() * 9) / 10).copied().unwrap_or(0.0).max(1e-9);
    let scale = 0.9 * cell / vmax;
    let cap = 1.5 * cell;
    let (mut xr, mut yr) = ((Real::INFINITY, Real::NEG_INFINITY), (Real::INFINITY, Real::NEG_INFINITY));
    for ((x, y), _) in f {
        xr = (xr.0.min(*x - cell), xr.1.max(*x + cell));
        yr = (yr.0.min(*y - cell), yr.1.max(*y + cell));
    }
    if f.is_empty() {
        (xr, yr) = ((0.0, 1.0), (0.0, 1.0));
    }
    let mut q = Quiver::new(format!("{title} (0.9 cell = {vmax:.3} m/s)"), xl, yl, xr, yr);
    q.arrows = f
        .iter()
        .map(|&(o, v)| {
            let (a, b) = (v.0 * scale, v.1 * scale);
            let l = a.hypot(b);
            let k = if l > cap { cap / l } else { 1.0 };
            (o, (a * k, b * k))
        })
        .collect();
    canetwin_plot::write_quiver_svg(&q, path)?;
    canetwin_plot::write_quiver_png(&q, &path.with_extension("png"))?;
    Ok(vmax)
}

/// Runs the verb.
pub fn run(a: Args) -> Result<()> {
    if !(a.cell.is_finite() && a.cell > 0.0) {
        bail!("--cell must be > 0 m");
    }
    if !a.front_n.is_finite() {
        bail!("--front-n must be a finite distance (m), got {}", a.front_n);
    }
    for (flag, v) in [("--from", a.from), ("--to", a.to)] {
        if v.is_some_and(|t| !t.is_finite()) {
            bail!("{flag} must be a finite time (s)");
        }
    }
    let summary: serde_json::Value = {
        let p = a.run.join("summary.json");
        let t = std::fs::read_to_string(&p)
            .with_context(|| format!("cannot read {} (is this a `canetwin fill` folder?)", p.display()))?;
        serde_json::from_str(&t).with_context(|| format!("{}: not valid JSON", p.display()))?
    };
    let chain_speed = summary["chain_speed_mps"].as_f64().unwrap_or(0.848);
    let states = read_states(&a.run.join("states.csv"))?;
    let out = a.out.clone().unwrap_or_else(|| a.run.join("analysis"));
    ensure_dir(&out)?;
    let t_end = states.last().map(|s| s.t).unwrap_or(0.0);
    let from = a.from.unwrap_or(4.0);
    let to = a.to.unwrap_or(t_end);
    let window: Vec<&State> = states.iter().filter(|s| s.t >= from && s.t <= to).collect();
    if window.is_empty() {
        bail!("no recorded states between {from} s and {to} s");
    }
    // Chain-plane coordinates: a along the upward run from the lower sprocket axis, b off its pitch line.
    let angle = summary["angle_deg"].as_f64().context("summary.json has no angle_deg")?.to_radians();
    let trial = canetwin_trial::TrialMeta::read(a.run.join("trial.toml"))?;
    let radius = trial.device.pitch_radius_m.unwrap_or(0.0902);
    let (up, nrm) = ([0.0, angle.cos(), angle.sin()], [0.0, angle.sin(), -angle.cos()]);
    let dot = |p: &[Real; 3], d: &[Real; 3]| p[0] * d[0] + p[1] * d[1] + p[2] * d[2];
    let chain_frame: Vec<State> = window
        .iter()
        .map(|s| State {
            p: [s.p[0], dot(&s.p, &up), dot(&s.p, &nrm) - radius],
            v: [s.v[0], dot(&s.v, &up), dot(&s.v, &nrm)],
            ..**s
        })
        .collect();
    let chain_refs: Vec<&State> = chain_frame.iter().collect();
    let n0 = a.front_n;
    let front = field(&chain_refs, 0, 1, a.cell, |s| (s.p[2] - n0).abs() <= 0.025);
    let side = field(&window, 1, 2, a.cell, |s| s.p[0].abs() <= 0.025);
    let vf = quiver(
        &format!("Front view, {n0:.2} ± 0.025 m off the chain, {from:.0}–{to:.0} s"),
        "x across (m)",
        "along the chain from the lower axis (m)",
        &front,
        a.cell,
        &out.join("velocity_field_front.svg"),
    )?;
    let vs = quiver(
        &format!("Side view, slice x = 0 ± 0.025 m, {from:.0}–{to:.0} s"),
        "y (m)",
        "z (m)",
        &side,
        a.cell,
        &out.join("velocity_field_side.svg"),
    )?;
    // Billets carried by a bar: samples moving within 20 % of the chain speed.
    let mut by_id: BTreeMap<u64, Vec<&State>> = BTreeMap::new();
    for s in &states {
        by_id.entry(s.id).or_default().push(s);
    }
    let carried = |v: &[&State]| v.iter().filter(|s| (norm(&s.v) - chain_speed).abs() <= 0.2 * chain_speed).count();
    let ids: Vec<u64> = if a.billets.is_empty() {
        let mut c: Vec<(usize, u64)> = by_id.iter().map(|(id, v)| (carried(v), *id)).collect();
        c.sort_by(|x, y| y.0.cmp(&x.0).then(x.1.cmp(&y.1)));
        c.into_iter().take(4).map(|x| x.1).collect()
    } else {
        for id in &a.billets {
            if !by_id.contains_key(id) {
                bail!("--billets: no billet with id {id} in the record");
            }
        }
        a.billets.clone()
    };
    let mut traj = Chart::new("Trajectories of chosen billets (side view)", "y (m)", "z (m)");
    for id in &ids {
        let pts: Vec<(Real, Real)> = by_id[id].iter().map(|s| (s.p[1], s.p[2])).collect();
        traj.series.push(Series::new(format!("billet {id}"), SeriesKind::Line, pts));
    }
    canetwin_plot::write_svg(&traj, &out.join("trajectories.svg"))?;
    canetwin_plot::write_png(&traj, &out.join("trajectories.png"))?;
    let one = ids.first().copied().context("no billet to follow")?;
    let mut vf_chart = Chart::new(
        format!("Billet {one}: speed and total force (contact + gravity)"),
        "time (s)",
        "speed (m/s), force (N)",
    );
    vf_chart.series.push(Series::new(
        "speed (m/s)",
        SeriesKind::Line,
        by_id[&one].iter().map(|s| (s.t, norm(&s.v))).collect(),
    ));
    vf_chart.series.push(Series::new(
        "total force (N)",
        SeriesKind::Line,
        by_id[&one].iter().map(|s| (s.t, norm(&s.f))).collect(),
    ));
    canetwin_plot::write_svg(&vf_chart, &out.join("billet_velocity_force.svg"))?;
    canetwin_plot::write_png(&vf_chart, &out.join("billet_velocity_force.png"))?;
    write_json(
        &out.join("analysis.json"),
        &json!({ "run": a.run.display().to_string(), "from_s": from, "to_s": to, "front_n_m": n0, "cell_m": a.cell,
                 "front_cells": front.len(), "side_cells": side.len(), "front_max_speed_mps": vf, "side_max_speed_mps": vs,
                 "billets_followed": ids, "samples": states.len() }),
    )?;
    println!(
        "analysis of {} written to {}: velocity_field_front.svg, velocity_field_side.svg, trajectories.svg, billet_velocity_force.svg",
        a.run.display(),
        out.display()
    );
    Ok(())
}
