//! `shoal join`: a joining host's side of a run across hosts. It asks the coordinator's host to
//! join (the run id, its scenario's hash, its vehicles), runs its vehicles as that run says
//! (mode, time scale, deadlines), bridges them, starts them with the fleet, and at the end
//! keeps their rows in its own results and hands them (and its events) over.

use crate::clock::{ClockOffset, ClockSample};
use crate::handshake::{list, JoinOptions, JoinRequest, RunInfo, JOIN_EVENTS};
use crate::link::{self, Keys};
use crate::relay::{Relay, Setup};
use anyhow::{anyhow, bail, Context, Result};
use shoal_base::choice::Choice as _;
use shoal_base::error::BadInput;
use shoal_base::mode::Mode;
use shoal_base::output::OutputDir;
use shoal_base::placement::{Pin, Placement};
use shoal_core::faults::{Fault, Target};
use shoal_core::scenario::Scenario;
use shoal_ipc::control::{ChildArgs, Timing, ToChild, VehicleArgs};
use shoal_supervise::event_log::EventLog;
use shoal_supervise::fleet::{ChildSpec, Fleet, Outcome};
use shoal_supervise::plan::{Plan, Restart, RestartPolicy};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// The files handed over at the end (name, bytes), once they are there.
type Handover = Arc<Mutex<Option<Vec<(String, Vec<u8>)>>>>;

/// What `shoal join` writes beside its rows: who it was, for which run.
#[derive(Debug, serde::Serialize)]
struct JoinRecord<'a> {
    run_id: &'a str,
    host: &'a str,
    coordinator_host: &'a str,
    vehicles: &'a [u32],
    mode: Mode,
    /// The coordinator's host's clock minus this host's (CLOCK_MONOTONIC), ns, as read.
    clock_offset_ns: i64,
    /// The round trip of that reading, ns: the offset is within half of it.
    clock_round_trip_ns: u64,
    /// The coordinator's host fetched these results.
    handed_over: bool,
    /// Where this host's vehicles (and the bridge) ran, and why (`--pin`; `auto` places as
    /// `shoal run --pin auto` does: lockstep measured here, realtime left to the scheduler).
    placement: &'a Placement,
}

/// Runs `shoal join`.
pub fn join(opts: &JoinOptions) -> Result<()> {
    crate::handshake::check_run_id(&opts.run_id)?;
    crate::handshake::check_endpoint(&opts.connect, "--zenoh-connect")?;
    let sc = Scenario::load(&opts.scenario)?;
    let ids = crate::handshake::parse_ids(&opts.vehicles, sc.n(), "--vehicles")?;
    shoal_ipc::capacity::plan(ids.len())
        .map_err(|e| BadInput(format!("{}: `vehicles`: {e}", sc.source.display())))?;
    shoal_base::namespace::check_private_dir(&shoal_base::namespace::roots_dir())?;
    let session = link::open(
        None,
        Some((&opts.connect, opts.deadline)),
        opts.zenoh_config.as_deref(),
    )?;
    let keys = Keys::new(&opts.run_id);
    let host = link::host_name();
    let info = ask(&session, &keys, &sc, &ids, &host, opts.deadline)?;
    tracing::info!(run_id = %opts.run_id, vehicles = %list(&ids), mode = info.mode.name(), "joined");
    let clock = read_clock(&session, &keys, &sc, &info, opts.deadline)?;
    // A run under way: its t0 on this host's clock.
    let t0_here = info.t0_coordinator_ns.map(|t0| clock.to_local_ns(t0));
    let out = if opts.resume {
        if !opts.out.join(".parts").is_dir() {
            return Err(BadInput(format!(
                "--resume: {} holds no parts of a join to go on from",
                opts.out.display()
            ))
            .into());
        }
        OutputDir::existing(&opts.out)
    } else {
        OutputDir::prepare(&opts.out, opts.force).map_err(|e| BadInput(format!("{e:#}")))?
    };
    if opts.resume && t0_here.is_none() {
        return Err(
            BadInput("--resume: the run has not started (join without --resume)".into()).into(),
        );
    }
    let results: Handover = Arc::new(Mutex::new(None));
    let _results = serve_results(&session, &keys, &host, results.clone())?;
    let received = session
        .declare_subscriber(keys.received(&host))
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    // The vehicles' readiness tokens, kept until the results are handed over (their end
    // before that would read as a lost host at the coordinator's).
    let mut tokens = Vec::new();
    let placement = shoal_supervise::probe::choose(opts.pin, info.mode, ids.len());
    tracing::debug!(pin = placement.pin.name(), why = placement.why, "placement");
    let outcome = run_vehicles(
        &sc,
        &out,
        opts,
        (&info, t0_here, &clock, placement.pin),
        &ids,
        (&session, &keys),
        &mut tokens,
    );
    let (events, handed) = match &outcome {
        Ok(events) => (events.clone(), true),
        Err(_) => (String::new(), false),
    };
    // Hand over whatever the vehicles wrote, also after a failure.
    let parts = out.join(".parts");
    let mut files = Vec::new();
    if let Ok(entries) = std::fs::read_dir(&parts) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if crate::handshake::is_vehicle_file(&name, &ids) {
                let bytes = std::fs::read(e.path())
                    .with_context(|| format!("reading {}", e.path().display()))?;
                files.push((name, bytes));
            }
        }
    }
    files.push((JOIN_EVENTS.to_owned(), events.into_bytes()));
    if let Ok(mut r) = results.lock() {
        *r = Some(files);
    }
    let handed_over =
        handed && link::next(&received, crate::host::RESULTS_DEADLINE).is_some() && outcome.is_ok();
    let record = JoinRecord {
        run_id: &opts.run_id,
        host: &host,
        coordinator_host: &opts.connect,
        vehicles: &ids,
        mode: info.mode,
        clock_offset_ns: clock.remote_minus_local_ns,
        clock_round_trip_ns: clock.round_trip_ns,
        handed_over,
        placement: &placement,
    };
    let mut json = serde_json::to_string_pretty(&record).context("serialising join.json")?;
    json.push('\n');
    out.write("join.json", json.as_bytes())?;
    drop(tokens);
    outcome?;
    if !handed_over {
        bail!(
            "the coordinator's host did not take this host's results within {:?}: they stay in {}",
            crate::host::RESULTS_DEADLINE,
            out.path().display()
        );
    }
    std::fs::remove_dir_all(&parts).context("removing the parts directory")?;
    Ok(())
}

/// Asks to join until the run answers (it may not be up yet) or the deadline.
fn ask(
    session: &zenoh::Session,
    keys: &Keys,
    sc: &Scenario,
    ids: &[u32],
    host: &str,
    deadline: Duration,
) -> Result<RunInfo> {
    let req = serde_json::to_vec(&JoinRequest {
        scenario_hash: crate::handshake::scenario_hash(sc),
        vehicles: ids.to_vec(),
        host: host.to_owned(),
    })
    .context("serialising the join request")?;
    let start = Instant::now();
    while start.elapsed() < deadline {
        if shoal_base::signals::signals_received() > 0 {
            bail!(shoal_base::error::Interrupted);
        }
        let replies = session
            .get(keys.join())
            .payload(req.clone())
            .timeout(Duration::from_secs(2))
            .wait()
            .map_err(|e| anyhow!("asking to join: {e}"))?;
        // The first answer decides (the run answers once).
        if let Ok(reply) = replies.recv() {
            match reply.result() {
                Ok(sample) => {
                    return serde_json::from_slice(&sample.payload().to_bytes())
                        .map_err(|e| anyhow!("the run's answer is malformed: {e}"));
                }
                Err(e) => {
                    return Err(BadInput(format!(
                        "the run refused this join: {}",
                        String::from_utf8_lossy(&e.payload().to_bytes())
                    ))
                    .into())
                }
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Err(BadInput(format!(
        "no run answered within {deadline:?} (is `shoal run ... --zenoh-listen` up, reachable, and run id `{}` its --run-id?)",
        keys_run_id(keys)
    ))
    .into())
}

/// Readings of the coordinator's host's clock taken for one estimate (the shortest round trip
/// decides; 16 cost ~16 round trips).
const CLOCK_READINGS: usize = 16;

/// Reads the coordinator's host's clock ([`ClockOffset`]), within `deadline`; says the
/// estimate, and warns when its uncertainty exceeds a realtime step on the wall clock (the
/// remote vehicles' states would then read as stale at the coordinator's).
fn read_clock(
    session: &zenoh::Session,
    keys: &Keys,
    sc: &Scenario,
    info: &RunInfo,
    deadline: Duration,
) -> Result<ClockOffset> {
    let started = Instant::now();
    let mut samples = Vec::with_capacity(CLOCK_READINGS);
    while samples.len() < CLOCK_READINGS && started.elapsed() < deadline {
        let sent_ns = shoal_ipc::clock::monotonic_ns();
        // No consolidation: the answer is handed over as it arrives, not at the query's end.
        let replies = session
            .get(keys.clock())
            .consolidation(zenoh::query::ConsolidationMode::None)
            .timeout(Duration::from_secs(1))
            .wait()
            .map_err(|e| anyhow!("reading the coordinator's host's clock: {e}"))?;
        let Ok(reply) = replies.recv() else {
            continue;
        };
        let received_ns = shoal_ipc::clock::monotonic_ns();
        let sample = reply.result().map_err(|e| {
            anyhow!(
                "the coordinator's host refused a clock reading: {}",
                String::from_utf8_lossy(&e.payload().to_bytes())
            )
        })?;
        let remote_ns = String::from_utf8_lossy(&sample.payload().to_bytes())
            .parse()
            .map_err(|e| anyhow!("the coordinator's host's clock reading is malformed: {e}"))?;
        samples.push(ClockSample {
            sent_ns,
            remote_ns,
            received_ns,
        });
    }
    let clock = ClockOffset::estimate(&samples).ok_or_else(|| {
        anyhow!("the coordinator's host did not answer a clock reading within {deadline:?}")
    })?;
    let step_wall_ns = sc.dt_s / info.time_scale * 1e9;
    if info.mode == Mode::Realtime && clock.uncertainty_ns() as f64 > step_wall_ns {
        tracing::warn!(
            "the coordinator's host's clock is known to {:.3} ms only (half the shortest of {} round trips), more than a step ({:.3} ms at time scale {}): this host's vehicles' states may read as stale there",
            clock.uncertainty_ns() as f64 / 1e6,
            samples.len(),
            step_wall_ns / 1e6,
            info.time_scale
        );
    }
    tracing::info!(
        offset_us = clock.remote_minus_local_ns as f64 / 1e3,
        round_trip_us = clock.round_trip_ns as f64 / 1e3,
        "read the coordinator's host's clock"
    );
    Ok(clock)
}

fn keys_run_id(keys: &Keys) -> String {
    keys.join()
        .strip_prefix("shoal/v2/")
        .and_then(|k| k.strip_suffix("/join"))
        .unwrap_or_default()
        .to_owned()
}

/// Answers the coordinator's host's request for this host's results once they are there.
fn serve_results(
    session: &zenoh::Session,
    keys: &Keys,
    host: &str,
    results: Handover,
) -> Result<zenoh::query::Queryable<()>> {
    let base = keys.results(host);
    session
        .declare_queryable(keys.results_and_below(host))
        .callback(move |q: zenoh::query::Query| {
            let files = results.lock().ok().and_then(|r| r.clone());
            let sent = match files {
                None => q.reply_err("its vehicles have not finished yet").wait(),
                Some(files) => {
                    let mut sent = Ok(());
                    for (name, bytes) in &files {
                        sent = sent.and(q.reply(format!("{base}/{name}"), bytes.clone()).wait());
                    }
                    let names: Vec<&str> = files.iter().map(|(n, _)| n.as_str()).collect();
                    let manifest = serde_json::to_vec(&names).unwrap_or_default();
                    sent.and(q.reply(format!("{base}/manifest"), manifest).wait())
                }
            };
            if let Err(e) = sent {
                tracing::warn!("handing over the results: {e}");
            }
        })
        .wait()
        .map_err(|e| anyhow!("offering the results: {e}"))
}

/// Waits for the run's start (its payload: t0 on the coordinator's host's clock, ns), at most
/// `deadline` since `waited`.
fn wait_start(
    start: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    deadline: Duration,
    waited: Instant,
) -> Result<u64> {
    loop {
        if let Some(s) = link::next(start, Duration::from_millis(100)) {
            return String::from_utf8_lossy(&s.payload().to_bytes())
                .parse()
                .map_err(|e| anyhow!("the run's start is malformed: {e}"));
        }
        if shoal_base::signals::signals_received() > 0 {
            bail!(shoal_base::error::Interrupted);
        }
        if waited.elapsed() > deadline {
            bail!("the run did not start within {deadline:?}");
        }
    }
}

/// A joining host's plan: no faults to inject, no restarts, and the coordinator elsewhere,
/// timed as the run's mode says from its start at `t0_ns`.
fn join_plan(timing: Timing, t0_ns: u64, info: &RunInfo) -> Plan {
    let never = Restart {
        policy: RestartPolicy::Never,
        max: 0,
        backoff: Duration::ZERO,
    };
    let plan = Plan::new(Vec::new(), never, never).coordinator_elsewhere();
    if timing == Timing::Lockstep {
        plan.lockstep(Duration::from_secs(2))
    } else {
        let ahead = Duration::from_nanos(t0_ns.saturating_sub(shoal_ipc::clock::monotonic_ns()));
        plan.realtime(Instant::now() + ahead, info.time_scale)
    }
}

/// Makes `DIR/.parts` and `DIR/logs` and writes the vehicles' scenario into `.parts`:
/// (parts, logs, the scenario's JSON file).
fn lay_out(
    out: &OutputDir,
    sc: &Scenario,
) -> Result<(std::path::PathBuf, std::path::PathBuf, std::path::PathBuf)> {
    let parts = out.join(".parts");
    let logs = out.join("logs");
    std::fs::create_dir_all(&parts).context("creating the parts directory")?;
    std::fs::create_dir_all(&logs).context("creating the logs directory")?;
    let scenario_json = parts.join("scenario.json");
    std::fs::write(&scenario_json, sc.config_json())
        .with_context(|| format!("writing {}", scenario_json.display()))?;
    Ok((parts, logs, scenario_json))
}

/// Each start of a join on this directory is the next incarnation of its vehicles (a
/// `--resume`d one; else 0): a restarted one goes on after its last row, as a restarted
/// process does on one host. The count is kept in `parts`.
fn next_incarnation(parts: &std::path::Path, opts: &JoinOptions) -> Result<u32> {
    let counter = parts.join("join-incarnation");
    let incarnation: u32 = match std::fs::read_to_string(&counter) {
        Ok(text) if opts.resume => text.trim().parse::<u32>().map_or(1, |i| i + 1),
        _ => 0,
    };
    std::fs::write(&counter, incarnation.to_string())
        .with_context(|| format!("writing {}", counter.display()))?;
    Ok(incarnation)
}

/// This host's part of the run: spawn, bridge, start with the fleet, supervise. Returns its
/// events (JSON lines); the readiness tokens go to `tokens`. `t0_here`: the run's t0 on this
/// host's clock when it is under way (a resumed join), else it is awaited.
fn run_vehicles(
    sc: &Scenario,
    out: &OutputDir,
    opts: &JoinOptions,
    (info, t0_here, clock, pin): (&RunInfo, Option<u64>, &ClockOffset, Pin),
    ids: &[u32],
    (session, keys): (&zenoh::Session, &Keys),
    tokens: &mut Vec<zenoh::liveliness::LivelinessToken>,
) -> Result<String> {
    shoal_base::signals::install_signal_handlers()?;
    let (parts, logs, scenario_json) = lay_out(out, sc)?;
    let vehicle_program = opts.programs.path(shoal_base::programs::Program::Vehicle)?;
    let incarnation = next_incarnation(&parts, opts)?;
    let mut fleet = Fleet::new()?;
    let timing = match info.mode {
        Mode::Realtime => Timing::Realtime,
        _ => Timing::Lockstep,
    };
    let (prefix, root) = (fleet.ns.prefix.clone(), fleet.ns.root.clone());
    let spec_of = |id: u32, incarnation: u32| -> ChildSpec {
        let run = ChildArgs {
            scenario: scenario_json.clone(),
            prefix: prefix.clone(),
            root: root.clone(),
            rows: shoal_records::merge::vehicle_part(&parts, id),
            timing,
            time_scale: info.time_scale,
            incarnation,
            log_json: opts.log_json,
            no_replay_record: !info.replay_record,
        };
        let log = if incarnation == 0 {
            logs.join(format!("vehicle-{id}.log"))
        } else {
            logs.join(format!("vehicle-{id}-{incarnation}.log"))
        };
        let env = match (info.mode, std::env::var("SHOAL_RT_PRIORITY")) {
            (Mode::Realtime, Err(_)) => vec![(
                "SHOAL_RT_PRIORITY".to_owned(),
                shoal_base::placement::DEFAULT_RT_PRIORITY.to_string(),
            )],
            _ => Vec::new(),
        };
        ChildSpec {
            role: Target::Vehicle(id),
            program: vehicle_program.clone(),
            args: VehicleArgs {
                run,
                id,
                coordinator_deadline_ms: info.coordinator_deadline_ms,
                misbehave: None,
            }
            .to_args(),
            log,
            // Numbered as `shoal run` numbers its children (0: the coordinator).
            cpu: pin.cpu_for(ids.iter().position(|&i| i == id).unwrap_or(0) + 1),
            env,
        }
    };
    // A joining host's plan restarts no coordinator and injects nothing: the factory is asked
    // for vehicles only (a coordinator role would get the first vehicle's spec).
    let make_spec = |role: Target, incarnation: u32, _: &[Fault], _: Option<f64>| match role {
        Target::Vehicle(id) => spec_of(id, incarnation),
        Target::Coordinator => spec_of(ids[0], incarnation),
    };
    for &id in ids {
        fleet.spawn(spec_of(id, incarnation))?;
    }
    fleet.wait_ready(Duration::from_secs(10) + Duration::from_millis(50 * ids.len() as u64))?;
    let relay = Relay::for_coordinator(&Setup {
        session: session.clone(),
        keys: keys.clone(),
        ns: fleet.ns.clone(),
        n: sc.n(),
        ids: ids.to_vec(),
        bounds: shoal_core::bounds::StateBounds::of(sc),
        lockstep: timing == Timing::Lockstep,
        poll: crate::handshake::poll_period(sc, info),
        peer: "the coordinator's host".into(),
    })?;
    // Held until this function returns: the results' hand-over has the machine.
    let _bridge_pin =
        shoal_supervise::affinity::pin_bridge_with_fleet(std::process::id() as i32, pin);
    let start = session
        .declare_subscriber(keys.start())
        .wait()
        .map_err(|e| anyhow!("{e}"))?;
    for &id in ids {
        tokens.push(
            session
                .liveliness()
                .declare_token(keys.ready(id))
                .wait()
                .map_err(|e| anyhow!("announcing vehicle {id}: {e}"))?,
        );
    }
    let waited = Instant::now();
    let t0_ns = match t0_here {
        // The run is under way: go on at its time.
        Some(t0) => t0,
        None => {
            let t0_there = wait_start(&start, opts.deadline, waited)?;
            clock.to_local_ns(t0_there)
        }
    };
    fleet.broadcast(ToChild::Start { t0_ns });
    let mut log = EventLog::new(t0_ns);
    // No coordinator here to report the run's time: the commands it sends carry it.
    log.relayed_t_s = Some(relay.counters.command_t_s.clone());
    let mut plan = join_plan(timing, t0_ns, info);
    let outcome = fleet.supervise(&mut plan, &mut log, &make_spec, || {});
    // The relay's boards are in the fleet's namespace, which goes with it.
    drop(relay);
    drop(fleet);
    let part_paths: Vec<_> = ids
        .iter()
        .map(|&id| shoal_records::merge::vehicle_part(&parts, id))
        .collect();
    shoal_records::merge::merge_trajectory(
        out,
        "trajectory.csv",
        sc.trajectory_columns(),
        &part_paths,
    )?;
    log.finish();
    let jsonl = log.jsonl().context("serialising events.jsonl")?;
    out.write("events.jsonl", jsonl.as_bytes())?;
    match outcome {
        Outcome::Interrupted => Err(shoal_base::error::Interrupted.into()),
        Outcome::Completed => Ok(jsonl),
    }
}
