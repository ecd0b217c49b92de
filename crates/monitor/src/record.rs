//! What the monitor reports: alarm lines and summary lines, as JSON (`--json`, the keys of `spec/bus.md`) or as
//! text for a person.

use canetwin_control::alarm::{AlarmKind, AlarmState};
use serde::Serialize;
use std::fmt;

/// One alarm as the monitor prints it. The serialized keys are exactly the spec's: `kind`, `state`, `seq`,
/// `run_id`, `fill_seq`, `bar_index`, `sim_time_s`, `value`, `unit`, `latency_us`; "none" is `null`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AlarmRecord {
    /// `miss`, `consecutive_misses`, ... (the spec's names).
    pub kind: &'static str,
    /// `raised`, `cleared` or `event`.
    pub state: &'static str,
    /// The alarm's number on the monitor's alarm stream (+1 per alarm, from 1).
    pub seq: u64,
    /// The twin run.
    pub run_id: u64,
    /// `seq` of the fill event that fired it (`null` for drive and transport alarms).
    pub fill_seq: Option<u64>,
    /// The bar that fired it (`null` if none).
    pub bar_index: Option<u32>,
    /// Simulated time of the message that fired it (s).
    pub sim_time_s: f64,
    /// The rule's value, in `unit`.
    pub value: f64,
    /// Unit of `value` (`billets`, `bars`, `fraction`, `bar_periods`, `s`, `messages`).
    pub unit: &'static str,
    /// Time from the twin's send (`mono_send_ns`) of the message that fired it to the monitor's detection, on
    /// CLOCK_MONOTONIC (µs; `null` for alarms no message fired: `stale`, `twin_lost`).
    pub latency_us: Option<f64>,
    /// The kind.
    #[serde(skip)]
    pub alarm_kind: AlarmKind,
    /// The state.
    #[serde(skip)]
    pub alarm_state: AlarmState,
    /// CLOCK_MONOTONIC at detection (ns).
    #[serde(skip)]
    pub mono_detect_ns: u64,
    /// Simulated time (ns).
    #[serde(skip)]
    pub sim_time_ns: u64,
    /// Flags of the message that fired it.
    #[serde(skip)]
    pub flags: u32,
}

/// Why a summary was written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SummaryCause {
    /// The twin sent END_OF_RUN.
    EndOfRun,
    /// The twin's node died (`twin_lost`).
    TwinLost,
    /// A new run began before this one ended.
    Replaced,
    /// `--summary-every`.
    Periodic,
    /// The monitor is exiting (signal or stop).
    Exit,
}

/// The statistics of one run. Serialized with exactly `kind` ("summary"), `run_id`, `bars`, `sq`, `se`, `sm`,
/// `misses`, `lost`, `latency_p50_us`, `latency_p99_us`, `latency_max_us`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Always "summary".
    pub kind: &'static str,
    /// The twin run.
    pub run_id: u64,
    /// Bars received (END_OF_RUN markers not counted).
    pub bars: u64,
    /// Qualified bars (1 up to the multiple level, default 1–2 billets), fraction (`null` without bars).
    pub sq: Option<f64>,
    /// Empty bars (misses), fraction.
    pub se: Option<f64>,
    /// Multiples (default 3 or more billets), fraction.
    pub sm: Option<f64>,
    /// Empty bars, count.
    pub misses: u64,
    /// Messages lost on the fill and drive streams (jumps in `seq`).
    pub lost: u64,
    /// Median fill-event latency, send to detection (µs; over the bars sent after the monitor started).
    pub latency_p50_us: Option<f64>,
    /// 99th percentile of the same (µs).
    pub latency_p99_us: Option<f64>,
    /// Largest (µs).
    pub latency_max_us: Option<f64>,
    /// Why it was written.
    #[serde(skip)]
    pub cause: SummaryCause,
    /// Fill-event latencies behind the percentiles, count.
    #[serde(skip)]
    pub latency_samples: usize,
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_owned(), |x| format!("{x:.digits$}"))
}

impl fmt::Display for AlarmRecord {
    /// One line for a person, e.g. `miss event  run 88123 bar 3 (fill 512) t=12.340 s: 0 billets [9.8 µs]`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:<18} {:<7} run {:016x}", self.kind, self.state, self.run_id)?;
        if let Some(bar) = self.bar_index {
            write!(f, " bar {bar}")?;
        }
        if let Some(seq) = self.fill_seq {
            write!(f, " (fill {seq})")?;
        }
        write!(f, " t={:.3} s: {} {}", self.sim_time_s, self.value, self.unit)?;
        if let Some(l) = self.latency_us {
            write!(f, " [{l:.1} µs]")?;
        }
        Ok(())
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "summary ({:?}) run {:016x}: {} bars, Sq {} Se {} Sm {}, {} misses, {} lost; latency p50 {} p99 {} max {} µs",
            self.cause,
            self.run_id,
            self.bars,
            opt(self.sq, 3),
            opt(self.se, 3),
            opt(self.sm, 3),
            self.misses,
            self.lost,
            opt(self.latency_p50_us, 1),
            opt(self.latency_p99_us, 1),
            opt(self.latency_max_us, 1),
        )
    }
}

/// Rounds to `digits` decimals (keeps JSON free of f32 noise such as 0.15000000596).
pub(crate) fn round_to(x: f64, digits: i32) -> f64 {
    if !x.is_finite() {
        return x;
    }
    let s = 10f64.powi(digits);
    (x * s).round() / s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alarm_json_has_exactly_the_spec_keys() {
        let r = AlarmRecord {
            kind: "miss",
            state: "event",
            seq: 17,
            run_id: 88123,
            fill_seq: Some(512),
            bar_index: Some(3),
            sim_time_s: 12.34,
            value: 0.0,
            unit: "billets",
            latency_us: Some(9.8),
            alarm_kind: AlarmKind::Miss,
            alarm_state: AlarmState::Event,
            mono_detect_ns: 1,
            sim_time_ns: 12_340_000_000,
            flags: 1,
        };
        assert_eq!(
            serde_json::to_string(&r).unwrap(),
            r#"{"kind":"miss","state":"event","seq":17,"run_id":88123,"fill_seq":512,"bar_index":3,"sim_time_s":12.34,"value":0.0,"unit":"billets","latency_us":9.8}"#
        );
        let none = AlarmRecord { fill_seq: None, bar_index: None, latency_us: None, ..r };
        let v: serde_json::Value = serde_json::from_str(&serde_json::to_string(&none).unwrap()).unwrap();
        assert!(v["fill_seq"].is_null() && v["bar_index"].is_null() && v["latency_us"].is_null());
        assert_eq!(v.as_object().unwrap().len(), 10);
    }

    #[test]
    fn summary_json_has_exactly_the_spec_keys() {
        let s = Summary {
            kind: "summary",
            run_id: 88123,
            bars: 284,
            sq: Some(0.87),
            se: Some(0.08),
            sm: Some(0.05),
            misses: 23,
            lost: 0,
            latency_p50_us: Some(8.1),
            latency_p99_us: Some(40.2),
            latency_max_us: Some(180.0),
            cause: SummaryCause::EndOfRun,
            latency_samples: 284,
        };
        assert_eq!(
            serde_json::to_string(&s).unwrap(),
            r#"{"kind":"summary","run_id":88123,"bars":284,"sq":0.87,"se":0.08,"sm":0.05,"misses":23,"lost":0,"latency_p50_us":8.1,"latency_p99_us":40.2,"latency_max_us":180.0}"#
        );
        assert!(s.to_string().contains("284 bars"));
    }

    #[test]
    fn rounding_drops_float_noise() {
        assert_eq!(round_to(f64::from(0.15f32), 6), 0.15);
        assert_eq!(round_to(12.340_000_000_1, 9), 12.34);
        assert!(round_to(f64::NAN, 3).is_nan());
    }
}
