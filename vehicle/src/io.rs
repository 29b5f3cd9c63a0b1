//! What a vehicle's loops need from the world, as one trait ([`VehicleIo`]): its ports (its
//! state board, the coordinator's command board, the gate), the coordinator's liveness, its row
//! file, the launcher (events, stop), and the clocks. [`ProcessIo`] is the real process's; the
//! loops' unit tests give them a fake one with a fake clock.

use anyhow::{Context, Result};
use shoal_core::event::Event;
use shoal_core::onboard::medium::PostedCopies;
use shoal_core::record::TrajectoryRecord;
use shoal_ipc::clock::{monotonic_ns, sleep_until_ns, Clock};
use shoal_ipc::control::{announce, Control, FromChild, Misbehave};
use shoal_ipc::pidfd::{wait_exits, Pidfd};
use shoal_ipc::protocol::{ProtocolError, VehicleCommandMsg, VehiclePorts, VehicleStateMsg};
use shoal_ipc::rowfile::RowFile;
use std::time::{Duration, Instant};

/// The world as a vehicle's loop sees it.
pub trait VehicleIo: Clock {
    /// Maps the coordinator's segments now (before the first tick or period).
    fn connect(&mut self) -> Result<()>;
    /// Publishes a state; with `wake`, also notifies the coordinator (lockstep).
    fn send_state(&mut self, msg: &VehicleStateMsg, wake: bool) -> Result<()>;
    /// Calls `f` with this vehicle's command if the coordinator wrote a new one since the last
    /// call, and its verdict (`check_command`): a refused command is never to be applied.
    fn drain_commands(
        &mut self,
        f: impl FnMut(&VehicleCommandMsg, Result<(), ProtocolError>),
    ) -> Result<()>;
    /// Blocks until a command notification or `timeout`; true if one arrived (false: timed
    /// out, or woken to check the coordinator's liveness).
    fn wait_command(&mut self, timeout: Duration) -> Result<bool>;
    /// Follows the coordinator process `pid` (watched until [`VehicleIo::forget_coordinator`]).
    fn watch_coordinator(&mut self, pid: u32);
    /// Stops following the coordinator (it is lost).
    fn forget_coordinator(&mut self);
    /// True if the followed coordinator's process has exited.
    fn coordinator_exited(&mut self) -> bool;
    /// Sleeps until CLOCK_MONOTONIC `due_ns`, waking at once if the followed coordinator's
    /// process exits; true if it did.
    fn sleep_until_or_coordinator_exit(&mut self, due_ns: u64) -> bool;
    /// Sleeps until CLOCK_MONOTONIC `due_ns`.
    fn sleep_until(&mut self, due_ns: u64);
    /// CLOCK_MONOTONIC now, ns.
    fn monotonic_ns(&self) -> u64;
    /// Appends one row (a binary trajectory record).
    fn log(&mut self, row: &TrajectoryRecord) -> Result<()>;
    /// Tells the launcher something happened.
    fn announce(&mut self, event: Event);
    /// True once the launcher (or a signal) asked this process to stop.
    fn stop_requested(&self) -> bool;
    /// True once the launcher said no coordinator is coming back (lockstep).
    fn alone(&self) -> bool;
    /// The copies of vehicle `vehicle_id`'s state on the water (the medium board, read when
    /// this vehicle flies the law itself), checked: a refused entry is never used.
    fn posted(&mut self, vehicle_id: u32) -> Result<PostedCopies, ProtocolError>;
}

/// The real process's world.
pub struct ProcessIo<'a> {
    /// This vehicle's ports.
    pub ports: VehiclePorts,
    /// Its part of `trajectory.csv`.
    pub rows: &'a mut RowFile,
    /// The launcher's control channel.
    pub control: &'a Control,
    /// The coordinator process we follow, watched through a pidfd.
    pub coordinator: Option<Pidfd>,
    /// Test fixture: the garbage it sends, and the fleet size (`--misbehave`).
    pub misbehave: Option<(Misbehave, usize)>,
}

impl Clock for ProcessIo<'_> {
    fn now(&self) -> Instant {
        Instant::now()
    }
}

impl VehicleIo for ProcessIo<'_> {
    fn connect(&mut self) -> Result<()> {
        Ok(self.ports.connect()?)
    }

    fn send_state(&mut self, msg: &VehicleStateMsg, wake: bool) -> Result<()> {
        match self.misbehave {
            None => Ok(self.ports.send_state(msg, wake)?),
            Some((m, n)) => Ok(self.ports.send_state(&m.state(msg, n), wake)?),
        }
    }

    fn drain_commands(
        &mut self,
        f: impl FnMut(&VehicleCommandMsg, Result<(), ProtocolError>),
    ) -> Result<()> {
        Ok(self.ports.drain_commands(f)?)
    }

    fn wait_command(&mut self, timeout: Duration) -> Result<bool> {
        Ok(self.ports.wait_command(timeout)?)
    }

    fn watch_coordinator(&mut self, pid: u32) {
        if self.coordinator.as_ref().is_none_or(|p| p.pid != pid) {
            self.coordinator = Pidfd::open(pid).ok();
        }
    }

    fn forget_coordinator(&mut self) {
        self.coordinator = None;
    }

    fn coordinator_exited(&mut self) -> bool {
        self.coordinator.as_ref().is_some_and(Pidfd::exited)
    }

    fn sleep_until_or_coordinator_exit(&mut self, due_ns: u64) -> bool {
        match self.coordinator.as_ref() {
            Some(p) => !wait_exits(&[((), p)], Some(due_ns)).is_empty(),
            None => {
                sleep_until_ns(due_ns);
                false
            }
        }
    }

    fn sleep_until(&mut self, due_ns: u64) {
        sleep_until_ns(due_ns);
    }

    fn monotonic_ns(&self) -> u64 {
        monotonic_ns()
    }

    fn log(&mut self, row: &TrajectoryRecord) -> Result<()> {
        self.rows
            .append_record(row)
            .context("writing trajectory rows")
    }

    fn announce(&mut self, event: Event) {
        announce(&FromChild::Event(Box::new(event)));
    }

    fn stop_requested(&self) -> bool {
        self.control.stop_requested()
    }

    fn alone(&self) -> bool {
        self.control.alone()
    }

    fn posted(&mut self, vehicle_id: u32) -> Result<PostedCopies, ProtocolError> {
        self.ports.posted(vehicle_id)
    }
}
