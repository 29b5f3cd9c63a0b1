//! A sweep file ([`SweepConfig`]) read and expanded into its runs ([`Sweep`]): a base
//! scenario, the swept fields (dotted paths into it, a grid of values or a uniform draw) and
//! the seeds.

use anyhow::{bail, Context, Result};
use serde::Deserialize;
use shoal_core::scenario::Scenario;
use std::path::{Path, PathBuf};

/// The sweep file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepConfig {
    /// The base scenario, relative to the sweep file. Required.
    pub base: PathBuf,
    /// Seeds per point: the scenario's `seed` takes 0..seeds. Default 1 (the base's seed).
    #[serde(default)]
    pub seeds: Option<u64>,
    /// Monte Carlo draws per grid point (required with `uniform` parameters). Default 1.
    #[serde(default)]
    pub samples: Option<u64>,
    /// The seed of the Monte Carlo draws. Default 0.
    #[serde(default)]
    pub draw_seed: u64,
    /// The swept fields, in column order.
    pub parameters: Vec<Parameter>,
}

/// One swept field.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Parameter {
    /// A dotted path into the scenario: `current.speed_mps`, `vehicles[2].x_m`.
    pub field: String,
    /// Grid values.
    pub values: Option<Vec<f64>>,
    /// A uniform draw [low, high) per Monte Carlo sample.
    pub uniform: Option<[f64; 2]>,
    /// Named values of a field that takes a name (`link.topology`: `["star", "peer",
    /// "relay"]`): the run's value is the choice's index, its text the name.
    pub choices: Option<Vec<String>>,
}

impl Parameter {
    /// The text of value `v` of this parameter in a table: a choice's name, or the number.
    pub fn label(&self, v: f64) -> Option<&str> {
        let choices = self.choices.as_ref()?;
        choices.get(v as usize).map(String::as_str)
    }
}

/// One run of a sweep: its index, the values of the swept fields, its seed.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// Index in the whole sweep (0-based): the `run` column.
    pub index: usize,
    /// The value of each parameter.
    pub values: Vec<f64>,
    /// The scenario seed (`None`: the base's).
    pub seed: Option<u64>,
}

/// A loaded sweep: the base scenario's text and its runs.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// The sweep file.
    pub path: PathBuf,
    /// The base scenario file.
    pub base_path: PathBuf,
    /// Its text.
    pub base: toml::Table,
    /// The configuration.
    pub config: SweepConfig,
    /// Every run, in index order.
    pub runs: Vec<RunSpec>,
}

impl Sweep {
    /// Reads and expands a sweep file (every run's scenario is built and checked when it
    /// runs: a bad value is that run's error, not the sweep's). Every error is the input's: a
    /// file that cannot be read, is not a sweep file or asks for nothing.
    pub fn load(path: &Path) -> Result<Self> {
        Self::read(path).map_err(|e| shoal_base::error::BadInput(format!("{e:#}")).into())
    }

    fn read(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let config: SweepConfig = toml::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{}: {}", path.display(), e.message()))?;
        if config.parameters.is_empty() && config.seeds.unwrap_or(1) <= 1 {
            bail!("{}: `parameters`: nothing to sweep", path.display());
        }
        let base_path = path.parent().unwrap_or(Path::new(".")).join(&config.base);
        let base_text = std::fs::read_to_string(&base_path).with_context(|| {
            format!(
                "{}: `base`: reading {}",
                path.display(),
                base_path.display()
            )
        })?;
        let base: toml::Table = toml::from_str(&base_text)
            .map_err(|e| anyhow::anyhow!("{}: {}", base_path.display(), e.message()))?;
        let mut grid: Vec<Vec<f64>> = vec![Vec::new()];
        let mut any_uniform = false;
        for (i, p) in config.parameters.iter().enumerate() {
            let at = format!("{}: `parameters[{i}]` ({})", path.display(), p.field);
            let named: Option<Vec<f64>> = p
                .choices
                .as_ref()
                .map(|c| (0..c.len()).map(|i| i as f64).collect());
            let values = match (&p.values, &named) {
                (Some(_), Some(_)) => {
                    bail!("{at}: give exactly one of `values`, `choices` and `uniform`")
                }
                (v, n) => v.as_ref().or(n.as_ref()),
            };
            match (values, &p.uniform) {
                (Some(values), None) => {
                    if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
                        bail!("{at}: `values` must be finite numbers, at least one");
                    }
                    grid = grid
                        .into_iter()
                        .flat_map(|g| {
                            values.iter().map(move |&v| {
                                let mut g = g.clone();
                                g.push(v);
                                g
                            })
                        })
                        .collect();
                }
                (None, Some([lo, hi])) => {
                    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                        bail!("{at}: `uniform` must be [low, high] with low < high");
                    }
                    any_uniform = true;
                    for g in &mut grid {
                        g.push(f64::NAN); // drawn per sample below
                    }
                }
                _ => bail!("{at}: give exactly one of `values`, `choices` and `uniform`"),
            }
        }
        if any_uniform != config.samples.is_some() {
            bail!(
                "{}: `samples`: required exactly when a parameter is `uniform`",
                path.display()
            );
        }
        let samples = config.samples.unwrap_or(1);
        let seeds: Vec<Option<u64>> = match config.seeds {
            None => vec![None],
            Some(0) => bail!("{}: `seeds`: must be at least 1", path.display()),
            Some(n) => (0..n).map(Some).collect(),
        };
        let mut runs = Vec::new();
        for g in &grid {
            for sample in 0..samples {
                let values: Vec<f64> = g
                    .iter()
                    .zip(&config.parameters)
                    .enumerate()
                    .map(|(i, (&v, p))| match p.uniform {
                        Some([lo, hi]) => {
                            let u =
                                shoal_core::current::uniform(config.draw_seed, i as u64, sample);
                            lo + (hi - lo) * u
                        }
                        None => v,
                    })
                    .collect();
                for &seed in &seeds {
                    runs.push(RunSpec {
                        index: runs.len(),
                        values: values.clone(),
                        seed,
                    });
                }
            }
        }
        Ok(Self {
            path: path.to_owned(),
            base_path,
            base,
            config,
            runs,
        })
    }

    /// The scenario of `run`: the base with the run's values set.
    pub fn scenario_of(&self, run: &RunSpec) -> Result<Scenario, String> {
        let text = self.text_of(run)?;
        Scenario::from_toml_str(&text, &self.base_path).map_err(|e| e.to_string())
    }

    /// The scenario text of a run: the base with its values and seed set.
    pub fn text_of(&self, run: &RunSpec) -> Result<String, String> {
        let mut t = self.base.clone();
        for (p, &v) in self.config.parameters.iter().zip(&run.values) {
            let set = match p.label(v) {
                Some(name) => set_value(&mut t, &p.field, toml::Value::String(name.to_owned())),
                None => set_field(&mut t, &p.field, v),
            };
            set.map_err(|e| format!("`{}`: {e}", p.field))?;
        }
        if let Some(seed) = run.seed {
            t.insert("seed".into(), toml::Value::Integer(seed as i64));
        }
        // A kept run's scenario.toml names the base, not itself.
        if !t.contains_key("name") {
            let stem = self.base_path.file_stem().map(|s| s.to_string_lossy());
            let name = stem.map_or_else(|| "sweep".to_owned(), |s| s.into_owned());
            t.insert("name".into(), toml::Value::String(name));
        }
        toml::to_string(&t).map_err(|e| e.to_string())
    }
}

/// Sets `path` (dotted, with `[i]` for array elements) in a TOML table to `v`, creating
/// missing tables; a whole `v` replaces an integer as an integer, and 0 or 1 a boolean.
fn set_field(t: &mut toml::Table, path: &str, v: f64) -> Result<(), String> {
    let (here, name) = walk(t, path)?;
    let value = match here.get(&name) {
        Some(toml::Value::Integer(_)) if v.fract() == 0.0 => toml::Value::Integer(v as i64),
        // A switch swept as 0 and 1 (`control.predict_states`).
        Some(toml::Value::Boolean(_)) if v == 0.0 || v == 1.0 => toml::Value::Boolean(v == 1.0),
        Some(toml::Value::Boolean(_)) => {
            return Err(format!(
                "`{name}` is a switch: sweep it over 0 and 1, got {v}"
            ))
        }
        _ => toml::Value::Float(v),
    };
    here.insert(name, value);
    Ok(())
}

/// Sets `path` (as [`set_field`]) to the value `v` as it is.
fn set_value(t: &mut toml::Table, path: &str, v: toml::Value) -> Result<(), String> {
    let (here, name) = walk(t, path)?;
    here.insert(name, v);
    Ok(())
}

/// The table holding the last part of `path`, and that part's name (tables on the way
/// created).
fn walk<'t>(t: &'t mut toml::Table, path: &str) -> Result<(&'t mut toml::Table, String), String> {
    let mut parts = path.split('.').peekable();
    let mut here: &mut toml::Table = t;
    while let Some(part) = parts.next() {
        let (name, index) = match part.split_once('[') {
            Some((n, rest)) => {
                let i: usize = rest
                    .strip_suffix(']')
                    .and_then(|i| i.parse().ok())
                    .ok_or_else(|| format!("bad index in `{part}`"))?;
                (n, Some(i))
            }
            None => (part, None),
        };
        if parts.peek().is_none() && index.is_none() {
            return Ok((here, name.to_owned()));
        }
        let entry = here
            .entry(name.to_owned())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let entry = match index {
            None => entry,
            Some(i) => entry
                .as_array_mut()
                .and_then(|a| a.get_mut(i))
                .ok_or_else(|| format!("`{name}` has no element {i}"))?,
        };
        here = entry
            .as_table_mut()
            .ok_or_else(|| format!("`{part}` is not a table"))?;
    }
    Err("empty field path".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_field_path_sets_nested_tables_and_array_elements() {
        let mut t: toml::Table =
            toml::from_str("a = 1\n[[vehicles]]\nx_m = 0.0\n[[vehicles]]\nx_m = 1.0\n").unwrap();
        set_field(&mut t, "a", 3.0).unwrap();
        set_field(&mut t, "current.speed_mps", 0.25).unwrap();
        set_field(&mut t, "vehicles[1].x_m", 7.5).unwrap();
        assert_eq!(t["a"], toml::Value::Integer(3));
        assert_eq!(t["current"]["speed_mps"], toml::Value::Float(0.25));
        assert_eq!(t["vehicles"][1]["x_m"], toml::Value::Float(7.5));
        assert!(set_field(&mut t, "vehicles[5].x_m", 1.0).is_err());
        assert!(set_field(&mut t, "a.b", 1.0).is_err());
        set_value(&mut t, "link.topology", toml::Value::String("peer".into())).unwrap();
        assert_eq!(t["link"]["topology"], toml::Value::String("peer".into()));
    }
}
