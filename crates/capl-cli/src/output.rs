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

/// A samples counter for streaming passes: pass, samples read and samples per second on
/// stderr (a terminal without `--json` only).
pub(crate) struct Counter {
    bar: Option<ProgressBar>,
}

impl Output {
    /// A counter that replaces the progress line while it runs.
    pub(crate) fn counter(&self) -> Counter {
        let bar = self.bar.as_ref().map(|_| {
            let bar = ProgressBar::new(0);
            bar.set_style(
                ProgressStyle::with_template(
                    "{spinner} {msg} {human_pos}/{human_len} samples, {per_sec} [{elapsed}]",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            bar.enable_steady_tick(Duration::from_millis(120));
            bar
        });
        self.clear_progress();
        Counter { bar }
    }
}

impl Counter {
    /// Shows a pipeline progress event (called from the reading threads).
    pub(crate) fn report(&self, p: capl::pipeline::Progress) {
        let Some(bar) = &self.bar else {
            return;
        };
        match p {
            capl::pipeline::Progress::Pass {
                pass,
                passes,
                what,
                samples,
            } => {
                bar.set_message(format!("pass {pass}/{passes}: {what}"));
                bar.set_position(0);
                bar.set_length(samples.map_or(0, |s| s as u64));
                bar.reset_eta();
            }
            capl::pipeline::Progress::Samples(k) => {
                if bar.length() == Some(0) || bar.position() + k as u64 > bar.length().unwrap_or(0)
                {
                    bar.inc_length(k as u64);
                }
                bar.inc(k as u64);
            }
        }
    }

    /// Removes the counter.
    pub(crate) fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// Writes to stdout, ignoring a closed pipe (`capl inspect f.mcap | head`).
fn put(s: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(s.as_bytes()).and_then(|()| out.flush());
}
