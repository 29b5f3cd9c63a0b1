//! An example formation law in its own crate, written against shoal-core's
//! [`FormationLaw`] interface alone, and chosen in a scenario by `[control] law = "consensus"`:
//! consensus on the vehicles' formation errors with a virtual leader, the textbook law for
//! double integrators (W. Ren and R. W. Beard, *Distributed Consensus in Multi-vehicle
//! Cooperative Control*, Springer 2008, consensus tracking with a reference; W. Ren and E.
//! Atkins, "Distributed multi-vehicle coordinated control via local information exchange",
//! Int. J. Robust Nonlinear Control 17, 2007).
//!
//! Vehicle i's target is its slot on the path, `r_i(t) = q_cd(t) + d_i`; its error is
//! `e_i = p_i - r_i`. Under the particle model of eq. (30), `p_ddot = a p_dot + u`, the law
//!
//! ```text
//! u_i = r_ddot_i - a r_dot_i
//!       - k_p sum_{j in N_i} (e_i - e_j) - k_d sum_{j in N_i} (e_dot_i - e_dot_j)
//!       - k_0 e_i - k_0d e_dot_i
//! ```
//!
//! gives every error `e_ddot = a e_dot - (k_0 + k_p lambda) e - (k_0d + k_d lambda) e_dot` along
//! each eigenvector of the graph's Laplacian (eigenvalue lambda >= 0): stable for any
//! non-negative gains with `k_0, k_0d > 0` (and `a <= 0`, the drag). The neighbours N_i are all
//! the other members (`graph = "complete"`) or the two next to i in id order around a ring
//! (`graph = "ring"`). The vehicles' own dynamics are not cancelled: a torpedo is flown as a
//! particle, as the paper's law flies it without `compensate_coupling`.
//!
//! Its parameters (`[control.law_params]`, all optional) are [`ConsensusParams`].

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use shoal_core::law::{self, FormationLaw, Knowledge, LawEntry, LawError, Orders};
use shoal_core::scenario::Scenario;

/// The registry's entry: what a program adds to fly this law (`Laws::builtin().with(ENTRY)`).
pub const ENTRY: LawEntry = LawEntry {
    name: "consensus",
    summary: "consensus on formation errors with a virtual leader (Ren & Beard 2008), complete or ring graph",
    build,
};

/// Who listens to whom.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Graph {
    /// Every member is every other's neighbour.
    Complete,
    /// Each member's neighbours are the members before and after it in id order (wrapping).
    Ring,
}

/// The law's parameters, the `[control.law_params]` table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConsensusParams {
    /// Relative position gain k_p, 1/s^2, >= 0. Default 0.1.
    pub k_p_per_s2: f64,
    /// Relative velocity gain k_d, 1/s, >= 0. Default 0.3.
    pub k_d_per_s: f64,
    /// Gain k_0 on each vehicle's own error to its slot on the path, 1/s^2, > 0. Default 0.25.
    pub k_0_per_s2: f64,
    /// Gain k_0d on its velocity error, 1/s, > 0. Default 0.5.
    pub k_0d_per_s: f64,
    /// The neighbour graph: `complete` or `ring`. Default `complete`.
    pub graph: Graph,
}

impl Default for ConsensusParams {
    fn default() -> Self {
        Self {
            k_p_per_s2: 0.1,
            k_d_per_s: 0.3,
            k_0_per_s2: 0.25,
            k_0d_per_s: 0.5,
            graph: Graph::Complete,
        }
    }
}

impl ConsensusParams {
    fn validate(&self) -> Result<(), String> {
        for (name, value, least) in [
            ("k_p_per_s2", self.k_p_per_s2, 0.0),
            ("k_d_per_s", self.k_d_per_s, 0.0),
        ] {
            if !(value.is_finite() && value >= least) {
                return Err(format!("`{name}` = {value}: must be finite and >= 0"));
            }
        }
        for (name, value) in [
            ("k_0_per_s2", self.k_0_per_s2),
            ("k_0d_per_s", self.k_0d_per_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!(
                    "`{name}` = {value}: must be finite and > 0 (without it the fleet does not follow the path)"
                ));
            }
        }
        Ok(())
    }
}

fn build(_sc: &Scenario, table: &toml::Table) -> Result<Box<dyn FormationLaw>, String> {
    let params: ConsensusParams = law::params(table)?;
    params.validate()?;
    Ok(Box::new(Consensus {
        params,
        errors_m: Vec::new(),
        error_rates_mps: Vec::new(),
    }))
}

/// The law, with room for the members' errors (no allocation per step once grown).
#[derive(Debug, Clone)]
pub struct Consensus {
    /// Its parameters.
    pub params: ConsensusParams,
    errors_m: Vec<Vector2<f64>>,
    error_rates_mps: Vec<Vector2<f64>>,
}

impl Consensus {
    /// The law with `params`.
    pub fn new(params: ConsensusParams) -> Self {
        Self {
            params,
            errors_m: Vec::new(),
            error_rates_mps: Vec::new(),
        }
    }

    /// The neighbours of member `j` of `m`, as member positions.
    fn neighbours(&self, j: usize, m: usize) -> impl Iterator<Item = usize> {
        let ring = [(j + m - 1) % m, (j + 1) % m];
        let complete = self.params.graph == Graph::Complete;
        (0..m).filter(move |&k| k != j && (complete || (m > 1 && (k == ring[0] || k == ring[1]))))
    }
}

impl FormationLaw for Consensus {
    fn step(&mut self, know: &Knowledge<'_>, orders: &mut Orders) -> Result<(), LawError> {
        let p = self.params;
        let path = know.formation.trajectory.at(know.t_s);
        let a = know.formation.drag_rate_per_s;
        self.errors_m.clear();
        self.error_rates_mps.clear();
        for (j, &i) in know.members.iter().enumerate() {
            let slot = know.slots_m.get(i).copied().ok_or_else(|| {
                LawError::new(
                    ENTRY.name,
                    know.t_s,
                    format!("no slot for vehicle {}", i + 1),
                )
            })?;
            self.errors_m
                .push(know.steer_positions_m[j] - (path.position_m + slot));
            self.error_rates_mps
                .push(know.steer_velocities_mps[j] - path.velocity_mps);
        }
        let m = know.members.len();
        let feed_forward = path.acceleration_mps2 - a * path.velocity_mps;
        for j in 0..m {
            let (e, e_dot) = (self.errors_m[j], self.error_rates_mps[j]);
            let mut u = feed_forward - p.k_0_per_s2 * e - p.k_0d_per_s * e_dot;
            for k in self.neighbours(j, m) {
                u -= p.k_p_per_s2 * (e - self.errors_m[k])
                    + p.k_d_per_s * (e_dot - self.error_rates_mps[k]);
            }
            orders.commands_mps2.push(u);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
