//! The consensus law on ideal particles (eq. 30): every vehicle reaches its slot on the path,
//! over either graph, and the parameters are checked.

use super::*;
use shoal_core::law::Laws;
use shoal_core::model::VehicleState;
use std::path::Path;

fn hexagon(law_params: &str) -> Result<Scenario, shoal_core::scenario::ScenarioError> {
    let text = format!(
        "{}\n[control]\nlaw = \"consensus\"\nlaw_params = {{ {law_params} }}\n",
        include_str!("../../../../scenarios/hexagon.toml")
    );
    Scenario::from_toml_str(&text, Path::new("scenarios/hexagon.toml"))
}

/// Flies the scenario's vehicles as ideal particles under the law for `t_end_s`; returns each
/// one's distance to its slot on the path at the end.
fn fly(sc: &Scenario, law: &mut dyn FormationLaw, t_end_s: f64) -> Vec<f64> {
    let n = sc.n();
    let members: Vec<usize> = (0..n).collect();
    let mut p: Vec<Vector2<f64>> = sc.vehicles.iter().map(|v| v.initial.position_m()).collect();
    let mut v: Vec<Vector2<f64>> = sc
        .vehicles
        .iter()
        .map(|v| v.initial.world_velocity_mps())
        .collect();
    let a = sc.formation.drag_rate_per_s;
    let dt = sc.dt_s;
    let mut orders = Orders::default();
    let steps = (t_end_s / dt).round() as usize;
    for k in 0..steps {
        let t_s = k as f64 * dt;
        let states: Vec<VehicleState> = vec![VehicleState::default(); n];
        let measured = sc.formation.step(t_s, &p, &v);
        let ages = vec![0.0; n];
        let know = Knowledge {
            t_s,
            period_s: dt,
            members: &members,
            states: &states,
            ages_s: &ages,
            positions_m: &p,
            velocities_mps: &v,
            steer_positions_m: &p,
            steer_velocities_mps: &v,
            formation: &sc.formation,
            measured: &measured,
            slots_m: &sc.slots_m,
        };
        orders.clear();
        law.step(&know, &mut orders).unwrap();
        orders.check("consensus", &know).unwrap();
        for i in 0..n {
            let acc = a * v[i] + orders.commands_mps2[i];
            p[i] += dt * v[i];
            v[i] += dt * acc;
        }
    }
    let q = sc.formation.trajectory.at(steps as f64 * dt).position_m;
    (0..n)
        .map(|i| (p[i] - (q + sc.slots_m[i])).norm())
        .collect()
}

#[test]
fn every_vehicle_reaches_its_slot_on_the_path_over_either_graph() {
    for graph in ["complete", "ring"] {
        let sc = hexagon(&format!("graph = \"{graph}\"")).unwrap();
        assert_eq!(sc.config.control.law, "consensus");
        let mut law = Laws::builtin().with(ENTRY).build(&sc).unwrap();
        let off = fly(&sc, law.as_mut(), 120.0);
        let worst = off.iter().cloned().fold(0.0, f64::max);
        // Euler on the particles lags the path by O(dt); the law itself leaves no error.
        assert!(worst < 0.05, "{graph}: worst distance to a slot {worst} m");
        // ... and it starts well away from them.
        let start = fly(&sc, law.as_mut(), 0.0);
        assert!(start.iter().cloned().fold(0.0, f64::max) > 5.0);
    }
}

#[test]
fn the_neighbour_gains_shape_the_transient_not_the_end() {
    let stiff = hexagon("k_p_per_s2 = 0.5, k_d_per_s = 1.0").unwrap();
    let loose = hexagon("k_p_per_s2 = 0.0, k_d_per_s = 0.0").unwrap();
    let mut a = Consensus::new(law::params(&stiff.config.control.law_params).unwrap());
    let mut b = Consensus::new(law::params(&loose.config.control.law_params).unwrap());
    let (early_a, early_b) = (fly(&stiff, &mut a, 10.0), fly(&loose, &mut b, 10.0));
    assert_ne!(early_a, early_b);
    for off in [fly(&stiff, &mut a, 120.0), fly(&loose, &mut b, 120.0)] {
        assert!(off.iter().all(|&d| d < 0.05), "{off:?}");
    }
}

#[test]
fn bad_parameters_are_refused_naming_the_field() {
    let laws = Laws::builtin().with(ENTRY);
    for (params, said) in [
        (
            "k_0_per_s2 = 0.0",
            "`k_0_per_s2` = 0: must be finite and > 0",
        ),
        (
            "k_p_per_s2 = -1.0",
            "`k_p_per_s2` = -1: must be finite and >= 0",
        ),
        ("graph = \"star\"", "`graph`: unknown variant `star`"),
        ("kp = 1.0", "consensus: unknown field `kp`, expected one of"),
    ] {
        let sc = hexagon(params).unwrap();
        let e = laws.build(&sc).err().unwrap().to_string();
        assert!(e.contains("`control.law_params`: consensus: "), "{e}");
        assert!(e.contains(said), "{params}: {e}");
        assert!(!e.contains('\n'), "one line: {e}");
    }
}
