//! `canetwin monitor`: the real-time monitor process (crates/monitor): subscribes to a twin's fill and
//! drive streams over iceoryx2, applies the alarm rules of `spec/bus.md`, prints alarms and summaries.

use anyhow::{Result, bail};
use canetwin_monitor::MonitorOptions;

/// Arguments of `canetwin monitor`.
#[derive(clap::Args, Clone)]
pub struct Args {
    /// The bus instance (services `canetwin/<instance>/...`).
    #[arg(long, default_value = "default")]
    pub instance: String,
    /// One JSON object per line on stdout (the spec's keys); logs go to stderr.
    #[arg(long)]
    pub json: bool,
    /// Bars in the rolling window of `miss_rate` and `low_quality` (default 20).
    #[arg(long)]
    pub window: Option<usize>,
    /// `consecutive_misses`: bars in a row with 0 billets (default 2).
    #[arg(long = "consecutive")]
    pub consecutive: Option<u32>,
    /// `stale`: wall-clock deadline without any message (s; default 0.5).
    #[arg(long = "stale-after", default_value_t = 0.5)]
    pub stale_after: f64,
    /// Print the current run's summary this often (s).
    #[arg(long = "summary-every")]
    pub summary_every: Option<f64>,
    /// Exit after this many runs have ended (END_OF_RUN); default: until SIGINT/SIGTERM.
    #[arg(long = "runs")]
    pub runs: Option<u64>,
}

/// Runs the verb.
pub fn run(a: Args) -> Result<()> {
    let mut o = MonitorOptions { instance: a.instance.clone(), json: a.json, max_runs: a.runs, ..Default::default() };
    if let Some(w) = a.window {
        o.alarm.window_bars = w;
    }
    if let Some(k) = a.consecutive {
        o.alarm.consecutive_misses = k;
    }
    o.stale_after = crate::output::duration_flag("--stale-after", a.stale_after)?;
    if let Some(s) = a.summary_every {
        o.summary_every = Some(crate::output::duration_flag("--summary-every", s)?);
    }
    if let Err(e) = o.alarm.validate() {
        bail!("--window/--consecutive: {e}");
    }
    let stdout = std::io::stdout();
    let mut lock = stdout.lock();
    let report = canetwin_monitor::run(&o, &mut lock)?;
    eprintln!("monitor: {} alarms; exit: {:?}", report.alarms, report.exit);
    Ok(())
}
