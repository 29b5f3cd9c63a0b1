//! Desired trajectories of the formation center q_cd(t), with analytic first and second
//! derivatives for the feed-forward of the center controller, eq. (44).

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// A desired center path, as written in a scenario's `[trajectory]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Trajectory {
    /// Straight line `q_cd(t) = start + velocity t` (the paper's first simulation).
    Line {
        /// Position at t = 0, m.
        start_m: [f64; 2],
        /// Constant velocity, m/s.
        velocity_mps: [f64; 2],
    },
    /// Sinusoid `q_cd(t) = offset + (speed t, amplitude sin(omega t + phase))`
    /// (the paper's second simulation: speed 1, amplitude 30, omega 0.1).
    Sinusoid {
        /// Speed along x, m/s.
        speed_mps: f64,
        /// Amplitude of the y oscillation, m.
        amplitude_m: f64,
        /// Angular frequency omega, rad/s.
        angular_frequency_radps: f64,
        /// Phase at t = 0, rad. Default 0.
        #[serde(default)]
        phase_rad: f64,
        /// Constant offset added to the path, m. Default (0, 0).
        #[serde(default)]
        offset_m: [f64; 2],
    },
}

/// Position, velocity and acceleration of the desired center at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CenterReference {
    /// q_cd, m.
    pub position_m: Vector2<f64>,
    /// q_cd_dot, m/s.
    pub velocity_mps: Vector2<f64>,
    /// q_cd_ddot, m/s^2.
    pub acceleration_mps2: Vector2<f64>,
}

impl Trajectory {
    /// The reference at time `t_s`.
    ///
    /// ```
    /// use approx::assert_relative_eq;
    /// use shoal_core::trajectory::Trajectory;
    /// let line = Trajectory::Line { start_m: [10.0, 10.0], velocity_mps: [1.0, 0.0] };
    /// assert_relative_eq!(line.at(5.0).position_m.x, 15.0);
    /// ```
    pub fn at(&self, t_s: f64) -> CenterReference {
        match *self {
            Trajectory::Line {
                start_m,
                velocity_mps,
            } => {
                let v = Vector2::from(velocity_mps);
                CenterReference {
                    position_m: Vector2::from(start_m) + v * t_s,
                    velocity_mps: v,
                    acceleration_mps2: Vector2::zeros(),
                }
            }
            Trajectory::Sinusoid {
                speed_mps,
                amplitude_m,
                angular_frequency_radps: w,
                phase_rad,
                offset_m,
            } => {
                let (s, c) = (w * t_s + phase_rad).sin_cos();
                CenterReference {
                    position_m: Vector2::from(offset_m)
                        + Vector2::new(speed_mps * t_s, amplitude_m * s),
                    velocity_mps: Vector2::new(speed_mps, amplitude_m * w * c),
                    acceleration_mps2: Vector2::new(0.0, -amplitude_m * w * w * s),
                }
            }
        }
    }

    /// Every number of the trajectory with its field name, for validation.
    pub fn numbers(&self) -> Vec<(&'static str, f64)> {
        match self {
            Trajectory::Line {
                start_m,
                velocity_mps,
            } => vec![
                ("start_m", start_m[0]),
                ("start_m", start_m[1]),
                ("velocity_mps", velocity_mps[0]),
                ("velocity_mps", velocity_mps[1]),
            ],
            Trajectory::Sinusoid {
                speed_mps,
                amplitude_m,
                angular_frequency_radps,
                phase_rad,
                offset_m,
            } => vec![
                ("speed_mps", *speed_mps),
                ("amplitude_m", *amplitude_m),
                ("angular_frequency_radps", *angular_frequency_radps),
                ("phase_rad", *phase_rad),
                ("offset_m", offset_m[0]),
                ("offset_m", offset_m[1]),
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sinusoid_derivatives_match_finite_differences() {
        let tr = Trajectory::Sinusoid {
            speed_mps: 1.0,
            amplitude_m: 30.0,
            angular_frequency_radps: 0.1,
            phase_rad: 0.3,
            offset_m: [1.0, -2.0],
        };
        let h = 1e-4;
        for t in [0.0, 3.7, 50.0, 123.4] {
            let (a, b, c) = (tr.at(t - h), tr.at(t), tr.at(t + h));
            let v_fd = (c.position_m - a.position_m) / (2.0 * h);
            let a_fd = (c.position_m - 2.0 * b.position_m + a.position_m) / (h * h);
            assert!((v_fd - b.velocity_mps).norm() < 1e-6);
            assert!((a_fd - b.acceleration_mps2).norm() < 1e-4);
        }
    }
}
