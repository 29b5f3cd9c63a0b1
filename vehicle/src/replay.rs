//! The replay of one vehicle of a realtime run from its record (`shoal replay`): its rows say,
//! step by step, which command it followed (or that it held) and which process (incarnation)
//! logged them; that is all its realtime run depended on that the scheduler chose. The replay
//! steps the same [`Vehicle`] (its `control_log_advance`, exactly what the process ran) on those
//! orders, restarts it where its process was restarted (resumed after its last row, as the
//! process was), and checks every row it makes against the recorded one. It also keeps every
//! state it would have sent, by (incarnation, step): the coordinator's replay takes the samples
//! its record names from there.

use crate::io::VehicleIo;
use crate::vehicle::{Order, Vehicle};
use anyhow::Result;
use nalgebra::Vector2;
use shoal_core::event::Event;
use shoal_core::record::{Divergence, TrajectoryRecord};
use shoal_core::scenario::Scenario;
use shoal_core::vehicle::VehicleCore;
use shoal_ipc::clock::Clock;
use shoal_ipc::protocol::{ProtocolError, VehicleCommandMsg, VehicleStateMsg};
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// What a vehicle's replay made: its rows, and the state it sent at each step, by
/// (incarnation, step).
#[derive(Debug, Default)]
pub struct VehicleReplay {
    /// The rows, in the order the record holds them.
    pub rows: Vec<TrajectoryRecord>,
    /// The state messages it sent.
    pub samples: HashMap<(u32, u64), VehicleStateMsg>,
}

/// The world of a replayed vehicle: nothing but its rows (the replay feeds it its orders).
struct ReplayIo {
    rows: Vec<TrajectoryRecord>,
    start: Instant,
}

impl Clock for ReplayIo {
    fn now(&self) -> Instant {
        self.start
    }
}

impl VehicleIo for ReplayIo {
    fn connect(&mut self) -> Result<()> {
        Ok(())
    }
    fn send_state(&mut self, _msg: &VehicleStateMsg, _wake: bool) -> Result<()> {
        Ok(())
    }
    fn drain_commands(
        &mut self,
        _f: impl FnMut(&VehicleCommandMsg, Result<(), ProtocolError>),
    ) -> Result<()> {
        Ok(())
    }
    fn wait_command(&mut self, _timeout: Duration) -> Result<bool> {
        Ok(false)
    }
    fn watch_coordinator(&mut self, _pid: u32) {}
    fn forget_coordinator(&mut self) {}
    fn coordinator_exited(&mut self) -> bool {
        false
    }
    fn sleep_until_or_coordinator_exit(&mut self, _due_ns: u64) -> bool {
        false
    }
    fn sleep_until(&mut self, _due_ns: u64) {}
    fn monotonic_ns(&self) -> u64 {
        0
    }
    fn log(&mut self, row: &TrajectoryRecord) -> Result<()> {
        self.rows.push(*row);
        Ok(())
    }
    fn announce(&mut self, _event: Event) {}
    fn stop_requested(&self) -> bool {
        false
    }
    fn posted(
        &mut self,
        _vehicle_id: u32,
    ) -> Result<shoal_core::onboard::medium::PostedCopies, ProtocolError> {
        // A replay re-integrates the logged inputs: it hears nothing.
        Ok([None; shoal_core::onboard::medium::POSTED_KEPT])
    }
    fn alone(&self) -> bool {
        false
    }
}

/// Replays vehicle `id` of `sc` from its recorded rows (its part file's records, in order).
pub fn replay_vehicle(
    sc: &Scenario,
    id: u32,
    recorded: &[TrajectoryRecord],
) -> Result<VehicleReplay, Divergence> {
    let spec = sc
        .vehicles
        .get((id as usize).wrapping_sub(1))
        .ok_or_else(|| Divergence {
            process: format!("vehicle {id}"),
            at: "its record".into(),
            what: format!("the scenario's vehicles are 1..={}", sc.n()),
        })?;
    let mut out = VehicleReplay::default();
    let io = ReplayIo {
        rows: Vec::with_capacity(recorded.len()),
        start: Instant::now(),
    };
    let mut v = Vehicle::new(sc, io, VehicleCore::new(spec), 0);
    let mut last_k: Option<u64> = None;
    for r in recorded {
        let process = |inc: u32| format!("vehicle {id} (incarnation {inc})");
        let k = sc.step_of(r.t_s).ok_or_else(|| Divergence {
            process: process(r.incarnation),
            at: format!("t = {} s", r.t_s),
            what: "a recorded row at a time that is not a step of the scenario".into(),
        })?;
        if r.incarnation != v.incarnation {
            if r.incarnation < v.incarnation {
                return Err(Divergence::at_step(
                    process(r.incarnation),
                    "step",
                    k,
                    r.t_s,
                    format!(
                        "a row of incarnation {} after incarnation {}",
                        r.incarnation, v.incarnation
                    ),
                ));
            }
            // A restarted process: a fresh core resumed after the last row, as `run` does.
            let mut core = VehicleCore::new(spec);
            if let Some(row) = v.io.rows.last() {
                core.resume_after(row, sc);
            }
            v = Vehicle::new(sc, v.io, core, r.incarnation);
        } else if last_k.is_some_and(|l| k != l + 1) {
            return Err(Divergence::at_step(
                process(r.incarnation),
                "step",
                k,
                r.t_s,
                format!(
                    "its process logged step {} before it, not step {}",
                    last_k.unwrap_or(0),
                    k.saturating_sub(1)
                ),
            ));
        }
        // The state it sent at this step, before its row (see `Vehicle::realtime`).
        out.samples.insert((v.incarnation, k), v.state_msg(k));
        let held = r.order == TrajectoryRecord::HELD;
        let order = if held {
            Order::Hold
        } else {
            Order::Follow(Vector2::new(r.u1_mps2, r.u2_mps2))
        };
        v.following = (!held && r.command_seq != TrajectoryRecord::NO_COMMAND)
            .then_some((r.command_seq, r.command_incarnation));
        v.control_log_advance(k, order).map_err(|e| {
            Divergence::at_step(process(v.incarnation), "step", k, r.t_s, format!("{e:#}"))
        })?;
        let Some(replayed) = v.io.rows.last() else {
            return Err(Divergence::at_step(
                process(v.incarnation),
                "step",
                k,
                r.t_s,
                "its step logged no row".into(),
            ));
        };
        if let Some(what) = r.first_difference(replayed) {
            return Err(Divergence::at_step(
                process(v.incarnation),
                "step",
                k,
                r.t_s,
                format!("its row differs from the record in {what}"),
            ));
        }
        // A process that dies after sending its next state and before logging its row leaves
        // that state with the coordinator: it is this core one step on.
        if k < sc.steps {
            out.samples
                .insert((v.incarnation, k + 1), v.state_msg(k + 1));
        }
        last_k = Some(k);
    }
    out.rows = v.io.rows;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::scenario;

    /// The rows a vehicle logs over `steps` steps following `order(k)` (None: hold), with the
    /// given command origins.
    fn recorded(sc: &Scenario, order: impl Fn(u64) -> Option<(f64, u64)>) -> Vec<TrajectoryRecord> {
        let io = ReplayIo {
            rows: Vec::new(),
            start: Instant::now(),
        };
        let mut v = Vehicle::new(sc, io, VehicleCore::new(&sc.vehicles[0]), 0);
        for k in 0..=sc.steps {
            let o = match order(k) {
                Some((u, seq)) => {
                    v.following = Some((seq, 0));
                    Order::Follow(Vector2::new(u, 0.1))
                }
                None => {
                    v.following = None;
                    Order::Hold
                }
            };
            v.control_log_advance(k, o).unwrap();
        }
        v.io.rows
    }

    #[test]
    fn a_vehicle_replayed_from_its_rows_makes_the_same_rows_and_the_states_it_sent() {
        let sc = scenario(40, 1);
        let rows = recorded(&sc, |k| (k % 7 != 3).then_some((0.2, k.saturating_sub(1))));
        let r = replay_vehicle(&sc, 1, &rows).unwrap();
        assert_eq!(r.rows, rows);
        // The state of each step, and of the step after the last row.
        assert_eq!(r.samples.len(), 41);
        let s = r.samples[&(0, 12)];
        assert_eq!(s.seq, 12);
        assert_eq!(s.x_m.to_bits(), rows[12].state[0].to_bits());
    }

    #[test]
    fn a_row_that_its_orders_do_not_make_is_named_with_its_step_and_field() {
        let sc = scenario(40, 1);
        let mut rows = recorded(&sc, |k| Some((0.2, k)));
        rows[20].state[3] += 1e-12;
        let e = replay_vehicle(&sc, 1, &rows).unwrap_err();
        assert_eq!(e.process, "vehicle 1 (incarnation 0)");
        assert!(e.at.starts_with("step 20 "), "{e}");
        assert!(e.what.contains("u: recorded"), "{e}");
    }

    #[test]
    fn a_restarted_vehicle_is_replayed_from_where_its_predecessor_left_off() {
        let sc = scenario(40, 1);
        let full = recorded(&sc, |_| Some((0.2, 0)));
        // Incarnation 0 logs steps 0..=15 and dies; incarnation 1 resumes after row 15, from
        // step 16, as `run` does (state of row 15 integrated over its step).
        let mut core = VehicleCore::new(&sc.vehicles[0]);
        core.resume_after(&full[15], &sc);
        let io = ReplayIo {
            rows: full[..16].to_vec(),
            start: Instant::now(),
        };
        let mut v = Vehicle::new(&sc, io, core, 1);
        v.following = Some((0, 0));
        for k in 16..=sc.steps {
            v.control_log_advance(k, Order::Follow(Vector2::new(0.2, 0.1)))
                .unwrap();
        }
        let rows = v.io.rows;
        assert_eq!(rows[16].incarnation, 1);
        let r = replay_vehicle(&sc, 1, &rows).unwrap();
        assert_eq!(r.rows, rows);
        assert!(
            r.samples.contains_key(&(0, 16)),
            "the state the dying process sent"
        );
        assert!(r.samples.contains_key(&(1, 16)));
    }
}
