//! What a run's events add up to ([`FaultCounts`]): faults injected and detected, vehicles
//! quarantined, the fleet's answers, and the worst detection latency, or "not measured" when no
//! detection could be timed against its cause. `summary.json`, the table a run prints and
//! `report.html` all show these one counts.

use serde::{Deserialize, Serialize};
use shoal_core::event::{Event, EventKind, LossCause};

/// The counts of a run's events, by kind (`summary.json`'s `faults`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FaultCounts {
    /// Faults the launcher injected (kill, stop, restart; a `kill -9` from outside).
    pub injected: usize,
    /// Vehicles the coordinator declared lost (exited, silent, or quarantined).
    pub detected: usize,
    /// Of those, the ones quarantined: they sent a message that failed validation.
    pub quarantined: usize,
    /// Formations re-derived for the active vehicles.
    pub reconfigured: usize,
    /// Vehicles back in the formation.
    pub rejoined: usize,
    /// Processes started again.
    pub restarted: usize,
    /// Vehicles entering safe mode (the coordinator lost, excluded from the formation, a
    /// replay of missed time, a garbage command): one per entry, however long it lasts.
    pub safe_mode_entries: usize,
    /// The longest time from a fault to its detection, ms (wall time; by the coordinator, or
    /// by a vehicle entering safe mode when the coordinator died): `null` when no detection
    /// was timed against the fault that caused it (none was injected, or the cause was a
    /// message, which has no moment of death to time from).
    pub worst_detection_ms: Option<f64>,
}

impl FaultCounts {
    /// The counts of `events`.
    pub fn of(events: &[Event]) -> Self {
        let mut c = Self::default();
        for e in events {
            match &e.kind {
                EventKind::FaultInjected { .. } => c.injected += 1,
                EventKind::FaultDetected { cause, .. } => {
                    c.detected += 1;
                    if *cause == LossCause::Invalid {
                        c.quarantined += 1;
                    }
                }
                EventKind::Reconfigured { .. } => c.reconfigured += 1,
                EventKind::Rejoined { .. } => c.rejoined += 1,
                EventKind::Restarted { .. } => c.restarted += 1,
                EventKind::SafeMode { on: true, .. } => c.safe_mode_entries += 1,
                _ => {}
            }
            // The launcher times a detection (the coordinator's, or a vehicle's safe mode for a
            // lost coordinator) from the death or the freeze that caused it.
            if let Some(ms) = e.detection_latency_ms.filter(|ms| ms.is_finite()) {
                c.worst_detection_ms = Some(c.worst_detection_ms.map_or(ms, |w| w.max(ms)));
            }
        }
        c
    }

    /// The worst detection latency in words: `12.34 ms`, or `not measured`.
    pub fn worst_detection(&self) -> String {
        self.worst_detection_ms
            .map_or_else(|| "not measured".to_owned(), |ms| format!("{ms:.2} ms"))
    }

    /// One line: `2 injected, 1 detected (1 quarantined; worst detection not measured), ...`.
    pub fn line(&self) -> String {
        format!(
            "{} injected, {} detected ({} quarantined; worst detection {}), {} reconfigured, {} rejoined, {} restarted, {} safe-mode entries",
            self.injected,
            self.detected,
            self.quarantined,
            self.worst_detection(),
            self.reconfigured,
            self.rejoined,
            self.restarted,
            self.safe_mode_entries
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_core::event::Source;

    fn detected(cause: LossCause, latency_ms: Option<f64>) -> Event {
        let mut e = Event::new(
            EventKind::FaultDetected {
                cause,
                detail: None,
            },
            Source::Coordinator,
            50.0,
            0,
            Some(3),
        );
        e.detection_latency_ms = latency_ms;
        e
    }

    #[test]
    fn a_quarantine_alone_counts_one_detection_and_its_latency_is_not_measured_never_nan() {
        let c = FaultCounts::of(&[detected(LossCause::Invalid, None)]);
        assert_eq!((c.detected, c.quarantined), (1, 1));
        assert_eq!(c.worst_detection_ms, None);
        assert!(
            c.line().contains("worst detection not measured"),
            "{}",
            c.line()
        );
        assert!(!c.line().contains("NaN"));
        let json = serde_json::to_value(c).unwrap();
        assert!(json["worst_detection_ms"].is_null(), "{json}");
    }

    #[test]
    fn the_worst_latency_is_the_largest_timed_detection_and_untimed_ones_do_not_hide_it() {
        let c = FaultCounts::of(&[
            detected(LossCause::Exited, Some(0.8)),
            detected(LossCause::Invalid, None),
            detected(LossCause::Deadline, Some(261.5)),
            detected(LossCause::Exited, Some(f64::NAN)),
        ]);
        assert_eq!((c.detected, c.quarantined), (4, 1));
        assert_eq!(c.worst_detection_ms, Some(261.5));
        assert_eq!(c.worst_detection(), "261.50 ms");
    }

    #[test]
    fn safe_mode_is_counted_by_entries_not_by_switches() {
        let safe = |on| {
            Event::new(
                EventKind::SafeMode {
                    on,
                    detail: "x".into(),
                },
                Source::Vehicle,
                1.0,
                0,
                Some(2),
            )
        };
        let mut timed = safe(true);
        timed.detection_latency_ms = Some(0.7);
        let c = FaultCounts::of(&[safe(true), safe(false), timed]);
        assert_eq!(c.safe_mode_entries, 2);
        assert_eq!(
            c.worst_detection_ms,
            Some(0.7),
            "a lost coordinator's detection"
        );
    }
}
