//! Running a scenario as N vehicle processes plus a coordinator: the [`Fleet`] of children
//! (`fleet`), the [`Plan`] of faults and restarts it carries out (`plan`), the run's
//! [`EventLog`] (`events`), and where the processes go ([`Pin`], `placement`). Also the
//! launcher's signal handling (SIGINT/SIGTERM counted: the first stops the run cooperatively,
//! the second kills at once) and the small helpers the run and the benchmark share.

mod events;
mod fleet;
mod placement;
mod plan;

pub use events::EventLog;
pub use fleet::{ChildSpec, Fleet, Proc, SpecFactory};
pub use placement::{
    pin_bridge_with_fleet, pin_process, probe_lockstep, BridgePin, Pin, Placement, PlacementProbe,
    PROBE_MAX_N, PROBE_ROUNDS, UNPINNED_MARGIN,
};
pub use plan::{OnFailure, Plan, Restart, RestartPolicy};

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

/// SIGINT/SIGTERM received since [`install_signal_handlers`].
static SIGNALS: AtomicUsize = AtomicUsize::new(0);

/// Counts SIGINT/SIGTERM from now on (first: stop cooperatively; second: abort at once). A
/// thread of signal-hook's iterator counts them; installing again is a no-op.
pub fn install_signal_handlers() -> Result<()> {
    static INSTALLED: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    if INSTALLED.get().is_some() {
        return Ok(());
    }
    let mut signals = signal_hook::iterator::Signals::new([
        signal_hook::consts::SIGINT,
        signal_hook::consts::SIGTERM,
    ])
    .context("installing the SIGINT/SIGTERM handlers")?;
    std::thread::spawn(move || {
        for _ in signals.forever() {
            SIGNALS.fetch_add(1, Ordering::SeqCst);
        }
    });
    let _ = INSTALLED.set(());
    Ok(())
}

/// Signals received so far.
pub fn signals_received() -> usize {
    SIGNALS.load(Ordering::SeqCst)
}

/// Grace after the `stop` line before SIGTERM.
pub const STOP_GRACE: Duration = Duration::from_millis(700);
/// Grace after SIGTERM before SIGKILL.
pub const TERM_GRACE: Duration = Duration::from_millis(500);

/// How a supervised run ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Every child exited on its own (crashes and kills are faults, handled and recorded;
    /// whether the coordinator finished is for the caller to judge).
    Completed,
    /// SIGINT/SIGTERM to `shoal`.
    Interrupted,
}

/// A child's exit status in words.
pub fn describe(s: Option<ExitStatus>) -> String {
    use std::os::unix::process::ExitStatusExt;
    match s {
        None => "running".into(),
        Some(s) => match (s.code(), s.signal()) {
            (Some(c), _) => format!("exit code {c}"),
            (None, Some(sig)) => format!("killed by signal {sig}"),
            _ => "unknown status".into(),
        },
    }
}

/// The last non-empty line of a log file (for error messages).
pub fn last_line(path: &Path) -> String {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| {
            t.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .map(str::to_owned)
        })
        .unwrap_or_else(|| format!("(nothing in {})", path.display()))
}

/// Where the child binaries are: `dir` if given, else next to the running `shoal`.
pub fn binary(dir: Option<&Path>, name: &str) -> Result<PathBuf> {
    let dir = match dir {
        Some(d) => d.to_owned(),
        None => std::env::current_exe()
            .context("locating shoal")?
            .parent()
            .context("shoal's directory")?
            .to_owned(),
    };
    let p = dir.join(name);
    if !p.is_file() {
        bail!(
            "{} not found (built with `cargo build --release --workspace`?)",
            p.display()
        );
    }
    Ok(p)
}

/// User + system CPU seconds of all reaped children of this process so far. Through libc:
/// rustix has no `getrusage`.
pub fn children_cpu_s() -> f64 {
    // SAFETY: a zeroed rusage is a valid value; the kernel only writes into it.
    let ru = unsafe {
        let mut ru: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_CHILDREN, &mut ru);
        ru
    };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_exit_status_is_said_in_words_and_a_log_by_its_last_line() {
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(describe(None), "running");
        assert_eq!(describe(Some(ExitStatus::from_raw(2 << 8))), "exit code 2");
        assert_eq!(
            describe(Some(ExitStatus::from_raw(9))),
            "killed by signal 9"
        );
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("x.log");
        std::fs::write(&log, "first\nerror: the last one\n\n  \n").unwrap();
        assert_eq!(last_line(&log), "error: the last one");
        assert!(last_line(&dir.path().join("none.log")).contains("nothing in"));
    }

    #[test]
    fn a_missing_binary_is_an_error_naming_it_and_the_build_command() {
        let dir = tempfile::tempdir().unwrap();
        let e = binary(Some(dir.path()), "shoal-vehicle").unwrap_err();
        assert!(e.to_string().contains("shoal-vehicle not found"), "{e}");
        assert!(e.to_string().contains("--workspace"), "{e}");
        std::fs::write(dir.path().join("shoal-vehicle"), "").unwrap();
        assert_eq!(
            binary(Some(dir.path()), "shoal-vehicle").unwrap(),
            dir.path().join("shoal-vehicle")
        );
    }
}
