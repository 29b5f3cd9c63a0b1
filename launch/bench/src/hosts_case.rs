//! The cross-host cases of `shoal bench` (issue "Across machines"): the lockstep N = 6 bench
//! fleet with vehicles 4-6 on a second host (two network namespaces joined by a veth pair,
//! [`shoal_base::hosts::TwoHosts`]), beside the same fleet all local and the bridge alone (a run and
//! a join on one host, relaying to each other over loopback TCP); and the link's floor, a plain
//! Zenoh ping-pong of 80 bytes between two processes (`shoal-bench-child` zenoh-ping /
//! `zenoh-pong`) over the veth pair, loopback TCP and a Unix socket. Each case runs once per
//! round, round after round; the median round is reported. The target: the cross-host tick's
//! p50 within 1.3x of the round trip over the same link, measured in the same run.

use crate::options::{BenchChildArgs, BenchChildRole};
use anyhow::{bail, Context, Result};
use serde::Serialize;
use shoal_base::children::{ChildSet, Spawn};
use shoal_base::hosts::TwoHosts;
use shoal_base::programs::{Program, ProgramPath, Programs};
use shoal_bridge::ping_pong::PingPong;
use shoal_ipc::process::Signal;
use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

/// The fleet of the cases, and the vehicles on the second host.
const N: usize = 6;
const REMOTE: &str = "4,5,6";
/// Round trips of a floor measurement (after as many warm-up ones as a tenth of them).
const FLOOR_ROUNDS: u64 = 20_000;
/// The target: cross-host tick p50 over the link's round trip p50.
pub const TARGET_RATIO: f64 = 1.3;
/// The floor over the veth pair with both processes on one CPU.
const ONE_CPU_FLOOR: &str = "tcp over veth, both on one CPU";

/// One lockstep case's median round.
#[derive(Debug, Clone, Serialize)]
pub struct HostCase {
    /// `local`, `bridge to itself`, `two hosts`.
    pub name: String,
    /// Whole ticks per second.
    pub ticks_per_s: f64,
    /// The coordinator's tick (commands out to every state in), us.
    pub tick_p50_us: f64,
    /// Its 99th percentile, us.
    pub tick_p99_us: f64,
    /// Every round's tick p50, us.
    pub round_p50_us: Vec<f64>,
}

/// One floor: a Zenoh round trip of 80 bytes.
#[derive(Debug, Clone, Serialize)]
pub struct Floor {
    /// `tcp over veth`, `tcp loopback`, `unix socket`.
    pub link: String,
    /// Round trip, us.
    pub p50_us: f64,
    /// Its 99th percentile, us.
    pub p99_us: f64,
}

/// What the cross-host cases measured.
#[derive(Debug, Clone, Serialize)]
pub struct HostsBench {
    /// What the two hosts were.
    pub hosts: String,
    /// Steps of each run.
    pub steps: u64,
    /// Rounds.
    pub rounds: u32,
    /// The lockstep cases.
    pub cases: Vec<HostCase>,
    /// The floors.
    pub floors: Vec<Floor>,
}

/// Runs `cmd` (with its log at `log`) and the others together, waits for all of them.
fn run_together(cmds: Vec<(Command, &Path)>, timeout: Duration) -> Result<ChildSet> {
    let mut set = ChildSet::new();
    for (cmd, log) in cmds {
        let mut how = Spawn::new("bench case", log);
        how.soft_stop = Some(Signal::TERM);
        how.death_signal = Signal::TERM;
        how.stdout_lines = true;
        set.spawn(cmd, how)?;
    }
    Ok(set).and_then(|mut set| {
        set.wait_all(timeout)?;
        Ok(set)
    })
}

fn exe(program: Program) -> Result<ProgramPath> {
    Programs::this_executable().path(program)
}

/// One lockstep run of the bench fleet: all local (`hosts` None), or with vehicles 4-6 joined
/// from host B (host A runs the coordinator's side).
fn lockstep_run(
    dir: &Path,
    scenario: &Path,
    hosts: Option<(&TwoHosts, bool)>,
    tag: &str,
) -> Result<(f64, f64, f64)> {
    let out_a = dir.join(format!("{tag}-a"));
    let out_b = dir.join(format!("{tag}-b"));
    let exe = exe(Program::Shoal)?;
    let (log_a, log_b) = (
        dir.join(format!("{tag}-a.log")),
        dir.join(format!("{tag}-b.log")),
    );
    let mut cmds = Vec::new();
    let mut run = match hosts {
        Some((h, true)) => h.on_a(&exe),
        _ => exe.command(),
    };
    run.arg("run").arg(scenario).arg("--out").arg(&out_a).args([
        "--quiet",
        "--no-plots",
        "--force",
        "--mode",
        "lockstep",
    ]);
    let run_id = format!("bench-{}-{tag}", std::process::id());
    let endpoint = match hosts {
        Some((h, true)) => h.endpoint(),
        _ => format!("tcp/127.0.0.1:{}", 21_000 + std::process::id() % 10_000),
    };
    if hosts.is_some() {
        run.args([
            "--zenoh-listen",
            &endpoint,
            "--remote",
            REMOTE,
            "--run-id",
            &run_id,
        ]);
    }
    cmds.push((run, log_a.as_path()));
    if let Some((h, namespaces)) = hosts {
        let mut join = if namespaces {
            h.on_b(&exe)
        } else {
            exe.command()
        };
        join.arg("join")
            .arg(scenario)
            .arg("--out")
            .arg(&out_b)
            .args([
                "--force",
                "--zenoh-connect",
                &endpoint,
                "--vehicles",
                REMOTE,
            ])
            .args(["--run-id", &run_id]);
        cmds.push((join, log_b.as_path()));
    }
    run_together(cmds, Duration::from_secs(300))
        .with_context(|| format!("the {tag} case (logs: {})", log_a.display()))?;
    let summary = shoal_records::summary::Summary::read(&out_a.join("summary.json"))?;
    if summary.status != shoal_records::summary::Status::Ok {
        bail!("{tag}: {}", summary.error.unwrap_or_default());
    }
    let c = summary
        .coordinator_stats()
        .context("summary.json: no coordinator stats")?;
    if c.ticks < 2 || c.tick_span_s <= 0.0 {
        bail!("{tag}: the coordinator reports no whole ticks");
    }
    let rate = (c.ticks - 1) as f64 / c.tick_span_s;
    let _ = std::fs::remove_dir_all(&out_a);
    let _ = std::fs::remove_dir_all(&out_b);
    Ok((rate, c.tick_us.p50, c.tick_us.p99))
}

/// One floor: pong listening on `endpoint` (on host A), ping connecting (on host B); both on
/// CPU `cpu` if given (else where the scheduler puts them).
fn floor(
    dir: &Path,
    hosts: Option<&TwoHosts>,
    endpoint: &str,
    cpu: Option<usize>,
    quick: bool,
) -> Result<PingPong> {
    let exe = exe(Program::BenchChild)?;
    let rounds = if quick { 2_000 } else { FLOOR_ROUNDS };
    let args = |role: BenchChildRole| -> Result<String> {
        let mut a = BenchChildArgs::new(role, 1, rounds);
        a.endpoint = Some(endpoint.to_owned());
        a.cpu = cpu;
        serde_json::to_string(&a).context("encoding a bench child's arguments")
    };
    let mut pong = hosts.map_or_else(|| exe.command(), |h| h.on_a(&exe));
    pong.env("RUST_LOG", "warn")
        .arg(args(BenchChildRole::ZenohPong)?);
    let mut ping = hosts.map_or_else(|| exe.command(), |h| h.on_b(&exe));
    ping.env("RUST_LOG", "warn")
        .arg(args(BenchChildRole::ZenohPing)?);
    let (log_pong, log_ping) = (dir.join("pong.log"), dir.join("ping.log"));
    let mut set = ChildSet::new();
    for (cmd, log) in [(pong, &log_pong), (ping, &log_ping)] {
        let mut how = Spawn::new("zenoh floor", log);
        how.soft_stop = Some(Signal::TERM);
        how.death_signal = Signal::TERM;
        how.stdout_lines = true;
        set.spawn(cmd, how)?;
    }
    let line = set.expect_line(1, "result", Duration::from_secs(120))?;
    let r: PingPong = serde_json::from_str(line.trim_start_matches("result").trim())
        .context("the ping's result line")?;
    set.reap_all(Duration::from_secs(5));
    Ok(r)
}

/// Runs the cross-host cases in `dir`.
pub fn measure(dir: &Path, quick: bool, rounds: u32) -> Result<HostsBench> {
    if cfg!(not(feature = "zenoh")) {
        bail!(shoal_bridge::handshake::without_zenoh(
            "the cross-host cases"
        ));
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let steps = if quick { 2_000 } else { 20_000 };
    let scenario = dir.join("bench-n6.toml");
    crate::iox::write_scenario(&scenario, N, steps, 1)?;
    let hosts = TwoHosts::new("bench");
    let ns = hosts.is_namespaces();
    let names = ["local", "bridge to itself", "two hosts"];
    let mut per_round: Vec<Vec<(f64, f64, f64)>> = vec![Vec::new(); names.len()];
    for round in 0..rounds {
        for (i, name) in names.iter().enumerate() {
            let which = match i {
                0 => None,
                1 => Some((&hosts, false)),
                _ => Some((&hosts, ns)),
            };
            let tag = format!("{}-{round}", name.replace(' ', "-"));
            per_round[i].push(lockstep_run(dir, &scenario, which, &tag)?);
        }
    }
    let cases = names
        .iter()
        .zip(per_round)
        .map(|(name, mut runs)| {
            let round_p50_us = runs.iter().map(|r| r.1).collect();
            runs.sort_by(|a, b| a.1.total_cmp(&b.1));
            let (ticks_per_s, tick_p50_us, tick_p99_us) = runs[runs.len() / 2];
            HostCase {
                name: (*name).into(),
                ticks_per_s,
                tick_p50_us,
                tick_p99_us,
                round_p50_us,
            }
        })
        .collect();
    let mut floors = Vec::new();
    let sock = dir.join("zenoh-floor.sock");
    // The plain ping-pong (the floor: placed by the scheduler), and the same over the
    // veth pair placed as `--pin auto` places a lockstep fleet here when it chooses one CPU.
    let one_cpu = shoal_base::placement::Pin::OneCpu.cpu_for(0);
    // The veth pair's floors need the namespaces; the loopback ones run on this host.
    let mut links: Vec<(&str, Option<&TwoHosts>, String, Option<usize>)> = Vec::new();
    if ns {
        links.push(("tcp over veth", Some(&hosts), hosts.endpoint(), None));
        links.push((ONE_CPU_FLOOR, Some(&hosts), hosts.endpoint(), one_cpu));
    }
    links.push((
        "tcp loopback",
        None,
        format!("tcp/127.0.0.1:{}", 22_000 + std::process::id() % 10_000),
        None,
    ));
    links.push((
        "unix socket",
        None,
        format!("unixsock-stream/{}", sock.display()),
        None,
    ));
    for (link, on, ep, cpu) in links {
        let r = floor(dir, on, &ep, cpu, quick).with_context(|| format!("the {link} floor"))?;
        floors.push(Floor {
            link: link.into(),
            p50_us: r.p50_us,
            p99_us: r.p99_us,
        });
    }
    Ok(HostsBench {
        hosts: hosts.describe(),
        steps,
        rounds,
        cases,
        floors,
    })
}

impl HostsBench {
    fn case(&self, name: &str) -> Option<&HostCase> {
        self.cases.iter().find(|c| c.name == name)
    }

    fn floor(&self, link: &str) -> Option<&Floor> {
        self.floors.iter().find(|f| f.link == link)
    }

    /// The cross-host tick's p50 over the round trip of its link.
    pub fn ratio_to_floor(&self) -> Option<f64> {
        let link = if self.floor("tcp over veth").is_some() {
            "tcp over veth"
        } else {
            "tcp loopback"
        };
        Some(self.case("two hosts")?.tick_p50_us / self.floor(link)?.p50_us)
    }

    /// bench.md's section.
    pub fn markdown(&self) -> String {
        shoal_base::text::text(|s| self.write_markdown(s))
    }

    fn write_markdown(&self, s: &mut String) -> std::fmt::Result {
        writeln!(
            s,
            "\n## Across hosts (Zenoh)\n\nLockstep, N = {N} (the bench fleet), vehicles {REMOTE} on the second host; {} steps, median of {} round(s). Hosts: {}.\n",
            self.steps, self.rounds, self.hosts
        )?;
        s.push_str("| case | ticks/s | tick p50 (us) | tick p99 (us) | p50 of each round (us) |\n|---|---:|---:|---:|---|\n");
        for c in &self.cases {
            writeln!(
                s,
                "| {} | {:.0} | {:.1} | {:.1} | {} |",
                c.name,
                c.ticks_per_s,
                c.tick_p50_us,
                c.tick_p99_us,
                c.round_p50_us
                    .iter()
                    .map(|p| format!("{p:.1}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )?;
        }
        s.push_str("\nThe cases run as `shoal run` and `shoal join` place them (`--pin auto`). The link's floor: a plain Zenoh ping-pong, 80 bytes, two processes, peer to peer, placed by the scheduler (and once on one CPU).\n\n| link | round trip p50 (us) | p99 (us) |\n|---|---:|---:|\n");
        for f in &self.floors {
            writeln!(s, "| {} | {:.1} | {:.1} |", f.link, f.p50_us, f.p99_us)?;
        }
        if let Some(r) = self.ratio_to_floor() {
            writeln!(
                s,
                "\nCross-host tick p50 / link round trip p50: **{r:.2}x** (target <= {TARGET_RATIO}x: {}).",
                if r <= TARGET_RATIO { "met" } else { "not met" }
            )?;
        }
        if let (Some(two), Some(f)) = (self.case("two hosts"), self.floor(ONE_CPU_FLOOR)) {
            writeln!(
                s,
                "Against the ping-pong on one CPU ({:.1} us: no hop waits for an idle CPU to wake, as none does in the tick when `--pin auto` puts the fleet and its bridge on one CPU): **{:.2}x**.",
                f.p50_us,
                two.tick_p50_us / f.p50_us
            )?;
        }
        if let (Some(local), Some(own), Some(two)) = (
            self.case("local"),
            self.case("bridge to itself"),
            self.case("two hosts"),
        ) {
            writeln!(
                s,
                "Where the time goes (p50): the local exchange {:.1} us; the bridge to itself {:.1} us (Zenoh's round trip over loopback: {}); the second host's link adds {:.1} us.",
                local.tick_p50_us,
                own.tick_p50_us,
                self.floor("tcp loopback")
                    .map_or("-".into(), |f| format!("{:.1} us", f.p50_us)),
                two.tick_p50_us - own.tick_p50_us
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn case(name: &str, p50: f64) -> HostCase {
        HostCase {
            name: name.into(),
            ticks_per_s: 1e6 / p50,
            tick_p50_us: p50,
            tick_p99_us: 2.0 * p50,
            round_p50_us: vec![p50],
        }
    }

    fn floor(link: &str, p50: f64) -> Floor {
        Floor {
            link: link.into(),
            p50_us: p50,
            p99_us: 2.0 * p50,
        }
    }

    #[test]
    fn the_section_states_the_ratio_to_the_plain_floor_and_to_the_one_cpu_floor() {
        let b = HostsBench {
            hosts: "two namespaces".into(),
            steps: 100,
            rounds: 1,
            cases: vec![
                case("local", 30.0),
                case("bridge to itself", 250.0),
                case("two hosts", 260.0),
            ],
            floors: vec![
                floor("tcp over veth", 200.0),
                floor(ONE_CPU_FLOOR, 130.0),
                floor("tcp loopback", 190.0),
            ],
        };
        assert_eq!(b.ratio_to_floor(), Some(1.3));
        let md = b.markdown();
        assert!(md.contains("**1.30x** (target <= 1.3x: met)"), "{md}");
        assert!(md.contains("one CPU (130.0 us"), "{md}");
        assert!(md.contains("**2.00x**"), "{md}");
        assert!(md.contains("the second host's link adds 10.0 us"), "{md}");
        let over = HostsBench {
            cases: vec![case("two hosts", 300.0)],
            floors: vec![floor("tcp loopback", 200.0)],
            ..b
        };
        assert!(over
            .markdown()
            .contains("**1.50x** (target <= 1.3x: not met)"));
    }
}
