//! A WAN-like link between the two hosts of a test, where `tc netem` cannot be had (this
//! machine's kernel has no `sch_netem`: `tc qdisc add ... netem` answers "Specified qdisc kind
//! is unknown"): a UDP relay on host A that holds each datagram a fixed time in each direction
//! and drops a seeded pseudo-random share of them. Zenoh's QUIC link runs over UDP, so between
//! the hosts it meets delay and loss as on a real long link, and its own loss recovery re-sends
//! what was dropped.
//!
//! The relay serves one client (host B's session) and forwards to one target (host A's QUIC
//! listener). Its sockets are made in host A's network namespace (a thread moves into it
//! first: a socket stays in the namespace it was made in); four threads move the datagrams.

use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What the link does to each datagram.
#[derive(Debug, Clone, Copy)]
pub struct WanSpec {
    /// Delay in each direction.
    pub one_way: Duration,
    /// Share of datagrams dropped in each direction, 0..1.
    pub loss: f64,
    /// Seed of the drops.
    pub seed: u64,
}

/// Datagrams forwarded and dropped, both directions.
#[derive(Debug, Default)]
pub struct WanCounters {
    /// Datagrams delivered.
    pub forwarded: AtomicU64,
    /// Datagrams dropped.
    pub dropped: AtomicU64,
}

/// The running relay; dropping it stops its threads.
pub struct WanRelay {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    /// What it did.
    pub counters: Arc<WanCounters>,
}

impl Drop for WanRelay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// splitmix64: a small seeded generator, enough to pick datagrams to drop.
struct Drops(u64, f64);

impl Drops {
    fn drop_next(&mut self) -> bool {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        ((z >> 11) as f64 / (1u64 << 53) as f64) < self.1
    }
}

/// How long a thread blocks before it looks at the stop flag.
const IDLE: Duration = Duration::from_millis(50);

impl WanRelay {
    /// Listens on `listen` and relays to `target` as `spec` says; in network namespace
    /// `netns` (an `ip netns` name) if given, else in this process's.
    pub fn start(
        netns: Option<&str>,
        listen: SocketAddr,
        target: SocketAddr,
        spec: WanSpec,
    ) -> std::io::Result<Self> {
        let netns = netns.map(|n| format!("/run/netns/{n}"));
        let (client, upstream) = std::thread::spawn(move || -> std::io::Result<_> {
            if let Some(path) = netns {
                let fd = std::fs::File::open(&path)?;
                shoal_ipc::process::enter_network_namespace(&fd)?;
            }
            let client = UdpSocket::bind(listen)?;
            let upstream = UdpSocket::bind(SocketAddr::new(target.ip(), 0))?;
            upstream.connect(target)?;
            Ok((client, upstream))
        })
        .join()
        .map_err(|_| std::io::Error::other("the relay's set-up thread panicked"))??;
        client.set_read_timeout(Some(IDLE))?;
        upstream.set_read_timeout(Some(IDLE))?;
        let (client, upstream) = (Arc::new(client), Arc::new(upstream));
        let peer: Arc<Mutex<Option<SocketAddr>>> = Arc::default();
        let stop = Arc::new(AtomicBool::new(false));
        let counters = Arc::new(WanCounters::default());
        let mut threads = Vec::new();
        // One direction: a receiving thread stamps each datagram it keeps with its due time,
        // a sending thread sends it then (one delay: the order is kept).
        let mut direction = |from_client: bool, seed: u64| {
            let (tx, rx) = mpsc::channel::<(Instant, Vec<u8>)>();
            let (client_r, upstream_r, peer_r) = (client.clone(), upstream.clone(), peer.clone());
            let (stop_r, counters_r) = (stop.clone(), counters.clone());
            threads.push(std::thread::spawn(move || {
                let mut drops = Drops(seed, spec.loss);
                let mut buf = vec![0u8; 65_536];
                while !stop_r.load(Ordering::Relaxed) {
                    let got = if from_client {
                        client_r.recv_from(&mut buf).map(|(n, from)| {
                            if let Ok(mut p) = peer_r.lock() {
                                *p = Some(from);
                            }
                            n
                        })
                    } else {
                        upstream_r.recv(&mut buf)
                    };
                    let n = match got {
                        Ok(n) => n,
                        Err(e)
                            if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) =>
                        {
                            continue
                        }
                        // The target not listening (yet): ICMP port unreachable, try on.
                        Err(_) => continue,
                    };
                    if drops.drop_next() {
                        counters_r.dropped.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    if tx
                        .send((Instant::now() + spec.one_way, buf[..n].to_vec()))
                        .is_err()
                    {
                        return;
                    }
                }
            }));
            let (client_s, upstream_s, peer_s) = (client.clone(), upstream.clone(), peer.clone());
            let (stop_s, counters_s) = (stop.clone(), counters.clone());
            threads.push(std::thread::spawn(move || {
                while !stop_s.load(Ordering::Relaxed) {
                    let Ok((due, bytes)) = rx.recv_timeout(IDLE) else {
                        continue;
                    };
                    std::thread::sleep(due.saturating_duration_since(Instant::now()));
                    let sent = if from_client {
                        upstream_s.send(&bytes).map(|_| ())
                    } else {
                        match peer_s.lock().ok().and_then(|p| *p) {
                            Some(to) => client_s.send_to(&bytes, to).map(|_| ()),
                            None => Ok(()),
                        }
                    };
                    if sent.is_ok() {
                        counters_s.forwarded.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }));
        };
        direction(true, spec.seed);
        direction(false, spec.seed ^ 0x5555_5555_5555_5555);
        Ok(Self {
            stop,
            threads,
            counters,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drops_take_about_their_share_and_follow_the_seed() {
        let count = |seed| {
            let mut d = Drops(seed, 0.02);
            (0..100_000).filter(|_| d.drop_next()).count()
        };
        let n = count(7);
        assert!((1_800..2_200).contains(&n), "{n} of 100000 dropped at 2 %");
        assert_eq!(n, count(7));
        assert_ne!(n, count(8));
    }

    #[test]
    fn datagrams_arrive_after_the_delay_and_answers_come_back() {
        let target = UdpSocket::bind("127.0.0.1:0").unwrap();
        let spec = WanSpec {
            one_way: Duration::from_millis(20),
            loss: 0.0,
            seed: 1,
        };
        let listen: SocketAddr = "127.0.0.1:0".parse().unwrap();
        // Port 0 cannot be told to a client: bind a free port first.
        let free = UdpSocket::bind(listen).unwrap().local_addr().unwrap();
        let relay = WanRelay::start(None, free, target.local_addr().unwrap(), spec).unwrap();
        let client = UdpSocket::bind("127.0.0.1:0").unwrap();
        let sent = Instant::now();
        client.send_to(b"ping", free).unwrap();
        let mut buf = [0u8; 16];
        target
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let (n, from) = target.recv_from(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"ping");
        assert!(sent.elapsed() >= spec.one_way);
        target.send_to(b"pong", from).unwrap();
        client
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let (n, _) = client.recv_from(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"pong");
        assert!(sent.elapsed() >= 2 * spec.one_way);
        // The relay counts a datagram after its send returns, which may be after the client
        // has read it: its threads are joined (the relay dropped) before the count is read.
        let counters = relay.counters.clone();
        drop(relay);
        assert_eq!(counters.forwarded.load(Ordering::Relaxed), 2);
    }
}
