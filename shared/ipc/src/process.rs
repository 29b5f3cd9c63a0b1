//! Processes, as the launcher, the benchmark and the tests see them: signals by pid, by
//! process group or through a [`crate::pidfd::Pidfd`]; whether a pid is alive; the effective
//! user; the CPU time of reaped children and of the calling thread; a process's death signal;
//! the machine's names (uname); owners of files; a child's open-files limit; network
//! namespaces. Everything the crates above need of the kernel about processes goes through
//! here, so that they hold no system call of their own.

use std::os::fd::AsFd;
use std::path::Path;
use std::process::Command;

pub use rustix::process::Signal;

/// The effective uid of this process.
pub fn euid() -> u32 {
    rustix::process::geteuid().as_raw()
}

/// True when this process runs as root (uid 0).
pub fn is_root() -> bool {
    rustix::process::geteuid().is_root()
}

fn pid_of(pid: i32) -> std::io::Result<rustix::process::Pid> {
    rustix::process::Pid::from_raw(pid).ok_or_else(|| rustix::io::Errno::INVAL.into())
}

/// True unless no process `pid` exists: `kill(pid, 0)` fails with ESRCH only then (EPERM
/// means it exists, and is another user's).
pub fn is_alive(pid: i32) -> bool {
    pid_of(pid).is_ok_and(|p| rustix::process::test_kill_process(p) != Err(rustix::io::Errno::SRCH))
}

/// Sends `sig` to process `pid`. Prefer a pidfd where the process is a child (a pid can be
/// recycled once it is reaped).
pub fn signal(pid: i32, sig: Signal) -> std::io::Result<()> {
    Ok(rustix::process::kill_process(pid_of(pid)?, sig)?)
}

/// Sends `sig` to every process of process group `pgid`.
pub fn signal_group(pgid: i32, sig: Signal) -> std::io::Result<()> {
    Ok(rustix::process::kill_process_group(pid_of(pgid)?, sig)?)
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

/// User + system CPU seconds of the calling thread.
pub fn thread_cpu_s() -> f64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::ThreadCPUTime);
    t.tv_sec as f64 + t.tv_nsec as f64 / 1e9
}

/// The signal this process gets when its parent dies (`PR_SET_PDEATHSIG`).
pub fn set_death_signal(sig: Signal) -> std::io::Result<()> {
    Ok(rustix::process::set_parent_process_death_signal(Some(sig))?)
}

/// This machine's host name (uname's nodename).
pub fn host_name() -> String {
    rustix::system::uname()
        .nodename()
        .to_string_lossy()
        .into_owned()
}

/// The running kernel's release (uname's release).
pub fn kernel_release() -> String {
    rustix::system::uname()
        .release()
        .to_string_lossy()
        .into_owned()
}

/// Gives `path` to user `uid` and group `gid`.
pub fn chown(path: &Path, uid: u32, gid: u32) -> std::io::Result<()> {
    Ok(rustix::fs::chown(
        path,
        Some(rustix::fs::Uid::from_raw(uid)),
        Some(rustix::fs::Gid::from_raw(gid)),
    )?)
}

/// Makes `cmd` start with at most `files` open files (soft and hard limit) and without the
/// privilege to raise them (CAP_SYS_RESOURCE dropped from its bounding set, so the exec'd
/// program lacks it even when started by root): a machine that holds fewer than a fleet asks.
pub fn limit_open_files(cmd: &mut Command, files: u64) {
    use std::os::unix::process::CommandExt;
    // SAFETY: two system calls on stack data between fork and exec, nothing allocated.
    unsafe {
        cmd.pre_exec(move || {
            // Fails without CAP_SETPCAP: then there is no CAP_SYS_RESOURCE to drop either.
            let _ = rustix::thread::remove_capability_from_bounding_set(
                rustix::thread::CapabilitySet::SYS_RESOURCE,
            );
            let limit = rustix::process::Rlimit {
                current: Some(files),
                maximum: Some(files),
            };
            rustix::process::setrlimit(rustix::process::Resource::Nofile, limit)?;
            Ok(())
        });
    }
}

/// Moves the calling thread into the network namespace `ns` (an open `/run/netns/NAME`).
pub fn enter_network_namespace(ns: impl AsFd) -> std::io::Result<()> {
    Ok(rustix::thread::move_into_link_name_space(
        ns.as_fd(),
        Some(rustix::thread::LinkNameSpaceType::Network),
    )?)
}

/// A zeroed anonymous memory file of `len` bytes, inherited by children (not close-on-exec:
/// its number travels to them on their command line).
pub fn inheritable_memfd(name: &str, len: u64) -> std::io::Result<std::os::fd::OwnedFd> {
    let fd = rustix::fs::memfd_create(name, rustix::fs::MemfdFlags::empty())?;
    rustix::fs::ftruncate(&fd, len)?;
    Ok(fd)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_child_is_alive_until_reaped_and_a_signal_ends_it() {
        let mut child = Command::new("sleep").arg("30").spawn().unwrap();
        let pid = child.id() as i32;
        assert!(is_alive(pid));
        signal(pid, Signal::KILL).unwrap();
        child.wait().unwrap();
        // pid 2^22 + 1 is above the default pid_max on Linux: never alive.
        assert!(!is_alive((1 << 22) + 1));
        assert!(signal(0, Signal::KILL).is_err(), "pid 0 is not a process");
        assert!(children_cpu_s() >= 0.0 && thread_cpu_s() > 0.0);
        assert!(!host_name().is_empty() && !kernel_release().is_empty());
    }

    #[test]
    fn a_memfd_is_zeroed_at_its_length() {
        let fd = inheritable_memfd("shoal-test", 4096).unwrap();
        let f = std::fs::File::from(fd);
        assert_eq!(f.metadata().unwrap().len(), 4096);
    }
}
