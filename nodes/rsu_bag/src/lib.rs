//! rosbag2 I/O for rsu-autolabel.
//!
//! - [`BagReader`] streams messages out of a rosbag2 bag: a bag directory (with `metadata.yaml`, one or
//!   several storage files) or a single `.mcap` (profile `ros2`, CDR) or `.db3` file (SQLite, the
//!   Humble schema 3 and the Jazzy schema 4 layouts). Memory does not grow with the bag: MCAP is read
//!   record by record through a small buffer (at most one chunk is decompressed at a time), SQLite in
//!   keyset-paginated batches.
//! - [`BagWriter`] writes a rosbag2 MCAP bag directory (`NAME_0.mcap` + `metadata.yaml`) with the
//!   message definitions embedded as `ros2msg` schemas.
//!
//! Messages are raw CDR bytes as rosbag2 stores them, including the 4-byte encapsulation header;
//! [`cdr_payload`] checks and strips that header for callers that decode.

mod damage;
mod error;
mod mcap_read;
mod mcap_records;
mod metadata;
mod reader;
mod sqlite_read;
mod writer;

pub use damage::{Damage, DamageKind, DamageReport};
pub use error::{BagError, BagResult};
pub use metadata::{BagMetadata, qos_profiles_yaml};
pub use reader::{BagReader, Messages};
pub use writer::{BagWriter, ChunkCompression, WriterOptions};

use std::collections::BTreeSet;

/// The storage format of one bag file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum StorageKind {
    /// MCAP (`storage_identifier: mcap`).
    Mcap,
    /// SQLite 3 (`storage_identifier: sqlite3`).
    Sqlite3,
}

impl StorageKind {
    /// The rosbag2 `storage_identifier` of this storage.
    pub fn identifier(self) -> &'static str {
        match self {
            Self::Mcap => "mcap",
            Self::Sqlite3 => "sqlite3",
        }
    }
}

/// One topic of a bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Topic name, e.g. `/ouster/points`.
    pub name: String,
    /// ROS type name, e.g. `sensor_msgs/msg/PointCloud2`.
    pub type_name: String,
    /// Serialization format, `cdr` for every ROS 2 bag.
    pub serialization_format: String,
    /// Number of messages on the topic in the bag (for a damaged file without a summary: in its
    /// readable prefix).
    pub message_count: u64,
    /// The offered QoS profiles as the bag stores them (YAML text; empty when the bag has none).
    pub offered_qos_profiles: String,
    /// RIHS01 type hash where the bag records one (Jazzy), else `None`.
    pub type_description_hash: Option<String>,
    /// The message definition the bag embeds (MCAP schema or Jazzy `message_definitions`), if any.
    pub message_definition: Option<MessageDefinition>,
}

/// A message definition embedded in a bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MessageDefinition {
    /// `ros2msg` or `ros2idl`.
    pub encoding: String,
    /// The definition text (the .msg with its dependencies, separated by `=====` lines).
    pub text: String,
}

/// Which messages [`BagReader::messages`] yields.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadFilter {
    /// Only these topics; `None` means every topic.
    pub topics: Option<BTreeSet<String>>,
    /// Only messages with `log_time_ns >= start_ns` (inclusive).
    pub start_ns: Option<i64>,
    /// Only messages with `log_time_ns < end_ns` (exclusive).
    pub end_ns: Option<i64>,
}

impl ReadFilter {
    /// Every message of the bag.
    pub fn all() -> Self {
        Self::default()
    }

    /// Whether a message on `topic` logged at `log_time_ns` passes the filter.
    pub fn accepts(&self, topic: &str, log_time_ns: i64) -> bool {
        self.accepts_time(log_time_ns) && self.accepts_topic(topic)
    }

    /// Whether the topic passes the filter.
    pub fn accepts_topic(&self, topic: &str) -> bool {
        self.topics.as_ref().is_none_or(|t| t.contains(topic))
    }

    /// Whether the log time passes the filter.
    pub fn accepts_time(&self, log_time_ns: i64) -> bool {
        self.start_ns.is_none_or(|s| log_time_ns >= s)
            && self.end_ns.is_none_or(|e| log_time_ns < e)
    }
}

/// One message read from a bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagMessage {
    /// Topic name.
    pub topic: String,
    /// ROS type name of the topic.
    pub type_name: String,
    /// Receive (log) time in nanoseconds since the epoch, as rosbag2 stores it.
    pub log_time_ns: i64,
    /// Publish time in nanoseconds where the storage records one (MCAP), else `None`.
    pub publish_time_ns: Option<i64>,
    /// The serialized message: CDR with its 4-byte encapsulation header, exactly as stored.
    pub data: Vec<u8>,
}

/// Byte order of a CDR payload, from its encapsulation header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CdrEndianness {
    /// Little endian (`00 01`, the only one ROS 2 on x86/ARM writes in practice).
    Little,
    /// Big endian (`00 00`).
    Big,
}

/// Checks the 4-byte CDR encapsulation header of a rosbag2 message and returns the byte order and
/// the payload after the header (plain CDR `00 00`/`00 01` or XCDR2 `00 06`/`00 07`... are accepted:
/// byte 1's low bit is the byte order, as in the DDS-XTypes representation identifiers).
pub fn cdr_payload(data: &[u8]) -> BagResult<(CdrEndianness, &[u8])> {
    let Some((header, payload)) = data.split_first_chunk::<4>() else {
        return Err(BagError::Cdr {
            reason: format!("message of {} bytes has no 4-byte header", data.len()),
        });
    };
    if header[0] != 0 || header[1] > 0x0b {
        return Err(BagError::Cdr {
            reason: format!(
                "unknown representation identifier {:02x}{:02x}",
                header[0], header[1]
            ),
        });
    }
    let endianness = if header[1] & 1 == 1 {
        CdrEndianness::Little
    } else {
        CdrEndianness::Big
    };
    Ok((endianness, payload))
}

/// FNV-1a 64-bit hash of bytes: the checksum the fixture sidecars and `read_bag.py` print.
pub fn fnv1a64(data: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in data {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdr_payload_strips_little_endian_header() {
        let (e, p) = cdr_payload(&[0, 1, 0, 0, 7, 0, 0, 0]).expect("valid header");
        assert_eq!(e, CdrEndianness::Little);
        assert_eq!(p, &[7, 0, 0, 0]);
    }

    #[test]
    fn cdr_payload_reports_big_endian() {
        let (e, p) = cdr_payload(&[0, 0, 0, 0]).expect("valid header");
        assert_eq!(e, CdrEndianness::Big);
        assert!(p.is_empty());
    }

    #[test]
    fn cdr_payload_rejects_short_and_unknown_headers() {
        assert!(matches!(cdr_payload(&[0, 1, 0]), Err(BagError::Cdr { .. })));
        assert!(matches!(
            cdr_payload(&[1, 1, 0, 0]),
            Err(BagError::Cdr { .. })
        ));
    }

    #[test]
    fn filter_time_range_is_start_inclusive_end_exclusive() {
        let f = ReadFilter {
            topics: Some(BTreeSet::from(["/a".to_owned()])),
            start_ns: Some(10),
            end_ns: Some(20),
        };
        assert!(f.accepts("/a", 10));
        assert!(f.accepts("/a", 19));
        assert!(!f.accepts("/a", 20));
        assert!(!f.accepts("/a", 9));
        assert!(!f.accepts("/b", 15));
        assert!(ReadFilter::all().accepts("/b", i64::MIN));
    }

    #[test]
    fn fnv1a64_matches_reference_vectors() {
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
    }
}
