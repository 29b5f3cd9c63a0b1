//! Fault-injection specifications, as written on the command line (`--fault kill:3@60`) or in
//! a scenario (`faults = ["stop:2@40-45"]`). Times are simulation times.

/// Who a fault hits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// The coordinator process.
    Coordinator,
    /// Vehicle with this id.
    Vehicle(u32),
}

/// What is done to the target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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
/// use shoal_shared::faults::*;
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
