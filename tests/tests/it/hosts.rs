//! Issue "Across machines": a fleet spread over two hosts, simulated on one machine by two
//! network namespaces joined by a veth pair, each process with a private `/dev/shm`
//! (`shoal_base::hosts::TwoHosts`; where namespaces cannot be made, loopback TCP, which each
//! test prints). The hexagon runs with vehicles 4-6 on host B: lockstep byte-identical to
//! in-process, realtime converging, and each fault across hosts (a killed remote vehicle, a
//! killed `shoal join`, a cut link restored) detected, survived and rejoined; over QUIC with
//! mutual TLS, lockstep byte-identical and a stranger's certificate kept out, also through a
//! WAN-like relay that delays and drops datagrams (`shoal_tests::wan`); a join with the wrong
//! run id or scenario is refused in one line. Needs a shoal built with Zenoh (the README's
//! test command builds it). `SHOAL_TEST_LOG` sets the launchers' `RUST_LOG` (default `warn`;
//! at most `info`: their stderr is read at their end, and a full pipe would stall them).

use serde_json::Value;
use shoal_base::hosts::TwoHosts;
use shoal_tests::wan::{WanRelay, WanSpec};
use shoal_tests::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const DEADLINE: Duration = Duration::from_secs(240);
/// Realtime runs' `--time-scale`.
const TIME_SCALE: &str = "10";

/// The coordinator's `stats` in a `summary.json`.
fn coordinator_stats(summary: &Value) -> &Value {
    &summary["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["process"] == "coordinator")
        .unwrap()["stats"]
}

/// The launchers' `RUST_LOG`.
fn log_filter() -> String {
    std::env::var("SHOAL_TEST_LOG").unwrap_or_else(|_| "warn".into())
}

fn of_kind<'a>(ev: &'a [Value], kind: &str) -> Vec<&'a Value> {
    ev.iter().filter(|e| e["kind"] == kind).collect()
}

fn monotonic_ns() -> u64 {
    shoal_ipc::clock::monotonic_ns()
}

/// The two hosts of one test, said on its output.
fn two_hosts(tag: &str) -> TwoHosts {
    let hosts = TwoHosts::new(tag);
    eprintln!("{tag}: {}", hosts.describe());
    hosts
}

/// The Zenoh link of a pair: host A's endpoint and each side's `--zenoh-config`.
struct Link {
    endpoint: String,
    config_a: Option<PathBuf>,
    config_b: Option<PathBuf>,
}

impl Link {
    /// Plain TCP, Zenoh's defaults otherwise.
    fn tcp(hosts: &TwoHosts) -> Link {
        Link {
            endpoint: hosts.endpoint(),
            config_a: None,
            config_b: None,
        }
    }
}

/// `--zenoh-config FILE` when there is one.
fn config_args(file: &Option<PathBuf>) -> Vec<String> {
    file.iter()
        .flat_map(|f| ["--zenoh-config".to_owned(), f.display().to_string()])
        .collect()
}

/// `shoal run` on host A with vehicles 4-6 remote, and `shoal join` of them on host B.
struct Pair {
    a: ChildGuard,
    b: ChildGuard,
    out_a: PathBuf,
    out_b: PathBuf,
}

/// How long host A's coordinator waits on a silent vehicle before it is lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Hang {
    /// The default (realtime: 3 control periods, at least 50 ms): what detection tests measure.
    Default,
    /// A second: a test whose claim is not a timing bound (the link carries the formation) is
    /// not failed by a shared 2-core machine stalling a process for 50 ms now and then.
    Second,
}

/// `shoal run` on host A with vehicles 4-6 remote, listening on `link` (to spawn, or add to).
fn run_command(
    hosts: &TwoHosts,
    out_a: &Path,
    run_id: &str,
    (mode, hang): (&str, Hang),
    scenario_file: &Path,
    link: &Link,
) -> std::process::Command {
    let mut run = hosts.on_a(&program(Program::Shoal));
    run.args([
        "run",
        scenario_file.to_str().unwrap(),
        "--out",
        out_a.to_str().unwrap(),
    ])
    .args(["--quiet", "--no-plots", "--mode", mode])
    .args([
        "--zenoh-listen",
        &link.endpoint,
        "--remote",
        "4,5,6",
        "--run-id",
        run_id,
    ])
    .args(if mode == "realtime" {
        vec!["--time-scale", TIME_SCALE]
    } else {
        vec![]
    })
    .args(if hang == Hang::Second {
        vec!["--hang-deadline-ms", "1000"]
    } else {
        vec![]
    })
    .args(config_args(&link.config_a))
    .current_dir(repo_root())
    .env("RUST_LOG", log_filter());
    run
}

/// `shoal join` of vehicles 4-6 on host B, with `config` as its `--zenoh-config`.
fn join_command(
    hosts: &TwoHosts,
    out_b: &Path,
    run_id: &str,
    scenario_file: &Path,
    endpoint: &str,
    config: &Option<PathBuf>,
) -> std::process::Command {
    let mut join = hosts.on_b(&program(Program::Shoal));
    join.args([
        "join",
        scenario_file.to_str().unwrap(),
        "--out",
        out_b.to_str().unwrap(),
    ])
    .args([
        "--zenoh-connect",
        endpoint,
        "--vehicles",
        "4,5,6",
        "--run-id",
        run_id,
    ])
    .args(config_args(config))
    .current_dir(repo_root())
    .env("RUST_LOG", log_filter());
    join
}

fn start_pair(
    hosts: &TwoHosts,
    dir: &TempDir,
    run_id: &str,
    mode: (&str, Hang),
    scenario_file: &Path,
    link: &Link,
) -> Pair {
    let (out_a, out_b) = (dir.join("a"), dir.join("b"));
    let a = ChildGuard::spawn(&mut run_command(
        hosts,
        &out_a,
        run_id,
        mode,
        scenario_file,
        link,
    ));
    let mut join = join_command(
        hosts,
        &out_b,
        run_id,
        scenario_file,
        &link.endpoint,
        &link.config_b,
    );
    join.args(["--deadline-s", "60"]);
    let b = ChildGuard::spawn(&mut join);
    Pair { a, b, out_a, out_b }
}

/// The rows of `ids` in a trajectory file, as text.
fn rows_of(path: &Path, ids: &[u32]) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .skip(1)
        .filter(|l| {
            l.split(',')
                .nth(1)
                .and_then(|id| id.parse::<u32>().ok())
                .is_some_and(|id| ids.contains(&id))
        })
        .map(str::to_owned)
        .collect()
}

#[test]
fn hexagon_lockstep_with_vehicles_4_to_6_on_a_second_host_is_byte_identical_to_in_process() {
    let _heavy = heavy();
    let hosts = two_hosts("lockstep");
    let dir = TempDir::new("hosts-lockstep");
    let reference = dir.join("in-process");
    run_quiet(&scenario("hexagon.toml"), &reference, "in-process");
    let pair = start_pair(
        &hosts,
        &dir,
        "hex-lockstep",
        ("lockstep", Hang::Default),
        &scenario("hexagon.toml"),
        &Link::tcp(&hosts),
    );
    let b = pair.b.wait_with_deadline(DEADLINE);
    pair.a.wait_with_deadline(DEADLINE).assert_success();
    b.assert_success();
    for f in ["trajectory.csv", "formation.csv"] {
        let (got, want) = (
            std::fs::read(pair.out_a.join(f)).unwrap(),
            std::fs::read(reference.join(f)).unwrap(),
        );
        assert!(got == want, "{f} differs from the in-process run's");
    }
    // The joining host keeps its own vehicles' rows: the same rows.
    assert_eq!(
        rows_of(&pair.out_b.join("trajectory.csv"), &[4, 5, 6]),
        rows_of(&reference.join("trajectory.csv"), &[4, 5, 6])
    );
    let join: Value =
        serde_json::from_str(&std::fs::read_to_string(pair.out_b.join("join.json")).unwrap())
            .unwrap();
    assert_eq!(join["handed_over"], true, "{join}");
    // Placed as `shoal run --pin auto` places a lockstep fleet: by measuring here.
    assert!(join["placement"]["probe"].is_object(), "{join}");
    assert!(!pair.out_a.join(".parts").exists() && !pair.out_b.join(".parts").exists());
}

/// The files of a QUIC link with mutual TLS, made by the test (rcgen): a CA; host A's
/// certificate for its address and host B's, both signed by it; each side's Zenoh
/// configuration; and a stranger's, whose certificate is its own (self-signed).
struct MutualTls {
    a: PathBuf,
    b: PathBuf,
    stranger: PathBuf,
}

fn mutual_tls(dir: &Path, address_a: &str) -> MutualTls {
    std::fs::create_dir_all(dir).unwrap();
    let write = |name: &str, text: String| {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    let mut ca_params = rcgen::CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    ca_params
        .distinguished_name
        .push(rcgen::DnType::CommonName, "shoal test CA");
    let ca = rcgen::CertifiedIssuer::self_signed(ca_params, rcgen::KeyPair::generate().unwrap())
        .unwrap();
    let ca_pem = write("ca.pem", ca.pem());
    let certificate = |name: &str, san: &str, signed: bool| {
        let key = rcgen::KeyPair::generate().unwrap();
        let params = rcgen::CertificateParams::new(vec![san.to_owned()]).unwrap();
        let cert = if signed {
            params.signed_by(&key, &ca).unwrap()
        } else {
            params.self_signed(&key).unwrap()
        };
        (
            write(&format!("{name}.pem"), cert.pem()),
            write(&format!("{name}.key"), key.serialize_pem()),
        )
    };
    let config = |name: &str, tls: Value| {
        let text = serde_json::json!({ "transport": { "link": { "tls": tls } } }).to_string();
        write(name, text)
    };
    let (a_cert, a_key) = certificate("host-a", address_a, true);
    let (b_cert, b_key) = certificate("host-b", "host-b", true);
    let (s_cert, s_key) = certificate("stranger", "stranger", false);
    let client = |cert: &Path, key: &Path| {
        serde_json::json!({
            "root_ca_certificate": ca_pem, "enable_mtls": true,
            "connect_certificate": cert, "connect_private_key": key,
        })
    };
    MutualTls {
        a: config(
            "a.json5",
            serde_json::json!({
                "root_ca_certificate": ca_pem, "enable_mtls": true,
                "listen_certificate": a_cert, "listen_private_key": a_key,
            }),
        ),
        b: config("b.json5", client(&b_cert, &b_key)),
        stranger: config("stranger.json5", client(&s_cert, &s_key)),
    }
}

#[test]
fn hexagon_lockstep_over_quic_with_mutual_tls_is_byte_identical_and_a_stranger_is_kept_out() {
    let _heavy = heavy();
    let hosts = two_hosts("quic");
    let dir = TempDir::new("hosts-quic");
    let reference = dir.join("in-process");
    run_quiet(&scenario("hexagon.toml"), &reference, "in-process");
    let tls = mutual_tls(&dir.join("tls"), hosts.address_a());
    let link = Link {
        endpoint: hosts.endpoint_on("quic"),
        config_a: Some(tls.a),
        config_b: Some(tls.b),
    };
    let (out_a, out_b) = (dir.join("a"), dir.join("b"));
    let hexagon = scenario("hexagon.toml");
    let a = ChildGuard::spawn(&mut run_command(
        &hosts,
        &out_a,
        "hex-quic",
        ("lockstep", Hang::Default),
        &hexagon,
        &link,
    ));
    // A host whose certificate the CA did not sign is not let in: its join ends at its deadline.
    let mut stranger = join_command(
        &hosts,
        &dir.join("stranger"),
        "hex-quic",
        &hexagon,
        &link.endpoint,
        &Some(tls.stranger),
    );
    stranger.args(["--deadline-s", "4"]);
    let stranger = ChildGuard::spawn(&mut stranger).wait_with_deadline(DEADLINE);
    assert_ne!(stranger.code(), Some(0), "{}", stranger.stderr);
    let last = stranger.stderr.trim().lines().last().unwrap_or_default();
    assert!(
        last.starts_with("error: ") && last.contains(&link.endpoint),
        "{}",
        stranger.stderr
    );
    let mut join = join_command(
        &hosts,
        &out_b,
        "hex-quic",
        &hexagon,
        &link.endpoint,
        &link.config_b,
    );
    join.args(["--deadline-s", "60"]);
    let b = ChildGuard::spawn(&mut join).wait_with_deadline(DEADLINE);
    a.wait_with_deadline(DEADLINE).assert_success();
    b.assert_success();
    for f in ["trajectory.csv", "formation.csv"] {
        let (got, want) = (
            std::fs::read(out_a.join(f)).unwrap(),
            std::fs::read(reference.join(f)).unwrap(),
        );
        assert!(got == want, "{f} differs from the in-process run's");
    }
    // Not one loss of the link on the way.
    let ev = events(&out_a);
    assert!(of_kind(&ev, "fault_detected").is_empty(), "{ev:?}");
}

#[test]
fn hexagon_realtime_across_two_hosts_converges_and_replays_exactly() {
    let _heavy = heavy();
    let hosts = two_hosts("realtime");
    let dir = TempDir::new("hosts-realtime");
    let pair = start_pair(
        &hosts,
        &dir,
        "hex-rt",
        ("realtime", Hang::Second),
        &scenario("hexagon.toml"),
        &Link::tcp(&hosts),
    );
    let b = pair.b.wait_with_deadline(DEADLINE);
    pair.a.wait_with_deadline(DEADLINE).assert_success();
    b.assert_success();
    let s = summary(&pair.out_a);
    assert_eq!(s["status"], "ok");
    let shape = s["final_shape_error_m"].as_f64().unwrap();
    assert!(shape < 0.1, "final shape error {shape} m");
    let rows = trajectory_rows(&pair.out_a.join("trajectory.csv"));
    for id in 1..=6 {
        assert!(
            rows.iter().filter(|r| r.vehicle_id == id).count() > 19_000,
            "vehicle {id}"
        );
    }
    // No vehicle was ever lost.
    assert!(of_kind(&events(&pair.out_a), "fault_detected").is_empty());
    assert_clock_read_and_states_current(&pair.out_a, &pair.out_b);
    // The remote vehicles' replay records came with their rows.
    assert_replays_exactly(&pair.out_a);
}

/// Host B read host A's clock (one clock on this machine: the offset it found is within its
/// bound), and the coordinator found few states stale (older than 3 steps): the remote
/// vehicles ran on the fleet's time. Before B read A's clock (a start sent as a lead from "now"),
/// its t0 could lag by the start's delivery, past 3 ms at 10x: every remote state was stale.
fn assert_clock_read_and_states_current(out_a: &Path, out_b: &Path) {
    let join: Value =
        serde_json::from_str(&std::fs::read_to_string(out_b.join("join.json")).unwrap()).unwrap();
    let offset_ns = join["clock_offset_ns"].as_i64().unwrap();
    let round_trip_ns = join["clock_round_trip_ns"].as_u64().unwrap();
    assert!(
        offset_ns.unsigned_abs() <= round_trip_ns.div_ceil(2),
        "clock offset {offset_ns} ns, round trip {round_trip_ns} ns"
    );
    let s = summary(out_a);
    let stats = coordinator_stats(&s);
    let (stale, ticks) = (
        stats["stale_states"].as_u64().unwrap(),
        stats["ticks"].as_u64().unwrap(),
    );
    eprintln!("clock offset {offset_ns} ns (round trip {round_trip_ns} ns); {stale} stale states in {ticks} ticks");
    // Under load some are (0-200 of 120,000 all local at 10x here, 300-10,000 with 4-6
    // across the veth pair on a quick day of this VM; 3,791-18,583 of 4-6's 60,000 on a day
    // when its wake-ups were 4x slower, with this bridge and the one before it alike); with
    // B's t0 late by the start's delivery, all of 4-6's were.
    assert!(
        stale * 2 < ticks * 3,
        "{stale} stale states in {ticks} ticks: more than half of 4-6's"
    );
}

/// Over a WAN-like link (QUIC with mutual TLS through [`WanRelay`] on host A: 5 ms each way,
/// 2 % of the datagrams dropped each way, seeded), lockstep is still byte-identical to
/// in-process: QUIC re-sends what is lost, and the tick barrier waits for it. 2 s of the
/// hexagon (200 ticks), each tick crossing the link there and back.
#[test]
fn hexagon_lockstep_over_a_delayed_lossy_link_is_byte_identical_to_in_process() {
    let _heavy = heavy();
    let hosts = two_hosts("wan");
    let dir = TempDir::new("hosts-wan");
    let short = dir.join("hexagon-2s.toml");
    let text = std::fs::read_to_string(scenario("hexagon.toml")).unwrap();
    assert!(text.contains("duration_s = 200.0"));
    std::fs::write(
        &short,
        text.replace("duration_s = 200.0", "duration_s = 2.0"),
    )
    .unwrap();
    let reference = dir.join("in-process");
    run_quiet(&short, &reference, "in-process");
    let tls = mutual_tls(&dir.join("tls"), hosts.address_a());
    let listen = hosts.endpoint_on("quic");
    let port: u16 = listen.rsplit(':').next().unwrap().parse().unwrap();
    // The relay listens beside A's listener, on A, and B connects to it.
    let relay_port = port + 1000;
    let at =
        |p: u16| -> std::net::SocketAddr { format!("{}:{p}", hosts.address_a()).parse().unwrap() };
    let netns_a = match &hosts {
        TwoHosts::Namespaces { a, .. } => Some(a.as_str()),
        TwoHosts::Loopback { .. } => None,
    };
    let spec = WanSpec {
        one_way: Duration::from_millis(5),
        loss: 0.02,
        seed: 17,
    };
    let relay = WanRelay::start(netns_a, at(relay_port), at(port), spec).unwrap();
    let link = Link {
        endpoint: listen,
        config_a: Some(tls.a),
        config_b: Some(tls.b),
    };
    let (out_a, out_b) = (dir.join("a"), dir.join("b"));
    let started = Instant::now();
    // A lost datagram costs QUIC a probe timeout or more (doubling when a probe is lost too):
    // the deadlines are set past what this link can take, as a user of a lossy link would
    // (lockstep's defaults, 250 ms and 750 ms, are for one host).
    let mut run = run_command(
        &hosts,
        &out_a,
        "hex-wan",
        ("lockstep", Hang::Default),
        &short,
        &link,
    );
    run.args([
        "--hang-deadline-ms",
        "20000",
        "--coordinator-deadline-ms",
        "20000",
    ]);
    let a = ChildGuard::spawn(&mut run);
    let mut join = join_command(
        &hosts,
        &out_b,
        "hex-wan",
        &short,
        &format!("quic/{}", at(relay_port)),
        &link.config_b,
    );
    join.args(["--deadline-s", "60", "--pin", "spread"]);
    let b = ChildGuard::spawn(&mut join).wait_with_deadline(DEADLINE);
    let a = a.wait_with_deadline(DEADLINE);
    let took = started.elapsed();
    a.assert_success();
    b.assert_success();
    let ev = events(&out_a);
    assert!(of_kind(&ev, "fault_detected").is_empty(), "{ev:?}");
    for f in ["trajectory.csv", "formation.csv"] {
        let (got, want) = (
            std::fs::read(out_a.join(f)).unwrap(),
            std::fs::read(reference.join(f)).unwrap(),
        );
        assert!(got == want, "{f} differs from the in-process run's: {ev:?}");
    }
    // The join placed its vehicles where it was told (and the log is still the same).
    let join: Value =
        serde_json::from_str(&std::fs::read_to_string(out_b.join("join.json")).unwrap()).unwrap();
    assert_eq!(join["placement"]["pin"], "spread", "{join}");
    assert_eq!(join["placement"]["why"], "--pin spread", "{join}");
    let (forwarded, dropped) = (
        relay
            .counters
            .forwarded
            .load(std::sync::atomic::Ordering::Relaxed),
        relay
            .counters
            .dropped
            .load(std::sync::atomic::Ordering::Relaxed),
    );
    let s = summary(&out_a);
    let loop_s = coordinator_stats(&s)["loop_wall_s"].as_f64().unwrap();
    eprintln!(
        "WAN-like link ({spec:?}): {forwarded} datagrams forwarded, {dropped} dropped; the coordinator's loop took {loop_s:.2} s for 200 ticks ({:.1} ms a tick), the run {took:?}",
        loop_s * 1e3 / 200.0
    );
    // The link was in the path and did drop (2 % of some thousands of datagrams).
    assert!(
        dropped > 0 && forwarded > 10 * dropped,
        "{forwarded} forwarded, {dropped} dropped"
    );
    // Each of the 200 ticks waited for the delay there and back, at least.
    assert!(took >= 200 * 2 * spec.one_way, "{took:?}");
}

/// The realtime hexagon with 4-6 on host B over TCP, under way (3000 rows on host A).
fn realtime_hexagon_under_way(hosts: &TwoHosts, dir: &TempDir, run_id: &str) -> Pair {
    let hexagon = scenario("hexagon.toml");
    let pair = start_pair(
        hosts,
        dir,
        run_id,
        ("realtime", Hang::Default),
        &hexagon,
        &Link::tcp(hosts),
    );
    wait_under_way(&pair.out_a, 3000);
    pair
}

/// The pid of the process of vehicle ID whose command line names `out`.
fn vehicle_pid(out: &Path, id: u32) -> i32 {
    vehicle_process(out, id).unwrap_or_else(|| panic!("vehicle {id}'s process"))
}

fn kill(pid: i32, sig: Signal) {
    shoal_ipc::process::signal(pid, sig).unwrap();
}

/// Waits until the coordinator's host has logged `records` formation records.
fn wait_under_way(out_a: &Path, records: usize) {
    let part = out_a.join(".parts/formation-0.rows");
    wait_until("the run to be under way", Duration::from_secs(60), || {
        formation_records(&part, 6) > records
    });
}

/// Detections of the remote vehicles `ids` in the coordinator's host's events, by vehicle.
fn detections(ev: &[Value], ids: &[u64]) -> Vec<Value> {
    of_kind(ev, "fault_detected")
        .into_iter()
        .filter(|e| ids.iter().any(|&id| e["vehicle_id"] == id))
        .cloned()
        .collect()
}

#[test]
fn a_remote_vehicle_killed_on_its_host_is_lost_within_its_deadline_and_the_rest_reconfigure() {
    let _heavy = heavy();
    let hosts = two_hosts("kill-remote");
    let dir = TempDir::new("hosts-kill");
    let pair = realtime_hexagon_under_way(&hosts, &dir, "hex-kill");
    kill(vehicle_pid(&pair.out_b, 5), Signal::KILL);
    let b = pair.b.wait_with_deadline(DEADLINE);
    pair.a.wait_with_deadline(DEADLINE).assert_success();
    b.assert_success();
    let ev = events(&pair.out_a);
    let det = detections(&ev, &[5]);
    assert_eq!(det.len(), 1, "{ev:?}");
    // Across hosts the coordinator sees silence, not an exit: its deadline (realtime: 3
    // control periods, at least 50 ms) from the vehicle's last state.
    assert_eq!(det[0]["cause"], "deadline", "{}", det[0]);
    // The joining host's launcher saw the exit; its event, in the coordinator's host's log,
    // gives the latency from the death to the detection across the link.
    let exited = of_kind(&ev, "process_exited");
    let exit = exited
        .iter()
        .find(|e| e["vehicle_id"] == 5 && e["status"] == "killed by signal 9")
        .unwrap_or_else(|| panic!("{ev:?}"));
    // Its simulated time is the run's (from the commands that host was relayed), just before
    // the detection: 250 ms of wall time at most is 2.5 s at 10x.
    let (t_exit, t_det) = (
        exit["t_s"].as_f64().unwrap(),
        det[0]["t_s"].as_f64().unwrap(),
    );
    assert!(
        t_exit > 0.0 && (t_det - 2.5..=t_det).contains(&t_exit),
        "exit at {t_exit} s, detection at {t_det} s"
    );
    let latency = det[0]["detection_latency_ms"].as_f64().expect("latency");
    // At most the deadline and the link's delay after the death (less when its last state
    // came a while before it died).
    assert!(
        (0.0..250.0).contains(&latency),
        "detected {latency} ms after the death"
    );
    eprintln!("kill -9 of remote vehicle 5: detected {latency:.1} ms after its death");
    let reconf = of_kind(&ev, "reconfigured");
    assert_eq!(reconf.last().unwrap()["n_active"], 5, "{reconf:?}");
    // The other remote vehicles stayed in the formation.
    assert!(detections(&ev, &[4, 6]).is_empty(), "{ev:?}");
}

/// Kills host B's `shoal join` and waits until its vehicles have died with it (they take
/// their launcher's death as their own).
fn kill_join(b: ChildGuard, out_b: &Path) {
    b.signal(Signal::KILL);
    let killed = b.wait_with_deadline(DEADLINE);
    assert!(killed.code().is_none(), "killed by a signal");
    wait_until(
        "the joining host's vehicles to die with it",
        Duration::from_secs(5),
        || processes_mentioning(out_b.to_str().unwrap()).is_empty(),
    );
}

/// Vehicles 4-6 were each lost once, by their silence (the coordinator cannot watch a remote
/// process).
fn assert_remote_vehicles_lost(ev: &[Value]) -> Vec<Value> {
    let det = detections(ev, &[4, 5, 6]);
    assert_eq!(det.len(), 3, "{ev:?}");
    assert!(det.iter().all(|d| d["cause"] == "deadline"), "{det:?}");
    det
}

#[test]
fn a_killed_join_launcher_loses_its_vehicles_and_the_run_ends_saying_whose_rows_are_missing() {
    let _heavy = heavy();
    let hosts = two_hosts("kill-join");
    let dir = TempDir::new("hosts-kill-join");
    let pair = realtime_hexagon_under_way(&hosts, &dir, "hex-kill-join");
    let t_kill = Instant::now();
    kill_join(pair.b, &pair.out_b);
    let a = pair.a.wait_with_deadline(DEADLINE);
    assert_eq!(a.code(), Some(1), "{}", a.stderr);
    assert!(
        a.stderr
            .contains("the results of a joining host did not come")
            && a.stderr.contains("vehicles 4,5,6"),
        "{}",
        a.stderr
    );
    assert!(t_kill.elapsed() < Duration::from_secs(120));
    let ev = events(&pair.out_a);
    assert_remote_vehicles_lost(&ev);
    assert_eq!(of_kind(&ev, "reconfigured").last().unwrap()["n_active"], 3);
    // The local vehicles' rows are all there; the summary says the run failed.
    let s = summary(&pair.out_a);
    assert_eq!(s["status"], "failed");
    let rows = trajectory_rows(&pair.out_a.join("trajectory.csv"));
    assert!(rows.iter().filter(|r| r.vehicle_id == 1).count() > 19_000);
}

#[test]
fn a_restarted_join_goes_on_after_its_vehicles_last_rows_and_they_rejoin() {
    let _heavy = heavy();
    let hosts = two_hosts("resume");
    let dir = TempDir::new("hosts-resume");
    let pair = realtime_hexagon_under_way(&hosts, &dir, "hex-resume");
    kill_join(pair.b, &pair.out_b);
    // The coordinator's host loses them before they come back (a join restarted within the
    // deadline would be seamless: nothing lost, nothing to see).
    let log = pair.out_a.join("logs/coordinator.log");
    wait_until("the loss of 4-6", Duration::from_secs(30), || {
        std::fs::read_to_string(&log).is_ok_and(|l| l.matches("vehicle lost").count() >= 3)
    });
    let mut join = join_command(
        &hosts,
        &pair.out_b,
        "hex-resume",
        &scenario("hexagon.toml"),
        &hosts.endpoint(),
        &None,
    );
    join.args(["--resume", "--deadline-s", "60"]);
    let again = ChildGuard::spawn(&mut join).wait_with_deadline(DEADLINE);
    pair.a.wait_with_deadline(DEADLINE).assert_success();
    again.assert_success();
    let ev = events(&pair.out_a);
    assert_remote_vehicles_lost(&ev);
    let rejoined = of_kind(&ev, "rejoined");
    for id in [4, 5, 6] {
        assert!(
            rejoined.iter().any(|e| e["vehicle_id"] == id),
            "vehicle {id}: {ev:?}"
        );
    }
    assert_eq!(of_kind(&ev, "reconfigured").last().unwrap()["n_active"], 6);
    // Their rows from before the kill and after the restart are all in the results.
    let rows = trajectory_rows(&pair.out_a.join("trajectory.csv"));
    for id in [4, 5, 6] {
        let t: Vec<f64> = rows
            .iter()
            .filter(|r| r.vehicle_id == id)
            .map(|r| r.t_s)
            .collect();
        assert!(
            t.first().is_some_and(|&t| t == 0.0),
            "vehicle {id} from the start"
        );
        assert!(
            t.last().is_some_and(|&t| t > 199.0),
            "vehicle {id} to the end"
        );
    }
    let shape = summary(&pair.out_a)["final_shape_error_m"]
        .as_f64()
        .unwrap();
    assert!(shape < 0.5, "final shape error {shape} m after the rejoin");
}

/// Prints its text if the test panics while it is alive.
struct SayOnPanic(String);

impl Drop for SayOnPanic {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("{}", self.0);
        }
    }
}

#[test]
fn a_cut_link_is_detected_the_remote_vehicles_go_to_safe_mode_and_a_restored_link_rejoins() {
    let _heavy = heavy();
    let hosts = two_hosts("cut");
    let dir = TempDir::new("hosts-cut");
    // Long enough for a 3 s cut and a rejoin at 10x.
    let pair = realtime_hexagon_under_way(&hosts, &dir, "hex-cut");
    let cut_at = Instant::now();
    // Both hosts' events carry this machine's CLOCK_MONOTONIC (one clock in these tests).
    let cut_ns = monotonic_ns();
    if hosts.is_namespaces() {
        hosts.cut().unwrap();
    } else {
        // No link to cut over loopback: freeze the joining host's launcher (its bridge and
        // Zenoh session) instead; its vehicles go on, unheard.
        pair.b.signal(Signal::STOP);
    }
    std::thread::sleep(Duration::from_secs(3));
    if hosts.is_namespaces() {
        hosts.restore().unwrap();
    } else {
        pair.b.signal(Signal::CONT);
    }
    let restored_after = cut_at.elapsed();
    let b = pair.b.wait_with_deadline(DEADLINE);
    let a = pair.a.wait_with_deadline(DEADLINE);
    a.assert_success();
    b.assert_success();
    // Both hosts' logs (the bridges' counts, refusals, Zenoh's warnings) if this test fails.
    let read = |p: PathBuf| std::fs::read_to_string(&p).unwrap_or_else(|e| format!("{p:?}: {e}"));
    let _say = SayOnPanic(format!(
        "host A's stderr:\n{}\nhost B's stderr:\n{}\nhost A's coordinator.log:\n{}\nhost A's summary.json:\n{}",
        a.stderr,
        b.stderr,
        read(pair.out_a.join("logs/coordinator.log")),
        read(pair.out_a.join("summary.json")),
    ));
    let ev = events(&pair.out_a);
    let det = assert_remote_vehicles_lost(&ev);
    // Each remote vehicle came back into the formation after the link did.
    let latency_ms = |e: &Value| (e["wall_ns"].as_u64().unwrap() as f64 - cut_ns as f64) / 1e6;
    let lost_after: Vec<f64> = det.iter().map(latency_ms).collect();
    // Silence past the coordinator's deadline (realtime: 3 periods, at least 50 ms).
    assert!(
        lost_after.iter().all(|&ms| (0.0..500.0).contains(&ms)),
        "{lost_after:?}"
    );
    let rejoined = of_kind(&ev, "rejoined");
    for id in [4, 5, 6] {
        assert!(
            rejoined.iter().any(|e| e["vehicle_id"] == id),
            "vehicle {id}: {ev:?}"
        );
    }
    assert_eq!(of_kind(&ev, "reconfigured").last().unwrap()["n_active"], 6);
    // On their host, the vehicles went to safe mode and left it.
    let ev_b: Vec<Value> = events(&pair.out_b);
    for id in [4u64, 5, 6] {
        let safe: Vec<_> = ev_b
            .iter()
            .filter(|e| e["vehicle_id"] == id && e["kind"] == "safe_mode")
            .collect();
        assert!(
            safe.len() >= 2,
            "vehicle {id}'s safe mode on and off: {ev_b:?}"
        );
        let on = safe.iter().find(|e| e["on"] == true).unwrap();
        let ms = latency_ms(on);
        assert!(
            (0.0..500.0).contains(&ms),
            "vehicle {id} to safe mode {ms} ms after the cut"
        );
        eprintln!("cut link: vehicle {id} in safe mode {ms:.1} ms after the cut");
    }
    let s = summary(&pair.out_a);
    let shape = s["final_shape_error_m"].as_f64().unwrap();
    assert!(shape < 0.5, "final shape error {shape} m after the rejoin");
    assert_clock_read_and_states_current(&pair.out_a, &pair.out_b);
    eprintln!("cut link: remote vehicles lost {lost_after:?} ms after the cut, restored after {restored_after:?}");
}

#[test]
fn a_join_with_the_wrong_run_id_or_another_scenario_is_refused_in_one_line() {
    let _heavy = heavy();
    let hosts = two_hosts("refuse");
    let dir = TempDir::new("hosts-refuse");
    let ep = hosts.endpoint();
    let out_a = dir.join("a");
    let mut run = hosts.on_a(&program(Program::Shoal));
    run.args([
        "run",
        scenario("hexagon.toml").to_str().unwrap(),
        "--out",
        out_a.to_str().unwrap(),
    ])
    .args([
        "--quiet",
        "--no-plots",
        "--zenoh-listen",
        &ep,
        "--remote",
        "4,5,6",
    ])
    .args(["--run-id", "right", "--join-deadline-s", "20"])
    .current_dir(repo_root())
    .env("RUST_LOG", log_filter());
    let a = ChildGuard::spawn(&mut run);
    let join = |run_id: &str, scenario_file: &Path, out: &str| {
        let mut c = join_command(&hosts, &dir.join(out), run_id, scenario_file, &ep, &None);
        c.args(["--deadline-s", "15"]);
        ChildGuard::spawn(&mut c).wait_with_deadline(DEADLINE)
    };
    let wrong_id = join("wrong", &scenario("hexagon.toml"), "b1");
    assert_eq!(wrong_id.code(), Some(2), "{}", wrong_id.stderr);
    assert!(
        wrong_id
            .stderr
            .trim()
            .lines()
            .last()
            .unwrap()
            .starts_with("error: the run refused this join: no run with this run id listens here"),
        "{}",
        wrong_id.stderr
    );
    let other = dir.join("other.toml");
    let text = std::fs::read_to_string(scenario("hexagon.toml")).unwrap();
    std::fs::write(
        &other,
        text.replace("duration_s = 200.0", "duration_s = 150.0"),
    )
    .unwrap();
    let wrong_scenario = join("right", &other, "b2");
    assert_eq!(wrong_scenario.code(), Some(2), "{}", wrong_scenario.stderr);
    assert!(
        wrong_scenario
            .stderr
            .contains("the run refused this join: the scenario differs"),
        "{}",
        wrong_scenario.stderr
    );
    // Nobody joined: the run gives up at its deadline, saying how to join.
    let a = a.wait_with_deadline(DEADLINE);
    assert_eq!(a.code(), Some(2), "{}", a.stderr);
    assert!(
        a.stderr
            .contains("remote vehicles 4,5,6 did not join within 20s")
            && a.stderr.contains("--run-id right"),
        "{}",
        a.stderr
    );
    // Every interface is not an endpoint.
    let wild = shoal(
        &[
            "run",
            scenario("hexagon.toml").to_str().unwrap(),
            "--out",
            dir.join("w").to_str().unwrap(),
        ]
        .into_iter()
        .chain(["--zenoh-listen", "tcp/0.0.0.0:7447", "--remote", "4"])
        .collect::<Vec<_>>(),
        DEADLINE,
    );
    assert_eq!(wild.code(), Some(2));
    assert!(
        wild.stderr
            .contains("--zenoh-listen tcp/0.0.0.0:7447: name one interface"),
        "{}",
        wild.stderr
    );
}
