//! capl's MCAP files served live over the Foxglove WebSocket protocol (the `foxglove` crate's
//! server): every channel of the file advertised with its schema, then every message sent at
//! its own log time, paced by the wall clock, so a viewer watches a run as it happened.
//!
//! A live viewer sees only what is sent after it subscribed, and the fixed messages (the robot
//! description, `/tf_static`, the surface) come first; so [`serve`] waits for a client to
//! subscribe before it sends anything (up to [`LiveOptions::wait`]), then gives it
//! [`LiveOptions::settle`] to subscribe to the rest.
//!
//! ```no_run
//! use capl_live::{LiveOptions, serve};
//!
//! let report = serve("run.mcap", &LiveOptions::default(), |addr| {
//!     eprintln!("open ws://{addr} in Foxglove");
//! })
//! .unwrap();
//! println!("{} messages in {:.1} s", report.messages, report.seconds);
//! ```

pub mod client;

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};

/// Where Foxglove connects by default.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// What can go wrong serving a file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LiveError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The file is not readable MCAP.
    #[error("{}: not a readable MCAP file: {message}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What the reader said.
        message: String,
    },
    /// The server could not start (the address is taken, or not an address).
    #[error("cannot serve on {addr}: {message} (give another address, e.g. 127.0.0.1:8766)")]
    Server {
        /// The address asked for.
        addr: String,
        /// What the server said.
        message: String,
    },
    /// No client subscribed in time.
    #[error("no Foxglove client subscribed within {0:.0} s: nothing was sent")]
    NoClient(f64),
}

/// How [`serve`] serves.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveOptions {
    /// Address to listen on (`host:port`; port 0 picks a free one). Loopback by default: the
    /// server has no authentication.
    pub addr: String,
    /// How long to wait for the first subscription (`None`: as long as it takes).
    pub wait: Option<Duration>,
    /// After the first subscription, how long a client has to subscribe to the other channels
    /// before the first message goes out.
    pub settle: Duration,
    /// Playback speed: 1 is the file's own pace, 2 twice as fast; 0 or less sends everything
    /// at once.
    pub speed: f64,
    /// Messages each client may have queued before the oldest are dropped.
    pub backlog: usize,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            addr: DEFAULT_ADDR.into(),
            wait: None,
            settle: Duration::from_millis(500),
            speed: 1.0,
            backlog: 1 << 16,
        }
    }
}

/// What [`serve`] sent.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveReport {
    /// Where it listened.
    pub addr: SocketAddr,
    /// Channels advertised.
    pub channels: usize,
    /// Messages sent.
    pub messages: usize,
    /// Wall-clock seconds from the first message to the last.
    pub seconds: f64,
    /// Subscriptions when the last message went out.
    pub subscriptions: usize,
}

/// Counts subscriptions.
#[derive(Default)]
struct Subscriptions(AtomicUsize);

impl ServerListener for Subscriptions {
    fn on_subscribe(&self, _client: Client, _channel: ChannelView<'_>) {
        self.0.fetch_add(1, Ordering::SeqCst);
    }
    fn on_unsubscribe(&self, _client: Client, _channel: ChannelView<'_>) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Serves the MCAP file at `path` (see the crate docs); `ready` is told the address once the
/// server listens. Returns when every message was sent.
///
/// # Errors
/// [`LiveError`]: the file unreadable, the address taken, no client in time.
pub fn serve(
    path: impl AsRef<Path>,
    opts: &LiveOptions,
    ready: impl FnOnce(SocketAddr),
) -> Result<LiveReport, LiveError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| LiveError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mcap_err = |e: mcap::McapError| LiveError::Mcap {
        path: path.to_owned(),
        message: e.to_string(),
    };
    let mut messages = Vec::new();
    for m in mcap::MessageStream::new(&bytes).map_err(mcap_err)? {
        messages.push(m.map_err(mcap_err)?);
    }
    // In log-time order; the file's own order among equal times.
    messages.sort_by_key(|m| m.log_time);

    let (host, port) = opts
        .addr
        .rsplit_once(':')
        .and_then(|(h, p)| Some((h.to_owned(), p.parse::<u16>().ok()?)))
        .ok_or_else(|| LiveError::Server {
            addr: opts.addr.clone(),
            message: "not HOST:PORT".into(),
        })?;
    let ctx = Context::new();
    let mut channels: BTreeMap<u16, Arc<RawChannel>> = BTreeMap::new();
    for m in &messages {
        let c = &m.channel;
        if channels.contains_key(&c.id) {
            continue;
        }
        let schema = c
            .schema
            .as_ref()
            .map(|s| Schema::new(s.name.clone(), s.encoding.clone(), s.data.to_vec()));
        let raw = ChannelBuilder::new(&c.topic)
            .context(&ctx)
            .message_encoding(&c.message_encoding)
            .schema(schema)
            .metadata(c.metadata.clone())
            .build_raw()
            .map_err(|e| LiveError::Server {
                addr: opts.addr.clone(),
                message: format!("channel {}: {e}", c.topic),
            })?;
        channels.insert(c.id, raw);
    }
    let subscriptions = Arc::new(Subscriptions::default());
    let server = WebSocketServer::new()
        .name("capl")
        .context(&ctx)
        .bind(host, port)
        .message_backlog_size(opts.backlog)
        .listener(subscriptions.clone())
        .start_blocking()
        .map_err(|e| LiveError::Server {
            addr: opts.addr.clone(),
            message: e.to_string(),
        })?;
    let addr = SocketAddr::new(
        opts.addr
            .rsplit_once(':')
            .and_then(|(h, _)| h.trim_matches(['[', ']']).parse().ok())
            .unwrap_or(std::net::Ipv4Addr::LOCALHOST.into()),
        server.port(),
    );
    ready(addr);

    let waited = Instant::now();
    while subscriptions.0.load(Ordering::SeqCst) == 0 {
        if opts.wait.is_some_and(|w| waited.elapsed() > w) {
            let w = opts.wait.map_or(0.0, |w| w.as_secs_f64());
            server.stop().wait_blocking();
            return Err(LiveError::NoClient(w));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(opts.settle);

    let start = Instant::now();
    let first = messages.first().map_or(0, |m| m.log_time);
    for m in &messages {
        if opts.speed > 0.0 {
            let due = Duration::from_secs_f64((m.log_time - first) as f64 * 1e-9 / opts.speed);
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        if let Some(ch) = channels.get(&m.channel.id) {
            ch.log_with_meta(
                &m.data,
                PartialMetadata {
                    log_time: Some(m.log_time),
                },
            );
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let subscribed = subscriptions.0.load(Ordering::SeqCst);
    // Lets the queues drain before the connections close.
    std::thread::sleep(Duration::from_millis(300));
    server.stop().wait_blocking();
    Ok(LiveReport {
        addr,
        channels: channels.len(),
        messages: messages.len(),
        seconds,
        subscriptions: subscribed,
    })
}
