//! The vehicle process: one AUV. It owns its state, writes it on its state board, reads its
//! command from the coordinator's board, runs the orientation loop and integrates its dynamics
//! with exactly the `shared` functions the in-process mode uses, and appends its own rows to its
//! part of `trajectory.csv`.

use anyhow::{bail, Context, Result};
use nalgebra::Vector2;
use shoal_core::event::{Event, EventKind, Source};
use shoal_core::record;
use shoal_core::scenario::Scenario;
use shoal_core::vehicle::VehicleCore;
use shoal_ipc::clock::{monotonic_ns, sleep_until_ns, LazyInstant};
use shoal_ipc::control::{announce, Control, FromChild, StartError, Timing};
use shoal_ipc::percentiles::{histogram, Percentiles};
use shoal_ipc::pidfd::{wait_exits, Pidfd};
use shoal_ipc::protocol::{
    IpcNamespace, VehiclePorts, VehicleStateMsg, COMMAND_FLAG_SYNC, STATE_FLAG_DONE,
    STATE_FLAG_SAFE_MODE,
};
use shoal_ipc::rowfile::RowFile;
use shoal_ipc::sched;
use std::time::{Duration, Instant};

pub use shoal_ipc::control::VehicleArgs as Args;
pub use shoal_ipc::stats::VehicleStats as Stats;

/// Bad arguments (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadArgs(pub String);

/// Runs the vehicle process to the end of the scenario (or a stop).
pub fn run(args: &Args) -> Result<Stats> {
    let sc = Scenario::load(&args.run.scenario)?;
    let n = sc.n();
    let spec = sc
        .vehicles
        .get((args.id as usize).wrapping_sub(1))
        .ok_or_else(|| {
            BadArgs(format!(
                "--id {}: the scenario's vehicles are 1..={n}",
                args.id
            ))
        })?;
    if !(args.run.time_scale.is_finite() && args.run.time_scale > 0.0) {
        return Err(BadArgs(format!("--time-scale {}: must be > 0", args.run.time_scale)).into());
    }
    let control = Control::from_stdin()?;
    let ns = IpcNamespace {
        prefix: args.run.prefix.clone(),
        root: args.run.root.clone(),
    };
    let ports = VehiclePorts::open(&ns, n, args.id, args.run.incarnation)
        .context("opening the vehicle's iceoryx2 ports")?;
    let mut core = VehicleCore::new(spec, sc.orientation);
    // A restarted vehicle continues its own file and resumes from its last logged state: its
    // body stayed where it was while its process was down.
    let resumed = if args.run.incarnation > 0 {
        shoal_ipc::rowfile::last_trajectory_row(&args.run.rows)
    } else {
        None
    };
    if let Some((_, state)) = resumed {
        core.state = state;
    }
    let mut rows = if args.run.incarnation > 0 {
        RowFile::append_records_to(&args.run.rows)
    } else {
        RowFile::create_records(&args.run.rows)
    }
    .with_context(|| format!("opening {}", args.run.rows.display()))?;
    // Room for the whole run now, not in a tick (see `RowFile::reserve`).
    rows.reserve(record::trajectory_bytes(sc.steps + 1))
        .with_context(|| format!("reserving room in {}", args.run.rows.display()))?;
    announce(&FromChild::Ready);
    let t0_ns = match control.wait_start(Duration::from_secs(120)) {
        Ok(t0) => t0,
        Err(StartError::Stopped) => {
            return Ok(Stats {
                vehicle_id: args.id,
                stopped_early: true,
                ..Default::default()
            })
        }
        Err(e) => return Err(e.into()),
    };
    let period_s = sc.dt_s / args.run.time_scale;
    let deadline = Duration::from_secs_f64(match (args.coordinator_deadline_ms, args.run.timing) {
        (Some(ms), _) => ms / 1e3,
        (None, Timing::Lockstep) => 0.75,
        (None, Timing::Realtime) => (3.0 * sc.control_period_s() / args.run.time_scale).max(0.050),
    });
    let mut stats = Stats {
        vehicle_id: args.id,
        ..Default::default()
    };
    let mut l = Loop {
        sc: &sc,
        args,
        ports: &ports,
        control: &control,
        rows: &mut rows,
        coordinator: None,
        safe: false,
        deadline,
        period: Duration::from_secs_f64(period_s),
        resumed_at: resumed.map(|(t, _)| t),
    };
    match args.run.timing {
        Timing::Lockstep => l.lockstep(&mut core, &mut stats)?,
        Timing::Realtime => l.realtime(&mut core, &mut stats, t0_ns)?,
    }
    rows.finish()
        .with_context(|| format!("closing {}", args.run.rows.display()))?;
    Ok(stats)
}

/// What a vehicle does with the command it holds for a step.
#[derive(Debug, Clone, Copy)]
enum Order {
    /// Follow u_i.
    Follow(Vector2<f64>),
    /// Safe inputs (no coordinator, or excluded from the formation).
    Hold,
}

struct Loop<'a> {
    sc: &'a Scenario,
    args: &'a Args,
    ports: &'a VehiclePorts,
    control: &'a Control,
    rows: &'a mut RowFile,
    /// The coordinator process we follow, watched through a pidfd.
    coordinator: Option<Pidfd>,
    safe: bool,
    deadline: Duration,
    period: Duration,
    resumed_at: Option<f64>,
}

impl Loop<'_> {
    fn state_msg(&self, core: &VehicleCore, k: u64) -> VehicleStateMsg {
        let mut m = VehicleStateMsg::new(
            core.vehicle_id,
            k,
            self.sc.time_s(k),
            self.args.run.incarnation,
            &core.state,
        );
        if self.safe {
            m.flags |= STATE_FLAG_SAFE_MODE;
        }
        m
    }

    /// True if a command of tick `seq` is (one of) the coordinator's last.
    fn last_command(&self, seq: u64) -> bool {
        self.sc.ends_at(seq, 2)
    }

    fn watch_coordinator(&mut self, pid: u32) {
        if self.coordinator.as_ref().is_none_or(|p| p.pid != pid) {
            self.coordinator = Pidfd::open(pid).ok();
        }
    }

    fn coordinator_exited(&self) -> bool {
        self.coordinator
            .as_ref()
            .is_some_and(|p| !wait_exits(&[((), p)], None).is_empty())
    }

    fn set_safe(&mut self, safe: bool, t_s: f64, why: &str) {
        if self.safe != safe {
            self.safe = safe;
            tracing::warn!(safe, why, t_s, "safe mode");
            let event = Event::new(
                EventKind::SafeMode {
                    on: safe,
                    detail: why.to_owned(),
                },
                Source::Vehicle,
                t_s,
                monotonic_ns(),
                Some(self.args.id),
            );
            announce(&FromChild::Event(Box::new(event)));
            if safe {
                self.coordinator = None;
            }
        }
    }

    /// Logs the row of step k and integrates to k + 1 (not after the last step).
    fn control_log_advance(
        &mut self,
        core: &mut VehicleCore,
        k: u64,
        order: Order,
        stats: &mut Stats,
    ) -> Result<()> {
        let t_s = self.sc.time_s(k);
        let (out, command) = match order {
            Order::Follow(u) => (core.control(u), u),
            Order::Hold => {
                stats.safe_steps += 1;
                (core.hold(), Vector2::zeros())
            }
        };
        // The values, not their text: the launcher formats them when it merges the parts.
        let row = record::TrajectoryRecord::new(t_s, core.vehicle_id, &core.state, &out, command);
        self.rows
            .append_record(&row)
            .context("writing trajectory rows")?;
        stats.rows += 1;
        if k < self.sc.steps {
            core.advance(&out.inputs, self.sc.dt_s);
            if !core.state.is_finite() {
                bail!(
                    "vehicle {}: state became non-finite at t = {} s",
                    core.vehicle_id,
                    self.sc.time_s(k + 1)
                );
            }
        }
        Ok(())
    }

    /// Lockstep: at a control step k publish the state of tick k, wait for the command of tick
    /// k, step; between control steps, step on the held command. Without a
    /// coordinator (its process exited, or silent past the deadline) the vehicle goes on in safe
    /// mode at wall-clock pace; a SYNC from a (re)started coordinator makes it step on to the
    /// rendezvous tick and wait there; a command ahead of it (it was stopped) makes it skip.
    fn lockstep(&mut self, core: &mut VehicleCore, stats: &mut Stats) -> Result<()> {
        // Map the peers' segments before the first tick (see the coordinator's `lockstep`).
        self.ports.connect()?;
        tracing::debug!("connected to the coordinator's ports");
        let mut k: u64 = 0;
        let mut last_cmd_seen: Option<(u32, u64)> = None;
        let mut rendezvous: Option<u64> = None;
        if let Some(t_resume) = self.resumed_at {
            // Rejoin at the fleet's current tick: the next command tells us which (or SYNC).
            k = ((t_resume / self.sc.dt_s).round() as u64) + 1;
        }
        // The coordinator deadline's clock: from the first liveness check after the last new
        // command (reset by each command, so the every-tick path reads no clock).
        let mut since_command = LazyInstant::default();
        let idle = sched::idle_timeout(self.sc.n());
        // The order of the last exchange, held until the next control step.
        let mut held = Order::Hold;
        while k <= self.sc.steps {
            // Between control steps nothing is exchanged: the vehicle's own loop runs on the
            // held command. A vehicle pacing itself (safe mode, rendezvous) listens every step.
            if !self.sc.is_control_step(k) && !self.safe && rendezvous.is_none() {
                self.control_log_advance(core, k, held, stats)?;
                k += 1;
                continue;
            }
            if rendezvous.is_none_or(|r| k >= r) {
                self.ports.send_state(&self.state_msg(core, k), true)?;
            }
            // Pacing (safe mode, rendezvous) from the step's start, or from the moment the
            // vehicle began pacing within it.
            let mut step_clock = LazyInstant::default();
            if self.safe || rendezvous.is_some() {
                step_clock.mark_now();
            }
            // Liveness is checked after a wait without news, and at least every `idle`
            // through wake-ups that bring none of ours (timed from the first of them).
            let mut last_check = LazyInstant::default();
            let mut check_liveness = false;
            let mut woken = false;
            let order = loop {
                let mut got: Option<(u64, u32, Order, bool, u32, u32)> = None;
                self.ports.drain_commands(|m| {
                    let o = if m.active != 0 {
                        Order::Follow(Vector2::new(m.u1_mps2, m.u2_mps2))
                    } else {
                        Order::Hold
                    };
                    let sync = m.flags & COMMAND_FLAG_SYNC != 0;
                    if got.is_none_or(|g| m.seq >= g.0) {
                        got = Some((m.seq, m.incarnation, o, sync, m.pid, m.flags));
                    }
                    Ok(())
                })?;
                if let Some((seq, inc, o, sync, pid, _)) = got {
                    let new = last_cmd_seen != Some((inc, seq));
                    last_cmd_seen = Some((inc, seq));
                    if new {
                        self.watch_coordinator(pid);
                        since_command.reset();
                        self.set_safe(false, self.sc.time_s(k), "coordinator present");
                    }
                    if sync {
                        if seq > k {
                            rendezvous = Some(seq);
                        } else if seq == k {
                            rendezvous = None;
                            // Already here: announce the state the coordinator waits for.
                            self.ports.send_state(&self.state_msg(core, k), true)?;
                        }
                    } else if seq == k {
                        rendezvous = None;
                        break o;
                    } else if seq > k {
                        // The fleet went on while we were stopped: skip to its next tick.
                        let next = self.sc.next_control_step(seq + 1);
                        stats.skipped_ticks += next - k;
                        k = next;
                        self.ports.send_state(&self.state_msg(core, k), true)?;
                        continue;
                    }
                }
                if rendezvous.is_some_and(|r| k < r) {
                    // Step on to the rendezvous at wall-clock pace, holding.
                    if step_clock.elapsed() >= self.period {
                        break Order::Hold;
                    }
                } else if self.safe {
                    if step_clock.elapsed() >= self.period {
                        break Order::Hold;
                    }
                } else if check_liveness || (woken && last_check.elapsed() >= idle) {
                    // Only after a wait without news (or a timeout's worth of them): not a
                    // ppoll on every wake-up.
                    if self.coordinator_exited() {
                        self.set_safe(true, self.sc.time_s(k), "coordinator process exited");
                    } else if since_command.elapsed() > self.deadline {
                        self.set_safe(true, self.sc.time_s(k), "no command within the deadline");
                    }
                    last_check.mark_now();
                }
                if self.control.stop_requested() {
                    stats.stopped_early = true;
                    return Ok(());
                }
                // Holding at wall-clock pace: wake up in time for the next step.
                let pacing = self.safe || rendezvous.is_some_and(|r| k < r);
                let timeout = if pacing {
                    idle.min(self.period.saturating_sub(step_clock.elapsed()))
                } else {
                    idle
                };
                let woke = self.ports.wait_command(timeout)?;
                check_liveness = !woke;
                woken |= woke;
            };
            held = order;
            self.control_log_advance(core, k, order, stats)?;
            k += 1;
        }
        let mut done = VehicleStateMsg::new(
            core.vehicle_id,
            self.sc.steps + 1,
            self.sc.duration_s,
            self.args.run.incarnation,
            &core.state,
        );
        done.flags |= STATE_FLAG_DONE;
        self.ports.send_state(&done, true)?;
        Ok(())
    }

    fn realtime(&mut self, core: &mut VehicleCore, stats: &mut Stats, t0_ns: u64) -> Result<()> {
        let index = core.vehicle_id as usize - 1;
        let period_ns = self.period.as_secs_f64() * 1e9;
        let stale_after_s = 3.0 * self.sc.control_period_s();
        // (seq, incarnation, t_s, order, wall instant received)
        let mut latest: Option<(u64, u32, f64, Order, Instant)> = None;
        let mut hist = histogram().context("creating a latency histogram")?;
        sched::prepare_periodic();
        // Map the peers' segments now, in the lead before t0, not in the first periods.
        self.ports.connect()?;
        // A restarted vehicle joins the schedule where the clock is.
        let first = if self.args.run.incarnation > 0 {
            ((monotonic_ns().saturating_sub(t0_ns)) as f64 / period_ns).ceil() as u64
        } else {
            0
        };
        let who = sched::Periodic::Vehicle {
            index,
            n: self.sc.n(),
        };
        let due_ns = |k: u64| sched::due_ns(who, t0_ns, period_ns, k);
        for k in first..=self.sc.steps {
            let due = due_ns(k);
            // Sleep until due, waking at once if the coordinator process dies.
            let exited = match self.coordinator.as_ref() {
                Some(p) => !wait_exits(&[((), p)], Some(due)).is_empty(),
                None => {
                    sleep_until_ns(due);
                    false
                }
            };
            // A coordinator that exits after its last tick has finished, not failed.
            let finished = latest.is_some_and(|l| self.last_command(l.0));
            if exited && !finished {
                self.set_safe(true, self.sc.time_s(k), "coordinator process exited");
            }
            if exited {
                self.coordinator = None;
                sleep_until_ns(due);
            }
            let late_ns = monotonic_ns().saturating_sub(due);
            let _ = hist.record(late_ns.max(1));
            stats.wake_ups.record(late_ns, self.sc.time_s(k), period_ns);
            if self.control.stop_requested() {
                stats.stopped_early = true;
                return Ok(());
            }
            let mut newest: Option<(u64, u32, f64, Order, u32)> = None;
            self.ports.drain_commands(|m| {
                if m.flags & COMMAND_FLAG_SYNC == 0
                    && newest.is_none_or(|n| m.seq > n.0 || m.incarnation != n.1)
                {
                    let o = if m.active != 0 {
                        Order::Follow(Vector2::new(m.u1_mps2, m.u2_mps2))
                    } else {
                        Order::Hold
                    };
                    newest = Some((m.seq, m.incarnation, m.t_s, o, m.pid));
                }
                Ok(())
            })?;
            if let Some((seq, inc, t, o, pid)) = newest {
                if latest.is_none_or(|l| seq > l.0 || inc != l.1) {
                    latest = Some((seq, inc, t, o, Instant::now()));
                    self.watch_coordinator(pid);
                    self.set_safe(false, self.sc.time_s(k), "coordinator present");
                }
            }
            let t_s = self.sc.time_s(k);
            self.ports.send_state(&self.state_msg(core, k), false)?;
            let finished = latest.is_some_and(|l| self.last_command(l.0));
            let order = match latest {
                Some((_, _, _, o, _)) if finished => o,
                Some((_, _, _, _, at)) if at.elapsed() > self.deadline => {
                    self.set_safe(true, t_s, "no command within the deadline");
                    Order::Hold
                }
                _ if self.safe => Order::Hold,
                Some((_, _, t_cmd, o, _)) => {
                    if t_s - t_cmd > stale_after_s {
                        stats.stale_commands += 1;
                    }
                    o
                }
                None => {
                    // No command yet: safe inputs (no surge, hold the heading).
                    stats.steps_without_command += 1;
                    Order::Hold
                }
            };
            self.control_log_advance(core, k, order, stats)?;
        }
        stats.lateness_us = Percentiles::from_ns(&hist);
        // Exit after the fleet's last period, not during it: a process's exit (unmapping its
        // segments) costs milliseconds of CPU, and it made the last step of the vehicles still
        // due, and the coordinator's, 3-7 ms late at N = 32.
        sleep_until_ns(due_ns(self.sc.steps + 1));
        Ok(())
    }
}
