//! The model in a current that varies in space and time, checked against an independent
//! integration of the same equations in another state: the velocity relative to the water.
//!
//! Shoal integrates the absolute velocity nu with `nu_dot = nu_r_dot + nu_c_dot`, the current's
//! rate along the path spelled out ([`super::step_in_field`]). Here the state is
//! (x, y, psi, nu_r) and `M nu_r_dot = tau - C(nu_r) nu_r - D(nu_r) nu_r`, written out with
//! nalgebra's matrices from Fossen's formulas; the current enters only through the kinematics,
//! `eta_dot = R(psi) nu_r + (V_c(p, t), omega_c(p))`, re-evaluated where the vehicle is. The
//! gradient terms appear nowhere, so agreement says they are right.

use super::*;
use crate::current::{CurrentConfig, CurrentField};
use nalgebra::{Matrix3, Vector3};

/// The independent derivative of `[x, y, psi, u_r, v_r, r_r, t]`.
fn relative_state_derivative_by_hand(
    p: &VehicleParams,
    field: &CurrentField,
    inputs: &Inputs,
    x: &[f64; 7],
) -> [f64; 7] {
    let [px, py, psi, u, v, r, t] = *x;
    let m = Matrix3::new(
        p.surge_inertia_kg(),
        0.0,
        0.0,
        0.0,
        p.sway_inertia_kg(),
        p.sway_yaw_inertia_kg_m(),
        0.0,
        p.sway_yaw_inertia_kg_m(),
        p.yaw_inertia_kg_m2(),
    );
    // Fossen's m2c for 3 DOF: c13 = -(m22 v + m23 r), c23 = m11 u.
    let c13 = -(m[(1, 1)] * v + m[(1, 2)] * r);
    let c23 = m[(0, 0)] * u;
    let c = Matrix3::new(0.0, 0.0, c13, 0.0, 0.0, c23, -c13, -c23, 0.0);
    let d = Matrix3::from_diagonal(&Vector3::new(
        -(p.x_u_kg_per_s + p.x_uu_kg_per_m * u.abs()),
        -(p.y_v_kg_per_s + p.y_vv_kg_per_m * v.abs()),
        -(p.n_r_kg_m2_per_s + p.n_rr_kg_m2 * r.abs()),
    ));
    let nu_r = Vector3::new(u, v, r);
    let tau = Vector3::new(inputs.surge_force_n, 0.0, inputs.yaw_moment_nm);
    let nu_r_dot = m.lu().solve(&(tau - c * nu_r - d * nu_r)).unwrap();
    let water = field.at(Vector2::new(px, py), t);
    let (s, co) = psi.sin_cos();
    [
        co * u - s * v + water.velocity_mps.x,
        s * u + co * v + water.velocity_mps.y,
        r + water.turn_rate_radps(),
        nu_r_dot.x,
        nu_r_dot.y,
        nu_r_dot.z,
        1.0,
    ]
}

/// Runs both integrations for `seconds` from `start` and returns the largest position
/// difference (m) and the final heading difference (rad).
fn both_ways(
    p: &VehicleParams,
    field: &CurrentField,
    inputs: &Inputs,
    start: VehicleState,
    seconds: f64,
) -> (f64, f64) {
    let dt = 0.01;
    let mut shoal = start;
    let water = field.at(start.position_m(), 0.0);
    let (s, c) = start.psi_rad.sin_cos();
    let mut by_hand = [
        start.x_m,
        start.y_m,
        start.psi_rad,
        start.u_mps - (c * water.velocity_mps.x + s * water.velocity_mps.y),
        start.v_mps - (-s * water.velocity_mps.x + c * water.velocity_mps.y),
        start.r_radps - water.turn_rate_radps(),
        0.0,
    ];
    let mut worst = 0.0f64;
    for _ in 0..(seconds / dt).round() as usize {
        // A field that moves in time is given from the step's start, as the vehicle does.
        let t0 = by_hand[6];
        let step_field = match *field {
            CurrentField::Uniform {
                start_mps,
                rate_mps2,
            } => CurrentField::Uniform {
                start_mps: start_mps + rate_mps2 * t0,
                rate_mps2,
            },
            spatial => spatial,
        };
        shoal = step_in_field(p, &shoal, inputs, &step_field, dt);
        by_hand = crate::integrator::rk4_step(
            |x| {
                let mut y = *x;
                y[6] -= t0;
                relative_state_derivative_by_hand(p, &step_field, inputs, &y)
            },
            &by_hand,
            dt,
        );
        worst = worst.max((shoal.x_m - by_hand[0]).hypot(shoal.y_m - by_hand[1]));
    }
    (worst, (shoal.psi_rad - by_hand[2]).abs())
}

fn shear() -> CurrentField {
    CurrentField::Spatial(CurrentConfig::Shear {
        speed_mps: 0.3,
        direction_rad: 0.0,
        gradient_per_s: 0.01,
    })
}

#[test]
fn in_a_shear_the_model_agrees_with_an_independent_integration_in_relative_velocity() {
    for p in [VehicleParams::odin(), prestero_table()] {
        let inputs = Inputs {
            surge_force_n: 20.0,
            yaw_moment_nm: 0.3,
        };
        let start = VehicleState {
            psi_rad: std::f64::consts::FRAC_PI_2,
            u_mps: 1.0,
            ..VehicleState::default()
        };
        let (dp, dpsi) = both_ways(&p, &shear(), &inputs, start, 60.0);
        assert!(dp < 1e-6 && dpsi < 1e-8, "{dp} m, {dpsi} rad");
    }
}

#[test]
fn inside_a_vortex_core_and_in_its_outer_flow_the_model_agrees_too() {
    let inputs = Inputs {
        surge_force_n: 50.0,
        yaw_moment_nm: 0.0,
    };
    for (center, core) in [([5.0, 40.0], 200.0), ([0.0, -30.0], 5.0)] {
        let field = CurrentField::Spatial(CurrentConfig::Vortex {
            center_m: center,
            circulation_m2ps: 300.0,
            core_radius_m: core,
        });
        let start = VehicleState {
            u_mps: 0.5,
            ..VehicleState::default()
        };
        let (dp, dpsi) = both_ways(&VehicleParams::odin(), &field, &inputs, start, 40.0);
        assert!(dp < 1e-6 && dpsi < 1e-8, "core {core}: {dp} m, {dpsi} rad");
    }
}

#[test]
fn a_current_that_speeds_up_carries_the_vehicle_as_an_independent_integration_says() {
    let field = CurrentField::Uniform {
        start_mps: Vector2::new(0.1, -0.2),
        rate_mps2: Vector2::new(0.004, 0.002),
    };
    let inputs = Inputs {
        surge_force_n: 10.0,
        yaw_moment_nm: -0.2,
    };
    let start = VehicleState {
        u_mps: 1.2,
        ..VehicleState::default()
    };
    let (dp, dpsi) = both_ways(&prestero_table(), &field, &inputs, start, 60.0);
    assert!(dp < 1e-6 && dpsi < 1e-8, "{dp} m, {dpsi} rad");
}

#[test]
fn an_odin_crossing_a_shear_ends_metres_and_degrees_from_the_constant_current_model() {
    // Open loop for 60 s across a 0.01 1/s shear: the current's rate along the path and the
    // water's turn rate move the vehicle, against the model that takes the current at each
    // step as uniform and steady (the simpler model, the gradient terms left out).
    let p = VehicleParams::odin();
    let inputs = Inputs {
        surge_force_n: 100.0,
        yaw_moment_nm: 0.0,
    };
    let config = CurrentConfig::Shear {
        speed_mps: 0.0,
        direction_rad: 0.0,
        gradient_per_s: 0.01,
    };
    let field = CurrentField::Spatial(config);
    let mut full = VehicleState {
        psi_rad: std::f64::consts::FRAC_PI_2,
        u_mps: 1.0,
        ..VehicleState::default()
    };
    let mut simple = full;
    let mut process = crate::current::CurrentProcess::new(config, 0, 0.01);
    for k in 0..6000 {
        full = step_in_field(&p, &full, &inputs, &field, 0.01);
        let held = process.at(k, simple.position_m());
        simple = step_in_current(&p, &simple, &inputs, held, 0.01);
    }
    let apart_m = (full.position_m() - simple.position_m()).norm();
    let turned_deg = (full.psi_rad - simple.psi_rad).abs().to_degrees();
    // The figures the issue that asked for these terms measured on its own: 9.9 m, 17 degrees.
    assert!(
        (apart_m - 9.9).abs() < 0.5 && (turned_deg - 17.0).abs() < 1.0,
        "{apart_m} m, {turned_deg} degrees"
    );
}
