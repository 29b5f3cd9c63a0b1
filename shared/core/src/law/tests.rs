//! The law interface: the registry's errors, the checks on what a law returns, and that a run
//! fails in one line, rows kept, when its law does.

use super::*;
use crate::sim::{run_in_process, RowSink, SimError};

fn triangle(extra_control: &str) -> Result<Scenario, ScenarioError> {
    let text = include_str!("../../../../scenarios/triangle.toml")
        .replace("duration_s = 300.0", "duration_s = 5.0")
        .replace("[control]\n", &format!("[control]\n{extra_control}"));
    Scenario::from_toml_str(&text, std::path::Path::new("scenarios/triangle.toml"))
}

#[derive(Default)]
struct Rows {
    formation_lines: usize,
}

impl RowSink for Rows {
    fn trajectory(&mut self, _text: &str) -> std::io::Result<()> {
        Ok(())
    }
    fn formation(&mut self, text: &str) -> std::io::Result<()> {
        self.formation_lines += text.lines().count();
        Ok(())
    }
}

/// A law that goes wrong at `t_fail_s` in the way `how` says.
struct Faulty {
    t_fail_s: f64,
    how: &'static str,
}

impl FormationLaw for Faulty {
    fn step(&mut self, know: &Knowledge<'_>, orders: &mut Orders) -> Result<(), LawError> {
        orders
            .commands_mps2
            .extend_from_slice(&know.measured.commands_mps2);
        if know.t_s >= self.t_fail_s {
            match self.how {
                "raise" => return Err(LawError::new("faulty", know.t_s, "raised: boom")),
                "nan" => orders.commands_mps2[1].y = f64::NAN,
                _ => {
                    orders.commands_mps2.pop();
                }
            }
        }
        Ok(())
    }
}

#[test]
fn an_unknown_law_is_refused_naming_the_field_and_the_known_laws() {
    let sc = triangle("law = \"nope\"\n").unwrap();
    let e = Laws::builtin().build(&sc).err().unwrap().to_string();
    assert!(e.contains("`control.law`"), "{e}");
    assert!(e.contains("\"nope\"") && e.contains("paper"), "{e}");
}

#[test]
fn the_paper_law_refuses_parameters_it_does_not_take() {
    let sc = triangle("law_params = { gain = 1.0 }\n").unwrap();
    let e = Laws::builtin().build(&sc).err().unwrap().to_string();
    assert!(e.contains("`control.law_params`: paper:"), "{e}");
    assert!(e.contains("`gain`"), "{e}");
}

#[test]
fn the_default_law_is_the_paper_law() {
    let sc = triangle("").unwrap();
    assert_eq!(sc.config.control.law, "paper");
    assert!(Laws::builtin().build(&sc).is_ok());
}

#[test]
fn a_law_that_raises_returns_nan_or_too_few_commands_ends_the_run_with_its_rows_kept() {
    let sc = triangle("").unwrap();
    for (how, said) in [
        ("raise", "raised: boom"),
        ("nan", "non-finite command [NaN, NaN]"),
        ("short", "returned 2 commands for 3 vehicles"),
    ] {
        let mut law = [Box::new(Faulty { t_fail_s: 1.0, how }) as Box<dyn FormationLaw>];
        let mut rows = Rows::default();
        let e = run_in_process(&sc, &mut law, &mut rows, &mut |_, _| {}).unwrap_err();
        let text = e.to_string();
        assert!(matches!(e, SimError::Law(_)), "{how}: {text}");
        if how == "nan" {
            assert!(text.contains("for vehicle 2"), "{text}");
        } else {
            assert!(text.contains(said), "{how}: {text}");
        }
        assert!(text.contains("t = 1 s"), "{how}: {text}");
        // The header and the rows of t = 0 .. 0.99 s, and that of t = 1 s (measured before
        // the law ran): what was logged stays.
        assert_eq!(rows.formation_lines, 1 + 101, "{how}");
    }
}

#[test]
fn laws_are_open_a_program_adds_and_replaces_them_by_name() {
    fn build(_: &Scenario, _: &toml::Table) -> Result<Box<dyn FormationLaw>, String> {
        Ok(Box::new(Faulty {
            t_fail_s: f64::INFINITY,
            how: "raise",
        }))
    }
    let entry = LawEntry {
        name: "mine",
        summary: "a test's",
        build,
    };
    let laws = Laws::builtin().with(entry).with(entry);
    let names: Vec<_> = laws.entries().iter().map(|e| e.name).collect();
    assert_eq!(names, ["paper", "mine"]);
    let sc = triangle("law = \"mine\"\n").unwrap();
    let mut law = laws.build_all(&sc).unwrap();
    let mut rows = Rows::default();
    run_in_process(&sc, &mut law, &mut rows, &mut |_, _| {}).unwrap();
    assert_eq!(rows.formation_lines, 1 + 501);
}

#[test]
fn parameters_name_the_field_a_law_refuses() {
    #[derive(Debug, serde::Deserialize, Default)]
    #[serde(deny_unknown_fields, default)]
    struct P {
        #[allow(dead_code)]
        k_per_s2: f64,
    }
    let table: toml::Table = toml::from_str("k_per_s2 = \"x\"").unwrap();
    let e = params::<P>(&table).unwrap_err();
    assert!(e.contains("`k_per_s2`"), "{e}");
    assert!(!e.contains('\n'), "one line: {e}");
    let table: toml::Table = toml::from_str("kk = 1.0").unwrap();
    let e = params::<P>(&table).unwrap_err();
    assert!(e.starts_with("unknown field `kk`"), "{e}");
}
