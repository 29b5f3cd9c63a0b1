//! Two hosts on one machine, for the tests and the benchmark of a fleet across hosts: two
//! network namespaces joined by a veth pair (traffic only between the two), each process
//! started in them also in a mount namespace of its own with a private `/dev/shm` (no shared
//! memory can leak across); where namespaces cannot be made (no privilege), loopback TCP with
//! each launcher in its own iceoryx2 namespace, which [`TwoHosts::describe`] says (and which
//! `SHOAL_TWO_HOSTS=loopback` asks for, to try that path where namespaces work).

use crate::programs::ProgramPath;
use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};

/// The address of host A on the veth pair (host B is `.2`).
const ADDR_A: &str = "10.77.0.1";
const ADDR_B: &str = "10.77.0.2";

/// Two hosts: namespaces, or loopback.
#[derive(Debug)]
pub enum TwoHosts {
    /// Two network namespaces joined by a veth pair.
    Namespaces {
        /// Host A's network namespace (`ip netns` name).
        a: String,
        /// Host B's.
        b: String,
        /// The veth end in A.
        veth_a: String,
    },
    /// One network, loopback TCP.
    Loopback {
        /// Why not namespaces.
        why: String,
        /// A port of this pair's own.
        port: u16,
    },
}

/// Runs `ip ARGS`; the error is its stderr.
fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

impl TwoHosts {
    /// Two namespaces named after `tag` and this process, or loopback if they cannot be made.
    pub fn new(tag: &str) -> Self {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let k = COUNTER.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let (a, b) = (
            format!("shl-{tag}-{pid}-{k}-a"),
            format!("shl-{tag}-{pid}-{k}-b"),
        );
        // Interface names have 15 bytes at most.
        let veth_a = format!("sa{:x}{k:x}", pid % 0xfffff);
        let veth_b = format!("sb{:x}{k:x}", pid % 0xfffff);
        let made = (|| {
            if std::env::var("SHOAL_TWO_HOSTS").as_deref() == Ok("loopback") {
                return Err("SHOAL_TWO_HOSTS=loopback".to_owned());
            }
            ip(&["netns", "add", &a])?;
            ip(&["netns", "add", &b])?;
            ip(&[
                "link", "add", &veth_a, "netns", &a, "type", "veth", "peer", "name", &veth_b,
                "netns", &b,
            ])?;
            ip(&[
                "-n",
                &a,
                "addr",
                "add",
                &format!("{ADDR_A}/24"),
                "dev",
                &veth_a,
            ])?;
            ip(&[
                "-n",
                &b,
                "addr",
                "add",
                &format!("{ADDR_B}/24"),
                "dev",
                &veth_b,
            ])?;
            for (ns, dev) in [(&a, &veth_a), (&b, &veth_b)] {
                ip(&["-n", ns, "link", "set", dev, "up"])?;
                ip(&["-n", ns, "link", "set", "lo", "up"])?;
            }
            Ok::<(), String>(())
        })();
        match made {
            Ok(()) => TwoHosts::Namespaces { a, b, veth_a },
            Err(why) => {
                let _ = ip(&["netns", "del", &a]);
                let _ = ip(&["netns", "del", &b]);
                TwoHosts::Loopback {
                    why,
                    port: 20_000 + ((pid % 2_000) * 8 + k % 8) as u16,
                }
            }
        }
    }

    /// What the two hosts are, for a test's or a benchmark's output.
    pub fn describe(&self) -> String {
        match self {
            TwoHosts::Namespaces { a, b, .. } => format!(
                "two network namespaces ({a}, {b}) joined by a veth pair, each process with a private /dev/shm"
            ),
            TwoHosts::Loopback { why, .. } => format!(
                "no network namespaces here ({why}): two iceoryx2 namespaces over loopback TCP instead"
            ),
        }
    }

    /// True for the namespaces (a link can be cut).
    pub fn is_namespaces(&self) -> bool {
        matches!(self, TwoHosts::Namespaces { .. })
    }

    /// Host A's TCP endpoint (the coordinator's host listens there).
    pub fn endpoint(&self) -> String {
        self.endpoint_on("tcp")
    }

    /// Host A's endpoint over the Zenoh link `proto` (`tcp`, `quic`).
    pub fn endpoint_on(&self, proto: &str) -> String {
        let port = match self {
            TwoHosts::Namespaces { .. } => 7447,
            TwoHosts::Loopback { port, .. } => *port,
        };
        format!("{proto}/{}:{port}", self.address_a())
    }

    /// Host A's IP address as host B reaches it (what a certificate for A names).
    pub fn address_a(&self) -> &'static str {
        match self {
            TwoHosts::Namespaces { .. } => ADDR_A,
            TwoHosts::Loopback { .. } => "127.0.0.1",
        }
    }

    fn command_in(ns: Option<&str>, program: &ProgramPath) -> Command {
        match ns {
            None => program.command(),
            Some(ns) => {
                // `ip netns exec` and `unshare` exec in place, and bash's `exec -a` keeps the
                // program's name as its `argv[0]` (what the one `shoal` executable dispatches
                // on): the process is `program` itself.
                let mut c = Command::new("ip");
                c.args([
                    "netns",
                    "exec",
                    ns,
                    "unshare",
                    "--mount",
                    "--propagation",
                    "private",
                ])
                .args([
                    "bash",
                    "-c",
                    "mount -t tmpfs -o mode=1777 shoal-shm /dev/shm && exec -a \"$0\" \"$@\"",
                    program.program.name(),
                ])
                .arg(&program.path);
                c
            }
        }
    }

    /// `program` to be started on host A (add its arguments).
    pub fn on_a(&self, program: &ProgramPath) -> Command {
        match self {
            TwoHosts::Namespaces { a, .. } => Self::command_in(Some(a), program),
            TwoHosts::Loopback { .. } => Self::command_in(None, program),
        }
    }

    /// `program` to be started on host B.
    pub fn on_b(&self, program: &ProgramPath) -> Command {
        match self {
            TwoHosts::Namespaces { b, .. } => Self::command_in(Some(b), program),
            TwoHosts::Loopback { .. } => Self::command_in(None, program),
        }
    }

    /// Cuts the link (host A's end down); namespaces only.
    pub fn cut(&self) -> Result<(), String> {
        match self {
            TwoHosts::Namespaces { a, veth_a, .. } => ip(&["-n", a, "link", "set", veth_a, "down"]),
            TwoHosts::Loopback { .. } => Err("loopback cannot be cut".into()),
        }
    }

    /// Restores a cut link.
    pub fn restore(&self) -> Result<(), String> {
        match self {
            TwoHosts::Namespaces { a, veth_a, .. } => ip(&["-n", a, "link", "set", veth_a, "up"]),
            TwoHosts::Loopback { .. } => Err("loopback cannot be cut".into()),
        }
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        // Deleting a namespace deletes its veth end, and with it the pair.
        if let TwoHosts::Namespaces { a, b, .. } = self {
            let _ = ip(&["netns", "del", a]);
            let _ = ip(&["netns", "del", b]);
        }
    }
}
