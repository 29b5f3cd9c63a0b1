//! `events.jsonl`: one [`Event`] per line, the run's faults and the fleet's answers to them.
//! The coordinator (detections, reconfigurations, rejoins), the vehicles (safe-mode changes)
//! and the launcher (injections, exits, restarts) all build this one type; the launcher's log
//! orders the entries and adds the wall time since the start and the detection latencies.

use crate::faults::{Action, Target};
use serde::{Deserialize, Serialize};

/// Who reported an event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// `shoal run` itself.
    Launcher,
    /// The coordinator process.
    Coordinator,
    /// A vehicle process.
    Vehicle,
}

/// Why the coordinator declared a vehicle lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LossCause {
    /// Its process exited (seen through a pidfd).
    Exited,
    /// It was silent past the hang deadline.
    Deadline,
    /// It sent a message that failed validation (a value out of bounds, another vehicle's
    /// id, a sequence number going back, a process not its own): quarantined.
    Invalid,
}

impl LossCause {
    /// Its code in a replay record ([`crate::record::TickRecord`]).
    pub fn code(self) -> u8 {
        match self {
            LossCause::Exited => 0,
            LossCause::Deadline => 1,
            LossCause::Invalid => 2,
        }
    }

    /// The cause of a replay record's code.
    pub fn of_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(LossCause::Exited),
            1 => Some(LossCause::Deadline),
            2 => Some(LossCause::Invalid),
            _ => None,
        }
    }
}

/// What happened, with the fields of its kind (`kind` in the JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EventKind {
    /// The launcher injected a fault (a signal, or a restart of a process not running).
    FaultInjected {
        /// What was done.
        action: Action,
        /// The pid it was done to (none for a restart: the new process has its own event).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pid: Option<u32>,
    },
    /// A fault was not injected (its target was not running, or a restart target was).
    FaultSkipped {
        /// What was not done.
        action: Action,
        /// Why.
        detail: String,
    },
    /// A child process exited unsuccessfully (as the launcher's `wait` saw it).
    ProcessExited {
        /// Its status in words ("killed by signal 9").
        status: String,
        /// Its pid.
        pid: u32,
    },
    /// The coordinator declared a vehicle lost.
    FaultDetected {
        /// How it noticed.
        cause: LossCause,
        /// What was wrong with its message (`invalid`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        detail: Option<String>,
    },
    /// The coordinator re-derived the formation for the active vehicles.
    Reconfigured {
        /// Active vehicles.
        n_active: usize,
        /// Their ids.
        active: Vec<u32>,
    },
    /// A lost vehicle is part of the formation again.
    Rejoined {
        /// The incarnation of the process that rejoined.
        incarnation: Option<u32>,
    },
    /// Lockstep: a vehicle a fault was to bring back at this tick (the end of its stop
    /// window, its restart) did not send its state in time; the fleet went on without it.
    RejoinMissed {
        /// How long the fleet waited for it, ms (wall).
        waited_ms: u64,
    },
    /// A vehicle entered (`on`) or left safe mode (zero surge force, hold heading).
    SafeMode {
        /// True: entered.
        on: bool,
        /// Why ("coordinator process exited", ...).
        detail: String,
    },
    /// The launcher started a process again.
    Restarted {
        /// Its incarnation (1 for the first restart).
        incarnation: u32,
        /// Its pid.
        pid: u32,
    },
    /// A restart failed.
    RestartFailed {
        /// Why.
        detail: String,
    },
    /// A process failed again after its last allowed restart.
    RestartLimit {
        /// Restarts it had.
        restarts: u32,
    },
}

/// One line of `events.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// What happened.
    #[serde(flatten)]
    pub kind: EventKind,
    /// Simulation time of the event, s (for a launcher event, the latest simulated time the
    /// launcher had heard of).
    pub t_s: f64,
    /// The same as `t_s` (the name the log's readers use).
    pub t_sim_s: f64,
    /// Who reported it.
    pub source: Source,
    /// CLOCK_MONOTONIC when it happened, ns (one clock for every process of the machine).
    pub wall_ns: u64,
    /// Wall time since the run's start, s (set by the launcher's log).
    #[serde(default)]
    pub wall_s: f64,
    /// The process it is about, where the launcher names one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub process: Option<Target>,
    /// The vehicle it is about, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vehicle_id: Option<u32>,
    /// The child that reported it (child events).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reported_by: Option<Target>,
    /// Detections and safe-mode switch-ons: ms from the death (the exit the launcher saw) or
    /// the freeze (the SIGSTOP) to the detection.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detection_latency_ms: Option<f64>,
    /// Detections of an injected fault: ms from the injection (the kill or stop) itself.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub since_fault_ms: Option<f64>,
}

impl Event {
    /// An event of `kind` at simulation time `t_s` and CLOCK_MONOTONIC `wall_ns`, reported by
    /// `source`, about vehicle `vehicle_id` if given.
    pub fn new(
        kind: EventKind,
        source: Source,
        t_s: f64,
        wall_ns: u64,
        vehicle_id: Option<u32>,
    ) -> Self {
        Self {
            kind,
            t_s,
            t_sim_s: t_s,
            source,
            wall_ns,
            wall_s: 0.0,
            process: None,
            vehicle_id,
            reported_by: None,
            detection_latency_ms: None,
            since_fault_ms: None,
        }
    }

    /// The process it is about: a detection names the lost vehicle, a vehicle's safe-mode
    /// switch is about the coordinator, a launcher event names its process.
    pub fn subject(&self) -> Option<Target> {
        if matches!(self.kind, EventKind::SafeMode { .. }) {
            return Some(Target::Coordinator);
        }
        self.process.or(self.vehicle_id.map(Target::Vehicle))
    }

    /// The `kind` name as it appears in the JSON.
    pub fn kind_name(&self) -> &'static str {
        match self.kind {
            EventKind::FaultInjected { .. } => "fault_injected",
            EventKind::FaultSkipped { .. } => "fault_skipped",
            EventKind::ProcessExited { .. } => "process_exited",
            EventKind::FaultDetected { .. } => "fault_detected",
            EventKind::Reconfigured { .. } => "reconfigured",
            EventKind::Rejoined { .. } => "rejoined",
            EventKind::RejoinMissed { .. } => "rejoin_missed",
            EventKind::SafeMode { .. } => "safe_mode",
            EventKind::Restarted { .. } => "restarted",
            EventKind::RestartFailed { .. } => "restart_failed",
            EventKind::RestartLimit { .. } => "restart_limit",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn every_kind() -> Vec<EventKind> {
        vec![
            EventKind::FaultInjected {
                action: Action::Kill,
                pid: Some(42),
            },
            EventKind::FaultInjected {
                action: Action::Restart,
                pid: None,
            },
            EventKind::FaultSkipped {
                action: Action::Stop,
                detail: "not running".into(),
            },
            EventKind::ProcessExited {
                status: "killed by signal 9".into(),
                pid: 7,
            },
            EventKind::FaultDetected {
                cause: LossCause::Deadline,
                detail: None,
            },
            EventKind::FaultDetected {
                cause: LossCause::Invalid,
                detail: Some("vehicle 3 sent `x_m` = NaN is not finite".into()),
            },
            EventKind::Reconfigured {
                n_active: 2,
                active: vec![1, 3],
            },
            EventKind::Rejoined { incarnation: None },
            EventKind::RejoinMissed { waited_ms: 10_000 },
            EventKind::SafeMode {
                on: true,
                detail: "no command within the deadline".into(),
            },
            EventKind::Restarted {
                incarnation: 1,
                pid: 9,
            },
            EventKind::RestartFailed {
                detail: "no binary".into(),
            },
            EventKind::RestartLimit { restarts: 3 },
        ]
    }

    #[test]
    fn every_event_reads_back_what_it_writes_with_its_kind_name_in_the_json() {
        for kind in every_kind() {
            let mut e = Event::new(kind, Source::Launcher, 12.5, 1_000, Some(3));
            e.process = Some(Target::Vehicle(3));
            e.detection_latency_ms = Some(0.25);
            let json = serde_json::to_string(&e).unwrap();
            let v: serde_json::Value = serde_json::from_str(&json).unwrap();
            assert_eq!(v["kind"], e.kind_name(), "{json}");
            assert_eq!(v["process"], "vehicle 3");
            assert_eq!(
                (v["t_s"].as_f64(), v["t_sim_s"].as_f64()),
                (Some(12.5), Some(12.5))
            );
            assert_eq!(serde_json::from_str::<Event>(&json).unwrap(), e, "{json}");
        }
    }

    #[test]
    fn an_event_names_its_subject() {
        let safe = Event::new(
            EventKind::SafeMode {
                on: true,
                detail: String::new(),
            },
            Source::Vehicle,
            0.0,
            0,
            Some(2),
        );
        assert_eq!(safe.subject(), Some(Target::Coordinator));
        let lost = Event::new(
            EventKind::FaultDetected {
                cause: LossCause::Exited,
                detail: None,
            },
            Source::Coordinator,
            0.0,
            0,
            Some(4),
        );
        assert_eq!(lost.subject(), Some(Target::Vehicle(4)));
        let mut exit = Event::new(
            EventKind::ProcessExited {
                status: String::new(),
                pid: 1,
            },
            Source::Launcher,
            0.0,
            0,
            None,
        );
        assert_eq!(exit.subject(), None);
        exit.process = Some(Target::Coordinator);
        assert_eq!(exit.subject(), Some(Target::Coordinator));
    }

    #[test]
    fn an_unknown_kind_is_refused() {
        let e = serde_json::from_str::<Event>(
            r#"{"kind":"nonsense","t_s":0,"t_sim_s":0,"source":"launcher","wall_ns":0}"#,
        );
        assert!(e.is_err());
    }
}
