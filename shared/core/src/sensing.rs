//! What a vehicle knows of its own state: the `[sensing]` table ([`SensingConfig`]) and the
//! navigation estimate ([`Navigation`]) that the vehicle's own loops use and that it reports.
//!
//! Dead reckoning from a DVL and a compass: a compass bias b and a DVL scale error s make the
//! integrated velocity `(1 + s) R(b) p_dot ~ p_dot + (s I + b S) p_dot` (S the 90 degree
//! rotation), so the position error grows as `(s I + b S)(p - p_fix)`: in proportion to the
//! distance made good since the last fix, `sqrt(s^2 + b^2)` per metre. b and s are drawn once
//! per vehicle from the seed (standard deviations `compass_bias_rad`, `dvl_scale_error`); the
//! estimate also carries the bias in its heading and the scale in its speeds. On top come white
//! noises on position, heading and speeds (a fresh draw per step), and an optional periodic fix
//! (a surfacing GPS or a USBL ping) every `fix_period_s` that resets the drift to the fix's own
//! noise. All draws are keyed by (seed, vehicle, step): an estimate is a pure function of the
//! true state, the last fix and the step.

use crate::current::normal_pair;
use crate::model::VehicleState;
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// The `[sensing]` table. Every figure is a standard deviation; all zero (the default): the
/// vehicle knows its state exactly (the paper's).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensingConfig {
    /// White noise on each position coordinate, m.
    pub position_noise_m: f64,
    /// White noise on the heading, rad.
    pub heading_noise_rad: f64,
    /// White noise on the surge and sway speeds, m/s.
    pub speed_noise_mps: f64,
    /// Compass bias, drawn once per vehicle, rad (0.01 rad = 0.6 deg: 1 % of the distance).
    pub compass_bias_rad: f64,
    /// DVL scale error, drawn once per vehicle (0.003: 0.3 % of the distance).
    pub dvl_scale_error: f64,
    /// A position fix every this many seconds (0: none), s; a multiple of dt.
    pub fix_period_s: f64,
    /// The fix's own error on each coordinate, m.
    pub fix_noise_m: f64,
}

impl SensingConfig {
    /// True if the vehicles know their state exactly.
    pub fn is_exact(&self) -> bool {
        *self == Self::default()
    }

    /// The table's numbers by field name.
    pub fn numbers(&self) -> [(&'static str, f64); 7] {
        [
            ("position_noise_m", self.position_noise_m),
            ("heading_noise_rad", self.heading_noise_rad),
            ("speed_noise_mps", self.speed_noise_mps),
            ("compass_bias_rad", self.compass_bias_rad),
            ("dvl_scale_error", self.dvl_scale_error),
            ("fix_period_s", self.fix_period_s),
            ("fix_noise_m", self.fix_noise_m),
        ]
    }

    /// Checks the values (finite, >= 0, the fix period a multiple of `dt_s`): (field, why).
    pub fn validate(&self, dt_s: f64) -> Result<(), (&'static str, String)> {
        for (field, x) in self.numbers() {
            if !(x.is_finite() && x >= 0.0) {
                return Err((field, format!("must be a finite number >= 0, got {x}")));
            }
        }
        let steps = self.fix_period_s / dt_s;
        if self.fix_period_s > 0.0 && ((steps - steps.round()).abs() > 1e-6 || steps < 1.0) {
            return Err((
                "fix_period_s",
                format!(
                    "must be a multiple of dt = {dt_s} s, got {}",
                    self.fix_period_s
                ),
            ));
        }
        Ok(())
    }
}

const SENSING_STREAM: u64 = 0x7365_6e73_0000_0000; // "sens"

/// One vehicle's navigation: its sensors' figures and biases, and its last fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Navigation {
    config: SensingConfig,
    seed: u64,
    vehicle_id: u32,
    /// Steps between fixes (0: none).
    fix_steps: u64,
    /// `s I + b S`: the dead-reckoning error per metre made good.
    drift: Matrix2<f64>,
    /// The compass bias b, rad, and the DVL scale error s.
    bias_rad: f64,
    scale: f64,
    /// True position at the last fix, m, and the fix's error, m.
    fix_at_m: Vector2<f64>,
    fix_error_m: Vector2<f64>,
}

impl Navigation {
    /// The navigation of vehicle `vehicle_id` starting at `start_m` (a surveyed launch point:
    /// no error yet).
    pub fn new(
        config: SensingConfig,
        seed: u64,
        vehicle_id: u32,
        dt_s: f64,
        start_m: Vector2<f64>,
    ) -> Self {
        let (nb, ns) = normal_pair(seed, Self::stream(vehicle_id, 0), 0);
        let bias_rad = config.compass_bias_rad * nb;
        let scale = config.dvl_scale_error * ns;
        let fix_steps = if config.fix_period_s > 0.0 {
            (config.fix_period_s / dt_s).round() as u64
        } else {
            0
        };
        Self {
            config,
            seed,
            vehicle_id,
            fix_steps,
            drift: Matrix2::new(scale, -bias_rad, bias_rad, scale),
            bias_rad,
            scale,
            fix_at_m: start_m,
            fix_error_m: Vector2::zeros(),
        }
    }

    fn stream(vehicle_id: u32, what: u64) -> u64 {
        SENSING_STREAM + ((vehicle_id as u64) << 8) + what
    }

    fn is_fix(&self, k: u64) -> bool {
        self.fix_steps > 0 && k > 0 && k.is_multiple_of(self.fix_steps)
    }

    /// The fix's error drawn at step k.
    fn fix_error(&self, k: u64) -> Vector2<f64> {
        let (a, b) = normal_pair(self.seed, Self::stream(self.vehicle_id, 1), k);
        self.config.fix_noise_m * Vector2::new(a, b)
    }

    /// The vehicle's estimate of its state `x` at step k (a pure function: asked twice, the
    /// same answer). Exact when sensing is exact.
    pub fn estimate(&self, k: u64, x: &VehicleState) -> VehicleState {
        if self.config.is_exact() {
            return *x;
        }
        let p = x.position_m();
        let (fix_at, fix_error) = if self.is_fix(k) {
            (p, self.fix_error(k))
        } else {
            (self.fix_at_m, self.fix_error_m)
        };
        let c = &self.config;
        let (np1, np2) = normal_pair(self.seed, Self::stream(self.vehicle_id, 2), k);
        let (nu, nv) = normal_pair(self.seed, Self::stream(self.vehicle_id, 3), k);
        let (npsi, _) = normal_pair(self.seed, Self::stream(self.vehicle_id, 4), k);
        let e = self.drift * (p - fix_at) + fix_error + c.position_noise_m * Vector2::new(np1, np2);
        VehicleState {
            x_m: x.x_m + e.x,
            y_m: x.y_m + e.y,
            psi_rad: x.psi_rad + self.bias_rad + c.heading_noise_rad * npsi,
            u_mps: (1.0 + self.scale) * x.u_mps + c.speed_noise_mps * nu,
            v_mps: (1.0 + self.scale) * x.v_mps + c.speed_noise_mps * nv,
            r_radps: x.r_radps,
        }
    }

    /// Takes the fix of step k, if one is due, at the true position `p_m`.
    pub fn update(&mut self, k: u64, p_m: Vector2<f64>) {
        if self.is_fix(k) {
            self.fix_at_m = p_m;
            self.fix_error_m = self.fix_error(k);
        }
    }

    /// A restarted vehicle: its navigation starts afresh from a fix at `p_m`.
    pub fn restart_at(&mut self, p_m: Vector2<f64>) {
        self.fix_at_m = p_m;
        self.fix_error_m = Vector2::zeros();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn state(x: f64, y: f64) -> VehicleState {
        VehicleState {
            x_m: x,
            y_m: y,
            psi_rad: 0.3,
            u_mps: 1.0,
            v_mps: 0.1,
            r_radps: 0.01,
        }
    }

    #[test]
    fn exact_sensing_reports_the_true_state_bit_for_bit() {
        let n = Navigation::new(SensingConfig::default(), 3, 1, 0.01, Vector2::zeros());
        let x = state(12.5, -3.0);
        assert_eq!(n.estimate(10, &x), x);
    }

    proptest! {
        #[test]
        fn dead_reckoning_drift_grows_with_the_distance_made_good(
            seed in 0u64..1000, id in 1u32..50, dx in -500.0..500.0f64, dy in -500.0..500.0f64,
        ) {
            let c = SensingConfig { compass_bias_rad: 0.01, dvl_scale_error: 0.003, ..Default::default() };
            let n = Navigation::new(c, seed, id, 0.01, Vector2::zeros());
            let e = n.estimate(5, &state(dx, dy));
            let err = Vector2::new(e.x_m - dx, e.y_m - dy).norm();
            let rate = (n.bias_rad.powi(2) + n.scale.powi(2)).sqrt();
            let d = (dx * dx + dy * dy).sqrt();
            prop_assert!((err - rate * d).abs() < 1e-9 * (1.0 + d));
            prop_assert!((e.psi_rad - 0.3 - n.bias_rad).abs() < 1e-15);
        }
    }

    #[test]
    fn a_fix_resets_the_drift_to_the_fix_noise() {
        let c = SensingConfig {
            compass_bias_rad: 0.05,
            fix_period_s: 10.0,
            fix_noise_m: 0.5,
            ..Default::default()
        };
        let mut n = Navigation::new(c, 1, 2, 0.01, Vector2::zeros());
        let far = state(300.0, 0.0);
        let before = n.estimate(999, &far);
        assert!((before.x_m - 300.0).abs() + (before.y_m).abs() > 1.0);
        // At the fix step the estimate is the fix: the true position plus the fix's error.
        let at_fix = n.estimate(1000, &far);
        let e = Vector2::new(at_fix.x_m - 300.0, at_fix.y_m);
        assert!((e - n.fix_error(1000)).norm() < 1e-9);
        assert!(e.norm() < 3.0);
        n.update(1000, far.position_m());
        assert_eq!(
            n.estimate(1000, &far),
            at_fix,
            "taking the fix changes nothing at it"
        );
        // From there the drift grows again from the fix.
        let later = n.estimate(1001, &state(310.0, 0.0));
        let drift = Vector2::new(later.x_m - 310.0, later.y_m) - e;
        assert!((drift.norm() - 10.0 * n.bias_rad.abs()).abs() < 1e-9);
    }

    #[test]
    fn the_noises_have_their_standard_deviations() {
        let c = SensingConfig {
            position_noise_m: 2.0,
            heading_noise_rad: 0.1,
            ..Default::default()
        };
        let n = Navigation::new(c, 9, 4, 0.01, Vector2::zeros());
        let x = state(0.0, 0.0);
        let draws: Vec<VehicleState> = (0..20_000).map(|k| n.estimate(k, &x)).collect();
        let sd = |f: &dyn Fn(&VehicleState) -> f64| {
            let m = draws.iter().map(f).sum::<f64>() / draws.len() as f64;
            (draws.iter().map(|d| (f(d) - m).powi(2)).sum::<f64>() / draws.len() as f64).sqrt()
        };
        assert!((sd(&|d| d.x_m) - 2.0).abs() < 0.05);
        assert!((sd(&|d| d.psi_rad) - 0.1).abs() < 0.003);
        assert!(sd(&|d| d.r_radps) < 1e-12);
    }
}
