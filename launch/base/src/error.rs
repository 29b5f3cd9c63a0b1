//! What went wrong, as far as the exit code is concerned: [`BadInput`] (the user's input was
//! refused: exit code 2), [`Interrupted`] (SIGINT/SIGTERM: 130), anything else (1); and
//! [`exit_code_for`], which reads that from an error's chain.

/// An error caused by the user's input (bad scenario, bad arguments, non-empty `--out`):
/// `shoal` exits with code 2 for these, 1 for everything else.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// The run was interrupted by SIGINT/SIGTERM (exit code 130).
#[derive(Debug, thiserror::Error)]
#[error("interrupted")]
pub struct Interrupted;

/// Exit code for an error: 2 for bad input anywhere in its chain, 130 if interrupted, 1
/// otherwise.
pub fn exit_code_for(e: &anyhow::Error) -> u8 {
    if e.chain().any(|c| c.is::<Interrupted>()) {
        return 130;
    }
    let bad = e
        .chain()
        .any(|c| c.is::<BadInput>() || c.is::<shoal_core::scenario::ScenarioError>());
    if bad {
        2
    } else {
        1
    }
}

/// A duration in seconds given by the user: finite, > 0 and below 10^9 s, else refused
/// naming `what` (the option or field it came from).
pub fn seconds(s: f64, what: &str) -> Result<std::time::Duration, BadInput> {
    if s.is_finite() && s > 0.0 && s < 1e9 {
        Ok(std::time::Duration::from_secs_f64(s))
    } else {
        Err(BadInput(format!(
            "{what} {s}: must be a number of seconds > 0"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_input_anywhere_in_the_chain_exits_2_an_interruption_130_the_rest_1() {
        let bad = anyhow::Error::new(BadInput("--mode x".into())).context("shoal run");
        assert_eq!(exit_code_for(&bad), 2);
        let stopped = anyhow::Error::new(Interrupted).context("the run");
        assert_eq!(exit_code_for(&stopped), 130);
        assert_eq!(exit_code_for(&anyhow::anyhow!("disk full")), 1);
    }

    #[test]
    fn a_duration_must_be_positive_finite_seconds() {
        assert_eq!(
            seconds(1.5, "--deadline-s").unwrap(),
            std::time::Duration::from_millis(1500)
        );
        for s in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e10] {
            let e = seconds(s, "--deadline-s").unwrap_err().to_string();
            assert!(e.starts_with("--deadline-s") && e.contains("> 0"), "{e}");
        }
    }
}
