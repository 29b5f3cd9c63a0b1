//! [`Navigation`]: one vehicle's dead reckoning over its sensors, as an error state.
//!
//! The estimate is the true state plus errors that evolve as a real navigator's would: the
//! dead reckoning's drift `d` integrates the difference between the velocity the navigator
//! believes (its DVL sample rotated by its compass sample, both held between samples) and the
//! true ground velocity, `d_{k+1} = d_k + dt (R(psi_hat) v_hat - R(psi) v)`; with perfect
//! sensors it stays zero, so dead reckoning adds no error of its own. The position error is
//! `d` plus an offset the fixes set. The DVL's bias random-walks
//! (`velocity_random_walk_mps_per_sqrt_s`), so `e` grows as t^1.5 from it; a constant compass
//! bias b and a scale error s make it grow with the distance made good, `sqrt(s^2 + b^2)` per
//! metre. Fixes reset `e`: the GPS fix to its own noise at once; a USBL fix, measured at the
//! ping, reaches the vehicle later (over the acoustic link: in the broadcast of the ping's
//! frame, lost with it by the link's law and burst chain) and is applied as
//! `p_hat = z + (p_hat_now - p_hat_ping)`: the fix carried forward by the vehicle's own dead
//! reckoning since the ping.

use super::{steps_of_rate, SensingConfig, UsblConfig};
use crate::current::normal_pair;
use crate::link::LinkParams;
use crate::model::VehicleState;
use nalgebra::{Rotation2, Vector2};
use std::sync::Arc;

const SENSING_STREAM: u64 = 0x7365_6e73_0000_0000; // "sens"
/// What each draw of a vehicle's stream is (the low byte of its stream).
const CONSTANTS: u64 = 0;
const GPS_NOISE: u64 = 1;
const POSITION_NOISE: u64 = 2;
const DVL_NOISE: u64 = 3;
const COMPASS_GYRO_NOISE: u64 = 4;
const RANDOM_WALK: u64 = 5;
const DEVIATION_PHASE: u64 = 6;
const USBL_NOISE: u64 = 7;

/// The held samples of the sensors slower than the step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Held {
    psi_rad: f64,
    u_mps: f64,
    v_mps: f64,
    r_radps: f64,
}

/// A USBL fix on its way to the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PendingFix {
    /// The step from which the vehicle has it.
    arrives_at: u64,
    /// The fix's error, m.
    noise_m: Vector2<f64>,
    /// The dead reckoning's own drift at the ping, m.
    drift_at_ping_m: Vector2<f64>,
}

/// The acoustic link a USBL fix travels over, and the vehicle's index on it.
#[derive(Debug, Clone, PartialEq)]
struct FixLink {
    link: Arc<LinkParams>,
    index: usize,
}

/// One vehicle's navigation: its sensors' constant errors, its error state and held samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Navigation {
    config: SensingConfig,
    seed: u64,
    vehicle_id: u32,
    dt_s: f64,
    gps_steps: u64,
    usbl_steps: u64,
    dvl_steps: u64,
    compass_steps: u64,
    gyro_steps: u64,
    /// The compass bias b, rad, the DVL scale error s and the deviation's phase, rad.
    bias_rad: f64,
    scale: f64,
    deviation_phase_rad: f64,
    /// The DVL's random-walking bias, body frame, m/s.
    dvl_bias_mps: Vector2<f64>,
    /// The dead reckoning's drift since the start, never reset, world frame, m: the position
    /// error is this plus `offset_m`, which the fixes set.
    drift_m: Vector2<f64>,
    offset_m: Vector2<f64>,
    held: Held,
    pending: Vec<PendingFix>,
    fix_link: Option<FixLink>,
}

impl Navigation {
    /// The navigation of vehicle `vehicle_id` starting at a surveyed launch point (no error
    /// yet), with steps of `dt_s`. Its USBL fixes, if any, travel instantly until
    /// [`Navigation::over_link`] gives them a link.
    pub fn new(config: SensingConfig, seed: u64, vehicle_id: u32, dt_s: f64) -> Self {
        let (nb, ns) = normal_pair(seed, stream(vehicle_id, CONSTANTS), 0);
        let phase = crate::current::uniform(seed, stream(vehicle_id, DEVIATION_PHASE), 0);
        let every = |period_s: f64| {
            if period_s > 0.0 {
                (period_s / dt_s).round() as u64
            } else {
                0
            }
        };
        Self {
            config,
            seed,
            vehicle_id,
            dt_s,
            gps_steps: every(config.fix_period_s),
            usbl_steps: config.usbl.map_or(0, |u| every(u.period_s)),
            dvl_steps: steps_of_rate(config.dvl_rate_hz, dt_s),
            compass_steps: steps_of_rate(config.compass_rate_hz, dt_s),
            gyro_steps: steps_of_rate(config.gyro_rate_hz, dt_s),
            bias_rad: config.compass_bias_rad * nb,
            scale: config.dvl_scale_error * ns,
            deviation_phase_rad: phase * std::f64::consts::TAU,
            dvl_bias_mps: Vector2::zeros(),
            drift_m: Vector2::zeros(),
            offset_m: Vector2::zeros(),
            held: Held::default(),
            pending: Vec::new(),
            fix_link: None,
        }
    }

    /// Its USBL fixes travel over `link` (the vehicle is its `index`-th): in the broadcast of
    /// the ping's step, lost with it.
    pub fn over_link(&mut self, link: Arc<LinkParams>, index: usize) {
        self.fix_link = Some(FixLink { link, index });
    }

    /// True if the estimate needs the current at the vehicle (a water-tracking DVL).
    pub fn needs_current(&self) -> bool {
        self.water_tracking()
    }

    fn water_tracking(&self) -> bool {
        self.config
            .dvl_max_altitude_m
            .is_some_and(|max| self.config.altitude_m > max)
    }

    fn pair(&self, what: u64, k: u64) -> Vector2<f64> {
        let (a, b) = normal_pair(self.seed, stream(self.vehicle_id, what), k);
        Vector2::new(a, b)
    }

    /// The sensors' samples at step k, taken now (true state `x`, current `current_mps`).
    fn sample(&self, k: u64, x: &VehicleState, current_mps: Vector2<f64>) -> Held {
        let c = &self.config;
        let mut held = self.held;
        if k.is_multiple_of(self.compass_steps) {
            let deviation = c.compass_deviation_rad * (x.psi_rad + self.deviation_phase_rad).sin();
            let noise = self.pair(COMPASS_GYRO_NOISE, k);
            held.psi_rad = x.psi_rad + self.bias_rad + deviation + c.heading_noise_rad * noise.x;
        }
        if k.is_multiple_of(self.dvl_steps) {
            let ground = Vector2::new(x.u_mps, x.v_mps);
            let seen = if self.water_tracking() {
                // Through the water: the current's share of the ground velocity is invisible.
                ground - Rotation2::new(x.psi_rad).inverse() * current_mps
            } else {
                ground
            };
            let v = (1.0 + self.scale) * seen
                + self.dvl_bias_mps
                + c.speed_noise_mps * self.pair(DVL_NOISE, k);
            held.u_mps = v.x;
            held.v_mps = v.y;
        }
        if k.is_multiple_of(self.gyro_steps) {
            let noise = self.pair(COMPASS_GYRO_NOISE, k);
            held.r_radps = x.r_radps + c.gyro_noise_radps * noise.y;
        }
        held
    }

    /// The vehicle's estimate of its state `x` at step k, `current_mps` the world current at
    /// it (used only by a water-tracking DVL). A pure function: asked twice, the same answer;
    /// exact (bit for bit) when sensing is exact.
    pub fn estimate(&self, k: u64, x: &VehicleState, current_mps: Vector2<f64>) -> VehicleState {
        if self.config.is_exact() {
            return *x;
        }
        let s = self.sample(k, x, current_mps);
        let e = self.error_at(k) + self.config.position_noise_m * self.pair(POSITION_NOISE, k);
        VehicleState {
            x_m: x.x_m + e.x,
            y_m: x.y_m + e.y,
            psi_rad: s.psi_rad,
            u_mps: s.u_mps,
            v_mps: s.v_mps,
            r_radps: s.r_radps,
        }
    }

    /// The position error at step k once the fixes due at k are in.
    fn error_at(&self, k: u64) -> Vector2<f64> {
        self.drift_m + self.offset_at(k)
    }

    /// The offset of the position error from the drift at step k, once its fixes are in: a
    /// fix z of the ping at step j carried to k by dead reckoning is
    /// `z + (p_hat_k - p_hat_j)`, whose error is the fix's plus the drift since j.
    fn offset_at(&self, k: u64) -> Vector2<f64> {
        let mut offset = self.offset_m;
        if self.gps_steps > 0 && k > 0 && k.is_multiple_of(self.gps_steps) {
            offset = self.config.fix_noise_m * self.pair(GPS_NOISE, k) - self.drift_m;
        }
        for fix in self.pending.iter().filter(|f| f.arrives_at == k) {
            offset = fix.noise_m - fix.drift_at_ping_m;
        }
        offset
    }

    /// Closes step k: takes its fixes and samples, pings if a USBL fix is due, and integrates
    /// the dead-reckoning error and the DVL's bias over the step.
    pub fn advance(&mut self, k: u64, x: &VehicleState, current_mps: Vector2<f64>) {
        if self.config.is_exact() {
            return;
        }
        self.offset_m = self.offset_at(k);
        self.pending.retain(|f| f.arrives_at > k);
        self.held = self.sample(k, x, current_mps);
        if let Some(usbl) = self.config.usbl {
            if self.usbl_steps > 0 && k > 0 && k.is_multiple_of(self.usbl_steps) {
                self.ping(k, x, &usbl);
            }
        }
        let believed =
            Rotation2::new(self.held.psi_rad) * Vector2::new(self.held.u_mps, self.held.v_mps);
        let true_mps = Rotation2::new(x.psi_rad) * Vector2::new(x.u_mps, x.v_mps);
        self.drift_m += self.dt_s * (believed - true_mps);
        let walk = self.config.velocity_random_walk_mps_per_sqrt_s;
        if walk > 0.0 {
            self.dvl_bias_mps += walk * self.dt_s.sqrt() * self.pair(RANDOM_WALK, k);
        }
    }

    /// The USBL measures the vehicle at step k; the fix reaches it over the water (and the
    /// link), or is lost.
    fn ping(&mut self, k: u64, x: &VehicleState, usbl: &UsblConfig) {
        let to = Vector2::new(usbl.transceiver_m[0], usbl.transceiver_m[1]);
        let horizontal_m = (x.position_m() - to).norm();
        let (slant_m, delay_s) = match &self.fix_link {
            Some(f) => {
                let slant = f.link.slant_m(horizontal_m, true);
                match f.link.fix(f.index, k, slant) {
                    Some(delay_s) => (slant, delay_s),
                    None => return,
                }
            }
            // No modem: the fix still comes at the speed of sound.
            None => (
                horizontal_m,
                horizontal_m / crate::link::DEFAULT_SOUND_SPEED_MPS,
            ),
        };
        let sigma_m = usbl.noise_m + usbl.noise_per_m * slant_m;
        // At the first step at or after its arrival (never the ping's own step).
        let steps = ((delay_s / self.dt_s) - 1e-9).ceil().max(1.0) as u64;
        self.pending.push(PendingFix {
            arrives_at: k + steps,
            noise_m: sigma_m * self.pair(USBL_NOISE, k),
            drift_at_ping_m: self.drift_m,
        });
    }

    /// A restarted vehicle: its navigation starts afresh from a fix where it is.
    pub fn restart_at(&mut self) {
        self.offset_m = -self.drift_m;
        self.dvl_bias_mps = Vector2::zeros();
        self.pending.clear();
    }

    /// The compass bias b, rad, and the DVL scale error s drawn for this vehicle.
    pub fn constant_errors(&self) -> (f64, f64) {
        (self.bias_rad, self.scale)
    }
}

/// The stream of vehicle `vehicle_id`'s draws of kind `what`.
fn stream(vehicle_id: u32, what: u64) -> u64 {
    SENSING_STREAM + ((vehicle_id as u64) << 8) + what
}
