//! How a run is executed ([`Mode`]) and how logs are written ([`LogFormat`]).

use crate::choice::Choice;

/// How the closed loop is executed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// One process per vehicle plus a coordinator, tick by tick (see [`Choice::about`]).
    Lockstep,
    /// One process per vehicle plus a coordinator, each on its own wall-clock timer.
    Realtime,
    /// Everything in one process, tick by tick: the reference.
    InProcess,
}

impl Choice for Mode {
    const ALL: &'static [Self] = &[Mode::Lockstep, Mode::Realtime, Mode::InProcess];

    fn name(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
            Mode::InProcess => "in-process",
        }
    }

    fn about(self) -> &'static str {
        match self {
            Mode::Lockstep => {
                "one process per vehicle plus a coordinator over iceoryx2, tick by tick; \
                 deterministic, byte-identical to in-process"
            }
            Mode::Realtime => {
                "one process per vehicle plus a coordinator, each on its own wall-clock timer \
                 (--time-scale K runs K times faster than real time)"
            }
            Mode::InProcess => "everything in this process, tick by tick (the reference)",
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Mode {
    /// True for the modes that run a process per vehicle.
    pub fn is_multi_process(self) -> bool {
        self != Mode::InProcess
    }
}

/// How a process writes its log lines on stderr.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogFormat {
    /// Human-readable lines (coloured only on a terminal).
    Text,
    /// One JSON object per line.
    Json,
}

impl Choice for LogFormat {
    const ALL: &'static [Self] = &[LogFormat::Text, LogFormat::Json];

    fn name(self) -> &'static str {
        match self {
            LogFormat::Text => "text",
            LogFormat::Json => "json",
        }
    }

    fn about(self) -> &'static str {
        match self {
            LogFormat::Text => "human-readable lines (coloured only on a terminal)",
            LogFormat::Json => "one JSON object per line",
        }
    }
}

impl std::fmt::Display for LogFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_mode_is_found_by_the_name_summary_json_spells() {
        for &m in Mode::ALL {
            assert_eq!(Mode::named(m.name()), Some(m));
            assert_eq!(serde_json::to_value(m).unwrap(), m.name());
        }
        assert_eq!(Mode::named("inprocess"), None);
        assert_eq!(Mode::names(), "lockstep, realtime, in-process");
        assert!(!Mode::InProcess.is_multi_process() && Mode::Realtime.is_multi_process());
    }
}
