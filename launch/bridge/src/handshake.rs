//! The options of a fleet across hosts ([`RemoteOptions`], [`JoinOptions`]), what a joining
//! host asks and the run answers ([`JoinRequest`], [`RunInfo`]), and the checks on both sides:
//! endpoints, run ids, vehicle lists, the scenario's hash, which files a joining host may hand
//! over.

use serde::{Deserialize, Serialize};
use shoal_base::error::BadInput;
use std::time::Duration;

/// Reads `--remote`, `--run-id` and the endpoint of a run across hosts against its scenario:
/// the remote ids, a run id (made up when none was given), and no fault or fixture aimed at a
/// remote vehicle (inject those on its own host).
pub fn prepare_remote(
    opts: &mut RemoteOptions,
    n: usize,
    faults: &[shoal_core::faults::Fault],
    fixtures: &[(shoal_core::faults::Target, shoal_ipc::control::Misbehave)],
) -> Result<(), BadInput> {
    if cfg!(not(feature = "zenoh")) {
        return Err(without_zenoh("--zenoh-listen"));
    }
    check_endpoint(&opts.listen, "--zenoh-listen")?;
    opts.remote = parse_ids(&opts.remote_spec, n, "--remote")?;
    let id = match &opts.run_id {
        Some(id) => id.clone(),
        None => {
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.subsec_nanos());
            format!("shoal-{}-{nanos:x}", std::process::id())
        }
    };
    check_run_id(&id)?;
    opts.run_id = Some(id);
    if let Some(f) = faults.iter().find(|f| {
        matches!(f.target, shoal_core::faults::Target::Vehicle(id) if opts.remote.contains(&id))
    }) {
        return Err(BadInput(format!(
            "a fault at t = {} s aims at {}, which runs on another host (--remote): `shoal join` injects no faults yet; kill or stop that process on its own host",
            f.t_s, f.target
        )));
    }
    if let Some((who, m)) = fixtures.iter().find(|(who, _)| {
        matches!(who, shoal_core::faults::Target::Vehicle(id) if opts.remote.contains(id))
    }) {
        return Err(BadInput(format!(
            "--misbehave {}:{m}: that vehicle runs on another host (--remote)",
            match who {
                shoal_core::faults::Target::Vehicle(id) => id.to_string(),
                shoal_core::faults::Target::Coordinator => "coordinator".into(),
            }
        )));
    }
    Ok(())
}

/// The coordinator's host's part of a fleet across hosts (`shoal run --zenoh-listen`).
#[derive(Debug, Clone)]
pub struct RemoteOptions {
    /// The one Zenoh endpoint to listen on, e.g. `tcp/192.168.1.10:7447`.
    pub listen: String,
    /// `--remote IDS` as given.
    pub remote_spec: String,
    /// The vehicles that run on other hosts (`remote_spec` read against the scenario).
    pub remote: Vec<u32>,
    /// The run's id: a join must name it (None: one is made up and printed).
    pub run_id: Option<String>,
    /// How long to wait for every remote vehicle to join.
    pub join_deadline: Duration,
    /// A Zenoh configuration file (JSON5) to start from (QUIC's TLS certificates, ...).
    pub zenoh_config: Option<std::path::PathBuf>,
}

/// A joining host's options (`shoal join`).
#[derive(Debug, Clone)]
pub struct JoinOptions {
    /// Scenario file: must be the coordinator's (compared by hash).
    pub scenario: std::path::PathBuf,
    /// Results directory of this host's vehicles.
    pub out: std::path::PathBuf,
    /// The coordinator's host's endpoint.
    pub connect: String,
    /// `--vehicles IDS`: the vehicles to run here.
    pub vehicles: String,
    /// The run to join.
    pub run_id: String,
    /// How long to wait for the run to answer and to start.
    pub deadline: Duration,
    /// `--pin`: where this host's vehicles (and, on one CPU, the bridge) run.
    pub pin: shoal_base::placement::Pin,
    /// Overwrite a non-empty results directory.
    pub force: bool,
    /// Where the vehicles are started from (this executable, or a test's stand-in).
    pub programs: shoal_base::programs::Programs,
    /// A Zenoh configuration file (JSON5) to start from.
    pub zenoh_config: Option<std::path::PathBuf>,
    /// Children log JSON.
    pub log_json: bool,
    /// Go on in `out` after a `shoal join` of the same vehicles that died: they start again
    /// (as restarted processes, after their last row) and rejoin the running run.
    pub resume: bool,
}

/// Why a run across hosts cannot be asked of this build.
pub fn without_zenoh(what: &str) -> BadInput {
    BadInput(format!(
        "{what} needs Zenoh, and this shoal was built without it: build it with `cargo build --release --features zenoh`"
    ))
}

/// Checks an endpoint: a TCP or QUIC `HOST:PORT`, or a Unix socket path. A wildcard address
/// is refused: the bridge listens where it is told, on one interface.
///
/// `tls/` is refused on purpose: Zenoh 1.10's TLS link reads and writes one rustls stream
/// from two tasks at once through an `UnsafeCell` (eclipse-zenoh/zenoh#2557, open), and under
/// a fleet's traffic the session breaks (measured here: a lockstep hexagon over
/// `tls/localhost` lost its session 4 times and 2 times in two runs of about 30 s, each a loss
/// of vehicles 4-6).
/// QUIC carries TLS 1.3 too, on quinn's separate send and receive streams, with the same
/// certificate settings (`transport.link.tls`).
pub fn check_endpoint(ep: &str, flag: &str) -> Result<(), BadInput> {
    const FORMS: &str = "expected tcp/HOST:PORT, quic/HOST:PORT or unixsock-stream/PATH";
    let bad = |why: &str| BadInput(format!("{flag} {ep}: {why}"));
    let Some((proto, addr)) = ep.split_once('/') else {
        return Err(bad(FORMS));
    };
    match proto {
        "tcp" | "quic" => {
            let Some((host, port)) = addr.rsplit_once(':') else {
                return Err(bad("expected HOST:PORT"));
            };
            if port.parse::<u16>().is_err() {
                return Err(bad("the port is not a number 0..=65535"));
            }
            let host = host.trim_start_matches('[').trim_end_matches(']');
            if host.is_empty() || host == "0.0.0.0" || host == "::" {
                return Err(bad(
                    "name one interface's address, not every interface (0.0.0.0, [::])",
                ));
            }
            Ok(())
        }
        "tls" => Err(bad(
            "Zenoh 1.10's TLS link breaks under load (eclipse-zenoh/zenoh#2557); use quic/HOST:PORT, TLS 1.3 with the same certificates",
        )),
        "unixsock-stream" if !addr.is_empty() => Ok(()),
        _ => Err(bad(FORMS)),
    }
}

/// Checks a run id: 1 to 64 of `A-Z a-z 0-9 _ -` (it is a part of every key expression).
pub fn check_run_id(id: &str) -> Result<(), BadInput> {
    let ok = !id.is_empty()
        && id.len() <= 64
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(BadInput(format!(
            "--run-id `{id}`: 1 to 64 letters, digits, `_` or `-`"
        )))
    }
}

/// Parses `IDS` (`4,5,6`, or ranges `4-6`) into sorted distinct vehicle ids of a fleet of `n`,
/// naming `flag` in the error.
pub fn parse_ids(spec: &str, n: usize, flag: &str) -> Result<Vec<u32>, BadInput> {
    let bad = |why: String| BadInput(format!("{flag} {spec}: {why}"));
    let mut ids = Vec::new();
    for part in spec.split(',').map(str::trim) {
        let (lo, hi) = match part.split_once('-') {
            Some((a, b)) => (a.trim(), b.trim()),
            None => (part, part),
        };
        let parse = |s: &str| {
            s.parse::<u32>()
                .ok()
                .filter(|&id| (1..=n as u32).contains(&id))
                .ok_or_else(|| bad(format!("`{s}` is not a vehicle id of the fleet (1..={n})")))
        };
        let (lo, hi) = (parse(lo)?, parse(hi)?);
        if lo > hi {
            return Err(bad(format!("`{part}` is an empty range")));
        }
        ids.extend(lo..=hi);
    }
    ids.sort_unstable();
    let len = ids.len();
    ids.dedup();
    if ids.len() != len {
        return Err(bad("a vehicle is named twice".into()));
    }
    Ok(ids)
}

/// A stable 64-bit hash (FNV-1a) of a scenario's exact JSON form: two hosts run the same
/// scenario when their hashes agree (comments and layout of the TOML do not count; every value
/// does, to the bit).
pub fn scenario_hash(sc: &shoal_core::scenario::Scenario) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in sc.config_json().bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// What a joining host asks (the payload of its query `shoal/v2/RUN/join`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JoinRequest {
    /// [`scenario_hash`] of its scenario.
    pub scenario_hash: String,
    /// The vehicles it runs.
    pub vehicles: Vec<u32>,
    /// Its name for the logs (host name and launcher pid); unique per join.
    pub host: String,
}

/// The run's answer to an accepted join: how to run its vehicles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunInfo {
    /// `lockstep` or `realtime`.
    pub mode: shoal_base::mode::Mode,
    /// Realtime: simulated seconds per wall second.
    pub time_scale: f64,
    /// The vehicles' coordinator deadline (ms), as the run gives its own vehicles.
    pub coordinator_deadline_ms: Option<f64>,
    /// Realtime: the vehicles keep their replay record.
    pub replay_record: bool,
    /// A join of a run already started (a restarted `shoal join --resume`): the run's t0 on
    /// the coordinator's host's CLOCK_MONOTONIC, ns (the joining host maps it onto its own
    /// clock, [`crate::clock`]); None: wait for the start.
    #[serde(default)]
    pub t0_coordinator_ns: Option<u64>,
}

/// The run's reason to refuse a join, if any: the scenario differs, or a vehicle is not one of
/// the run's remote vehicles or has joined already.
pub fn refuse_join(
    req: &JoinRequest,
    our_hash: &str,
    remote: &[u32],
    joined: &[u32],
) -> Option<String> {
    if req.scenario_hash != our_hash {
        return Some(format!(
            "the scenario differs from the run's (hash {} here, {our_hash} at the coordinator's host)",
            req.scenario_hash
        ));
    }
    if req.vehicles.is_empty() {
        return Some("a join must bring at least one vehicle".into());
    }
    if let Some(id) = req.vehicles.iter().find(|id| !remote.contains(id)) {
        return Some(format!(
            "vehicle {id} is not one of the run's remote vehicles ({})",
            list(remote)
        ));
    }
    if let Some(id) = req.vehicles.iter().find(|id| joined.contains(id)) {
        return Some(format!(
            "vehicle {id} has joined already, from another host"
        ));
    }
    None
}

/// The name of a joining host's events among the files it hands over.
pub const JOIN_EVENTS: &str = "events.jsonl";

/// True for a file a joining host may hand over of its vehicles `ids`: `vehicle-ID.EXT`, a
/// plain name (no path) of one of them.
pub fn is_vehicle_file(name: &str, ids: &[u32]) -> bool {
    let Some(rest) = name.strip_prefix("vehicle-") else {
        return false;
    };
    let Some((id, ext)) = rest.split_once('.') else {
        return false;
    };
    !ext.is_empty()
        && ext
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'.' || b == b'-' || b == b'_')
        && !ext.contains("..")
        && id.parse::<u32>().is_ok_and(|id| ids.contains(&id))
}

/// Realtime: how often a bridge looks at its boards (a twentieth of a control period in wall
/// time, 0.1 to 2 ms); lockstep waits on the gate instead.
pub fn poll_period(sc: &shoal_core::scenario::Scenario, info: &RunInfo) -> Duration {
    let wall_period_s = sc.control_period_s() / info.time_scale.max(1e-9);
    Duration::from_secs_f64((wall_period_s / 20.0).clamp(1e-4, 2e-3))
}

/// `4,5,6`.
pub fn list(ids: &[u32]) -> String {
    ids.iter().map(u32::to_string).collect::<Vec<_>>().join(",")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vehicle_lists_parse_to_sorted_ids_or_are_refused_naming_the_flag() {
        assert_eq!(parse_ids("4,5,6", 6, "--remote").unwrap(), vec![4, 5, 6]);
        assert_eq!(parse_ids("6, 2-3", 6, "--remote").unwrap(), vec![2, 3, 6]);
        for (spec, why) in [
            ("7", "`7` is not a vehicle id of the fleet (1..=6)"),
            ("0", "`0` is not"),
            ("4,4", "named twice"),
            ("5-4", "empty range"),
            ("a", "`a` is not"),
        ] {
            let e = parse_ids(spec, 6, "--remote").unwrap_err().to_string();
            assert!(
                e.starts_with(&format!("--remote {spec}: ")) && e.contains(why),
                "{e}"
            );
        }
    }

    #[test]
    fn only_plain_files_of_the_joining_hosts_own_vehicles_are_taken() {
        assert!(is_vehicle_file("vehicle-4.rows", &[4, 5]));
        assert!(is_vehicle_file("vehicle-5.orders.rows", &[4, 5]));
        for bad in [
            "vehicle-3.rows",
            "vehicle-4",
            "vehicle-4.",
            "vehicle-4./../x",
            "vehicle-4.a/b",
            "formation-0.rows",
            "../vehicle-4.rows",
        ] {
            assert!(!is_vehicle_file(bad, &[4, 5]), "{bad}");
        }
    }

    #[test]
    fn an_endpoint_names_one_interface() {
        check_endpoint("tcp/10.0.0.1:7447", "--zenoh-listen").unwrap();
        check_endpoint("quic/host-a:7447", "--zenoh-listen").unwrap();
        check_endpoint("unixsock-stream//tmp/shoal.sock", "--zenoh-listen").unwrap();
        for bad in [
            "tcp/0.0.0.0:7447",
            "tcp/[::]:7447",
            "tcp/10.0.0.1",
            "quic/0.0.0.0:7447",
            "udp/10.0.0.1:7447",
            "10.0.0.1:7447",
        ] {
            let e = check_endpoint(bad, "--zenoh-listen")
                .unwrap_err()
                .to_string();
            assert!(e.starts_with(&format!("--zenoh-listen {bad}: ")), "{e}");
        }
    }

    #[cfg(feature = "zenoh")]
    #[test]
    fn a_fault_or_misbehaviour_aimed_at_a_remote_vehicle_is_refused_and_a_local_one_is_not() {
        use shoal_core::faults::{Action, Fault, Target};
        let opts = || RemoteOptions {
            listen: "tcp/10.0.0.1:7447".into(),
            remote_spec: "4-6".into(),
            remote: Vec::new(),
            run_id: Some("hex1".into()),
            join_deadline: Duration::from_secs(1),
            zenoh_config: None,
        };
        let kill = |id| Fault {
            t_s: 30.0,
            action: Action::Kill,
            target: Target::Vehicle(id),
        };
        let mut ok = opts();
        let nan = |id| (Target::Vehicle(id), "nan@10".parse().unwrap());
        prepare_remote(&mut ok, 6, &[kill(2)], &[nan(3)]).unwrap();
        assert_eq!(ok.remote, vec![4, 5, 6]);
        let e = prepare_remote(&mut opts(), 6, &[kill(5)], &[])
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("a fault at t = 30 s aims at "), "{e}");
        assert!(e.contains("runs on another host"), "{e}");
        let e = prepare_remote(&mut opts(), 6, &[], &[nan(5)])
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("--misbehave 5:nan@10: "), "{e}");
    }

    #[test]
    fn a_tls_endpoint_is_refused_naming_the_zenoh_issue_and_quic() {
        let e = check_endpoint("tls/10.0.0.1:7447", "--zenoh-connect")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("--zenoh-connect tls/10.0.0.1:7447: "), "{e}");
        assert!(
            e.contains("zenoh#2557") && e.contains("quic/HOST:PORT"),
            "{e}"
        );
        assert!(!e.contains('\n'), "{e}");
    }

    #[test]
    fn run_ids_are_key_expression_safe() {
        check_run_id("hexagon-2026_12").unwrap();
        for bad in ["", "a/b", "a*", "a b", &"x".repeat(65)] {
            assert!(check_run_id(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_join_is_refused_for_another_scenario_a_vehicle_not_remote_or_one_taken() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/hexagon.toml");
        let sc = shoal_core::scenario::Scenario::load(&path).unwrap();
        let hash = scenario_hash(&sc);
        let mut other = sc.clone();
        other.config.seed += 1;
        assert_ne!(scenario_hash(&other), hash, "every value counts");
        let req = |h: &str, v: Vec<u32>| JoinRequest {
            scenario_hash: h.into(),
            vehicles: v,
            host: "b".into(),
        };
        assert_eq!(
            refuse_join(&req(&hash, vec![4, 5]), &hash, &[4, 5, 6], &[]),
            None
        );
        let why = |r: JoinRequest, joined: &[u32]| refuse_join(&r, &hash, &[4, 5, 6], joined);
        assert!(why(req("0", vec![4]), &[])
            .unwrap()
            .contains("scenario differs"));
        assert!(why(req(&hash, vec![3]), &[])
            .unwrap()
            .contains("vehicle 3 is not one of the run's remote vehicles (4,5,6)"));
        assert!(why(req(&hash, vec![5]), &[5])
            .unwrap()
            .contains("joined already"));
        assert!(why(req(&hash, vec![]), &[]).is_some());
    }

    #[test]
    fn the_handshake_reads_back_what_it_writes_and_refuses_unknown_fields() {
        let req = JoinRequest {
            scenario_hash: "ab".into(),
            vehicles: vec![4],
            host: "b-1".into(),
        };
        let back: JoinRequest =
            serde_json::from_str(&serde_json::to_string(&req).unwrap()).unwrap();
        assert_eq!(back, req);
        assert!(serde_json::from_str::<JoinRequest>(
            r#"{"scenario_hash":"ab","vehicles":[4],"host":"b","evil":1}"#
        )
        .is_err());
    }
}
