//! Where the monitor's Foxglove channels go: an MCAP file and a Foxglove WebSocket server,
//! each with its own context, and what each costs when it fails.
//!
//! The MCAP file is written through [`WatchedFile`], which keeps the first write error:
//! the Foxglove SDK only logs sink errors, and a full disk must not go unnoticed. On the
//! first error the recording stops (its messages from then on are counted as
//! `drop_record_write`), the monitor says once what failed and what to do, and everything
//! else (the pipeline, the live view) goes on. The WebSocket server keeps at most
//! [`CLIENT_BACKLOG`] messages per client and drops a slow client's oldest, so a viewer
//! never holds memory or the monitor; clients are counted as they come and go.

use crate::channels::Channels;
use anyhow::{Context as _, Result, bail};
use foxglove::McapWriteOptions;
use foxglove::McapWriterHandle;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Messages a WebSocket client may have queued before its oldest are dropped.
pub const CLIENT_BACKLOG: usize = 64;
/// How long stopping waits for the WebSocket viewers to close.
pub const STOP_WAIT: std::time::Duration = std::time::Duration::from_secs(2);

/// A file that remembers its first write error.
pub struct WatchedFile {
    file: File,
    error: Arc<Mutex<Option<std::io::Error>>>,
}

impl WatchedFile {
    fn keep<T>(&self, r: std::io::Result<T>) -> std::io::Result<T> {
        if let Err(e) = &r {
            let mut slot = self.error.lock().unwrap();
            if slot.is_none() {
                *slot = Some(std::io::Error::new(e.kind(), e.to_string()));
            }
        }
        r
    }
}

impl Write for WatchedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let r = self.file.write(buf);
        self.keep(r)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        let r = self.file.flush();
        self.keep(r)
    }
}

impl Seek for WatchedFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        let r = self.file.seek(pos);
        self.keep(r)
    }
}

/// An MCAP recording in progress.
pub struct Recording {
    pub path: PathBuf,
    pub channels: Option<Channels>,
    handle: Option<McapWriterHandle<BufWriter<WatchedFile>>>,
    error: Arc<Mutex<Option<std::io::Error>>>,
}

impl Recording {
    /// Creates the file (refusing to overwrite one) and its channels.
    pub fn create(path: &Path, with_events: bool) -> Result<Recording> {
        let file = File::create_new(path).with_context(|| {
            format!(
                "creating the MCAP recording {} (an existing file is never overwritten: \
                 name a new one)",
                path.display()
            )
        })?;
        let error = Arc::new(Mutex::new(None));
        let writer = BufWriter::new(WatchedFile {
            file,
            error: Arc::clone(&error),
        });
        let ctx = foxglove::Context::new();
        // No compression: the zstd and lz4 features would build C libraries.
        let options = McapWriteOptions::new().compression(None);
        let handle = ctx
            .mcap_writer_with_options(options)
            .create(writer)
            .with_context(|| format!("starting the MCAP recording {}", path.display()))?;
        Ok(Recording {
            path: path.to_path_buf(),
            channels: Some(match with_events {
                true => Channels::new(ctx).with_events(),
                false => Channels::new(ctx),
            }),
            handle: Some(handle),
            error,
        })
    }

    /// The write error, once: the recording stops (its channels are dropped).
    pub fn failed(&mut self) -> Option<String> {
        let e = self.error.lock().unwrap().take()?;
        self.channels = None;
        Some(format!(
            "writing the MCAP recording {} failed ({e}); the recording stopped here (later \
             messages are counted as drop_record_write), the pipeline and the live view go \
             on: free disk space or record elsewhere, and start a new recording",
            self.path.display()
        ))
    }

    /// Finishes the file (its summary and index).
    pub fn close(&mut self) -> Result<()> {
        self.channels = None;
        if let Some(h) = self.handle.take() {
            let mut w = h
                .close()
                .with_context(|| format!("finishing the MCAP recording {}", self.path.display()))?;
            w.flush()
                .with_context(|| format!("finishing the MCAP recording {}", self.path.display()))?;
        }
        if let Some(e) = self.error.lock().unwrap().take() {
            bail!("finishing the MCAP recording {}: {e}", self.path.display());
        }
        Ok(())
    }
}

/// Counts WebSocket clients as they come and go, until the monitor takes the counts.
#[derive(Default)]
pub struct ClientCounter {
    connected: AtomicU64,
    disconnected: AtomicU64,
}

impl ClientCounter {
    /// Clients that connected and disconnected since the last call.
    pub fn take(&self) -> (u64, u64) {
        (
            self.connected.swap(0, Ordering::Relaxed),
            self.disconnected.swap(0, Ordering::Relaxed),
        )
    }
}

impl foxglove::websocket::ServerListener for ClientCounter {
    fn on_client_connect(&self) {
        self.connected.fetch_add(1, Ordering::Relaxed);
    }
    fn on_client_disconnect(&self) {
        self.disconnected.fetch_add(1, Ordering::Relaxed);
    }
}

/// A Foxglove WebSocket server and its channels.
pub struct LiveView {
    pub channels: Channels,
    pub clients: Arc<ClientCounter>,
    pub port: u16,
    /// Where viewers connect: `ws://` on loopback, `wss://` through the TLS gate.
    pub url: String,
    handle: Option<foxglove::WebSocketServerHandle>,
}

impl LiveView {
    /// Serves on `addr`, or with a web configuration's TLS on a loopback port behind a
    /// [`crate::web_gate::Gate`] on `addr` (the exposure was checked before).
    pub fn start(addr: SocketAddr, web: Option<crate::web_gate::WebConfig>) -> Result<LiveView> {
        let mut live = None;
        let served = crate::web_gate::serve(addr, web, |on| {
            let l = LiveView::serve(on, addr)?;
            let bound = SocketAddr::new(on.ip(), l.port);
            live = Some(l);
            Ok(bound)
        })?;
        let mut live = live.expect("started by serve");
        live.port = served.addr.port();
        live.url = format!(
            "{}://{}",
            if served.tls { "wss" } else { "ws" },
            served.addr
        );
        Ok(live)
    }

    fn serve(addr: SocketAddr, asked: SocketAddr) -> Result<LiveView> {
        let ctx = foxglove::Context::new();
        let clients = Arc::new(ClientCounter::default());
        let handle = ctx
            .websocket_server()
            .name("evgest")
            .bind(addr.ip().to_string(), addr.port())
            .message_backlog_size(CLIENT_BACKLOG)
            .listener(Arc::clone(&clients) as Arc<dyn foxglove::websocket::ServerListener>)
            .start_blocking()
            .map_err(|e| {
                anyhow::anyhow!(
                    "cannot serve the Foxglove live view on {asked}: {e}; pass another \
                     --foxglove address"
                )
            })?;
        Ok(LiveView {
            channels: Channels::new(ctx),
            clients,
            port: handle.port(),
            url: String::new(), // set by `start`, which knows whether a gate serves it
            handle: Some(handle),
        })
    }

    /// Stops the server; waits at most [`STOP_WAIT`] for its viewers to close (a viewer that
    /// stopped reading never finishes the close, and must not keep the monitor running).
    pub fn stop(&mut self) {
        let Some(h) = self.handle.take() else { return };
        let shutdown = h.stop();
        let (done, closed) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            shutdown.wait_blocking();
            let _ = done.send(());
        });
        if closed.recv_timeout(STOP_WAIT).is_err() {
            eprintln!(
                "evgest-monitor: a Foxglove viewer did not close within {STOP_WAIT:?} (it stopped \
                 reading); stopping without it"
            );
        }
    }
}
