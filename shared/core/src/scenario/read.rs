//! Reading a scenario file: TOML as users write it, or the exact JSON form `shoal run` hands
//! its vehicle processes ([`Scenario::config_json`]); both end in [`Scenario::from_config`].

use super::{Scenario, ScenarioConfig, ScenarioError};
use std::path::Path;

impl Scenario {
    /// Reads, parses and validates a scenario file: TOML, or (a `.json` file) the same
    /// fields as [`Scenario::config_json`] writes them.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|io| ScenarioError::Read {
            path: path.to_owned(),
            io,
        })?;
        if path.extension().is_some_and(|e| e == "json") {
            Self::from_json_str(&text, path)
        } else {
            Self::from_toml_str(&text, path)
        }
    }

    /// The configuration as JSON, its name made explicit: what `shoal run` hands its vehicle
    /// processes. Every vehicle parses the whole scenario, N vehicles' tables, so a fleet's
    /// start-up parses N^2 of them; JSON parses several times faster than TOML. Exact: every
    /// number is written shortest-round-trip and read back to the bit (serde_json's
    /// `float_roundtrip`), so the scenario read back equals this one.
    pub fn config_json(&self) -> String {
        let mut config = self.config.clone();
        config.name = Some(self.name.clone());
        // A config of finite numbers, strings, tables and arrays always serialises.
        serde_json::to_string(&config).unwrap_or_default()
    }

    /// Parses and validates the JSON form of a scenario ([`Scenario::config_json`]).
    pub fn from_json_str(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let mut de = serde_json::Deserializer::from_str(text);
        let config: ScenarioConfig = serde_path_to_error::deserialize(&mut de).map_err(|e| {
            let field = e.path().to_string();
            let inner = e.into_inner();
            ScenarioError::Syntax {
                path: path.to_owned(),
                line: inner.line(),
                column: inner.column(),
                field: if field.is_empty() || field == "." {
                    String::new()
                } else {
                    format!("`{field}`: ")
                },
                // Its message without serde_json's own " at line L column C".
                message: {
                    let m = inner.to_string();
                    m.split(" at line ").next().unwrap_or(&m).to_owned()
                },
            }
        })?;
        Self::from_config(config, path)
    }

    /// Parses and validates scenario text; `path` is used in messages and for the default name.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let meaningful = text.lines().any(|l| {
            let l = l.trim();
            !l.is_empty() && !l.starts_with('#')
        });
        if !meaningful {
            return Err(ScenarioError::Empty {
                path: path.to_owned(),
            });
        }
        let syntax = |e: toml::de::Error, field: String| {
            let (line, column) = e.span().map_or((1, 1), |s| line_column(text, s.start));
            let field = if field.is_empty() || field == "." {
                String::new()
            } else {
                format!("`{field}`: ")
            };
            ScenarioError::Syntax {
                path: path.to_owned(),
                line,
                column,
                field,
                message: e.message().replace('\n', " ").trim().to_owned(),
            }
        };
        let de = toml::Deserializer::parse(text).map_err(|e| syntax(e, String::new()))?;
        let config: ScenarioConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            let field = e.path().to_string();
            syntax(e.into_inner(), field)
        })?;
        Self::from_config(config, path)
    }
}

/// 1-based line and column of a byte offset.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = text.get(..offset.min(text.len())).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}
