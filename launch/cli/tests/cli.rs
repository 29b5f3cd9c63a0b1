//! The `shoal` binary's own command line (the workspace integration tests live in `tests/`).

use std::process::Command;

#[test]
fn help_lists_the_commands_with_examples() {
    let out = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .arg("--help")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for word in ["run", "check", "plot", "Examples:"] {
        assert!(text.contains(word), "--help lacks `{word}`:\n{text}");
    }
}

#[test]
fn an_unknown_argument_exits_2() {
    let out = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["run", "--no-such-flag"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}
