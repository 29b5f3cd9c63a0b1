//! The coordinator process: subscribes to every vehicle's state, runs the coordinator step
//! (Jacobi transform, shape control (43), center tracking (44), `U = Phi^-1 F`) with the same
//! `shared` function as the in-process mode, publishes one fleet command per tick, and writes
//! `formation.csv` rows.

use anyhow::{bail, Context, Result};
use clap::{Parser, ValueEnum};
use nalgebra::Vector2;
use shoal_shared::child::{self, histogram, Control, Percentiles, RowFile};
use shoal_shared::protocol::{CoordinatorPorts, IpcNamespace, VehicleStateMsg, STATE_FLAG_DONE};
use shoal_shared::record;
use shoal_shared::scenario::Scenario;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Timing mode (see `shoal run --help`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Timing {
    /// Tick by tick; waits for every vehicle's state of tick k before commanding tick k.
    Lockstep,
    /// On this process's own wall-clock timer, from the latest states.
    Realtime,
}

/// Command line of `shoal-coordinator` (started by `shoal run`, not by hand).
#[derive(Debug, Clone, Parser)]
#[command(
    name = "shoal-coordinator",
    about = "The Shoal formation coordinator process (started by `shoal run`)"
)]
pub struct Args {
    /// Scenario file.
    #[arg(long)]
    pub scenario: PathBuf,
    /// iceoryx2 prefix of the run.
    #[arg(long)]
    pub prefix: String,
    /// iceoryx2 root directory of the run.
    #[arg(long)]
    pub root: String,
    /// File for formation.csv rows.
    #[arg(long)]
    pub rows: PathBuf,
    /// Timing mode.
    #[arg(long, value_enum, default_value_t = Timing::Lockstep)]
    pub timing: Timing,
    /// Realtime: simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// Restart count (0 for the first start).
    #[arg(long, default_value_t = 0)]
    pub incarnation: u32,
    /// Lockstep: give up if a vehicle's state does not arrive for this long, s.
    #[arg(long, default_value_t = 30.0)]
    pub state_timeout_s: f64,
    /// Log format on stderr.
    #[arg(long)]
    pub log_json: bool,
}

/// Counters reported to the launcher at the end.
#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct Stats {
    /// Control ticks computed.
    pub ticks: u64,
    /// Realtime: ticks started later than one period after their due time.
    pub missed_deadlines: u64,
    /// Realtime: worst lateness of a tick, us.
    pub max_lateness_us: f64,
    /// Realtime: vehicle states older than 3 control periods when used.
    pub stale_states: u64,
    /// Realtime: ticks skipped because some vehicle had not reported yet.
    pub ticks_waiting_for_vehicles: u64,
    /// Samples discarded as out of order (older than one already held).
    pub discarded_samples: u64,
    /// True if the run was stopped before its end.
    pub stopped_early: bool,
    /// Wall time from the first to the last tick, s.
    pub loop_wall_s: f64,
    /// Lockstep: wall time per tick (command k-1 sent to command k sent); realtime: lateness
    /// of each tick's wake-up after its due time. Microseconds.
    pub tick_us: Percentiles,
}

/// Bad arguments (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadArgs(pub String);

/// Runs the coordinator to the end of the scenario (or a stop).
pub fn run(args: &Args) -> Result<Stats> {
    let sc = Scenario::load(&args.scenario)?;
    if !(args.time_scale.is_finite() && args.time_scale > 0.0) {
        return Err(BadArgs(format!("--time-scale {}: must be > 0", args.time_scale)).into());
    }
    let control = Control::from_stdin();
    let ns = IpcNamespace {
        prefix: args.prefix.clone(),
        root: args.root.clone(),
    };
    let ports =
        CoordinatorPorts::open(&ns, sc.n()).context("opening the coordinator's iceoryx2 ports")?;
    let mut rows = RowFile::create(&args.rows, &record::formation_header(sc.n()))
        .with_context(|| format!("creating {}", args.rows.display()))?;
    child::announce_ready();
    let t0_ns = match control.wait_start(Duration::from_secs(120)) {
        Ok(t0) => t0,
        Err(child::StartError::Stopped) => {
            return Ok(Stats {
                stopped_early: true,
                ..Default::default()
            })
        }
        Err(e) => return Err(e.into()),
    };
    let mut stats = Stats::default();
    let mut c = Coordinator {
        sc: &sc,
        args,
        ports: &ports,
        control: &control,
        rows: &mut rows,
        line: String::new(),
    };
    match args.timing {
        Timing::Lockstep => c.lockstep(&mut stats)?,
        Timing::Realtime => c.realtime(&mut stats, t0_ns)?,
    }
    Ok(stats)
}

struct Coordinator<'a> {
    sc: &'a Scenario,
    args: &'a Args,
    ports: &'a CoordinatorPorts,
    control: &'a Control,
    rows: &'a mut RowFile,
    line: String,
}

impl Coordinator<'_> {
    /// The coordinator step at tick k from the given states; logs the row and sends commands.
    fn step(&mut self, k: u64, states: &[VehicleStateMsg], wake: bool) -> Result<()> {
        let t_s = self.sc.time_s(k);
        let positions: Vec<Vector2<f64>> = states.iter().map(|m| m.state().position_m()).collect();
        let velocities: Vec<Vector2<f64>> = states
            .iter()
            .map(|m| m.state().world_velocity_mps())
            .collect();
        let step = self.sc.formation.step(t_s, &positions, &velocities);
        self.line.clear();
        record::push_formation_row(&mut self.line, t_s, &step);
        self.rows
            .append(&self.line)
            .context("writing formation rows")?;
        self.ports
            .send_commands(k, t_s, self.args.incarnation, &step.commands_mps2, wake)?;
        Ok(())
    }

    /// Blocks until `done(held)` or the deadline, draining states into `held` via `accept`.
    fn collect<S>(
        &self,
        timeout: Duration,
        held: &mut S,
        mut accept: impl FnMut(&mut S, &VehicleStateMsg),
        done: impl Fn(&S) -> bool,
    ) -> Result<bool> {
        let deadline = Instant::now() + timeout;
        loop {
            self.ports.drain_states(|m| accept(held, m))?;
            if done(held) {
                return Ok(true);
            }
            if self.control.stop_requested() {
                return Ok(false);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(false);
            }
            self.ports.wait_state(left.min(Duration::from_millis(50)))?;
        }
    }

    fn lockstep(&mut self, stats: &mut Stats) -> Result<()> {
        let n = self.sc.n();
        let timeout = Duration::from_secs_f64(self.args.state_timeout_s);
        let mut held: Vec<Option<VehicleStateMsg>> = vec![None; n];
        let mut hist = histogram().context("creating a latency histogram")?;
        let started = Instant::now();
        let mut last_send = started;
        for k in 0..=self.sc.steps {
            held.iter_mut().for_each(|h| *h = None);
            let complete = self.collect(
                timeout,
                &mut (&mut held, &mut stats.discarded_samples),
                |(held, discarded), m| {
                    if m.seq == k {
                        held[m.vehicle_id as usize - 1] = Some(*m);
                    } else {
                        **discarded += 1;
                    }
                },
                |(held, _)| held.iter().all(Option::is_some),
            )?;
            if !complete {
                if self.control.stop_requested() {
                    stats.stopped_early = true;
                    return Ok(());
                }
                let missing: Vec<String> = (1..=n)
                    .filter(|i| held[i - 1].is_none())
                    .map(|i| i.to_string())
                    .collect();
                bail!(
                    "tick {k}: no state from vehicle(s) {} within {timeout:?}",
                    missing.join(", ")
                );
            }
            let states: Vec<VehicleStateMsg> = held.iter().flatten().copied().collect();
            self.step(k, &states, true)?;
            stats.ticks += 1;
            let now = Instant::now();
            if k > 0 {
                let _ = hist.record((now - last_send).as_nanos().max(1) as u64);
            }
            last_send = now;
        }
        stats.loop_wall_s = started.elapsed().as_secs_f64();
        stats.tick_us = Percentiles::from_ns(&hist);
        // Stay until every vehicle has taken its last command (a vanished publisher could take
        // an unread sample with it).
        let mut done = vec![false; n];
        let all_done = self.collect(
            Duration::from_secs(10),
            &mut done,
            |done, m| {
                if m.flags & STATE_FLAG_DONE != 0 {
                    done[m.vehicle_id as usize - 1] = true;
                }
            },
            |done| done.iter().all(|d| *d),
        )?;
        if !all_done && !self.control.stop_requested() {
            tracing::warn!("not every vehicle confirmed its last tick");
        }
        Ok(())
    }

    fn realtime(&mut self, stats: &mut Stats, t0_ns: u64) -> Result<()> {
        let n = self.sc.n();
        let period_ns = self.sc.dt_s / self.args.time_scale * 1e9;
        let stale_after_s = 3.0 * self.sc.dt_s;
        let mut latest: Vec<Option<VehicleStateMsg>> = vec![None; n];
        let mut hist = histogram().context("creating a latency histogram")?;
        let started = Instant::now();
        // The coordinator ticks half a period after the vehicles: the states of tick k are
        // then in, and command k reaches every vehicle before its tick k + 1, so each vehicle
        // step sees exactly one fresh command (a fixed one-step delay, no staircase for the
        // heading observer to differentiate).
        child::prepare_periodic();
        for k in 0..=self.sc.steps {
            let due = t0_ns + ((k as f64 + 0.5) * period_ns) as u64;
            if child::monotonic_ns() < due {
                child::sleep_until_ns(due);
            }
            let late_ns = child::monotonic_ns().saturating_sub(due);
            let _ = hist.record(late_ns.max(1));
            stats.max_lateness_us = stats.max_lateness_us.max(late_ns as f64 / 1e3);
            if late_ns as f64 > period_ns {
                stats.missed_deadlines += 1;
            }
            if self.control.stop_requested() {
                stats.stopped_early = true;
                return Ok(());
            }
            let mut discarded = 0;
            self.ports.drain_states(|m| {
                let slot = &mut latest[m.vehicle_id as usize - 1];
                if slot.is_none_or(|h| m.seq > h.seq || m.incarnation != h.incarnation) {
                    *slot = Some(*m);
                } else {
                    discarded += 1;
                }
            })?;
            stats.discarded_samples += discarded;
            if latest.iter().any(Option::is_none) {
                stats.ticks_waiting_for_vehicles += 1;
                continue;
            }
            let t_s = self.sc.time_s(k);
            let states: Vec<VehicleStateMsg> = latest.iter().flatten().copied().collect();
            stats.stale_states += states
                .iter()
                .filter(|m| t_s - m.t_s > stale_after_s)
                .count() as u64;
            self.step(k, &states, false)?;
            stats.ticks += 1;
        }
        stats.loop_wall_s = started.elapsed().as_secs_f64();
        stats.tick_us = Percentiles::from_ns(&hist);
        Ok(())
    }
}
