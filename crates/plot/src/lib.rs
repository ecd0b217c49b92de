//! Small plotting library of canetwin, built on [`plotters`].
//!
//! It draws two kinds of figures:
//!
//! * [`Chart`]: x–y charts made of [`Series`], each drawn as a line, markers, a staircase or vertical bars
//!   ([`SeriesKind`]), optionally with symmetric vertical error bars;
//! * [`Quiver`]: arrow plots of a 2-D vector field (for example particle velocities).
//!
//! Charts are written as SVG ([`write_svg`], [`write_quiver_svg`]) or PNG ([`write_png`], [`write_quiver_png`]).
//!
//! # Fonts
//!
//! Text is laid out (and, in PNGs, rasterised) with DejaVu Sans, embedded in the library and registered with
//! plotters' `ab_glyph` font table on first use. No system font, fontconfig or font-kit is involved, so rendering
//! works on a bare machine. SVG files name the `sans-serif` family, so a viewer shows them in its own sans-serif
//! font. The font's licence is in `assets/LICENSE-DejaVu.txt` in this crate.
//!
//! # Axis ranges
//!
//! An axis without an explicit range spans the data's extent plus a 5 % margin on each side. The extent covers
//! every finite point, the ends of error bars, the edges of bars and, for bar series, `y = 0`. Constant data
//! (a single point, or all values equal) is widened around the value; an axis without any data is `0..1`.
//! Data outside the ranges is clipped at the plot's edges.
//!
//! # Files
//!
//! Every `write_*` function renders in memory first, then writes a temporary file in the destination's directory
//! and renames it over the destination, so a reader never sees a half-written file and a failed render leaves
//! any previous file in place. The destination directory must exist.
//!
//! # Example
//!
//! ```no_run
//! use canetwin_plot::{Chart, Series, SeriesKind, write_png, write_svg};
//! use std::path::Path;
//!
//! let mut chart = Chart::new("Discharge", "time (s)", "mass flow (kg/s)");
//! chart.series.push(Series::new("simulation", SeriesKind::Line, vec![(0.0, 0.0), (1.0, 2.5), (2.0, 2.4)]));
//! chart.series.push(
//!     Series::new("measured", SeriesKind::Points, vec![(0.5, 1.2), (1.5, 2.6)]).with_y_err(vec![0.2, 0.3]),
//! );
//! write_svg(&chart, Path::new("discharge.svg"))?;
//! write_png(&chart, Path::new("discharge.png"))?;
//! # Ok::<(), canetwin_plot::PlotError>(())
//! ```

use std::ffi::OsString;
use std::fmt::Display;
use std::fs::{self, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

use image::ImageEncoder;
use image::codecs::png::PngEncoder;
use plotters::chart::SeriesAnno;
use plotters::coord::Shift;
use plotters::coord::ranged1d::Ranged;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;

/// Smallest accepted image width and height, in pixels: below this the axes, labels and title do not fit.
pub const MIN_SIZE: u32 = 100;
/// Largest accepted image width and height, in pixels (a PNG of this size already needs 800 MB of memory).
pub const MAX_SIZE: u32 = 16_384;

/// Default image width, in pixels, used by [`Chart::new`], [`Quiver::new`] and the `Default` impls.
pub const DEFAULT_WIDTH: u32 = 800;
/// Default image height, in pixels, used by [`Chart::new`], [`Quiver::new`] and the `Default` impls.
pub const DEFAULT_HEIGHT: u32 = 600;

/// The embedded font (DejaVu Sans 2.37, Bitstream Vera licence; see `assets/LICENSE-DejaVu.txt`).
static FONT_TTF: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
/// Family name the embedded font is registered under, and that every text style of this crate asks for.
const FONT_FAMILY: &str = "sans-serif";

/// Font sizes, in pixels.
const TITLE_FONT_SIZE: f64 = 26.0;
const AXIS_DESC_FONT_SIZE: f64 = 19.0;
const TICK_FONT_SIZE: f64 = 16.0;
const LEGEND_FONT_SIZE: f64 = 17.0;

/// Most tick labels per axis.
const N_TICKS: usize = 11;
/// Height of the x label area (tick labels and axis label), in pixels.
const X_LABEL_AREA: u32 = 56;

/// Half-width of error-bar caps, in pixels.
const CAP_HALF_WIDTH: i32 = 4;
/// Radius of point markers, in pixels.
const MARKER_RADIUS: i32 = 3;
/// Fraction of the smallest x gap between neighbouring bars that a bar covers.
const BAR_FILL: f64 = 0.8;
/// Bar width, as a fraction of the x range, for a bar series with a single distinct x.
const LONE_BAR_FRACTION: f64 = 0.1;
/// Margin added on each side of the data extent, as a fraction of the extent.
const MARGIN: f64 = 0.05;

/// Default series colours (matplotlib's "tab10" palette), used in order for series without a colour.
const PALETTE: [(u8, u8, u8); 10] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
];

/// How a [`Series`] is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum SeriesKind {
    /// Straight segments joining the points in the order given.
    #[default]
    Line,
    /// A filled circular marker at each point.
    Points,
    /// Segments joining the points, with a marker at each point.
    LinePoints,
    /// A staircase: each value holds from its x up to the next point's x, where the line jumps vertically
    /// (a "post" step, as for piecewise-constant signals sampled at the left edge). Points are joined in the
    /// order given, so they should be sorted by x.
    Step,
    /// A vertical bar from `y = 0` to each point's y, centred on its x. Bars are 80 % as wide as the smallest gap
    /// between distinct x values of the series (10 % of the x range for a single bar). Bar series sharing x values
    /// overlap; offset their x values to place them side by side.
    Bars,
}

/// One data series of a [`Chart`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    /// Legend text; an empty label keeps the series out of the legend.
    pub label: String,
    /// How the series is drawn.
    pub kind: SeriesKind,
    /// Data points `(x, y)`. Points with a NaN or infinite coordinate are skipped.
    pub points: Vec<(f64, f64)>,
    /// Symmetric vertical error bars: `y_err[i]` is the half-length of the bar at `points[i]`, so the bar spans
    /// `y - y_err[i] ..= y + y_err[i]`. Must have the same length as `points`; non-finite entries draw no bar,
    /// and the sign is ignored.
    pub y_err: Option<Vec<f64>>,
    /// Colour as `(red, green, blue)`; `None` takes the next colour of the default palette.
    pub color: Option<(u8, u8, u8)>,
}

impl Series {
    /// A series without error bars, in a palette colour.
    pub fn new(label: impl Into<String>, kind: SeriesKind, points: Vec<(f64, f64)>) -> Self {
        Self { label: label.into(), kind, points, y_err: None, color: None }
    }

    /// Sets the symmetric vertical error bars (one half-length per point; see [`Series::y_err`]).
    #[must_use]
    pub fn with_y_err(mut self, y_err: Vec<f64>) -> Self {
        self.y_err = Some(y_err);
        self
    }

    /// Sets the colour, as `(red, green, blue)`.
    #[must_use]
    pub fn with_color(mut self, color: (u8, u8, u8)) -> Self {
        self.color = Some(color);
        self
    }
}

/// An x–y chart: axes with labels, a title, any number of [`Series`] and, when any series has a label, a legend.
#[derive(Debug, Clone, PartialEq)]
pub struct Chart {
    /// Title above the plot; empty for none.
    pub title: String,
    /// Label of the x axis.
    pub x_label: String,
    /// Label of the y axis.
    pub y_label: String,
    /// Series, drawn in order (later ones on top).
    pub series: Vec<Series>,
    /// x axis range `(min, max)`, with `min <= max`; `None` fits the data (see the [crate docs](crate)).
    pub x_range: Option<(f64, f64)>,
    /// y axis range `(min, max)`, with `min <= max`; `None` fits the data (see the [crate docs](crate)).
    pub y_range: Option<(f64, f64)>,
    /// Image width in pixels, between [`MIN_SIZE`] and [`MAX_SIZE`].
    pub width: u32,
    /// Image height in pixels, between [`MIN_SIZE`] and [`MAX_SIZE`].
    pub height: u32,
}

impl Chart {
    /// An empty chart of [`DEFAULT_WIDTH`] × [`DEFAULT_HEIGHT`] pixels with automatic ranges.
    pub fn new(title: impl Into<String>, x_label: impl Into<String>, y_label: impl Into<String>) -> Self {
        Self { title: title.into(), x_label: x_label.into(), y_label: y_label.into(), ..Self::default() }
    }
}

impl Default for Chart {
    fn default() -> Self {
        Self {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            series: Vec::new(),
            x_range: None,
            y_range: None,
            width: DEFAULT_WIDTH,
            height: DEFAULT_HEIGHT,
        }
    }
}

/// A quiver (arrow) plot of a 2-D vector field, such as particle velocities in a plane.
///
/// Arrows are drawn in data units: each goes from its origin to `origin + vector`, so scale the vectors
/// beforehand (for example by a time step or a "metres per m/s" factor). Arrow heads are sized in pixels, so
/// they look the same whatever the axis ranges. Arrows are clipped at the plot's edges; a zero-length arrow is
/// drawn as a dot.
#[derive(Debug, Clone, PartialEq)]
pub struct Quiver {
    /// Title above the plot; empty for none.
    pub title: String,
    /// Label of the x axis.
    pub x_label: String,
    /// Label of the y axis.
    pub y_label: String,
    /// Arrows as `(origin, vector)`, both `(x, y)` in data units. Arrows with a non-finite coordinate are skipped.
    pub arrows: Vec<((f64, f64), (f64, f64))>,
    /// x axis range `(min, max)`, with `min <= max`.
    pub x_range: (f64, f64),
    /// y axis range `(min, max)`, with `min <= max`.
    pub y_range: (f64, f64),
    /// Image width in pixels, between [`MIN_SIZE`] and [`MAX_SIZE`].
    pub width: u32,
    /// Image height in pixels, between [`MIN_SIZE`] and [`MAX_SIZE`].
    pub height: u32,
}

impl Quiver {
    /// An empty quiver plot of [`DEFAULT_WIDTH`] × [`DEFAULT_HEIGHT`] pixels over the given ranges.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
        x_range: (f64, f64),
        y_range: (f64, f64),
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            arrows: Vec::new(),
            x_range,
            y_range,
            width: DEFAULT_WIDTH,
            height: DEFAULT_HEIGHT,
        }
    }
}

impl Default for Quiver {
    /// An empty quiver plot over `0..1` × `0..1`.
    fn default() -> Self {
        Self::new("", "", "", (0.0, 1.0), (0.0, 1.0))
    }
}

/// Why a plot could not be written. Every variant names the destination file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// The chart itself is invalid: bad size, bad range, or error bars that do not match the points.
    #[error("invalid plot {}: {message}", path.display())]
    Invalid {
        /// Destination file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// plotters failed to draw the chart, or the PNG encoder failed.
    #[error("failed to render plot {}: {message}", path.display())]
    Render {
        /// Destination file.
        path: PathBuf,
        /// The drawing library's error.
        message: String,
    },
    /// The file could not be written (missing directory, permissions, full disk, ...).
    #[error("failed to write plot {}: {cause}", path.display())]
    Io {
        /// Destination file.
        path: PathBuf,
        /// The I/O error (in the message, so not also the error's `source()`).
        cause: io::Error,
    },
}

impl PlotError {
    /// The destination file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            Self::Invalid { path, .. } | Self::Render { path, .. } | Self::Io { path, .. } => path,
        }
    }
}

/// Writes `chart` as an SVG file at `path` (atomically; see the [crate docs](crate)).
pub fn write_svg(chart: &Chart, path: &Path) -> Result<(), PlotError> {
    let plan = ChartPlan::new(chart).map_err(|e| e.at(path))?;
    let svg = render_svg(chart.width, chart.height, |root| draw_chart(root, chart, &plan)).map_err(|e| e.at(path))?;
    write_file(path, svg.as_bytes())
}

/// Writes `chart` as a PNG file (8-bit RGB) at `path` (atomically; see the [crate docs](crate)).
pub fn write_png(chart: &Chart, path: &Path) -> Result<(), PlotError> {
    let plan = ChartPlan::new(chart).map_err(|e| e.at(path))?;
    let png = render_png(chart.width, chart.height, |root| draw_chart(root, chart, &plan)).map_err(|e| e.at(path))?;
    write_file(path, &png)
}

/// Writes `charts` stacked top to bottom in one SVG file at `path` (atomically): panels of one figure that
/// share the time axis, each with its own y axis. The figure is as wide as the widest chart and as high as
/// all together; each chart keeps its own title, labels and ranges.
pub fn write_stack_svg(charts: &[Chart], path: &Path) -> Result<(), PlotError> {
    let (w, h, plans) = stack_plan(charts).map_err(|e| e.at(path))?;
    let svg = render_svg(w, h, |root| draw_stack(root, charts, &plans)).map_err(|e| e.at(path))?;
    write_file(path, svg.as_bytes())
}

/// Writes `charts` stacked top to bottom in one PNG file at `path` (atomically); see [`write_stack_svg`].
pub fn write_stack_png(charts: &[Chart], path: &Path) -> Result<(), PlotError> {
    let (w, h, plans) = stack_plan(charts).map_err(|e| e.at(path))?;
    let png = render_png(w, h, |root| draw_stack(root, charts, &plans)).map_err(|e| e.at(path))?;
    write_file(path, &png)
}

fn stack_plan(charts: &[Chart]) -> Result<(u32, u32, Vec<ChartPlan>), Fail> {
    if charts.is_empty() {
        return Err(Fail::Invalid("a stack needs at least one chart".into()));
    }
    let plans = charts.iter().map(ChartPlan::new).collect::<Result<Vec<_>, _>>()?;
    let w = charts.iter().map(|c| c.width).max().unwrap_or(0);
    let h = charts.iter().map(|c| c.height).fold(0u32, u32::saturating_add);
    Ok((w, h, plans))
}

fn draw_stack<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    charts: &[Chart],
    plans: &[ChartPlan],
) -> Result<(), Fail> {
    let mut rest = root.clone();
    for (k, (c, p)) in charts.iter().zip(plans).enumerate() {
        if k + 1 == charts.len() {
            draw_chart(&rest, c, p)?;
        } else {
            let (top, bottom) = rest.split_vertically(c.height);
            draw_chart(&top, c, p)?;
            rest = bottom;
        }
    }
    Ok(())
}

/// Writes the quiver plot `q` as an SVG file at `path` (atomically; see the [crate docs](crate)).
pub fn write_quiver_svg(q: &Quiver, path: &Path) -> Result<(), PlotError> {
    let rect = quiver_ranges(q).map_err(|e| e.at(path))?;
    let svg = render_svg(q.width, q.height, |root| draw_quiver(root, q, rect)).map_err(|e| e.at(path))?;
    write_file(path, svg.as_bytes())
}

/// Writes the quiver plot `q` as a PNG file (8-bit RGB) at `path` (atomically; see the [crate docs](crate)).
pub fn write_quiver_png(q: &Quiver, path: &Path) -> Result<(), PlotError> {
    let rect = quiver_ranges(q).map_err(|e| e.at(path))?;
    let png = render_png(q.width, q.height, |root| draw_quiver(root, q, rect)).map_err(|e| e.at(path))?;
    write_file(path, &png)
}

// ---------------------------------------------------------------------------------------------------------------
// Errors before a path is attached.

/// An error of the rendering stage, before the destination path is attached.
#[derive(Debug)]
enum Fail {
    Invalid(String),
    Render(String),
}

impl Fail {
    fn at(self, path: &Path) -> PlotError {
        let path = path.to_path_buf();
        match self {
            Self::Invalid(message) => PlotError::Invalid { path, message },
            Self::Render(message) => PlotError::Render { path, message },
        }
    }
}

/// Maps a plotters (or encoder) error to [`Fail::Render`].
fn render_err<E: Display>(err: E) -> Fail {
    Fail::Render(err.to_string())
}

// ---------------------------------------------------------------------------------------------------------------
// Backends and output.

/// Registers the embedded font with plotters, once per process.
fn ensure_font() -> Result<(), Fail> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok =
        *REGISTERED.get_or_init(|| plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT_TTF).is_ok());
    if ok { Ok(()) } else { Err(Fail::Render("the embedded font could not be parsed".into())) }
}

fn check_size(width: u32, height: u32) -> Result<(), Fail> {
    for (name, v) in [("width", width), ("height", height)] {
        if !(MIN_SIZE..=MAX_SIZE).contains(&v) {
            return Err(Fail::Invalid(format!("{name} {v} px is outside {MIN_SIZE}..={MAX_SIZE} px")));
        }
    }
    Ok(())
}

/// Renders with `draw` on an SVG backend and returns the document.
fn render_svg(
    width: u32,
    height: u32,
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), Fail>,
) -> Result<String, Fail> {
    check_size(width, height)?;
    ensure_font()?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        draw(&root)?;
        root.present().map_err(render_err)?;
    }
    Ok(svg)
}

/// Renders with `draw` on an in-memory RGB bitmap and returns it encoded as PNG.
fn render_png(
    width: u32,
    height: u32,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), Fail>,
) -> Result<Vec<u8>, Fail> {
    check_size(width, height)?;
    ensure_font()?;
    let mut rgb = vec![0u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        draw(&root)?;
        root.present().map_err(render_err)?;
    }
    let mut png = Vec::new();
    PngEncoder::new(&mut png).write_image(&rgb, width, height, image::ColorType::Rgb8).map_err(render_err)?;
    Ok(png)
}

/// Writes `bytes` to `path` through a temporary file in the same directory, renamed over `path`.
fn write_file(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    write_atomic(path, bytes).map_err(|source| PlotError::Io { path: path.to_path_buf(), cause: source })
}

fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let file_name =
        path.file_name().ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "the path names no file"))?;
    let dir = match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    };
    // Hidden, unique per process and call, and ending in `.tmp`.
    let mut tmp_name = OsString::from(".");
    tmp_name.push(file_name);
    tmp_name.push(format!(".{}-{}.tmp", std::process::id(), COUNTER.fetch_add(1, Ordering::Relaxed)));
    let tmp = dir.join(tmp_name);
    let result = write_then_rename(&tmp, path, bytes);
    if result.is_err() {
        // Best effort: the temporary file may not even exist.
        let _ = fs::remove_file(&tmp);
    }
    result
}

fn write_then_rename(tmp: &Path, path: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut file = OpenOptions::new().write(true).create_new(true).open(tmp)?;
    file.write_all(bytes)?;
    file.sync_all()?;
    drop(file);
    fs::rename(tmp, path)
}

// ---------------------------------------------------------------------------------------------------------------
// Ranges and geometry.

/// A closed 1-D interval accumulated from finite values; empty until a value is added.
#[derive(Debug, Clone, Copy)]
struct Extent {
    lo: f64,
    hi: f64,
}

impl Extent {
    const EMPTY: Self = Self { lo: f64::INFINITY, hi: f64::NEG_INFINITY };

    fn add(&mut self, v: f64) {
        if v.is_finite() {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
    }

    fn is_empty(&self) -> bool {
        self.lo > self.hi
    }
}

/// Widens a degenerate interval `v..v` to a non-empty one around `v`.
fn widen(v: f64) -> (f64, f64) {
    let pad = if v == 0.0 { 1.0 } else { (v.abs() * 0.1).max(1e-300) };
    (v - pad, v + pad)
}

/// Checks that `(lo, hi)` is a usable axis range.
fn usable(axis: &str, (lo, hi): (f64, f64)) -> Result<(f64, f64), Fail> {
    // The span must be finite too: plotters maps through `hi - lo`.
    if lo.is_finite() && hi.is_finite() && lo < hi && (hi - lo).is_finite() {
        Ok((lo, hi))
    } else {
        Err(Fail::Invalid(format!("{axis} range {lo}..{hi} cannot be plotted")))
    }
}

/// An explicit range: finite, ordered; `v..v` is widened.
fn explicit_range(axis: &str, (lo, hi): (f64, f64)) -> Result<(f64, f64), Fail> {
    if !(lo.is_finite() && hi.is_finite()) {
        return Err(Fail::Invalid(format!("{axis} range {lo}..{hi} is not finite")));
    }
    if lo > hi {
        return Err(Fail::Invalid(format!("{axis} range {lo}..{hi} has min > max")));
    }
    usable(axis, if lo == hi { widen(lo) } else { (lo, hi) })
}

/// The axis range: the explicit one if given, else the data extent with a margin.
fn axis_range(axis: &str, explicit: Option<(f64, f64)>, data: Extent) -> Result<(f64, f64), Fail> {
    if let Some(range) = explicit {
        return explicit_range(axis, range);
    }
    let range = if data.is_empty() {
        (0.0, 1.0)
    } else if data.lo == data.hi {
        widen(data.lo)
    } else {
        let margin = (data.hi - data.lo) * MARGIN;
        (data.lo - margin, data.hi + margin)
    };
    usable(axis, range)
}

/// The visible data rectangle.
#[derive(Debug, Clone, Copy)]
struct Rect {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Rect {
    fn new((x0, x1): (f64, f64), (y0, y1): (f64, f64)) -> Self {
        Self { x0, x1, y0, y1 }
    }

    fn contains(&self, (x, y): (f64, f64)) -> bool {
        (self.x0..=self.x1).contains(&x) && (self.y0..=self.y1).contains(&y)
    }

    /// Clips the segment `a`–`b` to the rectangle (Liang–Barsky). Returns the visible part, if any.
    fn clip_segment(&self, a: (f64, f64), b: (f64, f64)) -> Option<((f64, f64), (f64, f64))> {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for (p, q) in [(-dx, a.0 - self.x0), (dx, self.x1 - a.0), (-dy, a.1 - self.y0), (dy, self.y1 - a.1)] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let t = q / p;
                if p < 0.0 {
                    t0 = t0.max(t);
                } else {
                    t1 = t1.min(t);
                }
                if t0 > t1 {
                    return None;
                }
            }
        }
        let at = |t: f64| {
            if t == 0.0 {
                a
            } else if t == 1.0 {
                b
            } else {
                (a.0 + t * dx, a.1 + t * dy)
            }
        };
        Some((at(t0), at(t1)))
    }

    /// Clips a polyline to the rectangle, returning its visible pieces.
    fn clip_polyline(&self, points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
        let mut pieces = Vec::new();
        let mut current: Vec<(f64, f64)> = Vec::new();
        for w in points.windows(2) {
            match self.clip_segment(w[0], w[1]) {
                Some((a, b)) => {
                    if current.last() != Some(&a) {
                        if current.len() >= 2 {
                            pieces.push(std::mem::take(&mut current));
                        }
                        current.clear();
                        current.push(a);
                    }
                    current.push(b);
                    if b != w[1] {
                        pieces.push(std::mem::take(&mut current));
                    }
                }
                None => {
                    if current.len() >= 2 {
                        pieces.push(std::mem::take(&mut current));
                    }
                    current.clear();
                }
            }
        }
        if current.len() >= 2 {
            pieces.push(current);
        }
        if points.len() == 1 && self.contains(points[0]) {
            // A lone point still shows as a dot-sized line.
            pieces.push(vec![points[0], points[0]]);
        }
        pieces
    }

    /// Clamps a rectangle given by two corners to the visible one; `None` if they do not overlap.
    fn clip_box(&self, a: (f64, f64), b: (f64, f64)) -> Option<((f64, f64), (f64, f64))> {
        let (xa, xb) = (a.0.min(b.0).max(self.x0), a.0.max(b.0).min(self.x1));
        let (ya, yb) = (a.1.min(b.1).max(self.y0), a.1.max(b.1).min(self.y1));
        (xa <= xb && ya <= yb).then_some(((xa, ya), (xb, yb)))
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Charts.

/// A series' finite data, resolved colour and bar geometry.
struct PreparedSeries {
    /// Finite points, each with its error half-length (if any).
    points: Vec<((f64, f64), Option<f64>)>,
    color: RGBColor,
    /// Bar width from the series' own x spacing (bars only; `None` for a single distinct x).
    bar_width: Option<f64>,
}

/// Everything about a chart that is checked and computed before drawing.
struct ChartPlan {
    series: Vec<PreparedSeries>,
    x_range: (f64, f64),
    y_range: (f64, f64),
}

impl ChartPlan {
    fn new(chart: &Chart) -> Result<Self, Fail> {
        check_size(chart.width, chart.height)?;
        let mut series = Vec::with_capacity(chart.series.len());
        let mut palette = PALETTE.iter().cycle();
        let (mut xs, mut ys) = (Extent::EMPTY, Extent::EMPTY);
        for (i, s) in chart.series.iter().enumerate() {
            if let Some(err) = &s.y_err
                && err.len() != s.points.len()
            {
                return Err(Fail::Invalid(format!(
                    "series {i} ({:?}) has {} error bars for {} points",
                    s.label,
                    err.len(),
                    s.points.len()
                )));
            }
            let points: Vec<_> = s
                .points
                .iter()
                .enumerate()
                .filter(|(_, (x, y))| x.is_finite() && y.is_finite())
                .map(|(j, &p)| (p, s.y_err.as_ref().map(|e| e[j].abs()).filter(|e| e.is_finite())))
                .collect();
            let (r, g, b) = match s.color {
                Some(c) => c,
                None => *palette.next().expect("the palette cycles forever"),
            };
            let bar_width = if s.kind == SeriesKind::Bars { bar_width(&points) } else { None };
            for &((x, y), err) in &points {
                xs.add(x);
                ys.add(y);
                if let Some(e) = err {
                    ys.add(y - e);
                    ys.add(y + e);
                }
                if s.kind == SeriesKind::Bars {
                    ys.add(0.0);
                    if let Some(w) = bar_width {
                        xs.add(x - w / 2.0);
                        xs.add(x + w / 2.0);
                    }
                }
            }
            series.push(PreparedSeries { points, color: RGBColor(r, g, b), bar_width });
        }
        Ok(Self { series, x_range: axis_range("x", chart.x_range, xs)?, y_range: axis_range("y", chart.y_range, ys)? })
    }
}

/// Bar width from the smallest gap between distinct x values; `None` with fewer than two of them.
fn bar_width(points: &[((f64, f64), Option<f64>)]) -> Option<f64> {
    let mut xs: Vec<f64> = points.iter().map(|((x, _), _)| *x).collect();
    xs.sort_by(f64::total_cmp);
    xs.windows(2).map(|w| w[1] - w[0]).filter(|&gap| gap > 0.0).min_by(f64::total_cmp).map(|gap| gap * BAR_FILL)
}

type Ctx<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Fills the background and draws the title, axes, grid and axis labels.
fn draw_frame<'a, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> Result<Ctx<'a, DB>, Fail> {
    root.fill(&WHITE).map_err(render_err)?;
    let tick_style: TextStyle = (FONT_FAMILY, TICK_FONT_SIZE).into_text_style(root);
    let (x_fmt, y_fmt) = (TickFormat::new((x0, x1)), TickFormat::new((y0, y1)));
    // The y label area must hold the widest tick label, the tick marks and the rotated axis label.
    let mut widest = 0;
    for tick in y_fmt.ticks.iter().map(|t| y_fmt.format(*t)) {
        widest = widest.max(root.estimate_text_size(&tick, &tick_style).map_err(render_err)?.0);
    }
    let desc_room = if y_label.is_empty() { 0 } else { AXIS_DESC_FONT_SIZE as u32 + 12 };
    let mut builder = ChartBuilder::on(root);
    builder.margin(12).margin_right(24).x_label_area_size(X_LABEL_AREA).y_label_area_size(widest + 16 + desc_room);
    if !title.is_empty() {
        builder.caption(title, (FONT_FAMILY, TITLE_FONT_SIZE));
    }
    let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1).map_err(render_err)?;
    let (x_fmt_fn, y_fmt_fn) = (|v: &f64| x_fmt.format(*v), |v: &f64| y_fmt.format(*v));
    chart
        .configure_mesh()
        .x_labels(N_TICKS)
        .y_labels(N_TICKS)
        .x_label_formatter(&x_fmt_fn)
        .y_label_formatter(&y_fmt_fn)
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(tick_style)
        .axis_desc_style((FONT_FAMILY, AXIS_DESC_FONT_SIZE))
        .bold_line_style(RGBColor(225, 225, 225))
        .light_line_style(RGBColor(245, 245, 245))
        .draw()
        .map_err(render_err)?;
    Ok(chart)
}

/// Tick-label formatting for one axis: plain decimals with as many digits as the tick step needs, or scientific
/// notation for very large or very small magnitudes (plotters' own formatting prints `3e15` in full).
struct TickFormat {
    /// The tick values plotters will label (it computes them the same way).
    ticks: Vec<f64>,
    /// Spacing of the ticks.
    step: f64,
    /// Decimal exponent of `step`.
    step_exp: i32,
    scientific: bool,
}

impl TickFormat {
    fn new((lo, hi): (f64, f64)) -> Self {
        let ticks = RangedCoordf64::from(lo..hi).key_points(N_TICKS);
        let step = ticks.windows(2).map(|w| w[1] - w[0]).fold(f64::INFINITY, f64::min);
        let step = if step.is_finite() && step > 0.0 { step } else { hi - lo };
        let magnitude = lo.abs().max(hi.abs());
        Self {
            ticks,
            step,
            // Tick steps are 1, 2 or 5 times a power of ten; the nudge absorbs rounding in log10.
            step_exp: (step.log10() + 1e-9).floor() as i32,
            scientific: !(1e-3..1e6).contains(&magnitude),
        }
    }

    fn format(&self, v: f64) -> String {
        // Snap rounding noise at zero (e.g. 1e-17 for 0.1 + 0.2 - 0.3), which would print as "-0.0" or "1e-17".
        let v = if v.abs() < self.step * 1e-6 { 0.0 } else { v };
        if self.scientific {
            if v == 0.0 {
                return "0".into();
            }
            let exp = v.abs().log10().floor() as i32;
            let digits = (exp - self.step_exp).clamp(0, 15) as usize;
            format!("{v:.digits$e}")
        } else {
            let digits = (-self.step_exp).clamp(0, 15) as usize;
            format!("{v:.digits$}")
        }
    }
}

/// Series with more points than this are drawn with 1-px lines.
const DENSE_POINTS: usize = 500;

fn draw_chart<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, chart: &Chart, plan: &ChartPlan) -> Result<(), Fail> {
    let mut ctx = draw_frame(root, &chart.title, &chart.x_label, &chart.y_label, plan.x_range, plan.y_range)?;
    let rect = Rect::new(plan.x_range, plan.y_range);
    let mut any_label = false;
    for (s, p) in chart.series.iter().zip(&plan.series) {
        // Dense series (time histories) with 1-px lines: plotters joins thick polylines with miters, which
        // shoot far past sharp turns in noisy signals.
        let line = p.color.stroke_width(if p.points.len() > DENSE_POINTS { 1 } else { 2 });
        let fill = p.color.filled();
        let pts: Vec<(f64, f64)> = p.points.iter().map(|&(pt, _)| pt).collect();
        let anno = match s.kind {
            SeriesKind::Line => draw_lines(&mut ctx, &rect.clip_polyline(&pts), line)?,
            SeriesKind::Step => draw_lines(&mut ctx, &rect.clip_polyline(&staircase(&pts)), line)?,
            SeriesKind::Points => draw_markers(&mut ctx, &rect, &pts, fill)?,
            SeriesKind::LinePoints => {
                draw_lines(&mut ctx, &rect.clip_polyline(&pts), line)?;
                draw_markers(&mut ctx, &rect, &pts, fill)?
            }
            SeriesKind::Bars => {
                let width = p.bar_width.unwrap_or((plan.x_range.1 - plan.x_range.0) * LONE_BAR_FRACTION);
                let boxes: Vec<_> = pts
                    .iter()
                    .filter_map(|&(x, y)| rect.clip_box((x - width / 2.0, 0.0), (x + width / 2.0, y)))
                    .collect();
                let body = p.color.mix(0.65).filled();
                ctx.draw_series(boxes.iter().map(|&(a, b)| Rectangle::new([a, b], body))).map_err(render_err)?;
                ctx.draw_series(boxes.iter().map(|&(a, b)| Rectangle::new([a, b], p.color.stroke_width(1))))
                    .map_err(render_err)?
            }
        };
        if !s.label.is_empty() {
            any_label = true;
            let anno = anno.label(s.label.as_str());
            match s.kind {
                SeriesKind::Line | SeriesKind::Step => {
                    anno.legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], line));
                }
                SeriesKind::Points => {
                    anno.legend(move |(x, y)| Circle::new((x + 10, y), MARKER_RADIUS, fill));
                }
                SeriesKind::LinePoints => {
                    anno.legend(move |(x, y)| {
                        EmptyElement::at((x, y))
                            + PathElement::new(vec![(0, 0), (20, 0)], line)
                            + Circle::new((10, 0), MARKER_RADIUS, fill)
                    });
                }
                SeriesKind::Bars => {
                    let body = p.color.mix(0.65).filled();
                    anno.legend(move |(x, y)| Rectangle::new([(x + 3, y - 6), (x + 17, y + 6)], body));
                }
            }
        }
        draw_error_bars(root, &ctx, &rect, &p.points, p.color)?;
    }
    if any_label {
        ctx.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .label_font((FONT_FAMILY, LEGEND_FONT_SIZE))
            .draw()
            .map_err(render_err)?;
    }
    Ok(())
}

/// The staircase through `points`: each y holds until the next point's x.
fn staircase(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(points.len() * 2);
    for (i, &(x, y)) in points.iter().enumerate() {
        if i > 0 {
            out.push((x, points[i - 1].1));
        }
        out.push((x, y));
    }
    out
}

/// Draws polyline pieces as one series and returns its annotation (for the legend).
fn draw_lines<'c, 'a, DB: DrawingBackend>(
    ctx: &'c mut Ctx<'a, DB>,
    pieces: &[Vec<(f64, f64)>],
    style: ShapeStyle,
) -> Result<&'c mut SeriesAnno<'a, DB>, Fail> {
    ctx.draw_series(pieces.iter().map(|piece| PathElement::new(piece.clone(), style))).map_err(render_err)
}

/// Draws a marker at each visible point as one series and returns its annotation (for the legend).
fn draw_markers<'c, 'a, DB: DrawingBackend>(
    ctx: &'c mut Ctx<'a, DB>,
    rect: &Rect,
    points: &[(f64, f64)],
    style: ShapeStyle,
) -> Result<&'c mut SeriesAnno<'a, DB>, Fail> {
    ctx.draw_series(points.iter().filter(|&&p| rect.contains(p)).map(|&p| Circle::new(p, MARKER_RADIUS, style)))
        .map_err(render_err)
}

/// Draws vertical error bars, with caps of fixed pixel width at the ends that are inside the plot.
fn draw_error_bars<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    ctx: &Ctx<'_, DB>,
    rect: &Rect,
    points: &[((f64, f64), Option<f64>)],
    color: RGBColor,
) -> Result<(), Fail> {
    let style = color.stroke_width(1);
    for &((x, y), err) in points {
        let Some(e) = err else { continue };
        let (lo, hi) = ((x, y - e), (x, y + e));
        let Some((a, b)) = rect.clip_segment(lo, hi) else { continue };
        let (pa, pb) = (ctx.backend_coord(&a), ctx.backend_coord(&b));
        root.draw(&PathElement::new(vec![pa, pb], style)).map_err(render_err)?;
        for (end, p) in [(lo, pa), (hi, pb)] {
            if e > 0.0 && rect.contains(end) {
                let cap = vec![(p.0 - CAP_HALF_WIDTH, p.1), (p.0 + CAP_HALF_WIDTH, p.1)];
                root.draw(&PathElement::new(cap, style)).map_err(render_err)?;
            }
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------------------------
// Quiver plots.

/// Checks the size and ranges of a quiver plot; returns the visible data rectangle.
fn quiver_ranges(q: &Quiver) -> Result<Rect, Fail> {
    check_size(q.width, q.height)?;
    Ok(Rect::new(explicit_range("x", q.x_range)?, explicit_range("y", q.y_range)?))
}

fn draw_quiver<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, q: &Quiver, rect: Rect) -> Result<(), Fail> {
    let ctx = draw_frame(root, &q.title, &q.x_label, &q.y_label, (rect.x0, rect.x1), (rect.y0, rect.y1))?;
    let (r, g, b) = PALETTE[0];
    let color = RGBColor(r, g, b);
    let shaft = color.stroke_width(1);
    let head = color.filled();
    for &((ox, oy), (vx, vy)) in &q.arrows {
        let (origin, tip) = ((ox, oy), (ox + vx, oy + vy));
        if !(ox.is_finite() && oy.is_finite() && tip.0.is_finite() && tip.1.is_finite()) {
            continue;
        }
        let Some((a, b)) = rect.clip_segment(origin, tip) else { continue };
        let (po, pt) = (ctx.backend_coord(&origin), ctx.backend_coord(&tip));
        let (dx, dy) = (f64::from(pt.0 - po.0), f64::from(pt.1 - po.1));
        let len = dx.hypot(dy);
        if len < 1.0 {
            root.draw(&Circle::new(ctx.backend_coord(&a), 1, head)).map_err(render_err)?;
            continue;
        }
        root.draw(&PathElement::new(vec![ctx.backend_coord(&a), ctx.backend_coord(&b)], shaft)).map_err(render_err)?;
        if b == tip {
            let head_len = (len * 0.3).clamp(2.0, 8.0).min(len);
            let half_width = head_len * 0.45;
            let (ux, uy) = (dx / len, dy / len);
            let (bx, by) = (f64::from(pt.0) - ux * head_len, f64::from(pt.1) - uy * head_len);
            let px = |x: f64, y: f64| (x.round() as i32, y.round() as i32);
            let triangle = vec![
                pt,
                px(bx - uy * half_width, by + ux * half_width),
                px(bx + uy * half_width, by - ux * half_width),
            ];
            root.draw(&Polygon::new(triangle, head)).map_err(render_err)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_fit_data_with_margin() {
        let mut e = Extent::EMPTY;
        e.add(0.0);
        e.add(f64::NAN);
        e.add(10.0);
        assert_eq!(axis_range("x", None, e).unwrap(), (-0.5, 10.5));
        assert_eq!(axis_range("x", None, Extent::EMPTY).unwrap(), (0.0, 1.0));
        let mut c = Extent::EMPTY;
        c.add(2.0);
        let (lo, hi) = axis_range("x", None, c).unwrap();
        assert!(lo < 2.0 && hi > 2.0);
        assert!(axis_range("x", Some((1.0, 0.0)), e).is_err());
        assert!(axis_range("x", Some((0.0, f64::INFINITY)), e).is_err());
        let (lo, hi) = axis_range("x", Some((3.0, 3.0)), e).unwrap();
        assert!(lo < 3.0 && hi > 3.0);
    }

    #[test]
    fn segments_are_clipped() {
        let r = Rect::new((0.0, 1.0), (0.0, 1.0));
        assert_eq!(r.clip_segment((0.5, 0.5), (0.6, 0.6)), Some(((0.5, 0.5), (0.6, 0.6))));
        assert_eq!(r.clip_segment((-1.0, 0.5), (2.0, 0.5)), Some(((0.0, 0.5), (1.0, 0.5))));
        assert_eq!(r.clip_segment((-1.0, 2.0), (-0.5, 3.0)), None);
        let pieces = r.clip_polyline(&[(0.2, 0.2), (0.5, 2.0), (0.8, 0.2), (0.9, 0.3)]);
        assert_eq!(pieces.len(), 2);
        assert_eq!(pieces[1].last(), Some(&(0.9, 0.3)));
    }

    #[test]
    fn tick_labels_are_short() {
        let f = TickFormat::new((-0.05, 1.05));
        assert!((f.step - 0.1).abs() < 1e-12 && f.step_exp == -1);
        assert_eq!(f.format(0.30000000000000004), "0.3");
        assert_eq!(f.format(-1e-17), "0.0");
        let f = TickFormat::new((-1.2e15, 3.2e15));
        assert_eq!(f.format(2.5e15), "2.5e15");
        assert_eq!(f.format(-1e15), "-1.0e15");
        assert_eq!(f.format(0.0), "0");
        let f = TickFormat::new((0.0, 200.0));
        assert_eq!(f.format(40.0), "40");
        assert_eq!(TickFormat::new((0.0, 2e-4)).format(1e-4), "1.0e-4");
    }

    #[test]
    fn staircase_holds_values() {
        assert_eq!(staircase(&[(0.0, 1.0), (1.0, 2.0)]), vec![(0.0, 1.0), (1.0, 1.0), (1.0, 2.0)]);
    }

    #[test]
    fn bar_width_uses_smallest_gap() {
        let pts = [((0.0, 1.0), None), ((2.0, 1.0), None), ((3.0, 1.0), None), ((3.0, 2.0), None)];
        assert_eq!(bar_width(&pts), Some(0.8));
        assert_eq!(bar_width(&pts[..1]), None);
    }
}
