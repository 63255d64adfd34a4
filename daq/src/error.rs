//! The one error type of `rig-daq`.
//!
//! Variants carry the numbers and paths that explain them. The daemon side of the crate adds its
//! own variants here.

use std::io;
use std::path::PathBuf;

/// Everything that can go wrong in `rig-daq`.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An I/O error on a file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        source: io::Error,
    },
    /// The disk (or the file-size limit) is full: the recording stopped. The file was cut back to
    /// its last complete chunk and, when `finished` is true, closed with a data-end record and
    /// footer so every reader opens it. The message names the limit (disk, file-size limit or
    /// quota) but not the OS error's text: that is the [`source`](std::error::Error::source),
    /// which error chains print after it.
    #[error(
        "{path}: {} after {written_bytes} bytes; recording stopped, the file keeps its first \
         {kept_bytes} bytes ({kept_messages} messages) and is {}",
        no_room(source),
        if *finished { "finished and readable" } else { "unfinished: run `rig recover` on it" }
    )]
    DiskFull {
        /// The file being written.
        path: PathBuf,
        /// Bytes the recorder had handed to the file when the write failed.
        written_bytes: u64,
        /// Bytes kept: the end of the last complete chunk (plus the closing records if finished).
        kept_bytes: u64,
        /// Messages in the kept part.
        kept_messages: u64,
        /// True when the kept part was closed into a valid MCAP file.
        finished: bool,
        /// The operating system's error (ENOSPC, EFBIG or EDQUOT).
        source: io::Error,
    },
    /// The `mcap` crate refused a write or a read.
    #[error("{path}: MCAP: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The crate's error.
        source: mcap::McapError,
    },
    /// A write after the recorder stopped on an earlier error.
    #[error("{path}: the recorder stopped on an earlier error and writes nothing more")]
    RecorderStopped {
        /// The file that was being written.
        path: PathBuf,
    },
    /// A tick period of zero.
    #[error("the tick period must be longer than zero")]
    ZeroPeriod,
    /// The lateness histogram could not be made (hdrhistogram's reason).
    #[error("lateness histogram: {0}")]
    Histogram(String),
    /// A wheel index beyond what the recorder's topic table holds.
    #[error("wheel {wheel} is out of range (at most {max})")]
    WheelOutOfRange {
        /// The wheel index given.
        wheel: u16,
        /// The largest wheel index accepted.
        max: u16,
    },
    /// A file that does not start like an MCAP file.
    #[error("{path}: not an MCAP file (first bytes {first_bytes:02x?})")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// Its first bytes, at most eight.
        first_bytes: Vec<u8>,
    },
    /// A file of 0 bytes.
    #[error("{path}: empty file (0 bytes), nothing to read or salvage")]
    EmptyFile {
        /// The file.
        path: PathBuf,
    },
    /// A file shorter than the 8-byte MCAP magic.
    #[error("{path}: {len} bytes, too short to be MCAP (the magic alone is 8)")]
    TooShort {
        /// The file.
        path: PathBuf,
        /// Its length in bytes.
        len: u64,
    },
    /// A file that starts with the MCAP magic but holds no complete record after its header.
    #[error(
        "{path}: MCAP header only ({len} bytes, no complete record after it), nothing to \
         salvage"
    )]
    HeaderOnly {
        /// The file.
        path: PathBuf,
        /// Its length in bytes.
        len: u64,
    },
    /// A message that does not decode with its channel's schema.
    #[error("{path}: message {sequence} on {topic}: {reason}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// The message's topic.
        topic: String,
        /// The message's sequence number.
        sequence: u32,
        /// What was wrong.
        reason: String,
    },
}

/// `Result` with the daq [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub(crate) fn io(path: impl Into<PathBuf>, source: io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn mcap(path: impl Into<PathBuf>, source: mcap::McapError) -> Self {
        Error::Mcap {
            path: path.into(),
            source,
        }
    }
}

/// Which limit a "no more room" error hit, in words.
fn no_room(err: &io::Error) -> &'static str {
    match err.raw_os_error() {
        Some(libc::EFBIG) => "file-size limit (RLIMIT_FSIZE, ulimit -f) reached",
        Some(libc::EDQUOT) => "disk quota exceeded",
        _ => "disk full",
    }
}

/// True for the errors that mean "no more room": ENOSPC, EFBIG (RLIMIT_FSIZE), EDQUOT.
pub(crate) fn is_disk_full(err: &io::Error) -> bool {
    matches!(
        err.raw_os_error(),
        Some(libc::ENOSPC) | Some(libc::EFBIG) | Some(libc::EDQUOT)
    ) || err.kind() == io::ErrorKind::StorageFull
}
