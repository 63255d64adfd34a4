//! The live sample stream on a local, owner-only Unix socket.
//!
//! `rig record` serves newline-delimited JSON [`Message`]s: a [`Snapshot`] several times a second
//! (latest current per wheel, counts, drops, lateness) and one [`Message::End`] when the recording
//! is finished. `rig watch` (and later `rig tui --attach`) read them with [`StreamClient`].
//!
//! The socket lives in a folder only its owner can enter (0700, created if missing, refused if
//! someone else could enter it) and is itself 0600. There is no network listener.
//!
//! The tick thread never blocks on a client: [`Publisher::publish`] puts the snapshot in a bounded
//! channel or, when the server thread is behind, counts it as dropped. The server thread writes
//! to each client with a short timeout and drops clients that stall.
//!
//! ```
//! use rig_daq::stream::{Message, Snapshot, StreamClient, StreamServer};
//!
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("rig").join("record.sock");
//! let server = StreamServer::bind(&path).unwrap();
//! let mut client = StreamClient::connect(&path).unwrap();
//! server.wait_for_clients(1, std::time::Duration::from_secs(5));
//! let publisher = server.publisher();
//! publisher.publish(Message::Snapshot(Snapshot { tick: 7, ..Snapshot::default() }));
//! let Message::Snapshot(s) = client.next_message().unwrap().unwrap() else { panic!() };
//! assert_eq!(s.tick, 7);
//! drop(publisher);
//! server.shutdown();
//! ```

use std::collections::HashMap;
use std::io::{self, BufRead, BufReader, Write};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use serde::{Deserialize, Serialize};

/// The latest state of a recording, as sent to watchers.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// Tick of the snapshot.
    pub tick: u64,
    /// Host time on the rig clock, seconds.
    pub t_s: f64,
    /// Samples handed to the recorder so far.
    pub samples: u64,
    /// Samples lost so far, over every cause.
    pub dropped: u64,
    /// Ticks missed so far.
    pub missed_ticks: u64,
    /// 99th percentile tick lateness so far, µs.
    pub lateness_p99_us: f64,
    /// The latest calibrated current per wheel.
    pub wheels: Vec<WheelSnapshot>,
    /// The file being written.
    pub file: String,
    /// Each drive module's link counters and clock estimate (absent in streams of older rigs).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub links: Vec<LinkSnapshot>,
    /// The rig's supply voltage, V, that the energies are of (absent in streams of older rigs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supply_v: Option<f64>,
}

/// One drive module's link in a [`Snapshot`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LinkSnapshot {
    /// The module's name.
    pub name: String,
    /// Its counters so far.
    pub health: crate::recorder::schema::LinkHealth,
    /// Its clock against the host's, once estimated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clock: Option<crate::timesync::ClockEstimate>,
}

/// One wheel in a [`Snapshot`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WheelSnapshot {
    /// Wheel number.
    pub n: u32,
    /// Latest calibrated current, A.
    pub current_a: f64,
    /// Its raw reading.
    pub raw: i32,
    /// The latest simulated current, A, in a run that replays a model (absent otherwise, and in
    /// streams of older rigs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simulated_a: Option<f64>,
    /// Electrical energy of the measured current since the loop opened, J: supply × |I| × tick
    /// period, summed over every current sample (absent in streams of older rigs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub energy_j: Option<f64>,
    /// Energy of the measured and of the simulated current over the ticks that have both, J:
    /// what the mean error compares (absent outside a replay).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paired_energy_j: Option<PairedEnergy>,
}

/// Measured and simulated energy over the same ticks, J.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PairedEnergy {
    /// Of the measured current.
    pub measured_j: f64,
    /// Of the simulated current.
    pub simulated_j: f64,
}

/// One line of the stream.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Message {
    /// The recording's state now.
    Snapshot(Snapshot),
    /// The recording has finished; nothing follows.
    End {
        /// The summary line `rig record` prints.
        summary: String,
    },
}

/// Stream errors.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// The socket's folder could not be made or inspected.
    #[error("{}: {error}", path.display())]
    Dir {
        /// The folder.
        path: PathBuf,
        /// Why.
        error: io::Error,
    },
    /// The socket's folder could be entered by others.
    #[error("{}: mode {mode:o} lets others in (or it is not ours); the stream needs a 0700 folder of our own", path.display())]
    UnsafeDir {
        /// The folder.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// Another live recording already serves this socket.
    #[error("{}: another recording is serving this socket", path.display())]
    InUse {
        /// The socket.
        path: PathBuf,
    },
    /// Nothing arrived for [`SILENCE_TIMEOUT`] although the server sends several snapshots a
    /// second: the recording is stopped (e.g. SIGSTOP) or stalled.
    #[error("{}: nothing for {} s; the recording is stopped or stalled", path.display(), waited.as_secs())]
    Silent {
        /// The socket.
        path: PathBuf,
        /// How long the client waited.
        waited: std::time::Duration,
    },
    /// Binding, connecting or reading failed.
    #[error("{}: {error}", path.display())]
    Socket {
        /// The socket.
        path: PathBuf,
        /// Why.
        error: io::Error,
    },
    /// A line that is not a stream message.
    #[error("bad stream message: {0}")]
    BadMessage(#[from] serde_json::Error),
}

/// Where the stream lives unless told otherwise: `$XDG_RUNTIME_DIR/rig/record.sock`, else
/// `/tmp/rig-<uid>/record.sock`.
pub fn default_socket_path() -> PathBuf {
    let dir = match std::env::var_os("XDG_RUNTIME_DIR") {
        Some(d) if !d.is_empty() => PathBuf::from(d).join("rig"),
        _ => std::env::temp_dir().join(format!("rig-{}", current_uid())),
    };
    dir.join("record.sock")
}

fn current_uid() -> u32 {
    // SAFETY: getuid has no preconditions and cannot fail.
    unsafe { libc::getuid() }
}

/// Make `dir` (mode 0700) if missing; refuse it if it is not ours or others can enter it.
fn private_dir(dir: &Path) -> Result<(), StreamError> {
    let derr = |error| StreamError::Dir {
        path: dir.to_path_buf(),
        error,
    };
    if !dir.exists() {
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(dir)
            .map_err(derr)?;
    }
    let meta = std::fs::metadata(dir).map_err(derr)?;
    let mode = meta.permissions().mode() & 0o777;
    if !meta.is_dir() || meta.uid() != current_uid() || mode & 0o077 != 0 {
        return Err(StreamError::UnsafeDir {
            path: dir.to_path_buf(),
            mode,
        });
    }
    Ok(())
}

/// Serves the stream from a thread of its own. See the module docs.
pub struct StreamServer {
    path: PathBuf,
    tx: SyncSender<Message>,
    dropped: Arc<AtomicU64>,
    clients: Arc<AtomicUsize>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// The tick thread's handle on the stream: never blocks.
#[derive(Clone)]
pub struct Publisher {
    tx: SyncSender<Message>,
    dropped: Arc<AtomicU64>,
}

/// Snapshots the server thread may lag behind before the tick thread drops them.
const QUEUE: usize = 64;
/// How long a client may stall a write before it is dropped.
const CLIENT_WRITE_TIMEOUT: Duration = Duration::from_millis(200);

impl StreamServer {
    /// Bind the socket at `path` (its folder made private, a stale socket replaced) and start
    /// serving.
    pub fn bind(path: &Path) -> Result<StreamServer, StreamError> {
        let dir = path
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        private_dir(dir)?;
        let serr = |error| StreamError::Socket {
            path: path.to_path_buf(),
            error,
        };
        if path.exists() {
            // A socket someone still answers on belongs to a live recording: leave it be.
            if UnixStream::connect(path).is_ok() {
                return Err(StreamError::InUse {
                    path: path.to_path_buf(),
                });
            }
            std::fs::remove_file(path).map_err(serr)?;
        }
        let listener = UnixListener::bind(path).map_err(serr)?;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).map_err(serr)?;
        listener.set_nonblocking(true).map_err(serr)?;
        let (tx, rx) = mpsc::sync_channel(QUEUE);
        let stop = Arc::new(AtomicBool::new(false));
        let clients = Arc::new(AtomicUsize::new(0));
        let thread = {
            let (stop, clients) = (stop.clone(), clients.clone());
            std::thread::Builder::new()
                .name("rig-stream".into())
                .spawn(move || serve(listener, rx, stop, clients))
                .map_err(serr)?
        };
        Ok(StreamServer {
            path: path.to_path_buf(),
            tx,
            dropped: Arc::new(AtomicU64::new(0)),
            clients,
            stop,
            thread: Some(thread),
        })
    }

    /// The socket path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A handle for the tick thread.
    pub fn publisher(&self) -> Publisher {
        Publisher {
            tx: self.tx.clone(),
            dropped: self.dropped.clone(),
        }
    }

    /// Clients connected now (as of the server thread's last look).
    pub fn clients(&self) -> usize {
        self.clients.load(Ordering::Acquire)
    }

    /// Messages the tick thread dropped because the server thread was behind.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Acquire)
    }

    /// Wait up to `timeout` (real time) until at least `n` clients are connected; true if so.
    pub fn wait_for_clients(&self, n: usize, timeout: Duration) -> bool {
        let step = Duration::from_millis(5);
        let mut waited = Duration::ZERO;
        while self.clients() < n {
            if waited >= timeout {
                return false;
            }
            std::thread::sleep(step);
            waited += step;
        }
        true
    }

    /// Send what is queued, close every client and remove the socket.
    pub fn shutdown(mut self) {
        self.stop_thread();
    }

    fn stop_thread(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            if t.join().is_err() {
                tracing::warn!("the stream thread panicked");
            }
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

impl Drop for StreamServer {
    fn drop(&mut self) {
        self.stop_thread();
    }
}

impl Publisher {
    /// Queue `message` for every client; false (and counted) if the server thread is behind.
    pub fn publish(&self, message: Message) -> bool {
        match self.tx.try_send(message) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) => {
                self.dropped.fetch_add(1, Ordering::AcqRel);
                false
            }
            // The server is gone (shut down): nobody to tell.
            Err(TrySendError::Disconnected(_)) => false,
        }
    }
}

fn serve(
    listener: UnixListener,
    rx: Receiver<Message>,
    stop: Arc<AtomicBool>,
    clients_now: Arc<AtomicUsize>,
) {
    let mut clients: HashMap<u64, UnixStream> = HashMap::new();
    let mut next_id = 0u64;
    loop {
        accept_pending(&listener, &mut clients, &mut next_id);
        clients_now.store(clients.len(), Ordering::Release);
        let message = match rx.recv_timeout(Duration::from_millis(20)) {
            Ok(m) => Some(m),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => return,
        };
        if let Some(m) = message {
            // A client whose `connect` returned before the message was published is in the
            // listener's queue by now: take it in first, so it gets this message too.
            accept_pending(&listener, &mut clients, &mut next_id);
            clients_now.store(clients.len(), Ordering::Release);
            match serde_json::to_string(&m) {
                Ok(mut line) => {
                    line.push('\n');
                    clients.retain(|_, c| c.write_all(line.as_bytes()).is_ok());
                }
                Err(e) => tracing::warn!("stream: cannot encode a message: {e}"),
            }
        } else if stop.load(Ordering::Acquire) {
            // Stop only once the queue is empty, so the final `End` reaches every client.
            return;
        }
    }
}

/// Take in every client waiting in the listener's queue.
fn accept_pending(
    listener: &UnixListener,
    clients: &mut HashMap<u64, UnixStream>,
    next_id: &mut u64,
) {
    loop {
        match listener.accept() {
            Ok((s, _)) => {
                // A client that cannot take a line within the timeout is dropped.
                if s.set_nonblocking(false).is_ok()
                    && s.set_write_timeout(Some(CLIENT_WRITE_TIMEOUT)).is_ok()
                {
                    clients.insert(*next_id, s);
                    *next_id += 1;
                }
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => return,
            Err(e) => {
                tracing::warn!("stream: accept failed: {e}");
                return;
            }
        }
    }
}

/// How long a [`StreamClient`] waits for the next line before it reports
/// [`StreamError::Silent`], instead of hanging on a recorder that has stopped.
pub const SILENCE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);

/// Reads a stream: one [`Message`] per line.
pub struct StreamClient {
    path: PathBuf,
    reader: BufReader<UnixStream>,
    line: String,
}

impl StreamClient {
    /// Connect to the stream at `path`. Every message published after this returns reaches the
    /// client (unless it stalls and is dropped): the server takes in waiting clients before it
    /// writes each message.
    pub fn connect(path: &Path) -> Result<StreamClient, StreamError> {
        let socket_err = |error| StreamError::Socket {
            path: path.to_path_buf(),
            error,
        };
        let stream = UnixStream::connect(path).map_err(socket_err)?;
        stream
            .set_read_timeout(Some(SILENCE_TIMEOUT))
            .map_err(socket_err)?;
        Ok(StreamClient {
            path: path.to_path_buf(),
            reader: BufReader::new(stream),
            line: String::new(),
        })
    }

    /// The next message; `None` once the server has closed the stream.
    pub fn next_message(&mut self) -> Option<Result<Message, StreamError>> {
        self.line.clear();
        match self.reader.read_line(&mut self.line) {
            Ok(0) => None,
            Ok(_) => Some(serde_json::from_str(self.line.trim_end()).map_err(StreamError::from)),
            Err(error)
                if matches!(
                    error.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                Some(Err(StreamError::Silent {
                    path: self.path.clone(),
                    waited: SILENCE_TIMEOUT,
                }))
            }
            Err(error) => Some(Err(StreamError::Socket {
                path: self.path.clone(),
                error,
            })),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// No wait for the server thread's accept: `connect` returning is enough.
    #[test]
    fn a_client_gets_the_first_message_published_after_it_connected() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rig").join("record.sock");
        let server = StreamServer::bind(&path).unwrap();
        let publisher = server.publisher();
        for round in 0..20u64 {
            let mut client = StreamClient::connect(&path).unwrap();
            assert!(publisher.publish(Message::Snapshot(Snapshot {
                tick: round,
                ..Snapshot::default()
            })));
            match client.next_message() {
                Some(Ok(Message::Snapshot(s))) => assert_eq!(s.tick, round),
                other => panic!("round {round}: {other:?}"),
            }
        }
        drop(publisher);
        server.shutdown();
    }

    #[test]
    fn messages_are_one_json_line_each_with_a_kind() {
        let m = Message::End {
            summary: "done".into(),
        };
        assert_eq!(
            serde_json::to_string(&m).unwrap(),
            r#"{"kind":"end","summary":"done"}"#
        );
        let s = Message::Snapshot(Snapshot {
            tick: 3,
            wheels: vec![WheelSnapshot {
                n: 1,
                current_a: 0.5,
                raw: 500,
                ..WheelSnapshot::default()
            }],
            ..Snapshot::default()
        });
        let line = serde_json::to_string(&s).unwrap();
        assert!(
            line.starts_with(r#"{"kind":"snapshot","tick":3,"#),
            "{line}"
        );
        assert_eq!(serde_json::from_str::<Message>(&line).unwrap(), s);
        // The optional figures are left out when absent, and read back when present.
        assert!(
            !line.contains("energy_j") && !line.contains("supply_v"),
            "{line}"
        );
        let s = Message::Snapshot(Snapshot {
            tick: 4,
            supply_v: Some(12.0),
            wheels: vec![WheelSnapshot {
                n: 2,
                simulated_a: Some(0.25),
                energy_j: Some(1.5),
                paired_energy_j: Some(PairedEnergy {
                    measured_j: 1.25,
                    simulated_j: 1.0,
                }),
                ..WheelSnapshot::default()
            }],
            ..Snapshot::default()
        });
        let line = serde_json::to_string(&s).unwrap();
        assert_eq!(serde_json::from_str::<Message>(&line).unwrap(), s);
        // A snapshot of an older rig (no figures) still reads.
        let old = r#"{"kind":"snapshot","tick":1,"t_s":0.005,"samples":2,"dropped":0,"missed_ticks":0,"lateness_p99_us":3.0,"wheels":[{"n":1,"current_a":0.5,"raw":7}],"file":"a.mcap"}"#;
        let Message::Snapshot(o) = serde_json::from_str::<Message>(old).unwrap() else {
            panic!("a snapshot");
        };
        assert_eq!((o.supply_v, o.wheels[0].energy_j), (None, None));
    }
}
