//! SIGINT and SIGTERM as a stop flag: the tick loop checks it once per tick and finishes cleanly.
//! SIGXFSZ ignored, so a file-size limit ends a recording like a full disk instead of killing it.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// The reason a recording was asked to stop, shared between the signal thread and the tick loop.
#[derive(Clone, Debug, Default)]
pub struct StopFlag {
    stop: Arc<AtomicBool>,
    signal: Arc<AtomicI32>,
}

impl StopFlag {
    /// A flag nobody has raised.
    pub fn new() -> Self {
        Self::default()
    }

    /// Ask the recording to stop.
    pub fn raise(&self) {
        self.stop.store(true, Ordering::Release);
    }

    /// True once asked to stop.
    pub fn is_raised(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }

    /// The flag itself, for a loop that polls a plain `&AtomicBool` (the mock devices' servers).
    pub fn as_atomic(&self) -> &AtomicBool {
        &self.stop
    }

    /// The signal number that raised it, if a signal did.
    pub fn signal(&self) -> Option<i32> {
        match self.signal.load(Ordering::Acquire) {
            0 => None,
            s => Some(s),
        }
    }

    fn raise_by(&self, signal: i32) {
        self.signal.store(signal, Ordering::Release);
        self.raise();
    }
}

/// Turns SIGINT and SIGTERM into [`StopFlag::raise`] until dropped. While it lives the signals no
/// longer kill the process: the tick loop must check the flag.
pub struct SignalGuard {
    done: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<JoinHandle<()>>,
}

impl SignalGuard {
    /// Install the handlers; returns once they are in place, so a signal sent right after this
    /// returns is never lost.
    pub fn install(flag: StopFlag) -> std::io::Result<SignalGuard> {
        let (done_tx, done_rx) = tokio::sync::oneshot::channel::<()>();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<std::io::Result<()>>();
        let thread = std::thread::Builder::new()
            .name("rig-signals".into())
            .spawn(move || {
                let rt = match tokio::runtime::Builder::new_current_thread()
                    .enable_io()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                rt.block_on(async move {
                    use tokio::signal::unix::{signal, SignalKind};
                    let (mut int, mut term) = match (
                        signal(SignalKind::interrupt()),
                        signal(SignalKind::terminate()),
                    ) {
                        (Ok(i), Ok(t)) => (i, t),
                        (Err(e), _) | (_, Err(e)) => {
                            let _ = ready_tx.send(Err(e));
                            return;
                        }
                    };
                    let _ = ready_tx.send(Ok(()));
                    let mut done = done_rx;
                    loop {
                        tokio::select! {
                            _ = int.recv() => {
                                tracing::info!("SIGINT: stopping cleanly");
                                flag.raise_by(libc::SIGINT);
                            }
                            _ = term.recv() => {
                                tracing::info!("SIGTERM: stopping cleanly");
                                flag.raise_by(libc::SIGTERM);
                            }
                            _ = &mut done => return,
                        }
                    }
                });
            })?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(SignalGuard {
                done: Some(done_tx),
                thread: Some(thread),
            }),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(std::io::Error::other("the signal thread ended early")),
        }
    }
}

impl Drop for SignalGuard {
    fn drop(&mut self) {
        if let Some(done) = self.done.take() {
            let _ = done.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Ignore SIGXFSZ for the whole process.
///
/// Under a file-size limit (`ulimit -f`, RLIMIT_FSIZE) the kernel sends SIGXFSZ to a process that
/// writes past it, and its default action kills the process, leaving an unfinished file. Ignored,
/// the write fails with EFBIG instead, which the recorder treats like a full disk: it cuts the
/// file back to its last complete chunk, finishes it, and the recording ends with a clear error.
pub fn ignore_file_size_signal() -> std::io::Result<()> {
    // SAFETY: signal(2) with SIG_IGN installs no handler code; it only sets the disposition.
    let previous = unsafe { libc::signal(libc::SIGXFSZ, libc::SIG_IGN) };
    if previous == libc::SIG_ERR {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}
