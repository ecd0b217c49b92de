//! Wheel-speed estimators fed with the timer captures of the Hall edges (`spec/drive.md`, "Hall sensor").
//!
//! N magnets on the wheel give N rising edges per revolution; each edge is a 32-bit capture of a free-running
//! timer at f Hz that wraps, so every interval is computed with `wrapping_sub` (valid for intervals under
//! 2^31 ticks, 35 min at 1 MHz; the timeouts end any longer gap first). The ECU calls
//! [`SpeedEstimator::on_edge`] for each capture of a control period, oldest first, then
//! [`SpeedEstimator::update`] once with the timer value at the end of the period.
//!
//! | method | speed from | resolution | lag |
//! |---|---|---|---|
//! | [`TMethod`] | the last period between edges, `60 f / (N Δticks)` | [`t_method_resolution_rpm`]: `n² N / (60 f)` | one edge period |
//! | [`MMethod`] | edges counted over a window `T_w`, `60 m / (N T_w)` | [`m_method_resolution_rpm`]: `60 / (N T_w)` | `T_w / 2` |
//! | [`MtMethod`] | m edges and the exact time between the first and last of a window | ≈ T-method / (m−1) | the window |
//! | [`Robust`] | T-method periods, judged against a prediction; optionally averaged over a revolution | T-method | one edge period (one revolution averaged) |
//!
//! Magnet spacing error (magnets not exactly 360°/N apart) modulates every single period by the spacing error;
//! only an average over whole revolutions cancels it exactly ([`RobustConfig::average_revolution`]); the
//! M-method only sees it as a shift of the count by at most one edge, the M/T method averages it down over its
//! window.

/// Most magnets an estimator supports; it sizes the fixed period buffer of [`Robust`].
pub const MAX_MAGNETS: usize = 64;

/// Most control periods an [`MMethod`] window holds (10.24 s at 10 ms).
pub const MAX_WINDOW_PERIODS: usize = 1024;

/// Default number of magnets on the wheel.
pub const DEFAULT_MAGNETS: u32 = 12;

/// Default capture-timer frequency in Hz (1 MHz).
pub const DEFAULT_TIMER_HZ: u32 = 1_000_000;

/// Default timeout to zero in s: no edge for this long reads 0 rpm (at 12 magnets: speeds under
/// 60 / (12 · 0.5) = 10 rpm read 0 between edges).
pub const DEFAULT_TIMEOUT_S: f64 = 0.5;

/// A wheel-speed estimator fed with capture ticks.
pub trait SpeedEstimator {
    /// One Hall rising edge captured at `tick` (timer ticks, wrapping); called oldest first.
    fn on_edge(&mut self, tick: u32);
    /// End of a control period at timer value `now` (ticks), after the period's edges: the wheel speed in rpm.
    fn update(&mut self, now: u32) -> f64;
    /// Forget everything (speed 0, no edge seen).
    fn reset(&mut self);
    /// `count` edges happened after the last [`SpeedEstimator::on_edge`] but were not captured (more than 16 in
    /// one control period). The default ignores them.
    fn on_lost_edges(&mut self, count: u32) {
        let _ = count;
    }
    /// Running count of edges discarded as spurious or repaired as missing (wrapping). 0 for the plain methods.
    fn rejected_edges(&self) -> u32 {
        0
    }
    /// Whether the last [`SpeedEstimator::update`] was lowered by the silence since the last edge: the value is
    /// then an upper bound on the speed, not a measurement (a controller should not integrate on it).
    fn bounded_by_silence(&self) -> bool {
        false
    }
}

/// Quantisation step of the T-method in rpm at `rpm` for `magnets` and a timer of `timer_hz` (Hz):
/// one tick on a period of `60 f / (n N)` ticks is a relative error `n N / (60 f)`, so `Δn = n² N / (60 f)`.
pub fn t_method_resolution_rpm(rpm: f64, magnets: u32, timer_hz: u32) -> f64 {
    rpm * rpm * f64::from(magnets) / (60.0 * f64::from(timer_hz))
}

/// Quantisation step of the M-method in rpm for `magnets` and a window of `window_s` (s): one edge more or
/// less in the window, `Δn = 60 / (N T_w)` (10 rpm for 12 magnets and 0.5 s).
pub fn m_method_resolution_rpm(magnets: u32, window_s: f64) -> f64 {
    60.0 / (f64::from(magnets) * window_s)
}

/// Wheel speed in rpm of one edge period of `ticks` timer ticks.
fn rpm_from_ticks(ticks: f64, magnets: u32, timer_hz: u32) -> f64 {
    60.0 * f64::from(timer_hz) / (f64::from(magnets) * ticks)
}

/// Ticks from `last` to `now`; 0 if `now` reads before `last` (an edge captured after the timer was read).
fn elapsed(now: u32, last: u32) -> u32 {
    let d = now.wrapping_sub(last);
    if d > u32::MAX / 2 { 0 } else { d }
}

/// A duration of `s` seconds in ticks of a `hz` timer, at least 1 and at most 2^31 − 1.
fn ticks_of(s: f64, hz: u32) -> u32 {
    (s * f64::from(hz)).clamp(1.0, f64::from(u32::MAX / 2)) as u32
}

/// `min(rpm, k · 60 f / (N · elapsed))`: between edges a wheel that has been silent longer than k of its last
/// periods cannot be faster than the speed the silence implies, so a stopping wheel reads decelerating, not
/// frozen. Not applied after lost edges (elapsed 0), which prove the wheel moved since the last capture.
fn bound_by_silence(rpm: f64, elapsed_ticks: u32, periods_allowed: f64, magnets: u32, timer_hz: u32) -> f64 {
    if elapsed_ticks == 0 {
        rpm
    } else {
        rpm.min(periods_allowed * rpm_from_ticks(f64::from(elapsed_ticks), magnets, timer_hz))
    }
}

/// Configuration of the [`TMethod`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TMethodConfig {
    /// Magnets on the wheel, edges per revolution (default 12).
    pub magnets: u32,
    /// Capture-timer frequency in Hz (default 1 MHz).
    pub timer_hz: u32,
    /// No edge for this long (s) reads 0 rpm (default 0.5 s).
    pub timeout_s: f64,
}

impl Default for TMethodConfig {
    fn default() -> Self {
        Self { magnets: DEFAULT_MAGNETS, timer_hz: DEFAULT_TIMER_HZ, timeout_s: DEFAULT_TIMEOUT_S }
    }
}

/// T-method: the speed of the last period between two edges, `60 f / (N Δticks)`; 0 after the timeout, and
/// bounded by the speed the time since the last edge implies once that exceeds the last period.
#[derive(Clone, Debug)]
pub struct TMethod {
    cfg: TMethodConfig,
    /// Tick of the last edge, if any since the reset.
    last: Option<u32>,
    /// Whether `last` is the edge just before the next one (false after lost edges).
    anchored: bool,
    /// Last period in ticks (0 = none yet).
    period: u32,
    bounded: bool,
}

impl TMethod {
    /// A T-method estimator with `cfg`.
    pub fn new(cfg: TMethodConfig) -> Self {
        Self { cfg, last: None, anchored: false, period: 0, bounded: false }
    }
    /// Its configuration.
    pub fn config(&self) -> &TMethodConfig {
        &self.cfg
    }
}

impl SpeedEstimator for TMethod {
    fn on_edge(&mut self, tick: u32) {
        if let (Some(last), true) = (self.last, self.anchored) {
            let p = tick.wrapping_sub(last);
            if p == 0 || p > u32::MAX / 2 {
                return; // same tick or out of order: not a period
            }
            self.period = p;
        }
        self.last = Some(tick);
        self.anchored = true;
    }

    fn update(&mut self, now: u32) -> f64 {
        self.bounded = false;
        let Some(last) = self.last else { return 0.0 };
        let e = elapsed(now, last);
        if e > ticks_of(self.cfg.timeout_s, self.cfg.timer_hz) {
            self.reset();
            return 0.0;
        }
        if self.period == 0 {
            return 0.0;
        }
        let rpm = rpm_from_ticks(f64::from(self.period), self.cfg.magnets, self.cfg.timer_hz);
        // After lost edges the wheel is known to be moving: the time since the last capture is no silence.
        let e = if self.anchored { e } else { 0 };
        let bounded = bound_by_silence(rpm, e, 1.0, self.cfg.magnets, self.cfg.timer_hz);
        self.bounded = bounded < rpm;
        bounded
    }

    fn reset(&mut self) {
        *self = Self::new(self.cfg);
    }

    fn on_lost_edges(&mut self, count: u32) {
        if count > 0 {
            self.anchored = false;
        }
    }

    fn bounded_by_silence(&self) -> bool {
        self.bounded
    }
}

/// Configuration of the [`MMethod`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MMethodConfig {
    /// Magnets on the wheel, edges per revolution (default 12).
    pub magnets: u32,
    /// Counting window in s (default 0.5 s: at 90 rpm and 12 magnets a 10 ms window sees 0 or 1 edges).
    pub window_s: f64,
    /// Control period in s by which the window advances (default 0.01 s).
    pub period_s: f64,
}

impl Default for MMethodConfig {
    fn default() -> Self {
        Self { magnets: DEFAULT_MAGNETS, window_s: 0.5, period_s: 0.01 }
    }
}

/// M-method: edges counted over a sliding window of whole control periods, `60 m / (N T_w)`. It needs no timer
/// (the captures are only counted) and reads 0 by itself once a window passes without edges.
#[derive(Clone, Debug)]
pub struct MMethod {
    cfg: MMethodConfig,
    counts: [u16; MAX_WINDOW_PERIODS],
    head: usize,
    sum: u32,
    pending: u32,
}

impl MMethod {
    /// An M-method estimator with `cfg`.
    pub fn new(cfg: MMethodConfig) -> Self {
        Self { cfg, counts: [0; MAX_WINDOW_PERIODS], head: 0, sum: 0, pending: 0 }
    }
    /// Its configuration.
    pub fn config(&self) -> &MMethodConfig {
        &self.cfg
    }
    /// Control periods in the window: `round(window_s / period_s)`, within 1..=[`MAX_WINDOW_PERIODS`].
    pub fn window_periods(&self) -> usize {
        let n = libm::round(self.cfg.window_s / self.cfg.period_s);
        if n.is_finite() { (n as usize).clamp(1, MAX_WINDOW_PERIODS) } else { 1 }
    }
}

impl SpeedEstimator for MMethod {
    fn on_edge(&mut self, _tick: u32) {
        self.pending = self.pending.saturating_add(1);
    }

    fn update(&mut self, _now: u32) -> f64 {
        let n = self.window_periods();
        let slot = &mut self.counts[self.head % n];
        self.sum -= u32::from(*slot);
        *slot = self.pending.min(u32::from(u16::MAX)) as u16;
        self.sum += u32::from(*slot);
        self.pending = 0;
        self.head = (self.head + 1) % n;
        60.0 * f64::from(self.sum) / (f64::from(self.cfg.magnets) * n as f64 * self.cfg.period_s)
    }

    fn reset(&mut self) {
        *self = Self::new(self.cfg);
    }

    fn on_lost_edges(&mut self, count: u32) {
        self.pending = self.pending.saturating_add(count);
    }
}

/// Configuration of the [`MtMethod`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MtMethodConfig {
    /// Magnets on the wheel, edges per revolution (default 12).
    pub magnets: u32,
    /// Capture-timer frequency in Hz (default 1 MHz).
    pub timer_hz: u32,
    /// Shortest time between the first and last edge of a window, in s (default 0.1 s: about two edge
    /// periods at 90 rpm; one revolution, 60/n s, averages the spacing error out almost entirely).
    pub min_window_s: f64,
    /// No edge for this long (s) reads 0 rpm (default 0.5 s).
    pub timeout_s: f64,
}

impl Default for MtMethodConfig {
    fn default() -> Self {
        Self { magnets: DEFAULT_MAGNETS, timer_hz: DEFAULT_TIMER_HZ, min_window_s: 0.1, timeout_s: DEFAULT_TIMEOUT_S }
    }
}

/// M/T method: a window closes at the first control period at which at least `min_window_s` separate its first
/// and last edge; it counts m edges and the exact ticks Δ between the first and the last, `60 (m−1) f / (N Δ)`,
/// and the last edge opens the next window. 0 after the timeout; bounded by the silence like the T-method.
#[derive(Clone, Debug)]
pub struct MtMethod {
    cfg: MtMethodConfig,
    first: u32,
    last: Option<u32>,
    /// Edges in the window up to and including `last`.
    m: u32,
    /// Lost edges since `last`, counted in when the next captured edge closes the gap.
    lost: u32,
    estimate: f64,
    bounded: bool,
}

impl MtMethod {
    /// An M/T estimator with `cfg`.
    pub fn new(cfg: MtMethodConfig) -> Self {
        Self { cfg, first: 0, last: None, m: 0, lost: 0, estimate: 0.0, bounded: false }
    }
    /// Its configuration.
    pub fn config(&self) -> &MtMethodConfig {
        &self.cfg
    }
}

impl SpeedEstimator for MtMethod {
    fn on_edge(&mut self, tick: u32) {
        match self.last {
            None => {
                self.first = tick;
                self.m = 1;
            }
            Some(last) if tick.wrapping_sub(last) == 0 || tick.wrapping_sub(last) > u32::MAX / 2 => return,
            Some(_) => self.m += 1 + core::mem::take(&mut self.lost),
        }
        self.last = Some(tick);
    }

    fn update(&mut self, now: u32) -> f64 {
        self.bounded = false;
        let Some(last) = self.last else { return 0.0 };
        let e = elapsed(now, last);
        if e > ticks_of(self.cfg.timeout_s, self.cfg.timer_hz) {
            self.reset();
            return 0.0;
        }
        let span = last.wrapping_sub(self.first);
        if self.m >= 2 && span >= ticks_of(self.cfg.min_window_s, self.cfg.timer_hz) {
            self.estimate =
                rpm_from_ticks(f64::from(span) / f64::from(self.m - 1), self.cfg.magnets, self.cfg.timer_hz);
            self.first = last;
            self.m = 1;
        }
        let e = if self.lost == 0 { e } else { 0 }; // edges were lost after `last`: the wheel moves
        let bounded = bound_by_silence(self.estimate, e, 1.0, self.cfg.magnets, self.cfg.timer_hz);
        self.bounded = bounded < self.estimate;
        bounded
    }

    fn reset(&mut self) {
        *self = Self::new(self.cfg);
    }

    fn on_lost_edges(&mut self, count: u32) {
        if self.last.is_some() {
            self.lost = self.lost.saturating_add(count);
        }
    }

    fn bounded_by_silence(&self) -> bool {
        self.bounded
    }
}

/// Configuration of the [`Robust`] estimator. The bands are ratios of a new period to the predicted one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobustConfig {
    /// Magnets on the wheel, edges per revolution (default 12, at most [`MAX_MAGNETS`]).
    pub magnets: u32,
    /// Capture-timer frequency in Hz (default 1 MHz).
    pub timer_hz: u32,
    /// No edge for this long (s) reads 0 rpm and forgets the history (default 0.5 s).
    pub timeout_s: f64,
    /// A period under this fraction of the prediction is a spurious (double) edge: discarded, and the interval
    /// merged into the next period (default 0.4).
    pub spurious_below: f64,
    /// Lower end of the missing-edge band (default 1.6): a period in `[missing_from, missing_to]` × prediction
    /// is taken as two periods of half its length.
    pub missing_from: f64,
    /// Upper end of the missing-edge band (default 2.4). Longer periods are accepted as a real slow-down; the
    /// silence bound allows this many periods before it lowers the estimate.
    pub missing_to: f64,
    /// After this many consecutive rejections the next period is accepted as it is and the history restarts
    /// from it (re-synchronisation; default 3).
    pub resync_after: u32,
    /// Report the mean over the last N periods (one revolution, N = magnets) instead of the last period:
    /// cancels magnet spacing error exactly, at the price of a lag of half a revolution (default true).
    pub average_revolution: bool,
}

impl Default for RobustConfig {
    fn default() -> Self {
        Self {
            magnets: DEFAULT_MAGNETS,
            timer_hz: DEFAULT_TIMER_HZ,
            timeout_s: DEFAULT_TIMEOUT_S,
            spurious_below: 0.4,
            missing_from: 1.6,
            missing_to: 2.4,
            resync_after: 3,
            average_revolution: true,
        }
    }
}

/// Largest change of the period from one edge to the next that the prediction extrapolates (×1.5 or ÷1.5):
/// a real deceleration 90 → 30 rpm in 1 s changes it by under ×1.4 per edge; the limit keeps a single odd
/// period from throwing the prediction far off.
const TREND_LIMIT: f64 = 1.5;

/// What [`Robust`] made of a new period.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Verdict {
    Accept,
    Missing,
    Spurious,
}

/// Robust T-method: each new period is judged against the period predicted from the last one and its rate of
/// change (`p_last · clamp(p_last / p_prev, 1/1.5, 1.5)`):
/// - under [`RobustConfig::spurious_below`] × prediction: a spurious edge, discarded (the next edge is timed
///   from the edge before it, which merges the two pieces);
/// - within [[`RobustConfig::missing_from`], [`RobustConfig::missing_to`]] × prediction: a missing edge, the
///   period counts as two of half its length;
/// - otherwise accepted: a real deceleration grows the periods gradually, and the prediction follows the trend.
///
/// The first two periods after a reset or a re-synchronisation are accepted unjudged. After
/// [`RobustConfig::resync_after`] consecutive rejections the next period is accepted as it is. Between edges
/// the estimate is bounded by `missing_to · 60 f / (N · elapsed)` (the silence a missing edge can explain).
#[derive(Clone, Debug)]
pub struct Robust {
    cfg: RobustConfig,
    last: Option<u32>,
    anchored: bool,
    /// Ring of the last accepted periods in ticks (0 = empty slot); `head` is the next slot.
    periods: [u32; MAX_MAGNETS],
    head: usize,
    p_last: f64,
    p_prev: f64,
    /// Accepted periods since the last reset or re-synchronisation (saturating).
    accepted: u32,
    consecutive: u32,
    rejected: u32,
    bounded: bool,
}

impl Robust {
    /// A robust estimator with `cfg` (magnets clamped to 1..=[`MAX_MAGNETS`]).
    pub fn new(mut cfg: RobustConfig) -> Self {
        cfg.magnets = cfg.magnets.clamp(1, MAX_MAGNETS as u32);
        Self {
            cfg,
            last: None,
            anchored: false,
            periods: [0; MAX_MAGNETS],
            head: 0,
            p_last: 0.0,
            p_prev: 0.0,
            accepted: 0,
            consecutive: 0,
            rejected: 0,
            bounded: false,
        }
    }

    /// Its configuration.
    pub fn config(&self) -> &RobustConfig {
        &self.cfg
    }

    /// The period in ticks expected next, once two periods are known.
    pub fn predicted_period_ticks(&self) -> Option<f64> {
        (self.accepted >= 2).then(|| self.p_last * (self.p_last / self.p_prev).clamp(1.0 / TREND_LIMIT, TREND_LIMIT))
    }

    fn push(&mut self, p: u32) {
        self.periods[self.head] = p;
        self.head = (self.head + 1) % self.cfg.magnets as usize;
        self.p_prev = self.p_last;
        self.p_last = f64::from(p);
        self.accepted = self.accepted.saturating_add(1);
    }

    /// Forget the period history, keep the edge anchor and the rejection counter.
    fn clear_history(&mut self) {
        self.periods = [0; MAX_MAGNETS];
        self.head = 0;
        self.p_last = 0.0;
        self.p_prev = 0.0;
        self.accepted = 0;
        self.consecutive = 0;
    }

    fn judge(&self, p: u32) -> Verdict {
        let Some(pred) = self.predicted_period_ticks() else { return Verdict::Accept };
        let r = f64::from(p) / pred;
        if r < self.cfg.spurious_below {
            Verdict::Spurious
        } else if (self.cfg.missing_from..=self.cfg.missing_to).contains(&r) {
            Verdict::Missing
        } else {
            Verdict::Accept
        }
    }
}

impl SpeedEstimator for Robust {
    fn on_edge(&mut self, tick: u32) {
        let (Some(last), true) = (self.last, self.anchored) else {
            self.last = Some(tick);
            self.anchored = true;
            return;
        };
        let p = tick.wrapping_sub(last);
        if p == 0 || p > u32::MAX / 2 {
            return; // same tick or out of order: not a period
        }
        let verdict = self.judge(p);
        if verdict != Verdict::Accept && self.consecutive >= self.cfg.resync_after {
            self.clear_history();
            self.push(p);
            self.last = Some(tick);
            return;
        }
        match verdict {
            Verdict::Accept => {
                self.consecutive = 0;
                self.push(p);
                self.last = Some(tick);
            }
            Verdict::Missing => {
                self.consecutive += 1;
                self.rejected = self.rejected.wrapping_add(1);
                self.push(p / 2);
                self.push(p - p / 2);
                self.last = Some(tick);
            }
            Verdict::Spurious => {
                self.consecutive += 1;
                self.rejected = self.rejected.wrapping_add(1);
            }
        }
    }

    fn update(&mut self, now: u32) -> f64 {
        self.bounded = false;
        let Some(last) = self.last else { return 0.0 };
        let e = elapsed(now, last);
        if e > ticks_of(self.cfg.timeout_s, self.cfg.timer_hz) {
            let rejected = self.rejected;
            self.reset();
            self.rejected = rejected;
            return 0.0;
        }
        if self.accepted == 0 {
            return 0.0;
        }
        let (n, f) = (self.cfg.magnets, self.cfg.timer_hz);
        let rpm = if self.cfg.average_revolution {
            let used = (self.accepted as usize).min(n as usize);
            let sum: u64 = self.periods[..n as usize].iter().map(|&p| u64::from(p)).sum();
            rpm_from_ticks(sum as f64 / used as f64, n, f)
        } else {
            rpm_from_ticks(self.p_last, n, f)
        };
        let bounded = bound_by_silence(rpm, if self.anchored { e } else { 0 }, self.cfg.missing_to, n, f);
        self.bounded = bounded < rpm;
        bounded
    }

    fn reset(&mut self) {
        *self = Self::new(self.cfg);
    }

    fn on_lost_edges(&mut self, count: u32) {
        if count > 0 {
            self.anchored = false;
        }
    }

    fn rejected_edges(&self) -> u32 {
        self.rejected
    }

    fn bounded_by_silence(&self) -> bool {
        self.bounded
    }
}

/// Which estimator a [`crate::builtin::BuiltinController`] uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum EstimatorKind {
    /// [`TMethod`].
    T,
    /// [`MMethod`].
    M,
    /// [`MtMethod`].
    Mt,
    /// [`Robust`] (the default).
    #[default]
    Robust,
}

impl EstimatorKind {
    /// The estimator of this kind with its default configuration for `magnets`, a `timer_hz` (Hz) timer and a
    /// control period of `period_s` (s).
    pub fn build(self, magnets: u32, timer_hz: u32, period_s: f64) -> AnyEstimator {
        match self {
            Self::T => AnyEstimator::T(TMethod::new(TMethodConfig { magnets, timer_hz, ..Default::default() })),
            Self::M => AnyEstimator::M(MMethod::new(MMethodConfig { magnets, period_s, ..Default::default() })),
            Self::Mt => AnyEstimator::Mt(MtMethod::new(MtMethodConfig { magnets, timer_hz, ..Default::default() })),
            Self::Robust => AnyEstimator::Robust(Robust::new(RobustConfig { magnets, timer_hz, ..Default::default() })),
        }
    }
}

/// One of the estimators of this module, chosen at run time (no allocation, no trait object). It is as large as
/// the M-method's window buffer (about 2 KiB) whichever it holds.
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant, reason = "no heap on the ECU: the largest variant is held in place")]
pub enum AnyEstimator {
    /// A [`TMethod`].
    T(TMethod),
    /// An [`MMethod`].
    M(MMethod),
    /// An [`MtMethod`].
    Mt(MtMethod),
    /// A [`Robust`] estimator.
    Robust(Robust),
}

impl AnyEstimator {
    fn inner(&mut self) -> &mut dyn SpeedEstimator {
        match self {
            Self::T(e) => e,
            Self::M(e) => e,
            Self::Mt(e) => e,
            Self::Robust(e) => e,
        }
    }

    /// The capture-timer frequency in Hz it assumes (`None` for the M-method, which only counts).
    pub fn timer_hz(&self) -> Option<u32> {
        match self {
            Self::T(e) => Some(e.cfg.timer_hz),
            Self::M(_) => None,
            Self::Mt(e) => Some(e.cfg.timer_hz),
            Self::Robust(e) => Some(e.cfg.timer_hz),
        }
    }

    /// Switch to a timer of `timer_hz` (Hz); resets the estimator if that changes it.
    pub fn set_timer_hz(&mut self, timer_hz: u32) {
        if self.timer_hz().is_some_and(|hz| hz != timer_hz) {
            match self {
                Self::T(e) => e.cfg.timer_hz = timer_hz,
                Self::M(_) => {}
                Self::Mt(e) => e.cfg.timer_hz = timer_hz,
                Self::Robust(e) => e.cfg.timer_hz = timer_hz,
            }
            self.reset();
        }
    }
}

impl SpeedEstimator for AnyEstimator {
    fn on_edge(&mut self, tick: u32) {
        self.inner().on_edge(tick);
    }
    fn update(&mut self, now: u32) -> f64 {
        self.inner().update(now)
    }
    fn reset(&mut self) {
        self.inner().reset();
    }
    fn on_lost_edges(&mut self, count: u32) {
        self.inner().on_lost_edges(count);
    }
    fn rejected_edges(&self) -> u32 {
        match self {
            Self::Robust(e) => e.rejected_edges(),
            _ => 0,
        }
    }
    fn bounded_by_silence(&self) -> bool {
        match self {
            Self::T(e) => e.bounded_by_silence(),
            Self::M(e) => e.bounded_by_silence(),
            Self::Mt(e) => e.bounded_by_silence(),
            Self::Robust(e) => e.bounded_by_silence(),
        }
    }
}
