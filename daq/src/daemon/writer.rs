//! The recorder's own thread: the tick thread hands it one [`Batch`] per tick through a bounded
//! channel, so file I/O never stalls a tick.
//!
//! The recorder flushes when a write finds its flush interval up. A writer that only wrote when
//! batches came would keep the last samples in memory for as long as the tick thread is stuck
//! (a hung device), so in real time a quiet writer asks the recorder every [`FLUSH_POLL`] whether
//! a flush is due: a kill then still loses at most the flush interval plus one poll.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::error::Error;
use crate::recorder::schema::LinkHealth;
use crate::recorder::{Recorder, Summary};
use crate::sample::{BodyState, Sample};
use crate::scheduler::{Gap, TimingStats};
use crate::timesync::ClockEstimate;

/// Everything one tick produced for the file.
#[derive(Debug, Default)]
pub(super) struct Batch {
    pub tick: u64,
    pub samples: Vec<Sample>,
    pub gap: Option<Gap>,
    pub timing: Option<TimingStats>,
    pub health: Vec<(String, LinkHealth)>,
    pub clock: Vec<(String, ClockEstimate)>,
    /// Events (`kind`, `text`) at this tick: moves, marks, the stop's cause.
    pub events: Vec<(String, String)>,
    /// The commander's model at this tick (`/model/pose`, `/model/twist`).
    pub body: Option<BodyState>,
    /// The closing statistics after the last tick: written into the file being written, never
    /// the reason for a flush or a new file.
    pub closing: bool,
}

/// Batches the writer may lag behind before the tick thread drops them (about 1 s at 5 ms).
const QUEUE: usize = 256;

/// How long the writer waits for a batch (real time) before it asks the recorder whether a flush
/// is due. The recorder offers no "time until the next flush", so this poll bounds how late a
/// quiet flush can be: a tenth of the default 250 ms interval would do, 10 ms costs nothing (the
/// wait only runs out when no batch has come for that long).
pub(super) const FLUSH_POLL: Duration = Duration::from_millis(10);

/// The tick thread's side.
pub(super) struct WriterHandle {
    tx: Option<SyncSender<Batch>>,
    recycle: Receiver<Vec<Sample>>,
    failed: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<Summary, Error>>>,
    /// The file the writer is on (it changes when the recording rotates).
    current: Arc<Mutex<Option<PathBuf>>>,
}

/// What handing a batch over did.
pub(super) enum Handoff {
    /// Queued.
    Queued,
    /// The writer was behind: the batch (with this many samples) was dropped.
    Dropped(usize),
    /// The writer has stopped on an error: stop recording.
    WriterGone,
}

impl WriterHandle {
    pub fn spawn(recorder: Recorder) -> std::io::Result<WriterHandle> {
        let (tx, rx) = mpsc::sync_channel::<Batch>(QUEUE);
        // Emptied sample buffers go back to the tick thread, so a tick allocates nothing.
        let (recycle_tx, recycle) = mpsc::sync_channel::<Vec<Sample>>(QUEUE + 2);
        let failed = Arc::new(AtomicBool::new(false));
        let current = Arc::new(Mutex::new(recorder.current_path().map(Path::to_path_buf)));
        let thread = {
            let failed = failed.clone();
            let current = current.clone();
            std::thread::Builder::new()
                .name("rig-recorder".into())
                .spawn(move || {
                    let r = write_all(recorder, rx, recycle_tx, FLUSH_POLL, &current);
                    if r.is_err() {
                        failed.store(true, Ordering::Release);
                    }
                    r
                })?
        };
        Ok(WriterHandle {
            tx: Some(tx),
            recycle,
            failed,
            thread: Some(thread),
            current,
        })
    }

    /// An empty sample buffer (a recycled one when there is one).
    pub fn buffer(&self) -> Vec<Sample> {
        self.recycle
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(64))
    }

    /// The file being written now.
    pub fn current_file(&self) -> Option<PathBuf> {
        self.current.lock().ok().and_then(|c| c.clone())
    }

    pub fn has_failed(&self) -> bool {
        self.failed.load(Ordering::Acquire)
    }

    pub fn send(&self, batch: Batch) -> Handoff {
        let Some(tx) = &self.tx else {
            return Handoff::WriterGone;
        };
        match tx.try_send(batch) {
            Ok(()) => Handoff::Queued,
            Err(TrySendError::Full(b)) => Handoff::Dropped(b.samples.len()),
            Err(TrySendError::Disconnected(_)) => Handoff::WriterGone,
        }
    }

    /// Close the channel, let the writer drain it and finish the file.
    pub fn finish(mut self) -> Result<Summary, Error> {
        self.tx = None;
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) | None => Err(Error::Io {
                path: "recorder thread".into(),
                source: std::io::Error::other("the recorder thread panicked"),
            }),
        }
    }
}

/// Write every batch until the channel closes, then finish the file. A wait for a batch that
/// runs out after `poll` asks the recorder to flush if its interval is up, so a hung device
/// cannot keep the last samples off the disk.
fn write_all(
    mut rec: Recorder,
    rx: Receiver<Batch>,
    recycle: SyncSender<Vec<Sample>>,
    poll: Duration,
    current: &Mutex<Option<PathBuf>>,
) -> Result<Summary, Error> {
    // Tell the tick thread when a rotation moved the writer to a new file.
    let note_file = |rec: &Recorder| {
        if let Ok(mut c) = current.lock() {
            if c.as_deref() != rec.current_path() {
                *c = rec.current_path().map(Path::to_path_buf);
            }
        }
    };
    loop {
        let mut batch = match rx.recv_timeout(poll) {
            Ok(batch) => batch,
            Err(RecvTimeoutError::Timeout) => {
                rec.flush_if_due()?;
                note_file(&rec);
                continue;
            }
            Err(RecvTimeoutError::Disconnected) => break,
        };
        write_batch(&mut rec, &batch)?;
        note_file(&rec);
        batch.samples.clear();
        let _ = recycle.try_send(batch.samples);
    }
    rec.finish()
}

/// One batch into the recorder. A flush (and the next file, when its time is up) that is due is
/// taken before the tick's first message: all of a tick's messages share its clock time, so none
/// is flushed (or rotated) apart from the others and a tick never straddles two files (a size
/// limit can still cut one).
pub(super) fn write_batch(rec: &mut Recorder, batch: &Batch) -> Result<(), Error> {
    if !batch.closing {
        rec.flush_if_due()?;
    }
    if let Some(gap) = &batch.gap {
        rec.write_gap(gap)?;
    }
    for s in &batch.samples {
        rec.write(s)?;
    }
    if let Some(body) = &batch.body {
        rec.write_body(body)?;
    }
    if let Some(stats) = &batch.timing {
        rec.write_timing(batch.tick, stats)?;
    }
    for (module, health) in &batch.health {
        rec.write_health(module, batch.tick, health)?;
    }
    for (module, clock) in &batch.clock {
        rec.write_clock(module, batch.tick, clock)?;
    }
    for (kind, text) in &batch.events {
        rec.write_event(batch.tick, kind, text)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reader;
    use crate::recorder::RecorderOptions;
    use crate::sample::{Quantity, Topic, Unit};
    use rig_clock::Clock;
    use std::path::Path;

    /// The samples a SIGKILL now would leave: recovered from a copy of the file as it is on disk.
    fn salvaged(path: &Path, dir: &Path, name: &str) -> Vec<Sample> {
        let copy = dir.join(format!("{name}.mcap"));
        std::fs::copy(path, &copy).unwrap();
        let out = dir.join(format!("{name}.recovered.mcap"));
        let samples = match crate::recover::recover(&copy, Some(&out)) {
            Ok(_) => reader::read(&out).unwrap().samples,
            // Not even the header is on disk yet.
            Err(_) => Vec::new(),
        };
        let _ = std::fs::remove_file(&copy);
        let _ = std::fs::remove_file(&out);
        samples
    }

    #[test]
    fn a_quiet_writer_flushes_when_the_interval_is_up_without_another_batch() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let clock = Clock::virtual_clock();
        let interval = RecorderOptions::default().flush_interval;
        let rec = Recorder::create(&path, &clock, RecorderOptions::default()).unwrap();
        // Not lossless: the real-time writer, here timed by a clock the test moves.
        let handle = WriterHandle::spawn(rec).unwrap();
        let mut samples = handle.buffer();
        for tick in 0..3u64 {
            samples.push(Sample {
                topic: Topic::new(1, Quantity::Current),
                tick,
                host_time: clock.now(),
                device_time_us: None,
                sequence: None,
                raw: 1000 + tick as i32,
                value: 0.5,
                unit: Unit::Ampere,
            });
        }
        assert!(matches!(
            handle.send(Batch {
                tick: 2,
                samples,
                ..Batch::default()
            }),
            Handoff::Queued
        ));
        // The emptied buffer comes back once the batch is written.
        handle
            .recycle
            .recv_timeout(Duration::from_secs(10))
            .unwrap();
        // Written but not flushed: on the rig's clock the interval is not up.
        assert!(salvaged(&path, dir.path(), "before").is_empty());

        // The tick thread goes quiet (a hung device) while the interval runs out.
        clock.advance(interval);
        let mut on_disk = Vec::new();
        for _ in 0..2000 {
            on_disk = salvaged(&path, dir.path(), "after");
            if !on_disk.is_empty() {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let raws: Vec<(u64, i32)> = on_disk.iter().map(|s| (s.tick, s.raw)).collect();
        assert_eq!(raws, vec![(0, 1000), (1, 1001), (2, 1002)]);
        assert!(!handle.has_failed());
        let summary = handle.finish().unwrap();
        assert_eq!(summary.files[0].samples, 3);
    }
}
