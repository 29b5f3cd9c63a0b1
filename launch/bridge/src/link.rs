//! The Zenoh link of a host bridge: the session (listening or connecting exactly where told,
//! no scouting), and the run's key expressions, all under `shoal/v2/RUN/`.

use anyhow::{Context, Result};
use shoal_base::error::BadInput;
use std::path::Path;
use std::time::Duration;
use zenoh::Wait;

/// Lease of a Zenoh link, ms: a peer silent this long (a cut cable, a frozen host) is gone,
/// and its liveliness tokens with it. Zenoh's default is 10 s; a control loop at 10 Hz needs
/// to know far sooner. Keep-alives go every lease / 4.
pub const LEASE_MS: u64 = 1_000;

/// How often a connecting side tries again to reach its endpoint, ms.
const RETRY_MS: u64 = 100;

/// Opens a peer session that listens on `listen` only (none: nowhere) and connects to
/// `connect` (retrying every 100 ms for at most its duration; later, when the link is lost,
/// again until it is back), with multicast and gossip scouting off: no traffic goes anywhere
/// it was not told to. `base` (a JSON5 file) is read first: QUIC's TLS certificates, ...
pub fn open(
    listen: Option<&str>,
    connect: Option<(&str, Duration)>,
    base: Option<&Path>,
) -> Result<zenoh::Session> {
    let mut c = match base {
        Some(p) => zenoh::Config::from_file(p)
            .map_err(|e| BadInput(format!("--zenoh-config {}: {e}", p.display())))?,
        None => zenoh::Config::default(),
    };
    let set = |c: &mut zenoh::Config, key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow::anyhow!("zenoh config {key} = {value}: {e}"))
    };
    let endpoints = |ep: Option<&str>| {
        serde_json::to_string(&ep.into_iter().collect::<Vec<_>>()).unwrap_or_default()
    };
    set(&mut c, "mode", "\"peer\"".into())?;
    set(&mut c, "listen/endpoints", endpoints(listen))?;
    set(
        &mut c,
        "connect/endpoints",
        endpoints(connect.map(|(ep, _)| ep)),
    )?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    set(&mut c, "scouting/gossip/enabled", "false".into())?;
    set(&mut c, "transport/link/tx/lease", LEASE_MS.to_string())?;
    if let Some((_, within)) = connect {
        // Keep trying for a while: the other host may not be up yet.
        set(&mut c, "connect/timeout_ms", within.as_millis().to_string())?;
        set(&mut c, "connect/exit_on_failure", "true".into())?;
        set(
            &mut c,
            "connect/retry",
            format!("{{ period_init_ms: {RETRY_MS}, period_max_ms: {RETRY_MS}, period_increase_factor: 1.0 }}"),
        )?;
    }
    if listen.is_some() {
        set(&mut c, "listen/timeout_ms", "0".into())?;
        set(&mut c, "listen/exit_on_failure", "true".into())?;
    }
    zenoh::open(c)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| match (listen, connect) {
            (Some(l), _) => format!("listening on {l} (Zenoh)"),
            (None, Some((c, within))) => format!("connecting to {c} within {within:?} (Zenoh)"),
            (None, None) => "opening a Zenoh session".into(),
        })
}

/// Waits up to `timeout` for a FIFO handler's next item; `None` on a timeout or a closed
/// session alike (the caller's loop checks its own stop flag).
pub fn next<T>(rx: &zenoh::handlers::FifoChannelHandler<T>, timeout: Duration) -> Option<T> {
    rx.recv_timeout(timeout).ok().flatten()
}

/// The key expressions of run `run_id`.
#[derive(Debug, Clone)]
pub struct Keys {
    root: String,
}

impl Keys {
    /// The keys of run `run_id` (checked by [`super::check_run_id`]).
    pub fn new(run_id: &str) -> Self {
        Self {
            root: format!("shoal/v2/{run_id}"),
        }
    }

    /// Vehicle `id`'s states.
    pub fn state(&self, id: u32) -> String {
        format!("{}/vehicle_to_coordinator/state/{id}", self.root)
    }

    /// Vehicle `id`'s commands.
    pub fn command(&self, id: u32) -> String {
        format!("{}/coordinator_to_vehicle/command/{id}", self.root)
    }

    /// Joins are asked here (the run answers every run id, to refuse the wrong ones).
    pub fn join(&self) -> String {
        format!("{}/join", self.root)
    }

    /// Every run's join key.
    pub fn any_join() -> &'static str {
        "shoal/v2/*/join"
    }

    /// The run id of a join key.
    pub fn run_id_of_join(key: &str) -> Option<&str> {
        key.strip_prefix("shoal/v2/")?.strip_suffix("/join")
    }

    /// Liveliness token: vehicle `id` is connected on its host.
    pub fn ready(&self, id: u32) -> String {
        format!("{}/ready/{id}", self.root)
    }

    /// Every vehicle's readiness token.
    pub fn any_ready(&self) -> String {
        format!("{}/ready/*", self.root)
    }

    /// The vehicle id of a readiness token's key.
    pub fn id_of_ready(&self, key: &str) -> Option<u32> {
        key.strip_prefix(&self.root)?
            .strip_prefix("/ready/")?
            .parse()
            .ok()
    }

    /// Liveliness token of the coordinator's host.
    pub fn coordinator_host(&self) -> String {
        format!("{}/alive/coordinator", self.root)
    }

    /// The coordinator's host's clock: answered with its CLOCK_MONOTONIC, ns (decimal).
    pub fn clock(&self) -> String {
        format!("{}/clock", self.root)
    }

    /// The start: its payload is t0 on the coordinator's host's clock, ns (decimal).
    pub fn start(&self) -> String {
        format!("{}/start", self.root)
    }

    /// A joining host's results, asked at the end (`host`: its join name); each file is
    /// answered under its own key below it (a reply's key must intersect the query's).
    pub fn results(&self, host: &str) -> String {
        format!("{}/results/{host}", self.root)
    }

    /// [`Self::results`] and every key below it.
    pub fn results_and_below(&self, host: &str) -> String {
        format!("{}/results/{host}/**", self.root)
    }

    /// The coordinator's host has a joining host's results.
    pub fn received(&self, host: &str) -> String {
        format!("{}/received/{host}", self.root)
    }
}

/// A join name fit for a key expression: letters, digits, `_`, `-` and `.`.
pub fn host_name() -> String {
    let name = shoal_ipc::process::host_name()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect::<String>();
    format!("{name}-{}", std::process::id())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_read_back_their_parts() {
        let k = Keys::new("r1");
        assert_eq!(k.state(4), "shoal/v2/r1/vehicle_to_coordinator/state/4");
        assert_eq!(Keys::run_id_of_join(&k.join()), Some("r1"));
        assert_eq!(k.id_of_ready(&k.ready(5)), Some(5));
        assert_eq!(k.id_of_ready("shoal/v2/r2/ready/5"), None);
    }
}
