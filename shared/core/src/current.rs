//! Ocean currents: the `[current]` table of a scenario ([`CurrentConfig`]) and the world-frame
//! current each vehicle feels ([`CurrentProcess`]), a pure function of the scenario, its
//! `seed`, the step and the vehicle's position.
//!
//! Kinds: constant; a slowly varying one whose speed and direction are bounded first-order
//! Gauss-Markov processes (seeded); and two spatial fields, a linear shear and a Rankine
//! vortex, so that the vehicles of one formation feel different currents. Over one step the
//! vehicle model sees the water as a [`CurrentField`]: its velocity, gradient and time rate
//! ([`WaterMotion`]) wherever the integrator asks ([`crate::model::step_in_field`]).
//!
//! The random numbers come from SplitMix64 keyed by (seed, step), written out here rather than
//! taken from a crate: the stream is part of the log format (a scenario and seed must give the
//! same bytes in every version), so it must never change under a dependency update.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// The `[current]` table. Directions are where the water flows *to*, counterclockwise from
/// world +x. Default: none (the paper's still water).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum CurrentConfig {
    /// Still water.
    #[default]
    None,
    /// The same current everywhere, always.
    Constant {
        /// Speed, m/s.
        speed_mps: f64,
        /// Direction, rad.
        direction_rad: f64,
    },
    /// Speed and direction each a first-order Gauss-Markov process around its mean,
    /// `x_{k+1} = m + (x_k - m) e^{-h/T} + sigma sqrt(1 - e^{-2h/T}) n_k` (the exact
    /// discretisation, stationary standard deviation sigma), starting at the mean, the speed
    /// held within [`min_speed_mps`, `max_speed_mps`] as Fossen's MSS bounds it (`V_c =
    /// sat(V_c, V_min, V_max)` after each step); the same at every vehicle. Between steps
    /// the current moves linearly to the next step's value, so the vehicle feels its rate.
    GaussMarkov {
        /// Mean speed, m/s.
        mean_speed_mps: f64,
        /// Mean direction, rad.
        mean_direction_rad: f64,
        /// Standard deviation of the speed, m/s.
        speed_sigma_mps: f64,
        /// Standard deviation of the direction, rad.
        direction_sigma_rad: f64,
        /// Correlation time T, s.
        time_constant_s: f64,
        /// Lowest speed, m/s. Default: the mean less three sigma, and at least 0.
        #[serde(default)]
        min_speed_mps: Option<f64>,
        /// Highest speed, m/s. Default: the mean plus three sigma.
        #[serde(default)]
        max_speed_mps: Option<f64>,
    },
    /// A current along `direction_rad` whose speed grows across it:
    /// `speed + gradient * (n . p)`, n the unit vector 90 degrees counterclockwise of the flow.
    Shear {
        /// Speed at the line through the origin, m/s.
        speed_mps: f64,
        /// Direction, rad.
        direction_rad: f64,
        /// Speed gained per metre across the flow, 1/s.
        gradient_per_s: f64,
    },
    /// A Rankine vortex: solid-body rotation inside `core_radius_m`, tangential speed
    /// Gamma / (2 pi r) outside it (counterclockwise for Gamma > 0).
    Vortex {
        /// Its centre, world m.
        center_m: [f64; 2],
        /// Circulation Gamma, m^2/s.
        circulation_m2ps: f64,
        /// Core radius, m.
        core_radius_m: f64,
    },
}

impl CurrentConfig {
    /// True for still water (no current column in the logs).
    pub fn is_none(&self) -> bool {
        matches!(self, Self::None)
    }

    /// The table's numbers by field name (for the scenario's finiteness and size checks).
    pub fn numbers(&self) -> Vec<(&'static str, f64)> {
        match *self {
            Self::None => Vec::new(),
            Self::Constant {
                speed_mps,
                direction_rad,
            } => vec![("speed_mps", speed_mps), ("direction_rad", direction_rad)],
            Self::GaussMarkov {
                mean_speed_mps,
                mean_direction_rad,
                speed_sigma_mps,
                direction_sigma_rad,
                time_constant_s,
                min_speed_mps,
                max_speed_mps,
            } => {
                let mut v = vec![
                    ("mean_speed_mps", mean_speed_mps),
                    ("mean_direction_rad", mean_direction_rad),
                    ("speed_sigma_mps", speed_sigma_mps),
                    ("direction_sigma_rad", direction_sigma_rad),
                    ("time_constant_s", time_constant_s),
                ];
                v.extend(min_speed_mps.map(|x| ("min_speed_mps", x)));
                v.extend(max_speed_mps.map(|x| ("max_speed_mps", x)));
                v
            }
            Self::Shear {
                speed_mps,
                direction_rad,
                gradient_per_s,
            } => vec![
                ("speed_mps", speed_mps),
                ("direction_rad", direction_rad),
                ("gradient_per_s", gradient_per_s),
            ],
            Self::Vortex {
                center_m,
                circulation_m2ps,
                core_radius_m,
            } => vec![
                ("center_m", center_m[0]),
                ("center_m", center_m[1]),
                ("circulation_m2ps", circulation_m2ps),
                ("core_radius_m", core_radius_m),
            ],
        }
    }

    /// Checks the values a finite number may still not take: (field, reason).
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let positive = |field: &'static str, x: f64| {
            if x > 0.0 {
                Ok(())
            } else {
                Err((field, format!("must be > 0, got {x}")))
            }
        };
        let non_negative = |field: &'static str, x: f64| {
            if x >= 0.0 {
                Ok(())
            } else {
                Err((field, format!("must be >= 0, got {x}")))
            }
        };
        match *self {
            Self::None | Self::Shear { .. } => Ok(()),
            Self::Constant { speed_mps, .. } => non_negative("speed_mps", speed_mps),
            Self::GaussMarkov {
                mean_speed_mps,
                speed_sigma_mps,
                direction_sigma_rad,
                time_constant_s,
                min_speed_mps,
                ..
            } => {
                non_negative("mean_speed_mps", mean_speed_mps)?;
                non_negative("speed_sigma_mps", speed_sigma_mps)?;
                non_negative("direction_sigma_rad", direction_sigma_rad)?;
                positive("time_constant_s", time_constant_s)?;
                if let Some(low) = min_speed_mps {
                    non_negative("min_speed_mps", low)?;
                }
                let (low, high) = self.speed_bounds_mps();
                if !(low <= mean_speed_mps && mean_speed_mps <= high) {
                    return Err((
                        if min_speed_mps.is_some_and(|l| l > mean_speed_mps) {
                            "min_speed_mps"
                        } else {
                            "max_speed_mps"
                        },
                        format!("the bounds [{low}, {high}] m/s must hold the mean speed {mean_speed_mps} m/s"),
                    ));
                }
                Ok(())
            }
            Self::Vortex { core_radius_m, .. } => positive("core_radius_m", core_radius_m),
        }
    }
}

impl CurrentConfig {
    /// The Gauss-Markov speed's bounds [low, high], m/s (the defaults filled in); (0, inf)
    /// for the other kinds.
    pub fn speed_bounds_mps(&self) -> (f64, f64) {
        match *self {
            Self::GaussMarkov {
                mean_speed_mps,
                speed_sigma_mps,
                min_speed_mps,
                max_speed_mps,
                ..
            } => (
                min_speed_mps.unwrap_or((mean_speed_mps - 3.0 * speed_sigma_mps).max(0.0)),
                max_speed_mps.unwrap_or(mean_speed_mps + 3.0 * speed_sigma_mps),
            ),
            _ => (0.0, f64::INFINITY),
        }
    }
}

/// The water's motion at one point and time, world frame: what the vehicle model needs of a
/// current (Fossen 2021, sec. 10.3, extended to a non-uniform, unsteady current).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WaterMotion {
    /// Velocity V_c, m/s.
    pub velocity_mps: Vector2<f64>,
    /// Gradient `J[i][j] = d V_i / d x_j`, 1/s.
    pub gradient_per_s: nalgebra::Matrix2<f64>,
    /// Time rate `d V / d t` at the point, m/s^2.
    pub rate_mps2: Vector2<f64>,
}

impl WaterMotion {
    /// The water's own turn rate omega_c = curl(V_c) / 2, rad/s (positive counterclockwise).
    pub fn turn_rate_radps(&self) -> f64 {
        0.5 * (self.gradient_per_s[(1, 0)] - self.gradient_per_s[(0, 1)])
    }

    /// True when the water is uniform and steady here (no gradient, no rate): the constant
    /// current of the simpler model.
    pub fn is_uniform_and_steady(&self) -> bool {
        self.gradient_per_s == nalgebra::Matrix2::zeros() && self.rate_mps2 == Vector2::zeros()
    }

    /// The rate of the current along a path with world velocity `p_dot`:
    /// `dV/dt = dV/dt|_point + J p_dot`, m/s^2.
    pub fn rate_along_mps2(&self, p_dot_mps: Vector2<f64>) -> Vector2<f64> {
        self.rate_mps2 + self.gradient_per_s * p_dot_mps
    }
}

/// The current over one step: uniform (moving linearly from its value at the step's start by
/// a constant rate), or one of the spatial fields.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CurrentField {
    /// The same everywhere: `start + rate t`, t from the step's start.
    Uniform {
        /// The current at the step's start, m/s.
        start_mps: Vector2<f64>,
        /// Its rate over the step, m/s^2.
        rate_mps2: Vector2<f64>,
    },
    /// A [`CurrentConfig::Shear`] or [`CurrentConfig::Vortex`]: steady, varying in space.
    Spatial(CurrentConfig),
}

impl CurrentField {
    /// Still water.
    pub const STILL: Self = Self::Uniform {
        start_mps: Vector2::new(0.0, 0.0),
        rate_mps2: Vector2::new(0.0, 0.0),
    };

    /// True for still water over the whole step.
    pub fn is_still(&self) -> bool {
        *self == Self::STILL
    }

    /// The water at world position `p_m`, `t_s` after the step's start.
    pub fn at(&self, p_m: Vector2<f64>, t_s: f64) -> WaterMotion {
        match *self {
            Self::Uniform {
                start_mps,
                rate_mps2,
            } => WaterMotion {
                velocity_mps: if t_s == 0.0 {
                    start_mps
                } else {
                    start_mps + rate_mps2 * t_s
                },
                gradient_per_s: nalgebra::Matrix2::zeros(),
                rate_mps2,
            },
            Self::Spatial(config) => spatial_motion(&config, p_m),
        }
    }
}

/// The velocity and gradient of a shear or a vortex at `p_m` (zero for the other kinds).
fn spatial_motion(config: &CurrentConfig, p_m: Vector2<f64>) -> WaterMotion {
    match *config {
        CurrentConfig::Shear {
            speed_mps,
            direction_rad,
            gradient_per_s,
        } => {
            let (s, c) = direction_rad.sin_cos();
            let across = -s * p_m.x + c * p_m.y;
            let flow = Vector2::new(c, s);
            let normal = Vector2::new(-s, c);
            WaterMotion {
                velocity_mps: flow * (speed_mps + gradient_per_s * across),
                gradient_per_s: flow * normal.transpose() * gradient_per_s,
                rate_mps2: Vector2::zeros(),
            }
        }
        CurrentConfig::Vortex {
            center_m,
            circulation_m2ps,
            core_radius_m,
        } => {
            let d = p_m - Vector2::new(center_m[0], center_m[1]);
            let r = d.norm();
            let two_pi = 2.0 * std::f64::consts::PI;
            if r < core_radius_m {
                // Solid-body rotation at omega = Gamma / (2 pi R^2).
                let omega = circulation_m2ps / (two_pi * core_radius_m * core_radius_m);
                WaterMotion {
                    velocity_mps: Vector2::new(-omega * d.y, omega * d.x),
                    gradient_per_s: nalgebra::Matrix2::new(0.0, -omega, omega, 0.0),
                    rate_mps2: Vector2::zeros(),
                }
            } else {
                // The potential vortex Gamma / (2 pi) (-y, x) / r^2: irrotational, its
                // gradient symmetric.
                let omega = circulation_m2ps / (two_pi * r * r);
                let g = omega / (r * r);
                WaterMotion {
                    velocity_mps: Vector2::new(-omega * d.y, omega * d.x),
                    gradient_per_s: nalgebra::Matrix2::new(
                        2.0 * d.x * d.y * g,
                        (d.y * d.y - d.x * d.x) * g,
                        (d.y * d.y - d.x * d.x) * g,
                        -2.0 * d.x * d.y * g,
                    ),
                    rate_mps2: Vector2::zeros(),
                }
            }
        }
        _ => WaterMotion::default(),
    }
}

/// SplitMix64's finaliser: a well-mixed 64-bit value of `x`.
fn mix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// A uniform number in (0, 1) from (seed, stream, index), deterministic and stateless.
pub fn uniform(seed: u64, stream: u64, index: u64) -> f64 {
    let bits = mix64(seed ^ mix64(stream.wrapping_add(mix64(index))));
    ((bits >> 11) as f64 + 0.5) / (1u64 << 53) as f64
}

/// A pair of independent standard normal numbers from (seed, stream, index) (Box-Muller).
pub fn normal_pair(seed: u64, stream: u64, index: u64) -> (f64, f64) {
    let u1 = uniform(seed, stream, 2 * index);
    let u2 = uniform(seed, stream, 2 * index + 1);
    let r = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (2.0 * std::f64::consts::PI * u2).sin_cos();
    (r * c, r * s)
}

/// The random stream of the current (streams keep the users of one seed independent).
const CURRENT_STREAM: u64 = 0x6375_7272; // "curr"

/// The current of a scenario as one vehicle samples it, step by step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurrentProcess {
    /// The table.
    pub config: CurrentConfig,
    /// The scenario's seed.
    pub seed: u64,
    /// Step h, s.
    pub dt_s: f64,
    /// Gauss-Markov state: the step it is at, and speed and direction there.
    step: u64,
    speed_mps: f64,
    direction_rad: f64,
}

impl CurrentProcess {
    /// The process at step 0.
    pub fn new(config: CurrentConfig, seed: u64, dt_s: f64) -> Self {
        let (speed_mps, direction_rad) = match config {
            CurrentConfig::GaussMarkov {
                mean_speed_mps,
                mean_direction_rad,
                ..
            } => (mean_speed_mps, mean_direction_rad),
            _ => (0.0, 0.0),
        };
        Self {
            config,
            seed,
            dt_s,
            step: 0,
            speed_mps,
            direction_rad,
        }
    }

    /// The world-frame current, m/s, at step `k` and world position `p_m`. Steps may only be
    /// asked in increasing order for the cheap path; an earlier step restarts the process
    /// (a restarted vehicle resumes at any step, with the same values).
    pub fn at(&mut self, k: u64, p_m: Vector2<f64>) -> Vector2<f64> {
        let along = |speed: f64, direction: f64| {
            let (s, c) = direction.sin_cos();
            Vector2::new(speed * c, speed * s)
        };
        match self.config {
            CurrentConfig::None => Vector2::zeros(),
            CurrentConfig::Constant {
                speed_mps,
                direction_rad,
            } => along(speed_mps, direction_rad),
            CurrentConfig::GaussMarkov {
                mean_speed_mps,
                mean_direction_rad,
                speed_sigma_mps,
                direction_sigma_rad,
                time_constant_s,
                ..
            } => {
                if k < self.step {
                    *self = Self::new(self.config, self.seed, self.dt_s);
                }
                let decay = (-self.dt_s / time_constant_s).exp();
                let spread = (1.0 - decay * decay).sqrt();
                let (low, high) = self.config.speed_bounds_mps();
                while self.step < k {
                    let (n1, n2) = normal_pair(self.seed, CURRENT_STREAM, self.step);
                    self.speed_mps = (mean_speed_mps
                        + (self.speed_mps - mean_speed_mps) * decay
                        + speed_sigma_mps * spread * n1)
                        .clamp(low, high);
                    self.direction_rad = mean_direction_rad
                        + (self.direction_rad - mean_direction_rad) * decay
                        + direction_sigma_rad * spread * n2;
                    self.step += 1;
                }
                along(self.speed_mps, self.direction_rad)
            }
            CurrentConfig::Shear { .. } | CurrentConfig::Vortex { .. } => {
                spatial_motion(&self.config, p_m).velocity_mps
            }
        }
    }

    /// The current over step `k` as the vehicle model sees it: a uniform current moving to
    /// its value at step k + 1 (constant, Gauss-Markov), or the spatial field.
    pub fn field(&mut self, k: u64) -> CurrentField {
        match self.config {
            CurrentConfig::None => CurrentField::STILL,
            CurrentConfig::Constant { .. } => CurrentField::Uniform {
                start_mps: self.at(k, Vector2::zeros()),
                rate_mps2: Vector2::zeros(),
            },
            CurrentConfig::GaussMarkov { .. } => {
                let start_mps = self.at(k, Vector2::zeros());
                // A copy looks one step ahead, so the process itself stays at k.
                let next = { *self }.at(k + 1, Vector2::zeros());
                CurrentField::Uniform {
                    start_mps,
                    rate_mps2: (next - start_mps) / self.dt_s,
                }
            }
            CurrentConfig::Shear { .. } | CurrentConfig::Vortex { .. } => {
                CurrentField::Spatial(self.config)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn gauss_markov() -> CurrentConfig {
        CurrentConfig::GaussMarkov {
            mean_speed_mps: 0.3,
            mean_direction_rad: 1.0,
            speed_sigma_mps: 0.1,
            direction_sigma_rad: 0.2,
            time_constant_s: 20.0,
            min_speed_mps: None,
            max_speed_mps: None,
        }
    }

    #[test]
    fn the_gauss_markov_current_has_its_stated_mean_and_spread_and_one_seed_one_series() {
        let mut a = CurrentProcess::new(gauss_markov(), 7, 0.1);
        let (mut sum, mut sum2, n) = (0.0, 0.0, 200_000u64);
        for k in 0..n {
            let c = a.at(k, Vector2::zeros());
            let speed = c.norm();
            sum += speed;
            sum2 += speed * speed;
        }
        let mean = sum / n as f64;
        let sd = (sum2 / n as f64 - mean * mean).sqrt();
        // 20 000 s over T = 20 s: ~1000 independent samples, so ~3 % on the mean's spread.
        assert!((mean - 0.3).abs() < 0.02, "mean {mean}");
        assert!((sd - 0.1).abs() < 0.02, "sd {sd}");
        // One seed, one series, whichever order the steps are asked in.
        let mut b = CurrentProcess::new(gauss_markov(), 7, 0.1);
        let late = b.at(5000, Vector2::zeros());
        let early = b.at(10, Vector2::zeros());
        let mut c = CurrentProcess::new(gauss_markov(), 7, 0.1);
        assert_eq!(c.at(10, Vector2::zeros()), early);
        assert_eq!(c.at(5000, Vector2::zeros()), late);
        let mut other = CurrentProcess::new(gauss_markov(), 8, 0.1);
        assert_ne!(
            other.at(5000, Vector2::zeros()),
            late,
            "another seed, another series"
        );
    }

    #[test]
    fn the_gauss_markov_speed_stays_within_its_bounds_as_mss_holds_it() {
        let cfg = CurrentConfig::GaussMarkov {
            mean_speed_mps: 0.2,
            mean_direction_rad: 0.0,
            speed_sigma_mps: 0.3,
            direction_sigma_rad: 0.1,
            time_constant_s: 5.0,
            min_speed_mps: None,
            max_speed_mps: Some(0.5),
        };
        assert_eq!(
            cfg.speed_bounds_mps(),
            (0.0, 0.5),
            "the floor defaults to 0"
        );
        assert_eq!(cfg.validate(), Ok(()));
        let mut p = CurrentProcess::new(cfg, 3, 0.1);
        let (mut low, mut high) = (0usize, 0usize);
        for k in 0..50_000 {
            let speed = p.at(k, Vector2::zeros()).norm();
            assert!((0.0..=0.5 + 1e-12).contains(&speed), "step {k}: {speed}");
            low += usize::from(speed == 0.0);
            high += usize::from((speed - 0.5).abs() < 1e-12);
        }
        assert!(
            low > 100 && high > 100,
            "the bounds are reached: {low}, {high}"
        );
        // The field over a step moves linearly to the next step's value.
        let mut p = CurrentProcess::new(cfg, 3, 0.1);
        let CurrentField::Uniform {
            start_mps,
            rate_mps2,
        } = p.field(40)
        else {
            panic!("uniform")
        };
        let next = p.at(41, Vector2::zeros());
        assert!((start_mps + rate_mps2 * 0.1 - next).norm() < 1e-12);
        let bad = CurrentConfig::GaussMarkov {
            mean_speed_mps: 0.2,
            mean_direction_rad: 0.0,
            speed_sigma_mps: 0.3,
            direction_sigma_rad: 0.1,
            time_constant_s: 5.0,
            min_speed_mps: Some(0.3),
            max_speed_mps: None,
        };
        assert_eq!(bad.validate().unwrap_err().0, "min_speed_mps");
    }

    #[test]
    fn the_gradient_of_each_field_is_its_velocitys_finite_difference() {
        let fields = [
            CurrentConfig::Shear {
                speed_mps: 0.2,
                direction_rad: 0.7,
                gradient_per_s: 0.02,
            },
            CurrentConfig::Vortex {
                center_m: [5.0, -2.0],
                circulation_m2ps: 30.0,
                core_radius_m: 8.0,
            },
        ];
        for cfg in fields {
            let field = CurrentField::Spatial(cfg);
            for p in [
                Vector2::new(1.0, 2.0),
                Vector2::new(-20.0, 14.0),
                Vector2::new(30.0, 3.0),
            ] {
                let w = field.at(p, 0.0);
                let h = 1e-6;
                for j in 0..2 {
                    let mut dp = Vector2::zeros();
                    dp[j] = h;
                    let fd = (field.at(p + dp, 0.0).velocity_mps
                        - field.at(p - dp, 0.0).velocity_mps)
                        / (2.0 * h);
                    for i in 0..2 {
                        assert!(
                            (w.gradient_per_s[(i, j)] - fd[i]).abs() < 1e-7,
                            "{cfg:?} at {p}: J{i}{j}"
                        );
                    }
                }
                let mut process = CurrentProcess::new(cfg, 0, 0.01);
                assert_eq!(
                    process.at(0, p),
                    w.velocity_mps,
                    "the logged current is the field's"
                );
            }
        }
        // The shear turns the water at -gradient / 2; the vortex core at Gamma / (2 pi R^2).
        let shear = CurrentField::Spatial(fields[0]).at(Vector2::zeros(), 0.0);
        assert!((shear.turn_rate_radps() + 0.01).abs() < 1e-15);
        let core = CurrentField::Spatial(fields[1]).at(Vector2::new(5.0, -1.0), 0.0);
        assert!(
            (core.turn_rate_radps() - 30.0 / (2.0 * std::f64::consts::PI * 64.0)).abs() < 1e-12
        );
    }

    proptest! {
        #[test]
        fn a_shear_differs_only_across_the_flow(along in -50.0..50.0f64, across in -50.0..50.0f64, d in -3.0..3.0f64) {
            let cfg = CurrentConfig::Shear { speed_mps: 0.2, direction_rad: d, gradient_per_s: 0.01 };
            let mut p = CurrentProcess::new(cfg, 0, 0.01);
            let (s, c) = d.sin_cos();
            let at = |a: f64, b: f64| Vector2::new(a * c - b * s, a * s + b * c);
            let v = p.at(0, at(along, across));
            let v0 = p.at(0, at(0.0, across));
            prop_assert!((v - v0).norm() < 1e-12);
            prop_assert!((v.norm() - (0.2 + 0.01 * across).abs()).abs() < 1e-12);
        }

        #[test]
        fn a_vortex_turns_about_its_centre_and_is_continuous_at_its_core(x in -40.0..40.0f64, y in -40.0..40.0f64) {
            let cfg = CurrentConfig::Vortex { center_m: [5.0, -2.0], circulation_m2ps: 30.0, core_radius_m: 8.0 };
            let mut p = CurrentProcess::new(cfg, 0, 0.01);
            let d = Vector2::new(x - 5.0, y + 2.0);
            let v = p.at(0, Vector2::new(x, y));
            prop_assert!(v.dot(&d).abs() < 1e-9, "tangential");
            let r = d.norm();
            let want = if r < 8.0 { 30.0 * r / (2.0 * std::f64::consts::PI * 64.0) } else { 30.0 / (2.0 * std::f64::consts::PI * r) };
            prop_assert!((v.norm() - want).abs() < 1e-9);
        }
    }
}
