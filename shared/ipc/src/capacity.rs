//! What a fleet of N processes needs of the machine ([`FleetNeeds`]), what the machine allows
//! ([`MachineLimits`]), and [`plan`]: the one check `shoal check` and `shoal run` make before
//! starting anything, refusing a fleet too large for this machine with the limit it hits and the
//! number it would need, and raising the open-files limit a fleet needs up to what is allowed.
//!
//! The per-vehicle figures are measured (N = 1024 lockstep, iceoryx2 0.10, on the 2-vCPU AMD
//! development machine), each with what holds it:
//! - the coordinator holds 6 files per vehicle: five of iceoryx2's for the vehicle's state board
//!   (its static config, dynamic segment, management and data segments, its reader's port tag)
//!   and Shoal's pidfd of the vehicle; the launcher 3 per child (stdin, stdout, pidfd);
//! - the coordinator maps 3 segments per vehicle;
//! - 4 tasks per vehicle: the process's two threads and the launcher's reader and waiter;
//! - ~24 KiB of `/dev/shm` per vehicle (its board's segments and node files), and ~0.75 MiB of
//!   memory (PSS) per vehicle process.

use std::path::Path;

/// Files the coordinator holds per vehicle.
pub const COORDINATOR_FILES_PER_VEHICLE: u64 = 6;
/// Files the launcher holds per child.
pub const LAUNCHER_FILES_PER_CHILD: u64 = 3;
/// Files any process holds besides (logs, row files, its node, the gate, std streams).
pub const BASE_FILES: u64 = 64;
/// Memory maps the coordinator holds per vehicle.
pub const COORDINATOR_MAPS_PER_VEHICLE: u64 = 3;
/// Memory maps a process holds besides (binary, libraries, heap, stacks, its own segments).
pub const BASE_MAPS: u64 = 256;
/// Tasks (threads) per vehicle: its two, and the launcher's two watching it.
pub const TASKS_PER_VEHICLE: u64 = 4;
/// Tasks besides (the coordinator's and the launcher's own).
pub const BASE_TASKS: u64 = 16;
/// `/dev/shm` bytes per vehicle (measured 24.4 KiB; rounded up).
pub const SHM_BYTES_PER_VEHICLE: u64 = 32 << 10;
/// Memory per vehicle process, bytes (PSS measured 0.74 MiB; rounded up).
pub const MEMORY_BYTES_PER_VEHICLE: u64 = 1 << 20;
/// Memory of the coordinator and the launcher together, bytes, beyond their share per vehicle.
pub const BASE_MEMORY_BYTES: u64 = 128 << 20;

/// What a fleet of `n` vehicles (and its coordinator and launcher) needs of the machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FleetNeeds {
    /// Open files of the process that holds the most (the coordinator).
    pub files: u64,
    /// Memory maps of the coordinator.
    pub maps: u64,
    /// Tasks (threads) of the run.
    pub tasks: u64,
    /// `/dev/shm` bytes.
    pub shm_bytes: u64,
    /// Memory, bytes.
    pub memory_bytes: u64,
}

impl FleetNeeds {
    /// The needs of a fleet of `n`.
    pub fn of(n: usize) -> Self {
        let n = n as u64;
        Self {
            files: BASE_FILES
                + (COORDINATOR_FILES_PER_VEHICLE * n).max(LAUNCHER_FILES_PER_CHILD * (n + 1)),
            maps: BASE_MAPS + COORDINATOR_MAPS_PER_VEHICLE * n,
            tasks: BASE_TASKS + TASKS_PER_VEHICLE * (n + 1),
            shm_bytes: SHM_BYTES_PER_VEHICLE * (n + 1),
            memory_bytes: BASE_MEMORY_BYTES + MEMORY_BYTES_PER_VEHICLE * n,
        }
    }
}

/// What this machine allows this process and its children (None: no such limit).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MachineLimits {
    /// The open-files limit the launcher can give its children: the hard `RLIMIT_NOFILE`, or
    /// `fs.nr_open` for a process that may raise it (CAP_SYS_RESOURCE).
    pub files: Option<u64>,
    /// `vm.max_map_count`.
    pub maps: Option<u64>,
    /// Tasks this run may still start: the least of the pids cgroup's room, `kernel.threads-max`
    /// and `kernel.pid_max` (less the tasks there are), and `RLIMIT_NPROC` unless privileged.
    pub tasks: Option<(u64, &'static str)>,
    /// Free bytes of `/dev/shm`.
    pub shm_bytes: Option<u64>,
    /// `MemAvailable`, bytes.
    pub memory_bytes: Option<u64>,
}

/// A fleet the machine cannot hold.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{n} vehicles need {needed} {what}, and {limit} allows {allowed}{hint}")]
pub struct TooLarge {
    /// Fleet size.
    pub n: usize,
    /// What runs out.
    pub what: &'static str,
    /// How many the fleet needs.
    pub needed: u64,
    /// The limit's name.
    pub limit: &'static str,
    /// How many it allows.
    pub allowed: u64,
    /// What to do about it (starts with "; ", or empty).
    pub hint: &'static str,
}

impl MachineLimits {
    /// Reads this machine's limits (a limit that cannot be read is left out, not guessed).
    pub fn read() -> Self {
        let files = {
            let hard = rustix::process::getrlimit(rustix::process::Resource::Nofile).maximum;
            if may_raise_limits() {
                read_u64("/proc/sys/fs/nr_open").or(hard)
            } else {
                hard
            }
        };
        let tasks_now = count_tasks();
        let mut tasks: Option<(u64, &'static str)> = None;
        let mut least = |room: Option<u64>, name: &'static str| {
            if let Some(room) = room {
                if tasks.is_none_or(|(t, _)| room < t) {
                    tasks = Some((room, name));
                }
            }
        };
        let cgroup = pids_cgroup_room();
        least(cgroup, "the pids cgroup's pids.max");
        let system = |path| read_u64(path).map(|m| m.saturating_sub(tasks_now.unwrap_or(0)));
        least(system("/proc/sys/kernel/threads-max"), "kernel.threads-max");
        least(system("/proc/sys/kernel/pid_max"), "kernel.pid_max");
        if !may_raise_limits() {
            least(
                rustix::process::getrlimit(rustix::process::Resource::Nproc).current,
                "RLIMIT_NPROC (ulimit -u)",
            );
        }
        Self {
            files,
            maps: read_u64("/proc/sys/vm/max_map_count"),
            tasks,
            shm_bytes: rustix::fs::statvfs(crate::protocol::error::SHM_DIR)
                .ok()
                .map(|st| st.f_bavail.saturating_mul(st.f_frsize)),
            memory_bytes: meminfo_available(),
        }
    }

    /// Why a fleet of `n` cannot run here (the first limit it exceeds), if it cannot.
    pub fn refuse(&self, n: usize) -> Result<(), TooLarge> {
        let needs = FleetNeeds::of(n);
        let over = |what, needed: u64, allowed: Option<u64>, limit, hint| match allowed {
            Some(allowed) if needed > allowed => Err(TooLarge {
                n,
                what,
                needed,
                limit,
                allowed,
                hint,
            }),
            _ => Ok(()),
        };
        over(
            "open files in the coordinator",
            needs.files,
            self.files,
            "the hard RLIMIT_NOFILE",
            "; raise it (ulimit -Hn, limits.conf) or run fewer vehicles",
        )?;
        over(
            "memory maps in the coordinator",
            needs.maps,
            self.maps,
            "vm.max_map_count",
            "; raise it (sysctl vm.max_map_count)",
        )?;
        if let Some((room, name)) = self.tasks {
            over("tasks (threads)", needs.tasks, Some(room), name, "")?;
        }
        over(
            "bytes of /dev/shm",
            needs.shm_bytes,
            self.shm_bytes,
            "its free space",
            "; free it (`shoal clean`) or enlarge it",
        )?;
        over(
            "bytes of memory",
            needs.memory_bytes,
            self.memory_bytes,
            "MemAvailable",
            "",
        )
    }
}

/// Refuses a fleet of `n` this machine cannot hold, and raises this process's open-files limit
/// to what the fleet needs (its children inherit it). The one check before a multi-process run.
pub fn plan(n: usize) -> Result<(), TooLarge> {
    MachineLimits::read().refuse(n)?;
    raise_files_limit(FleetNeeds::of(n).files);
    Ok(())
}

/// Raises the soft (and if need be, with the privilege, the hard) `RLIMIT_NOFILE` to `needed`.
/// Best effort: [`MachineLimits::refuse`] has already said whether it can be done.
fn raise_files_limit(needed: u64) {
    use rustix::process::{getrlimit, setrlimit, Resource, Rlimit};
    let now = getrlimit(Resource::Nofile);
    if now.current.is_none_or(|c| c >= needed) {
        return;
    }
    let maximum = match now.maximum {
        Some(hard) if hard < needed => Some(needed),
        hard => hard,
    };
    let _ = setrlimit(
        Resource::Nofile,
        Rlimit {
            current: Some(needed),
            maximum,
        },
    );
}

/// CAP_SYS_RESOURCE in the effective set: may raise hard limits, is not held to RLIMIT_NPROC.
fn may_raise_limits() -> bool {
    const CAP_SYS_RESOURCE: u32 = 24;
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("CapEff:"))
                .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
        })
        .is_some_and(|caps| caps & (1 << CAP_SYS_RESOURCE) != 0)
}

fn read_u64(path: impl AsRef<Path>) -> Option<u64> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

/// Tasks running on the machine now (`/proc/loadavg`'s fourth field, `running/total`).
fn count_tasks() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/loadavg").ok()?;
    s.split_whitespace().nth(3)?.split('/').nth(1)?.parse().ok()
}

/// Room left in this process's pids cgroup (v2, or v1's pids controller); None: no limit.
fn pids_cgroup_room() -> Option<u64> {
    let own = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    own.lines().find_map(|line| {
        let mut parts = line.splitn(3, ':');
        let (_, controllers, path) = (parts.next()?, parts.next()?, parts.next()?);
        let dir = if controllers.is_empty() {
            format!("/sys/fs/cgroup{path}")
        } else if controllers.split(',').any(|c| c == "pids") {
            format!("/sys/fs/cgroup/pids{path}")
        } else {
            return None;
        };
        let max = read_u64(format!("{dir}/pids.max"))?; // "max" does not parse: no limit
        let current = read_u64(format!("{dir}/pids.current")).unwrap_or(0);
        Some(max.saturating_sub(current))
    })
}

fn meminfo_available() -> Option<u64> {
    kib_field(
        &std::fs::read_to_string("/proc/meminfo").ok()?,
        "MemAvailable:",
    )
}

/// Resident memory of process `pid` now, bytes: (RSS, PSS) from `/proc/PID/smaps_rollup` (PSS
/// shares each shared page among the processes mapping it, so a fleet's PSS adds up to what it
/// costs the machine; its RSS counts the shared binary and segments once per process).
pub fn process_memory(pid: i32) -> Option<(u64, u64)> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/smaps_rollup")).ok()?;
    Some((kib_field(&s, "Rss:")?, kib_field(&s, "Pss:")?))
}

/// The bytes of a `Name:   123 kB` line of a `/proc` file.
fn kib_field(text: &str, name: &str) -> Option<u64> {
    let kib: u64 = text
        .lines()
        .find_map(|l| l.strip_prefix(name))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kib * 1024)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn needs_grow_with_the_fleet_and_the_coordinators_files_lead() {
        let small = FleetNeeds::of(6);
        let big = FleetNeeds::of(4096);
        assert_eq!(big.files, BASE_FILES + 6 * 4096);
        assert_eq!(big.tasks, BASE_TASKS + 4 * 4097);
        assert!(small.files < big.files && small.maps < big.maps);
        assert!(small.shm_bytes < big.shm_bytes && small.memory_bytes < big.memory_bytes);
    }

    #[test]
    fn a_fleet_over_a_limit_is_refused_naming_it_and_the_numbers() {
        let limits = MachineLimits {
            files: Some(20_000),
            ..Default::default()
        };
        assert_eq!(limits.refuse(3000), Ok(()));
        let e = limits.refuse(4096).unwrap_err();
        assert_eq!(e.needed, BASE_FILES + 6 * 4096);
        let text = e.to_string();
        assert!(
            text.starts_with("4096 vehicles need 24640 open files in the coordinator, and the hard RLIMIT_NOFILE allows 20000"),
            "{text}"
        );
        let tasks = MachineLimits {
            tasks: Some((1000, "kernel.pid_max")),
            ..Default::default()
        };
        assert!(tasks.refuse(200).is_ok());
        assert!(tasks
            .refuse(300)
            .unwrap_err()
            .to_string()
            .contains("kernel.pid_max allows 1000"));
        // No limit read: nothing refused.
        assert_eq!(MachineLimits::default().refuse(1 << 16), Ok(()));
    }

    #[test]
    fn this_process_has_resident_memory_and_its_share_is_at_most_all_of_it() {
        let (rss, pss) = process_memory(std::process::id() as i32).unwrap();
        assert!(rss > 0 && pss > 0 && pss <= rss, "rss {rss}, pss {pss}");
        assert_eq!(process_memory(-1), None);
    }

    #[test]
    fn this_machine_reads_its_limits_and_holds_the_papers_fleets() {
        let limits = MachineLimits::read();
        assert!(limits.files.is_some() && limits.maps.is_some() && limits.tasks.is_some());
        assert!(limits.shm_bytes.is_some() && limits.memory_bytes.is_some());
        assert_eq!(limits.refuse(6), Ok(()));
    }
}
