//! Pinning a running process, every thread of it ([`pin_process`]), and a host bridge's hold
//! on its fleet's CPU ([`pin_bridge_with_fleet`]).

use shoal_base::placement::Pin;
use shoal_ipc::sched::CpuSet;

/// The threads of process `pid` now (itself if they cannot be listed).
fn tids(pid: i32) -> Vec<i32> {
    std::fs::read_dir(format!("/proc/{pid}/task"))
        .map(|dir| {
            dir.filter_map(|e| e.ok()?.file_name().to_str()?.parse().ok())
                .collect()
        })
        .unwrap_or_else(|_| vec![pid])
}

/// Pins every thread of process `pid` to `cpu` (best effort: a thread that has just exited is
/// skipped, and a refused placement only costs speed).
pub fn pin_process(pid: i32, cpu: usize) {
    match shoal_ipc::sched::only(cpu) {
        Ok(set) => set_process_affinity(pid, &set),
        Err(e) => tracing::debug!(pid, cpu, "no such CPU: {e}"),
    }
}

/// Lets every thread of process `pid` run on `cpus` (best effort, as [`pin_process`]).
fn set_process_affinity(pid: i32, cpus: &CpuSet) {
    for tid in tids(pid) {
        if let Err(e) = shoal_ipc::sched::set_affinity(tid, cpus) {
            tracing::debug!(pid, tid, "sched_setaffinity refused: {e}");
        }
    }
}

/// A run across hosts: when its fleet shares one CPU, the host's bridge (process `pid`, the
/// launcher: its threads and Zenoh's, made by now; any made later inherit the placement)
/// joins it there, until the returned hold is dropped (then every thread may run where it
/// could before: what the launcher does after the run, such as plots, has the machine). The
/// bridge is woken at every tick, and the measurement that put the fleet on one CPU found a
/// wake-up across CPUs dearer than sharing one (on these VMs a wake-up of an idle CPU costs
/// 50-100 us, half a Zenoh round trip). Other placements leave it be (none).
pub fn pin_bridge_with_fleet(pid: i32, pin: Pin) -> Option<BridgePin> {
    if pin != Pin::OneCpu {
        return None;
    }
    let cpu = pin.cpu_for(0)?;
    let before = shoal_ipc::sched::affinity(pid)
        .map_err(|e| tracing::debug!(pid, "sched_getaffinity refused: {e}"))
        .ok()?;
    pin_process(pid, cpu);
    tracing::debug!(cpu, "the bridge runs on the fleet's CPU");
    Some(BridgePin { pid, before })
}

/// A bridge's hold on its fleet's CPU ([`pin_bridge_with_fleet`]); dropping it lets every
/// thread of the process run where it could before.
pub struct BridgePin {
    pid: i32,
    before: CpuSet,
}

impl Drop for BridgePin {
    fn drop(&mut self) {
        set_process_affinity(self.pid, &self.before);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_ipc::sched::cpus;

    /// The CPUs process `pid` may run on, as the kernel lists them.
    fn cpus_allowed(pid: u32) -> String {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
        status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .unwrap()
            .trim()
            .to_owned()
    }

    #[test]
    fn a_bridge_joins_a_fleet_on_one_cpu_until_released_and_is_left_be_otherwise() {
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let pid = child.id();
        let before = cpus_allowed(pid);
        for pin in [Pin::None, Pin::Spread] {
            assert!(pin_bridge_with_fleet(pid as i32, pin).is_none());
            assert_eq!(cpus_allowed(pid), before, "{pin:?}");
        }
        let hold = pin_bridge_with_fleet(pid as i32, Pin::OneCpu);
        let pinned = cpus_allowed(pid);
        drop(hold);
        let released = cpus_allowed(pid);
        let _ = child.kill();
        let _ = child.wait();
        assert_eq!(pinned, (cpus() - 1).to_string());
        assert_eq!(released, before, "the hold gives back what the process had");
    }

    #[test]
    fn a_pinned_process_runs_on_its_cpu() {
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let cpu = cpus() - 1;
        pin_process(child.id() as i32, cpu);
        let set = shoal_ipc::sched::affinity(child.id() as i32).unwrap();
        assert!(set.is_set(cpu));
        assert_eq!(set.count(), 1);
        child.kill().unwrap();
        child.wait().unwrap();
    }
}
