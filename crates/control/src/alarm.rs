//! The monitor's alarm rules (`spec/bus.md`, "Monitor alarm rules") as fixed-size state machines, so that an
//! ECU and the monitor process share one implementation.
//!
//! - [`AlarmRules`] holds the rules that read the data: `miss`, `consecutive_misses`, `miss_rate`, `multiple`,
//!   `low_quality` (fed with [`AlarmRules::on_fill`], one call per counted bar) and `speed_deviation`, `no_fill`
//!   (fed with [`AlarmRules::on_drive`], one call per control period). Each call returns the alarms it fired as
//!   an [`AlarmOutputs`], a list on the stack.
//! - The transport-level kinds `stale`, `gap` and `twin_lost` are detected by whoever owns the transport; this
//!   module gives their [`AlarmKind`] numbers, a [`GapDetector`] (sequence numbers per run) and a
//!   [`StaleDetector`] (silence longer than a deadline on a clock the caller reads).
//!
//! Raised/cleared alarms fire once on entering their condition and once on leaving it, with the hysteresis of
//! [`AlarmConfig`]; event alarms fire once per bar (or per gap). Rules over "the last N bars" are judged once N
//! bars have been seen in the run, so that the first bars of a run cannot raise a rate on two or three samples.
//!
//! Simulated time is an integer in ns (the bus's `sim_time_ns`); rates are compared as `k / n` in `f64` against
//! thresholds in `f64`, so that 3 misses in 20 bars is exactly 15 % and does not raise a 15 % threshold.

use core::fmt;

/// Largest rolling window of [`AlarmConfig::window_bars`]: the window is a fixed array of this many bars.
pub const MAX_WINDOW: usize = 256;

/// `bar_index` of an alarm that no bar caused (drive rules, transport alarms).
pub const NO_BAR: u32 = u32::MAX;

/// The alarm kinds, numbered from 1 in the order of the spec's table (the `kind` of the bus's `Alarm` payload).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u32)]
pub enum AlarmKind {
    /// A bar arrived with 0 billets (event; value = the count, 0).
    Miss = 1,
    /// k bars in a row with 0 billets (raised/cleared; value = the run length).
    ConsecutiveMisses = 2,
    /// Miss rate over the last N bars above a threshold (raised/cleared; value = the rate, a fraction).
    MissRate = 3,
    /// A bar with 3 or more billets (event; value = the count).
    Multiple = 4,
    /// Sq over the last N bars below a threshold (raised/cleared; value = Sq, a fraction).
    LowQuality = 5,
    /// Estimated speed off the setpoint for too long (raised/cleared; value = (estimate − setpoint) / setpoint).
    SpeedDeviation = 6,
    /// The chain moves and the counter is open but no fill event comes (raised/cleared; value = expected bar
    /// periods since the last fill event).
    NoFill = 7,
    /// No message at all for a wall-clock deadline before the end of the run (raised/cleared; value = the
    /// silence in s).
    Stale = 8,
    /// A jump in `seq` within one run: messages were lost (event; value = how many).
    Gap = 9,
    /// The twin's node is dead (event; value = the silence before the death was seen, s).
    TwinLost = 10,
}

impl AlarmKind {
    /// Every kind, in code order.
    pub const ALL: [AlarmKind; 10] = [
        AlarmKind::Miss,
        AlarmKind::ConsecutiveMisses,
        AlarmKind::MissRate,
        AlarmKind::Multiple,
        AlarmKind::LowQuality,
        AlarmKind::SpeedDeviation,
        AlarmKind::NoFill,
        AlarmKind::Stale,
        AlarmKind::Gap,
        AlarmKind::TwinLost,
    ];

    /// The number on the bus (1..=10).
    pub const fn code(self) -> u32 {
        self as u32
    }

    /// The kind with this number, if any.
    pub const fn from_code(code: u32) -> Option<Self> {
        if code >= 1 && code <= 10 { Some(Self::ALL[(code - 1) as usize]) } else { None }
    }

    /// The spec's name (`miss`, `consecutive_misses`, ...), as printed in the monitor's `kind` key.
    pub const fn name(self) -> &'static str {
        match self {
            AlarmKind::Miss => "miss",
            AlarmKind::ConsecutiveMisses => "consecutive_misses",
            AlarmKind::MissRate => "miss_rate",
            AlarmKind::Multiple => "multiple",
            AlarmKind::LowQuality => "low_quality",
            AlarmKind::SpeedDeviation => "speed_deviation",
            AlarmKind::NoFill => "no_fill",
            AlarmKind::Stale => "stale",
            AlarmKind::Gap => "gap",
            AlarmKind::TwinLost => "twin_lost",
        }
    }

    /// The unit of the alarm's value, as printed in the monitor's `unit` key.
    pub const fn unit(self) -> &'static str {
        match self {
            AlarmKind::Miss | AlarmKind::Multiple => "billets",
            AlarmKind::ConsecutiveMisses => "bars",
            AlarmKind::MissRate | AlarmKind::LowQuality | AlarmKind::SpeedDeviation => "fraction",
            AlarmKind::NoFill => "bar_periods",
            AlarmKind::Stale | AlarmKind::TwinLost => "s",
            AlarmKind::Gap => "messages",
        }
    }

    /// Whether the kind is an event (fires once per occurrence) rather than raised/cleared.
    pub const fn is_event(self) -> bool {
        matches!(self, AlarmKind::Miss | AlarmKind::Multiple | AlarmKind::Gap | AlarmKind::TwinLost)
    }
}

/// What an alarm message says happened (the `state` of the bus's `Alarm` payload).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum AlarmState {
    /// The condition began.
    Raised = 1,
    /// The condition ended.
    Cleared = 2,
    /// A one-off event.
    Event = 3,
}

impl AlarmState {
    /// The number on the bus (1 raised, 2 cleared, 3 event).
    pub const fn code(self) -> u32 {
        self as u32
    }

    /// The state with this number, if any.
    pub const fn from_code(code: u32) -> Option<Self> {
        match code {
            1 => Some(AlarmState::Raised),
            2 => Some(AlarmState::Cleared),
            3 => Some(AlarmState::Event),
            _ => None,
        }
    }

    /// `raised`, `cleared` or `event`, as printed in the monitor's `state` key.
    pub const fn name(self) -> &'static str {
        match self {
            AlarmState::Raised => "raised",
            AlarmState::Cleared => "cleared",
            AlarmState::Event => "event",
        }
    }
}

/// One alarm that a rule fired.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AlarmOut {
    /// Which rule.
    pub kind: AlarmKind,
    /// Raised, cleared or event.
    pub state: AlarmState,
    /// Simulated time of the input that fired it (ns).
    pub sim_time_ns: u64,
    /// The bar that fired it, [`NO_BAR`] for drive and transport alarms.
    pub bar_index: u32,
    /// The rule's value, in [`AlarmKind::unit`].
    pub value: f32,
}

impl AlarmOut {
    const EMPTY: AlarmOut =
        AlarmOut { kind: AlarmKind::Miss, state: AlarmState::Event, sim_time_ns: 0, bar_index: NO_BAR, value: 0.0 };
}

/// The alarms fired by one call, a fixed-capacity list on the stack. Every kind fires at most once per call, so
/// the capacity (one slot per kind) cannot overflow.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AlarmOutputs {
    items: [AlarmOut; AlarmOutputs::CAPACITY],
    len: usize,
}

impl Default for AlarmOutputs {
    fn default() -> Self {
        Self::new()
    }
}

impl AlarmOutputs {
    /// Slots: one per [`AlarmKind`].
    pub const CAPACITY: usize = AlarmKind::ALL.len();

    /// An empty list.
    pub const fn new() -> Self {
        Self { items: [AlarmOut::EMPTY; Self::CAPACITY], len: 0 }
    }

    /// Appends an alarm; returns `false` (and drops it) if the list is full.
    pub fn push(&mut self, alarm: AlarmOut) -> bool {
        if self.len == Self::CAPACITY {
            return false;
        }
        self.items[self.len] = alarm;
        self.len += 1;
        true
    }

    /// The alarms, in the order they fired (kind order within one call).
    pub fn as_slice(&self) -> &[AlarmOut] {
        &self.items[..self.len]
    }

    /// How many alarms.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no alarm fired.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The alarms, in the order they fired.
    pub fn iter(&self) -> core::slice::Iter<'_, AlarmOut> {
        self.as_slice().iter()
    }
}

impl<'a> IntoIterator for &'a AlarmOutputs {
    type Item = &'a AlarmOut;
    type IntoIter = core::slice::Iter<'a, AlarmOut>;
    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

/// Parameters of the rules; [`Default`] gives the spec's values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AlarmConfig {
    /// `consecutive_misses`: raised when this many bars in a row have 0 billets (default k = 2; ≥ 1).
    pub consecutive_misses: u32,
    /// Rolling window of `miss_rate` and `low_quality`, bars (default N = 20; 1 ..= [`MAX_WINDOW`]).
    pub window_bars: usize,
    /// `miss_rate` raises when the window's miss rate is above this fraction (default 0.15).
    pub miss_rate_raise: f64,
    /// `miss_rate` clears when the window's miss rate is below this fraction (default 0.10; ≤ the raise level).
    pub miss_rate_clear: f64,
    /// `multiple`: a bar with at least this many billets (default 3; ≥ 2). Bars with 1 up to one less are
    /// qualified (Sq).
    pub multiple_billets: u32,
    /// `low_quality` raises when the window's Sq is below this fraction (default 0.70).
    pub low_quality_raise: f64,
    /// `low_quality` clears when the window's Sq is above this fraction (default 0.75; ≥ the raise level).
    pub low_quality_clear: f64,
    /// `speed_deviation`: |estimate − setpoint| / setpoint above this fraction counts as off (default 0.05).
    pub speed_deviation: f64,
    /// `speed_deviation` raises once the speed has been off for longer than this, simulated ns (default 1 s).
    pub speed_deviation_hold_ns: u64,
    /// Setpoints below this (rpm) do not judge the speed: a stopped chain has no deviation (default 1 rpm).
    pub min_setpoint_rpm: f64,
    /// `no_fill` raises after this many expected bar periods without a fill event (default 3).
    pub no_fill_bar_periods: f64,
    /// Bar spacing along the chain (m; default 4 links × 0.0508 m = 0.2032 m): the expected bar period is the
    /// spacing over the chain speed.
    pub bar_spacing_m: f64,
    /// The chain counts as moving above this speed (m/s; default 0.01).
    pub min_chain_speed_mps: f64,
}

impl Default for AlarmConfig {
    fn default() -> Self {
        Self {
            consecutive_misses: 2,
            window_bars: 20,
            miss_rate_raise: 0.15,
            miss_rate_clear: 0.10,
            multiple_billets: 3,
            low_quality_raise: 0.70,
            low_quality_clear: 0.75,
            speed_deviation: 0.05,
            speed_deviation_hold_ns: 1_000_000_000,
            min_setpoint_rpm: 1.0,
            no_fill_bar_periods: 3.0,
            bar_spacing_m: 4.0 * 0.0508,
            min_chain_speed_mps: 0.01,
        }
    }
}

/// A parameter of [`AlarmConfig`] out of its range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AlarmConfigError {
    /// `window_bars` is 0 or above [`MAX_WINDOW`].
    Window(usize),
    /// `consecutive_misses` is 0.
    ConsecutiveMisses,
    /// `multiple_billets` is below 2 (a single billet is the aim, not a multiple).
    MultipleBillets(u32),
    /// The miss-rate levels are not `0 ≤ clear ≤ raise ≤ 1`.
    MissRateLevels,
    /// The low-quality levels are not `0 ≤ raise ≤ clear ≤ 1`.
    LowQualityLevels,
    /// `speed_deviation` or `min_setpoint_rpm` is negative or not finite.
    SpeedDeviation,
    /// `no_fill_bar_periods`, `bar_spacing_m` or `min_chain_speed_mps` is not a positive finite number.
    NoFill,
}

impl fmt::Display for AlarmConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Window(n) => write!(f, "window_bars = {n} is outside 1..={MAX_WINDOW}"),
            Self::ConsecutiveMisses => f.write_str("consecutive_misses must be at least 1"),
            Self::MultipleBillets(n) => write!(f, "multiple_billets = {n} must be at least 2"),
            Self::MissRateLevels => f.write_str("miss-rate levels must satisfy 0 <= clear <= raise <= 1"),
            Self::LowQualityLevels => f.write_str("low-quality levels must satisfy 0 <= raise <= clear <= 1"),
            Self::SpeedDeviation => f.write_str("speed_deviation and min_setpoint_rpm must be finite and >= 0"),
            Self::NoFill => {
                f.write_str("no_fill_bar_periods, bar_spacing_m and min_chain_speed_mps must be finite and > 0")
            }
        }
    }
}

impl core::error::Error for AlarmConfigError {}

fn in_unit(x: f64) -> bool {
    (0.0..=1.0).contains(&x)
}

fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

impl AlarmConfig {
    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<(), AlarmConfigError> {
        if self.window_bars == 0 || self.window_bars > MAX_WINDOW {
            return Err(AlarmConfigError::Window(self.window_bars));
        }
        if self.consecutive_misses == 0 {
            return Err(AlarmConfigError::ConsecutiveMisses);
        }
        if self.multiple_billets < 2 {
            return Err(AlarmConfigError::MultipleBillets(self.multiple_billets));
        }
        if !(in_unit(self.miss_rate_clear)
            && in_unit(self.miss_rate_raise)
            && self.miss_rate_clear <= self.miss_rate_raise)
        {
            return Err(AlarmConfigError::MissRateLevels);
        }
        if !(in_unit(self.low_quality_raise)
            && in_unit(self.low_quality_clear)
            && self.low_quality_raise <= self.low_quality_clear)
        {
            return Err(AlarmConfigError::LowQualityLevels);
        }
        let non_negative = |x: f64| x.is_finite() && x >= 0.0;
        if !(non_negative(self.speed_deviation) && non_negative(self.min_setpoint_rpm)) {
            return Err(AlarmConfigError::SpeedDeviation);
        }
        if !(positive(self.no_fill_bar_periods) && positive(self.bar_spacing_m) && positive(self.min_chain_speed_mps)) {
            return Err(AlarmConfigError::NoFill);
        }
        Ok(())
    }
}

/// A counted bar, as the fill rules see it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FillInput {
    /// When the bar crossed the counting line, simulated ns.
    pub sim_time_ns: u64,
    /// Bar index on the chain.
    pub bar_index: u32,
    /// Billets in the bar's pocket.
    pub count: u32,
}

/// One control period, as the drive rules see it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DriveInput {
    /// End of the control period, simulated ns.
    pub sim_time_ns: u64,
    /// Setpoint after the controller's ramp (rpm).
    pub setpoint_rpm: f32,
    /// The controller's speed estimate (rpm).
    pub estimated_rpm: f32,
    /// Chain speed (m/s): the ECU's own figure, or the monitor's from the wheel speed.
    pub chain_speed_mps: f32,
    /// Whether the counting window is open (`COUNTING_ACTIVE`).
    pub counting_active: bool,
}

/// The rolling window of the last N bars' counts: a ring over a fixed array with running sums.
#[derive(Clone, Copy, Debug)]
struct Window {
    counts: [u8; MAX_WINDOW],
    capacity: usize,
    len: usize,
    next: usize,
    misses: u32,
    qualified: u32,
}

impl Window {
    fn new(capacity: usize) -> Self {
        Self { counts: [0; MAX_WINDOW], capacity, len: 0, next: 0, misses: 0, qualified: 0 }
    }

    fn push(&mut self, count: u8, multiple: u32) {
        let classify = |c: u8| (u32::from(c == 0), u32::from(c >= 1 && u32::from(c) < multiple));
        if self.len == self.capacity {
            let (m, q) = classify(self.counts[self.next]);
            self.misses -= m;
            self.qualified -= q;
        } else {
            self.len += 1;
        }
        self.counts[self.next] = count;
        let (m, q) = classify(count);
        self.misses += m;
        self.qualified += q;
        self.next = (self.next + 1) % self.capacity;
    }

    fn full(&self) -> bool {
        self.len == self.capacity
    }

    fn fraction(&self, k: u32) -> f64 {
        f64::from(k) / self.len as f64
    }
}

/// The data rules of one run: feed every counted bar to [`AlarmRules::on_fill`] and every control period to
/// [`AlarmRules::on_drive`]; call [`AlarmRules::finish_run`] at the end of a run.
#[derive(Clone, Debug)]
pub struct AlarmRules {
    cfg: AlarmConfig,
    window: Window,
    miss_run: u32,
    consecutive_raised: bool,
    miss_rate_raised: bool,
    low_quality_raised: bool,
    /// Simulated time the speed went off, while it is off.
    speed_off_since_ns: Option<u64>,
    speed_raised: bool,
    /// Expected bar periods since the last fill event (chain travel over the bar spacing, counted while the
    /// counter is open); `None` until the run's first fill event.
    bars_since_fill: Option<f64>,
    /// Travel is counted from here (the last drive sample or the last fill event, whichever is later).
    travel_from_ns: Option<u64>,
    no_fill_raised: bool,
}

impl AlarmRules {
    /// Rules with these parameters.
    pub fn new(cfg: AlarmConfig) -> Result<Self, AlarmConfigError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            window: Window::new(cfg.window_bars),
            miss_run: 0,
            consecutive_raised: false,
            miss_rate_raised: false,
            low_quality_raised: false,
            speed_off_since_ns: None,
            speed_raised: false,
            bars_since_fill: None,
            travel_from_ns: None,
            no_fill_raised: false,
        })
    }

    /// The parameters.
    pub fn config(&self) -> &AlarmConfig {
        &self.cfg
    }

    /// Whether a raised/cleared alarm of this kind is raised now (always `false` for events and for the
    /// transport kinds, which these rules do not hold).
    pub fn is_raised(&self, kind: AlarmKind) -> bool {
        match kind {
            AlarmKind::ConsecutiveMisses => self.consecutive_raised,
            AlarmKind::MissRate => self.miss_rate_raised,
            AlarmKind::LowQuality => self.low_quality_raised,
            AlarmKind::SpeedDeviation => self.speed_raised,
            AlarmKind::NoFill => self.no_fill_raised,
            _ => false,
        }
    }

    /// Bars in the rolling window (up to N), misses and qualified bars among them.
    pub fn window(&self) -> (usize, u32, u32) {
        (self.window.len, self.window.misses, self.window.qualified)
    }

    /// One counted bar: `miss`, `consecutive_misses`, `miss_rate`, `multiple`, `low_quality`, and the clearing
    /// of `no_fill`.
    pub fn on_fill(&mut self, fill: &FillInput) -> AlarmOutputs {
        let mut out = AlarmOutputs::new();
        let t = fill.sim_time_ns;
        let bar = fill.bar_index;
        let at =
            |kind, state, value: f64| AlarmOut { kind, state, sim_time_ns: t, bar_index: bar, value: value as f32 };
        let miss = fill.count == 0;

        if miss {
            out.push(at(AlarmKind::Miss, AlarmState::Event, 0.0));
            self.miss_run += 1;
            if !self.consecutive_raised && self.miss_run >= self.cfg.consecutive_misses {
                self.consecutive_raised = true;
                out.push(at(AlarmKind::ConsecutiveMisses, AlarmState::Raised, f64::from(self.miss_run)));
            }
        } else {
            if self.consecutive_raised {
                self.consecutive_raised = false;
                out.push(at(AlarmKind::ConsecutiveMisses, AlarmState::Cleared, f64::from(self.miss_run)));
            }
            self.miss_run = 0;
        }

        self.window.push(fill.count.min(255) as u8, self.cfg.multiple_billets);
        let full = self.window.full();
        let rate = self.window.fraction(self.window.misses);
        if full && !self.miss_rate_raised && rate > self.cfg.miss_rate_raise {
            self.miss_rate_raised = true;
            out.push(at(AlarmKind::MissRate, AlarmState::Raised, rate));
        } else if self.miss_rate_raised && rate < self.cfg.miss_rate_clear {
            self.miss_rate_raised = false;
            out.push(at(AlarmKind::MissRate, AlarmState::Cleared, rate));
        }

        if fill.count >= self.cfg.multiple_billets {
            out.push(at(AlarmKind::Multiple, AlarmState::Event, f64::from(fill.count)));
        }

        let sq = self.window.fraction(self.window.qualified);
        if full && !self.low_quality_raised && sq < self.cfg.low_quality_raise {
            self.low_quality_raised = true;
            out.push(at(AlarmKind::LowQuality, AlarmState::Raised, sq));
        } else if self.low_quality_raised && sq > self.cfg.low_quality_clear {
            self.low_quality_raised = false;
            out.push(at(AlarmKind::LowQuality, AlarmState::Cleared, sq));
        }

        let since = self.bars_since_fill.unwrap_or(0.0);
        if self.no_fill_raised {
            self.no_fill_raised = false;
            out.push(at(AlarmKind::NoFill, AlarmState::Cleared, since));
        }
        self.bars_since_fill = Some(0.0);
        self.travel_from_ns = Some(self.travel_from_ns.map_or(t, |from| from.max(t)));
        out
    }

    /// One control period: `speed_deviation` and `no_fill`.
    pub fn on_drive(&mut self, d: &DriveInput) -> AlarmOutputs {
        let mut out = AlarmOutputs::new();
        let t = d.sim_time_ns;
        let at =
            |kind, state, value: f64| AlarmOut { kind, state, sim_time_ns: t, bar_index: NO_BAR, value: value as f32 };

        // Speed: off while |e| / setpoint is above the level; raised once off for longer than the hold time.
        let (set, est) = (f64::from(d.setpoint_rpm), f64::from(d.estimated_rpm));
        let judged = set.is_finite() && est.is_finite() && set.abs() >= self.cfg.min_setpoint_rpm;
        let deviation = if judged { (est - set) / set } else { 0.0 };
        if judged && deviation.abs() > self.cfg.speed_deviation {
            let since = *self.speed_off_since_ns.get_or_insert(t);
            if !self.speed_raised && t.saturating_sub(since) > self.cfg.speed_deviation_hold_ns {
                self.speed_raised = true;
                out.push(at(AlarmKind::SpeedDeviation, AlarmState::Raised, deviation));
            }
        } else {
            self.speed_off_since_ns = None;
            if self.speed_raised {
                self.speed_raised = false;
                out.push(at(AlarmKind::SpeedDeviation, AlarmState::Cleared, deviation));
            }
        }

        // No fill: chain travel since the last fill event, in bar spacings, while the counter is open.
        let v = f64::from(d.chain_speed_mps);
        let moving = v.is_finite() && v > self.cfg.min_chain_speed_mps;
        let from = self.travel_from_ns.unwrap_or(t);
        if let Some(bars) = self.bars_since_fill.as_mut()
            && d.counting_active
            && moving
            && t > from
        {
            *bars += v * ((t - from) as f64 / 1e9) / self.cfg.bar_spacing_m;
        }
        self.travel_from_ns = Some(from.max(t));
        let bars = self.bars_since_fill.unwrap_or(0.0);
        let condition =
            self.bars_since_fill.is_some() && d.counting_active && moving && bars >= self.cfg.no_fill_bar_periods;
        if condition && !self.no_fill_raised {
            self.no_fill_raised = true;
            out.push(at(AlarmKind::NoFill, AlarmState::Raised, bars));
        } else if !condition && self.no_fill_raised {
            self.no_fill_raised = false;
            out.push(at(AlarmKind::NoFill, AlarmState::Cleared, bars));
        }
        out
    }

    /// The end of a run: clears every raised alarm (at `sim_time_ns`, value 0) and starts afresh for the next
    /// run with the same parameters.
    pub fn finish_run(&mut self, sim_time_ns: u64) -> AlarmOutputs {
        let mut out = AlarmOutputs::new();
        for kind in AlarmKind::ALL {
            if self.is_raised(kind) {
                out.push(AlarmOut { kind, state: AlarmState::Cleared, sim_time_ns, bar_index: NO_BAR, value: 0.0 });
            }
        }
        self.reset();
        out
    }

    /// Forgets the run (a new run starts) without firing anything.
    pub fn reset(&mut self) {
        *self = Self::new(self.cfg).expect("the parameters were valid at construction");
    }
}

/// What [`GapDetector::check`] found about one message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeqCheck {
    /// The first message of a run (a new `run_id`, or the first message seen): never a gap, whatever its seq.
    NewRun,
    /// The next message of the run.
    InOrder,
    /// Messages were lost before this one: how many.
    Gap {
        /// Lost messages between the previous one and this one.
        lost: u64,
    },
    /// A seq at or below one already seen in this run (a repeat): ignore the message.
    Repeated,
}

/// Sequence numbers of one stream, per run: a jump within a run is a `gap`, a new `run_id` is a new run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GapDetector {
    run_id: Option<u64>,
    next_seq: u64,
    received: u64,
    lost: u64,
}

impl GapDetector {
    /// A detector that has seen nothing.
    pub const fn new() -> Self {
        Self { run_id: None, next_seq: 0, received: 0, lost: 0 }
    }

    /// Checks one message's `run_id` and `seq`.
    pub fn check(&mut self, run_id: u64, seq: u64) -> SeqCheck {
        if self.run_id != Some(run_id) {
            // Every stream's `seq` starts at 1: a run first seen at seq n lost its first n − 1 messages (a
            // burst that overflowed the buffer before the first drain, or a monitor that joined late).
            *self =
                Self { run_id: Some(run_id), next_seq: seq.wrapping_add(1), received: 1, lost: seq.saturating_sub(1) };
            return SeqCheck::NewRun;
        }
        if seq < self.next_seq {
            return SeqCheck::Repeated;
        }
        let lost = seq - self.next_seq;
        self.next_seq = seq.wrapping_add(1);
        self.received += 1;
        if lost == 0 {
            SeqCheck::InOrder
        } else {
            self.lost += lost;
            SeqCheck::Gap { lost }
        }
    }

    /// The run being followed, if any.
    pub fn run_id(&self) -> Option<u64> {
        self.run_id
    }

    /// Messages received in this run (repeats not counted).
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Messages lost in this run so far.
    pub fn lost(&self) -> u64 {
        self.lost
    }
}

/// The `stale` rule: no message for longer than a deadline, on a clock the caller reads (the monitor uses the
/// wall clock), between a run's first message and its end.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StaleDetector {
    deadline_ns: u64,
    last_ns: Option<u64>,
    last_sim_ns: u64,
    ended: bool,
    raised: bool,
}

impl StaleDetector {
    /// A detector with this deadline (ns; the monitor's default is 0.5 s).
    pub const fn new(deadline_ns: u64) -> Self {
        Self { deadline_ns, last_ns: None, last_sim_ns: 0, ended: false, raised: false }
    }

    /// A message arrived at `now_ns` (simulated time `sim_time_ns`); `end_of_run` if it ends the run. Clears a
    /// raised `stale`.
    pub fn on_message(&mut self, now_ns: u64, sim_time_ns: u64, end_of_run: bool) -> Option<AlarmOut> {
        let silence = self.last_ns.map_or(0, |last| now_ns.saturating_sub(last));
        self.last_ns = Some(now_ns);
        self.last_sim_ns = sim_time_ns;
        self.ended = end_of_run;
        if self.raised {
            self.raised = false;
            return Some(self.alarm(AlarmState::Cleared, silence));
        }
        None
    }

    /// Checks the deadline at `now_ns`: raises `stale` once the silence reaches the deadline.
    pub fn check(&mut self, now_ns: u64) -> Option<AlarmOut> {
        let last = self.last_ns?;
        let silence = now_ns.saturating_sub(last);
        if !self.ended && !self.raised && silence >= self.deadline_ns {
            self.raised = true;
            return Some(self.alarm(AlarmState::Raised, silence));
        }
        None
    }

    /// When `stale` would be raised if nothing arrives (ns on the caller's clock), if it can be.
    pub fn next_deadline_ns(&self) -> Option<u64> {
        match self.last_ns {
            Some(last) if !self.ended && !self.raised => Some(last.saturating_add(self.deadline_ns)),
            _ => None,
        }
    }

    /// Whether `stale` is raised now.
    pub fn is_raised(&self) -> bool {
        self.raised
    }

    /// Silence at `now_ns` since the last message (ns), if any message came.
    pub fn silence_ns(&self, now_ns: u64) -> Option<u64> {
        self.last_ns.map(|last| now_ns.saturating_sub(last))
    }

    /// Forgets the run (a new run starts), keeping the deadline.
    pub fn reset(&mut self) {
        *self = Self::new(self.deadline_ns);
    }

    fn alarm(&self, state: AlarmState, silence_ns: u64) -> AlarmOut {
        AlarmOut {
            kind: AlarmKind::Stale,
            state,
            sim_time_ns: self.last_sim_ns,
            bar_index: NO_BAR,
            value: (silence_ns as f64 / 1e9) as f32,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fixed-size log of (index of the input, alarm) pairs.
    struct Log {
        items: [(usize, AlarmOut); 512],
        len: usize,
    }

    impl Log {
        fn new() -> Self {
            Self { items: [(0, AlarmOut::EMPTY); 512], len: 0 }
        }
        fn add(&mut self, i: usize, outs: &AlarmOutputs) {
            for o in outs {
                self.items[self.len] = (i, *o);
                self.len += 1;
            }
        }
        /// (input index, state) of every alarm of one kind.
        fn of(&self, kind: AlarmKind) -> ([(usize, AlarmState, f32); 64], usize) {
            let mut v = [(0, AlarmState::Event, 0.0); 64];
            let mut n = 0;
            for &(i, o) in &self.items[..self.len] {
                if o.kind == kind {
                    v[n] = (i, o.state, o.value);
                    n += 1;
                }
            }
            (v, n)
        }
        fn count(&self, kind: AlarmKind) -> usize {
            self.of(kind).1
        }
    }

    fn feed(rules: &mut AlarmRules, counts: &[u32]) -> Log {
        let mut log = Log::new();
        for (i, &count) in counts.iter().enumerate() {
            let fill = FillInput { sim_time_ns: i as u64 * 250_000_000, bar_index: (i % 7) as u32, count };
            let outs = rules.on_fill(&fill);
            for o in &outs {
                assert_eq!(o.bar_index, fill.bar_index);
                assert_eq!(o.sim_time_ns, fill.sim_time_ns);
            }
            log.add(i, &outs);
        }
        log
    }

    fn rules() -> AlarmRules {
        AlarmRules::new(AlarmConfig::default()).unwrap()
    }

    fn assert_alarms(log: &Log, kind: AlarmKind, expected: &[(usize, AlarmState)]) {
        let (v, n) = log.of(kind);
        assert_eq!(n, expected.len(), "{kind:?}: {:?}", &v[..n]);
        for (got, want) in v[..n].iter().zip(expected) {
            assert_eq!((got.0, got.1), *want, "{kind:?}: {:?}", &v[..n]);
        }
    }

    #[test]
    fn kinds_are_numbered_in_table_order() {
        let names = [
            "miss",
            "consecutive_misses",
            "miss_rate",
            "multiple",
            "low_quality",
            "speed_deviation",
            "no_fill",
            "stale",
            "gap",
            "twin_lost",
        ];
        for (i, kind) in AlarmKind::ALL.iter().enumerate() {
            assert_eq!(kind.code(), i as u32 + 1);
            assert_eq!(kind.name(), names[i]);
            assert_eq!(AlarmKind::from_code(kind.code()), Some(*kind));
        }
        assert_eq!(AlarmKind::from_code(0), None);
        assert_eq!(AlarmKind::from_code(11), None);
        for (state, code, name) in
            [(AlarmState::Raised, 1, "raised"), (AlarmState::Cleared, 2, "cleared"), (AlarmState::Event, 3, "event")]
        {
            assert_eq!((state.code(), state.name()), (code, name));
            assert_eq!(AlarmState::from_code(code), Some(state));
        }
        assert_eq!(AlarmState::from_code(4), None);
    }

    #[test]
    fn config_ranges_are_checked() {
        assert_eq!(AlarmConfig::default().validate(), Ok(()));
        assert_eq!(AlarmConfig::default().bar_spacing_m, 0.2032);
        let bad = |f: fn(&mut AlarmConfig)| {
            let mut c = AlarmConfig::default();
            f(&mut c);
            AlarmRules::new(c).err()
        };
        assert_eq!(bad(|c| c.window_bars = 0), Some(AlarmConfigError::Window(0)));
        assert_eq!(bad(|c| c.window_bars = MAX_WINDOW + 1), Some(AlarmConfigError::Window(MAX_WINDOW + 1)));
        assert_eq!(bad(|c| c.window_bars = MAX_WINDOW), None);
        assert_eq!(bad(|c| c.consecutive_misses = 0), Some(AlarmConfigError::ConsecutiveMisses));
        assert_eq!(bad(|c| c.multiple_billets = 1), Some(AlarmConfigError::MultipleBillets(1)));
        assert_eq!(bad(|c| c.miss_rate_clear = 0.2), Some(AlarmConfigError::MissRateLevels));
        assert_eq!(bad(|c| c.low_quality_clear = 0.6), Some(AlarmConfigError::LowQualityLevels));
        assert_eq!(bad(|c| c.speed_deviation = f64::NAN), Some(AlarmConfigError::SpeedDeviation));
        assert_eq!(bad(|c| c.bar_spacing_m = 0.0), Some(AlarmConfigError::NoFill));
    }

    #[test]
    fn miss_fires_once_per_empty_bar_and_never_otherwise() {
        let counts = [1, 0, 2, 0, 0, 1, 3, 0, 1, 1];
        let log = feed(&mut rules(), &counts);
        use AlarmState::Event;
        assert_alarms(&log, AlarmKind::Miss, &[(1, Event), (3, Event), (4, Event), (7, Event)]);
        assert!(log.of(AlarmKind::Miss).0.iter().take(4).all(|a| a.2 == 0.0));
    }

    #[test]
    fn consecutive_misses_raise_at_k_clear_on_a_filled_bar_and_raise_again() {
        use AlarmState::{Cleared, Raised};
        // k = 2: a single miss never raises; the third miss of a run does not raise twice.
        let counts = [0, 1, 0, 0, 0, 1, 0, 0, 2, 0, 1];
        let log = feed(&mut rules(), &counts);
        assert_alarms(&log, AlarmKind::ConsecutiveMisses, &[(3, Raised), (5, Cleared), (7, Raised), (8, Cleared)]);
        let (v, _) = log.of(AlarmKind::ConsecutiveMisses);
        assert_eq!([v[0].2, v[1].2, v[2].2, v[3].2], [2.0, 3.0, 2.0, 2.0], "run lengths");
        // k = 3.
        let mut r = AlarmRules::new(AlarmConfig { consecutive_misses: 3, ..AlarmConfig::default() }).unwrap();
        let log = feed(&mut r, &[0, 0, 1, 0, 0, 0, 0, 1]);
        assert_alarms(&log, AlarmKind::ConsecutiveMisses, &[(5, Raised), (7, Cleared)]);
        // k = 1: every miss raises, the next filled bar clears.
        let mut r = AlarmRules::new(AlarmConfig { consecutive_misses: 1, ..AlarmConfig::default() }).unwrap();
        let log = feed(&mut r, &[1, 0, 1, 0, 0, 1]);
        assert_alarms(&log, AlarmKind::ConsecutiveMisses, &[(1, Raised), (2, Cleared), (3, Raised), (5, Cleared)]);
    }

    #[test]
    fn miss_rate_hysteresis_edges() {
        use AlarmState::{Cleared, Raised};
        // Misses kept apart (no two in a row) so that only the rate moves. Window 20.
        let mut c = [1u32; 120];
        // Bars 0..20: 3 misses = exactly 15 %: not above, no raise.
        for i in [2, 9, 16] {
            c[i] = 0;
        }
        // Bar 20: a 4th miss in the window (bars 1..=20 hold 2, 9, 16, 20): 20 % > 15 % → raise at 20.
        c[20] = 0;
        // Bar 22 drops bar 2 out (window 3..=22: 9, 16, 20 = 15 %): stays raised. Bar 29 drops bar 9 (window
        // 10..=29: 16, 20 = 10 %): not below 10 %, stays. Bar 36 drops 16 (window 17..=36: 20 = 5 %) → clear at 36.
        // Then 4 misses spaced apart again re-raise once the window holds 4: bars 50, 53, 56, 59 → raise at 59.
        for i in [50, 53, 56, 59] {
            c[i] = 0;
        }
        let log = feed(&mut rules(), &c);
        // ... and the window sliding past bar 59 (bars 57..=76 hold only 59: 5 %) clears at 76.
        assert_alarms(&log, AlarmKind::MissRate, &[(20, Raised), (36, Cleared), (59, Raised), (76, Cleared)]);
        let (v, _) = log.of(AlarmKind::MissRate);
        assert_eq!([v[0].2, v[1].2, v[2].2], [0.2, 0.05, 0.2]);
    }

    #[test]
    fn miss_rate_waits_for_a_full_window() {
        use AlarmState::Raised;
        // Four misses among the first four bars: 100 % but only 4 bars seen; no raise until bar 19 (20 bars).
        let mut c = [1u32; 30];
        for i in [0, 2, 4, 6] {
            c[i] = 0;
        }
        let log = feed(&mut rules(), &c);
        // The window sliding past bar 4 (bars 5..=24 hold only 6: 5 %) clears at 24.
        assert_alarms(&log, AlarmKind::MissRate, &[(19, Raised), (24, AlarmState::Cleared)]);
        // With N = 1 the first miss raises and the next filled bar clears.
        let mut r = AlarmRules::new(AlarmConfig { window_bars: 1, ..AlarmConfig::default() }).unwrap();
        let log = feed(&mut r, &[1, 0, 1]);
        assert_alarms(&log, AlarmKind::MissRate, &[(1, Raised), (2, AlarmState::Cleared)]);
    }

    #[test]
    fn multiple_fires_for_three_or_more_billets_only() {
        use AlarmState::Event;
        let log = feed(&mut rules(), &[3, 2, 4, 1, 7, 0, 2]);
        assert_alarms(&log, AlarmKind::Multiple, &[(0, Event), (2, Event), (4, Event)]);
        let (v, _) = log.of(AlarmKind::Multiple);
        assert_eq!([v[0].2, v[1].2, v[2].2], [3.0, 4.0, 7.0]);
        let mut r = AlarmRules::new(AlarmConfig { multiple_billets: 2, ..AlarmConfig::default() }).unwrap();
        let log = feed(&mut r, &[1, 2, 1]);
        assert_alarms(&log, AlarmKind::Multiple, &[(1, Event)]);
    }

    #[test]
    fn low_quality_hysteresis_edges() {
        use AlarmState::{Cleared, Raised};
        // The unqualified bars are multiples (3 billets), so that no miss rule fires and Sq alone moves.
        let mut c = [1u32; 100];
        // Bars 0..20 with 6 multiples: Sq = 14/20 = 70 %: not below, no raise.
        for i in [1, 4, 7, 10, 13, 16] {
            c[i] = 3;
        }
        // Bar 20 is a 7th unqualified bar while bar 0 (qualified) leaves: Sq = 13/20 = 65 % → raise at 20.
        c[20] = 3;
        // Bar 21 drops bar 1 (a multiple): Sq = 14/20 = 70 %: stays raised. Bar 24 drops bar 4: 15/20 = 75 %,
        // not above 75 %: stays. Bar 27 drops bar 7: 16/20 = 80 % → clear at 27.
        // Then re-raise: multiples at 60, 62, 64, 66, 68, 70, 72: the 7th in a window (bars 53..=72) raises at 72.
        for i in [60, 62, 64, 66, 68, 70, 72] {
            c[i] = 3;
        }
        let log = feed(&mut rules(), &c);
        // Bars 65..=84 hold 66, 68, 70, 72: Sq = 16/20 = 80 % → cleared at 84.
        assert_alarms(&log, AlarmKind::LowQuality, &[(20, Raised), (27, Cleared), (72, Raised), (84, Cleared)]);
        let (v, _) = log.of(AlarmKind::LowQuality);
        assert_eq!([v[0].2, v[1].2, v[2].2], [0.65, 0.8, 0.65]);
        assert_eq!(log.count(AlarmKind::Miss) + log.count(AlarmKind::MissRate), 0);
    }

    #[test]
    fn misses_count_against_quality_too() {
        // Seven misses spread over 20 bars: Sq = 13/20 → low_quality raises at the window's end as well.
        let mut c = [1u32; 20];
        for i in [0, 3, 6, 9, 12, 15, 18] {
            c[i] = 0;
        }
        let log = feed(&mut rules(), &c);
        assert_alarms(&log, AlarmKind::LowQuality, &[(19, AlarmState::Raised)]);
        assert_alarms(&log, AlarmKind::MissRate, &[(19, AlarmState::Raised)]);
        assert_eq!(log.count(AlarmKind::Miss), 7);
        assert_eq!(log.count(AlarmKind::ConsecutiveMisses), 0);
    }

    /// Drive samples every `period_ns` with a function giving (setpoint, estimate, chain speed, counting).
    fn drive(
        rules: &mut AlarmRules,
        log: &mut Log,
        from: usize,
        to: usize,
        period_ns: u64,
        f: impl Fn(usize) -> (f32, f32, f32, bool),
    ) {
        for i in from..to {
            let (setpoint_rpm, estimated_rpm, chain_speed_mps, counting_active) = f(i);
            let d = DriveInput {
                sim_time_ns: i as u64 * period_ns,
                setpoint_rpm,
                estimated_rpm,
                chain_speed_mps,
                counting_active,
            };
            let outs = rules.on_drive(&d);
            for o in &outs {
                assert_eq!(o.bar_index, NO_BAR);
                assert_eq!(o.sim_time_ns, d.sim_time_ns);
            }
            log.add(i, &outs);
        }
    }

    const MS10: u64 = 10_000_000;

    #[test]
    fn speed_deviation_needs_more_than_one_second_off() {
        use AlarmState::{Cleared, Raised};
        let mut r = rules();
        let mut log = Log::new();
        // 0..100: on target; 100..200: 6 % high for exactly 1 s (samples 100..=199 span 0.99 s): no raise.
        // 200..210: on target; 210..400: 6 % low: off since sample 210 (2.10 s), raised at the first sample more
        // than 1 s later, 311 (3.11 s). 400: back on target → clear. 500..700: exactly 5 % off: not "more than".
        // 800..1000: 10 % high again → raise at 901 (re-raise after a clear).
        drive(&mut r, &mut log, 0, 1100, MS10, |i| {
            let est = match i {
                100..200 => 95.4,
                210..400 => 84.6,
                500..700 => 94.5,
                800..1000 => 99.0,
                _ => 90.0,
            };
            (90.0, est, 0.8, true)
        });
        assert_alarms(
            &log,
            AlarmKind::SpeedDeviation,
            &[(311, Raised), (400, Cleared), (901, Raised), (1000, Cleared)],
        );
        let (v, _) = log.of(AlarmKind::SpeedDeviation);
        assert!((v[0].2 + 0.06).abs() < 1e-6 && (v[2].2 - 0.1).abs() < 1e-6, "{:?}", &v[..4]);
        // Exactly 1 s off is not over 1 s: the sample at since + 1 s does not raise, the next one does.
        let mut r = rules();
        let mut log = Log::new();
        drive(&mut r, &mut log, 0, 300, MS10, |i| {
            (100.0, if (50..151).contains(&i) { 110.0 } else { 100.0 }, 0.8, true)
        });
        assert_eq!(log.count(AlarmKind::SpeedDeviation), 0, "off for samples 50..=150: 1.00 s, not over");
        let mut log = Log::new();
        drive(&mut r, &mut log, 300, 600, MS10, |i| {
            (100.0, if (350..452).contains(&i) { 110.0 } else { 100.0 }, 0.8, true)
        });
        assert_alarms(&log, AlarmKind::SpeedDeviation, &[(451, Raised), (452, Cleared)]);
    }

    #[test]
    fn speed_deviation_ignores_a_stopped_setpoint_and_bad_numbers() {
        let mut r = rules();
        let mut log = Log::new();
        drive(&mut r, &mut log, 0, 500, MS10, |i| match i {
            0..200 => (0.0, 30.0, 0.0, true),
            200..300 => (0.5, 30.0, 0.0, true),
            _ => (90.0, f32::NAN, 0.8, true),
        });
        assert_eq!(log.count(AlarmKind::SpeedDeviation), 0);
    }

    /// A drive period of 1/64 s, a bar spacing of 0.25 m and 1 m/s: one bar period is exactly 16 samples.
    fn exact_no_fill() -> AlarmRules {
        AlarmRules::new(AlarmConfig { bar_spacing_m: 0.25, ..AlarmConfig::default() }).unwrap()
    }
    const P64: u64 = 15_625_000;

    fn fill_at(r: &mut AlarmRules, log: &mut Log, i: usize, period_ns: u64) {
        let outs = r.on_fill(&FillInput { sim_time_ns: i as u64 * period_ns, bar_index: 0, count: 1 });
        log.add(i, &outs);
    }

    #[test]
    fn no_fill_after_three_expected_bar_periods() {
        use AlarmState::{Cleared, Raised};
        let mut r = exact_no_fill();
        let mut log = Log::new();
        // Before the run's first fill the rule is not armed (the first bar needs the chain to reach the line).
        drive(&mut r, &mut log, 0, 200, P64, |_| (90.0, 90.0, 1.0, true));
        assert_eq!(log.count(AlarmKind::NoFill), 0);
        // A fill at sample 200, then fills every 16 samples (one bar period) up to 264: nothing.
        for k in 0..5 {
            fill_at(&mut r, &mut log, 200 + 16 * k, P64);
            drive(&mut r, &mut log, 201 + 16 * k, 201 + 16 * (k + 1), P64, |_| (90.0, 90.0, 1.0, true));
        }
        assert_eq!(log.count(AlarmKind::NoFill), 0);
        // Last fill at 264; 3 bar periods = 48 samples later (312) it raises, exactly there.
        drive(&mut r, &mut log, 281, 400, P64, |_| (90.0, 90.0, 1.0, true));
        assert_alarms(&log, AlarmKind::NoFill, &[(312, Raised)]);
        assert_eq!(log.of(AlarmKind::NoFill).0[0].2, 3.0);
        // A fill clears it; the silence after it raises again 48 samples later.
        fill_at(&mut r, &mut log, 400, P64);
        drive(&mut r, &mut log, 401, 500, P64, |_| (90.0, 90.0, 1.0, true));
        assert_alarms(&log, AlarmKind::NoFill, &[(312, Raised), (400, Cleared), (448, Raised)]);
    }

    #[test]
    fn no_fill_counts_travel_not_time_and_needs_counting_and_motion() {
        use AlarmState::{Cleared, Raised};
        let mut r = exact_no_fill();
        let mut log = Log::new();
        fill_at(&mut r, &mut log, 0, P64);
        // Half speed for 64 samples (2 bar periods of travel), stopped for 200 samples, counting closed for 100
        // samples at full speed: none of it reaches 3 bar periods of travel with the counter open.
        drive(&mut r, &mut log, 1, 65, P64, |_| (45.0, 45.0, 0.5, true));
        drive(&mut r, &mut log, 65, 265, P64, |_| (0.0, 0.0, 0.0, true));
        drive(&mut r, &mut log, 265, 365, P64, |_| (90.0, 90.0, 1.0, false));
        assert_eq!(log.count(AlarmKind::NoFill), 0);
        // Full speed with the counter open: one more bar period (16 samples) reaches 3 → raised at 380.
        drive(&mut r, &mut log, 365, 390, P64, |_| (90.0, 90.0, 1.0, true));
        assert_alarms(&log, AlarmKind::NoFill, &[(380, Raised)]);
        // The chain stops: no longer "moves" → cleared; it moves again → raised at once (still no fill).
        drive(&mut r, &mut log, 390, 392, P64, |i| (0.0, 0.0, if i == 390 { 0.0 } else { 1.0 }, true));
        assert_alarms(&log, AlarmKind::NoFill, &[(380, Raised), (390, Cleared), (391, Raised)]);
        // The counting window closes → cleared.
        drive(&mut r, &mut log, 392, 394, P64, |i| (90.0, 90.0, 1.0, i != 393));
        assert_alarms(&log, AlarmKind::NoFill, &[(380, Raised), (390, Cleared), (391, Raised), (393, Cleared)]);
    }

    #[test]
    fn no_fill_at_the_default_spacing() {
        // 0.8128 m/s over 0.2032 m: a bar every 0.25 s; 10 ms periods; raised 0.75 s after the last fill (±1).
        let mut r = rules();
        let mut log = Log::new();
        fill_at(&mut r, &mut log, 0, MS10);
        drive(&mut r, &mut log, 1, 200, MS10, |_| (87.3, 87.3, 0.8128, true));
        let (v, n) = log.of(AlarmKind::NoFill);
        assert_eq!(n, 1);
        assert!((75..=76).contains(&v[0].0), "raised at sample {}", v[0].0);
    }

    #[test]
    fn finish_run_clears_what_is_raised_and_resets() {
        let mut r = rules();
        let log = feed(&mut r, &[0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(log.count(AlarmKind::ConsecutiveMisses), 1);
        assert!(r.is_raised(AlarmKind::MissRate) && r.is_raised(AlarmKind::LowQuality));
        let outs = r.finish_run(99);
        let kinds: [AlarmKind; 3] = [outs.as_slice()[0].kind, outs.as_slice()[1].kind, outs.as_slice()[2].kind];
        assert_eq!(kinds, [AlarmKind::ConsecutiveMisses, AlarmKind::MissRate, AlarmKind::LowQuality]);
        assert!(outs.iter().all(|o| o.state == AlarmState::Cleared && o.sim_time_ns == 99));
        assert_eq!(outs.len(), 3);
        assert_eq!(r.window(), (0, 0, 0));
        assert!(r.finish_run(100).is_empty());
        // The next run starts afresh: one miss is not a run of two.
        let log = feed(&mut r, &[0, 1]);
        assert_eq!(log.count(AlarmKind::ConsecutiveMisses), 0);
    }

    #[test]
    fn outputs_hold_one_alarm_per_kind() {
        let mut o = AlarmOutputs::new();
        for kind in AlarmKind::ALL {
            assert!(o.push(AlarmOut { kind, ..AlarmOut::EMPTY }));
        }
        assert!(!o.push(AlarmOut::EMPTY));
        assert_eq!(o.len(), AlarmOutputs::CAPACITY);
    }

    #[test]
    fn gap_detector_counts_lost_messages_per_run() {
        let mut g = GapDetector::new();
        assert_eq!(g.run_id(), None);
        // A run first seen at seq 100 (a monitor joining late, or a burst that overflowed before the first
        // drain): a new run, and the 99 messages before it were not seen.
        assert_eq!(g.check(7, 100), SeqCheck::NewRun);
        assert_eq!(g.lost(), 99);
        assert_eq!(g.check(7, 101), SeqCheck::InOrder);
        assert_eq!(g.check(7, 104), SeqCheck::Gap { lost: 2 });
        assert_eq!(g.check(7, 105), SeqCheck::InOrder);
        assert_eq!(g.check(7, 105), SeqCheck::Repeated);
        assert_eq!(g.check(7, 90), SeqCheck::Repeated);
        assert_eq!(g.check(7, 106), SeqCheck::InOrder);
        assert_eq!((g.received(), g.lost()), (5, 99 + 2));
        // A restarted twin: a new run_id starting at 1 is a new run, not a gap and not a repeat.
        assert_eq!(g.check(8, 1), SeqCheck::NewRun);
        assert_eq!((g.run_id(), g.received(), g.lost()), (Some(8), 1, 0));
        assert_eq!(g.check(8, 2), SeqCheck::InOrder);
        assert_eq!(g.check(8, 10), SeqCheck::Gap { lost: 7 });
        assert_eq!(g.lost(), 7);
    }

    #[test]
    fn stale_after_the_deadline_until_the_end_of_the_run() {
        const MS: u64 = 1_000_000;
        let mut s = StaleDetector::new(500 * MS);
        assert_eq!(s.check(10_000 * MS), None, "nothing seen yet: nothing is stale");
        assert_eq!(s.next_deadline_ns(), None);
        assert_eq!(s.on_message(1000 * MS, 5, false), None);
        assert_eq!(s.next_deadline_ns(), Some(1500 * MS));
        assert_eq!(s.check(1499 * MS), None);
        let raised = s.check(1500 * MS).unwrap();
        assert_eq!(
            (raised.kind, raised.state, raised.value, raised.sim_time_ns),
            (AlarmKind::Stale, AlarmState::Raised, 0.5, 5)
        );
        assert_eq!(s.check(1600 * MS), None, "raised once");
        assert_eq!(s.next_deadline_ns(), None);
        let cleared = s.on_message(1750 * MS, 6, false).unwrap();
        assert_eq!((cleared.state, cleared.value), (AlarmState::Cleared, 0.75));
        assert!(s.check(2250 * MS).is_some(), "raised again after a clear");
        s.on_message(2300 * MS, 7, true);
        assert_eq!(s.check(9000 * MS), None, "after END_OF_RUN silence is expected");
        s.reset();
        assert_eq!(s.check(9000 * MS), None);
        assert!(!s.is_raised());
    }
}
