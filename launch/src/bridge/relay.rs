//! The bridge's two threads on each host, between the run's boards and Zenoh. On the
//! coordinator's host ([`Relay::for_remote_vehicles`]): states in from Zenoh onto the remote
//! vehicles' boards, their commands out to Zenoh. On a joining host
//! ([`Relay::for_coordinator`]): commands in onto the command board, the local vehicles'
//! states out. One Zenoh key per vehicle and direction; lockstep publishes reliably and blocks
//! rather than drop (a lost message would stall or change the run), realtime drops a message
//! the link cannot take (the next one supersedes it).
//!
//! Each thread opens its own ports (iceoryx2 ports stay on the thread that made them) and says
//! whether that worked before the bridge is counted as up.

use super::link::Keys;
use anyhow::{anyhow, Context, Result};
use shoal_core::bounds::StateBounds;
use shoal_ipc::protocol::relay::{CommandRelay, CommandTap, StateRelay, StateTap};
use shoal_ipc::protocol::{
    from_wire, IpcNamespace, VehicleCommandMsg, VehicleStateMsg, COMMAND_FLAG_SYNC,
};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// How long a thread waits for news before it looks at its stop flag.
const IDLE: Duration = Duration::from_millis(100);

/// Lockstep: how long a joining host waits for the rest of a tick's commands after the first.
const BATCH_WAIT: Duration = Duration::from_millis(2);

/// Lockstep: the longest a tap waits at the gate before it looks again (a state that never
/// wakes it, e.g. one armed for that did not come, costs at most this).
const LOCKSTEP_WAIT: Duration = Duration::from_millis(10);

/// Warnings of refused messages per thread before they are only counted.
const WARNINGS: u64 = 5;

/// What the bridge is to carry.
#[derive(Clone)]
pub struct Setup {
    /// The Zenoh session.
    pub session: zenoh::Session,
    /// The run's keys.
    pub keys: Keys,
    /// This host's iceoryx2 namespace.
    pub ns: IpcNamespace,
    /// Fleet size.
    pub n: usize,
    /// The vehicles carried: the remote ones (coordinator's host) or the local ones (a
    /// joining host).
    pub ids: Vec<u32>,
    /// What a message may carry.
    pub bounds: StateBounds,
    /// Lockstep (wake-ups, reliable and blocking) or realtime (polled, dropping).
    pub lockstep: bool,
    /// Realtime: how often the boards are looked at.
    pub poll: Duration,
    /// Who the peer is, for the refusals' messages.
    pub peer: String,
}

/// Messages carried and refused, both ways.
#[derive(Debug, Default)]
pub struct Counters {
    /// Messages from Zenoh written on a board.
    pub relayed_in: AtomicU64,
    /// Messages read off a board and put on Zenoh.
    pub relayed_out: AtomicU64,
    /// Messages refused (malformed, out of bounds, not ours).
    pub refused: AtomicU64,
    /// A joining host: the latest simulated time of a command relayed in, as an `f64`'s bits
    /// (for the times of its launcher's events; a command's time is never negative, and the
    /// bits of non-negative `f64`s order as their values).
    pub command_t_s: Arc<AtomicU64>,
}

/// The running bridge threads; dropping it stops and joins them.
pub struct Relay {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    /// What they carried.
    pub counters: Arc<Counters>,
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        // What a user (or a failed test) reads first when a host stopped hearing the other.
        let c = &self.counters;
        tracing::info!(
            "bridge: relayed {} messages in, {} out, refused {}",
            c.relayed_in.load(Ordering::Relaxed),
            c.relayed_out.load(Ordering::Relaxed),
            c.refused.load(Ordering::Relaxed)
        );
    }
}

/// A thread body: opens its ports, reports, then loops until `stop`.
type Body = Box<dyn FnOnce(&mpsc::Sender<Result<(), String>>, &AtomicBool, &Counters) + Send>;

impl Relay {
    /// The coordinator's host: the remote vehicles' states in, their commands out.
    pub fn for_remote_vehicles(setup: &Setup) -> Result<Self> {
        Self::spawn(vec![
            ("bridge-states-in", states_in(setup.clone())),
            ("bridge-commands-out", commands_out(setup.clone())),
        ])
    }

    /// A joining host: the coordinator's commands in, the local vehicles' states out.
    pub fn for_coordinator(setup: &Setup) -> Result<Self> {
        Self::spawn(vec![
            ("bridge-commands-in", commands_in(setup.clone())),
            ("bridge-states-out", states_out(setup.clone())),
        ])
    }

    fn spawn(bodies: Vec<(&'static str, Body)>) -> Result<Self> {
        let mut relay = Self {
            stop: Arc::new(AtomicBool::new(false)),
            threads: Vec::new(),
            counters: Arc::new(Counters::default()),
        };
        for (name, body) in bodies {
            let (tx, rx) = mpsc::channel();
            let (stop, counters) = (relay.stop.clone(), relay.counters.clone());
            let t = std::thread::Builder::new()
                .name(name.into())
                .spawn(move || body(&tx, &stop, &counters))
                .with_context(|| format!("starting the {name} thread"))?;
            relay.threads.push(t);
            match rx.recv_timeout(Duration::from_secs(30)) {
                Ok(Ok(())) => {}
                Ok(Err(e)) => return Err(anyhow!("{name}: {e}")),
                Err(_) => return Err(anyhow!("{name}: did not open its ports within 30 s")),
            }
        }
        Ok(relay)
    }
}

/// Tells the bridge whether a thread's ports opened; the ports if they did.
fn report_opened<T>(
    ready: &mpsc::Sender<Result<(), String>>,
    opened: Result<T, String>,
) -> Option<T> {
    let (said, ports) = match opened {
        Ok(ports) => (Ok(()), Some(ports)),
        Err(e) => (Err(e), None),
    };
    let _ = ready.send(said);
    ports
}

/// Counts a refusal, and says it while few have been.
fn refused(counters: &Counters, what: &str, e: &dyn std::fmt::Display) {
    let seen = counters.refused.fetch_add(1, Ordering::Relaxed);
    if seen < WARNINGS {
        tracing::warn!("bridge: refused {what}: {e}");
    }
}

/// Subscribers feeding one channel of payloads, and the channel.
type Inbox = (Vec<zenoh::pubsub::Subscriber<()>>, mpsc::Receiver<Vec<u8>>);

/// One subscriber per key, all into one channel of payloads (declared on this thread, kept
/// while it runs).
fn subscribe(
    session: &zenoh::Session,
    keys: impl IntoIterator<Item = String>,
) -> Result<Inbox, String> {
    let (tx, rx) = mpsc::channel();
    let subs = keys
        .into_iter()
        .map(|key| {
            let tx = tx.clone();
            session
                .declare_subscriber(&key)
                .callback(move |s| {
                    let _ = tx.send(s.payload().to_bytes().into_owned());
                })
                .wait()
                .map_err(|e| format!("subscribing to {key}: {e}"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((subs, rx))
}

/// One publisher per vehicle, by id.
fn publishers(
    setup: &Setup,
    key: impl Fn(u32) -> String,
) -> Result<Vec<(u32, zenoh::pubsub::Publisher<'static>)>, String> {
    let congestion = if setup.lockstep {
        CongestionControl::Block
    } else {
        CongestionControl::Drop
    };
    setup
        .ids
        .iter()
        .map(|&id| {
            let k = key(id);
            let p = setup
                .session
                .declare_publisher(k.clone())
                .congestion_control(congestion)
                .express(true)
                .wait()
                .map_err(|e| format!("publishing on {k}: {e}"))?;
            // Whether the other host subscribes: what a user reads when one host stops
            // hearing the other.
            let key = k.clone();
            p.matching_listener()
                .callback(move |m| {
                    if m.matching() {
                        tracing::debug!(key, "bridge: the other host subscribes");
                    } else {
                        tracing::debug!(key, "bridge: no subscriber on the other host");
                    }
                })
                .background()
                .wait()
                .map_err(|e| format!("watching {k}'s subscribers: {e}"))?;
            Ok((id, p))
        })
        .collect()
}

fn put(
    pubs: &[(u32, zenoh::pubsub::Publisher<'static>)],
    id: u32,
    bytes: &[u8],
    counters: &Counters,
) {
    if let Some((_, p)) = pubs.iter().find(|(i, _)| *i == id) {
        match p.put(bytes.to_vec()).wait() {
            Ok(()) => {
                counters.relayed_out.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => refused(counters, "a put", &e),
        }
    }
}

fn states_in(s: Setup) -> Body {
    Box::new(move |ready, stop, counters| {
        let opened = StateRelay::open(&s.ns, s.n, &s.ids, s.bounds)
            .map_err(|e| e.to_string())
            .and_then(|relay| {
                subscribe(&s.session, s.ids.iter().map(|&id| s.keys.state(id)))
                    .map(|(subs, rx)| (relay, subs, rx))
            });
        let Some((relay, _subs, rx)) = report_opened(ready, opened) else {
            return;
        };
        while !stop.load(Ordering::Relaxed) {
            let Ok(bytes) = rx.recv_timeout(IDLE) else {
                continue;
            };
            let m = from_wire::<VehicleStateMsg>(&bytes, &s.peer)
                .and_then(|m| relay.relay(&m, &s.peer, s.lockstep));
            match m {
                Ok(()) => {
                    counters.relayed_in.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => refused(counters, "a state", &e),
            }
        }
    })
}

fn commands_out(s: Setup) -> Body {
    Box::new(move |ready, stop, counters| {
        let opened = CommandTap::open(&s.ns, s.n, &s.ids, s.bounds)
            .map_err(|e| e.to_string())
            .and_then(|tap| publishers(&s, |id| s.keys.command(id)).map(|p| (tap, p)));
        let Some((mut tap, pubs)) = report_opened(ready, opened) else {
            return;
        };
        let wait = if s.lockstep { IDLE } else { s.poll };
        while !stop.load(Ordering::Relaxed) {
            tap.drain(|m, verdict| match verdict {
                Ok(()) => put(&pubs, m.vehicle_id, bytemuck::bytes_of(m), counters),
                Err(e) => refused(counters, "a command", &e),
            });
            tap.wait(wait);
        }
    })
}

fn commands_in(s: Setup) -> Body {
    Box::new(move |ready, stop, counters| {
        let opened = CommandRelay::open(&s.ns, s.n, &s.ids, s.bounds)
            .map_err(|e| e.to_string())
            .and_then(|relay| {
                subscribe(&s.session, s.ids.iter().map(|&id| s.keys.command(id)))
                    .map(|(subs, rx)| (relay, subs, rx))
            });
        let Some((relay, _subs, rx)) = report_opened(ready, opened) else {
            return;
        };
        // A command written: its vehicle, and whether its state is to come (lockstep: an
        // active, non-SYNC command is answered by one state).
        let write = |bytes: Vec<u8>| -> Option<(u32, bool)> {
            match from_wire::<VehicleCommandMsg>(&bytes, &s.peer)
                .and_then(|m| relay.relay(&m, &s.peer).map(|()| m))
            {
                Ok(m) => {
                    counters.relayed_in.fetch_add(1, Ordering::Relaxed);
                    let t_bits = m.t_s.max(0.0).to_bits();
                    counters.command_t_s.fetch_max(t_bits, Ordering::Relaxed);
                    Some((
                        m.vehicle_id,
                        m.active != 0 && m.flags & COMMAND_FLAG_SYNC == 0,
                    ))
                }
                Err(e) => {
                    refused(counters, "a command", &e);
                    None
                }
            }
        };
        while !stop.load(Ordering::Relaxed) {
            let Ok(first) = rx.recv_timeout(IDLE) else {
                continue;
            };
            // The coordinator writes every vehicle's command of a tick at once: in lockstep
            // the batch is this host's vehicles' commands (or what came within BATCH_WAIT),
            // one wake-up for them all and one for the states they answer with; realtime
            // passes on what has come.
            let mut got: Vec<(u32, bool)> = write(first).into_iter().collect();
            let waited = std::time::Instant::now();
            loop {
                let more = if s.lockstep && got.len() < s.ids.len() {
                    match BATCH_WAIT.checked_sub(waited.elapsed()) {
                        Some(left) => rx.recv_timeout(left).ok(),
                        None => None,
                    }
                } else {
                    rx.try_recv().ok()
                };
                let Some(bytes) = more else { break };
                got.extend(write(bytes));
            }
            let answered = got.iter().filter(|(_, answers)| *answers).count() as u32;
            relay.publish(s.lockstep.then_some(answered));
        }
    })
}

fn states_out(s: Setup) -> Body {
    Box::new(move |ready, stop, counters| {
        let opened = StateTap::open(&s.ns, s.n, &s.ids, s.bounds)
            .map_err(|e| e.to_string())
            .and_then(|tap| publishers(&s, |id| s.keys.state(id)).map(|p| (tap, p)));
        let Some((mut tap, pubs)) = report_opened(ready, opened) else {
            return;
        };
        let wait = if s.lockstep { LOCKSTEP_WAIT } else { s.poll };
        while !stop.load(Ordering::Relaxed) {
            tap.drain(|m, verdict| match verdict {
                Ok(()) => put(&pubs, m.vehicle_id, bytemuck::bytes_of(m), counters),
                Err(e) => refused(counters, "a state", &e),
            });
            tap.wait(wait);
        }
    })
}
