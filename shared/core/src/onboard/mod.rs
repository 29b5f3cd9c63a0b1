//! The formation law flown on the vehicles (`[control] placement = "vehicle"`): each vehicle
//! runs the law every control step from its own picture of the fleet ([`picture`]: its own
//! navigation state and a prediction of every other vehicle from its newest packet), applies its
//! own command, and hears the others over the link's topology ([`medium`]: `peer` or `relay`).
//! [`simulate_onboard`] is the whole loop in one process; `formation.csv` keeps the true
//! figures (from the vehicles' true states) and, over a link, the oldest picture any other
//! vehicle holds of each.

pub mod medium;
pub mod picture;

use crate::exchange::Sample;
use crate::law::{FormationLaw, LawError, Orders};
use crate::scenario::Scenario;
use crate::sim::{step_vehicles, SimError, SimObserver};
use crate::vehicle::VehicleCore;
use medium::Medium;
use nalgebra::Vector2;
use picture::Picture;

/// The closed loop of a scenario with the law on every vehicle, in one process, shown to
/// `obs`: `laws[i]` is vehicle i's own instance of the scenario's law.
pub fn simulate_onboard(
    sc: &Scenario,
    laws: &mut [Box<dyn FormationLaw>],
    obs: &mut dyn SimObserver,
) -> Result<(), SimError> {
    let n = sc.n();
    if laws.len() != n {
        return Err(SimError::Law(LawError::new(
            &sc.config.control.law,
            0.0,
            format!("{} law instances for {n} vehicles", laws.len()),
        )));
    }
    let mut vehicles: Vec<VehicleCore> = sc.vehicles.iter().map(VehicleCore::new).collect();
    let mut medium = Medium::of(sc);
    let mut pictures: Vec<Picture> = (0..n).map(|i| Picture::new(sc, i)).collect();
    let mut orders = Orders::default();
    let mut held: Vec<Option<Vector2<f64>>> = vec![None; n];
    for k in 0..=sc.steps {
        let t_s = sc.time_s(k);
        if sc.is_control_step(k) {
            let samples: Vec<Sample> = vehicles
                .iter()
                .map(|v| Sample {
                    state: v.measured(k),
                    t_s,
                    medium_m: v.state.position_m(),
                })
                .collect();
            for h in medium.step(k, t_s, &samples) {
                pictures[h.to].hear_all(&h, |j| medium.posted(j));
            }
            let positions: Vec<_> = samples.iter().map(|s| s.medium_m).collect();
            let mut step = true_figures(sc, t_s, &positions);
            if sc.link.is_some() {
                step.ages_s = (0..n).map(|j| medium.oldest_age_s(j, t_s)).collect();
            }
            obs.control(k, t_s, &step)?;
            for (i, (picture, law)) in pictures.iter_mut().zip(laws.iter_mut()).enumerate() {
                let u = picture.decide(sc, law.as_mut(), samples[i].state, t_s, &mut orders)?;
                held[i] = Some(u);
            }
        }
        step_vehicles(sc, &mut vehicles, &held, k, obs)?;
    }
    Ok(())
}

/// The row of `formation.csv` at `t_s` of the fleet at its true positions `positions_m` (what
/// the medium ranges from): its figures (center, shape and center errors) are of the
/// positions alone, so the velocities are left at zero.
pub fn true_figures(
    sc: &Scenario,
    t_s: f64,
    positions_m: &[Vector2<f64>],
) -> crate::formation::FormationStep {
    let still = vec![Vector2::zeros(); positions_m.len()];
    sc.formation.step(t_s, positions_m, &still)
}

#[cfg(test)]
mod tests;
