//! Resource exhaustion: a full `/dev/shm` and a full results disk give a clear one-line error,
//! a non-zero exit and no results directory that looks complete; what a full disk stopped
//! from being merged is kept for `shoal recover`. Each test mounts a small tmpfs in a mount
//! namespace of its own (`unshare`), which needs root; CI runs as root.

use shoal_tests::*;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(120);

fn require_root_and_unshare() {
    assert!(
        shoal_ipc::process::is_root(),
        "these tests mount small file systems and need root (CI runs as root): run them as root"
    );
    assert!(
        Command::new("unshare").arg("--version").output().is_ok(),
        "these tests need `unshare` and `mount`: install util-linux (apt-get install util-linux)"
    );
}

/// Runs `shoal ARGS` in a mount namespace of its own where `target` is a fresh tmpfs of
/// `size` (`64k`, `16M`): the rest of the machine sees nothing of it.
fn shoal_with_small_tmpfs(target: &Path, size: &str, args: &[&str]) -> Finished {
    let script = format!(
        "mount -t tmpfs -o size={size} tmpfs '{}' && exec \"$0\" \"$@\"",
        target.display()
    );
    let mut cmd = Command::new("unshare");
    cmd.args(["--mount", "--propagation", "private", "sh", "-c", &script])
        .arg(bin("shoal"))
        .args(args)
        .current_dir(repo_root())
        .env("RUST_LOG", "warn");
    ChildGuard::spawn(&mut cmd).wait_with_deadline(DEADLINE)
}

/// Runs `script` (sh, `$0` is the `shoal` binary) in a mount namespace of its own.
fn in_own_mounts(script: &str) -> Finished {
    let mut cmd = Command::new("unshare");
    cmd.args(["--mount", "--propagation", "private", "sh", "-c", script])
        .arg(bin("shoal"))
        .current_dir(repo_root())
        .env("RUST_LOG", "warn");
    ChildGuard::spawn(&mut cmd).wait_with_deadline(DEADLINE)
}

/// The `error:` lines of a run's stderr.
fn error_lines(f: &Finished) -> Vec<&str> {
    f.stderr
        .lines()
        .filter(|l| l.starts_with("error:"))
        .collect()
}

#[test]
fn a_dev_shm_too_small_for_the_fleet_is_refused_up_front_in_one_line_and_leaves_no_results() {
    require_root_and_unshare();
    let _heavy = heavy();
    let dir = TempDir::new("full-shm");
    let out = dir.join("out");
    let tri = scenario("triangle.toml");
    let f = shoal_with_small_tmpfs(
        Path::new("/dev/shm"),
        "64k",
        &[
            "run",
            tri.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--no-plots",
        ],
    );
    // Planned before anything starts (`shoal_ipc::capacity`): 4 processes need 4 x 32 KiB.
    assert_eq!(f.code(), Some(2), "{}", f.stderr);
    let errors = error_lines(&f);
    assert_eq!(errors.len(), 1, "{}", f.stderr);
    assert!(
        errors[0]
            .contains("3 vehicles need 131072 bytes of /dev/shm, and its free space allows 65536"),
        "{}",
        errors[0]
    );
    assert!(!out.exists(), "a refused run leaves no results directory");
}

#[test]
fn a_full_results_disk_at_the_start_is_named_and_leaves_nothing_to_recover() {
    require_root_and_unshare();
    let _heavy = heavy();
    let dir = TempDir::new("full-disk-start");
    let disk = dir.join("disk");
    std::fs::create_dir_all(&disk).unwrap();
    let out = disk.join("out");
    let tri = scenario("triangle.toml");
    // 1 MB: not even the parts fit. The listing is made inside the namespace.
    let script = format!(
        "mount -t tmpfs -o size=1M tmpfs '{disk}' && \"$0\" run '{tri}' --out '{out}' --no-plots; \
         echo \"run-exit=$?\"; ls -A '{out}'",
        disk = disk.display(),
        tri = tri.display(),
        out = out.display(),
    );
    let f = in_own_mounts(&script);
    assert!(
        f.stdout.contains("run-exit=1"),
        "{}\n{}",
        f.stdout,
        f.stderr
    );
    let errors = error_lines(&f);
    assert_eq!(errors.len(), 1, "{}", f.stderr);
    assert!(
        errors[0].contains("No space left on device"),
        "{}",
        errors[0]
    );
    let left: Vec<&str> = f.stdout.lines().filter(|l| !l.contains("exit=")).collect();
    assert_eq!(
        left,
        ["logs", "scenario.toml"],
        "no parts, no results: {left:?}"
    );
}

#[test]
fn a_results_disk_full_at_the_merge_keeps_the_rows_for_recover_and_writes_no_csv() {
    require_root_and_unshare();
    let _heavy = heavy();
    let dir = TempDir::new("full-disk-merge");
    let disk = dir.join("disk");
    std::fs::create_dir_all(&disk).unwrap();
    let out = disk.join("out");
    let tri = scenario("triangle.toml");
    // The parts (about 15 MB, reserved at the start) fit, the CSV files (20 MB more) do not;
    // then the script lists what is there, inside the namespace, and tries `recover` once the
    // tmpfs has grown.
    let script = format!(
        "mount -t tmpfs -o size=20M tmpfs '{disk}' && \"$0\" run '{tri}' --out '{out}' --no-plots; \
         echo \"run-exit=$?\"; ls -A '{out}' '{out}/.parts'; \
         mount -o remount,size=96M '{disk}' && \"$0\" recover '{out}'; echo \"recover-exit=$?\"; \
         ls -A '{out}'",
        disk = disk.display(),
        tri = tri.display(),
        out = out.display(),
    );
    let f = in_own_mounts(&script);
    assert!(
        f.stdout.contains("run-exit=1"),
        "{}\n{}",
        f.stdout,
        f.stderr
    );
    let errors = error_lines(&f);
    assert_eq!(errors.len(), 1, "{}", f.stderr);
    assert!(
        errors[0].contains("No space left on device"),
        "{}",
        errors[0]
    );
    assert!(errors[0].contains("shoal recover"), "{}", errors[0]);
    let listing: Vec<&str> = f.stdout.lines().collect();
    let before = &listing[..listing
        .iter()
        .position(|l| l.starts_with("recover-exit"))
        .unwrap()];
    assert!(!before.contains(&"summary.json"), "{before:?}");
    assert!(!before.contains(&"trajectory.csv"), "{before:?}");
    assert!(
        before.contains(&"vehicle-1.rows"),
        "the rows are kept: {before:?}"
    );
    assert!(
        f.stdout.contains("recover-exit=0"),
        "{}\n{}",
        f.stdout,
        f.stderr
    );
    let after = &listing[listing
        .iter()
        .position(|l| l.starts_with("recover-exit"))
        .unwrap()..];
    for name in [
        "summary.json",
        "trajectory.csv",
        "formation.csv",
        "run.mcap",
        "report.html",
    ] {
        assert!(after.contains(&name), "{name} after recover: {after:?}");
    }
}
