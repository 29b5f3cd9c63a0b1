//! The run's event log (`events.jsonl`): the launcher's own events (injections, exits,
//! restarts) and those its children report (detections, reconfigurations, rejoins, safe-mode
//! changes), in one [`Event`] type; [`EventLog::finish`] orders them and adds the detection
//! latencies.

use shoal_core::event::{Event, EventKind, LossCause, Source};
use shoal_core::faults::{Action, Target};
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// How far after a detection the launcher's own view of the death may be timestamped and still
/// be the death it detected: both wake on the same kernel event, the launcher's `wait` thread a
/// little later at times.
const EXIT_AFTER_DETECTION_NS: u64 = 5_000_000;

/// How long before a deadline detection an exit of the same process may be and still be the
/// death it detected (a remote vehicle's: its coordinator saw silence, its host the exit).
const SILENT_AFTER_EXIT_NS: u64 = 5_000_000_000;

/// The run's events. Every entry has its simulation time (`t_s`, `t_sim_s`) and its wall time
/// since the start of the run (`wall_s`), and where it applies `process` / `vehicle_id`;
/// detections carry `detection_latency_ms` from the matching injection (or the exit the
/// launcher saw, for a process killed from outside).
#[derive(Debug)]
pub struct EventLog {
    /// Entries in order.
    pub entries: Vec<Event>,
    /// CLOCK_MONOTONIC of the run's start, ns.
    pub t0_ns: u64,
    /// Latest simulated time known to the launcher, s.
    pub t_sim_s: f64,
    /// A host whose coordinator runs elsewhere (no coordinator reports its time here): the
    /// latest simulated time its relayed commands carried, as an `f64`'s bits.
    pub relayed_t_s: Option<Arc<AtomicU64>>,
}

impl EventLog {
    /// An empty log for a run started at `t0_ns`.
    pub fn new(t0_ns: u64) -> Self {
        Self {
            entries: Vec::new(),
            t0_ns,
            t_sim_s: 0.0,
            relayed_t_s: None,
        }
    }

    /// The latest simulated time the launcher knows of, s.
    fn known_t_s(&self) -> f64 {
        let relayed = self
            .relayed_t_s
            .as_ref()
            .map_or(0.0, |t| f64::from_bits(t.load(Ordering::Relaxed)));
        self.t_sim_s.max(relayed)
    }

    fn push(&mut self, mut e: Event) {
        e.wall_s = e.wall_ns.saturating_sub(self.t0_ns) as f64 / 1e9;
        tracing::debug!(event = ?e, "event");
        self.entries.push(e);
    }

    /// Records a launcher-side event about `about` that happened at CLOCK_MONOTONIC `wall_ns`,
    /// at simulation time `t_s` (None: the latest the launcher knows of).
    pub fn record_at(
        &mut self,
        kind: EventKind,
        about: Option<Target>,
        t_s: Option<f64>,
        wall_ns: u64,
    ) {
        let vehicle_id = match about {
            Some(Target::Vehicle(id)) => Some(id),
            _ => None,
        };
        let t_s = t_s.unwrap_or_else(|| self.known_t_s());
        let mut e = Event::new(kind, Source::Launcher, t_s, wall_ns, vehicle_id);
        e.process = about;
        self.push(e);
    }

    /// Records a launcher-side event happening now.
    pub fn record(&mut self, kind: EventKind, about: Option<Target>, t_s: Option<f64>) {
        self.record_at(kind, about, t_s, shoal_ipc::clock::monotonic_ns());
    }

    /// Records an event a child reported (it carries its own `wall_ns` and `t_s`).
    pub fn record_child(&mut self, mut e: Event, from: Target) {
        e.reported_by = Some(from);
        e.t_sim_s = e.t_s;
        self.push(e);
    }

    /// Orders the log by time and adds detection latencies. Each `fault_detected` and each
    /// `safe_mode` switch-on gets `detection_latency_ms`: for a death, from the process's exit
    /// as the launcher's `wait` saw it (up to 5 ms after the detection is accepted: both wake
    /// on the same kernel event); for a hang, from the SIGSTOP; for a silence with no SIGSTOP,
    /// from an exit up to 5 s before it (a remote vehicle's, seen by its own host). `since_fault_ms` is measured
    /// from the injection itself (the kill or stop) when the launcher injected it.
    pub fn finish(&mut self) {
        self.entries.sort_by_key(|e| e.wall_ns);
        let mut injected: HashMap<Target, u64> = HashMap::new();
        let mut latencies: Vec<(usize, Option<u64>, Option<u64>)> = Vec::new();
        for (i, e) in self.entries.iter().enumerate() {
            let (Some(who), t) = (e.subject(), e.wall_ns) else {
                continue;
            };
            let (detection, death) = match &e.kind {
                EventKind::FaultInjected {
                    action: Action::Kill | Action::Stop,
                    ..
                } => {
                    injected.insert(who, t);
                    continue;
                }
                EventKind::FaultDetected { cause, .. } => (true, *cause == LossCause::Exited),
                EventKind::SafeMode { on: true, .. } => (false, true),
                _ => continue,
            };
            let inj = injected.get(&who).copied();
            let exit = self
                .entries
                .iter()
                .filter(|x| {
                    matches!(x.kind, EventKind::ProcessExited { .. }) && x.subject() == Some(who)
                })
                .map(|x| x.wall_ns)
                .filter(|&x| x <= t + EXIT_AFTER_DETECTION_NS && inj.is_none_or(|inj| x >= inj))
                .max();
            // A silent vehicle whose process had exited (on another host, where the
            // coordinator cannot watch it) is timed from that exit.
            let silent_exit = exit.filter(|&x| x <= t && t - x <= SILENT_AFTER_EXIT_NS);
            let reference = if death {
                exit.or(inj)
            } else {
                inj.or(silent_exit)
            };
            latencies.push((i, reference, inj));
            if detection {
                injected.remove(&who);
            }
        }
        let ms = |from: u64, to: u64| to.saturating_sub(from) as f64 / 1e6;
        for (i, reference, inj) in latencies {
            let e = &mut self.entries[i];
            e.detection_latency_ms = reference.map(|r| ms(r, e.wall_ns));
            e.since_fault_ms = inj.map(|r| ms(r, e.wall_ns));
        }
    }

    /// `events.jsonl`: one JSON object per line.
    pub fn jsonl(&self) -> serde_json::Result<String> {
        let mut out = String::new();
        for e in &self.entries {
            out.push_str(&serde_json::to_string(e)?);
            out.push('\n');
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn detected(log: &mut EventLog, vehicle: u32, cause: LossCause, wall_ns: u64) {
        let e = Event::new(
            EventKind::FaultDetected {
                cause,
                detail: None,
            },
            Source::Coordinator,
            61.0,
            wall_ns,
            Some(vehicle),
        );
        log.record_child(e, Target::Coordinator);
    }

    fn exited(log: &mut EventLog, who: Target, wall_ns: u64) {
        log.record_at(
            EventKind::ProcessExited {
                status: "killed by signal 9".into(),
                pid: 1,
            },
            Some(who),
            None,
            wall_ns,
        );
    }

    fn injected(log: &mut EventLog, who: Target, action: Action, wall_ns: u64) {
        log.record_at(
            EventKind::FaultInjected {
                action,
                pid: Some(1),
            },
            Some(who),
            Some(60.0),
            wall_ns,
        );
    }

    fn find(log: &EventLog, kind: &str) -> Vec<Event> {
        log.entries
            .iter()
            .filter(|e| e.kind_name() == kind)
            .cloned()
            .collect()
    }

    #[test]
    fn a_kill_is_timed_from_the_exit_the_launcher_saw_and_from_the_injection() {
        let t0 = 1_000 * MS;
        let mut log = EventLog::new(t0);
        let v3 = Target::Vehicle(3);
        injected(&mut log, v3, Action::Kill, t0 + 10 * MS);
        // The launcher's wait thread saw the exit 2 ms after the kill; the coordinator's
        // detection came 0.5 ms later, reported out of order.
        detected(&mut log, 3, LossCause::Exited, t0 + 12 * MS + MS / 2);
        exited(&mut log, v3, t0 + 12 * MS);
        log.finish();
        assert!(log.entries.windows(2).all(|w| w[0].wall_ns <= w[1].wall_ns));
        let d = &find(&log, "fault_detected")[0];
        assert_eq!(d.detection_latency_ms, Some(0.5));
        assert_eq!(d.since_fault_ms, Some(2.5));
        assert_eq!(d.reported_by, Some(Target::Coordinator));
        assert_eq!(d.wall_s, 0.0125);
        let k = &find(&log, "fault_injected")[0];
        assert_eq!((k.t_s, k.t_sim_s, k.process), (60.0, 60.0, Some(v3)));
        assert_eq!(k.vehicle_id, Some(3));
    }

    #[test]
    fn an_exit_seen_just_after_the_detection_still_counts_but_one_long_after_does_not() {
        let mut log = EventLog::new(0);
        let v2 = Target::Vehicle(2);
        detected(&mut log, 2, LossCause::Exited, 100 * MS);
        exited(&mut log, v2, 103 * MS);
        log.finish();
        // Both wake on the same kernel event: the detection does not predate the death.
        assert_eq!(
            find(&log, "fault_detected")[0].detection_latency_ms,
            Some(0.0)
        );
        let mut log = EventLog::new(0);
        detected(&mut log, 2, LossCause::Exited, 100 * MS);
        exited(&mut log, v2, 200 * MS);
        log.finish();
        let d = &find(&log, "fault_detected")[0];
        assert_eq!((d.detection_latency_ms, d.since_fault_ms), (None, None));
    }

    #[test]
    fn a_hang_is_timed_from_the_sigstop_and_an_exit_before_the_injection_is_ignored() {
        let mut log = EventLog::new(0);
        let v4 = Target::Vehicle(4);
        exited(&mut log, v4, 5 * MS);
        injected(&mut log, v4, Action::Stop, 50 * MS);
        detected(&mut log, 4, LossCause::Deadline, 310 * MS);
        log.finish();
        let d = &find(&log, "fault_detected")[0];
        assert_eq!(d.detection_latency_ms, Some(260.0));
        assert_eq!(d.since_fault_ms, Some(260.0));
        // The next detection of the same vehicle has no injection left to be timed from.
        detected(&mut log, 4, LossCause::Deadline, 900 * MS);
        log.finish();
        let later = find(&log, "fault_detected");
        assert_eq!(later[1].since_fault_ms, None);
    }

    #[test]
    fn a_silence_after_an_exit_seen_elsewhere_is_timed_from_the_exit_and_an_old_exit_is_not() {
        let mut log = EventLog::new(0);
        exited(&mut log, Target::Vehicle(5), 100 * MS);
        detected(&mut log, 5, LossCause::Deadline, 160 * MS);
        log.finish();
        let d = &find(&log, "fault_detected")[0];
        assert_eq!(
            (d.detection_latency_ms, d.since_fault_ms),
            (Some(60.0), None)
        );
        let mut log = EventLog::new(0);
        exited(&mut log, Target::Vehicle(5), 100 * MS);
        detected(&mut log, 5, LossCause::Deadline, 6_000 * MS);
        log.finish();
        assert_eq!(find(&log, "fault_detected")[0].detection_latency_ms, None);
    }

    #[test]
    fn a_safe_mode_switch_on_is_timed_from_the_coordinators_death_and_a_switch_off_is_not() {
        let mut log = EventLog::new(0);
        injected(&mut log, Target::Coordinator, Action::Kill, 10 * MS);
        exited(&mut log, Target::Coordinator, 11 * MS);
        for (on, wall) in [(true, 12 * MS), (false, 900 * MS)] {
            let e = Event::new(
                EventKind::SafeMode {
                    on,
                    detail: String::new(),
                },
                Source::Vehicle,
                80.0,
                wall,
                Some(1),
            );
            log.record_child(e, Target::Vehicle(1));
        }
        log.finish();
        let safe = find(&log, "safe_mode");
        assert_eq!(safe[0].detection_latency_ms, Some(1.0));
        assert_eq!(safe[0].since_fault_ms, Some(2.0));
        assert_eq!(safe[1].detection_latency_ms, None);
    }

    #[test]
    fn on_a_host_without_its_coordinator_an_exit_takes_the_time_of_the_latest_relayed_command() {
        let mut log = EventLog::new(0);
        let relayed = Arc::new(AtomicU64::new(0));
        log.relayed_t_s = Some(relayed.clone());
        relayed.store(14.43_f64.to_bits(), Ordering::Relaxed);
        exited(&mut log, Target::Vehicle(5), MS);
        assert_eq!(log.entries[0].t_s, 14.43);
        // A time reported here that is later still wins.
        log.t_sim_s = 20.0;
        exited(&mut log, Target::Vehicle(4), 2 * MS);
        assert_eq!(log.entries[1].t_s, 20.0);
    }

    #[test]
    fn a_launcher_event_without_a_time_takes_the_latest_simulated_time_and_jsonl_has_a_line_each() {
        let mut log = EventLog::new(0);
        log.t_sim_s = 42.5;
        exited(&mut log, Target::Coordinator, MS);
        log.record(EventKind::RestartLimit { restarts: 3 }, None, None);
        assert_eq!(log.entries[0].t_s, 42.5);
        assert_eq!(log.entries[0].vehicle_id, None);
        let text = log.jsonl().unwrap();
        assert_eq!(text.lines().count(), 2);
        for line in text.lines() {
            let back: Event = serde_json::from_str(line).unwrap();
            assert_eq!(back.t_sim_s, 42.5);
        }
    }
}
