//! What the coordinator's loops need from the world, as one trait ([`CoordinatorIo`]): its
//! ports (every vehicle's state board, the command board, the gate), the vehicles' processes
//! (watched through pidfds), its row file, the launcher (events, report points, `go`, stop),
//! and the clocks. [`ProcessIo`] is the real process's; the loops' unit tests give them a fake
//! fleet with a fake clock.

use anyhow::{Context, Result};
use nalgebra::Vector2;
use shoal_core::event::Event;
use shoal_core::onboard::medium::{Heard, PostedCopies};
use shoal_ipc::clock::{monotonic_ns, Clock, SystemClock};
use shoal_ipc::control::{announce, Control, FromChild, Misbehave};
use shoal_ipc::pidfd::{wait_exits, Pidfd};
use shoal_ipc::protocol::CommandTick;
use shoal_ipc::protocol::{CoordinatorPorts, ProtocolError, VehicleStateMsg};
use shoal_ipc::rowfile::RowFile;
use std::time::Duration;

/// The world as the coordinator's loop sees it.
pub trait CoordinatorIo {
    /// Its clock: a cheap handle, so a loop can read the time while the ports are borrowed
    /// (inside a drain).
    type Clock: Clock;
    /// The clock.
    fn clock(&self) -> Self::Clock;
    /// Maps every vehicle's state board now (before the first tick or period).
    fn connect(&mut self) -> Result<()>;
    /// Calls `f` with every vehicle's state that changed since the last call: the vehicle
    /// whose board it was on, the message, and its verdict (`check_state`, and that it names
    /// its board's vehicle): a refused state is never to be used.
    fn drain_states(
        &mut self,
        f: impl FnMut(u32, &VehicleStateMsg, Result<(), ProtocolError>),
    ) -> Result<()>;
    /// Blocks until a state notification or `timeout`; true if one arrived (false: timed out,
    /// or woken to check the vehicles' liveness).
    fn wait_state(&mut self, timeout: Duration) -> Result<bool>;
    /// Writes every vehicle's command of tick `seq` (`None`: excluded); with `arm`, first arms
    /// the gate for the states these commands ask for (lockstep).
    fn write_commands(
        &mut self,
        tick: CommandTick,
        commands: &[Option<Vector2<f64>>],
        heard: &[Heard],
        flags: u32,
        arm: bool,
    ) -> Result<()>;
    /// Writes what the medium carries of each vehicle (`copies[i]`: vehicle i's copies of its
    /// state on the water) for the vehicles that fly the law themselves.
    fn write_medium(&mut self, copies: &[PostedCopies]);
    /// Wakes every vehicle waiting for the commands just written.
    fn publish_commands(&mut self);
    /// Watches vehicle `i`'s process `pid`; false if it cannot be watched (already gone).
    fn watch(&mut self, i: usize, pid: u32) -> bool;
    /// Stops watching vehicle `i`'s process.
    fn unwatch(&mut self, i: usize);
    /// Those of the watched vehicles `among` whose process has exited, waiting for one until
    /// CLOCK_MONOTONIC `until_ns` (None: not at all).
    fn exited(&mut self, among: &[usize], until_ns: Option<u64>) -> Vec<usize>;
    /// True if process `pid` is alive.
    fn alive(&mut self, pid: u32) -> bool;
    /// CLOCK_MONOTONIC now, ns.
    fn monotonic_ns(&self) -> u64;
    /// Appends one formation record.
    fn log(&mut self, record: &[u8]) -> Result<()>;
    /// Appends one replay record (a [`shoal_core::record::TickRecord`]'s bytes; realtime).
    fn record_tick(&mut self, record: &[u8]) -> Result<()>;
    /// Tells the launcher something happened.
    fn announce(&mut self, event: Event);
    /// Tells the launcher simulated time reached the report point `t_s`.
    fn report_at(&mut self, t_s: f64);
    /// Waits for the launcher's `go` (after acting on a report), at most `timeout`.
    fn wait_go(&mut self, timeout: Duration) -> bool;
    /// True once the launcher (or a signal) asked this process to stop.
    fn stop_requested(&self) -> bool;
}

/// The real process's world.
pub struct ProcessIo<'a> {
    /// The coordinator's ports.
    pub ports: CoordinatorPorts,
    /// Its part of `formation.csv`.
    pub rows: &'a mut RowFile,
    /// Its replay record (realtime; None: not recorded).
    pub ticks: Option<&'a mut RowFile>,
    /// The launcher's control channel.
    pub control: &'a Control,
    /// Entry i: vehicle i + 1's process, watched.
    pub pidfds: Vec<Option<Pidfd>>,
    /// Test fixture: the garbage it sends (`--misbehave`), and room for its commands.
    pub misbehave: Option<(Misbehave, Vec<Option<Vector2<f64>>>)>,
}

impl CoordinatorIo for ProcessIo<'_> {
    type Clock = SystemClock;

    fn clock(&self) -> SystemClock {
        SystemClock
    }

    fn connect(&mut self) -> Result<()> {
        Ok(self.ports.connect()?)
    }

    fn drain_states(
        &mut self,
        f: impl FnMut(u32, &VehicleStateMsg, Result<(), ProtocolError>),
    ) -> Result<()> {
        Ok(self.ports.drain_states(f)?)
    }

    fn wait_state(&mut self, timeout: Duration) -> Result<bool> {
        Ok(self.ports.wait_state(timeout)?)
    }

    fn write_commands(
        &mut self,
        tick: CommandTick,
        commands: &[Option<Vector2<f64>>],
        heard: &[Heard],
        flags: u32,
        arm: bool,
    ) -> Result<()> {
        let commands = match &mut self.misbehave {
            None => commands,
            Some((m, bad)) => {
                bad.clear();
                bad.extend(commands.iter().map(|u| u.map(|u| m.command(tick.t_s, u))));
                bad
            }
        };
        Ok(self
            .ports
            .write_commands(tick, commands, heard, flags, arm)?)
    }

    fn write_medium(&mut self, copies: &[PostedCopies]) {
        self.ports.write_medium(|i| copies[i]);
    }

    fn publish_commands(&mut self) {
        self.ports.publish_commands();
    }

    fn watch(&mut self, i: usize, pid: u32) -> bool {
        self.pidfds[i] = Pidfd::open(pid).ok();
        self.pidfds[i].is_some()
    }

    fn unwatch(&mut self, i: usize) {
        self.pidfds[i] = None;
    }

    fn exited(&mut self, among: &[usize], until_ns: Option<u64>) -> Vec<usize> {
        let watched: Vec<(usize, &Pidfd)> = among
            .iter()
            .filter_map(|&i| self.pidfds[i].as_ref().map(|p| (i, p)))
            .collect();
        wait_exits(&watched, until_ns)
    }

    fn alive(&mut self, pid: u32) -> bool {
        Pidfd::open(pid).is_ok_and(|p| !p.exited())
    }

    fn monotonic_ns(&self) -> u64 {
        monotonic_ns()
    }

    fn log(&mut self, record: &[u8]) -> Result<()> {
        self.rows
            .append_committed(record)
            .context("writing formation rows")
    }

    fn record_tick(&mut self, record: &[u8]) -> Result<()> {
        match self.ticks.as_deref_mut() {
            Some(t) => t
                .append_committed(record)
                .context("writing the replay record"),
            None => Ok(()),
        }
    }

    fn announce(&mut self, event: Event) {
        announce(&FromChild::Event(Box::new(event)));
    }

    fn report_at(&mut self, t_s: f64) {
        announce(&FromChild::At { t_s });
    }

    fn wait_go(&mut self, timeout: Duration) -> bool {
        self.control.wait_go(timeout)
    }

    fn stop_requested(&self) -> bool {
        self.control.stop_requested()
    }
}
