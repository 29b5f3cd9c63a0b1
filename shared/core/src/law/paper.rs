//! The paper's formation law as a [`FormationLaw`]: shape control (43) and center tracking (44)
//! in Jacobi coordinates, `U = Phi^-1 F` (Section IV.C), then the center loop's integral and
//! the coupling compensation ([`FormationController::correct`]). It takes the commands of the
//! measured step when no member is gliding back to its slot, so its arithmetic is exactly the
//! one the formation record is measured with: the paper's logs are those of the controller
//! itself.

use super::{FormationLaw, Knowledge, LawEntry, LawError, Orders};
use crate::formation::FormationController;
use crate::scenario::Scenario;
use nalgebra::Vector2;

/// The registry's entry: `paper`, the default.
pub const ENTRY: LawEntry = LawEntry {
    name: crate::scenario::DEFAULT_LAW,
    summary: "the paper's centralized law: shape (43) and center (44) in Jacobi coordinates, U = Phi^-1 F",
    build,
};

fn build(_sc: &Scenario, params: &toml::Table) -> Result<Box<dyn FormationLaw>, String> {
    if let Some(key) = params.keys().next() {
        return Err(format!(
            "takes no parameters (its gains are [control]'s), got `{key}`"
        ));
    }
    Ok(Box::new(PaperLaw::default()))
}

/// The paper's law and what it keeps between steps: the integral of the center error.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PaperLaw {
    /// The integral of q_c - q_cd over time, m s (used when `center_ki_per_s3` is not 0).
    pub center_integral_m_s: Vector2<f64>,
    /// The integral of each rho_i - rho_id over time, m s (used when `shape_ki_per_s3` is not
    /// 0; started afresh when the number of members changes).
    pub shape_integral_m_s: Vec<Vector2<f64>>,
}

impl FormationLaw for PaperLaw {
    fn step(&mut self, know: &Knowledge<'_>, orders: &mut Orders) -> Result<(), LawError> {
        let f: &FormationController = know.formation;
        let steered = know.steer_positions_m == know.positions_m
            && know.steer_velocities_mps == know.velocities_mps;
        if steered {
            orders
                .commands_mps2
                .extend_from_slice(&know.measured.commands_mps2);
        } else {
            let step = f.step(know.t_s, know.steer_positions_m, know.steer_velocities_mps);
            orders.commands_mps2.extend_from_slice(&step.commands_mps2);
        }
        // On the measured (true) center error and states: the integral and the coupling are
        // the fleet's, not a glide's.
        let m = know.measured;
        if f.gains.shape_ki_per_s3 != 0.0 {
            let errors = &m.rho_error_m;
            if self.shape_integral_m_s.len() != errors.len() {
                self.shape_integral_m_s = vec![Vector2::zeros(); errors.len()];
            }
            for (i, e) in self.shape_integral_m_s.iter_mut().zip(errors) {
                *i += know.period_s * e;
            }
            f.integrate_shape(&mut orders.commands_mps2, &self.shape_integral_m_s);
        }
        f.correct(
            &mut orders.commands_mps2,
            know.states,
            m.center_m - m.reference.position_m,
            know.period_s,
            &mut self.center_integral_m_s,
            &mut orders.particle_mps2,
        );
        Ok(())
    }
}
