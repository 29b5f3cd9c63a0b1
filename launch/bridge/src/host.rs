//! The coordinator's host's side of a run across hosts ([`CoordinatorHost`]): it listens,
//! answers joins (accepting or refusing each in one line), follows which remote vehicles are
//! connected (Zenoh liveliness tokens), starts the joining hosts with the fleet, and at the end
//! fetches their vehicles' rows and events.

use crate::handshake::{list, refuse_join, JoinRequest, RemoteOptions, RunInfo};
use crate::link::{self, Keys};
use crate::relay::{Relay, Setup};
use anyhow::{anyhow, bail, Context, Result};
use shoal_base::error::BadInput;
use shoal_core::event::Event;
use shoal_core::scenario::Scenario;
use shoal_ipc::protocol::IpcNamespace;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How long the end waits for a joining host's results.
pub(super) const RESULTS_DEADLINE: Duration = Duration::from_secs(60);

/// How long the end asks a host whose vehicles' tokens are all gone.
const GONE_HOST_TRIES: Duration = Duration::from_secs(5);

/// What the answering and watching callbacks share.
#[derive(Debug, Default)]
struct Book {
    /// Accepted joins: their name, and their vehicles.
    joins: BTreeMap<String, Vec<u32>>,
    /// Remote vehicles whose token is up (connected on their host).
    ready: BTreeSet<u32>,
    /// Remote vehicles whose token went down, and when (CLOCK_MONOTONIC ns).
    lost: Vec<(u32, u64)>,
    /// The run is over here: tokens ending now are hosts finishing, not losses.
    ending: bool,
    /// The run's t0 here (CLOCK_MONOTONIC ns), once started.
    t0_ns: Option<u64>,
}

/// What the answer to a join needs: the run's book, id, scenario hash, remote vehicles and
/// how to run them.
struct JoinAnswers {
    book: Arc<Mutex<Book>>,
    run_id: String,
    hash: String,
    remote: Vec<u32>,
    info: RunInfo,
}

impl JoinAnswers {
    /// The run's answer to a join asked at `key` with `payload`: how to run its vehicles, or
    /// why it is refused.
    fn verdict(
        &self,
        key: &str,
        payload: Option<&zenoh::bytes::ZBytes>,
    ) -> Result<Vec<u8>, String> {
        match Keys::run_id_of_join(key) {
            Some(id) if id == self.run_id => {}
            _ => return Err("no run with this run id listens here".into()),
        }
        let req = payload
            .ok_or_else(|| "a join without a request".to_owned())
            .and_then(|p| {
                serde_json::from_slice::<JoinRequest>(&p.to_bytes())
                    .map_err(|e| format!("a malformed join request: {e}"))
            })?;
        let Ok(mut b) = self.book.lock() else {
            return Err("the run is ending".into());
        };
        let taken: Vec<u32> = b.ready.iter().copied().collect();
        if let Some(why) = refuse_join(&req, &self.hash, &self.remote, &taken) {
            return Err(why);
        }
        tracing::info!(host = %req.host, vehicles = %list(&req.vehicles), "a host joined");
        // A join of vehicles whose host went away (a restarted `shoal join`): their results
        // are the new host's.
        for v in b.joins.values_mut() {
            v.retain(|id| !req.vehicles.contains(id));
        }
        b.joins.retain(|_, v| !v.is_empty());
        b.joins.insert(req.host, req.vehicles);
        let answer = RunInfo {
            t0_coordinator_ns: b.t0_ns,
            ..self.info.clone()
        };
        serde_json::to_vec(&answer).map_err(|e| format!("the run's answer: {e}"))
    }
}

/// Answers every join query of this session (refusing, in one line, what `verdict` refuses).
fn answer_joins(
    session: &zenoh::Session,
    answers: JoinAnswers,
) -> Result<zenoh::query::Queryable<()>> {
    session
        .declare_queryable(Keys::any_join())
        .callback(move |q: zenoh::query::Query| {
            let key = q.key_expr().as_str().to_owned();
            let sent = match answers.verdict(&key, q.payload()) {
                Ok(answer) => q.reply(&key, answer).wait(),
                Err(why) => {
                    tracing::warn!(key, "refused a join: {why}");
                    q.reply_err(why).wait()
                }
            };
            if let Err(e) = sent {
                tracing::warn!("answering a join: {e}");
            }
        })
        .wait()
        .map_err(|e| anyhow!("answering joins: {e}"))
}

/// This host's clock, for the joining hosts to read (`crate::clock`): read as late as
/// possible, in the callback.
fn offer_clock(session: &zenoh::Session, keys: &Keys) -> Result<zenoh::query::Queryable<()>> {
    session
        .declare_queryable(keys.clock())
        .callback(|q: zenoh::query::Query| {
            let now = shoal_ipc::clock::monotonic_ns().to_string();
            if let Err(e) = q.reply(q.key_expr().clone(), now).wait() {
                tracing::warn!("answering a clock reading: {e}");
            }
        })
        .wait()
        .map_err(|e| anyhow!("offering this host's clock: {e}"))
}

/// Follows the remote vehicles' liveliness tokens into the book: connected, and lost when
/// their host goes away (unless the run is ending).
fn watch_remote_vehicles(
    session: &zenoh::Session,
    keys: &Keys,
    book: &Arc<Mutex<Book>>,
) -> Result<zenoh::pubsub::Subscriber<()>> {
    let (book, keys) = (book.clone(), keys.clone());
    session
        .liveliness()
        .declare_subscriber(keys.any_ready())
        .history(true)
        .callback(move |s: zenoh::sample::Sample| {
            let Some(id) = keys.id_of_ready(s.key_expr().as_str()) else {
                return;
            };
            let Ok(mut b) = book.lock() else { return };
            match s.kind() {
                zenoh::sample::SampleKind::Put => {
                    if b.ready.insert(id) {
                        tracing::info!(vehicle = id, "a remote vehicle is connected");
                    }
                }
                zenoh::sample::SampleKind::Delete => {
                    if b.ready.remove(&id) && !b.ending {
                        tracing::warn!(
                            vehicle = id,
                            "a remote vehicle's host is gone (its liveliness token ended)"
                        );
                        b.lost.push((id, shoal_ipc::clock::monotonic_ns()));
                    }
                }
            }
        })
        .wait()
        .map_err(|e| anyhow!("watching the remote vehicles: {e}"))
}

/// The coordinator's host's bridge; dropping it stops the relay and closes the session.
pub struct CoordinatorHost {
    // Field order is drop order: the relay threads before the session they use.
    relay: Option<Relay>,
    _queryable: zenoh::query::Queryable<()>,
    _clock: zenoh::query::Queryable<()>,
    _watch: zenoh::pubsub::Subscriber<()>,
    _token: zenoh::liveliness::LivelinessToken,
    book: Arc<Mutex<Book>>,
    session: zenoh::Session,
    keys: Keys,
    opts: RemoteOptions,
}

impl CoordinatorHost {
    /// Listens on `opts.listen`, answers joins of run `opts.run_id` for `sc` (how to run: `info`),
    /// and relays the remote vehicles' boards in namespace `ns`.
    pub fn start(
        opts: &RemoteOptions,
        sc: &Scenario,
        ns: &IpcNamespace,
        info: &RunInfo,
    ) -> Result<Self> {
        let session = link::open(Some(&opts.listen), None, opts.zenoh_config.as_deref())?;
        let run_id = opts.run_id.clone().unwrap_or_default();
        let keys = Keys::new(&run_id);
        let book = Arc::new(Mutex::new(Book::default()));
        let queryable = answer_joins(
            &session,
            JoinAnswers {
                book: book.clone(),
                run_id: run_id.clone(),
                hash: crate::handshake::scenario_hash(sc),
                remote: opts.remote.clone(),
                info: info.clone(),
            },
        )?;
        let clock = offer_clock(&session, &keys)?;
        let watch = watch_remote_vehicles(&session, &keys, &book)?;
        let token = session
            .liveliness()
            .declare_token(keys.coordinator_host())
            .wait()
            .map_err(|e| anyhow!("announcing the coordinator's host: {e}"))?;
        let relay = Relay::for_remote_vehicles(&Setup {
            session: session.clone(),
            keys: keys.clone(),
            ns: ns.clone(),
            n: sc.n(),
            ids: opts.remote.clone(),
            bounds: shoal_core::bounds::StateBounds::of(sc),
            lockstep: info.mode == shoal_base::mode::Mode::Lockstep,
            poll: crate::handshake::poll_period(sc, info),
            peer: "a joining host".into(),
        })?;
        // The one thing the other hosts' users need: how to join.
        eprintln!(
            "shoal: run id {run_id}, listening on {}: on the host of vehicles {}, run `shoal join SCENARIO --zenoh-connect {} --vehicles {} --run-id {run_id} --out DIR`",
            opts.listen,
            list(&opts.remote),
            opts.listen,
            list(&opts.remote)
        );
        Ok(Self {
            relay: Some(relay),
            _queryable: queryable,
            _clock: clock,
            _watch: watch,
            _token: token,
            book,
            session,
            keys,
            opts: opts.clone(),
        })
    }

    /// Waits until every remote vehicle is connected on its host, at most the join deadline
    /// (a signal to the launcher ends the wait too).
    pub fn wait_joined(&self, sc_path: &Path) -> Result<()> {
        let start = Instant::now();
        loop {
            let missing: Vec<u32> = match self.book.lock() {
                Ok(b) => self
                    .opts
                    .remote
                    .iter()
                    .copied()
                    .filter(|id| !b.ready.contains(id))
                    .collect(),
                Err(_) => bail!("the bridge's book is poisoned"),
            };
            if missing.is_empty() {
                return Ok(());
            }
            if shoal_base::signals::signals_received() > 0 {
                bail!(shoal_base::error::Interrupted);
            }
            if start.elapsed() > self.opts.join_deadline {
                return Err(BadInput(format!(
                    "remote vehicles {} did not join within {:?}: on their host, run `shoal join {} --zenoh-connect {} --vehicles {} --run-id {} --out DIR`",
                    list(&missing),
                    self.opts.join_deadline,
                    sc_path.display(),
                    self.opts.listen,
                    list(&missing),
                    self.opts.run_id.as_deref().unwrap_or_default()
                ))
                .into());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Starts the joining hosts' vehicles with this host's at CLOCK_MONOTONIC `t0_ns` (on this
    /// host's clock: each joining host has read it, `crate::clock`).
    pub fn start_fleet(&self, t0_ns: u64) -> Result<()> {
        self.session
            .put(self.keys.start(), t0_ns.to_string())
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(|e| anyhow!("starting the joining hosts: {e}"))?;
        if let Ok(mut b) = self.book.lock() {
            b.t0_ns = Some(t0_ns);
        }
        Ok(())
    }

    /// The run is over here: stops relaying (before the run's namespace goes: its boards are
    /// in it), and takes the remote tokens that end from now on as hosts finishing.
    pub fn stop_relay(&mut self) {
        if let Ok(mut b) = self.book.lock() {
            b.ending = true;
        }
        drop(self.relay.take());
    }

    /// Ends the bridge: the relay stops, the session closes (the joining hosts see the
    /// coordinator's host go).
    pub fn close(self) {
        drop(self);
    }

    /// Remote vehicles whose host went away during the run, and when.
    pub fn losses(&self) -> Vec<(u32, u64)> {
        self.book.lock().map(|b| b.lost.clone()).unwrap_or_default()
    }

    /// At the end: stops relaying, fetches every joining host's files into `parts` (its
    /// vehicles' rows and records) and returns its events, in this host's clock (`t0_ns`: the
    /// run's start here). Fails naming the hosts whose results did not come (they keep them).
    pub fn collect(&mut self, parts: &Path, t0_ns: u64) -> Result<Vec<Event>> {
        self.stop_relay();
        let joins = self
            .book
            .lock()
            .map(|b| b.joins.clone())
            .map_err(|_| anyhow!("the bridge's book is poisoned"))?;
        let mut events = Vec::new();
        let mut missing = Vec::new();
        for (host, ids) in &joins {
            match self.fetch(host, ids, parts) {
                Ok(mut evs) => {
                    for e in &mut evs {
                        // Its wall time since the start there is its wall time since the
                        // start here (to within the start's one-way latency).
                        e.wall_ns = t0_ns + (e.wall_s.max(0.0) * 1e9) as u64;
                    }
                    events.extend(evs);
                    let _ = self
                        .session
                        .put(self.keys.received(host), "ok")
                        .congestion_control(zenoh::qos::CongestionControl::Block)
                        .wait();
                }
                Err(e) => missing.push(format!("{host} (vehicles {}): {e:#}", list(ids))),
            }
        }
        if !missing.is_empty() {
            bail!(
                "the results of a joining host did not come (each keeps its own vehicles' rows in its --out DIR): {}",
                missing.join("; ")
            );
        }
        Ok(events)
    }

    /// One joining host's files, asked until it has them (its vehicles done) or the deadline.
    fn fetch(&self, host: &str, ids: &[u32], parts: &Path) -> Result<Vec<Event>> {
        let start = Instant::now();
        let mut last_err = String::from("no answer");
        while start.elapsed() < RESULTS_DEADLINE {
            let replies = self
                .session
                .get(self.keys.results_and_below(host))
                .timeout(Duration::from_secs(5))
                .wait()
                .map_err(|e| anyhow!("asking for the results: {e}"))?;
            let mut files: Vec<(String, Vec<u8>)> = Vec::new();
            let mut manifest: Option<Vec<String>> = None;
            while let Ok(reply) = replies.recv() {
                match reply.result() {
                    Ok(sample) => {
                        let key = sample.key_expr().as_str();
                        let name = key.rsplit('/').next().unwrap_or_default().to_owned();
                        let bytes = sample.payload().to_bytes().into_owned();
                        if name == "manifest" {
                            manifest = serde_json::from_slice(&bytes).ok();
                        } else {
                            files.push((name, bytes));
                        }
                    }
                    Err(e) => last_err = String::from_utf8_lossy(&e.payload().to_bytes()).into(),
                }
            }
            let Some(manifest) = manifest else {
                // A host whose every vehicle's token is gone is not coming back with results
                // (killed, or cut off): a few tries, not the whole deadline.
                let gone = self
                    .book
                    .lock()
                    .map(|b| ids.iter().all(|id| !b.ready.contains(id)))
                    .unwrap_or(true);
                if gone && start.elapsed() > GONE_HOST_TRIES {
                    bail!("{last_err}, and its vehicles' tokens are gone (the host or its link is down)");
                }
                std::thread::sleep(Duration::from_millis(200));
                continue;
            };
            let mut events = Vec::new();
            for name in &manifest {
                let Some((_, bytes)) = files.iter().find(|(n, _)| n == name) else {
                    bail!("{name} was listed but did not arrive");
                };
                if name == crate::handshake::JOIN_EVENTS {
                    for line in String::from_utf8_lossy(bytes).lines() {
                        events.push(
                            serde_json::from_str::<Event>(line)
                                .map_err(|e| anyhow!("{name}: not an event line: {e}"))?,
                        );
                    }
                    continue;
                }
                if !crate::handshake::is_vehicle_file(name, ids) {
                    bail!("{name}: not a file of its vehicles {}", list(ids));
                }
                std::fs::write(parts.join(name), bytes)
                    .with_context(|| format!("writing {}", parts.join(name).display()))?;
            }
            return Ok(events);
        }
        bail!("{last_err} within {RESULTS_DEADLINE:?}")
    }
}
