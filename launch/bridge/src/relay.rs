//! The bridge on each host, between the run's boards and Zenoh. On the coordinator's host
//! ([`Relay::for_remote_vehicles`]): states in from Zenoh onto the remote vehicles' boards,
//! their commands out to Zenoh. On a joining host ([`Relay::for_coordinator`]): commands in
//! onto the command board, the local vehicles' states out. One Zenoh key per vehicle and
//! direction; lockstep publishes reliably and blocks rather than drop (a lost message would
//! stall or change the run), realtime drops a message the link cannot take (the next one
//! supersedes it).
//!
//! What comes in is written from Zenoh's callback, on the thread it arrived on (the writers'
//! ports are thread-safe): a wake-up less per hop than handing it to a thread of the bridge's
//! own. What goes out is read by a thread per direction, woken at the gate as the coordinator
//! or a vehicle would be (iceoryx2's single-threaded readers stay on the thread that made them);
//! each says whether its ports opened before the bridge is counted as up. In lockstep a tick's
//! commands travel as a [`Batch`] (each put says which tick's batch it belongs to and how many
//! it has), so the joining host wakes its vehicles once, when the batch is in.
use super::link::Keys;
use anyhow::{anyhow, Context, Result};
use shoal_core::bounds::StateBounds;
use shoal_ipc::protocol::relay::{CommandRelay, CommandTap, StateRelay, StateTap};
use shoal_ipc::protocol::{
    from_wire, IpcNamespace, VehicleCommandMsg, VehicleStateMsg, COMMAND_FLAG_SYNC,
};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// How long a thread waits for news before it looks at its stop flag.
const IDLE: Duration = Duration::from_millis(100);

/// Lockstep: how long a joining host waits for the rest of a tick's batch of commands after
/// its first (only a batch cut short by a lost link waits this long: a whole one is published
/// when its last command is in).
const BATCH_WAIT: Duration = Duration::from_millis(2);

/// Lockstep: the longest a tap waits at the gate before it looks again (a state that never
/// wakes it, e.g. one armed for that did not come, costs at most this).
const LOCKSTEP_WAIT: Duration = Duration::from_millis(10);

/// A subscriber whose callback handles what comes.
type Subscriber = zenoh::pubsub::Subscriber<()>;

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

/// The running bridge: its subscribers and threads; dropping it stops them.
pub struct Relay {
    stop: Arc<AtomicBool>,
    /// Subscribers whose callbacks write what comes in (undeclared first on drop).
    subs: Vec<Subscriber>,
    threads: Vec<JoinHandle<()>>,
    /// What they carried.
    pub counters: Arc<Counters>,
}

impl Drop for Relay {
    fn drop(&mut self) {
        for sub in self.subs.drain(..) {
            let _ = sub.undeclare().wait();
        }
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
        let mut relay = Self::new();
        relay.subs = states_in(setup, &relay.counters)?;
        relay.spawn("bridge-commands-out", commands_out(setup.clone()))?;
        Ok(relay)
    }

    /// A joining host: the coordinator's commands in, the local vehicles' states out.
    pub fn for_coordinator(setup: &Setup) -> Result<Self> {
        let mut relay = Self::new();
        let (subs, batcher) = commands_in(setup, &relay.counters)?;
        relay.subs = subs;
        if setup.lockstep {
            relay.spawn("bridge-commands-in", flush_late_batches(batcher))?;
        }
        relay.spawn("bridge-states-out", states_out(setup.clone()))?;
        Ok(relay)
    }

    fn new() -> Self {
        Self {
            stop: Arc::new(AtomicBool::new(false)),
            subs: Vec::new(),
            threads: Vec::new(),
            counters: Arc::new(Counters::default()),
        }
    }

    fn spawn(&mut self, name: &'static str, body: Body) -> Result<()> {
        let (tx, rx) = mpsc::channel();
        let (stop, counters) = (self.stop.clone(), self.counters.clone());
        let t = std::thread::Builder::new()
            .name(name.into())
            .spawn(move || body(&tx, &stop, &counters))
            .with_context(|| format!("starting the {name} thread"))?;
        self.threads.push(t);
        match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(anyhow!("{name}: {e}")),
            Err(_) => Err(anyhow!("{name}: did not open its ports within 30 s")),
        }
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

/// One subscriber per key, each handing what comes (payload, attachment) to `f` on Zenoh's
/// thread.
fn subscribe(
    session: &zenoh::Session,
    keys: impl IntoIterator<Item = String>,
    f: impl Fn(&[u8], Option<&[u8]>) + Send + Sync + 'static,
) -> Result<Vec<Subscriber>> {
    let f = Arc::new(f);
    keys.into_iter()
        .map(|key| {
            let f = f.clone();
            session
                .declare_subscriber(&key)
                .callback(move |s| {
                    let attachment = s.attachment().map(|a| a.to_bytes());
                    f(&s.payload().to_bytes(), attachment.as_deref());
                })
                .wait()
                .map_err(|e| anyhow!("subscribing to {key}: {e}"))
        })
        .collect()
}

/// A lockstep tick's commands to one host, as each of its puts says (a Zenoh attachment of 8
/// bytes): the tick's batch number (wrapping) and how many commands the batch has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Batch {
    /// Which batch (the coordinator's host counts them).
    pub id: u32,
    /// Commands in it.
    pub of: u32,
}

impl Batch {
    /// The attachment.
    pub fn to_bytes(self) -> [u8; 8] {
        let mut b = [0; 8];
        b[..4].copy_from_slice(&self.id.to_le_bytes());
        b[4..].copy_from_slice(&self.of.to_le_bytes());
        b
    }

    /// An attachment read back, if it is one a host of `carried` vehicles can take (else
    /// none: the command is passed on at once, as without a batch).
    pub fn parse(bytes: &[u8], carried: usize) -> Option<Self> {
        let id = u32::from_le_bytes(bytes.get(..4)?.try_into().ok()?);
        let of = u32::from_le_bytes(bytes.get(4..8)?.try_into().ok()?);
        (bytes.len() == 8 && of >= 1 && of as usize <= carried).then_some(Self { id, of })
    }
}

/// A vehicle's key, published two ways: `batched` (Zenoh adds it to the link's open batch)
/// for all but the last message of a burst, `flush` (express: the batch goes at once) for the
/// last, so that a tick's messages to the other host leave in one write and arrive in one read.
struct Outlet {
    id: u32,
    batched: zenoh::pubsub::Publisher<'static>,
    flush: zenoh::pubsub::Publisher<'static>,
}

/// Every vehicle's outlet.
fn publishers(setup: &Setup, key: impl Fn(u32) -> String) -> Result<Vec<Outlet>, String> {
    let congestion = if setup.lockstep {
        CongestionControl::Block
    } else {
        CongestionControl::Drop
    };
    let declare = |k: &str, express: bool| {
        setup
            .session
            .declare_publisher(k.to_owned())
            .congestion_control(congestion)
            .express(express)
            .wait()
            .map_err(|e| format!("publishing on {k}: {e}"))
    };
    setup
        .ids
        .iter()
        .map(|&id| {
            let k = key(id);
            let flush = declare(&k, true)?;
            // Whether the other host subscribes: what a user reads when one host stops
            // hearing the other.
            let key = k.clone();
            flush
                .matching_listener()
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
            Ok(Outlet {
                id,
                batched: declare(&k, false)?,
                flush,
            })
        })
        .collect()
}

/// Puts a burst of messages (one tick's, or what one poll found), the last one flushing.
fn put_all<M: bytemuck::Pod>(
    outlets: &[Outlet],
    burst: &mut Vec<M>,
    id_of: impl Fn(&M) -> u32,
    attachment: Option<[u8; 8]>,
    counters: &Counters,
) {
    let last = burst.len().saturating_sub(1);
    for (i, m) in burst.drain(..).enumerate() {
        let Some(o) = outlets.iter().find(|o| o.id == id_of(&m)) else {
            continue;
        };
        let p = if i == last { &o.flush } else { &o.batched };
        let mut put = p.put(bytemuck::bytes_of(&m).to_vec());
        if let Some(a) = attachment {
            put = put.attachment(a.to_vec());
        }
        match put.wait() {
            Ok(()) => {
                counters.relayed_out.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => refused(counters, "a put", &e),
        }
    }
}

/// The coordinator's host: each state from Zenoh written on its vehicle's board (lockstep:
/// counted at the gate, waking the coordinator with the last of a tick's) by Zenoh's thread.
fn states_in(s: &Setup, counters: &Arc<Counters>) -> Result<Vec<Subscriber>> {
    let relay = StateRelay::open(&s.ns, s.n, &s.ids, s.bounds)?;
    let relay = Mutex::new(relay);
    let (counters, peer, lockstep) = (counters.clone(), s.peer.clone(), s.lockstep);
    subscribe(
        &s.session,
        s.ids.iter().map(|&id| s.keys.state(id)),
        move |bytes, _| {
            let relay = relay.lock().unwrap_or_else(PoisonError::into_inner);
            let m = from_wire::<VehicleStateMsg>(bytes, &peer)
                .and_then(|m| relay.relay(&m, &peer, lockstep));
            match m {
                Ok(()) => {
                    counters.relayed_in.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => refused(&counters, "a state", &e),
            }
        },
    )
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
        let mut batch_id: u32 = 0;
        let mut batch = Vec::with_capacity(s.ids.len());
        while !stop.load(Ordering::Relaxed) {
            tap.drain(|m, verdict| match verdict {
                Ok(()) => batch.push(*m),
                Err(e) => refused(counters, "a command", &e),
            });
            let tag = Batch {
                id: batch_id,
                of: batch.len() as u32,
            };
            let attachment = s.lockstep.then(|| tag.to_bytes());
            put_all(&pubs, &mut batch, |m| m.vehicle_id, attachment, counters);
            if tag.of > 0 {
                batch_id = batch_id.wrapping_add(1);
            }
            tap.wait(wait);
        }
    })
}

/// The commands written on a joining host's board since its vehicles were last woken, and the
/// lockstep batch they belong to.
#[derive(Debug, Default)]
struct Gather {
    /// The batch being gathered, and when its first command came.
    open: Option<(Batch, std::time::Instant)>,
    /// Commands written since the last wake-up.
    written: u32,
    /// Of them, those a state answers (lockstep: an active, non-SYNC command).
    answered: u32,
}

impl Gather {
    /// What was written, for a wake-up (`wake(answered)`; nothing if nothing was).
    fn flush(&mut self, wake: &mut impl FnMut(u32)) {
        if self.written > 0 {
            wake(self.answered);
        }
        *self = Self::default();
    }

    /// A command written (answered: a state is to come), of `batch` if it said so: the
    /// vehicles are woken when its batch is whole, at once without one.
    fn written(&mut self, batch: Option<Batch>, answered: bool, wake: &mut impl FnMut(u32)) {
        if let (Some((open, _)), Some(b)) = (self.open, batch) {
            if open.id != b.id {
                // The rest of the open batch is not coming (a link lost mid-batch).
                self.flush(wake);
            }
        }
        self.written += 1;
        self.answered += u32::from(answered);
        match batch {
            Some(b) if self.written < b.of => {
                self.open.get_or_insert((b, std::time::Instant::now()));
            }
            _ => self.flush(wake),
        }
    }

    /// Whether a batch has been open at least `wait`.
    fn late(&self, wait: Duration) -> bool {
        self.open.is_some_and(|(_, since)| since.elapsed() >= wait)
    }
}

/// A joining host's command board and what has been written on it.
struct Batcher {
    relay: CommandRelay,
    lockstep: bool,
    gather: Gather,
}

impl Batcher {
    /// The vehicles' wake-up (lockstep: arming the gate for the states `answered` brings).
    fn wake(relay: &CommandRelay, lockstep: bool) -> impl FnMut(u32) + '_ {
        move |answered| relay.publish(lockstep.then_some(answered))
    }
}

/// A joining host: each command from Zenoh written on the command board by Zenoh's thread, and
/// the vehicles woken for each whole batch (realtime: for each command).
fn commands_in(
    s: &Setup,
    counters: &Arc<Counters>,
) -> Result<(Vec<Subscriber>, Arc<Mutex<Batcher>>)> {
    let relay = CommandRelay::open(&s.ns, s.n, &s.ids, s.bounds)?;
    let batcher = Arc::new(Mutex::new(Batcher {
        relay,
        lockstep: s.lockstep,
        gather: Gather::default(),
    }));
    let (counters, peer, carried) = (counters.clone(), s.peer.clone(), s.ids.len());
    let writer = batcher.clone();
    let subs = subscribe(
        &s.session,
        s.ids.iter().map(|&id| s.keys.command(id)),
        move |bytes, attachment| {
            let mut guard = writer.lock().unwrap_or_else(PoisonError::into_inner);
            let b = &mut *guard;
            let m = from_wire::<VehicleCommandMsg>(bytes, &peer)
                .and_then(|m| b.relay.relay(&m, &peer).map(|()| m));
            match m {
                Ok(m) => {
                    counters.relayed_in.fetch_add(1, Ordering::Relaxed);
                    let t_bits = m.t_s.max(0.0).to_bits();
                    counters.command_t_s.fetch_max(t_bits, Ordering::Relaxed);
                    let batch = attachment
                        .filter(|_| b.lockstep)
                        .and_then(|a| Batch::parse(a, carried));
                    let answered = m.active != 0 && m.flags & COMMAND_FLAG_SYNC == 0;
                    let mut wake = Batcher::wake(&b.relay, b.lockstep);
                    b.gather.written(batch, answered, &mut wake);
                }
                Err(e) => refused(&counters, "a command", &e),
            }
        },
    )?;
    Ok((subs, batcher))
}

/// Publishes a batch left open past [`BATCH_WAIT`] (its rest lost with a link, or refused).
fn flush_late_batches(batcher: Arc<Mutex<Batcher>>) -> Body {
    Box::new(move |ready, stop, _| {
        let _ = ready.send(Ok(()));
        while !stop.load(Ordering::Relaxed) {
            std::thread::sleep(LOCKSTEP_WAIT);
            let mut guard = batcher.lock().unwrap_or_else(PoisonError::into_inner);
            let b = &mut *guard;
            if b.gather.late(BATCH_WAIT) {
                b.gather.flush(&mut Batcher::wake(&b.relay, b.lockstep));
            }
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
        let mut burst = Vec::with_capacity(s.ids.len());
        while !stop.load(Ordering::Relaxed) {
            tap.drain(|m, verdict| match verdict {
                Ok(()) => burst.push(*m),
                Err(e) => refused(counters, "a state", &e),
            });
            put_all(&pubs, &mut burst, |m| m.vehicle_id, None, counters);
            tap.wait(wait);
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_batch_tag_round_trips_and_a_tag_a_host_cannot_take_is_none() {
        let b = Batch {
            id: 0xdead_beef,
            of: 3,
        };
        assert_eq!(Batch::parse(&b.to_bytes(), 3), Some(b));
        assert_eq!(Batch::parse(&b.to_bytes(), 2), None, "more than it carries");
        assert_eq!(Batch::parse(&Batch { id: 1, of: 0 }.to_bytes(), 3), None);
        assert_eq!(Batch::parse(&b.to_bytes()[..7], 3), None);
        assert_eq!(Batch::parse(&[0; 9], 3), None);
    }

    /// Wake-ups (the states each arms for) of commands given as (batch, answered).
    fn wakes(commands: &[(Option<Batch>, bool)]) -> (Vec<u32>, Gather) {
        let mut woke = Vec::new();
        let mut g = Gather::default();
        for &(batch, answered) in commands {
            g.written(batch, answered, &mut |a| woke.push(a));
        }
        (woke, g)
    }

    #[test]
    fn a_whole_batch_wakes_the_vehicles_once_when_its_last_command_is_in() {
        let b = |id, of| Some(Batch { id, of });
        let (woke, g) = wakes(&[(b(7, 3), true), (b(7, 3), false), (b(7, 3), true)]);
        assert_eq!(woke, [2], "one wake-up, armed for the two answered");
        assert!(g.open.is_none());
        let (woke, _) = wakes(&[(b(1, 1), true), (b(2, 2), true), (b(2, 2), true)]);
        assert_eq!(woke, [1, 2]);
    }

    #[test]
    fn without_a_batch_each_command_wakes_and_a_batch_cut_short_is_woken_for_by_the_next() {
        let (woke, _) = wakes(&[(None, true), (None, true)]);
        assert_eq!(woke, [1, 1]);
        let b = |id, of| Some(Batch { id, of });
        // Batch 4 lost its last command: the first of batch 5 wakes for what 4 brought.
        let (woke, g) = wakes(&[(b(4, 3), true), (b(4, 3), true), (b(5, 3), true)]);
        assert_eq!(woke, [2]);
        assert_eq!((g.written, g.answered), (1, 1));
        assert!(!g.late(Duration::from_secs(60)));
        assert!(g.late(Duration::ZERO), "the flusher would wake for it");
    }

    #[test]
    fn flushing_nothing_wakes_nobody() {
        let mut woke = Vec::new();
        Gather::default().flush(&mut |a| woke.push(a));
        assert!(woke.is_empty());
    }
}
