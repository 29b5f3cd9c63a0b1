//! The link's floor of a fleet across hosts: a plain Zenoh ping-pong of 80 bytes between two
//! processes (`pong` echoes, `ping` times `rounds` round trips), over the same session
//! set-up as the bridges'. `shoal bench` sets the cross-host tick beside it.

#[cfg(feature = "zenoh")]
use anyhow::{bail, Result};
#[cfg(feature = "zenoh")]
use std::time::Duration;

/// A ping-pong's figures (the result line of `zenoh-ping`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct PingPong {
    /// Round trips measured.
    pub rounds: u64,
    /// Round trip p50, us.
    pub p50_us: f64,
    /// p99, us.
    pub p99_us: f64,
}

/// The echoing end: echoes every ping, listening on `endpoint`.
#[cfg(feature = "zenoh")]
pub fn pong(endpoint: &str) -> Result<()> {
    use zenoh::Wait;
    let session = crate::link::open(Some(endpoint), None, None)?;
    let publisher = session
        .declare_publisher("shoal/bench/pong")
        .express(true)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let sub = session
        .declare_subscriber("shoal/bench/ping")
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut started = false;
    loop {
        let idle = Duration::from_secs(if started { 5 } else { 120 });
        match sub.recv_timeout(idle) {
            Ok(Some(s)) => {
                started = true;
                publisher
                    .put(s.payload().clone())
                    .wait()
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
            }
            _ => return Ok(()),
        }
    }
}

/// The timing end: `rounds` round trips of 80 bytes to the pong at `endpoint`
/// (after a tenth as many unmeasured ones).
#[cfg(feature = "zenoh")]
pub fn ping(endpoint: &str, rounds: u64) -> Result<PingPong> {
    use zenoh::Wait;
    let session = crate::link::open(None, Some((endpoint, Duration::from_secs(60))), None)?;
    let publisher = session
        .declare_publisher("shoal/bench/ping")
        .express(true)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let sub = session
        .declare_subscriber("shoal/bench/pong")
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let warm = rounds / 10;
    let mut rtt_ns: Vec<u64> = Vec::with_capacity(rounds as usize);
    let mut buf = [0u8; 80];
    let mut seq: u64 = 0;
    while seq < warm + rounds {
        buf[..8].copy_from_slice(&seq.to_le_bytes());
        let t = std::time::Instant::now();
        publisher
            .put(buf.to_vec())
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        loop {
            match sub.recv_timeout(Duration::from_millis(500)) {
                Ok(Some(s)) if s.payload().to_bytes().get(..8) == Some(&buf[..8]) => break,
                Ok(Some(_)) => {}
                // Not up yet (the first pings), or one lost: ask again.
                Ok(None) => publisher
                    .put(buf.to_vec())
                    .wait()
                    .map_err(|e| anyhow::anyhow!("{e}"))?,
                Err(e) => bail!("the pong went away: {e}"),
            }
        }
        if seq >= warm {
            rtt_ns.push(t.elapsed().as_nanos() as u64);
        }
        seq += 1;
    }
    rtt_ns.sort_unstable();
    let at = |q: f64| rtt_ns[((rtt_ns.len() - 1) as f64 * q) as usize] as f64 / 1e3;
    Ok(PingPong {
        rounds,
        p50_us: at(0.5),
        p99_us: at(0.99),
    })
}
