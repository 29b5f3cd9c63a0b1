//! The `shoal-coordinator` binary's own argument handling (fleet tests live in `tests/`).

use std::process::Command;

#[test]
fn a_bad_time_scale_exits_2() {
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/triangle.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_shoal-coordinator"))
        .args([
            "--scenario",
            scenario,
            "--prefix",
            "p_",
            "--root",
            "/tmp/x/",
            "--rows",
            "/dev/null",
            "--time-scale",
            "0",
        ])
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("--time-scale"));
}
