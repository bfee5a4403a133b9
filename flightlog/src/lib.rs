//! The cbl flight-log format: one MCAP file per flight, profile `ros2`, every message CDR-encoded
//! with its `ros2msg` schema embedded (docs/FORMAT.md).
//!
//! * [`messages`]: the message types of every topic and their CDR encoding;
//! * [`FlightWriter`]: chunked, zstd-compressed, indexed files with metadata, a `flush` that
//!   makes everything written so far survive a crash, and a `finish` whose errors are reported;
//! * [`FlightLog`]: reads complete files through their index and cut-short files chunk by
//!   chunk, saying what was recovered and where the file ends;
//! * [`recover`]: rewrites the readable part of a damaged file into a complete one.
//!
//! ```
//! use flightlog::{FlightLog, FlightWriter, messages::*, metadata::FlightMetadata};
//!
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("flight.mcap");
//! let mut writer = FlightWriter::create(&path, &FlightMetadata::default())?;
//! let estimate = CblEstimate {
//!     header: Header::new(1_000, "camera"),
//!     frame_seq: 0,
//!     angle_rad: std::f64::consts::FRAC_PI_2,
//!     distance_evaluated: true,
//!     distance: 0.5,
//! };
//! writer.write(1_000, &estimate)?;
//! writer.finish()?;
//!
//! let log = FlightLog::open(&path)?;
//! assert!(log.integrity().is_complete());
//! let back: Vec<_> = log.read::<CblEstimate>()?.collect::<Result<_, _>>()?;
//! assert_eq!(back[0].message, estimate);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]
// Library code reads untrusted files and frames: no hidden panics (tests may unwrap).
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

use std::path::PathBuf;

pub mod clock;
pub mod foxglove;
mod framing;
pub mod messages;
pub mod metadata;
mod names;
mod part_file;
mod problem;
mod reader;
mod recover;
pub mod schema;
pub mod synthetic;
mod walk;
mod writer;

pub use names::safe_file_name;
pub use part_file::PartFile;
pub use problem::{Problem, ProblemKind};
pub use reader::{
    Attachment, AttachmentInfo, ChannelInfo, Decoded, DecodedMessages, FlightLog, FrameRow,
    Integrity, Messages, RawMessage, Stamped, TopicSummary,
};
pub use recover::{RecoveryReport, recover};
pub use writer::{FlightWriter, FrameNumbered, WriteSummary, WriterOptions};

/// Everything that can go wrong reading or writing a flight log.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The file system said no.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// A directory was given where a file was expected.
    #[error("{}: is a directory, not a flight log", path.display())]
    IsDirectory {
        /// The directory.
        path: PathBuf,
    },
    /// The file has no bytes.
    #[error("{}: empty file (0 bytes), not a flight log", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// The file does not start with the MCAP magic.
    #[error("{}: not an MCAP file (it starts with {found})", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// Its first bytes, printable.
        found: String,
    },
    /// The file is MCAP but nothing in it can be read.
    #[error("{}: {reason}", path.display())]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A message could not be CDR-encoded.
    #[error("cannot encode {type_name}: {reason}")]
    Encode {
        /// Rust type.
        type_name: &'static str,
        /// Encoder's message.
        reason: String,
    },
    /// A message could not be CDR-decoded.
    #[error("cannot decode {type_name}: {reason}")]
    Decode {
        /// Rust type.
        type_name: &'static str,
        /// Decoder's message.
        reason: String,
    },
    /// A problem at a place in a file (corrupt chunk, cut-off record, undecodable message).
    #[error("{}: byte {offset}: {what}", path.display())]
    At {
        /// The file.
        path: PathBuf,
        /// Byte offset of the record concerned.
        offset: u64,
        /// What kind of damage.
        kind: ProblemKind,
        /// What is wrong.
        what: String,
    },
    /// The MCAP library refused an operation while writing.
    #[error("{}: {source}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The library's error.
        source: mcap::McapError,
    },
}

impl Error {
    /// The damage at a place in `path`.
    pub fn at(path: &std::path::Path, problem: Problem) -> Self {
        Error::At {
            path: path.to_path_buf(),
            offset: problem.offset,
            kind: problem.kind,
            what: problem.what,
        }
    }

    /// An error of the MCAP library while writing `path`; an I/O error is reported as the
    /// operating system's (e.g. "File too large"), which the library's message hides.
    pub fn mcap(path: &std::path::Path, source: mcap::McapError) -> Self {
        match source {
            mcap::McapError::Io(source) => Error::Io {
                path: path.to_path_buf(),
                source,
            },
            source => Error::Mcap {
                path: path.to_path_buf(),
                source,
            },
        }
    }

    /// The damage this error reports, when it is damage at a place in a file (reading goes on
    /// after it).
    pub fn problem(&self) -> Option<Problem> {
        match self {
            Error::At {
                offset, kind, what, ..
            } => Some(Problem::new(*offset, *kind, what.clone())),
            _ => None,
        }
    }
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Hex sha256 of a file's bytes, streamed: the identity of models and flights.
pub fn sha256_file(path: &std::path::Path) -> Result<String> {
    use sha2::Digest;
    let io_err = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(io_err)?;
    let mut hasher = sha2::Sha256::new();
    std::io::copy(&mut file, &mut hasher).map_err(io_err)?;
    Ok(hex(&hasher.finalize()))
}

/// Lowercase hex of bytes.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
