//! What a vehicle knows of its own state: the `[sensing]` table ([`SensingConfig`]) and the
//! navigation that the vehicle's own loops use and that it reports ([`Navigation`], dead
//! reckoning from its sensors with their errors as processes, and position fixes).
//!
//! The sensors sample at their own rates and hold between samples: a DVL (body velocity, with a
//! scale error, white noise and a bias that random-walks; bottom-locked up to a maximum
//! altitude, water-tracking above it, where it measures the velocity through the water and
//! dead reckoning drifts with the current), a compass (a constant bias, a deviation that varies
//! with heading, white noise) and a gyro (white noise on r). Dead reckoning integrates the DVL's
//! velocity along the compass's heading. Fixes reset it: a periodic one at the true position
//! (a surfacing GPS: instant, its own noise), and USBL fixes from a transceiver, whose error
//! grows with the slant range and which travel over the acoustic link (in the broadcast's slot,
//! delayed by the sound's travel, lost by the link's loss law), applied where the vehicle was
//! when it was pinged. Every draw is keyed by (seed, vehicle, step), so a vehicle's navigation
//! is the same in every mode.

mod navigation;
#[cfg(test)]
mod tests;

pub use navigation::Navigation;
use serde::{Deserialize, Serialize};

/// USBL position fixes from a transceiver (on the coordinator's vessel, say).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UsblConfig {
    /// The transceiver's world position, m.
    pub transceiver_m: [f64; 2],
    /// A fix of each vehicle every this many seconds, s: a multiple of dt; over an acoustic
    /// link, of its frame (the fix rides the broadcast).
    pub period_s: f64,
    /// The fix's error on each coordinate at zero range, m.
    pub noise_m: f64,
    /// The fix's error growing with the slant range: this fraction of it, per coordinate (a
    /// USBL's angular error: 0.002 is 0.2 % of range).
    pub noise_per_m: f64,
}

/// The `[sensing]` table. Every error figure is a standard deviation, every rate in Hz (0: at
/// every step); all zero (the default): the vehicle knows its state exactly (the paper's).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensingConfig {
    /// White noise on each reported position coordinate, m.
    pub position_noise_m: f64,
    /// White noise on each compass sample, rad.
    pub heading_noise_rad: f64,
    /// White noise on each DVL sample of the surge and sway speeds, m/s.
    pub speed_noise_mps: f64,
    /// Compass bias, drawn once per vehicle, rad (0.01 rad = 0.6 deg: 1 % of the distance).
    pub compass_bias_rad: f64,
    /// Compass deviation: a bias `d sin(psi + phi)` that varies with the heading (phi drawn
    /// once per vehicle), amplitude d, rad.
    pub compass_deviation_rad: f64,
    /// DVL scale error, drawn once per vehicle (0.003: 0.3 % of the distance).
    pub dvl_scale_error: f64,
    /// The DVL's velocity bias random walk, each axis, m/s per sqrt(s): integrated into dead
    /// reckoning, a position error growing as t^1.5.
    pub velocity_random_walk_mps_per_sqrt_s: f64,
    /// White noise on the gyro's yaw rate, rad/s.
    pub gyro_noise_radps: f64,
    /// The DVL's sample rate, Hz (0: every step).
    pub dvl_rate_hz: f64,
    /// The compass's sample rate, Hz (0: every step).
    pub compass_rate_hz: f64,
    /// The gyro's sample rate, Hz (0: every step).
    pub gyro_rate_hz: f64,
    /// The vehicles' altitude over the bottom, m (with `dvl_max_altitude_m`).
    pub altitude_m: f64,
    /// The DVL holds bottom lock up to this altitude, m; above it, it water-tracks. Default:
    /// none (always bottom-locked).
    pub dvl_max_altitude_m: Option<f64>,
    /// A position fix every this many seconds (0: none), s; a multiple of dt.
    pub fix_period_s: f64,
    /// The fix's own error on each coordinate, m.
    pub fix_noise_m: f64,
    /// USBL fixes: `{ transceiver_m, period_s, noise_m, noise_per_m }`. Default: none.
    pub usbl: Option<UsblConfig>,
}

impl SensingConfig {
    /// True if the vehicles know their state exactly.
    pub fn is_exact(&self) -> bool {
        *self == Self::default()
    }

    /// The table's numbers by field name.
    pub fn numbers(&self) -> Vec<(&'static str, f64)> {
        let mut v = vec![
            ("position_noise_m", self.position_noise_m),
            ("heading_noise_rad", self.heading_noise_rad),
            ("speed_noise_mps", self.speed_noise_mps),
            ("compass_bias_rad", self.compass_bias_rad),
            ("compass_deviation_rad", self.compass_deviation_rad),
            ("dvl_scale_error", self.dvl_scale_error),
            (
                "velocity_random_walk_mps_per_sqrt_s",
                self.velocity_random_walk_mps_per_sqrt_s,
            ),
            ("gyro_noise_radps", self.gyro_noise_radps),
            ("dvl_rate_hz", self.dvl_rate_hz),
            ("compass_rate_hz", self.compass_rate_hz),
            ("gyro_rate_hz", self.gyro_rate_hz),
            ("altitude_m", self.altitude_m),
            ("fix_period_s", self.fix_period_s),
            ("fix_noise_m", self.fix_noise_m),
        ];
        v.extend(self.dvl_max_altitude_m.map(|x| ("dvl_max_altitude_m", x)));
        if let Some(u) = &self.usbl {
            v.extend([
                ("usbl.period_s", u.period_s),
                ("usbl.noise_m", u.noise_m),
                ("usbl.noise_per_m", u.noise_per_m),
            ]);
        }
        v
    }

    /// Checks the values (finite, >= 0, the periods whole numbers of steps, a rate's period a
    /// whole number of steps): (field, why).
    pub fn validate(&self, dt_s: f64) -> Result<(), (&'static str, String)> {
        for (field, x) in self.numbers() {
            if !(x.is_finite() && x >= 0.0) {
                return Err((field, format!("must be a finite number >= 0, got {x}")));
            }
        }
        if let Some(u) = &self.usbl {
            if !(u.transceiver_m[0].is_finite() && u.transceiver_m[1].is_finite()) {
                return Err((
                    "usbl.transceiver_m",
                    format!("must be finite, got {:?}", u.transceiver_m),
                ));
            }
            if u.period_s <= 0.0 {
                return Err(("usbl.period_s", format!("must be > 0, got {}", u.period_s)));
            }
            whole_steps("usbl.period_s", u.period_s, dt_s)?;
        }
        if self.fix_period_s > 0.0 {
            whole_steps("fix_period_s", self.fix_period_s, dt_s)?;
        }
        for (field, hz) in [
            ("dvl_rate_hz", self.dvl_rate_hz),
            ("compass_rate_hz", self.compass_rate_hz),
            ("gyro_rate_hz", self.gyro_rate_hz),
        ] {
            if hz > 0.0 {
                whole_steps(field, 1.0 / hz, dt_s).map_err(|(f, _)| {
                    (
                        f,
                        format!("1 / {hz} Hz must be a multiple of dt = {dt_s} s"),
                    )
                })?;
            }
        }
        Ok(())
    }
}

/// `period_s` is a positive whole number of steps of `dt_s`.
fn whole_steps(
    field: &'static str,
    period_s: f64,
    dt_s: f64,
) -> Result<(), (&'static str, String)> {
    let steps = period_s / dt_s;
    if (steps - steps.round()).abs() > 1e-6 || steps.round() < 1.0 {
        return Err((
            field,
            format!("must be a multiple of dt = {dt_s} s, got {period_s}"),
        ));
    }
    Ok(())
}

/// Steps between samples at `hz` (0: every step).
fn steps_of_rate(hz: f64, dt_s: f64) -> u64 {
    if hz > 0.0 {
        ((1.0 / hz) / dt_s).round().max(1.0) as u64
    } else {
        1
    }
}
