//! What a received value may be: [`StateBounds`], the envelope of physically possible vehicle
//! states and formation commands of a scenario, against which every process checks what it
//! receives before using it (a NaN, an infinity or a value no vehicle of the scenario could
//! reach is garbage: a diverged integration, a broken sensor model, a buggy or hostile
//! process), and [`OutOfBounds`], which names the field and the value.
//!
//! The envelope is generous on purpose: it is there to stop garbage, not to judge a controller.
//! Speeds may be 20 times the scenario's own reference speed (the largest of the initial
//! speeds, the desired center's peak speed and 1 m/s), and at least 100 m/s; yaw rates
//! 20 rad/s; positions and headings what those could reach over the run from where the fleet
//! starts; commands 10^4 m/s^2.

use crate::model::VehicleState;
use crate::scenario::Scenario;
use crate::trajectory::Trajectory;
use nalgebra::Vector2;

/// Why a value is refused: its field and its value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{field}` = {value} is {why}")]
pub struct OutOfBounds {
    /// The field ("x_m", "u1_mps2", ...).
    pub field: &'static str,
    /// Its value.
    pub value: f64,
    /// "not finite", or the bound it exceeds.
    pub why: String,
}

/// The envelope of a scenario's possible states and commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateBounds {
    /// Largest |x|, |y|, m.
    pub position_m: f64,
    /// Largest |psi|, rad (continuous yaw).
    pub heading_rad: f64,
    /// Largest |u|, |v|, m/s.
    pub speed_mps: f64,
    /// Largest |r|, rad/s.
    pub yaw_rate_radps: f64,
    /// Largest |t|, s (the run, and one step past it).
    pub time_s: f64,
    /// Largest |u_i1|, |u_i2|, m/s^2.
    pub command_mps2: f64,
}

/// Largest yaw rate, rad/s: an AUV turning faster than 3 turns a second is not one.
const YAW_RATE_RADPS: f64 = 20.0;
/// Speeds allowed, as a multiple of the scenario's reference speed.
const SPEED_FACTOR: f64 = 20.0;
/// Least speed bound, m/s.
const MIN_SPEED_MPS: f64 = 100.0;
/// Largest command, m/s^2.
const COMMAND_MPS2: f64 = 1e4;

impl StateBounds {
    /// The envelope of `sc`.
    pub fn of(sc: &Scenario) -> Self {
        let initial_speed = sc
            .vehicles
            .iter()
            .map(|v| v.initial.u_mps.hypot(v.initial.v_mps))
            .fold(0.0, f64::max);
        let (path_speed, path_reach) = match sc.formation.trajectory {
            Trajectory::Line {
                start_m,
                velocity_mps,
            } => {
                let v = velocity_mps[0].hypot(velocity_mps[1]);
                (v, start_m[0].hypot(start_m[1]) + v * sc.duration_s)
            }
            Trajectory::Sinusoid {
                speed_mps,
                amplitude_m,
                angular_frequency_radps,
                offset_m,
                ..
            } => (
                speed_mps.hypot(amplitude_m * angular_frequency_radps),
                offset_m[0].hypot(offset_m[1])
                    + speed_mps.abs() * sc.duration_s
                    + amplitude_m.abs(),
            ),
        };
        let speed_mps = (SPEED_FACTOR * initial_speed.max(path_speed).max(1.0)).max(MIN_SPEED_MPS);
        let start_reach = sc
            .vehicles
            .iter()
            .map(|v| v.initial.x_m.hypot(v.initial.y_m))
            .fold(0.0, f64::max);
        let slot_reach = sc
            .slots_m
            .iter()
            .map(|d| d.x.hypot(d.y))
            .fold(0.0, f64::max);
        let time_s = sc.duration_s + sc.dt_s;
        let position_m = start_reach.max(path_reach + slot_reach) + speed_mps * time_s + slot_reach;
        let heading0 = sc
            .vehicles
            .iter()
            .map(|v| v.initial.psi_rad.abs())
            .fold(0.0, f64::max);
        Self {
            position_m,
            heading_rad: heading0 + YAW_RATE_RADPS * time_s + std::f64::consts::TAU,
            speed_mps,
            yaw_rate_radps: YAW_RATE_RADPS,
            time_s,
            command_mps2: COMMAND_MPS2,
        }
    }

    fn check(field: &'static str, value: f64, limit: f64) -> Result<(), OutOfBounds> {
        if !value.is_finite() {
            return Err(OutOfBounds {
                field,
                value,
                why: "not finite".into(),
            });
        }
        if value.abs() > limit {
            return Err(OutOfBounds {
                field,
                value,
                why: format!("beyond the scenario's bound {limit:.6e}"),
            });
        }
        Ok(())
    }

    /// Checks a vehicle state at simulation time `t_s`.
    #[inline]
    pub fn check_state(&self, t_s: f64, s: &VehicleState) -> Result<(), OutOfBounds> {
        // Every received message goes through here, on the tick's path: the common case is
        // one expression (a NaN fails every comparison, an infinity every finite bound); only
        // a refused value pays for finding which field it was.
        let ok = (0.0..=self.time_s).contains(&t_s)
            && s.x_m.abs() <= self.position_m
            && s.y_m.abs() <= self.position_m
            && s.psi_rad.abs() <= self.heading_rad
            && s.u_mps.abs() <= self.speed_mps
            && s.v_mps.abs() <= self.speed_mps
            && s.r_radps.abs() <= self.yaw_rate_radps;
        if ok {
            Ok(())
        } else {
            self.explain_state(t_s, s)
        }
    }

    /// Checks a position carried beside a state (`field` names it), m.
    pub fn check_position(&self, field: &'static str, p_m: [f64; 2]) -> Result<(), OutOfBounds> {
        Self::check(field, p_m[0], self.position_m)?;
        Self::check(field, p_m[1], self.position_m)
    }

    /// Which field of a refused state is wrong.
    #[cold]
    fn explain_state(&self, t_s: f64, s: &VehicleState) -> Result<(), OutOfBounds> {
        Self::check("t_s", t_s, self.time_s)?;
        if t_s < 0.0 {
            return Err(OutOfBounds {
                field: "t_s",
                value: t_s,
                why: "before the run".into(),
            });
        }
        Self::check("x_m", s.x_m, self.position_m)?;
        Self::check("y_m", s.y_m, self.position_m)?;
        Self::check("psi_rad", s.psi_rad, self.heading_rad)?;
        Self::check("u_mps", s.u_mps, self.speed_mps)?;
        Self::check("v_mps", s.v_mps, self.speed_mps)?;
        Self::check("r_radps", s.r_radps, self.yaw_rate_radps)
    }

    /// Checks a formation command u_i = (u_i1, u_i2).
    #[inline]
    pub fn check_command(&self, u: Vector2<f64>) -> Result<(), OutOfBounds> {
        if u.x.abs() <= self.command_mps2 && u.y.abs() <= self.command_mps2 {
            return Ok(());
        }
        Self::check("u1_mps2", u.x, self.command_mps2)?;
        Self::check("u2_mps2", u.y, self.command_mps2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The trajectory text of an in-process run.
    #[derive(Default)]
    struct Text(String);

    impl crate::sim::RowSink for Text {
        fn trajectory(&mut self, text: &str) -> std::io::Result<()> {
            self.0.push_str(text);
            Ok(())
        }
        fn formation(&mut self, _: &str) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn hexagon() -> Scenario {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/hexagon.toml");
        Scenario::load(&path).unwrap()
    }

    #[test]
    fn the_paper_runs_stay_well_inside_their_envelope() {
        for name in ["triangle", "hexagon"] {
            let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join(format!("../../scenarios/{name}.toml"));
            let sc = Scenario::load(&path).unwrap();
            let b = StateBounds::of(&sc);
            let mut log = Text::default();
            crate::sim::run_in_process(
                &sc,
                &mut [Box::new(crate::law::paper::PaperLaw::default())
                    as Box<dyn crate::law::FormationLaw>],
                &mut log,
                &mut |_, _| {},
            )
            .unwrap();
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("trajectory.csv");
            std::fs::write(&path, &log.0).unwrap();
            for row in crate::record::TrajectoryRow::read(&path).unwrap() {
                let row = row.unwrap();
                let state = row.vehicle_state();
                b.check_state(row.t_s, &state).unwrap();
                b.check_command(Vector2::new(row.u1_mps2, row.u2_mps2))
                    .unwrap();
                assert!(state.u_mps.abs() < b.speed_mps / 10.0, "{name}: {state:?}");
            }
        }
    }

    #[test]
    fn garbage_is_refused_naming_its_field_and_value() {
        let b = StateBounds::of(&hexagon());
        let ok = VehicleState::default();
        for (bad, field) in [
            (
                VehicleState {
                    x_m: f64::NAN,
                    ..ok
                },
                "x_m",
            ),
            (
                VehicleState {
                    y_m: f64::INFINITY,
                    ..ok
                },
                "y_m",
            ),
            (VehicleState { u_mps: 1e9, ..ok }, "u_mps"),
            (
                VehicleState {
                    v_mps: -500.0,
                    ..ok
                },
                "v_mps",
            ),
            (
                VehicleState {
                    r_radps: 30.0,
                    ..ok
                },
                "r_radps",
            ),
            (
                VehicleState {
                    psi_rad: 1e12,
                    ..ok
                },
                "psi_rad",
            ),
        ] {
            let e = b.check_state(1.0, &bad).unwrap_err();
            assert_eq!(e.field, field);
            assert!(e.to_string().starts_with(&format!("`{field}` = ")), "{e}");
        }
        assert_eq!(b.check_state(-0.5, &ok).unwrap_err().field, "t_s");
        assert_eq!(b.check_state(1e9, &ok).unwrap_err().field, "t_s");
        assert_eq!(
            b.check_command(Vector2::new(0.0, f64::NAN))
                .unwrap_err()
                .field,
            "u2_mps2"
        );
        assert!(b.check_command(Vector2::new(-3.0, 2.0)).is_ok());
    }

    proptest! {
        #[test]
        fn every_finite_state_within_the_bounds_passes_and_a_non_finite_field_never_does(
            x in -1e3..1e3f64, u in -50.0..50.0f64, r in -5.0..5.0f64, t in 0.0..200.0f64,
            which in 0usize..6, bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
        ) {
            let b = StateBounds::of(&hexagon());
            let s = VehicleState { x_m: x, y_m: -x, psi_rad: r, u_mps: u, v_mps: -u, r_radps: r };
            prop_assert!(b.check_state(t, &s).is_ok());
            let mut v = [s.x_m, s.y_m, s.psi_rad, s.u_mps, s.v_mps, s.r_radps];
            v[which] = bad;
            let s = VehicleState { x_m: v[0], y_m: v[1], psi_rad: v[2], u_mps: v[3], v_mps: v[4], r_radps: v[5] };
            prop_assert!(b.check_state(t, &s).is_err());
        }
    }
}
