//! One user's runs are that user's own. These tests run `shoal` as other uids (numbers with no
//! account: the kernel needs none), which needs root; CI runs as root.

use shoal_tests::*;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(120);

fn require_root() {
    assert!(
        shoal_ipc::process::is_root(),
        "these tests run shoal as other users and need root (CI runs as root): run them as root"
    );
}

/// A copy of the binaries and a scenario that any user may read and run (the checkout itself
/// may be private to its owner), and a results directory owned by `uid`.
struct Sandbox {
    dir: TempDir,
}

impl Sandbox {
    fn new(tag: &str) -> Self {
        let dir = TempDir::new(tag);
        let open = |p: &Path, mode: u32| {
            std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap()
        };
        open(dir.path(), 0o755);
        // One executable runs every process of a run.
        std::fs::copy(bin("shoal"), dir.join("shoal")).unwrap();
        open(&dir.join("shoal"), 0o755);
        std::fs::copy(scenario("triangle.toml"), dir.join("triangle.toml")).unwrap();
        open(&dir.join("triangle.toml"), 0o644);
        Self { dir }
    }

    /// `shoal ARGS` as `uid` (with its own results directory `out-<uid>`).
    fn shoal_as(&self, uid: u32, args: &[&str]) -> ChildGuard {
        let home = self.dir.join(&format!("home-{uid}"));
        std::fs::create_dir_all(&home).unwrap();
        shoal_ipc::process::chown(&home, uid, uid).unwrap();
        let mut cmd = Command::new(self.dir.join("shoal"));
        cmd.args(args)
            .current_dir(&home)
            .env("RUST_LOG", "warn")
            .uid(uid)
            .gid(uid);
        ChildGuard::spawn(&mut cmd)
    }
}

/// A directory planted where a user's run root goes, removed on drop.
struct Planted(PathBuf);

impl Drop for Planted {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn plant(uid_of_run: u32, owner: u32, mode: u32) -> Planted {
    let p = PathBuf::from(format!("/dev/shm/shoal-{uid_of_run}"));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir(&p).unwrap();
    shoal_ipc::process::chown(&p, owner, owner).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
    Planted(p)
}

#[test]
fn two_users_runs_side_by_side_both_finish_each_in_its_own_root() {
    require_root();
    let _heavy = heavy();
    let sb = Sandbox::new("users");
    let args = [
        "run",
        "../triangle.toml",
        "--out",
        "out",
        "--mode",
        "realtime",
        "--time-scale",
        "60",
        "--quiet",
        "--no-plots",
    ];
    // Realtime at 60x: 5 s each, started together, so they overlap.
    let a = sb.shoal_as(4242, &args);
    let b = sb.shoal_as(4343, &args);
    let (a, b) = (
        a.wait_with_deadline(DEADLINE),
        b.wait_with_deadline(DEADLINE),
    );
    a.assert_success();
    b.assert_success();
    for uid in [4242, 4343] {
        let out = sb.dir.join(&format!("home-{uid}/out"));
        let s = summary(&out);
        assert_eq!(s["status"], "ok", "{uid}");
        let meta = std::fs::metadata(out.join("summary.json")).unwrap();
        assert_eq!(std::os::unix::fs::MetadataExt::uid(&meta), uid);
        assert!(
            !Path::new(&format!("/dev/shm/shoal-{uid}")).exists(),
            "{uid}'s root removed at the end"
        );
        let pid = s["launcher_pid"].as_u64().unwrap();
        let tag = format!("shl{uid}u{pid}x");
        let left: Vec<_> = std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&tag))
            .collect();
        assert!(left.is_empty(), "{uid}: {left:?}");
    }
}

#[test]
fn a_planted_root_is_refused_in_one_line_and_another_users_leftovers_are_never_touched() {
    require_root();
    let sb = Sandbox::new("planted");
    let args = ["run", "../triangle.toml", "--out", "out", "--quiet"];
    for (owner, mode, why) in [
        (0, 0o777, "it belongs to uid 0, not to this user (uid 4545)"),
        (4545, 0o777, "its mode 777 lets group or others in"),
    ] {
        let _planted = plant(4545, owner, mode);
        let f = sb.shoal_as(4545, &args).wait_with_deadline(DEADLINE);
        assert_eq!(f.code(), Some(2), "{}", f.stderr);
        assert_eq!(f.stderr.trim().lines().count(), 1, "{}", f.stderr);
        assert!(
            f.stderr.contains("refusing /dev/shm/shoal-4545") && f.stderr.contains(why),
            "{}",
            f.stderr
        );
        assert!(
            !sb.dir.join("home-4545/out").exists(),
            "no results directory"
        );
    }
    // A dead run's leftover of another user (uid 4646) stays when this user cleans up.
    let other = format!("/dev/shm/shl4646u{}x0_left.data", (1 << 22) + 1);
    std::fs::write(&other, b"x").unwrap();
    shoal_ipc::process::chown(Path::new(&other), 4646, 4646).unwrap();
    let mine = format!(
        "/dev/shm/shl{}u{}x0_left.data",
        shoal_ipc::process::euid(),
        (1 << 22) + 1
    );
    std::fs::write(&mine, b"x").unwrap();
    shoal(&["clean"], DEADLINE).assert_success();
    assert!(
        Path::new(&other).exists(),
        "another user's leftover was touched"
    );
    assert!(
        !Path::new(&mine).exists(),
        "the caller's own leftover stayed"
    );
    std::fs::remove_file(&other).unwrap();
}
