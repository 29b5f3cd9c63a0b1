//! The house rules that CI keeps, read from the workspace itself (in the manner of
//! rust-analyzer's `tidy.rs`): which crate may depend on which system, protocol, file-format
//! and command-line crates (from `cargo metadata`), that `unsafe` code lives in shoal-ipc
//! alone, and that no crate of the launcher outgrows a room.

use serde_json::Value;
use shoal_tests::repo_root;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// What `cargo ARGS` prints, in the workspace (asserted to succeed).
fn cargo(args: &[&str]) -> Vec<u8> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .args(args)
        .current_dir(repo_root())
        .output()
        .expect("running cargo");
    assert!(
        out.status.success(),
        "cargo {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

/// `cargo metadata` of the workspace's own packages.
fn metadata() -> Value {
    let out = cargo(&["metadata", "--format-version", "1", "--no-deps", "--locked"]);
    serde_json::from_slice(&out).expect("cargo metadata's JSON")
}

/// Each workspace member's direct dependencies (any kind), by package name.
fn direct_dependencies(meta: &Value) -> BTreeMap<String, BTreeSet<String>> {
    let members: BTreeSet<&str> = meta["workspace_members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_str().unwrap())
        .collect();
    meta["packages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| members.contains(p["id"].as_str().unwrap()))
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .map(|d| d["name"].as_str().unwrap().to_owned())
                .collect();
            (p["name"].as_str().unwrap().to_owned(), deps)
        })
        .collect()
}

/// Where each of these crates may be a direct dependency, and why.
const OWNERS: [(&str, &[&str], &str); 7] = [
    ("iceoryx2", &["shoal-ipc"], "the one home of the protocol"),
    ("libc", &["shoal-ipc"], "the one home of system calls"),
    ("rustix", &["shoal-ipc"], "the one home of system calls"),
    (
        "zenoh",
        &["shoal-bridge"],
        "the bridge alone talks across hosts",
    ),
    (
        "plotters",
        &["shoal-plots"],
        "figures are drawn in one crate",
    ),
    // The tests read run.mcap with the reference reader, independently of the writer.
    (
        "mcap",
        &["shoal-records", "shoal-tests"],
        "one crate writes MCAP",
    ),
    (
        "clap",
        &["shoal-cli"],
        "the command line is parsed once, in the binary",
    ),
];

#[test]
fn system_protocol_format_and_command_line_crates_are_each_used_by_their_one_crate() {
    let deps = direct_dependencies(&metadata());
    assert!(
        deps.len() >= 15,
        "the workspace's members: {:?}",
        deps.keys()
    );
    let mut broken = Vec::new();
    for (krate, owners, why) in OWNERS {
        for (member, its) in &deps {
            if its.contains(krate) && !owners.contains(&member.as_str()) {
                broken.push(format!(
                    "{member} depends on {krate} ({why}: only {owners:?})"
                ));
            }
        }
        assert!(
            owners.iter().any(|o| deps[*o].contains(krate)),
            "{krate}: its owner no longer uses it; the rule is stale"
        );
    }
    assert!(broken.is_empty(), "layering broken:\n{}", broken.join("\n"));
}

#[test]
fn the_pure_core_reaches_no_transport_and_no_system_call_crate() {
    // Everything shoal-core's normal (not dev, not build) dependencies pull in, on this
    // machine's target.
    let out = cargo(&[
        "tree",
        "-p",
        "shoal-core",
        "-e",
        "normal",
        "--prefix",
        "none",
        "--locked",
    ]);
    let reached: BTreeSet<String> = String::from_utf8_lossy(&out)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .collect();
    assert!(reached.contains("nalgebra"), "{reached:?}");
    for forbidden in ["iceoryx2", "libc", "rustix", "zenoh", "tokio"] {
        assert!(
            !reached.contains(forbidden),
            "shoal-core reaches {forbidden}: the core has no transport and no system call"
        );
    }
}

/// Every `.rs` file under `dir`.
fn sources(dir: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    let mut todo = vec![dir.to_owned()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            if p.is_dir() && name != "target" && !name.starts_with('.') {
                todo.push(p);
            } else if name.ends_with(".rs") {
                files.push(p);
            }
        }
    }
    files.sort();
    files
}

/// The code of a line: what comes before a `//` comment (a `//` inside a string literal
/// ends the line early, which can only hide a word, never invent one).
fn code(line: &str) -> &str {
    line.split("//").next().unwrap_or("")
}

#[test]
fn unsafe_code_lives_in_shoal_ipc_alone() {
    let root = repo_root();
    // Spelled in two halves, so that this file does not hold the word it looks for.
    let word = format!("{}{}", "un", "safe");
    let mut found = Vec::new();
    for dir in ["shared/core", "vehicle", "coordinator", "launch", "tests"] {
        for file in sources(&root.join(dir)) {
            let text = std::fs::read_to_string(&file).unwrap();
            for (i, line) in text.lines().enumerate() {
                let c = code(line);
                let uses = c
                    .split(|ch: char| !(ch.is_alphanumeric() || ch == '_'))
                    .any(|w| w == word);
                if uses && !c.contains(&format!("{word}_code")) {
                    found.push(format!("{}:{}: {}", file.display(), i + 1, line.trim()));
                }
            }
        }
    }
    assert!(
        found.is_empty(),
        "{word} code outside shared/ipc (move it behind a safe function there):\n{}",
        found.join("\n")
    );
    // The rule sees what it looks for: shoal-ipc itself has some.
    let ipc = sources(&root.join("shared/ipc/src"));
    assert!(ipc
        .iter()
        .any(|f| std::fs::read_to_string(f).unwrap().contains(&word)));
}

#[test]
fn no_crate_of_the_launcher_is_larger_than_five_thousand_lines() {
    let launch = repo_root().join("launch");
    let mut crates = 0;
    for e in std::fs::read_dir(&launch).unwrap().flatten() {
        let src = e.path().join("src");
        if !src.is_dir() {
            continue;
        }
        crates += 1;
        let lines: usize = sources(&src)
            .iter()
            .map(|f| std::fs::read_to_string(f).unwrap().lines().count())
            .sum();
        assert!(
            lines <= 5_000,
            "{}: {lines} lines; split it by job",
            e.path().display()
        );
    }
    assert!(crates >= 10, "found {crates} crates under launch/");
}
