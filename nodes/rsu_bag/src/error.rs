//! The one error type of the crate.

use std::path::PathBuf;

/// Everything that can go wrong reading or writing a bag. Every variant names the file it concerns.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// An operating-system I/O error on `path`.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file holds no records at all: zero bytes, or nothing but the MCAP magic.
    #[error("{path} is an empty file: {reason}")]
    EmptyFile {
        /// The storage file.
        path: PathBuf,
        /// What the file holds (e.g. `0 bytes`).
        reason: String,
    },
    /// The file ends in the middle of a record: every message before `offset_bytes` was yielded.
    #[error("{path} is truncated: it ends inside a record at byte {offset_bytes}")]
    Truncated {
        /// The storage file.
        path: PathBuf,
        /// Where the file ends (the number of bytes that could be read).
        offset_bytes: u64,
    },
    /// The MCAP data is damaged (bad CRC, malformed record, unknown compression...).
    #[error("{path} is corrupt near byte {offset_bytes}: {source}")]
    CorruptMcap {
        /// The storage file.
        path: PathBuf,
        /// The number of bytes read from the file when the damage was found.
        offset_bytes: u64,
        /// What the MCAP parser reported.
        #[source]
        source: mcap::McapError,
    },
    /// A message refers to a channel that no earlier record declared.
    #[error("{path}: message at byte {offset_bytes} refers to unknown channel {channel_id}")]
    UnknownChannel {
        /// The storage file.
        path: PathBuf,
        /// The number of bytes read from the file at that point.
        offset_bytes: u64,
        /// The channel id the message carries.
        channel_id: u16,
    },
    /// An SQLite error while reading a .db3 file (a truncated or damaged database reports here).
    #[error("SQLite error on {path}: {source}")]
    Sqlite {
        /// The .db3 file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: rusqlite::Error,
    },
    /// The .db3 file lacks the rosbag2 tables or columns.
    #[error("{path} is not a rosbag2 SQLite bag: {reason}")]
    NotARosbag2Db {
        /// The .db3 file.
        path: PathBuf,
        /// What is missing.
        reason: String,
    },
    /// metadata.yaml could not be parsed.
    #[error("cannot parse {path}: {source}")]
    MetadataYaml {
        /// The metadata.yaml file.
        path: PathBuf,
        /// The YAML error.
        #[source]
        source: serde_norway::Error,
    },
    /// metadata.yaml parses but describes something this crate does not read.
    #[error("unsupported bag {path}: {reason}")]
    Unsupported {
        /// The bag directory or file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The path is neither a bag directory, an .mcap file nor a .db3 file.
    #[error("{path} is not a rosbag2 bag (no metadata.yaml, no MCAP or SQLite magic)")]
    UnknownStorage {
        /// The path given.
        path: PathBuf,
    },
    /// An MCAP write error.
    #[error("MCAP write error on {path}: {source}")]
    McapWrite {
        /// The file being written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: mcap::McapError,
    },
    /// The writer's output directory exists and is not empty.
    #[error("bag output directory {path} already exists and is not empty")]
    OutputExists {
        /// The directory.
        path: PathBuf,
    },
    /// A topic was added twice with different types, or written before being added.
    #[error("topic {topic}: {reason}")]
    Topic {
        /// The topic name.
        topic: String,
        /// What was wrong.
        reason: String,
    },
    /// A message is shorter than the 4-byte CDR encapsulation header or has an unknown one.
    #[error("bad CDR encapsulation header: {reason}")]
    Cdr {
        /// What was wrong.
        reason: String,
    },
}

/// Result alias of the crate.
pub type BagResult<T> = Result<T, BagError>;

impl BagError {
    /// An I/O error on `path`.
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    /// An SQLite error on `path`.
    pub(crate) fn sqlite(path: impl Into<PathBuf>, source: rusqlite::Error) -> Self {
        Self::Sqlite {
            path: path.into(),
            source,
        }
    }
}
