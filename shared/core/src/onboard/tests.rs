//! The vehicle-side loop against the coordinator's: alike where they must be, and holding the
//! formation where the coordinator's cannot.
use crate::law::Laws;
use crate::scenario::Scenario;
use crate::sim::{run_in_process, RowSink};

#[derive(Default)]
struct Rows {
    trajectory: String,
    formation: String,
}

impl RowSink for Rows {
    fn trajectory(&mut self, text: &str) -> std::io::Result<()> {
        self.trajectory.push_str(text);
        Ok(())
    }
    fn formation(&mut self, text: &str) -> std::io::Result<()> {
        self.formation.push_str(text);
        Ok(())
    }
}

fn hexagon(extra: &str, duration_s: f64) -> Scenario {
    let text = include_str!("../../../../scenarios/hexagon.toml")
        .replace("duration_s = 200.0", &format!("duration_s = {duration_s}"))
        + extra;
    Scenario::from_toml_str(&text, std::path::Path::new("scenarios/hexagon.toml")).unwrap()
}

fn run(sc: &Scenario) -> Rows {
    let mut laws = Laws::builtin().build_all(sc).unwrap();
    let mut rows = Rows::default();
    run_in_process(sc, &mut laws, &mut rows, &mut |_, _| {}).unwrap();
    rows
}

/// The run's true figures (of the vehicles' true positions).
fn figures(sc: &Scenario) -> crate::metrics::RunFigures {
    let mut laws = Laws::builtin().build_all(sc).unwrap();
    let mut m = crate::metrics::RunMetrics::new(sc);
    crate::sim::simulate(sc, &mut laws, &mut m).unwrap();
    m.figures()
}

#[test]
fn over_the_ideal_link_the_law_on_every_vehicle_flies_the_coordinators_fleet_byte_for_byte() {
    let central = run(&hexagon("", 60.0));
    let onboard = run(&hexagon(ONBOARD, 60.0));
    assert_eq!(central.trajectory, onboard.trajectory);
    assert_eq!(central.formation, onboard.formation);
}

const MODEM: &str = "\n[link]\npreset = \"acoustic-modem\"\n";
const ONBOARD: &str = "\n[control]\nplacement = \"vehicle\"\n";

#[test]
fn over_the_modem_the_vehicles_hold_the_hexagon_where_the_coordinator_loses_it() {
    let central = figures(&hexagon(MODEM, 300.0));
    for topology in ["peer", "relay"] {
        let sc = hexagon(
            &format!("{ONBOARD}{MODEM}topology = \"{topology}\"\n"),
            300.0,
        );
        let worst = figures(&sc).worst_shape_error_m;
        assert!(
            worst < 0.01,
            "{topology}: worst shape error {worst} m over the second half"
        );
    }
    let worst = central.worst_shape_error_m;
    assert!(worst > 1.0, "the coordinator's law held at {worst} m");
}

const SHEAR: &str =
    "\n[current]\nkind = \"shear\"\nspeed_mps = 0.2\ndirection_rad = 0.0\ngradient_per_s = 0.005\n";

#[test]
fn in_a_shear_the_vehicles_keep_the_coordinators_own_steady_error_and_shape_integral_action_cuts_it(
) {
    let peer = format!("{MODEM}topology = \"peer\"\n");
    let integral = "\n[control]\nshape_ki_per_s3 = 0.02\n";
    let central = figures(&hexagon(SHEAR, 300.0)).worst_shape_error_m;
    let onboard = figures(&hexagon(&format!("{SHEAR}{peer}"), 300.0)).worst_shape_error_m;
    assert!(central > 0.5, "the paper's law in the shear: {central} m");
    assert!(
        (onboard / central - 1.0).abs() < 0.1,
        "vehicles {onboard} m against the coordinator's {central} m over the ideal link"
    );
    let central_i = figures(&hexagon(&format!("{SHEAR}{integral}"), 300.0)).worst_shape_error_m;
    let onboard_i =
        figures(&hexagon(&format!("{SHEAR}{integral}{peer}"), 300.0)).worst_shape_error_m;
    assert!(central_i < 0.01, "with the shape integral: {central_i} m");
    assert!(
        onboard_i < 0.5 * onboard,
        "on the vehicles with it: {onboard_i} m"
    );
}
