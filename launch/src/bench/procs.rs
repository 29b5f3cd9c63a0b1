//! Process odds and ends of the benchmark: the command that runs this `shoal` executable
//! again (for `shoal bench-child` and `shoal run` cases, started through the launcher's one
//! [`crate::children::ChildSet`]), CPU pinning of the calling process, and the calling thread's
//! CPU time.

use anyhow::{Context, Result};
use std::process::Command;

/// A command that runs the current `shoal` executable.
pub fn self_command() -> Result<Command> {
    let exe = std::env::current_exe().context("locating the running shoal executable")?;
    Ok(Command::new(exe))
}

/// Pins the calling process (all its future threads) to one CPU.
pub fn pin_to_cpu(cpu: usize) -> Result<()> {
    shoal_ipc::sched::pin_thread(0, cpu).with_context(|| format!("sched_setaffinity to CPU {cpu}"))
}

/// User + system CPU seconds of the calling thread.
pub fn thread_cpu_s() -> f64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::ThreadCPUTime);
    t.tv_sec as f64 + t.tv_nsec as f64 / 1e9
}

/// Number of CPUs available to this process.
pub fn cpus() -> usize {
    shoal_ipc::sched::cpus()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_threads_cpu_time_grows_with_its_work_and_not_with_its_sleep() {
        let t0 = thread_cpu_s();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let slept = thread_cpu_s() - t0;
        let spin = std::time::Instant::now();
        let mut x = 0u64;
        while spin.elapsed() < std::time::Duration::from_millis(50) {
            x = std::hint::black_box(x.wrapping_add(1));
        }
        let worked = thread_cpu_s() - t0 - slept;
        assert!(slept < 0.02, "{slept}");
        assert!(worked > 0.02, "{worked}");
        assert!(!self_command().unwrap().get_program().is_empty());
    }
}
