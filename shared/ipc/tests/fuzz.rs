//! Fuzzing on the stable toolchain (proptest) of what crosses a process boundary: any bytes
//! as a state, command or medium message, and any line on the control channel, are judged without a
//! panic, every refusal is one line, and whatever is accepted is what the checks promise. The
//! suite runs a short smoke (256 cases per property, from a fixed seed so that CI is
//! reproducible); for 10^6 inputs per property, from a fresh seed each time:
//! `PROPTEST_CASES=1000000 PROPTEST_RNG_SEED=$RANDOM cargo test --profile release-test -p shoal-ipc --test fuzz`.

use proptest::prelude::*;
use shoal_core::bounds::StateBounds;
use shoal_ipc::control::{FromChild, ToChild};
use shoal_ipc::protocol::{
    check_command, check_state, from_wire, MediumMsg, VehicleCommandMsg, VehicleStateMsg,
    HEARD_PER_TICK, PROTOCOL_VERSION,
};

const BOUNDS: StateBounds = StateBounds {
    position_m: 1e5,
    heading_rad: 1e4,
    speed_mps: 100.0,
    yaw_rate_radps: 20.0,
    time_s: 1e4,
    command_mps2: 1e4,
};

fn one_line(e: &dyn std::fmt::Display) -> bool {
    !e.to_string().trim().contains('\n')
}

/// The suite's runs draw from one fixed seed, so that a CI run is reproducible; a campaign
/// names its own seed with `PROPTEST_RNG_SEED` (and its length with `PROPTEST_CASES`).
fn config() -> ProptestConfig {
    let mut config = ProptestConfig::default();
    if std::env::var_os("PROPTEST_RNG_SEED").is_none() {
        config.rng_seed = proptest::test_runner::RngSeed::Fixed(0x5_40a1);
    }
    // The seed and the minimal input are printed on failure; there is no lib.rs beside a
    // test file to persist regressions next to.
    config.failure_persistence = None;
    config
}

proptest! {
    #![proptest_config(config())]
    #[test]
    fn any_state_sized_bytes_are_judged_and_an_accepted_one_is_sound(
        bytes in proptest::collection::vec(any::<u8>(), std::mem::size_of::<VehicleStateMsg>()),
        n in 1usize..=256,
    ) {
        let m: VehicleStateMsg = bytemuck::pod_read_unaligned(&bytes);
        match check_state(&m, n, &BOUNDS) {
            Ok(()) => {
                prop_assert!((1..=n as u32).contains(&m.vehicle_id));
                let s = m.state();
                prop_assert!([m.t_s, s.x_m, s.y_m, s.psi_rad, s.u_mps, s.v_mps, s.r_radps, m.medium_m[0], m.medium_m[1]]
                    .iter()
                    .all(|x| x.is_finite()));
            }
            Err(e) => prop_assert!(one_line(&e), "{e}"),
        }
    }

    #[test]
    fn any_command_is_judged_and_an_accepted_active_one_is_finite(
        seq in any::<u64>(), t_bits in any::<u64>(), u1 in any::<u64>(), u2 in any::<u64>(),
        version in prop_oneof![Just(PROTOCOL_VERSION), any::<u32>()], id in 0u32..300, active in 0u32..3,
    ) {
        let m = VehicleCommandMsg {
            protocol_version: version, vehicle_id: id, seq, t_s: f64::from_bits(t_bits),
            incarnation: 0, pid: 1, flags: 0, active,
            u1_mps2: f64::from_bits(u1), u2_mps2: f64::from_bits(u2),
            heard_by: [0; HEARD_PER_TICK], heard_seq: [0; HEARD_PER_TICK],
        };
        match check_command(&m, 7, &BOUNDS) {
            Ok(()) => {
                prop_assert_eq!(m.vehicle_id, 7);
                prop_assert!(m.t_s.is_finite());
                if active != 0 {
                    prop_assert!(m.u1_mps2.is_finite() && m.u2_mps2.is_finite());
                }
            }
            Err(e) => prop_assert!(one_line(&e), "{e}"),
        }
    }

    #[test]
    fn any_heard_transmission_is_judged_and_an_accepted_one_is_of_the_fleet_and_not_ahead(
        seq in any::<u64>(), by in proptest::array::uniform4(any::<u32>()),
        sent in proptest::array::uniform4(any::<u64>()), few in proptest::array::uniform4(0u32..9),
    ) {
        // Small senders too, where most are valid.
        let heard_by = [0, 1, 2, 3].map(|m| if m % 2 == 0 { few[m] } else { by[m] });
        let m = VehicleCommandMsg {
            protocol_version: PROTOCOL_VERSION, vehicle_id: 3, seq, t_s: 0.0,
            incarnation: 0, pid: 1, flags: 0, active: 1, u1_mps2: 0.0, u2_mps2: 0.0,
            heard_by, heard_seq: sent,
        };
        match m.heard(2, 6) {
            Ok(heard) => {
                for h in heard {
                    prop_assert!(h.sent_k <= seq);
                    if let shoal_core::onboard::medium::Sender::Vehicle(j) = h.by {
                        prop_assert!(j < 6 && j != 2);
                    }
                }
            }
            Err(e) => prop_assert!(one_line(&e), "{e}"),
        }
    }

    #[test]
    fn any_medium_entry_is_judged_and_an_accepted_copy_is_within_bounds(
        bytes in proptest::collection::vec(any::<u8>(), std::mem::size_of::<MediumMsg>()),
        version in prop_oneof![Just(PROTOCOL_VERSION), Just(0u32), any::<u32>()],
    ) {
        let mut m: MediumMsg = from_wire(&bytes, "fuzz").unwrap();
        m.protocol_version = version;
        match m.copies(m.vehicle_id, &BOUNDS) {
            Ok(copies) => {
                for p in copies.into_iter().flatten() {
                    prop_assert!(p.sample.state.is_finite() && p.sample.t_s.is_finite());
                }
            }
            Err(e) => prop_assert!(one_line(&e), "{e}"),
        }
    }

    #[test]
    fn any_control_line_is_parsed_or_refused_in_one_line_and_an_accepted_one_prints_back(
        line in prop_oneof![
            "\\PC{0,200}",
            "(ready|at|event|stats|start|go|stop) \\PC{0,120}",
            "event \\{\"kind\":\"[a-z_]{0,20}\"\\PC{0,80}",
        ],
    ) {
        match line.parse::<FromChild>() {
            Ok(m) => {
                let again: FromChild = m.to_string().parse().unwrap();
                prop_assert_eq!(again, m);
            }
            Err(e) => prop_assert!(one_line(&e), "{e}"),
        }
        match line.parse::<ToChild>() {
            Ok(m) => prop_assert_eq!(m.to_string().parse::<ToChild>().unwrap(), m),
            Err(e) => prop_assert!(one_line(&e), "{e}"),
        }
    }
}
