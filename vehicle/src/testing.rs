//! A fake world for the loops' unit tests: a scripted coordinator that answers (or not) each
//! state the vehicle sends, a command board that hands each command on once, a clock that
//! moves only when the vehicle waits or sleeps, and records of every row, state and event.

use crate::io::VehicleIo;
use anyhow::Result;
use shoal_core::bounds::StateBounds;
use shoal_core::event::{Event, EventKind};
use shoal_core::record::TrajectoryRecord;
use shoal_core::scenario::Scenario;
use shoal_ipc::clock::Clock;
use shoal_ipc::protocol::{
    check_command, ProtocolError, VehicleCommandMsg, VehicleStateMsg, COMMAND_FLAG_SYNC,
    HEARD_NONE, HEARD_PER_TICK, PROTOCOL_VERSION,
};
use std::cell::Cell;
use std::time::{Duration, Instant};

/// The triangle scenario cut to `steps` steps, with a formation loop every `control_steps`.
pub fn scenario(steps: u64, control_steps: u64) -> Scenario {
    let sc = Scenario::triangle_cut(steps, control_steps).unwrap();
    assert_eq!(sc.steps, steps);
    sc
}

/// The coordinator's command of tick `seq` to vehicle 1.
pub fn command(seq: u64, u1_mps2: f64, u2_mps2: f64) -> VehicleCommandMsg {
    VehicleCommandMsg {
        protocol_version: PROTOCOL_VERSION,
        vehicle_id: 1,
        seq,
        t_s: seq as f64 * 0.01,
        incarnation: 0,
        pid: 4242,
        flags: 0,
        active: 1,
        u1_mps2,
        u2_mps2,
        heard_by: [HEARD_NONE; HEARD_PER_TICK],
        heard_seq: [0; HEARD_PER_TICK],
    }
}

/// A SYNC (rendezvous at tick `seq`) from a restarted coordinator.
pub fn sync(seq: u64) -> VehicleCommandMsg {
    VehicleCommandMsg {
        flags: COMMAND_FLAG_SYNC,
        incarnation: 1,
        active: 0,
        u1_mps2: 0.0,
        ..command(seq, 0.0, 0.0)
    }
}

/// What the vehicle told the launcher.
#[derive(Debug, Clone, PartialEq)]
pub enum Said {
    /// A safe-mode change: (on, t_s, why).
    SafeMode {
        /// Entered.
        on: bool,
        /// When.
        t_s: f64,
        /// Why.
        detail: String,
    },
    /// Any other event.
    Other(String),
}

type Respond = Box<dyn FnMut(&VehicleStateMsg) -> Option<VehicleCommandMsg>>;

/// The fake world.
pub struct FakeIo {
    respond: Respond,
    /// The newest command not yet drained (a board holds the latest only).
    board: Option<VehicleCommandMsg>,
    start: Instant,
    base_ns: u64,
    elapsed: Cell<Duration>,
    following: bool,
    /// The followed coordinator has exited once a state of this tick or later was sent.
    pub coordinator_exits_after: Option<u64>,
    /// A stop is requested after this many waits.
    pub stop_after_waits: Option<u32>,
    /// The launcher says `alone` after this many waits.
    pub alone_after_waits: Option<u32>,
    /// After this many waits a (restarted or thawed) coordinator invites the fleet to this
    /// tick: a SYNC appears on the board.
    pub sync_after_waits: Option<(u32, u64)>,
    /// Each sleep (to an instant still ahead) ends this late.
    pub lateness: Duration,
    /// Realtime: the process is frozen (SIGSTOP) this long when it wakes for this step.
    pub freeze_at: Option<(u64, Duration)>,
    /// After the freeze, the coordinator answers with the fleet's own tick: the steps of
    /// 10 ms the fake clock has moved since t0 (when ahead of the state answered).
    pub answer_ahead_after_freeze: u64,
    frozen: bool,
    waits: u32,
    /// States sent, in order.
    pub states: Vec<VehicleStateMsg>,
    /// Rows logged, in order.
    pub rows: Vec<TrajectoryRecord>,
    /// Events announced.
    pub said: Vec<Said>,
    /// What a command may be (the envelope of a long triangle run).
    bounds: StateBounds,
}

impl FakeIo {
    /// A world whose coordinator answers each state sent with `respond(state)`.
    pub fn answering(
        respond: impl FnMut(&VehicleStateMsg) -> Option<VehicleCommandMsg> + 'static,
    ) -> Self {
        Self {
            respond: Box::new(respond),
            board: None,
            start: Instant::now(),
            base_ns: 1_000_000_000,
            elapsed: Cell::new(Duration::ZERO),
            following: false,
            coordinator_exits_after: None,
            stop_after_waits: None,
            alone_after_waits: None,
            sync_after_waits: None,
            lateness: Duration::ZERO,
            freeze_at: None,
            answer_ahead_after_freeze: 0,
            frozen: false,
            waits: 0,
            states: Vec::new(),
            rows: Vec::new(),
            said: Vec::new(),
            bounds: StateBounds::of(&scenario(100_000, 1)),
        }
    }

    /// How far the fake clock moved.
    pub fn clock_advanced(&self) -> Duration {
        self.elapsed.get()
    }

    /// True while the vehicle follows a coordinator process.
    pub fn following(&self) -> bool {
        self.following
    }

    /// The safe-mode changes announced: (on, t_s, why).
    pub fn safe_mode_changes(&self) -> Vec<(bool, f64, String)> {
        self.said
            .iter()
            .filter_map(|s| match s {
                Said::SafeMode { on, t_s, detail } => Some((*on, *t_s, detail.clone())),
                Said::Other(_) => None,
            })
            .collect()
    }

    fn advance(&self, d: Duration) {
        self.elapsed.set(self.elapsed.get() + d);
    }
}

impl Clock for FakeIo {
    fn now(&self) -> Instant {
        self.start + self.elapsed.get()
    }
}

impl VehicleIo for FakeIo {
    fn connect(&mut self) -> Result<()> {
        Ok(())
    }

    fn send_state(&mut self, msg: &VehicleStateMsg, _wake: bool) -> Result<()> {
        self.states.push(*msg);
        if let Some(mut c) = (self.respond)(msg) {
            if self.frozen && self.answer_ahead_after_freeze > 0 {
                let fleet_tick = (self.monotonic_ns() - self.base_ns) / 10_000_000;
                if fleet_tick > c.seq {
                    c.seq = fleet_tick;
                    c.t_s = fleet_tick as f64 * 0.01;
                }
            }
            self.board = Some(c);
        }
        Ok(())
    }

    fn drain_commands(
        &mut self,
        mut f: impl FnMut(&VehicleCommandMsg, Result<(), ProtocolError>),
    ) -> Result<()> {
        if let Some(c) = self.board.take() {
            f(&c, check_command(&c, 1, &self.bounds));
        }
        Ok(())
    }

    fn wait_command(&mut self, timeout: Duration) -> Result<bool> {
        self.waits += 1;
        if let Some((n, seq)) = self.sync_after_waits {
            if self.waits == n {
                self.board = Some(sync(seq));
            }
        }
        if self.board.is_some() {
            return Ok(true);
        }
        self.advance(timeout);
        Ok(false)
    }

    fn watch_coordinator(&mut self, _pid: u32) {
        self.following = true;
    }

    fn forget_coordinator(&mut self) {
        self.following = false;
    }

    fn coordinator_exited(&mut self) -> bool {
        let gone = self
            .coordinator_exits_after
            .is_some_and(|k| self.states.iter().any(|s| s.seq >= k));
        self.following && gone
    }

    fn sleep_until_or_coordinator_exit(&mut self, due_ns: u64) -> bool {
        if let Some((step, how_long)) = self.freeze_at {
            let next = self.states.last().map_or(0, |s| s.seq + 1);
            if next == step && !self.frozen {
                self.frozen = true;
                self.advance(how_long);
            }
        }
        if self.coordinator_exited() {
            return true;
        }
        self.sleep_until(due_ns);
        false
    }

    fn sleep_until(&mut self, due_ns: u64) {
        let now = self.monotonic_ns();
        if due_ns > now {
            self.advance(Duration::from_nanos(due_ns - now) + self.lateness);
        }
    }

    fn monotonic_ns(&self) -> u64 {
        self.base_ns + self.elapsed.get().as_nanos() as u64
    }

    fn log(&mut self, row: &TrajectoryRecord) -> Result<()> {
        self.rows.push(*row);
        Ok(())
    }

    fn announce(&mut self, event: Event) {
        self.said.push(match event.kind {
            EventKind::SafeMode { on, detail } => Said::SafeMode {
                on,
                t_s: event.t_s,
                detail,
            },
            other => Said::Other(format!("{other:?}")),
        });
    }

    fn stop_requested(&self) -> bool {
        self.stop_after_waits.is_some_and(|n| self.waits >= n)
    }

    fn posted(
        &mut self,
        _vehicle_id: u32,
    ) -> Result<shoal_core::onboard::medium::PostedCopies, ProtocolError> {
        Ok([None; shoal_core::onboard::medium::POSTED_KEPT])
    }

    fn alone(&self) -> bool {
        self.alone_after_waits.is_some_and(|n| self.waits >= n)
    }
}
