//! Issue "records a user can open": every results directory holds a `run.mcap` that Foxglove
//! opens (its well-known JSON schemas by name), read back here with the `mcap` crate: the
//! channels and schemas, one message per CSV row, the values of the CSVs, every message valid
//! against its channel's schema, the events as log messages; `shoal export DIR --mcap` writes
//! the same bytes again.

use mcap::MessageStream;
use serde_json::Value;
use shoal_tests::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(120);

/// One channel's messages, parsed, with their log times.
#[derive(Default)]
struct Channel {
    schema: String,
    schema_json: Value,
    messages: Vec<(u64, Value)>,
}

/// The channels of `DIR/run.mcap` by topic.
fn read_mcap(dir: &Path) -> BTreeMap<String, Channel> {
    let bytes = std::fs::read(dir.join("run.mcap")).expect("run.mcap");
    let mut channels: BTreeMap<String, Channel> = BTreeMap::new();
    for m in MessageStream::new(&bytes).expect("an MCAP file") {
        let m = m.expect("a readable message");
        let c = channels.entry(m.channel.topic.clone()).or_default();
        assert_eq!(m.channel.message_encoding, "json", "{}", m.channel.topic);
        let schema = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema", "{}", schema.name);
        if c.schema.is_empty() {
            c.schema = schema.name.clone();
            c.schema_json = serde_json::from_slice(&schema.data).expect("a JSON schema");
        }
        assert_eq!(m.log_time, m.publish_time);
        let v: Value = serde_json::from_slice(&m.data).expect("a JSON message");
        c.messages.push((m.log_time, v));
    }
    channels
}

/// The `shoal.run` metadata record of a results directory's `run.mcap`.
fn run_metadata(dir: &Path) -> BTreeMap<String, String> {
    let bytes = std::fs::read(dir.join("run.mcap")).expect("run.mcap");
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a summary section");
    let index = summary
        .metadata_indexes
        .iter()
        .find(|m| m.name == "shoal.run")
        .expect("shoal.run metadata");
    mcap::read::metadata(&bytes, index).unwrap().metadata
}

/// Checks `value` against the subset of JSON Schema the file uses (object properties and
/// required, array items, number/integer/boolean/string, const alternatives); `at` names the
/// place for the message.
fn validate(schema: &Value, value: &Value, at: &str) {
    if let Some(options) = schema.get("oneOf").and_then(Value::as_array) {
        assert!(
            options.iter().any(|o| o.get("const") == Some(value)),
            "{at}: {value} is none of {options:?}"
        );
        return;
    }
    match schema.get("type").and_then(Value::as_str) {
        Some("object") => {
            let obj = value
                .as_object()
                .unwrap_or_else(|| panic!("{at}: {value} is not an object"));
            let props = schema.get("properties").and_then(Value::as_object);
            if let Some(required) = schema.get("required").and_then(Value::as_array) {
                for r in required {
                    let r = r.as_str().unwrap();
                    assert!(obj.contains_key(r), "{at}: `{r}` missing");
                }
            }
            if let Some(props) = props {
                for (k, v) in obj {
                    let s = props
                        .get(k)
                        .unwrap_or_else(|| panic!("{at}: `{k}` is not in the schema"));
                    validate(s, v, &format!("{at}.{k}"));
                }
            }
        }
        Some("array") => {
            let items = value
                .as_array()
                .unwrap_or_else(|| panic!("{at}: {value} is not an array"));
            for (i, v) in items.iter().enumerate() {
                validate(&schema["items"], v, &format!("{at}[{i}]"));
            }
        }
        Some("number") => assert!(value.is_number(), "{at}: {value} is not a number"),
        Some("integer") => assert!(
            value.is_u64() || value.is_i64(),
            "{at}: {value} is not an integer"
        ),
        Some("boolean") => assert!(value.is_boolean(), "{at}: {value} is not a boolean"),
        Some("string") => assert!(value.is_string(), "{at}: {value} is not a string"),
        other => panic!("{at}: schema type {other:?} not expected"),
    }
}

fn ns(t_s: f64) -> u64 {
    (t_s * 1e9).round() as u64
}

#[test]
fn the_triangles_mcap_holds_every_row_on_foxglove_schemas_with_the_csvs_values() {
    let dir = TempDir::new("mcap-triangle");
    let out = dir.join("out");
    let tri = scenario("triangle.toml");
    run_quiet(&tri, &out, "in-process");
    let channels = read_mcap(&out);

    let rows = trajectory_rows(&out.join("trajectory.csv"));
    let formation = formation_rows(&out.join("formation.csv"));
    let mut expected: Vec<String> = vec!["/formation".into(), "/formation/polygons".into()];
    for id in 1..=3 {
        expected.push(format!("/vehicles/{id}/pose"));
        expected.push(format!("/vehicles/{id}/control"));
    }
    expected.sort();
    // No events in a fault-free run: the channel is there, without messages.
    let topics: Vec<&String> = channels.keys().collect();
    assert_eq!(topics, expected.iter().collect::<Vec<_>>());
    let bytes = std::fs::read(out.join("run.mcap")).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a summary section");
    let mut all: Vec<&str> = summary
        .channels
        .values()
        .map(|c| c.topic.as_str())
        .collect();
    all.sort();
    assert!(all.contains(&"/events"), "{all:?}");

    for (topic, c) in &channels {
        let want = if topic.ends_with("/pose") {
            "foxglove.PoseInFrame"
        } else if topic.ends_with("/control") {
            "shoal.VehicleControl"
        } else if topic == "/formation/polygons" {
            "foxglove.SceneUpdate"
        } else {
            "shoal.Formation"
        };
        assert_eq!(c.schema, want, "{topic}");
        for (i, (_, m)) in c.messages.iter().enumerate() {
            validate(&c.schema_json, m, &format!("{topic}#{i}"));
        }
    }

    for id in 1..=3u32 {
        let mine: Vec<_> = rows.iter().filter(|r| r.vehicle_id == id).collect();
        let poses = &channels[&format!("/vehicles/{id}/pose")].messages;
        let controls = &channels[&format!("/vehicles/{id}/control")].messages;
        assert_eq!(poses.len(), mine.len(), "vehicle {id}: one pose per row");
        assert_eq!(
            controls.len(),
            mine.len(),
            "vehicle {id}: one control per row"
        );
        for ((r, (t, pose)), (_, control)) in mine.iter().zip(poses).zip(controls) {
            assert_eq!(*t, ns(r.t_s));
            let p = &pose["pose"];
            assert_eq!(pose["frame_id"], "world");
            assert_eq!(p["position"]["x"].as_f64(), Some(r.x_m));
            assert_eq!(p["position"]["y"].as_f64(), Some(r.y_m));
            let q = &p["orientation"];
            let yaw = 2.0 * q["z"].as_f64().unwrap().atan2(q["w"].as_f64().unwrap());
            let wrapped = (yaw - r.psi_rad + std::f64::consts::PI)
                .rem_euclid(2.0 * std::f64::consts::PI)
                - std::f64::consts::PI;
            assert!(wrapped.abs() < 1e-12, "yaw {yaw} against psi {}", r.psi_rad);
            assert_eq!(control["u1_mps2"].as_f64(), Some(r.u1_mps2));
            assert_eq!(control["u2_mps2"].as_f64(), Some(r.u2_mps2));
            assert_eq!(control["surge_force_n"].as_f64(), Some(r.surge_force_n));
            assert_eq!(control["yaw_moment_nm"].as_f64(), Some(r.yaw_moment_nm));
            assert_eq!(
                control["surge_saturated"].as_bool(),
                Some(r.surge_saturated != 0)
            );
            let stamp = &control["timestamp"];
            let stamp_ns =
                stamp["sec"].as_u64().unwrap() * 1_000_000_000 + stamp["nsec"].as_u64().unwrap();
            assert_eq!(stamp_ns, ns(r.t_s));
        }
    }

    let f = &channels["/formation"].messages;
    let polygons = &channels["/formation/polygons"].messages;
    assert_eq!(f.len(), formation.len(), "one formation message per tick");
    // The polygons at most every 0.1 s: every 10th of the triangle's 100 Hz ticks.
    let period_s = shoal_tests::summary(&out)["control_period_s"]
        .as_f64()
        .unwrap();
    let stride = (0.1 / period_s).round() as usize;
    assert_eq!(stride, 10);
    assert_eq!(polygons.len(), formation.len().div_ceil(stride));
    let mut drawn = formation.iter().step_by(stride);
    for (row, (t, _)) in drawn.clone().zip(polygons) {
        assert_eq!(*t, ns(row.t_s), "a polygon at a tick's time");
    }
    for (row, (t, m)) in formation.iter().zip(f) {
        assert_eq!(*t, ns(row.t_s));
        assert_eq!(m["shape_error_m"].as_f64(), Some(row.shape_error_m));
        assert_eq!(m["center_error_m"].as_f64(), Some(row.center_error_m));
        assert_eq!(m["center_m"]["x"].as_f64(), Some(row.center_m[0]));
        assert_eq!(
            m["desired_center_m"]["y"].as_f64(),
            Some(row.desired_center_m[1])
        );
    }
    for (_, scene) in polygons {
        let entities = scene["entities"].as_array().unwrap();
        let ids: Vec<&str> = entities.iter().map(|e| e["id"].as_str().unwrap()).collect();
        assert_eq!(ids, ["desired", "actual"]);
        for e in entities {
            assert_eq!(e["lines"][0]["type"], 1, "a closed polygon (LINE_LOOP)");
            assert_eq!(e["lines"][0]["points"].as_array().unwrap().len(), 3);
        }
    }
    // The actual polygon's centroid is the formation center q_c (the centroid row of Phi).
    let (row, (_, scene)) = (drawn.next_back().unwrap(), polygons.last().unwrap());
    let pts = scene["entities"][1]["lines"][0]["points"]
        .as_array()
        .unwrap();
    let cx = pts.iter().map(|p| p["x"].as_f64().unwrap()).sum::<f64>() / 3.0;
    assert!(
        (cx - row.center_m[0]).abs() < 1e-9,
        "{cx} against {}",
        row.center_m[0]
    );
    // And the desired one is the scenario's slots about q_cd: at the end the triangle has
    // converged, so the two are within centimetres.
    let desired = scene["entities"][0]["lines"][0]["points"]
        .as_array()
        .unwrap();
    for (d, a) in desired.iter().zip(pts) {
        let dx = d["x"].as_f64().unwrap() - a["x"].as_f64().unwrap();
        let dy = d["y"].as_f64().unwrap() - a["y"].as_f64().unwrap();
        assert!(dx.hypot(dy) < 0.05, "desired {d} against actual {a}");
    }

    // The scenario rides along.
    let scenario_attachment = summary
        .attachment_indexes
        .iter()
        .find(|a| a.name == "scenario.toml")
        .expect("scenario.toml attached");
    let att = mcap::read::attachment(&bytes, scenario_attachment).unwrap();
    assert_eq!(
        att.data.as_ref(),
        std::fs::read(out.join("scenario.toml")).unwrap().as_slice()
    );
    let meta = run_metadata(&out);
    assert_eq!(meta["vehicles"], "3");
    assert_eq!(meta["status"], "ok");
}

#[test]
fn a_fault_runs_events_are_log_messages_and_export_writes_the_same_bytes_again() {
    let _heavy = heavy();
    let dir = TempDir::new("mcap-faults");
    let out = dir.join("out");
    triangle_with_a_kill(&out, false);
    let events = events(&out);
    assert!(!events.is_empty());
    let channels = read_mcap(&out);
    let logs = &channels["/events"].messages;
    assert_eq!(logs.len(), events.len(), "one log message per event");
    let exited = logs
        .iter()
        .find(|(_, m)| m["message"].as_str().unwrap().starts_with("process_exited"))
        .expect("the kill's process_exited");
    assert_eq!(exited.1["level"], 4, "a process exit is an error");
    assert!(
        exited.1["message"].as_str().unwrap().contains("vehicle 2"),
        "{}",
        exited.1
    );
    let t_kill = ns(100.0);
    assert!((exited.0 as i64 - t_kill as i64).abs() < ns(1.0) as i64);
    for (i, (_, m)) in logs.iter().enumerate() {
        validate(&channels["/events"].schema_json, m, &format!("/events#{i}"));
    }
    // The run's metadata counts them as summary.json does.
    let meta = run_metadata(&out);
    let faults = fault_counts(&out);
    assert!(
        meta["faults"].starts_with(&format!(
            "{} injected, {} detected (0 quarantined; worst detection ",
            faults["injected"], faults["detected"]
        )),
        "{}",
        meta["faults"]
    );
    // After the kill the actual polygon has the two survivors.
    let polygons = &channels["/formation/polygons"].messages;
    let last = &polygons.last().unwrap().1;
    assert_eq!(
        last["entities"][1]["lines"][0]["points"]
            .as_array()
            .unwrap()
            .len(),
        2
    );
    let killed_poses = channels["/vehicles/2/pose"].messages.len();
    let killed_rows = trajectory_rows(&out.join("trajectory.csv"))
        .iter()
        .filter(|r| r.vehicle_id == 2)
        .count();
    assert_eq!(
        killed_poses, killed_rows,
        "the killed vehicle's rows, no more"
    );

    let first = std::fs::read(out.join("run.mcap")).unwrap();
    std::fs::remove_file(out.join("run.mcap")).unwrap();
    let f = shoal(&["export", out.to_str().unwrap(), "--mcap"], DEADLINE);
    f.assert_success();
    assert!(f.stdout.contains("run.mcap"), "{}", f.stdout);
    assert_eq!(
        std::fs::read(out.join("run.mcap")).unwrap(),
        first,
        "the export writes the run's file again, byte for byte"
    );
}

#[test]
fn an_export_without_a_format_or_without_results_is_a_one_line_error() {
    let dir = TempDir::new("mcap-bad");
    let f = shoal(&["export", dir.path().to_str().unwrap()], DEADLINE);
    assert_eq!(f.code(), Some(2), "{}", f.stderr);
    assert!(f.stderr.contains("--mcap"), "{}", f.stderr);
    let f = shoal(
        &["export", dir.path().to_str().unwrap(), "--mcap"],
        DEADLINE,
    );
    assert_eq!(f.code(), Some(2), "not a results directory: {}", f.stderr);
    let errors: Vec<&str> = f
        .stderr
        .lines()
        .filter(|l| l.starts_with("error:"))
        .collect();
    assert_eq!(errors.len(), 1, "{}", f.stderr);
    assert!(errors[0].contains("scenario.toml"), "{}", errors[0]);
    assert!(!dir.join("run.mcap").exists());
}

#[test]
fn in_a_current_each_control_message_carries_the_current_its_row_logged_on_its_schema() {
    let dir = TempDir::new("mcap-current");
    let out = dir.join("out");
    run_quiet(&scenario("hexagon-current.toml"), &out, "in-process");
    let channels = read_mcap(&out);
    let rows = trajectory_rows(&out.join("trajectory.csv"));
    let c = &channels["/vehicles/1/control"];
    let mine: Vec<_> = rows.iter().filter(|r| r.vehicle_id == 1).collect();
    assert_eq!(c.messages.len(), mine.len());
    for (i, ((_, m), r)) in c.messages.iter().zip(&mine).enumerate() {
        validate(&c.schema_json, m, &format!("/vehicles/1/control#{i}"));
        assert_eq!(m["current_mps"]["x"].as_f64(), r.current_x_mps);
        assert_eq!(m["current_mps"]["y"].as_f64(), r.current_y_mps);
    }
}

#[test]
fn with_the_law_on_the_vehicles_each_vehicles_packets_are_a_channel_ending_at_the_summarys_counts()
{
    let dir = TempDir::new("mcap-packets");
    let text = std::fs::read_to_string(scenario("hexagon-modem.toml"))
        .unwrap()
        .replace("duration_s = 600.0", "duration_s = 120.0");
    let file = dir.join("modem.toml");
    std::fs::write(&file, text).unwrap();
    let out = dir.join("out");
    run_scenario(
        &file,
        &out,
        &["--mode", "in-process", "--no-plots"],
        DEADLINE,
    );
    let channels = read_mcap(&out);
    let s = summary(&out);
    for p in s["packets"].as_array().expect("summary.json's packets") {
        let id = p["id"].as_u64().unwrap();
        let c = &channels[&format!("/vehicles/{id}/packets")];
        assert_eq!(c.schema, "shoal.Packets");
        let (_, last) = c.messages.last().expect("a packets message");
        for k in ["sent", "heard", "missed"] {
            assert_eq!(last[k], p[k], "vehicle {id}: {k}");
        }
        // A message only when the counts change: far fewer than the ticks.
        assert!(c.messages.len() < 100, "{} messages", c.messages.len());
    }
}
