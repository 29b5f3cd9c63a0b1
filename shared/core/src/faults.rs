//! Fault-injection specifications, as written on the command line (`--fault kill:3@60`) or in
//! a scenario (`faults = ["stop:2@40-45"]`). Times are simulation times. [`Target`] is also how
//! the rest of Shoal names a process of a run (the launcher's children, the subject of an
//! event): `coordinator` or `vehicle N`.

/// A process of a run: who a fault hits, which child the launcher supervises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Target {
    /// The coordinator process.
    Coordinator,
    /// Vehicle with this id.
    Vehicle(u32),
}

impl std::fmt::Display for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Target::Coordinator => write!(f, "coordinator"),
            Target::Vehicle(id) => write!(f, "vehicle {id}"),
        }
    }
}

impl std::str::FromStr for Target {
    type Err = String;

    /// The [`Display`](std::fmt::Display) form: `coordinator` or `vehicle N`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.strip_prefix("vehicle ") {
            _ if s == "coordinator" => Ok(Target::Coordinator),
            Some(id) => id
                .parse()
                .map(Target::Vehicle)
                .map_err(|_| format!("`{s}`: not a vehicle id")),
            None => Err(format!("`{s}` is neither `coordinator` nor `vehicle N`")),
        }
    }
}

impl serde::Serialize for Target {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for Target {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// What is done to the target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Action {
    /// SIGKILL (kill -9).
    Kill,
    /// SIGSTOP (frozen).
    Stop,
    /// SIGCONT (the end of a `stop:ID@T1-T2`).
    Continue,
    /// Start it again if it is not running (a new incarnation).
    Restart,
}

/// One fault at one simulation time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fault {
    /// When, s (simulation time).
    pub t_s: f64,
    /// What.
    pub action: Action,
    /// Whom.
    pub target: Target,
}

/// Why a fault specification is not valid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("fault `{spec}`: {reason} (forms: kill:ID@T, stop:ID@T1-T2, restart:ID@T; ID a vehicle id or `coordinator`)")]
pub struct FaultError {
    /// The specification as given.
    pub spec: String,
    /// What is wrong.
    pub reason: String,
}

/// Parses one specification for a fleet of `n` vehicles and a run of `duration_s`. A `stop`
/// yields two faults (stop and continue).
///
/// ```
/// use shoal_core::faults::*;
/// let f = parse("stop:2@40-45", 6, 200.0).unwrap();
/// assert_eq!(f[0], Fault { t_s: 40.0, action: Action::Stop, target: Target::Vehicle(2) });
/// assert_eq!(f[1].action, Action::Continue);
/// assert!(parse("kill:9@10", 6, 200.0).is_err());
/// ```
pub fn parse(spec: &str, n: usize, duration_s: f64) -> Result<Vec<Fault>, FaultError> {
    let err = |reason: &str| FaultError {
        spec: spec.to_owned(),
        reason: reason.to_owned(),
    };
    let (what, when) = spec.split_once('@').ok_or_else(|| err("missing @TIME"))?;
    let (action, who) = what
        .split_once(':')
        .ok_or_else(|| err("missing ACTION:TARGET"))?;
    let target = match who {
        "coordinator" => Target::Coordinator,
        id => {
            let id: u32 = id
                .parse()
                .map_err(|_| err("the target is neither a vehicle id nor `coordinator`"))?;
            if id == 0 || id as usize > n {
                return Err(err(&format!("vehicle {id} is outside 1..={n}")));
            }
            Target::Vehicle(id)
        }
    };
    let time = |s: &str| -> Result<f64, FaultError> {
        let t: f64 = s.parse().map_err(|_| err("the time is not a number"))?;
        if !(t.is_finite() && (0.0..=duration_s).contains(&t)) {
            return Err(err(&format!(
                "time {t} is outside the run (0..={duration_s} s)"
            )));
        }
        Ok(t)
    };
    match action {
        "kill" => Ok(vec![Fault {
            t_s: time(when)?,
            action: Action::Kill,
            target,
        }]),
        "restart" => Ok(vec![Fault {
            t_s: time(when)?,
            action: Action::Restart,
            target,
        }]),
        "stop" => {
            let (a, b) = when
                .split_once('-')
                .ok_or_else(|| err("stop needs T1-T2"))?;
            let (a, b) = (time(a)?, time(b)?);
            if b <= a {
                return Err(err("T2 must be after T1"));
            }
            Ok(vec![
                Fault {
                    t_s: a,
                    action: Action::Stop,
                    target,
                },
                Fault {
                    t_s: b,
                    action: Action::Continue,
                    target,
                },
            ])
        }
        _ => Err(err("unknown action (kill, stop, restart)")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_target_reads_back_what_it_prints_in_text_and_json() {
        for t in [
            Target::Coordinator,
            Target::Vehicle(1),
            Target::Vehicle(256),
        ] {
            assert_eq!(t.to_string().parse::<Target>(), Ok(t));
            let json = serde_json::to_string(&t).unwrap();
            assert_eq!(serde_json::from_str::<Target>(&json).unwrap(), t);
        }
        assert_eq!(Target::Vehicle(3).to_string(), "vehicle 3");
        assert!("vehicle x".parse::<Target>().is_err());
        assert!("3".parse::<Target>().is_err());
        assert_eq!(
            serde_json::to_string(&Action::Continue).unwrap(),
            "\"continue\""
        );
    }

    #[test]
    fn every_form_parses_and_bad_ones_say_why() {
        assert_eq!(
            parse("kill:3@60", 6, 200.0).unwrap(),
            vec![Fault {
                t_s: 60.0,
                action: Action::Kill,
                target: Target::Vehicle(3)
            }]
        );
        assert_eq!(
            parse("kill:coordinator@80", 6, 200.0).unwrap()[0].target,
            Target::Coordinator
        );
        assert_eq!(
            parse("restart:3@90", 6, 200.0).unwrap()[0].action,
            Action::Restart
        );
        for (bad, why) in [
            ("kill:3", "missing @TIME"),
            ("kill@3", "ACTION:TARGET"),
            ("zap:3@1", "unknown action"),
            ("kill:x@1", "neither"),
            ("kill:7@1", "outside 1..=6"),
            ("kill:1@500", "outside the run"),
            ("stop:1@5", "T1-T2"),
            ("stop:1@5-4", "after"),
        ] {
            let e = parse(bad, 6, 200.0).unwrap_err();
            assert!(e.to_string().contains(why), "{bad}: {e}");
        }
    }
}
