//! A plain client of the Foxglove WebSocket protocol that subscribes to every channel it is
//! offered and records what arrives: what the tests check [`serve`](crate::serve) with, and a
//! way to see what a viewer would get.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

use tungstenite::Message;
use tungstenite::client::IntoClientRequest;

/// A channel as the server advertised it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Advertised {
    /// Topic.
    pub topic: String,
    /// Message encoding (`cdr`, `json`).
    pub encoding: String,
    /// Schema name.
    pub schema_name: String,
    /// Schema encoding (`ros2msg`, `jsonschema`).
    pub schema_encoding: String,
    /// Schema text.
    pub schema: String,
}

/// What [`record`] received.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Recorded {
    /// Every channel advertised.
    pub channels: Vec<Advertised>,
    /// `(topic, log time in ns, payload)` of every message, in arrival order.
    pub messages: Vec<(String, u64, Vec<u8>)>,
}

/// Connects to the server at `addr`, subscribes to every channel it advertises, and records
/// messages until `want` arrived, the server closed the connection, or `timeout` passed.
///
/// # Errors
/// A message when the connection or the protocol fails.
pub fn record(addr: SocketAddr, want: usize, timeout: Duration) -> Result<Recorded, String> {
    let mut req = format!("ws://{addr}")
        .into_client_request()
        .map_err(|e| e.to_string())?;
    let protocol = "foxglove.sdk.v1".parse().map_err(|_| "header".to_owned())?;
    req.headers_mut().insert("Sec-WebSocket-Protocol", protocol);
    let (mut ws, _) = tungstenite::connect(req).map_err(|e| format!("ws://{addr}: {e}"))?;
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_millis(100)))
            .map_err(|e| e.to_string())?;
    }
    let deadline = Instant::now() + timeout;
    let mut topics = BTreeMap::new();
    let mut out = Recorded::default();
    let text = |v: &serde_json::Value, k: &str| v[k].as_str().unwrap_or_default().to_owned();
    while Instant::now() < deadline && out.messages.len() < want {
        match ws.read() {
            Ok(Message::Text(t)) => {
                let v: serde_json::Value = serde_json::from_str(&t).map_err(|e| e.to_string())?;
                if v["op"] != "advertise" {
                    continue;
                }
                let mut subscriptions = Vec::new();
                for c in v["channels"].as_array().into_iter().flatten() {
                    let id = c["id"]
                        .as_u64()
                        .ok_or("an advertised channel without an id")?;
                    topics.insert(id, text(c, "topic"));
                    subscriptions.push(serde_json::json!({"id": id, "channelId": id}));
                    out.channels.push(Advertised {
                        topic: text(c, "topic"),
                        encoding: text(c, "encoding"),
                        schema_name: text(c, "schemaName"),
                        schema_encoding: text(c, "schemaEncoding"),
                        schema: text(c, "schema"),
                    });
                }
                let msg = serde_json::json!({"op": "subscribe", "subscriptions": subscriptions});
                ws.send(Message::text(msg.to_string()))
                    .map_err(|e| e.to_string())?;
            }
            Ok(Message::Binary(b)) if b.len() >= 13 && b[0] == 1 => {
                let word = |r: std::ops::Range<usize>| {
                    b[r].iter()
                        .rev()
                        .fold(0u64, |a, &x| (a << 8) | u64::from(x))
                };
                let topic = topics.get(&word(1..5)).cloned().unwrap_or_default();
                out.messages.push((topic, word(5..13), b[13..].to_vec()));
            }
            Ok(Message::Close(_)) => break,
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => break,
            Err(e) => return Err(e.to_string()),
        }
    }
    Ok(out)
}
