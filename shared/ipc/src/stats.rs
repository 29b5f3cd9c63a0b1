//! What each child reports at the end of a run (its `stats {json}` line), as the launcher
//! records it in `summary.json` (`processes[].stats`) and the benchmark reads it back.

use crate::percentiles::Percentiles;
use crate::sched::WakeUps;
use serde::{Deserialize, Serialize};

/// A vehicle process's counters.
#[derive(Debug, Default, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehicleStats {
    /// Vehicle id.
    pub vehicle_id: u32,
    /// Rows written.
    pub rows: u64,
    /// Realtime: how late the steps started after their due times.
    #[serde(flatten)]
    pub wake_ups: WakeUps,
    /// Realtime: steps that used a command older than 3 control periods.
    pub stale_commands: u64,
    /// Realtime: steps before any command arrived (inputs: zero surge, hold heading).
    pub steps_without_command: u64,
    /// True if the run was stopped before its end.
    pub stopped_early: bool,
    /// Steps spent in safe mode (coordinator lost) or excluded from the formation.
    pub safe_steps: u64,
    /// Lockstep steps replayed in safe mode to meet the fleet at its tick (after a freeze of
    /// this vehicle, or a restart of its process).
    #[serde(default)]
    pub replayed_steps: u64,
    /// Commands refused by validation (each one put the vehicle in safe mode).
    #[serde(default)]
    pub rejected_commands: u64,
    /// Realtime: lateness of each step's wake-up after its due time, us.
    pub lateness_us: Percentiles,
}

/// The coordinator process's counters.
#[derive(Debug, Default, Clone, PartialEq, Serialize, Deserialize)]
pub struct CoordinatorStats {
    /// Control ticks computed.
    pub ticks: u64,
    /// Realtime: how late the ticks started after their due times.
    #[serde(flatten)]
    pub wake_ups: WakeUps,
    /// Realtime: vehicle states older than 3 control periods when used.
    pub stale_states: u64,
    /// Samples discarded (not of the tick being collected, or out of order).
    pub discarded_samples: u64,
    /// Samples refused by validation (a value out of bounds, a foreign id, a sequence going
    /// back, a process not the incarnation's); their senders are quarantined.
    #[serde(default)]
    pub rejected_samples: u64,
    /// Vehicles lost (exits and deadlines).
    pub vehicles_lost: u64,
    /// Vehicles that rejoined.
    pub vehicles_rejoined: u64,
    /// True if the run was stopped before its end.
    pub stopped_early: bool,
    /// Wall time of the whole control loop, s: lockstep, from before the first tick's wait
    /// for states to after the last tick's commands (with the vehicles' exits, which run on
    /// the coordinator's CPU time slice when they share a CPU); realtime, from the loop's start
    /// to its end.
    pub loop_wall_s: f64,
    /// Lockstep: wall time from the first tick's commands to the last tick's, each read when
    /// the commands were written, before the wake-up (`ticks - 1` whole ticks: the rate the
    /// benchmark reports, comparable with its baselines'), s; 0 in realtime.
    pub tick_span_s: f64,
    /// Lockstep: wall time per tick (command k-1 written to command k written, each read
    /// before the wake-up); realtime: lateness of each tick's wake-up after its due time.
    /// Microseconds.
    pub tick_us: Percentiles,
}

/// A child's counters: the JSON object is the vehicle's or the coordinator's own (told apart
/// by their fields: only a vehicle's has `vehicle_id`, only the coordinator's `ticks`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ProcessStats {
    /// A vehicle's.
    Vehicle(VehicleStats),
    /// The coordinator's.
    Coordinator(CoordinatorStats),
}

impl ProcessStats {
    /// The coordinator's counters, if these are.
    pub fn coordinator(&self) -> Option<&CoordinatorStats> {
        match self {
            ProcessStats::Coordinator(c) => Some(c),
            ProcessStats::Vehicle(_) => None,
        }
    }

    /// A vehicle's counters, if these are.
    pub fn vehicle(&self) -> Option<&VehicleStats> {
        match self {
            ProcessStats::Vehicle(v) => Some(v),
            ProcessStats::Coordinator(_) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_vehicles_and_the_coordinators_stats_are_told_apart_by_their_fields() {
        let v = ProcessStats::Vehicle(VehicleStats {
            vehicle_id: 3,
            rows: 10,
            ..Default::default()
        });
        let c = ProcessStats::Coordinator(CoordinatorStats {
            ticks: 10,
            tick_span_s: 0.5,
            ..Default::default()
        });
        for s in [v, c] {
            let json = serde_json::to_value(&s).unwrap();
            assert!(json.get("missed_deadlines").is_some(), "wake-ups are flat");
            assert_eq!(serde_json::from_value::<ProcessStats>(json).unwrap(), s);
        }
    }
}
