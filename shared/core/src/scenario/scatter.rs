//! Random starts (`start_box_m`): each vehicle moved from its written position by a uniform
//! draw in a box, from the scenario's seed, and redrawn while it would start too close to a
//! vehicle placed before it; a sweep over seeds then flies the fleet from many starts.

use super::{ScenarioConfig, VehicleSpec};
use crate::current::uniform;

/// The random stream of the starts ("strt").
const START_STREAM: u64 = 0x7374_7274;

/// Draws per vehicle before its box is declared too crowded.
const TRIES: u64 = 1000;

/// Moves every vehicle (in id order) by a uniform draw in the `start_box_m` box centred on its
/// written position, at least `min_gap_m` from those placed before it; or the field that is
/// wrong and why.
pub(super) fn scatter(
    config: &ScenarioConfig,
    min_gap_m: f64,
    vehicles: &mut [VehicleSpec],
) -> Result<(), (&'static str, String)> {
    let Some([w, h]) = config.start_box_m else {
        return Ok(());
    };
    for (field, x) in [("start_box_m[0]", w), ("start_box_m[1]", h)] {
        if !(x.is_finite() && x >= 0.0) {
            return Err((field, format!("must be finite and >= 0, got {x}")));
        }
    }
    for i in 0..vehicles.len() {
        let (x0, y0) = (vehicles[i].initial.x_m, vehicles[i].initial.y_m);
        let mut placed = None;
        for t in 0..TRIES {
            let k = (i as u64 * TRIES + t) * 2;
            let x = x0 + w * (uniform(config.seed, START_STREAM, k) - 0.5);
            let y = y0 + h * (uniform(config.seed, START_STREAM, k + 1) - 0.5);
            let clear = vehicles[..i]
                .iter()
                .all(|o| (o.initial.x_m - x).hypot(o.initial.y_m - y) >= min_gap_m);
            if clear {
                placed = Some((x, y));
                break;
            }
        }
        let Some((x, y)) = placed else {
            return Err((
                "start_box_m",
                format!(
                    "vehicle {} found no start {min_gap_m} m clear of the others in {TRIES} draws: the box is too small for the fleet",
                    vehicles[i].vehicle_id
                ),
            ));
        };
        vehicles[i].initial.x_m = x;
        vehicles[i].initial.y_m = y;
    }
    Ok(())
}
