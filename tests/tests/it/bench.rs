//! `shoal bench --quick` runs every case and writes complete, sane results. No assertion here
//! is about a time or a speed: only presence, ordering and finiteness.

use shoal_tests::{heavy, shoal, TempDir};
use std::time::Duration;

const TRANSPORTS: [&str; 6] = [
    "iceoryx2",
    "uds",
    "futex-floor-pinned",
    "futex-floor-unpinned",
    "futex-floor-split",
    "in-process",
];
const LOCKSTEP_N: [u64; 5] = [1, 3, 6, 16, 64];

fn number(case: &serde_json::Value, field: &str) -> f64 {
    let x = case[field]
        .as_f64()
        .unwrap_or_else(|| panic!("{field} missing or not a number in {case}"));
    assert!(x.is_finite(), "{field} = {x} in {case}");
    x
}

fn check_sane(case: &serde_json::Value) {
    assert!(case.get("error").is_none(), "case failed: {case}");
    let p50 = number(case, "p50_us");
    let p99 = number(case, "p99_us");
    let p999 = number(case, "p999_us");
    let max = number(case, "max_us");
    assert!(
        0.0 <= p50 && p50 <= p99 && p99 <= p999 && p999 <= max,
        "percentiles out of order: {case}"
    );
    assert!(number(case, "ticks_per_s") > 0.0, "{case}");
    assert!(number(case, "cpu_us_per_tick") >= 0.0, "{case}");
    assert!(number(case, "samples") > 0.0, "{case}");
}

/// Runs `shoal bench --quick ARGS --out DIR/bench` (it must succeed) and returns that
/// directory (kept alive by `dir`), bench.json's text and its parsed document.
fn quick_bench(dir: &TempDir, args: &[&str]) -> (std::path::PathBuf, String, serde_json::Value) {
    let out = dir.join("bench");
    let out_s = out.to_str().expect("utf-8 temp path");
    let mut all = vec!["bench", "--quick"];
    all.extend_from_slice(args);
    all.extend(["--out", out_s]);
    shoal(&all, Duration::from_secs(120)).assert_success();
    let text = std::fs::read_to_string(out.join("bench.json")).expect("bench.json");
    let doc = serde_json::from_str(&text).expect("bench.json is JSON");
    (out, text, doc)
}

#[test]
fn quick_bench_writes_every_case() {
    let _guard = heavy();
    let dir = TempDir::new("bench");
    let (out, _, doc) = quick_bench(&dir, &[]);
    assert!(
        doc["machine"]["nproc"].as_u64().unwrap_or(0) >= 1,
        "{}",
        doc["machine"]
    );
    assert!(doc["machine"]["kernel"].is_string());
    assert!(doc["machine"]["cpu_model"].is_string());
    // The sweep case: every run done on one thread and on all, beside the run alone.
    let sweep = &doc["sweep"]["Ok"];
    assert_eq!(sweep["runs"], 8, "{}", doc["sweep"]);
    for field in [
        "one_thread_s",
        "all_threads_s",
        "speedup",
        "in_process_run_s",
        "in_sweep_advantage",
    ] {
        let x = sweep[field].as_f64().unwrap_or(f64::NAN);
        assert!(x.is_finite() && x > 0.0, "sweep {field}: {x}");
    }
    let md = std::fs::read_to_string(out.join("bench.md")).unwrap();
    assert!(md.contains("## Sweep") && md.contains("speedup"), "{md}");
    let cases = doc["cases"].as_array().expect("cases array");
    let find = |mode: &str, transport: &str, n: u64| {
        cases
            .iter()
            .filter(|c| c["mode"] == mode && c["transport"] == transport && c["n"] == n)
            .collect::<Vec<_>>()
    };
    for t in TRANSPORTS {
        for n in LOCKSTEP_N {
            let found = find("lockstep", t, n);
            assert_eq!(found.len(), 1, "lockstep {t} N = {n}: {found:?}");
            check_sane(found[0]);
        }
        let trip = find("round-trip", t, 1);
        assert_eq!(trip.len(), 1, "round trip {t}");
        check_sane(trip[0]);
    }
    // The formation loop every 10 steps, at N = 6 and 64.
    for n in [6, 64] {
        for t in ["iceoryx2", "in-process"] {
            let found = find("slow-loop", t, n);
            assert_eq!(found.len(), 1, "slow-loop {t} N = {n}: {found:?}");
            check_sane(found[0]);
            assert_eq!(found[0]["control_steps"], 10, "{}", found[0]);
        }
    }
    for rate_hz in [100.0, 1000.0] {
        for n in [6, 32] {
            for t in ["iceoryx2", "iceoryx2-unrecorded", "timer-floor"] {
                let found: Vec<_> = find("realtime", t, n)
                    .into_iter()
                    .filter(|c| c["rate_hz"].as_f64() == Some(rate_hz))
                    .collect();
                assert_eq!(found.len(), 1, "realtime {t} {rate_hz} Hz N = {n}");
                check_sane(found[0]);
                assert!(found[0]["missed_deadlines"].is_u64(), "{}", found[0]);
                // Every process of the fleet counted its wake-ups: N + 1 schedules of
                // steps + 1 periods (a realtime case may drop none).
                let steps = found[0]["steps"].as_u64().expect("steps");
                assert_eq!(
                    found[0]["cycles"].as_u64(),
                    Some((n + 1) * (steps + 1)),
                    "{}",
                    found[0]
                );
            }
        }
    }

    let md = std::fs::read_to_string(out.join("bench.md")).expect("bench.md");
    for column in [
        "iceoryx2/uds",
        "iceoryx2/floor (pinned)",
        "iceoryx2/best floor",
        "iceoryx2/in-process",
        "iceoryx2/(floor+work)",
        "floor (unpinned)",
        "floor (split)",
    ] {
        assert!(md.contains(column), "bench.md lacks the column {column}");
    }
    assert!(
        md.contains("round trip"),
        "bench.md lacks the round trip table"
    );
    assert!(
        md.contains("Realtime jitter"),
        "bench.md lacks the realtime table"
    );
    assert!(
        md.contains("## Recording for replay") && md.contains("## MCAP export"),
        "bench.md lacks the replay record's or the export's table"
    );
    assert!(
        md.contains("### Realtime against the timer floor")
            && md.contains("## Scaling with the fleet"),
        "bench.md lacks the realtime-against-floor or the scaling table"
    );
    assert!(
        md.contains("Formation loop every 10 steps"),
        "bench.md lacks the slow-loop table"
    );
    assert!(
        out.join("plots").join("lockstep-n3.png").exists(),
        "latency plots missing"
    );
    assert!(
        out.join("plots").join("scaling.png").exists(),
        "the scaling plot is missing"
    );
    // Nothing of the baselines is left behind.
    let left: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(".scratch"))
        .collect();
    assert!(left.is_empty(), "scratch directory left: {left:?}");
}

#[test]
fn with_rounds_each_lockstep_case_reports_its_median_round() {
    let _guard = heavy();
    let dir = TempDir::new("bench-rounds");
    let (out, text, doc) = quick_bench(&dir, &["--rounds", "3", "--n", "3"]);
    let cases = doc["cases"].as_array().expect("cases array");
    let mut lockstep = 0;
    for case in cases {
        let mode = case["mode"].as_str().expect("mode");
        let rounds = case.get("round_ticks_per_s");
        if mode == "realtime" {
            assert!(rounds.is_none(), "a realtime case has rounds: {case}");
            continue;
        }
        lockstep += 1;
        check_sane(case);
        let mut rates: Vec<f64> = rounds
            .and_then(|r| r.as_array())
            .unwrap_or_else(|| panic!("no round_ticks_per_s in {case}"))
            .iter()
            .map(|x| x.as_f64().expect("a rate"))
            .collect();
        assert_eq!(rates.len(), 3, "{case}");
        assert!(rates.iter().all(|r| r.is_finite() && *r > 0.0), "{case}");
        rates.sort_by(f64::total_cmp);
        assert_eq!(
            number(case, "ticks_per_s"),
            rates[1],
            "not the median round: {case}"
        );
    }
    // 6 transports at N = 3, their round trip copies (N = 1 is not asked for: none), and the
    // 2 slow-loop cases.
    assert_eq!(lockstep, 8, "lockstep cases in {text}");
    let md = std::fs::read_to_string(out.join("bench.md")).expect("bench.md");
    let row = md
        .lines()
        .find(|l| l.starts_with("| 3 |"))
        .expect("the N = 3 row of the lockstep table");
    // The five ratio columns carry the range of the per-round ratios.
    assert_eq!(row.matches(" (").count(), 5, "{row}");
}
