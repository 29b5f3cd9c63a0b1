//! Per-run iceoryx2 namespaces and their clean-up. A run's prefix is `shl<launcher pid>x<n>_`
//! and its root is `/dev/shm/shoal/<prefix>/` (tmpfs: iceoryx2 creates and locks a few files
//! per node and service there, and on the ext4 `/tmp` of these machines that was a third of an
//! N = 256 fleet's start-up); `/dev/shm` segments carry the prefix. A namespace
//! whose launcher pid is no longer alive belongs to a dead run: its leftovers are removed at the
//! start of every run and by `shoal clean`.

use anyhow::{Context, Result};
use shoal_ipc::protocol::IpcNamespace;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

/// Directory holding every run's iceoryx2 root.
pub const ROOTS_DIR: &str = "/dev/shm/shoal";
/// Where roots were kept before (still scanned for leftovers of dead runs).
const OLD_ROOTS_DIR: &str = "/tmp/shoal";
const SHM_DIR: &str = "/dev/shm";

/// A fresh, unique namespace for a run of this launcher (root directory created).
pub fn new_run() -> Result<IpcNamespace> {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let prefix = format!(
        "shl{}x{}_",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    );
    let root = Path::new(ROOTS_DIR).join(&prefix);
    // Another run may remove ROOTS_DIR (empty) between our creating it and our root: retry.
    let mut created = std::fs::create_dir_all(&root);
    for _ in 0..3 {
        if created.is_ok() {
            break;
        }
        created = std::fs::create_dir_all(&root);
    }
    created.with_context(|| format!("creating {}", root.display()))?;
    Ok(IpcNamespace {
        prefix,
        root: format!("{}/", root.display()),
    })
}

/// The launcher pid encoded in a prefix-named entry (`shl<pid>x...`).
fn owner_pid(name: &str) -> Option<i32> {
    let rest = name.strip_prefix("shl")?;
    let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
    if digits.is_empty() || !rest[digits.len()..].starts_with('x') {
        return None;
    }
    digits.parse().ok()
}

fn alive(pid: i32) -> bool {
    // kill(pid, 0) fails with ESRCH only if no such process exists (EPERM: it exists, and is
    // another user's).
    rustix::process::Pid::from_raw(pid)
        .is_some_and(|pid| rustix::process::test_kill_process(pid) != Err(rustix::io::Errno::SRCH))
}

/// Removes every file of `ns`: its root directory and its `/dev/shm` segments. Returns the
/// number of entries removed.
pub fn remove(ns: &IpcNamespace) -> usize {
    let mut removed = 0;
    if std::fs::remove_dir_all(ns.root.trim_end_matches('/')).is_ok() {
        removed += 1;
    }
    // The shared parent goes too once no run uses it (rmdir refuses a non-empty directory),
    // so nothing of Shoal stays in /dev/shm.
    let _ = std::fs::remove_dir(ROOTS_DIR);
    removed + remove_shm_with_prefix(&ns.prefix)
}

fn remove_shm_with_prefix(prefix: &str) -> usize {
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return 0;
    };
    entries
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .filter(|e| std::fs::remove_file(e.path()).is_ok())
        .count()
}

/// Entries left by runs whose launcher is dead.
#[derive(Debug, Default)]
pub struct Stale {
    /// Root directories.
    pub roots: Vec<PathBuf>,
    /// `/dev/shm` files.
    pub shm: Vec<PathBuf>,
}

/// Finds the leftovers of dead runs.
pub fn find_stale() -> Stale {
    let dead = |name: &str| owner_pid(name).is_some_and(|pid| !alive(pid));
    let scan = |dir: &str| -> Vec<PathBuf> {
        std::fs::read_dir(dir)
            .map(|es| {
                es.flatten()
                    .filter(|e| dead(&e.file_name().to_string_lossy()))
                    .map(|e| e.path())
                    .collect()
            })
            .unwrap_or_default()
    };
    Stale {
        roots: [scan(ROOTS_DIR), scan(OLD_ROOTS_DIR)].concat(),
        shm: scan(SHM_DIR),
    }
}

/// Removes the leftovers of dead runs; returns how many entries went.
pub fn clean_stale() -> usize {
    let stale = find_stale();
    let mut n = 0;
    for r in &stale.roots {
        if std::fs::remove_dir_all(r).is_ok() {
            n += 1;
        }
    }
    for f in &stale.shm {
        if std::fs::remove_file(f).is_ok() {
            n += 1;
        }
    }
    let _ = std::fs::remove_dir(ROOTS_DIR);
    if n > 0 {
        tracing::info!(removed = n, "removed iceoryx2 leftovers of dead runs");
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn owner_pid_is_read_from_prefixed_names() {
        assert_eq!(owner_pid("shl1234x0_"), Some(1234));
        assert_eq!(owner_pid("shl77x3_abc_123.data"), Some(77));
        assert_eq!(owner_pid("shlx0_"), None);
        assert_eq!(owner_pid("iox2_foo"), None);
        assert_eq!(owner_pid("shl12_"), None);
    }

    #[test]
    fn a_dead_launchers_leftovers_are_found_and_removed_but_a_live_ones_are_not() {
        // pid 2^22 + 1 is above the default pid_max on Linux: never alive.
        let dead = format!("shl{}x0_", (1 << 22) + 1);
        let live = format!("shl{}x999_", std::process::id());
        let dead_file = Path::new(SHM_DIR).join(format!("{dead}test.data"));
        let live_file = Path::new(SHM_DIR).join(format!("{live}test.data"));
        std::fs::write(&dead_file, b"x").unwrap();
        std::fs::write(&live_file, b"x").unwrap();
        let stale = find_stale();
        assert!(stale.shm.contains(&dead_file));
        assert!(!stale.shm.contains(&live_file));
        clean_stale();
        assert!(!dead_file.exists());
        assert!(live_file.exists());
        std::fs::remove_file(&live_file).unwrap();
    }
}
