//! The messages of `run.mcap`, as Foxglove's well-known JSON schemas spell them
//! (`foxglove.PoseInFrame`, `foxglove.SceneUpdate`, `foxglove.Log`, and their parts) and as
//! Shoal's own (`shoal.VehicleControl`, `shoal.Formation`); [`super::schemas`] holds the
//! schemas they are written against.

use serde::Serialize;

/// The frame every pose and polygon is in.
pub(super) const WORLD: &str = "world";

#[derive(Serialize, Clone, Copy)]
pub(super) struct Time {
    pub(super) sec: u64,
    pub(super) nsec: u32,
}

impl Time {
    /// Nanoseconds of simulated time `t_s` (a time before 0 or not finite is 0: the CSV
    /// readers refuse such rows before they get here).
    pub(super) fn ns(t_s: f64) -> u64 {
        let ns = (t_s * 1e9).round();
        if ns.is_finite() && ns > 0.0 {
            ns as u64
        } else {
            0
        }
    }

    pub(super) fn of_ns(ns: u64) -> Self {
        Self {
            sec: ns / 1_000_000_000,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

#[derive(Serialize, Clone, Copy)]
pub(super) struct Vector3 {
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) z: f64,
}

#[derive(Serialize, Clone, Copy)]
pub(super) struct Quaternion {
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) z: f64,
    pub(super) w: f64,
}

#[derive(Serialize, Clone, Copy)]
pub(super) struct Pose {
    pub(super) position: Vector3,
    pub(super) orientation: Quaternion,
}

impl Pose {
    /// At (x, y) in the plane, heading `psi_rad` about z.
    pub(super) fn planar(x_m: f64, y_m: f64, psi_rad: f64) -> Self {
        let half = 0.5 * psi_rad;
        Self {
            position: Vector3 {
                x: x_m,
                y: y_m,
                z: 0.0,
            },
            orientation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: half.sin(),
                w: half.cos(),
            },
        }
    }

    pub(super) const IDENTITY: Self = Self {
        position: Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        },
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        },
    };
}

#[derive(Serialize)]
pub(super) struct PoseInFrame {
    pub(super) timestamp: Time,
    pub(super) frame_id: &'static str,
    pub(super) pose: Pose,
}

#[derive(Serialize)]
pub(super) struct VehicleControl {
    pub(super) timestamp: Time,
    pub(super) u1_mps2: f64,
    pub(super) u2_mps2: f64,
    pub(super) surge_force_n: f64,
    pub(super) yaw_moment_nm: f64,
    pub(super) psi_rad: f64,
    pub(super) psi_d_rad: f64,
    pub(super) u_mps: f64,
    pub(super) v_mps: f64,
    pub(super) r_radps: f64,
    pub(super) surge_saturated: bool,
    pub(super) yaw_saturated: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) current_mps: Option<Vector2Json>,
}

#[derive(Serialize, Clone, Copy)]
pub(super) struct Vector2Json {
    pub(super) x: f64,
    pub(super) y: f64,
}

#[derive(Serialize)]
pub(super) struct FormationMessage {
    pub(super) timestamp: Time,
    pub(super) center_m: Vector2Json,
    pub(super) desired_center_m: Vector2Json,
    pub(super) shape_error_m: f64,
    pub(super) center_error_m: f64,
    pub(super) n_active: u32,
}

#[derive(Serialize)]
pub(super) struct PacketsMessage {
    pub(super) timestamp: Time,
    pub(super) sent: u64,
    pub(super) heard: u64,
    pub(super) missed: u64,
}

#[derive(Serialize, Clone, Copy)]
pub(super) struct Color {
    pub(super) r: f64,
    pub(super) g: f64,
    pub(super) b: f64,
    pub(super) a: f64,
}

#[derive(Serialize)]
pub(super) struct LinePrimitive {
    #[serde(rename = "type")]
    pub(super) kind: u8,
    pub(super) pose: Pose,
    pub(super) thickness: f64,
    pub(super) scale_invariant: bool,
    pub(super) points: Vec<Vector3>,
    pub(super) color: Color,
    pub(super) colors: [Color; 0],
    pub(super) indices: [u32; 0],
}

#[derive(Serialize)]
pub(super) struct KeyValue {
    pub(super) key: &'static str,
    pub(super) value: String,
}

#[derive(Serialize)]
pub(super) struct SceneEntity {
    pub(super) timestamp: Time,
    pub(super) frame_id: &'static str,
    pub(super) id: &'static str,
    pub(super) lifetime: Time,
    pub(super) frame_locked: bool,
    pub(super) metadata: Vec<KeyValue>,
    pub(super) arrows: [u8; 0],
    pub(super) cubes: [u8; 0],
    pub(super) spheres: [u8; 0],
    pub(super) cylinders: [u8; 0],
    pub(super) lines: [LinePrimitive; 1],
    pub(super) triangles: [u8; 0],
    pub(super) texts: [u8; 0],
    pub(super) models: [u8; 0],
}

#[derive(Serialize)]
pub(super) struct SceneUpdate {
    pub(super) deletions: [u8; 0],
    pub(super) entities: Vec<SceneEntity>,
}

#[derive(Serialize)]
pub(super) struct Log {
    pub(super) timestamp: Time,
    pub(super) level: u8,
    pub(super) message: String,
    pub(super) name: String,
    pub(super) file: &'static str,
    pub(super) line: u32,
}

/// LINE_LOOP of `foxglove.LinePrimitive`: a closed polygon.
pub(super) const LINE_LOOP: u8 = 1;
