//! The navigation's errors against their laws: exact when exact, drift in proportion to the
//! distance for constant errors, t^1.5 for a random walk, sensors that hold between samples,
//! a heading-dependent deviation, a water-tracking DVL that drifts with the current, and USBL
//! fixes whose error grows with range and that arrive late or not at all.

use super::*;
use crate::link::{LinkConfig, LinkParams, LinkPreset};
use nalgebra::Vector2;
use proptest::prelude::*;
use std::sync::Arc;

const DT_S: f64 = 0.01;

fn state(x: f64, y: f64, psi: f64) -> crate::model::VehicleState {
    crate::model::VehicleState {
        x_m: x,
        y_m: y,
        psi_rad: psi,
        u_mps: 1.5,
        v_mps: 0.0,
        r_radps: 0.0,
    }
}

/// Runs a vehicle straight along `psi` at 1.5 m/s for `steps` under `current_mps` (its ground
/// velocity includes the current); returns the estimate's position error at each step.
fn run_straight(
    nav: &mut Navigation,
    psi: f64,
    steps: u64,
    current_mps: Vector2<f64>,
) -> Vec<Vector2<f64>> {
    let mut errors = Vec::new();
    let mut p = Vector2::zeros();
    let body_current = nalgebra::Rotation2::new(psi).inverse() * current_mps;
    for k in 0..steps {
        let mut x = state(p.x, p.y, psi);
        x.u_mps += body_current.x;
        x.v_mps += body_current.y;
        let e = nav.estimate(k, &x, current_mps);
        errors.push(Vector2::new(e.x_m - p.x, e.y_m - p.y));
        nav.advance(k, &x, current_mps);
        p += DT_S * (nalgebra::Rotation2::new(psi) * Vector2::new(x.u_mps, x.v_mps));
    }
    errors
}

#[test]
fn exact_sensing_reports_the_true_state_bit_for_bit() {
    let mut n = Navigation::new(SensingConfig::default(), 3, 1, DT_S);
    let x = state(12.5, -3.0, 0.3);
    assert_eq!(n.estimate(10, &x, Vector2::new(0.3, 0.1)), x);
    n.advance(10, &x, Vector2::zeros());
    assert_eq!(n.estimate(11, &x, Vector2::zeros()), x);
}

#[test]
fn perfect_sensors_over_dead_reckoning_add_no_error() {
    // Sensing that is not exact but whose errors are all zero but a rate: dead reckoning
    // itself must not drift (the error state integrates only the sensors' errors).
    let c = SensingConfig {
        dvl_rate_hz: 100.0,
        ..Default::default()
    };
    let mut n = Navigation::new(c, 1, 1, DT_S);
    let errors = run_straight(&mut n, 0.4, 5_000, Vector2::zeros());
    assert!(errors.iter().all(|e| e.norm() < 1e-12));
}

proptest! {
    #[test]
    fn constant_errors_drift_in_proportion_to_the_distance_made_good(
        seed in 0u64..500, id in 1u32..50, psi in -3.0..3.0f64,
    ) {
        let c = SensingConfig {
            compass_bias_rad: 0.01,
            dvl_scale_error: 0.003,
            ..Default::default()
        };
        let mut n = Navigation::new(c, seed, id, DT_S);
        let (b, s) = n.constant_errors();
        let steps = 2_000;
        let errors = run_straight(&mut n, psi, steps + 1, Vector2::zeros());
        let distance = 1.5 * DT_S * steps as f64;
        // (1 + s) R(b) - I over the distance: |.| = sqrt((1+s)^2 - 2(1+s)cos b + 1).
        let per_m = ((1.0 + s).powi(2) - 2.0 * (1.0 + s) * b.cos() + 1.0).sqrt();
        let got = errors[steps as usize].norm();
        prop_assert!((got - per_m * distance).abs() < 1e-9 * (1.0 + distance), "{got} vs {}", per_m * distance);
    }
}

#[test]
fn a_velocity_random_walk_grows_the_position_error_as_t_to_the_1_5() {
    // Over many vehicles, the rms error at 4T over that at T: 4^1.5 = 8 for a random walk
    // integrated once (a white velocity noise would give 2).
    let c = SensingConfig {
        velocity_random_walk_mps_per_sqrt_s: 0.001,
        ..Default::default()
    };
    let t_steps = 1_000usize;
    let (mut at_t, mut at_4t) = (0.0, 0.0);
    for id in 1..=200u32 {
        let mut n = Navigation::new(c, 11, id, DT_S);
        let errors = run_straight(&mut n, 0.0, 4 * t_steps as u64 + 1, Vector2::zeros());
        at_t += errors[t_steps].norm_squared();
        at_4t += errors[4 * t_steps].norm_squared();
    }
    let ratio = (at_4t / at_t).sqrt();
    assert!((ratio - 8.0).abs() < 1.2, "rms growth 4T / T = {ratio}");
    // And its size: sigma_x(t) = q sqrt(t^3 / 3) per axis.
    let t = 4.0 * t_steps as f64 * DT_S;
    let expected = 0.001 * (t.powi(3) / 3.0).sqrt() * 2f64.sqrt();
    let rms = (at_4t / 200.0).sqrt();
    assert!(
        (rms / expected - 1.0).abs() < 0.2,
        "rms {rms} vs {expected}"
    );
}

#[test]
fn slow_sensors_hold_their_samples_between_them() {
    let c = SensingConfig {
        heading_noise_rad: 0.01,
        speed_noise_mps: 0.01,
        gyro_noise_radps: 0.001,
        compass_rate_hz: 10.0,
        dvl_rate_hz: 5.0,
        gyro_rate_hz: 50.0,
        ..Default::default()
    };
    let mut n = Navigation::new(c, 2, 3, DT_S);
    let mut seen = Vec::new();
    for k in 0..100 {
        let x = state(0.0, 0.0, 0.001 * k as f64);
        seen.push(n.estimate(k, &x, Vector2::zeros()));
        n.advance(k, &x, Vector2::zeros());
    }
    let changes = |f: &dyn Fn(&crate::model::VehicleState) -> f64| {
        seen.windows(2).filter(|w| f(&w[0]) != f(&w[1])).count()
    };
    assert_eq!(changes(&|s| s.psi_rad), 9, "10 Hz over 1 s");
    assert_eq!(changes(&|s| s.u_mps), 4, "5 Hz over 1 s");
    assert_eq!(changes(&|s| s.r_radps), 49, "50 Hz over 1 s");
}

#[test]
fn the_compass_deviation_varies_with_the_heading() {
    let c = SensingConfig {
        compass_deviation_rad: 0.02,
        ..Default::default()
    };
    let n = Navigation::new(c, 5, 1, DT_S);
    let errors: Vec<f64> = (0..36)
        .map(|i| {
            let psi = i as f64 * 10f64.to_radians();
            n.estimate(0, &state(0.0, 0.0, psi), Vector2::zeros())
                .psi_rad
                - psi
        })
        .collect();
    let max = errors.iter().cloned().fold(f64::MIN, f64::max);
    let min = errors.iter().cloned().fold(f64::MAX, f64::min);
    assert!(max > 0.019 && min < -0.019, "{min}..{max}");
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    assert!(mean.abs() < 1e-3, "no net bias over a circle: {mean}");
}

#[test]
fn a_water_tracking_dvl_drifts_with_the_current_and_a_bottom_locked_one_does_not() {
    let current = Vector2::new(0.2, -0.1);
    let mut locked = SensingConfig {
        altitude_m: 20.0,
        dvl_max_altitude_m: Some(30.0),
        dvl_rate_hz: 100.0,
        ..Default::default()
    };
    let mut n = Navigation::new(locked, 1, 1, DT_S);
    let e = run_straight(&mut n, 0.7, 1_001, current);
    assert!(e[1_000].norm() < 1e-12);
    locked.altitude_m = 80.0;
    let mut n = Navigation::new(locked, 1, 1, DT_S);
    let e = run_straight(&mut n, 0.7, 1_001, current);
    // Over 10 s it misses the current's 10 s of set: -current * t.
    assert!((e[1_000] + 10.0 * current).norm() < 1e-9, "{:?}", e[1_000]);
}

#[test]
fn a_gps_fix_resets_the_error_to_its_own_noise() {
    let c = SensingConfig {
        compass_bias_rad: 0.05,
        fix_period_s: 10.0,
        fix_noise_m: 0.0,
        ..Default::default()
    };
    let mut n = Navigation::new(c, 1, 2, DT_S);
    let (b, _) = n.constant_errors();
    let e = run_straight(&mut n, 0.0, 1_002, Vector2::zeros());
    // 999 steps at 1.5 m/s made good at the bias b: 2 |sin(b / 2)| per metre.
    let drifted = 999.0 * 0.015 * 2.0 * (b / 2.0).sin().abs();
    assert!(
        (e[999].norm() / drifted - 1.0).abs() < 1e-9,
        "{} vs {drifted}",
        e[999].norm()
    );
    assert!(e[1_000].norm() < 1e-12, "the fix: {}", e[1_000].norm());
    assert!(
        (e[1_001].norm() / (drifted / 999.0) - 1.0).abs() < 0.01,
        "one step's drift again"
    );
}

fn usbl_config(noise_per_m: f64, period_s: f64) -> SensingConfig {
    SensingConfig {
        compass_bias_rad: 0.05,
        usbl: Some(UsblConfig {
            transceiver_m: [0.0, 0.0],
            period_s,
            noise_m: 0.0,
            noise_per_m,
        }),
        ..Default::default()
    }
}

/// Vehicle 1 held at `range_m` from the transceiver, moving: its fixes' errors.
fn usbl_errors(
    c: SensingConfig,
    link: Option<Arc<LinkParams>>,
    range_m: f64,
    steps: u64,
) -> Vec<f64> {
    let mut n = Navigation::new(c, 3, 1, DT_S);
    if let Some(l) = link {
        n.over_link(l, 0);
    }
    (0..steps)
        .map(|k| {
            let x = state(range_m, 0.0, 1.0);
            let e = n.estimate(k, &x, Vector2::zeros());
            n.advance(k, &x, Vector2::zeros());
            (e.x_m - range_m).hypot(e.y_m)
        })
        .collect()
}

#[test]
fn a_usbl_fix_arrives_after_the_sound_has_travelled_and_its_error_grows_with_range() {
    // Pings every 2 s; at 1500 m the fix takes 1 s to arrive.
    let near = usbl_errors(usbl_config(0.0, 2.0), None, 1_500.0, 400);
    // Drift before the fix lands (the estimate drifts from the start at 0.05 rad).
    assert!(near[299] > near[200] && near[299] > 1e-3, "{}", near[299]);
    // The fix of the ping at step 200 lands at 300, carried forward by the dead reckoning
    // since: the error is what drifted in the last second.
    assert!(
        near[300] < near[299] / 2.0,
        "{} -> {}",
        near[299],
        near[300]
    );
    assert!(
        (near[300] - near[100]).abs() < 1e-9,
        "one second of drift in both"
    );
    // With a range error the fixes at 1500 m are worse than at 150 m.
    let rms = |r: f64| {
        let c = SensingConfig {
            compass_bias_rad: 0.0,
            ..usbl_config(0.01, 0.1)
        };
        let e = usbl_errors(c, None, r, 20_000);
        (e[5_000..].iter().map(|x| x * x).sum::<f64>() / 15_000.0).sqrt()
    };
    let (r150, r1500) = (rms(150.0), rms(1_500.0));
    assert!(
        (r150 / (0.01 * 150.0 * 2f64.sqrt()) - 1.0).abs() < 0.15,
        "{r150}"
    );
    assert!((r1500 / r150 - 10.0).abs() < 1.5, "{r1500} / {r150}");
}

#[test]
fn usbl_fixes_over_a_lossy_link_are_lost_with_it() {
    let c = LinkConfig {
        preset: LinkPreset::AcousticModem,
        loss_within_range: Some(0.5),
        ..Default::default()
    };
    let link = Arc::new(c.resolve(&[1], DT_S, 1, 3).unwrap().unwrap());
    let period = link.frame_s();
    let steps = 200 * link.frame_steps();
    let e = usbl_errors(usbl_config(0.0, period), Some(link.clone()), 500.0, steps);
    // A fix that lands makes the error drop; about half the pings land.
    let drops = e.windows(2).filter(|w| w[1] < w[0] * 0.5).count();
    assert!((60..=140).contains(&drops), "{drops} of 200 fixes landed");
    // The same run with every fix delivered lands them all.
    let ideal = usbl_errors(usbl_config(0.0, period), None, 500.0, steps);
    let all = ideal.windows(2).filter(|w| w[1] < w[0] * 0.5).count();
    assert!(all >= 195, "{all}");
}

#[test]
fn the_table_refuses_bad_values_naming_the_field() {
    let bad = |c: SensingConfig| c.validate(DT_S).unwrap_err().0;
    assert_eq!(
        bad(SensingConfig {
            gyro_noise_radps: -1.0,
            ..Default::default()
        }),
        "gyro_noise_radps"
    );
    assert_eq!(
        bad(SensingConfig {
            dvl_rate_hz: 3.0,
            ..Default::default()
        }),
        "dvl_rate_hz"
    );
    assert_eq!(bad(usbl_config(0.0, 0.0)), "usbl.period_s");
    assert_eq!(bad(usbl_config(0.0, 0.015)), "usbl.period_s");
    assert_eq!(
        bad(SensingConfig {
            dvl_max_altitude_m: Some(f64::NAN),
            ..Default::default()
        }),
        "dvl_max_altitude_m"
    );
}
