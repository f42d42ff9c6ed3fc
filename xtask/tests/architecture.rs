//! The "may depend on" column of docs/ARCHITECTURE.md's crate table is the workspace's
//! dependency graph: checked against `cargo metadata` both ways (every dependency is allowed by
//! the map, and every dependency the map names exists), so the map cannot drift; the
//! packages built on their own resolve their dependencies as the test build does; and the
//! crates only the compiler runs are the ones the dev profile leaves unoptimised.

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

/// What cargo prints for `args`, run in the workspace (a failure's own message on failure).
fn cargo(args: &[&str]) -> String {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(args)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "cargo {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Workspace package -> its normal (non-dev, non-build) dependencies' package names.
fn metadata() -> BTreeMap<String, BTreeSet<String>> {
    let out = cargo(&[
        "metadata",
        "--format-version",
        "1",
        "--no-deps",
        "--offline",
    ]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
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

/// Package "name version" -> the features `cargo tree` resolves for it, host and target units
/// merged, for the given selection of packages (workspace members too, whatever their path).
fn features(selection: &[&str]) -> BTreeMap<String, BTreeSet<String>> {
    let mut args = vec!["tree", "--offline", "--prefix", "none", "-f", "{p}|{f}"];
    args.extend_from_slice(selection);
    let mut map: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for line in cargo(&args).lines() {
        let Some((package, feats)) = line.split_once('|') else {
            continue;
        };
        // "name vX.Y.Z", then "(/path)" for members or "(proc-macro)"; "(*)" after features.
        let mut words = package.split_whitespace();
        let (Some(name), Some(version)) = (words.next(), words.next()) else {
            continue;
        };
        let feats = feats.trim_end_matches("(*)").trim();
        map.entry(format!("{name} {version}")).or_default().extend(
            feats
                .split(',')
                .filter(|f| !f.is_empty())
                .map(str::to_owned),
        );
    }
    map
}

/// `cargo xtask` (xtask alone) and maturin's build of capl-py resolve every shared dependency
/// with the features `cargo test --workspace` does, so that neither compiles the dependencies a
/// second time: what `capl-workspace-hack` is for. A failure names the features to add there.
#[test]
fn packages_built_alone_share_the_test_builds_dependencies() {
    let workspace = features(&["--workspace"]);
    let mut problems = Vec::new();
    for package in ["xtask", "capl-py"] {
        for (dep, feats) in features(&["-p", package, "-e", "normal,build"]) {
            let all = &workspace[&dep];
            if *all != feats {
                problems.push(format!(
                    "{package}: {dep} without {:?} (extra {:?})",
                    all.difference(&feats).collect::<Vec<_>>(),
                    feats.difference(all).collect::<Vec<_>>()
                ));
            }
        }
    }
    assert!(
        problems.is_empty(),
        "add these features to crates/capl-workspace-hack/Cargo.toml (or, for a workspace \
         crate, to the package's dependency on it):\n{}",
        problems.join("\n")
    );
}

/// Names of the packages the workspace reaches only through proc macros and build scripts
/// (some version of them; every platform's, as `cargo metadata` resolves them all).
fn build_time_only() -> BTreeSet<String> {
    let out = cargo(&["metadata", "--format-version", "1", "--offline"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let proc_macro: BTreeSet<&str> = v["packages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| {
            p["targets"].as_array().unwrap().iter().any(|t| {
                t["kind"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|k| k == "proc-macro")
            })
        })
        .map(|p| p["id"].as_str().unwrap())
        .collect();
    let nodes: BTreeMap<&str, &serde_json::Value> = v["resolve"]["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| (n["id"].as_str().unwrap(), n))
        .collect();
    // What the built programs link: the members and their normal and dev dependencies,
    // not entering a proc macro or a build dependency.
    let mut linked = BTreeSet::new();
    let mut stack: Vec<&str> = v["workspace_members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_str().unwrap())
        .collect();
    while let Some(id) = stack.pop() {
        if !linked.insert(id) {
            continue;
        }
        for d in nodes[id]["deps"].as_array().unwrap() {
            let linked_kind = d["dep_kinds"]
                .as_array()
                .unwrap()
                .iter()
                .any(|k| k["kind"].is_null() || k["kind"] == "dev");
            let pkg = d["pkg"].as_str().unwrap();
            if linked_kind && !proc_macro.contains(pkg) {
                stack.push(pkg);
            }
        }
    }
    let name = |id: &str| {
        v["packages"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["id"] == id)
            .unwrap()["name"]
            .as_str()
            .unwrap()
            .to_owned()
    };
    nodes
        .keys()
        .filter(|id| !linked.contains(*id))
        .map(|id| name(id))
        .collect()
}

/// The packages the workspace's `[profile.dev.package]` table builds at opt-level 0.
fn unoptimised() -> BTreeSet<String> {
    let text = std::fs::read_to_string(root().join("Cargo.toml")).unwrap();
    let table = text
        .split("\n[profile.dev.package]\n")
        .nth(1)
        .expect("Cargo.toml has a [profile.dev.package] table");
    table
        .lines()
        .take_while(|l| !l.starts_with('['))
        .filter(|l| l.replace(' ', "").ends_with("={opt-level=0}"))
        .map(|l| {
            l.split('=')
                .next()
                .unwrap()
                .trim()
                .trim_matches('"')
                .to_owned()
        })
        .collect()
}

/// Proc macros, build scripts and what only they use compile at opt-level 0 in dev and test
/// builds (every other dependency at 3): a failure names the lines to add or remove.
#[test]
fn only_build_time_crates_compile_unoptimised() {
    let wanted = build_time_only();
    let listed = unoptimised();
    assert!(
        wanted.contains("syn") && wanted.len() > 10,
        "the build-time packages were not found: {wanted:?}"
    );
    let missing: Vec<_> = wanted.difference(&listed).collect();
    let extra: Vec<_> = listed.difference(&wanted).collect();
    assert!(
        missing.is_empty() && extra.is_empty(),
        "Cargo.toml's [profile.dev.package]: add `name = {{ opt-level = 0 }}` for {missing:?} \
         (only proc macros or build scripts use them), remove {extra:?} (programs link them)"
    );
}

/// A workspace target built without its test harness (`test = false`) holds no test: a
/// `#[test]` or `proptest!` in its sources would compile and silently never run.
#[test]
fn targets_without_a_test_build_hold_no_tests() {
    let out = cargo(&[
        "metadata",
        "--format-version",
        "1",
        "--no-deps",
        "--offline",
    ]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let mut untested = 0;
    let mut offenders = Vec::new();
    for p in v["packages"].as_array().unwrap() {
        for t in p["targets"].as_array().unwrap() {
            let kinds = t["kind"].as_array().unwrap();
            let lib_or_bin = kinds
                .iter()
                .any(|k| k != "test" && k != "bench" && k != "example");
            if !lib_or_bin || t["test"].as_bool() != Some(false) {
                continue;
            }
            untested += 1;
            let src = PathBuf::from(t["src_path"].as_str().unwrap());
            let mut stack = vec![src.parent().unwrap().to_path_buf()];
            while let Some(dir) = stack.pop() {
                for e in std::fs::read_dir(&dir).unwrap() {
                    let path = e.unwrap().path();
                    if path.is_dir() {
                        stack.push(path);
                    } else if path.extension().is_some_and(|x| x == "rs") {
                        let text = std::fs::read_to_string(&path).unwrap();
                        if text.contains("#[test]") || text.contains("proptest!") {
                            offenders.push(path.display().to_string());
                        }
                    }
                }
            }
        }
    }
    assert!(
        untested > 0,
        "no target without a test build found: the check reads nothing"
    );
    assert!(
        offenders.is_empty(),
        "tests in targets built with `test = false` never run: {offenders:?} (move them to \
         the package's tests/ or drop `test = false`)"
    );
}
