//! Watching processes through pidfds: a pidfd becomes readable the instant its process exits
//! (any process, not only a child), which is how a `kill -9` is noticed within a millisecond.

use crate::clock::{monotonic_ns, timespec_ns};
use std::os::fd::OwnedFd;

/// A process watched through a pidfd.
#[derive(Debug)]
pub struct Pidfd {
    fd: OwnedFd,
    /// The watched pid.
    pub pid: u32,
}

impl Pidfd {
    /// Opens a pidfd for `pid` (fails if it no longer exists, or for pid 0).
    pub fn open(pid: u32) -> std::io::Result<Self> {
        let raw = i32::try_from(pid).map_err(|_| rustix::io::Errno::INVAL)?;
        let p = rustix::process::Pid::from_raw(raw).ok_or(rustix::io::Errno::INVAL)?;
        let fd = rustix::process::pidfd_open(p, rustix::process::PidfdFlags::empty())?;
        Ok(Self { fd, pid })
    }

    /// True if the process has exited (does not wait).
    pub fn exited(&self) -> bool {
        !wait_exits(&[((), self)], None).is_empty()
    }

    /// Sends `sig` to the process this pidfd names (never to a recycled pid: once the process
    /// is reaped, the signal goes nowhere and this is an error).
    pub fn signal(&self, sig: crate::process::Signal) -> std::io::Result<()> {
        Ok(rustix::process::pidfd_send_signal(&self.fd, sig)?)
    }
}

/// Waits until one of `watched` exits or the CLOCK_MONOTONIC instant `until_ns` (None: return
/// at once). Returns the keys of those that exited.
pub fn wait_exits<K: Copy>(watched: &[(K, &Pidfd)], until_ns: Option<u64>) -> Vec<K> {
    use rustix::event::{PollFd, PollFlags};
    let mut fds: Vec<PollFd<'_>> = watched
        .iter()
        .map(|(_, p)| PollFd::new(&p.fd, PollFlags::IN))
        .collect();
    loop {
        let left = until_ns.map_or(0, |t| t.saturating_sub(monotonic_ns()));
        match rustix::event::poll(&mut fds, Some(&timespec_ns(left))) {
            Err(rustix::io::Errno::INTR) => {
                if until_ns.is_some_and(|t| monotonic_ns() < t) {
                    continue;
                }
                return Vec::new();
            }
            Err(_) | Ok(0) => return Vec::new(),
            Ok(_) => {
                return fds
                    .iter()
                    .zip(watched)
                    .filter(|(f, _)| !f.revents().is_empty())
                    .map(|(_, (k, _))| *k)
                    .collect()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pidfd_turns_readable_when_its_process_exits_and_not_before() {
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let p = Pidfd::open(child.id()).unwrap();
        let me = Pidfd::open(std::process::id()).unwrap();
        assert!(!p.exited());
        let soon = monotonic_ns() + 5_000_000;
        assert!(wait_exits(&[(1, &p), (2, &me)], Some(soon)).is_empty());
        assert!(monotonic_ns() >= soon, "waited until the instant");
        child.kill().unwrap();
        let later = monotonic_ns() + 10_000_000_000;
        assert_eq!(wait_exits(&[(1, &p), (2, &me)], Some(later)), [1]);
        assert!(p.exited());
        child.wait().unwrap();
        assert!(Pidfd::open(0).is_err());
        assert!(Pidfd::open(u32::MAX).is_err());
    }
}
