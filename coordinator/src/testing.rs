//! A fake fleet for the coordinator's unit tests: N scripted vehicles that answer each
//! published command with their state of the next control tick (or stay silent, or die), state
//! boards that hand each state on once, a clock that moves only when the coordinator waits or
//! sleeps, and records of every command, row, event and report.

use crate::io::CoordinatorIo;
use anyhow::Result;
use nalgebra::Vector2;
use shoal_core::bounds::StateBounds;
use shoal_core::event::Event;
use shoal_core::model::VehicleState;
use shoal_core::scenario::Scenario;
use shoal_ipc::clock::Clock;
use shoal_ipc::protocol::{
    check_state, ProtocolError, VehicleStateMsg, COMMAND_FLAG_SYNC, STATE_FLAG_DONE,
};
use std::cell::Cell;
use std::ops::Range;
use std::rc::Rc;
use std::time::{Duration, Instant};

/// The triangle scenario cut to `steps` steps, a formation loop every `control_steps`, with
/// `n` vehicles (the triangle's 3).
pub fn scenario(steps: u64, control_steps: u64, n: usize) -> Scenario {
    let sc = Scenario::triangle_cut(steps, control_steps).unwrap();
    assert_eq!(sc.n(), n, "the tests use the triangle");
    sc
}

/// Vehicle `id`'s state of tick `seq` from incarnation `incarnation`, process `pid`.
pub fn state(id: u32, seq: u64, incarnation: u32, pid: u32) -> VehicleStateMsg {
    let s = VehicleState {
        x_m: f64::from(id) * 10.0,
        y_m: seq as f64 * 0.01,
        u_mps: 1.0,
        ..Default::default()
    };
    let mut m = VehicleStateMsg::new(id, seq, seq as f64 * 0.01, incarnation, &s);
    m.pid = pid;
    m
}

/// The shared fake clock.
#[derive(Debug, Clone)]
pub struct FakeClock {
    start: Instant,
    elapsed: Rc<Cell<Duration>>,
}

impl Clock for FakeClock {
    fn now(&self) -> Instant {
        self.start + self.elapsed.get()
    }
}

/// One scripted vehicle.
#[derive(Debug, Clone)]
pub struct FakeVehicle {
    /// Its process.
    pub pid: u32,
    /// It answers no command of a tick in this range (frozen).
    pub silent: Range<u64>,
    /// It dies after sending its state of this tick.
    pub dies_after: Option<u64>,
    /// From this tick on, its states are garbage (x = NaN).
    pub garbage_from: Option<u64>,
    /// From this tick on, another process sends its states (same incarnation, pid + 1000).
    pub impostor_from: Option<u64>,
    /// At this tick it sends an old tick (10 back) instead.
    pub stale_at: Option<u64>,
    /// Asked for this tick or a later one, it paces on to the end on its own instead, sends
    /// its done message and exits.
    pub leaves_at: Option<u64>,
    /// From this tick on, its states are this many ticks old (it was frozen and is catching
    /// up, at the fleet's pace).
    pub lags_from: Option<(u64, u64)>,
    /// Frozen until the fake clock has moved this far (wall): it sends nothing before.
    pub thaws_at: Option<Duration>,
    /// Dead, it is started again (incarnation 1, pid + 500) when asked for this tick or a
    /// later one.
    pub restarts_at: Option<u64>,
    incarnation: u32,
    dead: bool,
    board: Option<VehicleStateMsg>,
}

/// A command the coordinator wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// Its tick.
    pub seq: u64,
    /// SYNC.
    pub sync: bool,
    /// Per vehicle: its command, None if excluded.
    pub commands: Vec<Option<Vector2<f64>>>,
}

/// The fake world of the coordinator.
pub struct FakeFleet {
    clock: FakeClock,
    base_ns: u64,
    control_steps: u64,
    steps: u64,
    bounds: StateBounds,
    /// The vehicles, vehicle i + 1 at index i.
    pub vehicles: Vec<FakeVehicle>,
    /// Commands written, in order.
    pub written: Vec<Written>,
    /// Formation records logged.
    pub records: usize,
    /// Their bytes.
    pub rows: Vec<Vec<u8>>,
    /// The replay records' bytes (realtime).
    pub ticks: Vec<u8>,
    /// Every state a vehicle sent, in order.
    pub sent: Vec<VehicleStateMsg>,
    /// Events announced.
    pub events: Vec<Event>,
    /// Report points announced.
    pub reports: Vec<f64>,
    /// `go` waits answered.
    pub gos: usize,
    /// A stop is requested after this many waits.
    pub stop_after_waits: Option<u32>,
    waits: u32,
    /// Realtime: the fleet's t0 and period, to know which tick a sleep ends in.
    pub schedule: Option<(u64, f64)>,
}

impl FakeFleet {
    /// A fleet of `n` live vehicles (pids 101..) that each sent their state of tick `at`.
    pub fn at_tick(sc: &Scenario, at: u64) -> Self {
        let vehicles = (1..=sc.n() as u32)
            .map(|id| FakeVehicle {
                pid: 100 + id,
                silent: 0..0,
                dies_after: None,
                garbage_from: None,
                impostor_from: None,
                stale_at: None,
                leaves_at: None,
                lags_from: None,
                thaws_at: None,
                restarts_at: None,
                incarnation: 0,
                dead: false,
                board: Some(state(id, at, 0, 100 + id)),
            })
            .collect();
        Self {
            clock: FakeClock {
                start: Instant::now(),
                elapsed: Rc::new(Cell::new(Duration::ZERO)),
            },
            base_ns: 1_000_000_000,
            control_steps: sc.control_steps,
            steps: sc.steps,
            bounds: StateBounds::of(sc),
            vehicles,
            written: Vec::new(),
            records: 0,
            rows: Vec::new(),
            ticks: Vec::new(),
            sent: Vec::new(),
            events: Vec::new(),
            reports: Vec::new(),
            gos: 0,
            stop_after_waits: None,
            waits: 0,
            schedule: None,
        }
    }

    /// How far the fake clock moved.
    pub fn clock_advanced(&self) -> Duration {
        self.clock.elapsed.get()
    }

    fn advance(&self, d: Duration) {
        self.clock.elapsed.set(self.clock.elapsed.get() + d);
    }

    /// The events' kind names, in order.
    pub fn event_kinds(&self) -> Vec<&'static str> {
        self.events.iter().map(Event::kind_name).collect()
    }

    /// Vehicle i, if alive and not frozen at `seq`, sends its state of tick `seq` (past the
    /// last step: its last state, flagged done).
    fn send(&mut self, i: usize, seq: u64) {
        let elapsed = self.clock.elapsed.get();
        let v = &mut self.vehicles[i];
        if v.dead && v.restarts_at.is_some_and(|r| seq >= r) && v.incarnation == 0 {
            v.dead = false;
            v.dies_after = None;
            v.incarnation = 1;
            v.pid += 500;
        }
        if v.dead || v.silent.contains(&seq) || v.thaws_at.is_some_and(|t| elapsed < t) {
            return;
        }
        let seq = if v.leaves_at.is_some_and(|t| seq >= t) {
            v.dead = true;
            self.steps + 1
        } else {
            seq
        };
        let seq = match v.lags_from {
            Some((from, lag)) if seq >= from => seq.saturating_sub(lag),
            _ => seq,
        };
        let sent = if v.stale_at == Some(seq) {
            seq.saturating_sub(10)
        } else {
            seq
        };
        let pid = if v.impostor_from.is_some_and(|t| seq >= t) {
            v.pid + 1000
        } else {
            v.pid
        };
        let mut m = state(i as u32 + 1, sent.min(self.steps + 1), v.incarnation, pid);
        if seq > self.steps {
            m.flags |= STATE_FLAG_DONE;
        }
        if v.garbage_from.is_some_and(|t| seq >= t) {
            m.x_m = f64::NAN;
        }
        v.board = Some(m);
        self.sent.push(m);
        if v.dies_after.is_some_and(|d| seq >= d) {
            v.dead = true;
        }
    }
}

impl CoordinatorIo for FakeFleet {
    type Clock = FakeClock;

    fn clock(&self) -> FakeClock {
        self.clock.clone()
    }

    fn connect(&mut self) -> Result<()> {
        Ok(())
    }

    fn drain_states(
        &mut self,
        mut f: impl FnMut(u32, &VehicleStateMsg, Result<(), ProtocolError>),
    ) -> Result<()> {
        let n = self.vehicles.len();
        for (i, v) in self.vehicles.iter_mut().enumerate() {
            if let Some(m) = v.board.take() {
                f(i as u32 + 1, &m, check_state(&m, n, &self.bounds));
            }
        }
        Ok(())
    }

    fn wait_state(&mut self, timeout: Duration) -> Result<bool> {
        self.waits += 1;
        if self.vehicles.iter().any(|v| v.board.is_some()) {
            return Ok(true);
        }
        self.advance(timeout);
        Ok(false)
    }

    fn write_commands(
        &mut self,
        tick: shoal_ipc::protocol::CommandTick,
        commands: &[Option<Vector2<f64>>],
        _heard: &[shoal_core::onboard::medium::Heard],
        flags: u32,
        _arm: bool,
    ) -> Result<()> {
        self.written.push(Written {
            seq: tick.seq,
            sync: flags & COMMAND_FLAG_SYNC != 0,
            commands: commands.to_vec(),
        });
        Ok(())
    }

    fn write_medium(&mut self, _copies: &[shoal_core::onboard::medium::PostedCopies]) {}

    fn publish_commands(&mut self) {
        let Some(w) = self.written.last().cloned() else {
            return;
        };
        // A vehicle answers a command with its next control tick's state, a SYNC with its
        // state of the rendezvous tick; an excluded vehicle steps on all the same.
        let next = if w.sync {
            w.seq
        } else {
            w.seq + self.control_steps
        };
        for i in 0..self.vehicles.len() {
            self.send(i, next);
        }
    }

    fn watch(&mut self, i: usize, pid: u32) -> bool {
        self.vehicles[i].pid == pid
    }

    fn unwatch(&mut self, _i: usize) {}

    fn exited(&mut self, among: &[usize], until_ns: Option<u64>) -> Vec<usize> {
        let dead: Vec<usize> = among
            .iter()
            .copied()
            .filter(|&i| self.vehicles[i].dead)
            .collect();
        if dead.is_empty() {
            if let Some(until) = until_ns {
                let now = self.monotonic_ns();
                if until > now {
                    self.advance(Duration::from_nanos(until - now));
                }
                // Realtime: every live vehicle wrote its state of this tick by now.
                if let Some((t0, period_ns)) = self.schedule {
                    let k = ((until - t0) as f64 / period_ns - 0.5).round() as u64;
                    for i in 0..self.vehicles.len() {
                        self.send(i, k);
                    }
                }
            }
        }
        dead
    }

    fn alive(&mut self, pid: u32) -> bool {
        self.vehicles.iter().any(|v| v.pid == pid && !v.dead)
    }

    fn monotonic_ns(&self) -> u64 {
        self.base_ns + self.clock.elapsed.get().as_nanos() as u64
    }

    fn log(&mut self, record: &[u8]) -> Result<()> {
        self.records += 1;
        self.rows.push(record.to_vec());
        Ok(())
    }

    fn record_tick(&mut self, record: &[u8]) -> Result<()> {
        self.ticks.extend_from_slice(record);
        Ok(())
    }

    fn announce(&mut self, event: Event) {
        self.events.push(event);
    }

    fn report_at(&mut self, t_s: f64) {
        self.reports.push(t_s);
    }

    fn wait_go(&mut self, _timeout: Duration) -> bool {
        self.gos += 1;
        true
    }

    fn stop_requested(&self) -> bool {
        self.stop_after_waits.is_some_and(|n| self.waits >= n)
    }
}

/// The paper's law, which the fake fleets fly.
pub(crate) fn paper() -> Box<dyn shoal_core::law::FormationLaw> {
    Box::new(shoal_core::law::paper::PaperLaw::default())
}
