//! The launcher's control channel with its children, one line at a time, as typed messages
//! parsed and printed in one place ([`ToChild`], [`FromChild`]), and the arguments every child
//! takes ([`ChildArgs`], [`VehicleArgs`], [`CoordinatorArgs`]), which the launcher builds as
//! these structs and hands over as one argument, their JSON (`to_args`, read back by
//! `from_args`).
//!
//! The launcher writes to each child's stdin: `start <t0_ns>` (the CLOCK_MONOTONIC instant at
//! which simulated time 0 begins, shared by every process on the machine), `go` (after acting
//! on an `at` report) and `stop`. End of file on stdin means the launcher is gone, which is
//! treated as `stop`, so a killed launcher never leaves orphans; SIGTERM and SIGINT also
//! request a stop. The child answers on stdout: `ready` once its ports are open, `at <t_s>`
//! when simulated time reaches a report point, `event {json}` (an [`Event`]) and, at the end,
//! `stats {json}` (its [`ProcessStats`]).

use crate::protocol::VehicleStateMsg;
use crate::stats::ProcessStats;
use shoal_core::event::Event;
use shoal_core::faults::{Action, Fault, Target};
use std::ffi::OsString;
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

/// Timing mode of a run (see `shoal run --help`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Timing {
    /// Tick by tick: vehicles and coordinator exchange every step; deterministic.
    Lockstep,
    /// Every process on its own wall-clock timer, using the latest samples.
    Realtime,
}

impl Timing {
    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Timing::Lockstep => "lockstep",
            Timing::Realtime => "realtime",
        }
    }
}

/// The arguments every child process (vehicle or coordinator) takes from `shoal run`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChildArgs {
    /// Scenario file.
    pub scenario: PathBuf,
    /// iceoryx2 prefix of the run.
    pub prefix: String,
    /// iceoryx2 root directory of the run.
    pub root: String,
    /// File for this process's rows (trajectory or formation records).
    pub rows: PathBuf,
    /// Timing mode.
    pub timing: Timing,
    /// Realtime: simulated seconds per wall second.
    pub time_scale: f64,
    /// Restart count of this process (0 for the first start).
    pub incarnation: u32,
    /// Log JSON lines on stderr.
    pub log_json: bool,
    /// Realtime: do not write the replay record (`shoal bench` measures what it costs).
    pub no_replay_record: bool,
}

/// A child's arguments as one argument, their JSON, and back.
fn to_json_args(args: &impl serde::Serialize) -> Vec<OsString> {
    // Plain data (numbers, strings, paths as UTF-8 text): serialising it cannot fail; a path
    // that is not UTF-8 is refused when the child reads it back.
    vec![serde_json::to_string(args).unwrap_or_default().into()]
}

fn from_json_args<T: serde::de::DeserializeOwned>(
    what: &str,
    args: &[OsString],
) -> Result<T, String> {
    let [json] = args else {
        return Err(format!(
            "{what}: expected one argument (its arguments as JSON), got {}",
            args.len()
        ));
    };
    let text = json
        .to_str()
        .ok_or_else(|| format!("{what}: its argument is not UTF-8"))?;
    serde_json::from_str(text).map_err(|e| format!("{what}: its argument: {e}"))
}

/// Arguments of a vehicle process (started by `shoal run`, not by hand).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleArgs {
    /// The arguments every child takes.
    pub run: ChildArgs,
    /// This vehicle's id, 1..N.
    pub id: u32,
    /// The coordinator is lost when no command arrives for this long (wall, ms): the vehicle
    /// then enters safe mode (zero surge force, hold heading) and keeps integrating and logging.
    /// Default: realtime 3 control periods at the time scale (at least 50 ms); lockstep 750
    /// (longer than the coordinator's 250 ms wait for a hung vehicle), counted from the first
    /// wait without news (at most one idle timeout, 20 ms, after the last command). A
    /// coordinator whose process exits is noticed at once through a pidfd.
    pub coordinator_deadline_ms: Option<f64>,
    /// Test fixture: send garbage from a simulated time on (`nan@T`, `inf@T`, `wrong-id@T`,
    /// `stale-seq@T`).
    pub misbehave: Option<Misbehave>,
}

impl VehicleArgs {
    /// The argument list (without the program name) that [`VehicleArgs::from_args`] reads.
    pub fn to_args(&self) -> Vec<OsString> {
        to_json_args(self)
    }

    /// Reads the arguments [`VehicleArgs::to_args`] wrote.
    pub fn from_args(args: &[OsString]) -> Result<Self, String> {
        from_json_args("shoal-vehicle", args)
    }
}

/// Arguments of the coordinator process (started by `shoal run`, not by hand).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoordinatorArgs {
    /// The arguments every child takes.
    pub run: ChildArgs,
    /// A vehicle silent for this long (wall, ms) is lost. Default: realtime 3 control periods
    /// at the time scale (at least 50 ms, the scheduling noise of a shared VM); lockstep 250
    /// (a lockstep tick has no wall-clock period; a false alarm would cost determinism).
    pub hang_deadline_ms: Option<f64>,
    /// Simulated times (s) at which to print `at T` for the launcher's fault injection; in
    /// lockstep the coordinator then waits for `go`.
    pub report_at: Vec<f64>,
    /// Lockstep: vehicles the run's faults bring back (the end of a stop window, a restart):
    /// the fleet waits for each at the first tick at or after T, so that two runs with the
    /// same faults are the same. Ignored in realtime.
    pub rejoin_at: Vec<Rejoin>,
    /// Lockstep: this coordinator's own stop windows: frozen after the report of T1, it meets
    /// the fleet again at the first tick at or after T2.
    pub pause: Vec<Pause>,
    /// Lockstep, a restarted coordinator: meet the fleet at the first tick at or after this
    /// simulated time (the restart fault's), s; without it, 5 ticks ahead of the fleet.
    pub rendezvous_at: Option<f64>,
    /// Test fixture: send garbage commands from a simulated time on (`nan@T`, `inf@T`).
    pub misbehave: Option<Misbehave>,
}

impl CoordinatorArgs {
    /// The argument list (without the program name) that [`CoordinatorArgs::from_args`] reads.
    pub fn to_args(&self) -> Vec<OsString> {
        to_json_args(self)
    }

    /// Reads the arguments [`CoordinatorArgs::to_args`] wrote.
    pub fn from_args(args: &[OsString]) -> Result<Self, String> {
        from_json_args("shoal-coordinator", args)
    }
}

/// A value that travels in a child's arguments as its short text form (`3@45`, `100-120`,
/// `nan@50`): its `Display` and `FromStr`.
macro_rules! as_text_in_json {
    ($t:ty) => {
        impl From<$t> for String {
            fn from(v: $t) -> String {
                v.to_string()
            }
        }

        impl TryFrom<String> for $t {
            type Error = String;

            fn try_from(s: String) -> Result<Self, String> {
                s.parse()
            }
        }
    };
}

as_text_in_json!(Rejoin);
as_text_in_json!(Pause);
as_text_in_json!(Misbehave);

/// A vehicle a fault brings back at a simulated time (`ID@T`): thawed at the end of its stop
/// window, or restarted.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Rejoin {
    /// The vehicle, 1..N.
    pub vehicle_id: u32,
    /// When, s (simulation time).
    pub t_s: f64,
}

impl Rejoin {
    /// The vehicles `faults` bring back: each `continue` (the end of a stop window) and each
    /// `restart` of a vehicle, in the faults' order.
    pub fn of_faults(faults: &[Fault]) -> Vec<Rejoin> {
        faults
            .iter()
            .filter_map(|f| match (f.action, f.target) {
                (Action::Continue | Action::Restart, Target::Vehicle(vehicle_id)) => Some(Rejoin {
                    vehicle_id,
                    t_s: f.t_s,
                }),
                _ => None,
            })
            .collect()
    }
}

impl std::fmt::Display for Rejoin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}@{}", self.vehicle_id, self.t_s)
    }
}

impl std::str::FromStr for Rejoin {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (id, at) = s
            .split_once('@')
            .ok_or_else(|| format!("`{s}`: expected ID@T"))?;
        let vehicle_id = id
            .parse()
            .map_err(|_| format!("`{id}`: not a vehicle id"))?;
        let t_s: f64 = at.parse().map_err(|_| format!("`{at}`: not a time"))?;
        if !t_s.is_finite() {
            return Err(format!("`{at}`: not a finite time"));
        }
        Ok(Self { vehicle_id, t_s })
    }
}

/// A stop window of the coordinator (`T1-T2`, simulated times).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Pause {
    /// Frozen from this time, s.
    pub from_s: f64,
    /// Back at this time, s.
    pub to_s: f64,
}

impl Pause {
    /// The coordinator's stop windows in `faults` (each `stop` of the coordinator with the
    /// next `continue` of it), in time order.
    pub fn of_faults(faults: &[Fault]) -> Vec<Pause> {
        let mut pauses = Vec::new();
        let mut from = None;
        for f in faults.iter().filter(|f| f.target == Target::Coordinator) {
            match (f.action, from) {
                (Action::Stop, None) => from = Some(f.t_s),
                (Action::Continue, Some(from_s)) => {
                    pauses.push(Pause {
                        from_s,
                        to_s: f.t_s,
                    });
                    from = None;
                }
                _ => {}
            }
        }
        pauses
    }
}

impl std::fmt::Display for Pause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}-{}", self.from_s, self.to_s)
    }
}

impl std::str::FromStr for Pause {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (a, b) = s
            .split_once('-')
            .ok_or_else(|| format!("`{s}`: expected T1-T2"))?;
        let time = |t: &str| -> Result<f64, String> {
            let x: f64 = t.parse().map_err(|_| format!("`{t}`: not a time"))?;
            if x.is_finite() && x >= 0.0 {
                Ok(x)
            } else {
                Err(format!("`{t}`: not a finite time >= 0"))
            }
        };
        let (from_s, to_s) = (time(a)?, time(b)?);
        if to_s < from_s {
            return Err(format!("`{s}`: ends before it starts"));
        }
        Ok(Self { from_s, to_s })
    }
}

/// What a misbehaving child (a test fixture) sends wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MisbehaveKind {
    /// A NaN position (vehicle) or command (coordinator).
    Nan,
    /// An infinite speed (vehicle) or command (coordinator).
    Inf,
    /// Another vehicle's id (vehicle).
    WrongId,
    /// Ticks 10 behind its own (vehicle).
    StaleSeq,
}

/// A test fixture of the child binaries (`--misbehave KIND@T`): from simulated time `from_s`
/// on, the child sends garbage of `kind`, so the tests can show what the receivers make of it
/// through the real processes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Misbehave {
    /// What goes wrong.
    pub kind: MisbehaveKind,
    /// From when, s (simulation time).
    pub from_s: f64,
}

impl Misbehave {
    const KINDS: [(&'static str, MisbehaveKind); 4] = [
        ("nan", MisbehaveKind::Nan),
        ("inf", MisbehaveKind::Inf),
        ("wrong-id", MisbehaveKind::WrongId),
        ("stale-seq", MisbehaveKind::StaleSeq),
    ];

    /// `msg` of a fleet of `n` as this fixture sends it (unchanged before `from_s`).
    pub fn state(&self, msg: &VehicleStateMsg, n: usize) -> VehicleStateMsg {
        let mut m = *msg;
        if m.t_s >= self.from_s {
            match self.kind {
                MisbehaveKind::Nan => m.x_m = f64::NAN,
                MisbehaveKind::Inf => m.u_mps = f64::INFINITY,
                MisbehaveKind::WrongId => m.vehicle_id = m.vehicle_id % n.max(1) as u32 + 1,
                MisbehaveKind::StaleSeq => m.seq = m.seq.saturating_sub(10),
            }
        }
        m
    }

    /// A command u_i of tick time `t_s` as this fixture sends it.
    pub fn command(&self, t_s: f64, u: nalgebra::Vector2<f64>) -> nalgebra::Vector2<f64> {
        match self.kind {
            _ if t_s < self.from_s => u,
            MisbehaveKind::Nan => nalgebra::Vector2::new(f64::NAN, u.y),
            MisbehaveKind::Inf => nalgebra::Vector2::new(u.x, f64::INFINITY),
            MisbehaveKind::WrongId | MisbehaveKind::StaleSeq => u,
        }
    }
}

impl std::fmt::Display for Misbehave {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = Self::KINDS
            .iter()
            .find(|(_, k)| *k == self.kind)
            .map_or("?", |(n, _)| *n);
        write!(f, "{name}@{}", self.from_s)
    }
}

impl std::str::FromStr for Misbehave {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (kind, at) = s
            .split_once('@')
            .ok_or_else(|| format!("`{s}`: expected KIND@T (nan, inf, wrong-id, stale-seq)"))?;
        let kind = Self::KINDS
            .iter()
            .find(|(n, _)| *n == kind)
            .map(|(_, k)| *k)
            .ok_or_else(|| format!("`{kind}`: not one of nan, inf, wrong-id, stale-seq"))?;
        let from_s: f64 = at.parse().map_err(|_| format!("`{at}`: not a time"))?;
        if !from_s.is_finite() {
            return Err(format!("`{at}`: not a finite time"));
        }
        Ok(Self { kind, from_s })
    }
}

/// Why a control line could not be understood.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("control line `{line}`: {reason}")]
pub struct ControlError {
    /// The line as received.
    pub line: String,
    /// What is wrong with it.
    pub reason: String,
}

fn bad(line: &str, reason: impl std::fmt::Display) -> ControlError {
    ControlError {
        line: line.chars().take(200).collect(),
        reason: reason.to_string(),
    }
}

/// A line from the launcher to a child.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ToChild {
    /// Simulated time 0 begins at CLOCK_MONOTONIC `t0_ns`.
    Start {
        /// The instant, ns.
        t0_ns: u64,
    },
    /// Go on after an `at` report (the launcher has injected its faults).
    Go,
    /// Lockstep, to the vehicles: the coordinator is gone and none is coming back; a vehicle
    /// holding for it goes on alone.
    Alone,
    /// Stop cooperatively.
    Stop,
}

impl std::fmt::Display for ToChild {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ToChild::Start { t0_ns } => write!(f, "start {t0_ns}"),
            ToChild::Go => write!(f, "go"),
            ToChild::Alone => write!(f, "alone"),
            ToChild::Stop => write!(f, "stop"),
        }
    }
}

impl std::str::FromStr for ToChild {
    type Err = ControlError;

    fn from_str(line: &str) -> Result<Self, ControlError> {
        let mut words = line.split_whitespace();
        let msg = match (words.next(), words.next()) {
            (Some("start"), Some(t0)) => ToChild::Start {
                t0_ns: t0.parse().map_err(|e| bad(line, e))?,
            },
            (Some("go"), None) => ToChild::Go,
            (Some("alone"), None) => ToChild::Alone,
            (Some("stop"), None) => ToChild::Stop,
            _ => return Err(bad(line, "expected `start T0_NS`, `go`, `alone` or `stop`")),
        };
        match words.next() {
            None => Ok(msg),
            Some(_) => Err(bad(line, "trailing words")),
        }
    }
}

/// A line from a child to the launcher.
#[derive(Debug, Clone, PartialEq)]
pub enum FromChild {
    /// Its ports are open.
    Ready,
    /// Simulated time reached the report point `t_s` (lockstep: it waits for `go`).
    At {
        /// The report point, s.
        t_s: f64,
    },
    /// Something happened (a detection, a reconfiguration, a safe-mode change...).
    Event(Box<Event>),
    /// Its final counters.
    Stats(Box<ProcessStats>),
}

impl std::fmt::Display for FromChild {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FromChild::Ready => write!(f, "ready"),
            FromChild::At { t_s } => write!(f, "at {t_s}"),
            FromChild::Event(e) => {
                let json = serde_json::to_string(e).map_err(|_| std::fmt::Error)?;
                write!(f, "event {json}")
            }
            FromChild::Stats(s) => {
                let json = serde_json::to_string(s).map_err(|_| std::fmt::Error)?;
                write!(f, "stats {json}")
            }
        }
    }
}

impl std::str::FromStr for FromChild {
    type Err = ControlError;

    fn from_str(line: &str) -> Result<Self, ControlError> {
        let (word, rest) = line.split_once(' ').unwrap_or((line, ""));
        match word {
            "ready" if rest.is_empty() => Ok(FromChild::Ready),
            "at" => {
                let t_s: f64 = rest.trim().parse().map_err(|e| bad(line, e))?;
                if !t_s.is_finite() {
                    return Err(bad(line, "the time is not finite"));
                }
                Ok(FromChild::At { t_s })
            }
            "event" => serde_json::from_str(rest)
                .map(|e| FromChild::Event(Box::new(e)))
                .map_err(|e| bad(line, e)),
            "stats" => serde_json::from_str(rest)
                .map(|s| FromChild::Stats(Box::new(s)))
                .map_err(|e| bad(line, e)),
            _ => Err(bad(
                line,
                "expected `ready`, `at T`, `event {..}` or `stats {..}`",
            )),
        }
    }
}

/// Tells the launcher `msg` (one line on stdout). A launcher that is gone is not an error
/// here: the child notices it on its stdin.
pub fn announce(msg: &FromChild) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{msg}");
    let _ = out.flush();
}

/// Set by SIGTERM, SIGINT, a `stop` line or the end of stdin.
static STOP: AtomicBool = AtomicBool::new(false);
/// Set by the launcher's `alone`.
static ALONE: AtomicBool = AtomicBool::new(false);

/// The launcher's control channel as seen by a child process.
pub struct Control {
    start: Receiver<u64>,
    go: Receiver<()>,
}

/// Why waiting for `start` ended without one.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// A stop arrived (or the launcher went away) first.
    #[error("stopped before the run started")]
    Stopped,
    /// No start within the deadline.
    #[error("no start from the launcher within {0:?}")]
    Timeout(Duration),
    /// The signal handlers could not be installed.
    #[error("installing the SIGTERM/SIGINT handlers: {0}")]
    Signals(std::io::Error),
}

/// How often a child waiting for `start` looks at the signal flag. Every vehicle waits there
/// through the fleet's start-up: polling every 50 ms, 3000 of them woke 60,000 times a second
/// between them while the fleet was still starting.
pub const START_SIGNAL_POLL: Duration = Duration::from_millis(250);

impl Control {
    /// Installs the SIGTERM/SIGINT handlers and starts reading stdin.
    pub fn from_stdin() -> Result<Self, StartError> {
        for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
            signal_hook::flag::register(sig, &STOP).map_err(StartError::Signals)?;
        }
        let (tx, rx) = std::sync::mpsc::channel();
        let (go_tx, go_rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let stdin = std::io::stdin();
            for line in stdin.lock().lines() {
                let Ok(line) = line else { break };
                match line.parse::<ToChild>() {
                    Ok(ToChild::Start { t0_ns }) => {
                        let _ = tx.send(t0_ns);
                    }
                    Ok(ToChild::Go) => {
                        let _ = go_tx.send(());
                    }
                    Ok(ToChild::Alone) => ALONE.store(true, Ordering::SeqCst),
                    Ok(ToChild::Stop) => break,
                    Err(e) => tracing::warn!("{e}"),
                }
            }
            STOP.store(true, Ordering::SeqCst);
        });
        Ok(Self {
            start: rx,
            go: go_rx,
        })
    }

    /// Blocks until the launcher answers `go` (after acting on an `at` report), a stop, or
    /// the timeout. True if `go` came.
    pub fn wait_go(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while !self.stop_requested() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            if self
                .go
                .recv_timeout(left.min(Duration::from_millis(20)))
                .is_ok()
            {
                return true;
            }
        }
        false
    }

    /// True once a stop was requested (stop line, EOF on stdin, SIGTERM or SIGINT).
    pub fn stop_requested(&self) -> bool {
        STOP.load(Ordering::SeqCst)
    }

    /// True once the launcher said `alone`: no coordinator is coming back.
    pub fn alone(&self) -> bool {
        ALONE.load(Ordering::SeqCst)
    }

    /// Blocks until `start <t0_ns>` arrives. A stop line or EOF ends the wait at once (the
    /// reader drops the channel); a signal within [`START_SIGNAL_POLL`].
    pub fn wait_start(&self, timeout: Duration) -> Result<u64, StartError> {
        let deadline = Instant::now() + timeout;
        loop {
            if self.stop_requested() {
                return Err(StartError::Stopped);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(StartError::Timeout(timeout));
            }
            match self.start.recv_timeout(left.min(START_SIGNAL_POLL)) {
                Ok(t0) => return Ok(t0),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return Err(StartError::Stopped),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use shoal_core::event::{EventKind, LossCause, Source};

    fn child_args() -> impl Strategy<Value = ChildArgs> {
        (
            "[a-z/._ -]{1,30}",
            "[a-z0-9_]{1,12}",
            any::<bool>(),
            0.001..1000.0f64,
            any::<u32>(),
            any::<bool>(),
            any::<bool>(),
        )
            .prop_map(
                |(path, prefix, rt, time_scale, incarnation, log_json, no_replay_record)| {
                    ChildArgs {
                        scenario: PathBuf::from(format!("/{path}/s.toml")),
                        prefix: prefix.clone(),
                        root: format!("/dev/shm/shoal/{prefix}/"),
                        rows: PathBuf::from(format!("/{path}/rows")),
                        timing: if rt {
                            Timing::Realtime
                        } else {
                            Timing::Lockstep
                        },
                        time_scale,
                        incarnation,
                        log_json,
                        no_replay_record,
                    }
                },
            )
    }

    proptest! {
        #[test]
        fn a_childs_argument_list_parses_back_into_its_arguments(
            run in child_args(),
            id in 1u32..=256,
            deadline in proptest::option::of(0.0..1e6f64),
            report_at in proptest::collection::vec(0.0..1e4f64, 0..4),
            rejoin_at in proptest::collection::vec(
                (1u32..=256, 0.0..1e4f64).prop_map(|(vehicle_id, t_s)| Rejoin { vehicle_id, t_s }),
                0..4,
            ),
        ) {
            let misbehave = Some(Misbehave { kind: MisbehaveKind::StaleSeq, from_s: 12.5 });
            let v = VehicleArgs { run: run.clone(), id, coordinator_deadline_ms: deadline, misbehave };
            let parsed = VehicleArgs::from_args(&v.to_args());
            prop_assert_eq!(parsed.unwrap(), v);
            let c = CoordinatorArgs {
                run,
                hang_deadline_ms: deadline,
                report_at,
                rejoin_at,
                pause: vec![Pause { from_s: 40.0, to_s: 45.5 }],
                rendezvous_at: deadline,
                misbehave: None,
            };
            let parsed = CoordinatorArgs::from_args(&c.to_args());
            prop_assert_eq!(parsed.unwrap(), c);
        }
    }

    #[test]
    fn the_faults_name_who_comes_back_when_and_the_coordinators_own_pauses() {
        let mut faults = Vec::new();
        for spec in [
            "stop:2@40-45",
            "kill:3@60",
            "restart:3@90",
            "stop:coordinator@100-120",
        ] {
            faults.extend(shoal_core::faults::parse(spec, 6, 200.0).unwrap());
        }
        faults.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        let back: Vec<(u32, f64)> = Rejoin::of_faults(&faults)
            .iter()
            .map(|r| (r.vehicle_id, r.t_s))
            .collect();
        assert_eq!(back, [(2, 45.0), (3, 90.0)]);
        assert_eq!(
            Pause::of_faults(&faults),
            [Pause {
                from_s: 100.0,
                to_s: 120.0
            }]
        );
        assert_eq!(
            "100-120".parse::<Pause>(),
            Ok(Pause {
                from_s: 100.0,
                to_s: 120.0
            })
        );
        assert!("120-100"
            .parse::<Pause>()
            .unwrap_err()
            .contains("ends before"));
        assert!("3@nan".parse::<Rejoin>().unwrap_err().contains("finite"));
    }

    #[test]
    fn every_control_line_reads_back_what_it_prints() {
        for m in [
            ToChild::Start { t0_ns: 123_456_789 },
            ToChild::Go,
            ToChild::Alone,
            ToChild::Stop,
        ] {
            assert_eq!(m.to_string().parse::<ToChild>(), Ok(m));
        }
        let event = Event::new(
            EventKind::FaultDetected {
                cause: LossCause::Exited,
                detail: None,
            },
            Source::Coordinator,
            60.01,
            42,
            Some(3),
        );
        let stats = ProcessStats::Coordinator(crate::stats::CoordinatorStats {
            ticks: 7,
            ..Default::default()
        });
        for m in [
            FromChild::Ready,
            FromChild::At { t_s: 60.0 },
            FromChild::Event(Box::new(event)),
            FromChild::Stats(Box::new(stats)),
        ] {
            let line = m.to_string();
            assert!(!line.contains('\n'), "{line}");
            assert_eq!(line.parse::<FromChild>(), Ok(m), "{line}");
        }
    }

    #[test]
    fn a_malformed_control_line_is_refused_saying_why() {
        for bad in [
            "start",
            "start x",
            "start 1 2",
            "go now",
            "",
            "launch",
            "stop!",
        ] {
            let e = bad.parse::<ToChild>().unwrap_err();
            assert!(e.to_string().contains("control line"), "{bad}: {e}");
        }
        for bad in [
            "at",
            "at NaN",
            "at inf",
            "event {",
            "event {\"kind\":\"x\"}",
            "stats 3",
            "ready now",
        ] {
            let e = bad.parse::<FromChild>().unwrap_err();
            assert!(e.to_string().starts_with("control line"), "{bad}: {e}");
        }
        let long = "x".repeat(10_000);
        assert!(long.parse::<ToChild>().unwrap_err().line.len() <= 200);
    }

    #[test]
    fn a_misbehaving_fixture_reads_back_what_it_prints_and_corrupts_only_from_its_time() {
        for text in ["nan@50", "inf@0.5", "wrong-id@3", "stale-seq@7"] {
            let m: Misbehave = text.parse().unwrap();
            assert_eq!(m.to_string(), text);
        }
        for bad in ["nan", "zap@1", "nan@x", "nan@inf"] {
            assert!(bad.parse::<Misbehave>().is_err(), "{bad}");
        }
        let s = VehicleStateMsg::new(2, 100, 1.0, 0, &shoal_core::model::VehicleState::default());
        let at = |text: &str| text.parse::<Misbehave>().unwrap().state(&s, 6);
        assert!(at("nan@1").x_m.is_nan());
        assert_eq!(at("nan@2").x_m, 0.0, "not yet");
        assert!(at("inf@0").u_mps.is_infinite());
        assert_eq!(at("wrong-id@0").vehicle_id, 3);
        assert_eq!(at("stale-seq@0").seq, 90);
        let u = nalgebra::Vector2::new(1.0, 2.0);
        let nan: Misbehave = "nan@5".parse().unwrap();
        assert_eq!(nan.command(4.99, u), u);
        assert!(nan.command(5.0, u).x.is_nan());
    }
}
