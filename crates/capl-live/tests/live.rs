//! The live server on loopback, with a plain WebSocket client: every channel of the file is
//! advertised with its schema, every message arrives once, in order, with its log time and
//! bytes, paced by its log times; no client means an error, not a hang.

use std::collections::BTreeMap;
use std::sync::mpsc;
use std::time::Duration;

use capl_live::client::record;
use capl_live::{LiveError, LiveOptions, serve};

/// An MCAP of `n` messages over `seconds`, alternating a CDR and a JSON channel.
fn file(path: &std::path::Path, n: u64, seconds: f64) -> Vec<(String, u64, Vec<u8>)> {
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(path).unwrap(),
    ))
    .unwrap();
    let s = w
        .add_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
        .unwrap();
    let a = w.add_channel(s, "/a", "cdr", &BTreeMap::new()).unwrap();
    let j = w
        .add_schema("capl.Status", "jsonschema", br#"{"type":"object"}"#)
        .unwrap();
    let b = w.add_channel(j, "/b", "json", &BTreeMap::new()).unwrap();
    let mut sent = Vec::new();
    for k in 0..n {
        let t = (k as f64 * seconds / n as f64 * 1e9) as u64 + 1_000;
        let (ch, topic, data) = if k % 2 == 0 {
            (
                a,
                "/a",
                vec![0, 1, 0, 0, 2, 0, 0, 0, b'a' + (k % 26) as u8, 0],
            )
        } else {
            (b, "/b", format!(r#"{{"k":{k}}}"#).into_bytes())
        };
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: k as u32,
                log_time: t,
                publish_time: t,
            },
            &data,
        )
        .unwrap();
        sent.push((topic.to_owned(), t, data));
    }
    w.finish().unwrap();
    sent
}

#[test]
fn a_client_gets_every_message_of_the_file_at_its_pace() {
    let dir = std::env::temp_dir().join(format!("capl-live-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (n, seconds) in [(40u64, 0.8f64), (9, 0.3)] {
        let path = dir.join(format!("f{n}.mcap"));
        let sent = file(&path, n, seconds);
        let (tx, rx) = mpsc::channel();
        let opts = LiveOptions {
            addr: "127.0.0.1:0".into(),
            wait: Some(Duration::from_secs(20)),
            settle: Duration::from_millis(200),
            ..LiveOptions::default()
        };
        let server = std::thread::spawn(move || serve(&path, &opts, |a| tx.send(a).unwrap()));
        let addr = rx.recv_timeout(Duration::from_secs(20)).unwrap();
        let got = record(addr, sent.len(), Duration::from_secs(20)).unwrap();
        let report = server.join().unwrap().unwrap();
        assert_eq!(got.channels.len(), 2);
        let a = got.channels.iter().find(|c| c.topic == "/a").unwrap();
        assert_eq!(
            (a.encoding.as_str(), a.schema_name.as_str()),
            ("cdr", "std_msgs/msg/String")
        );
        assert_eq!(
            (a.schema_encoding.as_str(), a.schema.as_str()),
            ("ros2msg", "string data\n")
        );
        assert_eq!(
            got.messages, sent,
            "every message once, in order, with its time and bytes"
        );
        assert_eq!((report.messages, report.channels), (sent.len(), 2));
        let span = (sent.last().unwrap().1 - sent[0].1) as f64 * 1e-9;
        assert!(
            report.seconds >= span * 0.95,
            "paced: {} s for {span} s of log",
            report.seconds
        );
    }
}

#[test]
fn without_a_client_it_gives_up_and_says_so() {
    let dir = std::env::temp_dir().join(format!("capl-live-none-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("f.mcap");
    file(&path, 4, 0.1);
    let opts = LiveOptions {
        addr: "127.0.0.1:0".into(),
        wait: Some(Duration::from_millis(300)),
        ..LiveOptions::default()
    };
    let e = serve(&path, &opts, |_| {}).unwrap_err();
    assert!(matches!(e, LiveError::NoClient(_)), "{e}");
    let e = serve(dir.join("missing.mcap"), &opts, |_| {}).unwrap_err();
    assert!(e.to_string().contains("missing.mcap"), "{e}");
    std::fs::write(dir.join("bad.mcap"), b"not mcap").unwrap();
    assert!(matches!(
        serve(dir.join("bad.mcap"), &opts, |_| {}),
        Err(LiveError::Mcap { .. })
    ));
    let bad = LiveOptions {
        addr: "nowhere".into(),
        ..opts
    };
    assert!(matches!(
        serve(&path, &bad, |_| {}),
        Err(LiveError::Server { .. })
    ));
}
