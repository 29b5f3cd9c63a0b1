//! Where a run's processes go: the `--pin` placements, the CPU each child gets, and pinning a
//! running process (every thread of it).

use shoal_ipc::sched::{cpus, pin_thread};

/// CPU placement of a run's processes.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Pin {
    /// The measured best for the mode: `one-cpu` for lockstep (a tick is a chain of wake-ups,
    /// and a same-CPU wake-up costs a few us against ~50 us across vCPUs on these guests),
    /// `none` for realtime (vehicles due at the same instant run on both CPUs at once).
    Auto,
    /// Leave placement to the scheduler.
    None,
    /// Every child on the last CPU: wake-ups stay on one core (cheap on these VMs), the other
    /// core is left to the launcher and the rest of the machine.
    OneCpu,
    /// The coordinator on CPU 0, vehicles round-robin over all CPUs.
    Spread,
}

impl Pin {
    /// The `--pin` spelling.
    pub fn name(self) -> &'static str {
        match self {
            Pin::Auto => "auto",
            Pin::None => "none",
            Pin::OneCpu => "one-cpu",
            Pin::Spread => "spread",
        }
    }

    /// `Auto` made concrete for a run in `realtime` (true) or lockstep (false) timing.
    pub fn resolve(self, realtime: bool) -> Pin {
        match (self, realtime) {
            (Pin::Auto, false) => Pin::OneCpu,
            (Pin::Auto, true) => Pin::None,
            (pin, _) => pin,
        }
    }

    /// The CPU for child number `index` (0 = coordinator) on a machine of `cpus` CPUs; `Auto`
    /// is placed as for lockstep (resolve it first).
    pub fn cpu_among(self, index: usize, cpus: usize) -> Option<usize> {
        let cpus = cpus.max(1);
        match self.resolve(false) {
            Pin::Auto | Pin::None => None,
            Pin::OneCpu => Some(cpus - 1),
            Pin::Spread => Some(index % cpus),
        }
    }

    /// [`Pin::cpu_among`] the CPUs of this machine.
    pub fn cpu_for(self, index: usize) -> Option<usize> {
        self.cpu_among(index, cpus())
    }
}

/// Pins every thread of process `pid` to `cpu` (best effort: a thread that has just exited is
/// skipped, and a refused placement only costs speed).
pub fn pin_process(pid: i32, cpu: usize) {
    let tids: Vec<i32> = std::fs::read_dir(format!("/proc/{pid}/task"))
        .map(|dir| {
            dir.filter_map(|e| e.ok()?.file_name().to_str()?.parse().ok())
                .collect()
        })
        .unwrap_or_else(|_| vec![pid]);
    for tid in tids {
        if let Err(e) = pin_thread(tid, cpu) {
            tracing::debug!(pid, tid, cpu, "sched_setaffinity refused: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_is_one_cpu_for_lockstep_and_none_for_realtime_and_explicit_choices_stay() {
        assert_eq!(Pin::Auto.resolve(false), Pin::OneCpu);
        assert_eq!(Pin::Auto.resolve(true), Pin::None);
        for p in [Pin::None, Pin::OneCpu, Pin::Spread] {
            assert_eq!(p.resolve(true), p);
            assert_eq!(p.resolve(false), p);
            let json = serde_json::to_value(p).unwrap();
            assert_eq!(json, p.name());
            assert_eq!(serde_json::from_value::<Pin>(json).unwrap(), p);
        }
    }

    #[test]
    fn one_cpu_takes_the_last_cpu_and_spread_deals_children_round_robin() {
        assert_eq!(Pin::OneCpu.cpu_among(0, 2), Some(1));
        assert_eq!(Pin::OneCpu.cpu_among(7, 4), Some(3));
        assert_eq!(
            Pin::Auto.cpu_among(3, 2),
            Some(1),
            "auto places as lockstep"
        );
        let spread: Vec<_> = (0..5).map(|i| Pin::Spread.cpu_among(i, 2)).collect();
        assert_eq!(spread, [Some(0), Some(1), Some(0), Some(1), Some(0)]);
        assert_eq!(Pin::None.cpu_among(1, 2), None);
        assert_eq!(Pin::OneCpu.cpu_among(0, 0), Some(0), "a machine has a CPU");
    }

    #[test]
    fn a_pinned_process_runs_on_its_cpu() {
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let cpu = cpus() - 1;
        pin_process(child.id() as i32, cpu);
        let pid = rustix::process::Pid::from_raw(child.id() as i32).unwrap();
        let set = rustix::thread::sched_getaffinity(Some(pid)).unwrap();
        assert!(set.is_set(cpu));
        assert_eq!(set.count(), 1);
        child.kill().unwrap();
        child.wait().unwrap();
    }
}
