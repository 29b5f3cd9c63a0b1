//! The launcher's signal count: SIGINT/SIGTERM counted from [`install_signal_handlers`] on
//! (the first stops a run cooperatively, the second kills at once).

use anyhow::{Context, Result};
use std::sync::atomic::{AtomicUsize, Ordering};

/// SIGINT/SIGTERM received since [`install_signal_handlers`].
static SIGNALS: AtomicUsize = AtomicUsize::new(0);

/// Counts SIGINT/SIGTERM from now on. A thread of signal-hook's iterator counts them;
/// installing again is a no-op.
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
