//! The `shoal-vehicle` binary's own argument handling (fleet tests live in `tests/`).

use std::process::Command;

#[test]
fn a_missing_scenario_exits_2_naming_the_file() {
    let out = Command::new(env!("CARGO_BIN_EXE_shoal-vehicle"))
        .args([
            "--scenario",
            "/no/such.toml",
            "--id",
            "1",
            "--prefix",
            "p_",
            "--root",
            "/tmp/x/",
            "--rows",
            "/dev/null",
        ])
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/no/such.toml"));
}
