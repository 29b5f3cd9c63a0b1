//! The docs say what is true: every scenario they name is there and passes `shoal check` (a
//! sweep file's base scenario, for a sweep), and every link between the README, the docs and
//! the files they point at leads somewhere (a file, and a heading for `#anchor`s).

use shoal_tests::*;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The README and every page of `docs/`.
fn pages() -> Vec<PathBuf> {
    let root = repo_root();
    let mut pages = vec![root.join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    pages.extend(docs);
    pages
}

/// Every `scenarios/NAME.toml` the pages mention.
fn scenarios_named() -> BTreeSet<String> {
    let mut named = BTreeSet::new();
    for page in pages() {
        let text = std::fs::read_to_string(&page).unwrap();
        let mut rest = text.as_str();
        while let Some(at) = rest.find("scenarios/") {
            let tail = &rest[at + "scenarios/".len()..];
            let name: String = tail
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_' || *c == '.')
                .collect();
            if let Some(stem) = name.strip_suffix(".toml") {
                named.insert(format!("{stem}.toml"));
            }
            rest = tail;
        }
    }
    named
}

#[test]
fn every_scenario_the_docs_name_exists_and_passes_shoal_check() {
    let named = scenarios_named();
    assert!(
        named.len() >= 10 && named.contains("triangle.toml"),
        "{named:?}"
    );
    for name in &named {
        let path = scenario(name);
        assert!(
            path.is_file(),
            "the docs name scenarios/{name}, which is not there"
        );
        let text = std::fs::read_to_string(&path).unwrap();
        // A sweep file names its base scenario; that is what must check.
        let checked = match text.lines().find_map(|l| l.strip_prefix("base = ")) {
            Some(base) => path.with_file_name(base.trim().trim_matches('"')),
            None => path,
        };
        let f = shoal(
            &["check", checked.to_str().unwrap()],
            Duration::from_secs(60),
        );
        assert!(
            f.status.success(),
            "shoal check {} (named in the docs as scenarios/{name}): {}",
            checked.display(),
            f.stderr
        );
        assert!(f.stdout.contains(": OK: scenario"), "{}", f.stdout);
    }
}

/// The anchor GitHub makes of a heading: lower case, spaces to `-`, punctuation dropped.
fn anchor(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// The anchors of a page's headings.
fn anchors(page: &Path) -> BTreeSet<String> {
    std::fs::read_to_string(page)
        .unwrap()
        .lines()
        .filter(|l| l.starts_with('#'))
        .map(|l| anchor(l.trim_start_matches('#')))
        .collect()
}

/// The targets of a page's markdown links and images, `](target)`.
fn links(page: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(page).unwrap();
    let mut found = Vec::new();
    let mut rest = text.as_str();
    while let Some(at) = rest.find("](") {
        let tail = &rest[at + 2..];
        if let Some(end) = tail.find(')') {
            found.push(tail[..end].to_owned());
        }
        rest = tail;
    }
    found
}

#[test]
fn every_link_of_the_readme_and_the_docs_leads_to_a_file_and_a_heading() {
    let mut dead = Vec::new();
    let mut followed = 0;
    for page in pages() {
        for target in links(&page) {
            if target.starts_with("http://") || target.starts_with("https://") {
                continue;
            }
            followed += 1;
            let (file, fragment) = match target.split_once('#') {
                Some((f, a)) => (f, Some(a)),
                None => (target.as_str(), None),
            };
            let dest = if file.is_empty() {
                page.clone()
            } else {
                page.parent().unwrap().join(file)
            };
            if !dest.exists() {
                dead.push(format!("{}: {target}: no such file", page.display()));
                continue;
            }
            if let Some(a) = fragment {
                if !anchors(&dest).contains(a) {
                    dead.push(format!("{}: {target}: no such heading", page.display()));
                }
            }
        }
    }
    assert!(followed >= 20, "only {followed} links followed");
    assert!(dead.is_empty(), "dead links:\n{}", dead.join("\n"));
}

#[test]
fn a_heading_s_anchor_is_githubs() {
    assert_eq!(
        anchor(" The sea: currents, navigation, acoustic links"),
        "the-sea-currents-navigation-acoustic-links"
    );
    assert_eq!(
        anchor("The paper's two simulations"),
        "the-papers-two-simulations"
    );
}
