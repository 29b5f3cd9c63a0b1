//! Events in words, as the exports show them: a severity (what went wrong is a warning, a
//! process lost for good an error, a recovery information) and one line
//! (`fault_injected vehicle 3: {"action":...}`), the same in `run.mcap`'s log channel and in
//! `report.html`'s timeline.

use shoal_core::event::{Event, EventKind};

/// How bad an event is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Severity {
    /// A recovery or a reconfiguration.
    Info,
    /// A fault, a detection, a missed rejoin, a switch into safe mode.
    Warning,
    /// A process exited, a restart failed or hit its limit.
    Error,
}

impl Severity {
    /// Of an event's kind.
    pub fn of(kind: &EventKind) -> Self {
        match kind {
            EventKind::FaultInjected { .. }
            | EventKind::FaultSkipped { .. }
            | EventKind::FaultDetected { .. }
            | EventKind::RejoinMissed { .. }
            | EventKind::SafeMode { on: true, .. } => Severity::Warning,
            EventKind::ProcessExited { .. }
            | EventKind::RestartFailed { .. }
            | EventKind::RestartLimit { .. } => Severity::Error,
            EventKind::Reconfigured { .. }
            | EventKind::Rejoined { .. }
            | EventKind::SafeMode { on: false, .. }
            | EventKind::Restarted { .. } => Severity::Info,
        }
    }

    /// `foxglove.LogLevel`: INFO 2, WARNING 3, ERROR 4.
    pub fn foxglove_level(self) -> u8 {
        match self {
            Severity::Info => 2,
            Severity::Warning => 3,
            Severity::Error => 4,
        }
    }

    /// Lower-case name (`info`, `warning`, `error`).
    pub fn name(self) -> &'static str {
        match self {
            Severity::Info => "info",
            Severity::Warning => "warning",
            Severity::Error => "error",
        }
    }
}

/// Who the event is about, as ` vehicle 3` / ` coordinator` (empty if nobody).
pub fn about(e: &Event) -> String {
    e.subject()
        .map(|s| format!(" {s}"))
        .or_else(|| e.vehicle_id.map(|v| format!(" vehicle {v}")))
        .unwrap_or_default()
}

/// The event's own fields (without its kind), as compact JSON (`{}` when it has none).
pub fn fields(e: &Event) -> String {
    let mut v = serde_json::to_value(&e.kind).unwrap_or(serde_json::Value::Null);
    if let Some(map) = v.as_object_mut() {
        map.remove("kind");
    }
    v.to_string()
}

/// `kind about: fields`.
pub fn line(e: &Event) -> String {
    format!("{}{}: {}", e.kind_name(), about(e), fields(e))
}

/// Who reported it (`launcher`, `coordinator`, `vehicle`), as `events.jsonl` spells it.
pub fn source(e: &Event) -> String {
    serde_json::to_value(e.source)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_else(|| format!("{:?}", e.source))
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_core::event::{LossCause, Source};
    use shoal_core::faults::Target;

    #[test]
    fn a_detection_is_a_warning_naming_the_lost_vehicle_and_its_cause() {
        let e = Event::new(
            EventKind::FaultDetected {
                cause: LossCause::Deadline,
                detail: None,
            },
            Source::Coordinator,
            12.5,
            0,
            Some(3),
        );
        assert_eq!(Severity::of(&e.kind), Severity::Warning);
        let l = line(&e);
        assert!(l.starts_with("fault_detected vehicle 3: "), "{l}");
        assert!(l.contains("\"cause\""), "{l}");
        assert_eq!(source(&e), "coordinator");
    }

    #[test]
    fn a_process_exit_is_an_error_and_a_rejoin_information() {
        let mut exit = Event::new(
            EventKind::ProcessExited {
                status: "killed by signal 9".into(),
                pid: 7,
            },
            Source::Launcher,
            1.0,
            0,
            None,
        );
        exit.process = Some(Target::Vehicle(2));
        assert_eq!(Severity::of(&exit.kind), Severity::Error);
        assert!(line(&exit).starts_with("process_exited vehicle 2: "));
        let back = Event::new(
            EventKind::Rejoined {
                incarnation: Some(1),
            },
            Source::Coordinator,
            2.0,
            0,
            Some(2),
        );
        assert_eq!(Severity::of(&back.kind), Severity::Info);
        assert!(Severity::Error > Severity::Warning && Severity::Warning > Severity::Info);
    }
}
