//! The formation laws this program flies ([`laws`]): shoal-core's `paper` and the laws of
//! their own crates that Shoal ships (`consensus`, `launch/laws/consensus`). To fly a law of
//! your own: write a crate like `launch/laws/consensus` against `shoal_core::law`, add it to
//! this crate's dependencies and its `ENTRY` to [`laws`]; `[control] law = "its name"` then
//! chooses it in every mode, in `shoal check` and in sweeps.

use shoal_base::error::BadInput;
use shoal_core::law::{FormationLaw, Laws};
use shoal_core::scenario::Scenario;

/// Every law this program can fly, by name.
pub fn laws() -> Laws {
    Laws::builtin().with(shoal_law_consensus::ENTRY)
}

/// The scenario's law, built; an unknown name or parameters its law refuses are bad input
/// naming the scenario's file and field.
pub fn law_for(sc: &Scenario) -> Result<Box<dyn FormationLaw>, BadInput> {
    laws().build(sc).map_err(|e| BadInput(e.to_string()))
}

/// Every instance of the scenario's law a run in one process flies (one, or one per vehicle
/// with `[control] placement = "vehicle"`); errors as [`law_for`].
pub fn laws_for(sc: &Scenario) -> Result<Vec<Box<dyn FormationLaw>>, BadInput> {
    laws().build_all(sc).map_err(|e| BadInput(e.to_string()))
}
