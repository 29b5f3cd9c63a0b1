//! The formation law flown on the vehicles (`[control] placement = "vehicle"`): each vehicle
//! runs the law every control step from its own picture of the fleet ([`picture`]: its own
//! navigation state and a prediction of every other vehicle from its newest packet), applies its
//! own command, and hears the others over the link's topology ([`medium`]: `peer` or `relay`).
//! The whole loop in one process is [`crate::sim::simulate`]'s; `formation.csv` keeps the true
//! figures ([`true_figures`]) and, over a link, the oldest picture any other vehicle holds of
//! each ([`medium::Medium::oldest_age_s`]).

pub mod medium;
pub mod picture;

use crate::formation::FormationController;
use nalgebra::Vector2;

/// The row of `formation.csv` at `t_s` of the `formation`'s vehicles (the scenario's, or the
/// survivors') at their true positions `positions_m` (what the medium ranges from): its
/// figures (center, shape and center errors) are of the positions alone, so the velocities
/// are left at zero.
pub fn true_figures(
    formation: &FormationController,
    t_s: f64,
    positions_m: &[Vector2<f64>],
) -> crate::formation::FormationStep {
    let still = vec![Vector2::zeros(); positions_m.len()];
    formation.step(t_s, positions_m, &still)
}

#[cfg(test)]
mod tests;
