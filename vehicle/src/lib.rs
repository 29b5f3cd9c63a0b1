//! The vehicle process: one AUV. It owns its state, publishes it, receives its command, runs
//! the orientation loop and integrates its dynamics with exactly the `shared` functions the
//! in-process mode uses, and appends its own rows to its part of `trajectory.csv`.

use anyhow::{bail, Context, Result};
use clap::{Parser, ValueEnum};
use nalgebra::Vector2;
use shoal_shared::child::{self, Control, RowFile};
use shoal_shared::protocol::{IpcNamespace, VehiclePorts, VehicleStateMsg, STATE_FLAG_DONE};
use shoal_shared::record;
use shoal_shared::scenario::Scenario;
use shoal_shared::vehicle::VehicleCore;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Timing mode (see `shoal run --help`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Timing {
    /// Tick by tick with the coordinator; deterministic.
    Lockstep,
    /// On this process's own wall-clock timer.
    Realtime,
}

/// Command line of `shoal-vehicle` (started by `shoal run`, not by hand).
#[derive(Debug, Clone, Parser)]
#[command(
    name = "shoal-vehicle",
    about = "One Shoal AUV process (started by `shoal run`)"
)]
pub struct Args {
    /// Scenario file.
    #[arg(long)]
    pub scenario: PathBuf,
    /// This vehicle's id, 1..N.
    #[arg(long)]
    pub id: u32,
    /// iceoryx2 prefix of the run.
    #[arg(long)]
    pub prefix: String,
    /// iceoryx2 root directory of the run.
    #[arg(long)]
    pub root: String,
    /// File for this vehicle's trajectory rows.
    #[arg(long)]
    pub rows: PathBuf,
    /// Timing mode.
    #[arg(long, value_enum, default_value_t = Timing::Lockstep)]
    pub timing: Timing,
    /// Realtime: simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// Restart count of this vehicle id (0 for the first start).
    #[arg(long, default_value_t = 0)]
    pub incarnation: u32,
    /// Lockstep: give up if no command arrives for this long, s.
    #[arg(long, default_value_t = 30.0)]
    pub command_timeout_s: f64,
    /// Log format on stderr.
    #[arg(long)]
    pub log_json: bool,
}

/// Counters reported to the launcher at the end.
#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct Stats {
    /// Vehicle id.
    pub vehicle_id: u32,
    /// Rows written.
    pub rows: u64,
    /// Realtime: steps started later than one period after their due time.
    pub missed_deadlines: u64,
    /// Realtime: worst lateness of a step, us.
    pub max_lateness_us: f64,
    /// Realtime: steps that used a command older than 3 control periods.
    pub stale_commands: u64,
    /// Realtime: steps before any command arrived (inputs: zero surge, hold heading).
    pub steps_without_command: u64,
    /// True if the run was stopped before its end.
    pub stopped_early: bool,
    /// Realtime: lateness of each step's wake-up after its due time, us.
    pub lateness_us: child::Percentiles,
}

/// Bad arguments (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadArgs(pub String);

/// Runs the vehicle process to the end of the scenario (or a stop).
pub fn run(args: &Args) -> Result<Stats> {
    let sc = Scenario::load(&args.scenario)?;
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
    if !(args.time_scale.is_finite() && args.time_scale > 0.0) {
        return Err(BadArgs(format!("--time-scale {}: must be > 0", args.time_scale)).into());
    }
    let control = Control::from_stdin();
    let ns = IpcNamespace {
        prefix: args.prefix.clone(),
        root: args.root.clone(),
    };
    let ports =
        VehiclePorts::open(&ns, n, args.id).context("opening the vehicle's iceoryx2 ports")?;
    let mut rows = RowFile::create(&args.rows, record::TRAJECTORY_HEADER)
        .with_context(|| format!("creating {}", args.rows.display()))?;
    child::announce_ready();
    let t0_ns = match control.wait_start(Duration::from_secs(120)) {
        Ok(t0) => t0,
        Err(child::StartError::Stopped) => {
            return Ok(Stats {
                vehicle_id: args.id,
                stopped_early: true,
                ..Default::default()
            })
        }
        Err(e) => return Err(e.into()),
    };
    let mut core = VehicleCore::new(spec, sc.orientation);
    let mut stats = Stats {
        vehicle_id: args.id,
        ..Default::default()
    };
    let mut loop_ = Loop {
        sc: &sc,
        args,
        ports: &ports,
        control: &control,
        rows: &mut rows,
        line: String::new(),
    };
    match args.timing {
        Timing::Lockstep => loop_.lockstep(&mut core, &mut stats)?,
        Timing::Realtime => loop_.realtime(&mut core, &mut stats, t0_ns)?,
    }
    Ok(stats)
}

struct Loop<'a> {
    sc: &'a Scenario,
    args: &'a Args,
    ports: &'a VehiclePorts,
    control: &'a Control,
    rows: &'a mut RowFile,
    line: String,
}

impl Loop<'_> {
    /// Logs the row of step k and integrates to k + 1 (not after the last step).
    fn control_log_advance(
        &mut self,
        core: &mut VehicleCore,
        k: u64,
        command: Option<Vector2<f64>>,
        stats: &mut Stats,
    ) -> Result<()> {
        let t_s = self.sc.time_s(k);
        let out = match command {
            Some(u) => core.control(u),
            None => core.hold(),
        };
        let command = command.unwrap_or_else(Vector2::zeros);
        self.line.clear();
        record::push_trajectory_row(
            &mut self.line,
            t_s,
            core.vehicle_id,
            &core.state,
            &out,
            command,
        );
        self.rows
            .append(&self.line)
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

    fn lockstep(&mut self, core: &mut VehicleCore, stats: &mut Stats) -> Result<()> {
        let id = core.vehicle_id;
        let index = id as usize - 1;
        let timeout = Duration::from_secs_f64(self.args.command_timeout_s);
        for k in 0..=self.sc.steps {
            let msg =
                VehicleStateMsg::new(id, k, self.sc.time_s(k), self.args.incarnation, &core.state);
            self.ports.send_state(&msg, true)?;
            let deadline = Instant::now() + timeout;
            let command = loop {
                let mut found = None;
                self.ports.drain_commands(|m| {
                    if m.seq == k {
                        let e = m.commands[index];
                        found = Some(Vector2::new(e.u1_mps2, e.u2_mps2));
                    }
                    Ok(())
                })?;
                if let Some(c) = found {
                    break c;
                }
                if self.control.stop_requested() {
                    stats.stopped_early = true;
                    return Ok(());
                }
                let left = deadline.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    bail!("vehicle {id}: no command for tick {k} within {timeout:?}");
                }
                self.ports
                    .wait_command(left.min(Duration::from_millis(50)))?;
            };
            self.control_log_advance(core, k, Some(command), stats)?;
        }
        let mut done = VehicleStateMsg::new(
            id,
            self.sc.steps + 1,
            self.sc.duration_s,
            self.args.incarnation,
            &core.state,
        );
        done.flags |= STATE_FLAG_DONE;
        self.ports.send_state(&done, true)?;
        Ok(())
    }

    fn realtime(&mut self, core: &mut VehicleCore, stats: &mut Stats, t0_ns: u64) -> Result<()> {
        let id = core.vehicle_id;
        let index = id as usize - 1;
        let period_ns = self.sc.dt_s / self.args.time_scale * 1e9;
        let stale_after_s = 3.0 * self.sc.dt_s;
        let mut latest: Option<(u64, f64, Vector2<f64>)> = None;
        let mut hist = child::histogram().context("creating a latency histogram")?;
        child::prepare_periodic();
        for k in 0..=self.sc.steps {
            let due = t0_ns + (k as f64 * period_ns) as u64;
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
            self.ports.drain_commands(|m| {
                if latest.is_none_or(|(seq, _, _)| m.seq > seq) {
                    let e = m.commands[index];
                    latest = Some((m.seq, m.t_s, Vector2::new(e.u1_mps2, e.u2_mps2)));
                }
                Ok(())
            })?;
            let t_s = self.sc.time_s(k);
            self.ports.send_state(
                &VehicleStateMsg::new(id, k, t_s, self.args.incarnation, &core.state),
                false,
            )?;
            let command = match latest {
                Some((_, t_cmd, u)) => {
                    if t_s - t_cmd > stale_after_s {
                        stats.stale_commands += 1;
                    }
                    Some(u)
                }
                None => {
                    // No command yet: safe inputs (no surge, hold the heading).
                    stats.steps_without_command += 1;
                    None
                }
            };
            self.control_log_advance(core, k, command, stats)?;
        }
        stats.lateness_us = child::Percentiles::from_ns(&hist);
        Ok(())
    }
}
