//! A child's tie to the launcher that started it: [`die_with_parent`], called first thing in
//! every Shoal binary's `main`, takes the death signal the launcher asked for in
//! [`PARENT_DEATH_ENV`] (see `launch`'s `children`).
//!
//! The launcher used to set it between `fork` and `exec`; a `pre_exec` hook makes the standard
//! library fork the launcher, copying its page tables, so starting the k-th child cost O(k)
//! and a fleet O(N^2) (at N = 1024, most of a 30-s start-up). Without the hook, `posix_spawn`
//! starts children with a `vfork`-like clone whatever the launcher's size, and each child makes
//! the same system call itself.

/// `SIGNAL:PID`: the signal a child wants when process PID (its launcher) dies.
pub const PARENT_DEATH_ENV: &str = "SHOAL_PARENT_DEATH";

/// The value of [`PARENT_DEATH_ENV`] for a child of this process that should get `signal`.
pub fn parent_death_value(signal: rustix::process::Signal) -> String {
    format!("{}:{}", signal.as_raw(), std::process::id())
}

/// Asks for the death signal [`PARENT_DEATH_ENV`] names (and removes the variable from this
/// process's environment), and takes it at once if that parent
/// is already gone (it died before this call: the kernel would never send it). Nothing to do
/// without the variable (a binary started by hand); a malformed one is an error for the caller
/// to report, never a silent orphan.
pub fn die_with_parent() -> std::io::Result<()> {
    let Some(value) = std::env::var_os(PARENT_DEATH_ENV) else {
        return Ok(());
    };
    // For this process only: a child it starts some other way than the launcher's `ChildSet`
    // (which sets its own) must not read this process's parent as its own and end itself.
    // Called first thing in `main`, before any other thread exists.
    std::env::remove_var(PARENT_DEATH_ENV);
    let bad = || {
        std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{PARENT_DEATH_ENV}={value:?}: expected SIGNAL:PID"),
        )
    };
    let text = value.to_str().ok_or_else(bad)?;
    let (sig, pid) = text.split_once(':').ok_or_else(bad)?;
    let sig: i32 = sig.parse().map_err(|_| bad())?;
    let pid: i32 = pid.parse().map_err(|_| bad())?;
    let signal = rustix::process::Signal::from_named_raw(sig).ok_or_else(bad)?;
    rustix::process::set_parent_process_death_signal(Some(signal))?;
    // Set before this check: a parent dying after it sends the signal, one dying before it
    // has already reparented this process.
    let parent = rustix::process::getppid().map_or(0, |p| p.as_raw_nonzero().get());
    if parent != pid {
        rustix::process::kill_process(rustix::process::getpid(), signal)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_value_names_the_signal_and_this_process() {
        let v = parent_death_value(rustix::process::Signal::TERM);
        assert_eq!(v, format!("15:{}", std::process::id()));
    }

    #[test]
    fn the_variable_is_taken_once_and_not_handed_on_and_a_bad_one_is_an_error() {
        let parent = rustix::process::getppid().unwrap().as_raw_nonzero().get();
        std::env::set_var(PARENT_DEATH_ENV, format!("15:{parent}"));
        die_with_parent().unwrap();
        assert!(
            std::env::var_os(PARENT_DEATH_ENV).is_none(),
            "left for a grandchild"
        );
        std::env::set_var(PARENT_DEATH_ENV, "TERM");
        let e = die_with_parent().unwrap_err();
        assert!(e.to_string().contains("expected SIGNAL:PID"), "{e}");
        // Nothing to do without it.
        assert!(die_with_parent().is_ok());
    }
}
