//! Futex waits and wakes on words in memory shared between processes (not `FUTEX_PRIVATE`):
//! the lockstep gate's and the bench floor's wake-ups.

use std::sync::atomic::AtomicU32;
use std::time::Duration;

/// FUTEX_WAIT: sleeps while `word` still holds `expected`, at most `timeout`. Spurious returns
/// are possible (and a signal, or a changed word, returns at once); callers re-check their
/// condition.
pub fn futex_wait(word: &AtomicU32, expected: u32, timeout: Duration) {
    let ts = crate::clock::timespec(timeout);
    // Every outcome (woken, timed out, EAGAIN, EINTR) means "look again".
    let _ = rustix::thread::futex::wait(
        word,
        rustix::thread::futex::Flags::empty(),
        expected,
        Some(&ts),
    );
}

/// A wake count for every waiter. The kernel reads the count as an `int`: `u32::MAX` would be
/// -1, which wakes one.
pub const WAKE_ALL: u32 = i32::MAX as u32;

/// FUTEX_WAKE: wakes up to `count` waiters on `word` ([`WAKE_ALL`]: every one).
pub fn futex_wake(word: &AtomicU32, count: u32) {
    let _ = rustix::thread::futex::wake(word, rustix::thread::futex::Flags::empty(), count);
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::Ordering;
    use std::time::Instant;

    #[test]
    fn a_wake_ends_a_wait_on_a_changed_word_and_a_timeout_ends_one_on_an_unchanged_word() {
        let word = AtomicU32::new(0);
        let t = Instant::now();
        futex_wait(&word, 0, Duration::from_millis(20));
        assert!(
            t.elapsed() >= Duration::from_millis(15),
            "timed out, not woken"
        );
        // A word that no longer holds `expected` returns at once.
        let t = Instant::now();
        futex_wait(&word, 7, Duration::from_secs(30));
        assert!(t.elapsed() < Duration::from_secs(10));
        std::thread::scope(|s| {
            s.spawn(|| {
                while word.load(Ordering::SeqCst) == 0 {
                    futex_wait(&word, 0, Duration::from_secs(30));
                }
            });
            std::thread::sleep(Duration::from_millis(20));
            word.store(1, Ordering::SeqCst);
            futex_wake(&word, WAKE_ALL);
        });
    }
}
