//! [`Fleet`]: the run's children and its namespace. It spawns the real binaries, waits until
//! every one is connected (deadline, naming who did not come up), starts them together,
//! supervises them (faults injected when the coordinator reports their time, restarts as the
//! plan says, every child line parsed as a [`FromChild`] and acted on once), stops them (one
//! cooperative path: a `stop` line, then SIGTERM, then SIGKILL), reaps every child, and removes
//! the run's iceoryx2 resources on every path (its `Drop`).
//!
//! Each child is in its own process group (a terminal's Ctrl-C reaches only `shoal`, which
//! stops the children in order) and dies with the launcher (`PR_SET_PDEATHSIG`, and end of
//! file on its stdin).

use crate::affinity::pin_process;
use crate::event_log::EventLog;
use crate::plan::{OnFailure, Plan};
use anyhow::{bail, Context, Result};
use shoal_base::children::{describe, last_line, ChildSet, News, Spawn};
use shoal_base::namespace;
use shoal_base::programs::ProgramPath;
use shoal_base::signals::signals_received;
use shoal_core::event::EventKind;
use shoal_core::faults::{Action, Fault, Target};
use shoal_ipc::control::{FromChild, ToChild};
use shoal_ipc::process::Signal;
use shoal_ipc::protocol::{GateBell, IpcNamespace};
use shoal_ipc::stats::ProcessStats;
use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitStatus;
use std::time::{Duration, Instant};

/// Grace after the `stop` line before SIGTERM.
pub const STOP_GRACE: Duration = Duration::from_millis(700);
/// Grace after SIGTERM before SIGKILL.
pub const TERM_GRACE: Duration = Duration::from_millis(500);

/// How a supervised run ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Every child exited on its own (crashes and kills are faults, handled and recorded;
    /// whether the coordinator finished is for the caller to judge).
    Completed,
    /// SIGINT/SIGTERM to `shoal`.
    Interrupted,
}

/// What [`Fleet::supervise`] keeps track of between its rounds.
struct Watch {
    /// How the run is ending.
    outcome: Outcome,
    /// Stopping every process: since when, and at which stage (0: `stop` sent, 1: SIGTERM,
    /// 2: SIGKILL).
    stopping: Option<(Instant, u8)>,
    /// Per child: its exit was acted on.
    seen_exit: Vec<bool>,
    /// Lockstep: the coordinator failed, and the vehicles are told if none comes back.
    coordinator_failed: bool,
    /// The vehicles were told to go on alone.
    alone_sent: bool,
    /// When the run was seen to be over (no coordinator now or to come).
    over_since: Option<Instant>,
}

/// Builds the spec of a role's process: (role, incarnation, the faults still to come, and for
/// a coordinator restarted by a fault in lockstep the simulated time it meets the fleet at).
pub type SpecFactory<'a> = dyn Fn(Target, u32, &[Fault], Option<f64>) -> ChildSpec + 'a;

/// How to start one child.
#[derive(Debug, Clone)]
pub struct ChildSpec {
    /// Which process of the run it is.
    pub role: Target,
    /// The program, and the file it is started from.
    pub program: ProgramPath,
    /// Arguments.
    pub args: Vec<OsString>,
    /// Where its stderr goes.
    pub log: PathBuf,
    /// CPU to pin it to (None: the scheduler decides).
    pub cpu: Option<usize>,
    /// Environment variables for it.
    pub env: Vec<(String, String)>,
}

/// One supervised child.
pub struct Proc {
    /// Its spec.
    pub spec: ChildSpec,
    /// Its pid.
    pub pid: i32,
    /// Set once it printed `ready`.
    pub ready: bool,
    /// Set once reaped.
    pub exit: Option<ExitStatus>,
    /// What its `stats` line said.
    pub stats: Option<ProcessStats>,
    /// It was sent `start`.
    started: bool,
    /// CLOCK_MONOTONIC when it was reaped, ns.
    exit_ns: u64,
    /// Lines it printed that the supervisor acts on (`at T`, `event {json}`).
    inbox: Vec<FromChild>,
}

/// A set of running children and the run's namespace. Dropping it kills and reaps whatever is
/// still running and removes the namespace's files: no child and no `/dev/shm` entry outlives
/// a run, whatever path it took.
pub struct Fleet {
    /// The children, in spawn order.
    pub procs: Vec<Proc>,
    /// Their processes (index for index).
    children: ChildSet,
    /// The run's iceoryx2 namespace.
    pub ns: IpcNamespace,
    /// The `start` line, for children started later (restarts).
    t0_line: Option<ToChild>,
}

impl Fleet {
    /// An empty fleet in a fresh namespace (stale leftovers of dead runs are removed first).
    pub fn new() -> Result<Self> {
        namespace::clean_stale();
        let ns = namespace::new_run()?;
        // Rung the instant any child exits, before anything else: the peers waiting for it
        // learn of it now and check liveness.
        let bell = GateBell::open(&ns).context("mapping the run's lockstep gate")?;
        let children = ChildSet::with_exit_hook(std::sync::Arc::new(move || bell.ring()));
        Ok(Self {
            procs: Vec::new(),
            children,
            ns,
            t0_line: None,
        })
    }

    /// Spawns a child; returns its index.
    pub fn spawn(&mut self, spec: ChildSpec) -> Result<usize> {
        let mut cmd = spec.program.command();
        cmd.args(&spec.args)
            .envs(spec.env.iter().map(|(k, v)| (k.as_str(), v.as_str())));
        let mut how = Spawn::new(spec.role.to_string(), spec.log.clone());
        how.stdin = true;
        how.stdout_lines = true;
        how.own_group = true;
        // The fleet starts unpinned and is placed at `start` (`broadcast`): start-up is CPU
        // work (exec, scenario, iceoryx2 node and ports) that one CPU did at half the pace
        // (N = 256: 257 processes took 8 s pinned, 4 s unpinned). Later starts (restarts)
        // are placed at once.
        how.cpu = spec.cpu.filter(|_| self.t0_line.is_some());
        let idx = self.children.spawn(cmd, how)?;
        self.procs.push(Proc {
            pid: self.children.pid(idx),
            spec,
            ready: false,
            exit: None,
            stats: None,
            started: false,
            exit_ns: 0,
            inbox: Vec::new(),
        });
        Ok(idx)
    }

    fn handle(&mut self, news: News) {
        match news {
            News::Line(i, line) => {
                let p = &mut self.procs[i];
                match line.parse::<FromChild>() {
                    Ok(FromChild::Ready) => p.ready = true,
                    Ok(FromChild::Stats(stats)) => p.stats = Some(*stats),
                    Ok(msg @ (FromChild::At { .. } | FromChild::Event(_))) => p.inbox.push(msg),
                    // A child's stdout carries nothing else: say so, act on nothing.
                    Err(e) => tracing::warn!(child = %p.spec.role, "{e}"),
                }
            }
            News::Eof(_) => {}
            News::Exited(i) => {
                let p = &mut self.procs[i];
                p.exit = self.children.exit(i);
                p.exit_ns = self.children.exit_ns(i);
            }
        }
    }

    /// Waits for the next news (or `timeout`) and applies it; true if some arrived.
    fn pump(&mut self, timeout: Duration) -> bool {
        match self.children.next_news(timeout) {
            Some(news) => {
                self.handle(news);
                true
            }
            None => false,
        }
    }

    /// Why the fleet cannot connect, if a child exited before it was ready: the child that said
    /// why in its log is preferred to one that died without a word, and a child killed by
    /// SIGBUS is blamed on a full `/dev/shm` when it is (iceoryx2 maps segments it does not
    /// reserve, so which of the processes meets a full tmpfs as an error and which as a SIGBUS
    /// is a race).
    fn failed_before_connecting(&self) -> Option<String> {
        use std::os::unix::process::ExitStatusExt;
        let mut failed: Vec<(&Proc, String)> = self
            .procs
            .iter()
            .filter(|p| p.exit.is_some() && !p.ready)
            .map(|p| (p, last_line(&p.spec.log)))
            .collect();
        failed.sort_by_key(|(p, line)| {
            (
                p.exit.and_then(|e| e.code()).is_none(),
                line.starts_with("(nothing in"),
            )
        });
        let (p, line) = failed.into_iter().next()?;
        let hint = if p.exit.and_then(|e| e.signal()) == Some(Signal::BUS.as_raw()) {
            shoal_ipc::protocol::error::shm_full_hint(shoal_ipc::protocol::error::SHM_DIR)
        } else {
            String::new()
        };
        Some(format!(
            "{} exited ({}) before connecting: {line}{hint}",
            p.spec.role,
            describe(p.exit),
        ))
    }

    /// Waits until every child printed `ready`, failing with the names of those that did not
    /// (and why, when one exited).
    pub fn wait_ready(&mut self, deadline: Duration) -> Result<()> {
        let start = Instant::now();
        loop {
            if let Some(why) = self.failed_before_connecting() {
                bail!(why);
            }
            if self.procs.iter().all(|p| p.ready) {
                return Ok(());
            }
            if signals_received() > 0 {
                bail!(shoal_base::error::Interrupted);
            }
            if start.elapsed() > deadline {
                let missing: Vec<String> = self
                    .procs
                    .iter()
                    .filter(|p| !p.ready)
                    .map(|p| p.spec.role.to_string())
                    .collect();
                bail!("not connected within {deadline:?}: {}", missing.join(", "));
            }
            self.pump(Duration::from_millis(50));
        }
    }

    /// Sends a control line to every running child.
    pub fn broadcast(&mut self, line: ToChild) {
        if let ToChild::Start { .. } = line {
            for p in self.procs.iter_mut() {
                p.started = true;
                if let (Some(cpu), None) = (p.spec.cpu, p.exit) {
                    pin_process(p.pid, cpu);
                }
            }
            self.t0_line = Some(line);
        }
        for i in 0..self.procs.len() {
            if self.procs[i].exit.is_none() {
                self.children.send_line(i, &line);
            }
        }
    }

    /// Sends `line` to one child.
    pub fn send(&mut self, idx: usize, line: ToChild) {
        self.children.send_line(idx, &line);
    }

    /// True once every child has been reaped and all it printed has been read.
    pub fn all_exited(&self) -> bool {
        self.children.all_done()
    }

    /// Supervises until every child exits and no restart is pending. Faults are injected when
    /// the coordinator reports their simulated time; children that die are restarted as the
    /// policy says; every fault, detection, reconfiguration, rejoin, restart and safe-mode
    /// change is recorded in `log`. A signal to `shoal` stops everything (one cooperative path:
    /// `stop`, then SIGTERM, then SIGKILL); a second signal kills at once.
    pub fn supervise(
        &mut self,
        plan: &mut Plan,
        log: &mut EventLog,
        make_spec: &SpecFactory<'_>,
        mut on_tick: impl FnMut(),
    ) -> Outcome {
        let mut w = Watch {
            outcome: Outcome::Completed,
            stopping: None,
            seen_exit: vec![false; self.procs.len()],
            coordinator_failed: false,
            alone_sent: false,
            over_since: None,
        };
        let mut last_tick = Instant::now();
        loop {
            let restarts_pending = w.stopping.is_none() && plan.restart_pending();
            if self.all_exited() && !restarts_pending {
                break;
            }
            self.pump(Duration::from_millis(20));
            while let Some(news) = self.children.try_news() {
                self.handle(news);
            }
            if last_tick.elapsed() > Duration::from_millis(200) {
                on_tick();
                last_tick = Instant::now();
            }
            self.start_late_starters();
            self.act_on_what_children_said(plan, log, make_spec, &w);
            self.on_exits(plan, log, make_spec, &mut w);
            if w.stopping.is_none() {
                self.due_restarts_and_thaws(plan, log, make_spec);
            }
            self.let_vehicles_go_alone(plan, &mut w);
            self.end_after_the_coordinator(plan, &mut w);
            if w.outcome == Outcome::Completed && signals_received() > 0 {
                w.outcome = Outcome::Interrupted;
            }
            if signals_received() >= 2 {
                self.kill_all(Signal::KILL);
                continue;
            }
            self.stop_in_stages(&mut w);
        }
        w.outcome
    }

    /// Late starters (restarted children) get the run's start line once connected.
    fn start_late_starters(&mut self) {
        if let Some(start) = self.t0_line {
            let late: Vec<usize> = (0..self.procs.len())
                .filter(|&i| self.procs[i].ready && !self.procs[i].started)
                .collect();
            for i in late {
                self.procs[i].started = true;
                self.send(i, start);
            }
        }
    }

    /// Acts on what the children said: a coordinator's report of simulated time injects the
    /// faults due by then (unless stopping) and is answered `go`; events are logged.
    fn act_on_what_children_said(
        &mut self,
        plan: &mut Plan,
        log: &mut EventLog,
        make_spec: &SpecFactory<'_>,
        w: &Watch,
    ) {
        for i in 0..self.procs.len() {
            let said = std::mem::take(&mut self.procs[i].inbox);
            for msg in said {
                match msg {
                    FromChild::At { t_s } => {
                        log.t_sim_s = log.t_sim_s.max(t_s);
                        if w.stopping.is_none() {
                            self.inject_due(t_s, plan, log, make_spec);
                        }
                        self.send(i, ToChild::Go);
                    }
                    FromChild::Event(e) => log.record_child(*e, self.procs[i].spec.role),
                    FromChild::Ready | FromChild::Stats(_) => {}
                }
            }
        }
    }

    /// Exits not seen yet: recorded, and restarted as the policy (or a restart fault) says.
    fn on_exits(
        &mut self,
        plan: &mut Plan,
        log: &mut EventLog,
        make_spec: &SpecFactory<'_>,
        w: &mut Watch,
    ) {
        w.seen_exit.resize(self.procs.len(), false);
        for i in 0..self.procs.len() {
            if w.seen_exit[i] || self.procs[i].exit.is_none() {
                continue;
            }
            w.seen_exit[i] = true;
            let p = &self.procs[i];
            let failed = !p.exit.is_some_and(|s| s.success());
            if p.spec.role == Target::Coordinator {
                w.coordinator_failed = failed;
            }
            if !failed {
                continue;
            }
            log.record_at(
                EventKind::ProcessExited {
                    status: describe(p.exit),
                    pid: u32::try_from(p.pid).unwrap_or(0),
                },
                Some(p.spec.role),
                None,
                p.exit_ns,
            );
            if w.stopping.is_some() {
                continue;
            }
            let role = p.spec.role;
            let restart_fault = match role {
                Target::Coordinator => plan.coordinator_died(),
                Target::Vehicle(_) => None,
            };
            if let Some(f) = restart_fault {
                // Lockstep: no simulated time passes while the coordinator is dead, so its
                // restart fault is due now; it meets the fleet at its time.
                let kind = EventKind::FaultInjected {
                    action: f.action,
                    pid: None,
                };
                log.record(kind, Some(role), Some(f.t_s));
                self.restart(role, plan, log, make_spec, Some(f.t_s));
            } else if let OnFailure::LimitReached(restarts) = plan.on_failure(role, Instant::now())
            {
                log.record(EventKind::RestartLimit { restarts }, Some(role), None);
            }
        }
    }

    /// Restarts that are due, and the end of a frozen coordinator's stop window.
    fn due_restarts_and_thaws(
        &mut self,
        plan: &mut Plan,
        log: &mut EventLog,
        make_spec: &SpecFactory<'_>,
    ) {
        for role in plan.take_due_restarts(Instant::now()) {
            self.restart(role, plan, log, make_spec, None);
        }
        if let Some(f) = plan.take_due_thaw(Instant::now()) {
            if let Some(i) = self.current(f.target) {
                let pid = u32::try_from(self.procs[i].pid).ok();
                let kind = EventKind::FaultInjected {
                    action: f.action,
                    pid,
                };
                log.record(kind, Some(f.target), Some(f.t_s));
                self.kill(i, Signal::CONT);
            }
        }
    }

    /// Lockstep vehicles hold for a lost coordinator; if none is coming back, they go on
    /// alone (told once).
    fn let_vehicles_go_alone(&mut self, plan: &Plan, w: &mut Watch) {
        if plan.is_lockstep()
            && w.coordinator_failed
            && !w.alone_sent
            && self.current(Target::Coordinator).is_none()
            && !plan.coordinator_returns()
        {
            tracing::info!("no coordinator is coming back: the vehicles go on alone");
            for i in 0..self.procs.len() {
                if matches!(self.procs[i].spec.role, Target::Vehicle(_))
                    && self.procs[i].exit.is_none()
                {
                    self.send(i, ToChild::Alone);
                }
            }
            w.alone_sent = true;
        }
    }

    /// The run is over once no coordinator runs or is coming back: a vehicle still frozen by a
    /// fault whose end never fell due (its time was never reported) is let go, and whatever
    /// has not finished a while later is stopped: the launcher never waits on a child forever.
    fn end_after_the_coordinator(&mut self, plan: &Plan, w: &mut Watch) {
        let coordinator_over = self.current(Target::Coordinator).is_none()
            && !plan.coordinator_returns()
            && !plan.restart_pending();
        if !(coordinator_over && w.stopping.is_none() && !self.all_exited()) {
            return;
        }
        match w.over_since {
            None => {
                self.kill_all(Signal::CONT);
                w.over_since = Some(Instant::now());
            }
            Some(since) if since.elapsed() > AFTER_THE_END => {
                tracing::warn!(
                    "{:?} after the coordinator's end, children still run: stopping them",
                    AFTER_THE_END
                );
                self.broadcast(ToChild::Stop);
                w.stopping = Some((Instant::now(), 0));
            }
            Some(_) => {}
        }
    }

    /// An interrupted run stops every process: a `stop` line, then SIGTERM after
    /// [`STOP_GRACE`], then SIGKILL after [`TERM_GRACE`].
    fn stop_in_stages(&mut self, w: &mut Watch) {
        if w.outcome != Outcome::Completed && w.stopping.is_none() {
            tracing::info!("interrupted: stopping every process");
            // A stopped (SIGSTOP) child cannot read its `stop` line.
            self.kill_all(Signal::CONT);
            self.broadcast(ToChild::Stop);
            w.stopping = Some((Instant::now(), 0));
        }
        if let Some((since, stage)) = w.stopping {
            if stage == 0 && since.elapsed() > STOP_GRACE {
                self.kill_all(Signal::TERM);
                w.stopping = Some((Instant::now(), 1));
            } else if stage == 1 && since.elapsed() > TERM_GRACE {
                self.kill_all(Signal::KILL);
                w.stopping = Some((Instant::now(), 2));
            }
        }
    }

    /// The running process of a role, if any.
    pub fn current(&self, role: Target) -> Option<usize> {
        (0..self.procs.len())
            .rev()
            .find(|&i| self.procs[i].spec.role == role && self.procs[i].exit.is_none())
    }

    /// Injects the faults due by simulation time `t_s`.
    fn inject_due(
        &mut self,
        t_s: f64,
        plan: &mut Plan,
        log: &mut EventLog,
        make_spec: &SpecFactory<'_>,
    ) {
        for f in plan.take_due_faults(t_s) {
            let role = f.target;
            let sig = match f.action {
                Action::Kill => Some(Signal::KILL),
                Action::Stop => Some(Signal::STOP),
                Action::Continue => Some(Signal::CONT),
                Action::Restart => None,
            };
            log.t_sim_s = log.t_sim_s.max(f.t_s);
            let skipped = |detail: &str| EventKind::FaultSkipped {
                action: f.action,
                detail: detail.into(),
            };
            match (sig, self.current(role)) {
                (Some(sig), Some(i)) => {
                    let pid = u32::try_from(self.procs[i].pid).ok();
                    let kind = EventKind::FaultInjected {
                        action: f.action,
                        pid,
                    };
                    log.record(kind, Some(role), Some(f.t_s));
                    self.kill(i, sig);
                    // The fleet is paused at the fault's tick until our `go`: a kill or a stop
                    // must have taken effect before it, or the victim could still take the
                    // tick's command in one run and not in the next.
                    if let Some(pid) = pid.filter(|_| sig != Signal::CONT) {
                        if !signal_taken(pid, sig, Duration::from_secs(2)) {
                            tracing::warn!(pid, ?sig, "the signal has not taken effect in 2 s");
                        }
                    }
                    if sig == Signal::STOP && role == Target::Coordinator {
                        plan.coordinator_frozen(Instant::now());
                    }
                }
                (None, None) => {
                    let kind = EventKind::FaultInjected {
                        action: f.action,
                        pid: None,
                    };
                    log.record(kind, Some(role), Some(f.t_s));
                    self.restart(role, plan, log, make_spec, Some(f.t_s));
                }
                (None, Some(_)) => log.record(skipped("already running"), Some(role), Some(f.t_s)),
                (Some(_), None) => log.record(skipped("not running"), Some(role), Some(f.t_s)),
            }
        }
    }

    fn restart(
        &mut self,
        role: Target,
        plan: &mut Plan,
        log: &mut EventLog,
        make_spec: &SpecFactory<'_>,
        rendezvous_at: Option<f64>,
    ) {
        let incarnation = plan.next_incarnation(role);
        let spec = make_spec(role, incarnation, plan.remaining_faults(), rendezvous_at);
        match self.spawn(spec) {
            Ok(i) => log.record(
                EventKind::Restarted {
                    incarnation,
                    pid: u32::try_from(self.procs[i].pid).unwrap_or(0),
                },
                Some(role),
                None,
            ),
            Err(e) => log.record(
                EventKind::RestartFailed {
                    detail: format!("{e:#}"),
                },
                Some(role),
                None,
            ),
        }
    }

    /// Sends `sig` to every child not yet reaped.
    pub fn kill_all(&self, sig: Signal) {
        self.children.signal_all(sig);
    }

    /// Sends `sig` to child `idx` if it has not been reaped (through its pidfd: never to a
    /// recycled pid).
    pub fn kill(&self, idx: usize, sig: Signal) {
        self.children.signal(idx, sig);
    }

    /// Kills whatever runs, reaps everything (bounded wait).
    pub fn reap_all(&mut self) {
        if !self.all_exited() {
            self.children.reap_all(Duration::from_secs(5));
        }
    }
}

/// How long children may go on after the run's coordinator is gone for good (its last steps,
/// a replay of frozen time, their exit) before they are stopped.
const AFTER_THE_END: Duration = Duration::from_secs(30);

/// Waits until `pid` shows the effect of `sig` (SIGSTOP: stopped; SIGKILL: dead, a zombie or
/// gone), at most `timeout`; true if it did. Read from `/proc/PID/stat`'s state field.
fn signal_taken(pid: u32, sig: Signal, timeout: Duration) -> bool {
    let wanted: &[char] = if sig == Signal::STOP {
        &['T']
    } else {
        &['Z', 'X']
    };
    let deadline = Instant::now() + timeout;
    loop {
        let state = std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .ok()
            // After the last ')': the command name may hold spaces and parentheses.
            .and_then(|s| {
                s.rsplit_once(')')
                    .and_then(|(_, rest)| rest.trim().chars().next())
            });
        match state {
            None => return true,
            Some(c) if wanted.contains(&c) => return true,
            Some(_) if Instant::now() >= deadline => return false,
            Some(_) => std::thread::sleep(Duration::from_micros(200)),
        }
    }
}

impl Drop for Fleet {
    fn drop(&mut self) {
        self.reap_all();
        namespace::remove(&self.ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::{Restart, RestartPolicy};
    use shoal_base::programs::Program;
    use shoal_core::faults::Fault;
    use std::process::Command;

    /// A child that says `ready`, waits for `start`, then runs `then` (sh).
    fn sh_child(role: Target, dir: &std::path::Path, then: &str) -> ChildSpec {
        let script = format!("echo ready; read start; {then}");
        ChildSpec {
            role,
            // Any program's name will do as the shell's `argv[0]`.
            program: ProgramPath {
                program: Program::Vehicle,
                path: PathBuf::from("/bin/sh"),
            },
            args: vec!["-c".into(), script.into()],
            log: dir.join(format!("{}.log", role.to_string().replace(' ', "-"))),
            cpu: None,
            env: Vec::new(),
        }
    }

    const ON_FAILURE: Restart = Restart {
        policy: RestartPolicy::OnFailure,
        max: 1,
        backoff: Duration::from_millis(10),
    };

    #[test]
    fn a_stop_and_a_kill_are_seen_to_take_effect_before_the_fleet_goes_on() {
        let mut child = Command::new("sleep").arg("30").spawn().unwrap();
        let pid = child.id();
        assert!(
            !signal_taken(pid, Signal::STOP, Duration::from_millis(50)),
            "still running"
        );
        shoal_ipc::process::signal(pid as i32, Signal::STOP).unwrap();
        assert!(signal_taken(pid, Signal::STOP, Duration::from_secs(5)));
        shoal_ipc::process::signal(pid as i32, Signal::KILL).unwrap();
        assert!(signal_taken(pid, Signal::KILL, Duration::from_secs(5)));
        child.wait().unwrap();
    }

    #[test]
    fn a_fleet_starts_together_reads_what_its_children_say_and_restarts_a_failed_one_once() {
        let dir = tempfile::tempdir().unwrap();
        let stats = r#"stats {"ticks":3,"missed_deadlines":0,"max_lateness_us":0.0,"max_lateness_t_s":0.0,"stale_states":0,"discarded_samples":0,"vehicles_lost":0,"vehicles_rejoined":0,"stopped_early":false,"loop_wall_s":0.1,"tick_span_s":0.05,"tick_us":{"count":0,"p50":0.0,"p99":0.0,"p999":0.0,"max":0.0,"cdf":[]}}"#;
        let coordinator_says = format!(
            "echo 'not a control line'; echo 'at 1.5'; read go; \
             echo 'event {{\"kind\":\"reconfigured\",\"n_active\":1,\"active\":[2],\"t_s\":1.5,\"t_sim_s\":1.5,\"source\":\"coordinator\",\"wall_ns\":5}}'; \
             echo '{stats}'"
        );
        let d = dir.path().to_owned();
        let make_spec =
            move |role: Target, incarnation: u32, _: &[Fault], _: Option<f64>| match role {
                // The restarted vehicle ends well.
                Target::Vehicle(_) if incarnation > 0 => sh_child(role, &d, "exit 0"),
                Target::Vehicle(_) => sh_child(role, &d, "exit 7"),
                Target::Coordinator => sh_child(role, &d, &coordinator_says),
            };
        let mut fleet = Fleet::new().unwrap();
        fleet
            .spawn(make_spec(Target::Coordinator, 0, &[], None))
            .unwrap();
        fleet
            .spawn(make_spec(Target::Vehicle(2), 0, &[], None))
            .unwrap();
        fleet.wait_ready(Duration::from_secs(20)).unwrap();
        fleet.broadcast(ToChild::Start { t0_ns: 1 });
        let mut log = EventLog::new(0);
        let mut plan = Plan::new(Vec::<Fault>::new(), ON_FAILURE, ON_FAILURE);
        let outcome = fleet.supervise(&mut plan, &mut log, &make_spec, || {});
        assert_eq!(outcome, Outcome::Completed);
        assert_eq!(fleet.procs.len(), 3, "the vehicle was restarted once");
        let c = fleet.procs[0]
            .stats
            .as_ref()
            .and_then(ProcessStats::coordinator);
        assert_eq!(c.map(|c| c.ticks), Some(3));
        assert!(fleet.procs[1].exit.is_some_and(|s| s.code() == Some(7)));
        assert!(fleet.procs[2].exit.is_some_and(|s| s.success()));
        let kinds: Vec<_> = log.entries.iter().map(|e| e.kind_name()).collect();
        assert!(kinds.contains(&"reconfigured"), "{kinds:?}");
        assert!(kinds.contains(&"process_exited") && kinds.contains(&"restarted"));
        let child = log
            .entries
            .iter()
            .find(|e| e.kind_name() == "reconfigured")
            .unwrap();
        assert_eq!(child.reported_by, Some(Target::Coordinator));
        assert_eq!(
            log.t_sim_s, 1.5,
            "the report point moved the launcher's simulated time"
        );
        let ns = fleet.ns.clone();
        drop(fleet);
        assert!(!std::path::Path::new(ns.root.trim_end_matches('/')).exists());
    }

    #[test]
    fn a_child_that_dies_before_connecting_is_named_with_its_last_words() {
        let dir = tempfile::tempdir().unwrap();
        let mut fleet = Fleet::new().unwrap();
        let mut spec = sh_child(Target::Vehicle(4), dir.path(), "");
        spec.args = vec!["-c".into(), "echo 'no scenario here' >&2; exit 2".into()];
        fleet.spawn(spec).unwrap();
        let e = fleet
            .wait_ready(Duration::from_secs(20))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("vehicle 4 exited (exit code 2) before connecting"),
            "{e}"
        );
        assert!(e.contains("no scenario here"), "{e}");
    }

    #[test]
    fn of_two_children_dead_before_connecting_the_one_that_said_why_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let mut fleet = Fleet::new().unwrap();
        // As on a full /dev/shm: one process meets it as a SIGBUS, another as an error.
        let mut bus = sh_child(Target::Vehicle(1), dir.path(), "");
        bus.args = vec!["-c".into(), "kill -BUS $$".into()];
        let mut says = sh_child(Target::Vehicle(2), dir.path(), "");
        says.args = vec![
            "-c".into(),
            "echo 'error: ServiceConfigCouldNotBeCreated' >&2; exit 1".into(),
        ];
        fleet.spawn(bus).unwrap();
        fleet.spawn(says).unwrap();
        let start = Instant::now();
        while fleet.procs.iter().any(|p| p.exit.is_none()) {
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "children not reaped"
            );
            fleet.pump(Duration::from_millis(50));
        }
        let e = fleet.failed_before_connecting().unwrap();
        assert!(
            e.starts_with("vehicle 2 exited (exit code 1) before connecting"),
            "{e}"
        );
        assert!(e.contains("ServiceConfigCouldNotBeCreated"), "{e}");
        fleet.procs.remove(1);
        let e = fleet.failed_before_connecting().unwrap();
        assert!(
            e.starts_with("vehicle 1 exited (killed by signal 7) before connecting"),
            "{e}"
        );
    }
}
