//! `capl simulate --live` on loopback: a client that subscribes to everything gets a 10 s run
//! message for message as the file holds it, at the run's pace; without a client it gives up
//! when told to.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn data(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../datasets")
        .join(rel)
        .display()
        .to_string()
}

fn scratch(test: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("capl-cli-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `(topic, log time, payload)` of every message of an MCAP file, in log-time order.
fn file_messages(path: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    let mut v: Vec<_> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.topic.clone(), m.log_time, m.data.into_owned())
        })
        .collect();
    v.sort_by_key(|m| m.1);
    v
}

/// A model learnt from the shipped tables, in `dir`.
fn learnt_model(dir: &Path) -> std::path::PathBuf {
    let model = dir.join("model.json");
    let status = Command::new(env!("CARGO_BIN_EXE_capl"))
        .args(["learn", &data("demos/lwr4_wiping_3_tables.mcap"), "-o"])
        .arg(&model)
        .stderr(Stdio::null())
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    model
}

#[test]
fn a_live_run_reaches_a_client_message_for_message() {
    let dir = scratch("live");
    let model = learnt_model(&dir);
    let run = dir.join("run.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_capl"))
        .arg("simulate")
        .arg(&model)
        .args([
            "--surface",
            "panel",
            "--duration",
            "10",
            "--live",
            "127.0.0.1:0",
        ])
        .args(["--live-wait", "60", "-o"])
        .arg(&run)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    let addr = loop {
        line.clear();
        assert!(
            stderr.read_line(&mut line).unwrap() > 0,
            "capl ended before serving"
        );
        if let Some(rest) = line.split("ws://").nth(1) {
            let addr: String = rest
                .chars()
                .take_while(|c| c.is_ascii_digit() || *c == '.' || *c == ':')
                .collect();
            break addr.trim_end_matches(':').to_owned();
        }
    };
    let addr: std::net::SocketAddr = addr.parse().unwrap_or_else(|e| panic!("{line}: {e}"));
    let want = file_messages(&run);
    let started = Instant::now();
    let got = capl_live::client::record(addr, want.len(), Duration::from_secs(60)).unwrap();
    let took = started.elapsed().as_secs_f64();
    assert!(child.wait().unwrap().success());
    let topics: std::collections::BTreeSet<&str> =
        got.channels.iter().map(|c| c.topic.as_str()).collect();
    for t in [
        "/robot_description",
        "/tf_static",
        "/tf",
        "/markers",
        "/markers/tool",
        "/capl/status",
    ] {
        assert!(topics.contains(t), "{t} advertised");
    }
    assert_eq!(got.messages.len(), want.len());
    assert!(
        got.messages == want,
        "every message of the file, in order, byte for byte"
    );
    assert!(took > 9.0, "played at the run's pace: {took} s for 10 s");
}

#[test]
fn a_live_run_without_a_client_gives_up_when_told() {
    let dir = scratch("live-none");
    let model = learnt_model(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_capl"))
        .arg("simulate")
        .arg(&model)
        .args([
            "--surface",
            "panel",
            "--duration",
            "1",
            "--live",
            "127.0.0.1:0",
            "--live-wait",
            "0.5",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no Foxglove client subscribed"), "{err}");
}
