//! What a vehicle model does on its own, the figures `shoal model` prints: the eigenvalues of
//! its surge-sway-yaw dynamics linearised straight ahead at a cruise speed, the thrust that
//! holds a speed, and its steady turns under a pure yaw moment (no rudder sway force) at the
//! cruise thrust. A model with a positive eigenvalue cannot run straight on its own.

use super::{state_derivative, unforced_body_forces, Inputs, VehicleParams, VehicleState};
use nalgebra::Matrix3;
use serde::Serialize;

/// One eigenvalue of the linearised (u, v, r) dynamics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Eigenvalue {
    /// Real part, 1/s (negative: the mode decays).
    pub re_per_s: f64,
    /// Imaginary part, rad/s (zero for a real mode).
    pub im_radps: f64,
}

/// A steady turn under a constant thrust and a pure yaw moment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Turn {
    /// The yaw moment, N m.
    pub yaw_moment_nm: f64,
    /// Steady turning radius U / |r|, m.
    pub radius_m: f64,
    /// Steady yaw rate r, rad/s.
    pub rate_radps: f64,
    /// Steady speed U = |(u, v)|, m/s.
    pub speed_mps: f64,
    /// Steady sideslip atan2(v, u), rad.
    pub sideslip_rad: f64,
    /// True when the yaw rate over the last 10 s changed by less than 0.1 %: the turn is
    /// steady, its radius a property of the vehicle.
    pub steady: bool,
    /// The track (t_s, x_m, y_m), every 0.5 s, starting straight ahead at the cruise speed
    /// at the origin heading along +x.
    #[serde(skip)]
    pub track: Vec<[f64; 3]>,
}

/// The figures of one model at one cruise speed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelReport {
    /// The cruise speed the eigenvalues and turns are taken at, m/s.
    pub cruise_mps: f64,
    /// Eigenvalues of d(u, v, r)_dot / d(u, v, r) straight ahead at cruise, real parts in
    /// increasing order.
    pub eigenvalues: Vec<Eigenvalue>,
    /// (speed m/s, thrust N) that holds each of [`REPORT_SPEEDS_MPS`] straight ahead.
    pub thrust_n: Vec<(f64, f64)>,
    /// The forward thrust limit, N (`None`: unlimited).
    pub thrust_limit_n: Option<f64>,
    /// The yaw authority at cruise, N m (`None`: unlimited).
    pub yaw_authority_nm: Option<f64>,
    /// Steady turns at the cruise thrust under each of [`REPORT_YAW_MOMENTS_NM`].
    pub turning: Vec<Turn>,
}

/// The speeds whose thrust the report gives, m/s.
pub const REPORT_SPEEDS_MPS: [f64; 3] = [1.0, 1.5, 2.0];
/// The pure yaw moments whose steady turns the report gives, N m.
pub const REPORT_YAW_MOMENTS_NM: [f64; 3] = [0.25, 0.5, 1.0];
/// The step the turns are integrated with (RK4), s.
const TURN_DT_S: f64 = 0.01;
/// How long each turn runs before it is read, s.
const TURN_DURATION_S: f64 = 400.0;

impl ModelReport {
    /// The report of `p` at `cruise_mps` (> 0).
    pub fn of(p: &VehicleParams, cruise_mps: f64) -> Self {
        let thrust = thrust_to_hold_n(p, cruise_mps);
        let turning = REPORT_YAW_MOMENTS_NM
            .iter()
            .map(|&n| steady_turn(p, cruise_mps, thrust, n))
            .collect();
        Self {
            cruise_mps,
            eigenvalues: cruise_eigenvalues(p, cruise_mps),
            thrust_n: REPORT_SPEEDS_MPS
                .iter()
                .map(|&u| (u, thrust_to_hold_n(p, u)))
                .collect(),
            thrust_limit_n: p.max_surge_force_n,
            yaw_authority_nm: p.yaw_moment_limit_nm(cruise_mps),
            turning,
        }
    }

    /// True when every cruise eigenvalue's real part is negative.
    pub fn is_stable(&self) -> bool {
        self.eigenvalues.iter().all(|e| e.re_per_s < 0.0)
    }
}

/// The thrust that holds `speed_mps` straight ahead in still water, N: minus the surge force
/// of the hull there (thrust limits aside).
pub fn thrust_to_hold_n(p: &VehicleParams, speed_mps: f64) -> f64 {
    -unforced_body_forces(p, speed_mps, 0.0, 0.0)[0]
}

/// The vehicle with its actuator limits and rudder taken away: what the report's turns and
/// linearisation fly (a pure yaw moment, the thrust as asked).
fn unlimited(p: &VehicleParams) -> VehicleParams {
    VehicleParams {
        max_surge_force_n: None,
        max_reverse_force_n: None,
        max_yaw_moment_nm: None,
        fin_yaw_kg: None,
        rudder: None,
        ..*p
    }
}

/// Eigenvalues of the (u, v, r) dynamics linearised straight ahead at `cruise_mps` with the
/// thrust that holds it, by central differences of the model's derivative.
pub fn cruise_eigenvalues(p: &VehicleParams, cruise_mps: f64) -> Vec<Eigenvalue> {
    let q = unlimited(p);
    let inputs = Inputs {
        surge_force_n: thrust_to_hold_n(p, cruise_mps),
        yaw_moment_nm: 0.0,
    };
    let at = [0.0, 0.0, 0.0, cruise_mps, 0.0, 0.0];
    let mut jac = Matrix3::zeros();
    for j in 0..3 {
        let h = 1e-6 * (1.0 + at[3 + j].abs());
        let (mut plus, mut minus) = (at, at);
        plus[3 + j] += h;
        minus[3 + j] -= h;
        let (dp, dm) = (
            state_derivative(&q, &plus, &inputs),
            state_derivative(&q, &minus, &inputs),
        );
        for i in 0..3 {
            jac[(i, j)] = (dp[3 + i] - dm[3 + i]) / (2.0 * h);
        }
    }
    let mut out: Vec<Eigenvalue> = jac
        .complex_eigenvalues()
        .iter()
        .map(|c| Eigenvalue {
            re_per_s: c.re,
            im_radps: c.im,
        })
        .collect();
    out.sort_by(|a, b| a.re_per_s.total_cmp(&b.re_per_s));
    out
}

/// The turn from straight ahead at `cruise_mps` under `thrust_n` and the pure yaw moment
/// `yaw_moment_nm`, read after 400 s (`TURN_DURATION_S`).
pub fn steady_turn(p: &VehicleParams, cruise_mps: f64, thrust_n: f64, yaw_moment_nm: f64) -> Turn {
    let q = unlimited(p);
    let inputs = Inputs {
        surge_force_n: thrust_n,
        yaw_moment_nm,
    };
    let mut s = VehicleState {
        u_mps: cruise_mps,
        ..VehicleState::default()
    };
    let steps = (TURN_DURATION_S / TURN_DT_S).round() as usize;
    let every = (0.5 / TURN_DT_S).round() as usize;
    let ten_s_before = steps - (10.0 / TURN_DT_S).round() as usize;
    let mut track = Vec::with_capacity(steps / every + 1);
    let mut r_before = 0.0;
    for k in 0..=steps {
        if k % every == 0 {
            track.push([k as f64 * TURN_DT_S, s.x_m, s.y_m]);
        }
        if k == ten_s_before {
            r_before = s.r_radps;
        }
        if k < steps {
            s = super::step(&q, &s, &inputs, TURN_DT_S);
        }
    }
    let speed_mps = s.u_mps.hypot(s.v_mps);
    Turn {
        yaw_moment_nm,
        radius_m: speed_mps / s.r_radps.abs(),
        rate_radps: s.r_radps,
        speed_mps,
        sideslip_rad: s.v_mps.atan2(s.u_mps),
        steady: s.is_finite() && (s.r_radps - r_before).abs() <= 1e-3 * s.r_radps.abs(),
        track,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A turn of Fossen's: (yaw moment N m, radius m, rate rad/s).
    type FossenTurn = (f64, f64, f64);

    /// Fossen's figures as `docs/models/fossen_remus100.py` printed them (his 6-DOF
    /// `remus100.py`, RK4 at 0.01 s): thrusts, eigenvalues and turns.
    fn fossens() -> (Vec<f64>, Vec<f64>, Vec<FossenTurn>) {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../docs/models/fossen-remus100.txt"
        );
        let text = std::fs::read_to_string(path).unwrap();
        let numbers = |line: &str| -> Vec<f64> {
            line.split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == 'e'))
                .filter_map(|w| w.parse().ok())
                .collect()
        };
        let (mut thrust, mut eig, mut turns) = (vec![], vec![], vec![]);
        for line in text.lines() {
            let n = numbers(line);
            if line.starts_with("thrust") {
                thrust.push(n[1]);
            } else if line.starts_with("eigenvalues") {
                eig = n[1..].to_vec();
            } else if line.starts_with("turn") {
                turns.push((n[0], n[1], n[2]));
            }
        }
        (thrust, eig, turns)
    }

    #[test]
    fn shoals_remus100_flies_as_fossens_remus100_py_does() {
        let (thrust, eig, turns) = fossens();
        let r = ModelReport::of(&VehicleParams::remus100(), 1.5);
        let close = |got: f64, want: f64, tol: f64, what: &str| {
            assert!(
                ((got - want) / want).abs() < tol,
                "{what}: Shoal {got}, Fossen {want}"
            );
        };
        for ((_, got), want) in r.thrust_n.iter().zip(&thrust) {
            close(*got, *want, 0.01, "thrust");
        }
        assert_eq!(r.eigenvalues.len(), eig.len());
        for (got, want) in r.eigenvalues.iter().zip(&eig) {
            assert_eq!(got.im_radps, 0.0);
            close(got.re_per_s, *want, 0.10, "eigenvalue");
        }
        assert_eq!(r.turning.len(), turns.len());
        for (got, (moment, radius, rate)) in r.turning.iter().zip(&turns) {
            assert_eq!(got.yaw_moment_nm, *moment);
            assert!(got.steady, "{moment} N m");
            close(got.radius_m, *radius, 0.02, "radius");
            close(got.rate_radps, *rate, 0.02, "rate");
        }
    }

    #[test]
    fn every_preset_runs_straight_on_its_own() {
        for p in [VehicleParams::odin(), VehicleParams::remus100()] {
            for cruise in [0.5, 1.0, 1.5, 2.0] {
                let r = ModelReport::of(&p, cruise);
                assert!(r.is_stable(), "{cruise} m/s: {:?}", r.eigenvalues);
            }
        }
    }

    #[test]
    fn a_torpedo_with_the_munk_moment_and_no_lift_is_shown_unable_to_run_straight() {
        // Prestero's REMUS 100 coefficients with the Munk moment kept and the fins' lift
        // left out (Shoal's preset until it took Fossen's): the yaw mode diverges, +1.67 1/s
        // at 1.5 m/s.
        let p = crate::model::prestero_table();
        let r = ModelReport::of(&p, 1.5);
        assert!(!r.is_stable());
        let largest = r.eigenvalues.last().unwrap().re_per_s;
        assert!((largest - 1.67).abs() < 0.05, "{:?}", r.eigenvalues);
    }

    #[test]
    fn odins_thrust_is_its_linear_drag_and_its_modes_its_time_constants() {
        let p = VehicleParams::odin();
        let r = ModelReport::of(&p, 1.0);
        assert_eq!(r.thrust_n, vec![(1.0, 100.0), (1.5, 150.0), (2.0, 200.0)]);
        // Straight ahead the rows decouple except through u r: -X_u / m11, and the sway-yaw
        // block's -Y_v / m22 and -N_r / I_z.
        let want = [-30.0 / 8.0, -100.0 / 187.5, -100.0 / 187.5];
        let mut got: Vec<f64> = r.eigenvalues.iter().map(|e| e.re_per_s).collect();
        got.sort_by(f64::total_cmp);
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "{got:?}");
        }
    }
}
