//! Runs every command of `docs/tutorial.md` and checks its shown output, so the tutorial cannot
//! rot: in each ```console block, a `$ capl ...` line is a command (run from a scratch directory
//! holding a link to `datasets/`), and every following line up to the next command must appear
//! in what it printed (stdout then stderr); `...` lines stand for output left out.

use std::path::Path;
use std::process::Command;

struct Step {
    command: String,
    expect: Vec<String>,
}

fn steps(md: &str) -> Vec<Step> {
    let mut out: Vec<Step> = Vec::new();
    let mut in_console = false;
    for line in md.lines() {
        if line.trim_start().starts_with("```") {
            in_console = !in_console && line.trim() == "```console";
            continue;
        }
        if !in_console {
            continue;
        }
        if let Some(cmd) = line.strip_prefix("$ ") {
            out.push(Step {
                command: cmd.to_owned(),
                expect: Vec::new(),
            });
        } else if let Some(step) = out.last_mut()
            && line.trim() != "..."
            && !line.trim().is_empty()
        {
            step.expect.push(line.to_owned());
        }
    }
    out
}

#[test]
fn every_tutorial_command_prints_what_the_tutorial_shows() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let md = std::fs::read_to_string(root.join("docs/tutorial.md")).unwrap();
    let steps = steps(&md);
    assert!(
        steps.len() >= 8,
        "the tutorial lost its commands: {}",
        steps.len()
    );
    let dir = std::env::temp_dir().join(format!("capl-tutorial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::os::unix::fs::symlink(
        root.join("datasets").canonicalize().unwrap(),
        dir.join("datasets"),
    )
    .unwrap();
    for step in &steps {
        let words: Vec<&str> = step.command.split_whitespace().collect();
        assert_eq!(
            words[0], "capl",
            "a tutorial command must run capl: {}",
            step.command
        );
        let out = Command::new(env!("CARGO_BIN_EXE_capl"))
            .args(&words[1..])
            .current_dir(&dir)
            .output()
            .unwrap();
        let printed = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            out.status.success(),
            "`{}` failed:\n{printed}",
            step.command
        );
        for want in &step.expect {
            assert!(
                printed.contains(want.as_str()),
                "`{}` no longer prints\n  {want}\nit printed:\n{printed}",
                step.command
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
