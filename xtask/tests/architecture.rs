//! The "may depend on" column of docs/ARCHITECTURE.md's crate table is the workspace's
//! dependency graph: checked against `cargo metadata` both ways (every dependency is allowed by
//! the map, and every dependency the map names exists), so the map cannot drift.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Crate name -> the dependencies its row allows, in table order.
fn map() -> Vec<(String, BTreeSet<String>)> {
    let text = std::fs::read_to_string(root().join("docs/ARCHITECTURE.md")).unwrap();
    let mut rows: Vec<(String, BTreeSet<String>)> = Vec::new();
    let mut in_table = false;
    for line in text.lines() {
        if line.starts_with("| crate | job | may depend on |") {
            in_table = true;
            continue;
        }
        if !in_table {
            continue;
        }
        if !line.starts_with('|') {
            break;
        }
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        if cells.len() < 5 || cells[1].starts_with("---") {
            continue;
        }
        let name = cells[1].trim_matches('`').to_owned();
        // "a, b (+ c), d (a note), e + f": names before notes, "+" joins names.
        let mut spec = cells[3].replace("(+", ",");
        let mut plain = String::new();
        let mut depth = 0;
        for ch in spec.drain(..) {
            match ch {
                '(' => depth += 1,
                ')' if depth > 0 => depth -= 1,
                ')' => {}
                c if depth == 0 => plain.push(c),
                _ => {}
            }
        }
        let mut allowed = BTreeSet::new();
        for piece in plain.split([',', '+']) {
            let piece = piece.trim();
            if piece == "all of the above" {
                for (above, _) in &rows {
                    allowed.insert(above.clone());
                }
            } else if let Some(word) = piece.split_whitespace().next().filter(|w| *w != "—") {
                allowed.insert(word.trim_matches('`').to_owned());
            }
        }
        rows.push((name, allowed));
    }
    rows
}

/// Workspace package -> its normal (non-dev, non-build) dependencies' package names.
fn metadata() -> BTreeMap<String, BTreeSet<String>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v["packages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|d| d["kind"].is_null())
                .map(|d| d["name"].as_str().unwrap().to_owned())
                .collect();
            (p["name"].as_str().unwrap().to_owned(), deps)
        })
        .collect()
}

#[test]
fn the_architecture_map_is_the_dependency_graph() {
    let map = map();
    let actual = metadata();
    assert!(map.len() >= 10, "the crate table was not found: {map:?}");
    let mapped: BTreeSet<&String> = map.iter().map(|(n, _)| n).collect();
    let packages: BTreeSet<&String> = actual.keys().collect();
    assert_eq!(
        mapped, packages,
        "every workspace package has exactly one row"
    );
    let mut problems = Vec::new();
    for (name, allowed) in &map {
        let deps = &actual[name];
        for d in deps.difference(allowed) {
            problems.push(format!(
                "{name} depends on {d}, which its row does not allow"
            ));
        }
        for a in allowed.difference(deps) {
            problems.push(format!(
                "{name}'s row names {a}, which it does not depend on"
            ));
        }
    }
    assert!(
        problems.is_empty(),
        "docs/ARCHITECTURE.md is out of date:\n{}",
        problems.join("\n")
    );
}
