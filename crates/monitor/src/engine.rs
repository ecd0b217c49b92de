//! The monitor without its transport: messages in (in the twin's send order), alarm records, summaries and
//! acknowledgements out. Runs are told apart by `run_id`; the data rules are `canetwin_control::alarm`'s.

use crate::MonitorOptions;
use crate::record::{AlarmRecord, Summary, SummaryCause, round_to};
use canetwin_bus::{DriveSample, FillEvent, Message};
use canetwin_control::alarm::{
    AlarmKind, AlarmOut, AlarmOutputs, AlarmRules, AlarmState, DriveInput, FillInput, GapDetector, NO_BAR, SeqCheck,
    StaleDetector,
};

/// What the engine asks the transport to do.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Emit {
    /// Print and publish an alarm.
    Alarm(AlarmRecord),
    /// Print a summary.
    Summary(Summary),
    /// Acknowledge END_OF_RUN to the twin (it waits for this before dropping its ports).
    EndAck,
    /// A note for stderr.
    Log(String),
}

/// Counts and latencies of one run.
#[derive(Clone, Debug, Default)]
struct RunStats {
    bars: u64,
    misses: u64,
    qualified: u64,
    multiples: u64,
    latencies_us: Vec<f64>,
}

/// One twin run being followed.
struct Run {
    run_id: u64,
    rules: AlarmRules,
    fill_gaps: GapDetector,
    drive_gaps: GapDetector,
    stale: StaleDetector,
    stats: RunStats,
    last_true_rpm: f64,
    last_sim_ns: u64,
    last_dead_check_ns: Option<u64>,
}

/// The monitor's state between messages.
pub(crate) struct Engine {
    opts: MonitorOptions,
    clock: fn() -> u64,
    /// CLOCK_MONOTONIC when the monitor started: bars sent earlier (history) do not count in latencies.
    started_ns: u64,
    run: Option<Run>,
    /// The last run that ended; its late messages are ignored.
    ended: Option<u64>,
    runs_ended: u64,
    alarm_seq: u64,
    /// Chain speed per wheel rpm (m/s per rpm), learned from the fill events' chain speed.
    mps_per_rpm: f64,
}

/// The message kinds, so that a batch of both streams can be processed in send order.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Msg {
    /// A fill message.
    Fill(FillEvent),
    /// A drive message.
    Drive(DriveSample),
}

impl Msg {
    /// The twin's send time (ns): both streams come from one thread, so this is the send order.
    pub(crate) fn mono_send_ns(&self) -> u64 {
        match self {
            Msg::Fill(m) => m.mono_send_ns,
            Msg::Drive(m) => m.mono_send_ns,
        }
    }
}

fn percentile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    Some(sorted[rank - 1])
}

impl Engine {
    pub(crate) fn new(opts: MonitorOptions, clock: fn() -> u64) -> anyhow::Result<Self> {
        AlarmRules::new(opts.alarm).map_err(|e| anyhow::anyhow!("alarm parameters: {e}"))?;
        let mps_per_rpm = opts.chain_mps_per_rpm;
        Ok(Self { started_ns: clock(), opts, clock, run: None, ended: None, runs_ended: 0, alarm_seq: 0, mps_per_rpm })
    }

    /// Runs that ended with END_OF_RUN so far.
    pub(crate) fn runs_ended(&self) -> u64 {
        self.runs_ended
    }

    /// Whether a run is being followed.
    #[cfg(test)]
    pub(crate) fn active_run(&self) -> Option<u64> {
        self.run.as_ref().map(|r| r.run_id)
    }

    fn new_run(&self, run_id: u64) -> Run {
        Run {
            run_id,
            rules: AlarmRules::new(self.opts.alarm).expect("checked in Engine::new"),
            fill_gaps: GapDetector::new(),
            drive_gaps: GapDetector::new(),
            stale: StaleDetector::new(self.opts.stale_after.as_nanos() as u64),
            stats: RunStats::default(),
            last_true_rpm: 0.0,
            last_sim_ns: 0,
            last_dead_check_ns: None,
        }
    }

    /// Makes `run_id` the current run: a message of a new run ends the current one (`Replaced`). Returns
    /// `false` for late messages of a run that already ended.
    fn enter_run(&mut self, run_id: u64, out: &mut Vec<Emit>) -> bool {
        if self.run.as_ref().is_some_and(|r| r.run_id == run_id) {
            return true;
        }
        if self.ended == Some(run_id) {
            return false;
        }
        if self.run.is_some() {
            self.end_run(SummaryCause::Replaced, out);
        }
        out.push(Emit::Log(format!("run {run_id:016x}: first message")));
        self.run = Some(self.new_run(run_id));
        true
    }

    fn record(&mut self, o: &AlarmOut, run_id: u64, fill_seq: Option<u64>, sent_ns: Option<u64>, flags: u32) -> Emit {
        self.alarm_seq += 1;
        let now = (self.clock)();
        Emit::Alarm(AlarmRecord {
            kind: o.kind.name(),
            state: o.state.name(),
            seq: self.alarm_seq,
            run_id,
            fill_seq,
            bar_index: (o.bar_index != NO_BAR).then_some(o.bar_index),
            sim_time_s: round_to(o.sim_time_ns as f64 / 1e9, 9),
            value: round_to(f64::from(o.value), 6),
            unit: o.kind.unit(),
            latency_us: sent_ns.map(|s| round_to(now.saturating_sub(s) as f64 / 1e3, 3)),
            alarm_kind: o.kind,
            alarm_state: o.state,
            mono_detect_ns: now,
            sim_time_ns: o.sim_time_ns,
            flags,
        })
    }

    fn records(
        &mut self,
        outs: &AlarmOutputs,
        run_id: u64,
        fill_seq: Option<u64>,
        sent_ns: Option<u64>,
        flags: u32,
        out: &mut Vec<Emit>,
    ) {
        for o in outs {
            let e = self.record(o, run_id, fill_seq, sent_ns, flags);
            out.push(e);
        }
    }

    fn gap(&mut self, check: SeqCheck, m: &impl Message, bar: u32, fill_seq: Option<u64>, out: &mut Vec<Emit>) {
        if let SeqCheck::Gap { lost } = check {
            let o = AlarmOut {
                kind: AlarmKind::Gap,
                state: AlarmState::Event,
                sim_time_ns: m.sim_time_ns(),
                bar_index: bar,
                value: lost as f32,
            };
            let e = self.record(&o, m.run_id(), fill_seq, Some(m.mono_send_ns()), m.flags());
            out.push(e);
        }
    }

    /// One fill message.
    pub(crate) fn on_fill(&mut self, m: &FillEvent, out: &mut Vec<Emit>) {
        if !self.enter_run(m.run_id, out) {
            return;
        }
        let now = (self.clock)();
        let run = self.run.as_mut().expect("entered");
        let check = run.fill_gaps.check(m.run_id, m.seq);
        if check == SeqCheck::Repeated {
            return;
        }
        let stale = run.stale.on_message(now, m.sim_time_ns, m.is_end_of_run());
        run.last_sim_ns = run.last_sim_ns.max(m.sim_time_ns);
        let bar = if m.is_end_of_run() { NO_BAR } else { m.bar_index };
        self.gap(check, m, bar, Some(m.seq), out);
        if let Some(s) = stale {
            let e = self.record(&s, m.run_id, None, None, m.flags);
            out.push(e);
        }
        if m.is_end_of_run() {
            self.end_run(SummaryCause::EndOfRun, out);
            out.push(Emit::EndAck);
            return;
        }
        let run = self.run.as_mut().expect("entered");
        let outs = run.rules.on_fill(&FillInput { sim_time_ns: m.sim_time_ns, bar_index: m.bar_index, count: m.count });
        // Learn the chain's speed per wheel rpm (the drive samples carry rpm, not chain speed).
        let v = f64::from(m.chain_speed_mps);
        if v.is_finite() && v > self.opts.alarm.min_chain_speed_mps && run.last_true_rpm > 1.0 {
            self.mps_per_rpm += 0.2 * (v / run.last_true_rpm - self.mps_per_rpm);
        }
        let multiple = u64::from(self.opts.alarm.multiple_billets);
        let stats = &mut run.stats;
        stats.bars += 1;
        match u64::from(m.count) {
            0 => stats.misses += 1,
            c if c >= multiple => stats.multiples += 1,
            _ => stats.qualified += 1,
        }
        self.records(&outs, m.run_id, Some(m.seq), Some(m.mono_send_ns), m.flags, out);
        // Latency: send to the end of this bar's rules (the moment any of its alarms is known).
        let run = self.run.as_mut().expect("entered");
        if m.mono_send_ns >= self.started_ns {
            let done = (self.clock)();
            run.stats.latencies_us.push(done.saturating_sub(m.mono_send_ns) as f64 / 1e3);
        }
    }

    /// One drive message.
    pub(crate) fn on_drive(&mut self, m: &DriveSample, out: &mut Vec<Emit>) {
        if !self.enter_run(m.run_id, out) {
            return;
        }
        let now = (self.clock)();
        let mps_per_rpm = self.mps_per_rpm;
        let run = self.run.as_mut().expect("entered");
        let check = run.drive_gaps.check(m.run_id, m.seq);
        if check == SeqCheck::Repeated {
            return;
        }
        let stale = run.stale.on_message(now, m.sim_time_ns, false);
        run.last_sim_ns = run.last_sim_ns.max(m.sim_time_ns);
        self.gap(check, m, NO_BAR, None, out);
        if let Some(s) = stale {
            let e = self.record(&s, m.run_id, None, None, m.flags);
            out.push(e);
        }
        if m.is_end_of_run() {
            return;
        }
        let run = self.run.as_mut().expect("entered");
        if m.true_rpm.is_finite() {
            run.last_true_rpm = f64::from(m.true_rpm);
        }
        let d = DriveInput {
            sim_time_ns: m.sim_time_ns,
            setpoint_rpm: m.setpoint_rpm,
            estimated_rpm: m.estimated_rpm,
            chain_speed_mps: (f64::from(m.true_rpm) * mps_per_rpm) as f32,
            counting_active: m.counting_active(),
        };
        let outs = run.rules.on_drive(&d);
        self.records(&outs, m.run_id, None, Some(m.mono_send_ns), m.flags, out);
    }

    /// The deadline check: raises `stale` once no message came for the deadline.
    pub(crate) fn on_tick(&mut self, out: &mut Vec<Emit>) {
        let now = (self.clock)();
        let Some(run) = self.run.as_mut() else { return };
        if let Some(s) = run.stale.check(now) {
            let run_id = run.run_id;
            let e = self.record(&s, run_id, None, None, 0);
            out.push(e);
        }
    }

    /// Whether the transport should look for the twin's dead node now: while `stale` is raised, at most once
    /// per deadline.
    pub(crate) fn wants_dead_check(&mut self) -> bool {
        let now = (self.clock)();
        let every = self.opts.stale_after.as_nanos() as u64;
        let Some(run) = self.run.as_mut() else { return false };
        if !run.stale.is_raised() || run.last_dead_check_ns.is_some_and(|t| now < t.saturating_add(every)) {
            return false;
        }
        run.last_dead_check_ns = Some(now);
        true
    }

    /// Whether a run is being followed and nothing of it came for at least `d`.
    pub(crate) fn silent_for(&self, d: std::time::Duration) -> bool {
        let now = (self.clock)();
        self.run.as_ref().is_some_and(|r| r.stale.silence_ns(now).is_some_and(|s| s >= d.as_nanos() as u64))
    }

    /// The twin's node is dead: `twin_lost`, and the run ends.
    pub(crate) fn on_twin_dead(&mut self, out: &mut Vec<Emit>) {
        let now = (self.clock)();
        let Some(run) = self.run.as_ref() else { return };
        let silence = run.stale.silence_ns(now).unwrap_or(0);
        let o = AlarmOut {
            kind: AlarmKind::TwinLost,
            state: AlarmState::Event,
            sim_time_ns: run.last_sim_ns,
            bar_index: NO_BAR,
            value: (silence as f64 / 1e9) as f32,
        };
        let e = self.record(&o, run.run_id, None, None, 0);
        out.push(e);
        self.end_run(SummaryCause::TwinLost, out);
    }

    /// The current run's summary so far.
    pub(crate) fn summary(&self, cause: SummaryCause) -> Option<Summary> {
        let run = self.run.as_ref()?;
        let s = &run.stats;
        let mut lat = s.latencies_us.clone();
        lat.sort_by(f64::total_cmp);
        let frac = |k: u64| (s.bars > 0).then(|| round_to(k as f64 / s.bars as f64, 6));
        let us = |v: Option<f64>| v.map(|x| round_to(x, 3));
        Some(Summary {
            kind: "summary",
            run_id: run.run_id,
            bars: s.bars,
            sq: frac(s.qualified),
            se: frac(s.misses),
            sm: frac(s.multiples),
            misses: s.misses,
            lost: run.fill_gaps.lost() + run.drive_gaps.lost(),
            latency_p50_us: us(percentile(&lat, 0.5)),
            latency_p99_us: us(percentile(&lat, 0.99)),
            latency_max_us: us(lat.last().copied()),
            cause,
            latency_samples: lat.len(),
        })
    }

    /// Ends the current run: clears what is raised, writes its summary.
    fn end_run(&mut self, cause: SummaryCause, out: &mut Vec<Emit>) {
        let now = (self.clock)();
        let Some(run) = self.run.as_mut() else { return };
        let run_id = run.run_id;
        let sim = run.last_sim_ns;
        let cleared = run.rules.finish_run(sim);
        let stale_cleared = run.stale.is_raised().then(|| AlarmOut {
            kind: AlarmKind::Stale,
            state: AlarmState::Cleared,
            sim_time_ns: sim,
            bar_index: NO_BAR,
            value: (run.stale.silence_ns(now).unwrap_or(0) as f64 / 1e9) as f32,
        });
        self.records(&cleared, run_id, None, None, 0, out);
        if let Some(s) = stale_cleared {
            let e = self.record(&s, run_id, None, None, 0);
            out.push(e);
        }
        if let Some(s) = self.summary(cause) {
            out.push(Emit::Summary(s));
        }
        if cause == SummaryCause::EndOfRun {
            self.runs_ended += 1;
        }
        self.ended = Some(run_id);
        self.run = None;
    }

    /// The monitor exits: the current run's summary (its alarms stay as they are).
    pub(crate) fn finish(&mut self, out: &mut Vec<Emit>) {
        if let Some(s) = self.summary(SummaryCause::Exit) {
            out.push(Emit::Summary(s));
        }
    }

    /// When the next deadline falls (CLOCK_MONOTONIC ns), if one is armed.
    pub(crate) fn next_deadline_ns(&self) -> Option<u64> {
        self.run.as_ref().and_then(|r| r.stale.next_deadline_ns())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use canetwin_bus::flags;
    use std::cell::Cell;

    thread_local! {
        static NOW: Cell<u64> = const { Cell::new(1_000_000_000) };
    }
    fn now() -> u64 {
        NOW.with(Cell::get)
    }
    fn advance(ns: u64) {
        NOW.with(|c| c.set(c.get() + ns));
    }

    fn engine() -> Engine {
        Engine::new(MonitorOptions::default(), now).unwrap()
    }

    fn fill(run_id: u64, seq: u64, count: u32) -> FillEvent {
        FillEvent {
            seq,
            run_id,
            sim_time_ns: seq * 250_000_000,
            mono_send_ns: now(),
            bar_index: (seq % 23) as u32,
            bar_pass: seq as u32,
            count,
            box_remaining: 100,
            chain_speed_mps: 0.8128,
            flags: flags::COUNTING_ACTIVE,
        }
    }

    fn alarms(out: &[Emit]) -> Vec<(&'static str, &'static str, Option<u64>)> {
        out.iter()
            .filter_map(|e| match e {
                Emit::Alarm(a) => Some((a.kind, a.state, a.fill_seq)),
                _ => None,
            })
            .collect()
    }

    fn summaries(out: &[Emit]) -> Vec<Summary> {
        out.iter()
            .filter_map(|e| match e {
                Emit::Summary(s) => Some(s.clone()),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn misses_gaps_end_of_run_and_a_new_run() {
        let mut e = engine();
        let mut out = Vec::new();
        for (seq, count) in [(1, 1), (2, 0), (3, 2), (6, 1), (7, 3)] {
            advance(1_000);
            e.on_fill(&fill(7, seq, count), &mut out);
        }
        assert_eq!(
            alarms(&out),
            [("miss", "event", Some(2)), ("gap", "event", Some(6)), ("multiple", "event", Some(7))]
        );
        let gap =
            out.iter().find_map(|x| if let Emit::Alarm(a) = x { (a.kind == "gap").then_some(a.value) } else { None });
        assert_eq!(gap, Some(2.0));
        // END_OF_RUN: summary and acknowledgement; the run's late messages are ignored.
        out.clear();
        let end = FillEvent { flags: flags::END_OF_RUN, bar_index: NO_BAR, count: 0, ..fill(7, 8, 0) };
        e.on_fill(&end, &mut out);
        let s = summaries(&out);
        assert_eq!(s.len(), 1);
        assert_eq!((s[0].bars, s[0].misses, s[0].lost, s[0].cause), (5, 1, 2, SummaryCause::EndOfRun));
        assert_eq!((s[0].sq, s[0].se, s[0].sm), (Some(0.6), Some(0.2), Some(0.2)));
        assert_eq!(s[0].latency_samples, 5);
        assert!(out.contains(&Emit::EndAck));
        assert!(alarms(&out).is_empty(), "END_OF_RUN is not a bar: no miss");
        assert_eq!((e.runs_ended(), e.active_run()), (1, None));
        out.clear();
        e.on_fill(&fill(7, 9, 0), &mut out);
        assert!(out.is_empty(), "late message of the ended run");
        // A restarted twin: a new run from seq 1, no gap.
        e.on_fill(&fill(8, 1, 0), &mut out);
        e.on_fill(&fill(8, 2, 0), &mut out);
        assert_eq!(
            alarms(&out),
            [("miss", "event", Some(1)), ("miss", "event", Some(2)), ("consecutive_misses", "raised", Some(2))]
        );
        assert_eq!(e.active_run(), Some(8));
        // Another run replaces it: its raised alarm clears, its summary comes out.
        out.clear();
        e.on_fill(&fill(9, 1, 1), &mut out);
        assert_eq!(alarms(&out), [("consecutive_misses", "cleared", None)]);
        assert_eq!(summaries(&out)[0].cause, SummaryCause::Replaced);
    }

    #[test]
    fn stale_and_twin_lost() {
        let mut e = engine();
        let mut out = Vec::new();
        e.on_fill(&fill(5, 1, 1), &mut out);
        advance(499_000_000);
        e.on_tick(&mut out);
        assert!(!e.wants_dead_check());
        advance(1_000_000);
        e.on_tick(&mut out);
        assert_eq!(alarms(&out), [("stale", "raised", None)]);
        assert!(e.wants_dead_check());
        assert!(!e.wants_dead_check(), "at most once per deadline");
        assert!(e.silent_for(std::time::Duration::from_millis(500)));
        assert!(!e.silent_for(std::time::Duration::from_millis(501)));
        advance(500_000_000);
        assert!(e.wants_dead_check());
        // A message clears it.
        e.on_fill(&fill(5, 2, 1), &mut out);
        assert_eq!(alarms(&out)[1], ("stale", "cleared", None));
        // Silent again, and the node is found dead: twin_lost, stale cleared by the end of the run, summary.
        out.clear();
        advance(600_000_000);
        e.on_tick(&mut out);
        e.on_twin_dead(&mut out);
        assert_eq!(alarms(&out), [("stale", "raised", None), ("twin_lost", "event", None), ("stale", "cleared", None)]);
        assert_eq!(summaries(&out)[0].cause, SummaryCause::TwinLost);
        assert_eq!(e.active_run(), None);
        assert_eq!(e.next_deadline_ns(), None);
    }

    #[test]
    fn drive_rules_use_the_learned_chain_speed() {
        let mut e = engine();
        let mut out = Vec::new();
        let drive = |seq: u64, t_ns: u64| DriveSample {
            seq,
            run_id: 3,
            sim_time_ns: t_ns,
            mono_send_ns: now(),
            setpoint_rpm: 87.3,
            estimated_rpm: 87.3,
            true_rpm: 87.3,
            flags: flags::COUNTING_ACTIVE,
            ..DriveSample::default()
        };
        e.on_drive(&drive(1, 0), &mut out);
        e.on_fill(&FillEvent { sim_time_ns: 0, ..fill(3, 1, 1) }, &mut out);
        // Fills stop; the chain goes on at 0.8128 m/s: no_fill after 3 bar periods (0.75 s) of drive samples.
        for k in 1..=100u64 {
            e.on_drive(&drive(k + 1, k * 10_000_000), &mut out);
        }
        let raised: Vec<_> = out
            .iter()
            .filter_map(|x| match x {
                Emit::Alarm(a) if a.kind == "no_fill" => Some(a.sim_time_s),
                _ => None,
            })
            .collect();
        assert_eq!(raised.len(), 1);
        assert!((raised[0] - 0.75).abs() <= 0.021, "{raised:?}");
    }
}
