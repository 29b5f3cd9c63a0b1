//! Fuzzing on the stable toolchain (proptest): the scenario parser and the received-value
//! bounds never panic, and every refusal is one line. The suite runs a short smoke (256 cases
//! per property, from a fixed seed so that CI is
//! reproducible); for 10^6 inputs per property, from a fresh seed each time:
//! `PROPTEST_CASES=1000000 PROPTEST_RNG_SEED=$RANDOM cargo test --profile release-test -p shoal-core --test fuzz`.

use proptest::prelude::*;
use shoal_core::bounds::StateBounds;
use shoal_core::model::VehicleState;
use shoal_core::scenario::Scenario;
use std::path::Path;

fn triangle() -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/triangle.toml"),
    )
    .unwrap()
}

/// An edit of a valid scenario: replace a span by text drawn from the scenario's own alphabet,
/// numbers and the special values a parser must survive.
fn edit() -> impl Strategy<Value = (f64, f64, String)> {
    let token = prop_oneof![
        "[ -~\\n]{0,12}",
        Just("nan".to_owned()),
        Just("inf".to_owned()),
        Just("-inf".to_owned()),
        Just("1e309".to_owned()),
        Just("-0.0".to_owned()),
        Just("[[".to_owned()),
        Just("]]".to_owned()),
        Just("\"".to_owned()),
        Just("=".to_owned()),
        Just("[[vehicles]]\nid = 9\n".to_owned()),
        Just("\u{0}".to_owned()),
        Just("ж".to_owned()),
        any::<i64>().prop_map(|i| i.to_string()),
        any::<f64>().prop_map(|x| format!("{x:?}")),
    ];
    (0.0..1.0f64, 0.0..0.05f64, token)
}

fn apply(text: &str, (at, len, with): &(f64, f64, String)) -> String {
    let chars: Vec<char> = text.chars().collect();
    let start = ((at * chars.len() as f64) as usize).min(chars.len());
    let end = (start + (len * chars.len() as f64) as usize).min(chars.len());
    let mut out: String = chars[..start].iter().collect();
    out.push_str(with);
    out.extend(&chars[end..]);
    out
}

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
    fn an_edited_scenario_is_accepted_or_refused_in_one_line_never_a_panic(
        edits in proptest::collection::vec(edit(), 1..4),
    ) {
        let mut text = triangle();
        for e in &edits {
            text = apply(&text, e);
        }
        match Scenario::from_toml_str(&text, Path::new("fuzz.toml")) {
            Ok(sc) => {
                // What is accepted runs: its bounds are finite and it has vehicles.
                let b = StateBounds::of(&sc);
                prop_assert!(b.position_m.is_finite() && b.speed_mps.is_finite());
                prop_assert!(sc.n() >= 1);
            }
            Err(e) => prop_assert!(one_line(&e), "{e}"),
        }
    }

    #[test]
    fn any_text_is_refused_in_one_line_or_accepted_never_a_panic(text in "\\PC{0,400}") {
        if let Err(e) = Scenario::from_toml_str(&text, Path::new("fuzz.toml")) {
            prop_assert!(one_line(&e), "{e}");
        }
    }

    #[test]
    fn any_state_is_judged_without_a_panic_and_an_accepted_one_is_finite_and_bounded(
        bits in proptest::array::uniform7(any::<u64>()),
    ) {
        let b = StateBounds::of(&Scenario::from_toml_str(&triangle(), Path::new("t.toml")).unwrap());
        let v = bits.map(f64::from_bits);
        let s = VehicleState { x_m: v[1], y_m: v[2], psi_rad: v[3], u_mps: v[4], v_mps: v[5], r_radps: v[6] };
        match b.check_state(v[0], &s) {
            Ok(()) => {
                prop_assert!(v.iter().all(|x| x.is_finite()));
                prop_assert!(s.u_mps.abs() <= b.speed_mps && s.x_m.abs() <= b.position_m);
            }
            Err(e) => prop_assert!(one_line(&e), "{e}"),
        }
    }
}
