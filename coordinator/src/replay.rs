//! The replay of one coordinator incarnation of a realtime run from its record (`shoal
//! replay`): each [`TickRecord`] says which sample of each vehicle it held, who it lost and took
//! back; the replay feeds those to the same [`Coordinator`] (its `lose`, `rejoin`,
//! `reconfigure` and `step`, exactly what the process ran), checks that it decides to
//! re-derive and to step where the record says it did, and keeps the formation records and the
//! commands it writes (the vehicles' replays are checked against those).

use crate::coordinator::Coordinator;
use crate::io::CoordinatorIo;
use anyhow::Result;
use nalgebra::Vector2;
use shoal_core::event::{Event, LossCause};
use shoal_core::record::{Divergence, TickRecord};
use shoal_core::scenario::Scenario;
use shoal_ipc::clock::Clock;
use shoal_ipc::protocol::{ProtocolError, VehicleStateMsg};
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// What a coordinator incarnation's replay made.
#[derive(Debug, Default)]
pub struct CoordinatorReplay {
    /// Its formation records (each [`shoal_core::record::FormationRecord::bytes`] long).
    pub records: Vec<Vec<u8>>,
    /// The tick of each formation record.
    pub record_ticks: Vec<u64>,
    /// The commands it wrote, by tick: entry i for vehicle i + 1 (None: excluded).
    pub commands: HashMap<u64, Vec<Option<Vector2<f64>>>>,
    /// The events it announced.
    pub events: Vec<Event>,
}

/// The clock of a replay: it does not move (no decision of the replay reads it).
#[derive(Debug, Clone, Copy)]
pub struct StillClock(Instant);

impl Clock for StillClock {
    fn now(&self) -> Instant {
        self.0
    }
}

/// The world of a replayed coordinator: what it writes is kept.
struct ReplayIo {
    clock: StillClock,
    out: CoordinatorReplay,
    tick: u64,
}

impl CoordinatorIo for ReplayIo {
    type Clock = StillClock;
    fn clock(&self) -> StillClock {
        self.clock
    }
    fn connect(&mut self) -> Result<()> {
        Ok(())
    }
    fn drain_states(
        &mut self,
        _f: impl FnMut(u32, &VehicleStateMsg, Result<(), ProtocolError>),
    ) -> Result<()> {
        Ok(())
    }
    fn wait_state(&mut self, _timeout: Duration) -> Result<bool> {
        Ok(false)
    }
    fn write_commands(
        &mut self,
        tick: shoal_ipc::protocol::CommandTick,
        commands: &[Option<Vector2<f64>>],
        _heard: &[shoal_core::onboard::medium::Heard],
        _flags: u32,
        _arm: bool,
    ) -> Result<()> {
        self.out.commands.insert(tick.seq, commands.to_vec());
        Ok(())
    }
    fn write_medium(&mut self, _copies: &[shoal_core::onboard::medium::PostedCopies]) {}
    fn publish_commands(&mut self) {}
    fn watch(&mut self, _i: usize, _pid: u32) -> bool {
        true
    }
    fn unwatch(&mut self, _i: usize) {}
    fn exited(&mut self, _among: &[usize], _until_ns: Option<u64>) -> Vec<usize> {
        Vec::new()
    }
    fn alive(&mut self, _pid: u32) -> bool {
        true
    }
    fn monotonic_ns(&self) -> u64 {
        0
    }
    fn log(&mut self, record: &[u8]) -> Result<()> {
        self.out.records.push(record.to_vec());
        self.out.record_ticks.push(self.tick);
        Ok(())
    }
    fn record_tick(&mut self, _record: &[u8]) -> Result<()> {
        Ok(())
    }
    fn announce(&mut self, event: Event) {
        self.out.events.push(event);
    }
    fn report_at(&mut self, _t_s: f64) {}
    fn wait_go(&mut self, _timeout: Duration) -> bool {
        true
    }
    fn stop_requested(&self) -> bool {
        false
    }
}

/// Replays coordinator incarnation `incarnation` of `sc` under `law` (built afresh, as the
/// incarnation built it) from its tick records; `sample(i, step, incarnation)` is vehicle i's
/// state of that step from that incarnation, as its replay made it.
pub fn replay_coordinator(
    sc: &Scenario,
    law: Box<dyn shoal_core::law::FormationLaw>,
    incarnation: u32,
    ticks: &[TickRecord],
    sample: impl Fn(usize, u64, u32) -> Option<VehicleStateMsg>,
) -> Result<CoordinatorReplay, Divergence> {
    let io = ReplayIo {
        clock: StillClock(Instant::now()),
        out: CoordinatorReplay::default(),
        tick: 0,
    };
    let process = format!("the coordinator (incarnation {incarnation})");
    let mut c = Coordinator::new(sc, law, io, incarnation, Duration::from_secs(1));
    let now = c.io.clock.0;
    for r in ticks {
        let t_s = sc.time_s(r.k);
        let diverged = |what: String| Divergence::at_step(process.clone(), "tick", r.k, t_s, what);
        if r.incarnation != incarnation || r.members.len() != sc.n() {
            return Err(diverged(format!(
                "a record of incarnation {} for {} vehicles",
                r.incarnation,
                r.members.len()
            )));
        }
        c.io.tick = r.k;
        c.begin_tick();
        // The samples it held (the drains' work): each as the vehicle's replay sent it.
        for (i, m) in r.members.iter().enumerate() {
            let Some((step, vinc)) = m.sample else {
                continue;
            };
            let s = sample(i, step, vinc).ok_or_else(|| {
                diverged(format!(
                    "it used vehicle {}'s state of step {step} (incarnation {vinc}), which the vehicle's replay did not send",
                    i + 1
                ))
            })?;
            c.fleet.observe(&s, || now);
        }
        // Its decisions, in the order its loop makes them: losses, then rejoins.
        for (i, m) in r.members.iter().enumerate() {
            if let Some(code) = m.change.lost {
                let cause = LossCause::of_code(code).ok_or_else(|| {
                    diverged(format!(
                        "vehicle {} lost for an unknown cause {code}",
                        i + 1
                    ))
                })?;
                c.lose(i, cause, t_s, None);
            }
        }
        for (i, m) in r.members.iter().enumerate() {
            if m.change.rejoined {
                c.rejoin(i, t_s);
            }
        }
        if c.changed {
            c.reconfigure(t_s).map_err(|e| diverged(format!("{e:#}")))?;
        }
        if c.tick_reconfigured != r.reconfigured {
            return Err(diverged(format!(
                "the record says it {} the controller, the replay {}",
                if r.reconfigured { "re-derived" } else { "kept" },
                if c.tick_reconfigured {
                    "re-derived it"
                } else {
                    "kept it"
                }
            )));
        }
        let stepped = c.all_active_heard();
        if stepped != r.stepped {
            return Err(diverged(format!(
                "the record says it {}, the replay {}",
                if r.stepped { "stepped" } else { "did not step" },
                if stepped { "steps" } else { "does not" }
            )));
        }
        if stepped {
            c.step(r.k, false).map_err(|e| diverged(format!("{e:#}")))?;
        }
    }
    Ok(c.io.out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coordinator::Coordinator;
    use crate::testing::{scenario, FakeFleet};
    use shoal_core::record::TickLayout;

    const T0_NS: u64 = 1_000_000_000;

    /// A realtime run of the fake fleet (vehicle 2 silent over ticks 20..30: lost, then
    /// rejoined), its tick records and what it wrote.
    fn realtime_run(sc: &Scenario) -> (Vec<TickRecord>, FakeFleet) {
        let mut f = FakeFleet::at_tick(sc, 0);
        f.schedule = Some((T0_NS, 10_000_000.0));
        f.vehicles[1].silent = 20..30;
        let mut c = Coordinator::new(sc, crate::testing::paper(), f, 0, Duration::from_millis(50));
        c.realtime(T0_NS).unwrap();
        let layout = TickLayout { n: sc.n() };
        let ticks = layout.read_all(&c.io.ticks).collect();
        (ticks, c.io)
    }

    /// The samples a replay takes: the states the fake vehicles sent.
    fn sample_of(
        sent: &[VehicleStateMsg],
    ) -> impl Fn(usize, u64, u32) -> Option<VehicleStateMsg> + '_ {
        move |i, step, inc| {
            sent.iter()
                .find(|m| m.vehicle_id as usize == i + 1 && m.seq == step && m.incarnation == inc)
                .copied()
        }
    }

    #[test]
    fn a_realtime_coordinator_replayed_from_its_ticks_writes_the_same_records_and_commands() {
        let sc = scenario(60, 1, 3);
        let (ticks, fleet) = realtime_run(&sc);
        assert_eq!(ticks.len(), 61);
        assert!(ticks.iter().any(|t| t.members[1].change.lost.is_some()));
        assert!(ticks.iter().any(|t| t.members[1].change.rejoined));
        let sent = fleet.sent.clone();
        let r =
            replay_coordinator(&sc, crate::testing::paper(), 0, &ticks, sample_of(&sent)).unwrap();
        assert_eq!(r.records, fleet.rows);
        let written: Vec<_> = fleet
            .written
            .iter()
            .map(|w| (w.seq, w.commands.clone()))
            .collect();
        assert_eq!(written.len(), r.commands.len());
        for (seq, commands) in written {
            assert_eq!(r.commands[&seq], commands, "tick {seq}");
        }
    }

    #[test]
    fn a_tick_record_that_its_samples_do_not_explain_is_named_with_its_tick() {
        let sc = scenario(60, 1, 3);
        let (mut ticks, fleet) = realtime_run(&sc);
        let sent = fleet.sent.clone();
        // The record says tick 40 did not step although every vehicle had a state.
        ticks[40].stepped = false;
        let e = replay_coordinator(&sc, crate::testing::paper(), 0, &ticks, sample_of(&sent))
            .unwrap_err();
        assert_eq!(e.process, "the coordinator (incarnation 0)");
        assert!(e.at.starts_with("tick 40 "), "{e}");
        // A sample no vehicle sent.
        let e = replay_coordinator(&sc, crate::testing::paper(), 0, &ticks, |_, _, _| None)
            .unwrap_err();
        assert!(e.what.contains("did not send"), "{e}");
    }
}
