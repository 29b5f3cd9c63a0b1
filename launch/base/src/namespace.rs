//! Per-run iceoryx2 namespaces, one user's own, and their clean-up.
//!
//! A run's prefix is `shl<uid>u<launcher pid>x<n>_` and its root `/dev/shm/shoal-<uid>/<prefix>/`
//! (tmpfs: iceoryx2 creates and locks a few files per node and service there, and on the ext4
//! `/tmp` of these machines that was a third of an N = 256 fleet's start-up); `/dev/shm`
//! segments carry the prefix. The per-user directory is made mode 0700 and checked before
//! every use: a directory of that name owned by someone else, or open to group or others (a
//! planted one, where another user could rename or replace a run's entries), is refused with
//! a one-line error. A namespace of the caller whose launcher pid is no longer alive belongs to
//! a dead run: its leftovers are removed at the start of every run and by `shoal clean`;
//! nothing of another user's is ever touched.

use crate::error::BadInput;
use anyhow::{Context, Result};
use shoal_ipc::protocol::IpcNamespace;
use std::os::unix::fs::{DirBuilderExt, MetadataExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

const SHM_DIR: &str = "/dev/shm";
/// Where every user's roots were kept before (still scanned for the caller's leftovers).
const OLD_ROOTS_DIRS: [&str; 2] = ["/dev/shm/shoal", "/tmp/shoal"];

/// The effective uid of this process.
fn uid() -> u32 {
    shoal_ipc::process::euid()
}

/// The caller's directory of run roots: `/dev/shm/shoal-<uid>`.
pub fn roots_dir() -> PathBuf {
    PathBuf::from(format!("{SHM_DIR}/shoal-{}", uid()))
}

/// The start of every prefix of the caller's runs: `shl<uid>u`.
fn own_tag() -> String {
    format!("shl{}u", uid())
}

/// Makes `dir` (mode 0700) if it does not exist and checks that it is a directory of the
/// caller's only: not a link, owned by the caller, no access for group or others.
pub fn ensure_private_dir(dir: &Path) -> Result<(), BadInput> {
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => {
            return Err(BadInput(format!(
                "{}: cannot create it: {e}",
                dir.display()
            )))
        }
    }
    check_private_dir(dir)
}

/// Checks, if `dir` exists, that it is a directory of the caller's only (see
/// [`ensure_private_dir`]); a missing one is fine (it will be made private).
pub fn check_private_dir(dir: &Path) -> Result<(), BadInput> {
    let meta = match std::fs::symlink_metadata(dir) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(BadInput(format!("{}: {e}", dir.display()))),
    };
    let refuse = |why: String| {
        BadInput(format!(
            "refusing {}: {why} (remove it, or use another user's own)",
            dir.display()
        ))
    };
    if !meta.file_type().is_dir() {
        return Err(refuse("it is not a directory".into()));
    }
    if meta.uid() != uid() {
        return Err(refuse(format!(
            "it belongs to uid {}, not to this user (uid {})",
            meta.uid(),
            uid()
        )));
    }
    if meta.mode() & 0o077 != 0 {
        return Err(refuse(format!(
            "its mode {:o} lets group or others in",
            meta.mode() & 0o777
        )));
    }
    Ok(())
}

/// A fresh, unique namespace for a run of this launcher (root directory created).
pub fn new_run() -> Result<IpcNamespace> {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let prefix = format!(
        "{}{}x{}_",
        own_tag(),
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    );
    let dir = roots_dir();
    let root = dir.join(&prefix);
    // Another of the user's runs that ends removes the user's directory once it is empty
    // (`remove`): between making it and making the run's root in it, it may be gone again.
    // Then make it again; a directory that keeps vanishing is an error.
    let mut attempts = 0;
    loop {
        ensure_private_dir(&dir)?;
        match std::fs::DirBuilder::new().mode(0o700).create(&root) {
            Ok(()) => break,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound && attempts < 100 => attempts += 1,
            Err(e) => return Err(e).with_context(|| format!("creating {}", root.display())),
        }
    }
    Ok(IpcNamespace {
        prefix,
        root: format!("{}/", root.display()),
    })
}

/// The launcher pid encoded in a name of one of the caller's runs (`shl<uid>u<pid>x...`).
fn owner_pid(name: &str) -> Option<i32> {
    let rest = name.strip_prefix(&own_tag())?;
    let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
    if digits.is_empty() || !rest[digits.len()..].starts_with('x') {
        return None;
    }
    digits.parse().ok()
}

fn alive(pid: i32) -> bool {
    shoal_ipc::process::is_alive(pid)
}

/// Removes every file of `ns`: its root directory and its `/dev/shm` segments. Returns the
/// number of entries removed.
pub fn remove(ns: &IpcNamespace) -> usize {
    let mut removed = 0;
    if std::fs::remove_dir_all(ns.root.trim_end_matches('/')).is_ok() {
        removed += 1;
    }
    // The user's directory goes too once no run uses it (rmdir refuses a non-empty
    // directory), so nothing of Shoal stays in /dev/shm.
    let _ = std::fs::remove_dir(roots_dir());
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

/// Entries left by the caller's runs whose launcher is dead.
#[derive(Debug, Default)]
pub struct Stale {
    /// Root directories.
    pub roots: Vec<PathBuf>,
    /// `/dev/shm` files.
    pub shm: Vec<PathBuf>,
}

/// Finds the leftovers of the caller's dead runs: names of its own runs, in entries it owns.
pub fn find_stale() -> Stale {
    let me = uid();
    let dead = |e: &std::fs::DirEntry| {
        owner_pid(&e.file_name().to_string_lossy()).is_some_and(|pid| !alive(pid))
            && e.metadata().is_ok_and(|m| m.uid() == me)
    };
    let scan = |dir: &Path| -> Vec<PathBuf> {
        std::fs::read_dir(dir)
            .map(|es| es.flatten().filter(dead).map(|e| e.path()).collect())
            .unwrap_or_default()
    };
    let mut roots = Vec::new();
    // The caller's own directory only if it is its own (a planted one is not read).
    if check_private_dir(&roots_dir()).is_ok() {
        roots.extend(scan(&roots_dir()));
    }
    for old in OLD_ROOTS_DIRS {
        roots.extend(scan(Path::new(old)));
    }
    Stale {
        roots,
        shm: scan(Path::new(SHM_DIR)),
    }
}

/// Removes the leftovers of the caller's dead runs; returns how many entries went.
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
    let _ = std::fs::remove_dir(roots_dir());
    if n > 0 {
        tracing::info!(removed = n, "removed iceoryx2 leftovers of dead runs");
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_starting_while_others_end_always_get_their_namespace() {
        // An ending run removes the user's directory when it is empty; a run starting at that
        // moment must still get its root (CI once saw "creating .../shl0u...: No such file").
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| {
                    for _ in 0..200 {
                        let ns = new_run().expect("a namespace");
                        assert!(Path::new(ns.root.trim_end_matches('/')).is_dir());
                        remove(&ns);
                    }
                });
            }
        });
    }

    #[test]
    fn owner_pid_is_read_from_the_callers_own_prefixed_names_only() {
        let tag = own_tag();
        assert_eq!(owner_pid(&format!("{tag}1234x0_")), Some(1234));
        assert_eq!(owner_pid(&format!("{tag}77x3_abc_123.data")), Some(77));
        assert_eq!(owner_pid(&format!("{tag}x0_")), None);
        assert_eq!(owner_pid("iox2_foo"), None);
        assert_eq!(owner_pid(&format!("{tag}12_")), None);
        // Another user's run, or the old format without a uid: not ours.
        assert_eq!(owner_pid(&format!("shl{}u1234x0_", uid() + 1)), None);
        assert_eq!(owner_pid("shl1234x0_"), None);
    }

    #[test]
    fn a_dead_launchers_leftovers_are_found_and_removed_but_a_live_ones_are_not() {
        // pid 2^22 + 1 is above the default pid_max on Linux: never alive.
        let dead = format!("{}{}x0_", own_tag(), (1 << 22) + 1);
        let live = format!("{}{}x999_", own_tag(), std::process::id());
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

    #[test]
    fn a_private_directory_is_made_0700_and_one_open_to_others_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let scratch = tempfile::tempdir().unwrap();
        let dir = scratch.path().join("roots");
        ensure_private_dir(&dir).unwrap();
        let mode = std::fs::metadata(&dir).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700);
        ensure_private_dir(&dir).unwrap();
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = ensure_private_dir(&dir).unwrap_err().to_string();
        assert!(e.contains("refusing") && e.contains("mode 777"), "{e}");
        let link = scratch.path().join("link");
        std::os::unix::fs::symlink(&dir, &link).unwrap();
        let e = ensure_private_dir(&link).unwrap_err().to_string();
        assert!(e.contains("not a directory"), "{e}");
    }
}
