//! The JSON Schemas of `run.mcap`'s channels: the Foxglove well-known types it uses
//! (`foxglove.PoseInFrame`, `foxglove.SceneUpdate`, `foxglove.Log`; Foxglove recognises them by
//! name and draws them in its 3D and Log panels), described with the fields Shoal writes, and
//! Shoal's own `shoal.VehicleControl` and `shoal.Formation` (plotted by field path in
//! Foxglove's Plot panel). Each is written once into the file's schema record.

use serde_json::{json, Value};

/// `{sec, nsec}`: a time (or duration) as Foxglove's JSON messages carry it.
fn time() -> Value {
    json!({
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
        },
        "required": ["sec", "nsec"]
    })
}

fn numbers(title: &str, names: &[&str]) -> Value {
    let properties: serde_json::Map<String, Value> = names
        .iter()
        .map(|n| ((*n).to_owned(), json!({"type": "number"})))
        .collect();
    json!({"title": title, "type": "object", "properties": properties, "required": names})
}

fn pose() -> Value {
    json!({
        "title": "foxglove.Pose",
        "type": "object",
        "properties": {
            "position": numbers("foxglove.Vector3", &["x", "y", "z"]),
            "orientation": numbers("foxglove.Quaternion", &["x", "y", "z", "w"])
        },
        "required": ["position", "orientation"]
    })
}

/// `foxglove.PoseInFrame`: a vehicle's position and heading (a yaw quaternion) in `world`.
pub fn pose_in_frame() -> Value {
    json!({
        "title": "foxglove.PoseInFrame",
        "description": "A vehicle's pose: x, y in the world frame (m), heading psi as the yaw quaternion (0, 0, sin(psi/2), cos(psi/2))",
        "type": "object",
        "properties": {
            "timestamp": time(),
            "frame_id": {"type": "string"},
            "pose": pose()
        },
        "required": ["timestamp", "frame_id", "pose"]
    })
}

fn array_of(items: Value) -> Value {
    json!({"type": "array", "items": items})
}

/// `foxglove.SceneUpdate` with line entities: the desired and the actual formation polygons
/// (the other primitive lists are written empty).
pub fn scene_update() -> Value {
    let color = numbers("foxglove.Color", &["r", "g", "b", "a"]);
    let line = json!({
        "title": "foxglove.LinePrimitive",
        "type": "object",
        "properties": {
            "type": {"title": "foxglove.LineType", "oneOf": [
                {"title": "LINE_STRIP", "const": 0},
                {"title": "LINE_LOOP", "const": 1},
                {"title": "LINE_LIST", "const": 2}
            ]},
            "pose": pose(),
            "thickness": {"type": "number"},
            "scale_invariant": {"type": "boolean"},
            "points": array_of(numbers("foxglove.Point3", &["x", "y", "z"])),
            "color": color,
            "colors": array_of(color.clone()),
            "indices": array_of(json!({"type": "integer", "minimum": 0}))
        },
        "required": ["type", "pose", "thickness", "scale_invariant", "points", "color", "colors", "indices"]
    });
    let entity = json!({
        "title": "foxglove.SceneEntity",
        "type": "object",
        "properties": {
            "timestamp": time(),
            "frame_id": {"type": "string"},
            "id": {"type": "string"},
            "lifetime": time(),
            "frame_locked": {"type": "boolean"},
            "metadata": array_of(json!({
                "title": "foxglove.KeyValuePair",
                "type": "object",
                "properties": {"key": {"type": "string"}, "value": {"type": "string"}},
                "required": ["key", "value"]
            })),
            "arrows": array_of(json!({"type": "object"})),
            "cubes": array_of(json!({"type": "object"})),
            "spheres": array_of(json!({"type": "object"})),
            "cylinders": array_of(json!({"type": "object"})),
            "lines": array_of(line),
            "triangles": array_of(json!({"type": "object"})),
            "texts": array_of(json!({"type": "object"})),
            "models": array_of(json!({"type": "object"}))
        },
        "required": ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata",
            "arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"]
    });
    json!({
        "title": "foxglove.SceneUpdate",
        "description": "The desired (grey) and actual (blue) formation polygons at a coordinator tick",
        "type": "object",
        "properties": {
            "deletions": array_of(json!({"type": "object"})),
            "entities": array_of(entity)
        },
        "required": ["deletions", "entities"]
    })
}

/// `shoal.Packets`: one vehicle's packets so far (the law on the vehicles over a link).
pub fn packets() -> Value {
    json!({
        "title": "shoal.Packets",
        "description": "A vehicle's packets from the start of the run (formation.csv's sent_i, heard_i, missed_i)",
        "type": "object",
        "properties": {
            "timestamp": time(),
            "sent": {"type": "integer", "description": "reports it sent"},
            "heard": {"type": "integer", "description": "transmissions that reached it whole"},
            "missed": {"type": "integer", "description": "transmissions meant for it that did not (loss, half duplex, overlap)"}
        },
        "required": ["timestamp", "sent", "heard", "missed"]
    })
}

/// `foxglove.Log`: one event of `events.jsonl`.
pub fn log() -> Value {
    json!({
        "title": "foxglove.Log",
        "description": "A fault, detection, reconfiguration or recovery event (events.jsonl)",
        "type": "object",
        "properties": {
            "timestamp": time(),
            "level": {"title": "foxglove.LogLevel", "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "DEBUG", "const": 1},
                {"title": "INFO", "const": 2},
                {"title": "WARNING", "const": 3},
                {"title": "ERROR", "const": 4},
                {"title": "FATAL", "const": 5}
            ]},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0}
        },
        "required": ["timestamp", "level", "message", "name", "file", "line"]
    })
}

/// `shoal.VehicleControl`: one row of a vehicle in `trajectory.csv` beyond its pose.
pub fn vehicle_control() -> Value {
    let mut properties = serde_json::Map::new();
    properties.insert("timestamp".into(), time());
    for (name, what) in VEHICLE_CONTROL_NUMBERS {
        properties.insert(
            (*name).into(),
            json!({"type": "number", "description": what}),
        );
    }
    for (name, what) in [
        ("surge_saturated", "the surge force was clamped (sat_tau_x)"),
        ("yaw_saturated", "the yaw moment was clamped (sat_tau_psi)"),
    ] {
        properties.insert(name.into(), json!({"type": "boolean", "description": what}));
    }
    // Only in a run with a current (the rows' current_x, current_y).
    properties.insert("current_mps".into(), numbers("shoal.Vector2", &["x", "y"]));
    json!({
        "title": "shoal.VehicleControl",
        "description": "A vehicle's commanded acceleration (u_i1, u_i2), applied inputs, saturation and body velocities",
        "type": "object",
        "properties": properties
    })
}

/// The numeric fields of `shoal.VehicleControl`, with their meaning (each is a column of
/// `trajectory.csv`).
pub const VEHICLE_CONTROL_NUMBERS: &[(&str, &str)] = &[
    ("u1_mps2", "commanded u_i1, m/s^2 (u1)"),
    ("u2_mps2", "commanded u_i2, m/s^2 (u2)"),
    ("surge_force_n", "applied surge force, N (tau_x)"),
    ("yaw_moment_nm", "applied yaw moment, N m (tau_psi)"),
    ("psi_rad", "heading, rad, continuous (psi)"),
    ("psi_d_rad", "desired heading, rad (psi_d)"),
    ("u_mps", "surge velocity, m/s (u)"),
    ("v_mps", "sway velocity, m/s (v)"),
    ("r_radps", "yaw rate, rad/s (r)"),
];

/// `shoal.Formation`: one row of `formation.csv`.
pub fn formation() -> Value {
    json!({
        "title": "shoal.Formation",
        "description": "The formation at a coordinator tick (formation.csv)",
        "type": "object",
        "properties": {
            "timestamp": time(),
            "center_m": numbers("shoal.Vector2", &["x", "y"]),
            "desired_center_m": numbers("shoal.Vector2", &["x", "y"]),
            "shape_error_m": {"type": "number", "description": "sum of |rho_k - rho_kd|, m"},
            "center_error_m": {"type": "number", "description": "|q_c - q_cd|, m"},
            "n_active": {"type": "integer", "description": "vehicles in the formation"}
        },
        "required": ["timestamp", "center_m", "desired_center_m", "shape_error_m", "center_error_m", "n_active"]
    })
}
