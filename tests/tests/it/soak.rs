//! The soak: the realtime hexagon under many random faults — kill -9 of vehicles (restarted
//! by policy), SIGSTOP/SIGCONT of vehicles for 0.1-3 s of wall time, kills of the coordinator
//! (restarted by policy) — and at the end: the run finished; no row is non-finite; no
//! vehicle moved faster than the fleet's own start-up made it; no row was lost before a
//! death; every row re-integrates from the one before it (within each vehicle's segments);
//! no process and no `/dev/shm` entry is left; and `shoal replay` reproduces its CSV files byte
//! for byte. The suite runs 12 faults; the full soak:
//!
//! `SHOAL_SOAK_FAULTS=100 cargo test --profile release-test -p shoal-tests --test it -- soak:: --ignored --nocapture`
//!
//! (`SHOAL_SOAK_SEED` picks another draw of faults; the figures are printed.)

use serde_json::Value;
use shoal_tests::*;
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(600);
/// Simulated seconds per wall second.
const TIME_SCALE: f64 = 10.0;
const DURATION_S: f64 = 200.0;

/// A seeded draw (64-bit LCG, the high bits): the same seed, the same faults.
struct Draw(u64);

impl Draw {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `count` fault specifications between 10 s and 198 s: about 45 % vehicle freezes of
/// 1-30 s simulated (0.1-3 s wall; most short), 45 % vehicle kills, 10 % coordinator kills;
/// no target is hit again while it is still down or frozen, and the coordinator's kills are
/// 15 s apart. At each time slot a few draws look for a free target.
fn draw_faults(count: usize, seed: u64) -> Vec<String> {
    let mut draw = Draw(seed);
    let mut busy_until = [0.0f64; 7]; // index 0: the coordinator
    let mut specs = Vec::new();
    let step = 185.0 / count as f64;
    let mut t: f64 = 10.0;
    while specs.len() < count && t < 198.0 {
        let t_r = (t * 100.0).round() / 100.0;
        for _ in 0..50 {
            let kind = draw.next();
            let who = if kind < 0.1 {
                0
            } else {
                1 + (draw.next() * 6.0) as usize % 6
            };
            if busy_until[who] > t_r {
                continue;
            }
            if who == 0 {
                specs.push(format!("kill:coordinator@{t_r}"));
                busy_until[0] = t_r + 15.0;
            } else if kind < 0.55 {
                let u = draw.next();
                let len = ((1.0 + 29.0 * u * u) * 100.0).round() / 100.0;
                let end = ((t_r + len).min(DURATION_S - 1.0) * 100.0).round() / 100.0;
                specs.push(format!("stop:{who}@{t_r}-{end}"));
                busy_until[who] = end + 2.0;
            } else {
                specs.push(format!("kill:{who}@{t_r}"));
                busy_until[who] = t_r + 3.0;
            }
            break;
        }
        t += step;
    }
    specs
}

fn count(ev: &[Value], kind: &str) -> usize {
    ev.iter().filter(|e| e["kind"] == kind).count()
}

fn soak(faults: usize, seed: u64) {
    let _heavy = heavy();
    let dir = TempDir::new("soak");
    let specs = draw_faults(faults, seed);
    assert_eq!(
        specs.len(),
        faults,
        "the draw placed every fault: {specs:?}"
    );
    // The scale: the fleet's own start-up transient, fault-free, in one process.
    let free = fault_free_hexagon(dir.path());
    let out = dir.join("out");
    let mut args: Vec<String> = [
        "run",
        "scenarios/hexagon.toml",
        "--out",
        out.to_str().unwrap(),
        "--mode",
        "realtime",
        "--time-scale",
        &TIME_SCALE.to_string(),
        "--quiet",
        "--no-plots",
        "--restart-vehicles",
        "on-failure",
        "--restart-coordinator",
        "on-failure",
        "--max-restarts",
        "1000",
        "--restart-backoff-ms",
        "50",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for s in &specs {
        args.extend(["--fault".to_owned(), s.clone()]);
    }
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let run = shoal(&refs, DEADLINE);
    run.assert_success();
    let ev = events(&out);
    let rows = trajectory_rows(&out.join("trajectory.csv"));
    // No NaN or non-finite row.
    let bad = rows
        .iter()
        .filter(|r| {
            ![r.x_m, r.y_m, r.psi_rad, r.u_mps, r.v_mps, r.r_radps]
                .iter()
                .chain([r.surge_force_n, r.yaw_moment_nm].iter())
                .all(|x| x.is_finite())
        })
        .count();
    assert_eq!(bad, 0, "non-finite rows");
    // Each vehicle's times only grow.
    let mut last_t = [f64::NEG_INFINITY; 6];
    for r in &rows {
        let i = r.vehicle_id as usize - 1;
        assert!(
            r.t_s > last_t[i],
            "vehicle {} logged t = {} twice or back",
            i + 1,
            r.t_s
        );
        last_t[i] = r.t_s;
    }
    // No row lost before a death: each killed vehicle's rows reach the kill — at the time it
    // was made (wall time since t0 at the time scale: a fault falls due when the coordinator
    // reports its time, later than planned while the coordinator itself is down).
    let mut kills = 0;
    for e in ev
        .iter()
        .filter(|e| e["kind"] == "fault_injected" && e["action"] == "kill")
    {
        let Some(id) = e["process"]
            .as_str()
            .and_then(|p| p.strip_prefix("vehicle "))
            .and_then(|id| id.parse::<u32>().ok())
        else {
            continue;
        };
        let t_k = e["wall_s"].as_f64().unwrap() * TIME_SCALE;
        // A process killed within a second of its start may not have logged a row yet.
        let started = ev
            .iter()
            .filter(|r| r["kind"] == "restarted" && r["process"] == e["process"])
            .map(|r| r["wall_s"].as_f64().unwrap() * TIME_SCALE)
            .filter(|&t| t <= t_k)
            .fold(f64::NEG_INFINITY, f64::max);
        if t_k - started < 1.0 {
            continue;
        }
        // Frozen at the kill (or thawed just before it, with no time to replay), its rows
        // reach its freeze.
        let last_of = |action: &str| {
            ev.iter()
                .filter(|r| {
                    r["kind"] == "fault_injected"
                        && r["action"] == action
                        && r["process"] == e["process"]
                })
                .map(|r| r["wall_s"].as_f64().unwrap() * TIME_SCALE)
                .filter(|&t| t <= t_k)
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let (stopped, continued) = (last_of("stop"), last_of("continue"));
        let reach = if stopped > continued || t_k - continued < 1.0 {
            stopped.min(t_k)
        } else {
            t_k
        };
        let near = rows
            .iter()
            .any(|r| r.vehicle_id == id && r.t_s <= reach + 0.5 && r.t_s >= reach - 1.0);
        assert!(
            near,
            "vehicle {id}: no row near t = {reach} (killed at t = {t_k})"
        );
        kills += 1;
    }
    // Every row re-integrates from the one before it.
    let (worst, pairs) = reintegration_error(&out);
    assert!(worst < 1e-9, "a row misses the next by {worst:e}");
    assert!(
        pairs > rows.len() / 2,
        "{pairs} consecutive pairs of {} rows",
        rows.len()
    );
    // No runaway: the peak speed |(u, v)| within the start-up's (surge and sway apart are
    // reported: a vehicle restarted far from its heading turns hard, and sways as it does).
    let peak = |rows: &[TrajectoryRow]| {
        rows.iter().fold((0.0f64, 0.0f64, 0.0f64), |(s, u, v), r| {
            (
                s.max(r.u_mps.hypot(r.v_mps)),
                u.max(r.u_mps.abs()),
                v.max(r.v_mps.abs()),
            )
        })
    };
    let (s0, u0, v0) = peak(&trajectory_rows(&free.join("trajectory.csv")));
    let (s, u, v) = peak(&rows);
    // Nothing left behind.
    let pid = summary(&out)["launcher_pid"].as_i64().unwrap() as i32;
    let leftovers = ipc_leftovers_of(pid);
    let orphans = processes_mentioning(out.to_str().unwrap());
    let latency = ev
        .iter()
        .filter(|e| e["kind"] == "fault_detected")
        .filter_map(|e| e["detection_latency_ms"].as_f64())
        .fold(0.0f64, f64::max);
    eprintln!(
        "soak: {} faults (seed {seed:#x}) in {:.1} s wall: {} injected, {} skipped, {} detected \
         (max latency {latency:.1} ms), {} rejoined, {} restarted, {} safe-mode changes, \
         {kills} vehicle kills checked; {} rows, {pairs} re-integrated (worst {worst:.1e}); \
         peak speed {s:.2} m/s (surge {u:.2}, sway {v:.2}) against the start-up's {s0:.2} \
         ({u0:.2}, {v0:.2}); \
         {} /dev/shm leftovers, {} orphans",
        specs.len(),
        run.elapsed.as_secs_f64(),
        count(&ev, "fault_injected"),
        count(&ev, "fault_skipped"),
        count(&ev, "fault_detected"),
        count(&ev, "rejoined"),
        count(&ev, "restarted"),
        count(&ev, "safe_mode"),
        rows.len(),
        leftovers.len(),
        orphans.len(),
    );
    assert!(
        s <= 1.03 * s0,
        "peak speed {s} m/s beyond the start-up's {s0} (surge {u} / {u0}, sway {v} / {v0})"
    );
    assert!(leftovers.is_empty(), "{leftovers:?}");
    assert!(orphans.is_empty(), "{orphans:?}");
    // Whatever the faults and the scheduler did, the run replays to its exact bytes.
    assert_replays_exactly(&out);
}

fn seed() -> u64 {
    std::env::var("SHOAL_SOAK_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x50a6)
}

#[test]
fn a_realtime_hexagon_under_12_random_faults_holds_every_promise() {
    soak(12, seed());
}

#[test]
#[ignore = "the full soak (about 25 s): SHOAL_SOAK_FAULTS=100 ... -- --ignored"]
fn a_realtime_hexagon_under_100_random_faults_holds_every_promise() {
    let faults = std::env::var("SHOAL_SOAK_FAULTS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100);
    soak(faults, seed());
}
