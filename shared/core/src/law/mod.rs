//! Formation laws as plug-ins: what a law knows at a control step ([`Knowledge`]), what it
//! returns ([`Orders`]), the trait every law implements ([`FormationLaw`]), and the registry
//! that builds a scenario's law from its name ([`Laws`]). The paper's law (eq. 43-44,
//! `U = Phi^-1 F`, with the center integral and the coupling compensation) is
//! [`paper::PaperLaw`], registered as `paper`; other laws live in their own crates and are
//! registered by the program that runs them (the `shoal` executable adds `consensus`, from
//! `launch/laws/consensus`).
//!
//! Around a law everything is the same for every law and in every mode: it is given the
//! members' states as the exchange holds them (a link's delays, losses and the prediction are
//! already in them), what it returns is checked ([`Orders::check`]: one finite command per
//! member, else a [`LawError`] that ends the run in one line), and the formation's figures
//! (`formation.csv`) are measured from the same states whatever the law.

pub mod paper;

use crate::formation::{FormationController, FormationStep};
use crate::model::VehicleState;
use crate::scenario::{Scenario, ScenarioError};
use nalgebra::Vector2;

/// What a formation law knows at one control step. Every slice of members' values has one
/// entry per member, in the order of [`Knowledge::members`].
#[derive(Debug, Clone, Copy)]
pub struct Knowledge<'a> {
    /// Time of this control step, s.
    pub t_s: f64,
    /// The control period, s: the law runs again after this long.
    pub period_s: f64,
    /// The vehicles in the formation, by index (vehicle id - 1), ascending.
    pub members: &'a [usize],
    /// Each member's state as known here: its newest sample, predicted to `t_s` where the
    /// scenario predicts (`[control] predict_states`).
    pub states: &'a [VehicleState],
    /// How old what is known of each member is, s (0: a state of this step).
    pub ages_s: &'a [f64],
    /// The world positions of `states`, m.
    pub positions_m: &'a [Vector2<f64>],
    /// The world velocities of `states`, m/s.
    pub velocities_mps: &'a [Vector2<f64>],
    /// The positions to steer each member by, m: its state's, except for a rejoining vehicle,
    /// which is seen against a target gliding to its slot ([`crate::rejoin`]).
    pub steer_positions_m: &'a [Vector2<f64>],
    /// The velocities to steer each member by, m/s (as `steer_positions_m`).
    pub steer_velocities_mps: &'a [Vector2<f64>],
    /// The formation asked of these members: Jacobi transform, desired shape, gains, the drag
    /// rate `a X_u` of eq. (30), the path (see [`FormationController::for_survivors`]).
    pub formation: &'a FormationController,
    /// The formation as measured from `positions_m` and `velocities_mps`: the row of
    /// `formation.csv` (center, the reference point, shape and center errors), with the
    /// paper's shape and center commands (43)-(44) for those states.
    pub measured: &'a FormationStep,
    /// Every vehicle's slot relative to the path point q_cd(t), m, by vehicle index: a member
    /// keeps its slot when others leave (the keep-slots policy).
    pub slots_m: &'a [Vector2<f64>],
}

/// What a law returns: one entry per member of its [`Knowledge`], in the same order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Orders {
    /// The commanded accelerations u_i (eq. 45), world frame, m/s^2.
    pub commands_mps2: Vec<Vector2<f64>>,
    /// What each member is meant to realise as the particle of eq. (30), m/s^2: what the
    /// exchange's prediction integrates. The commands themselves, unless the law adds a
    /// correction for each vehicle's own dynamics (the paper law's coupling compensation).
    pub particle_mps2: Vec<Vector2<f64>>,
}

impl Orders {
    /// Clears both lists for the next step.
    pub fn clear(&mut self) {
        self.commands_mps2.clear();
        self.particle_mps2.clear();
    }

    /// Passes the commands through the safety filter for the members of `know` (their states
    /// as known) and the `obstacles` ([`crate::barrier::filter`]); what each member is meant
    /// to realise moves by the same amount.
    pub fn keep_clear(
        &mut self,
        cfg: &crate::barrier::BarrierConfig,
        know: &Knowledge<'_>,
        obstacles: &[crate::barrier::Obstacle],
    ) -> crate::barrier::Filtered {
        let wanted = self.commands_mps2.clone();
        let done = crate::barrier::filter(
            cfg,
            know.positions_m,
            know.velocities_mps,
            obstacles,
            &mut self.commands_mps2,
        );
        if done.changed > 0 {
            for ((p, u), w) in self
                .particle_mps2
                .iter_mut()
                .zip(&self.commands_mps2)
                .zip(&wanted)
            {
                *p += u - w;
            }
        }
        done
    }

    /// Refuses what no vehicle can be sent: a count that is not the members', a NaN or an
    /// infinite command. An empty `particle_mps2` means "the commands".
    pub fn check(&mut self, law: &str, know: &Knowledge<'_>) -> Result<(), LawError> {
        let n = know.members.len();
        if self.particle_mps2.is_empty() {
            self.particle_mps2.extend_from_slice(&self.commands_mps2);
        }
        for (what, list) in [
            ("commands", &self.commands_mps2),
            ("particle commands", &self.particle_mps2),
        ] {
            if list.len() != n {
                return Err(LawError::new(
                    law,
                    know.t_s,
                    format!("returned {} {what} for {n} vehicles", list.len()),
                ));
            }
            if let Some(j) = list
                .iter()
                .position(|u| !(u.x.is_finite() && u.y.is_finite()))
            {
                return Err(LawError::new(
                    law,
                    know.t_s,
                    format!(
                        "returned a non-finite command {:?} for vehicle {}",
                        [list[j].x, list[j].y],
                        know.members[j] + 1
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// A law that failed at a step: it raised, or returned what [`Orders::check`] refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("formation law `{law}` at t = {t_s} s: {message}")]
pub struct LawError {
    /// The law's name.
    pub law: String,
    /// The step's time, s.
    pub t_s: f64,
    /// What went wrong.
    pub message: String,
}

impl LawError {
    /// The error of `law` at `t_s`.
    pub fn new(law: &str, t_s: f64, message: impl Into<String>) -> Self {
        Self {
            law: law.to_owned(),
            t_s,
            message: message.into(),
        }
    }
}

/// A formation law: from what it knows at a step, the commands of the members. A law may keep
/// state between steps (an integral, an estimator); it is built afresh for every run (and by a
/// restarted coordinator).
pub trait FormationLaw: Send {
    /// The commands of the members at this step into `orders` (cleared before the call).
    fn step(&mut self, know: &Knowledge<'_>, orders: &mut Orders) -> Result<(), LawError>;
}

/// Builds a law for a scenario from the scenario and its `[control.law_params]` table, or
/// says, in one line, what is wrong with them.
pub type LawFactory = fn(&Scenario, &toml::Table) -> Result<Box<dyn FormationLaw>, String>;

/// One law a program can fly.
#[derive(Debug, Clone, Copy)]
pub struct LawEntry {
    /// Its name, as `[control] law` chooses it.
    pub name: &'static str,
    /// What it is, in one line (for `shoal laws` and the docs).
    pub summary: &'static str,
    /// How it is built.
    pub build: LawFactory,
}

/// The laws a program can fly, by name: the paper's always, and those its program adds.
#[derive(Debug, Clone)]
pub struct Laws {
    entries: Vec<LawEntry>,
}

impl Default for Laws {
    fn default() -> Self {
        Self::builtin()
    }
}

impl Laws {
    /// The laws shoal-core holds: `paper`.
    pub fn builtin() -> Self {
        Self {
            entries: vec![paper::ENTRY],
        }
    }

    /// These laws and `entry` (which replaces a law of the same name).
    #[must_use]
    pub fn with(mut self, entry: LawEntry) -> Self {
        self.entries.retain(|e| e.name != entry.name);
        self.entries.push(entry);
        self
    }

    /// The laws, in the order they were added.
    pub fn entries(&self) -> &[LawEntry] {
        &self.entries
    }

    /// Every instance of the scenario's law a run flies: one on the coordinator, or one per
    /// vehicle (`[control] placement = "vehicle"`), each with its own state.
    pub fn build_all(&self, sc: &Scenario) -> Result<Vec<Box<dyn FormationLaw>>, ScenarioError> {
        let count = match sc.placement {
            crate::scenario::ControlPlacement::Coordinator => 1,
            crate::scenario::ControlPlacement::Vehicle => sc.n(),
        };
        (0..count).map(|_| self.build(sc)).collect()
    }

    /// The scenario's law (`[control] law`), built from its parameters; an unknown name or
    /// parameters the law refuses are the scenario's error, naming the field.
    pub fn build(&self, sc: &Scenario) -> Result<Box<dyn FormationLaw>, ScenarioError> {
        let control = &sc.config.control;
        let invalid = |field: &str, message: String| ScenarioError::Invalid {
            path: sc.source.clone(),
            field: field.to_owned(),
            message,
        };
        let Some(entry) = self.entries.iter().find(|e| e.name == control.law) else {
            let known: Vec<&str> = self.entries.iter().map(|e| e.name).collect();
            return Err(invalid(
                "control.law",
                format!(
                    "no formation law named {:?} (this program flies: {})",
                    control.law,
                    known.join(", ")
                ),
            ));
        };
        (entry.build)(sc, &control.law_params)
            .map_err(|m| invalid("control.law_params", format!("{}: {m}", entry.name)))
    }
}

/// A law's parameters from its `[control.law_params]` table into its own serde type (use
/// `#[serde(deny_unknown_fields, default)]` on it): the error names the field.
pub fn params<T: serde::de::DeserializeOwned>(table: &toml::Table) -> Result<T, String> {
    let value = toml::Value::Table(table.clone());
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        // The message alone: toml's own text adds the key on a line of its own.
        let message = e.into_inner().message().trim().to_owned();
        if path == "." || message.contains(&format!("`{path}`")) {
            message
        } else {
            format!("`{path}`: {message}")
        }
    })
}

#[cfg(test)]
mod tests;
