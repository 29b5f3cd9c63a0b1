//! Logging set-up shared by every process: `tracing` to stderr, filtered by `RUST_LOG`
//! (default `info`), as text or JSON lines; text is coloured only when stderr is a terminal
//! (a log redirected to a file or a pipe carries no escape codes). iceoryx2 logs into
//! `tracing` too (its "tracing" feature); its own pre-filter is `IOX2_LOG_LEVEL`, default
//! here `error`: its warnings are its own bookkeeping (a peer's segments cleaned up after it
//! died, shutdown races), which Shoal reports in its own words where they matter. Zenoh (the
//! bridge of a fleet across hosts) says only its warnings by default, less one it always gives
//! for the bridge's deliberate set-up (gossip off: there are no region gateways to
//! de-duplicate).

use std::io::IsTerminal;
use tracing_subscriber::EnvFilter;

/// What is logged when `RUST_LOG` is not set.
const DEFAULT_FILTER: &str = "info,zenoh=warn,zenoh::net::routing::hat::peer=error";

/// Installs the global subscriber once; later calls are ignored.
pub fn init(process: &str, json: bool) {
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(DEFAULT_FILTER));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false);
    let installed = if json {
        builder.json().with_current_span(true).try_init()
    } else {
        builder.compact().try_init()
    };
    if installed.is_ok() {
        iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
        tracing::debug!(process, "logging started");
    }
}
