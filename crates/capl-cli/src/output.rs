//! Human text or one JSON document on stdout; progress on stderr only for a terminal.

use std::io::IsTerminal;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};
use serde_json::Value;

/// Where a command's results go.
pub(crate) struct Output {
    json: bool,
    bar: Option<ProgressBar>,
}

impl Output {
    /// Progress is shown only without `--json` and when stderr is a terminal.
    pub(crate) fn new(json: bool) -> Self {
        let bar = (!json && std::io::stderr().is_terminal()).then(|| {
            let bar = ProgressBar::new_spinner();
            bar.set_style(
                ProgressStyle::with_template("{spinner} {msg} [{elapsed}]")
                    .unwrap_or_else(|_| ProgressStyle::default_spinner()),
            );
            bar
        });
        Self { json, bar }
    }

    /// Whether `--json` was given.
    pub(crate) fn json(&self) -> bool {
        self.json
    }

    /// Shows that a long step started.
    pub(crate) fn stage(&self, msg: &str) {
        if let Some(bar) = &self.bar {
            bar.set_message(msg.to_owned());
            bar.enable_steady_tick(Duration::from_millis(120));
        }
    }

    /// Removes the progress line.
    pub(crate) fn clear_progress(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }

    /// Prints the human-readable text (without `--json`).
    pub(crate) fn text(&self, s: &str) {
        if !self.json {
            self.clear_progress();
            put(s);
        }
    }

    /// A warning on stderr (without `--json`; with it, warnings are in the document).
    pub(crate) fn warn(&self, s: &str) {
        if !self.json {
            self.clear_progress();
            eprintln!("warning: {s}");
        }
    }

    /// Prints the JSON document (with `--json`).
    pub(crate) fn document(&self, v: &Value) {
        if self.json {
            self.clear_progress();
            // A Value always serialises.
            let text = serde_json::to_string_pretty(v).unwrap_or_else(|_| v.to_string());
            put(&format!("{text}\n"));
        }
    }
}

/// Writes to stdout, ignoring a closed pipe (`capl inspect f.mcap | head`).
fn put(s: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(s.as_bytes()).and_then(|()| out.flush());
}
