//! `metadata.yaml` (`rosbag2_bagfile_information`): reading every version rosbag2 and rosbags write
//! (4..=9) and writing version 5.
//!
//! Why version 5 for output: it is the version ROS 2 Humble writes, so Humble reads it natively; Jazzy
//! (which writes 8/9) reads older versions by design, and `rosbags` reads 1..=9. Version 5 keeps the
//! offered QoS profiles as a YAML string with integer enums, which every reader accepts.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::{BagError, BagResult, StorageKind, TopicInfo};

/// The metadata.yaml version [`BagMetadata::to_yaml`] writes.
pub const WRITTEN_VERSION: u32 = 5;

/// The parsed metadata.yaml of a bag directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagMetadata {
    /// The metadata version (`version:`).
    pub version: u32,
    /// Storage of the bag files.
    pub storage: StorageKind,
    /// Storage files relative to the bag directory, in order.
    pub relative_file_paths: Vec<String>,
    /// Topics with their message counts, in the file's order.
    pub topics: Vec<TopicInfo>,
    /// Total number of messages.
    pub message_count: u64,
    /// Log time of the first message in ns since the epoch.
    pub starting_time_ns: i64,
    /// Last minus first log time in ns.
    pub duration_ns: i64,
}

#[derive(Deserialize)]
struct FileIn {
    rosbag2_bagfile_information: InfoIn,
}

#[derive(Deserialize)]
struct InfoIn {
    version: u32,
    storage_identifier: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
    #[serde(default)]
    topics_with_message_count: Vec<TopicCountIn>,
    #[serde(default)]
    message_count: u64,
    #[serde(default)]
    starting_time: Option<StartingTime>,
    #[serde(default)]
    duration: Option<Duration>,
    #[serde(default)]
    compression_mode: Option<String>,
    #[serde(default)]
    compression_format: Option<String>,
}

#[derive(Deserialize)]
struct TopicCountIn {
    topic_metadata: TopicMetaIn,
    message_count: u64,
}

#[derive(Deserialize)]
struct TopicMetaIn {
    name: String,
    #[serde(rename = "type")]
    type_name: String,
    serialization_format: String,
    #[serde(default)]
    offered_qos_profiles: serde_norway::Value,
    #[serde(default)]
    type_description_hash: Option<String>,
}

#[derive(Serialize, Deserialize)]
struct StartingTime {
    nanoseconds_since_epoch: i64,
}

#[derive(Serialize, Deserialize)]
struct Duration {
    nanoseconds: i64,
}

#[derive(Serialize)]
struct FileOut<'a> {
    rosbag2_bagfile_information: InfoOut<'a>,
}

#[derive(Serialize)]
struct InfoOut<'a> {
    version: u32,
    storage_identifier: &'a str,
    duration: Duration,
    starting_time: StartingTime,
    message_count: u64,
    topics_with_message_count: Vec<TopicCountOut<'a>>,
    compression_format: &'a str,
    compression_mode: &'a str,
    relative_file_paths: &'a [String],
    files: Vec<FileEntryOut<'a>>,
}

#[derive(Serialize)]
struct TopicCountOut<'a> {
    topic_metadata: TopicMetaOut<'a>,
    message_count: u64,
}

#[derive(Serialize)]
struct TopicMetaOut<'a> {
    name: &'a str,
    #[serde(rename = "type")]
    type_name: &'a str,
    serialization_format: &'a str,
    offered_qos_profiles: &'a str,
}

#[derive(Serialize)]
struct FileEntryOut<'a> {
    path: &'a str,
    starting_time: StartingTime,
    duration: Duration,
    message_count: u64,
}

fn qos_text(value: &serde_norway::Value) -> String {
    match value {
        serde_norway::Value::Null => String::new(),
        serde_norway::Value::String(s) => s.clone(),
        // Version 9 stores the profiles as a YAML list; hand them on as YAML text like older versions.
        other => serde_norway::to_string(other)
            .map(|s| s.trim_end().to_owned())
            .unwrap_or_default(),
    }
}

impl BagMetadata {
    /// Reads `DIR/metadata.yaml`.
    pub fn read(bag_dir: &Path) -> BagResult<Self> {
        let path = bag_dir.join("metadata.yaml");
        let text = std::fs::read_to_string(&path).map_err(|e| BagError::io(&path, e))?;
        Self::parse(&text, &path)
    }

    /// Parses metadata.yaml text; `path` is only used in errors.
    pub fn parse(text: &str, path: &Path) -> BagResult<Self> {
        let file: FileIn =
            serde_norway::from_str(text).map_err(|source| BagError::MetadataYaml {
                path: path.to_path_buf(),
                source,
            })?;
        let info = file.rosbag2_bagfile_information;
        let unsupported = |reason: String| BagError::Unsupported {
            path: path.to_path_buf(),
            reason,
        };
        let storage = match info.storage_identifier.as_str() {
            "mcap" => StorageKind::Mcap,
            "sqlite3" => StorageKind::Sqlite3,
            other => return Err(unsupported(format!("storage_identifier {other:?}"))),
        };
        let mode = info.compression_mode.unwrap_or_default();
        if !(mode.is_empty() || mode.eq_ignore_ascii_case("none")) {
            return Err(unsupported(format!(
                "rosbag2 {mode} compression ({}) is not read; decompress the bag with `ros2 bag convert` first",
                info.compression_format.unwrap_or_default()
            )));
        }
        let topics = info
            .topics_with_message_count
            .into_iter()
            .map(|t| TopicInfo {
                offered_qos_profiles: qos_text(&t.topic_metadata.offered_qos_profiles),
                name: t.topic_metadata.name,
                type_name: t.topic_metadata.type_name,
                serialization_format: t.topic_metadata.serialization_format,
                message_count: t.message_count,
                type_description_hash: t
                    .topic_metadata
                    .type_description_hash
                    .filter(|h| !h.is_empty()),
                message_definition: None,
            })
            .collect();
        Ok(Self {
            version: info.version,
            storage,
            relative_file_paths: info.relative_file_paths,
            topics,
            message_count: info.message_count,
            starting_time_ns: info.starting_time.map_or(0, |s| s.nanoseconds_since_epoch),
            duration_ns: info.duration.map_or(0, |d| d.nanoseconds),
        })
    }

    /// The storage files as paths under `bag_dir`.
    pub fn file_paths(&self, bag_dir: &Path) -> Vec<PathBuf> {
        self.relative_file_paths
            .iter()
            .map(|p| bag_dir.join(p))
            .collect()
    }

    /// Serializes as metadata.yaml version [`WRITTEN_VERSION`] (one `files` entry per storage file,
    /// all with the bag's time span and count: the writer produces a single file).
    pub fn to_yaml(&self) -> BagResult<String> {
        let files = self
            .relative_file_paths
            .iter()
            .map(|p| FileEntryOut {
                path: p,
                starting_time: StartingTime {
                    nanoseconds_since_epoch: self.starting_time_ns,
                },
                duration: Duration {
                    nanoseconds: self.duration_ns,
                },
                message_count: self.message_count,
            })
            .collect();
        let out = FileOut {
            rosbag2_bagfile_information: InfoOut {
                version: WRITTEN_VERSION,
                storage_identifier: self.storage.identifier(),
                duration: Duration {
                    nanoseconds: self.duration_ns,
                },
                starting_time: StartingTime {
                    nanoseconds_since_epoch: self.starting_time_ns,
                },
                message_count: self.message_count,
                topics_with_message_count: self
                    .topics
                    .iter()
                    .map(|t| TopicCountOut {
                        topic_metadata: TopicMetaOut {
                            name: &t.name,
                            type_name: &t.type_name,
                            serialization_format: &t.serialization_format,
                            offered_qos_profiles: &t.offered_qos_profiles,
                        },
                        message_count: t.message_count,
                    })
                    .collect(),
                compression_format: "",
                compression_mode: "",
                relative_file_paths: &self.relative_file_paths,
                files,
            },
        };
        serde_norway::to_string(&out).map_err(|source| BagError::MetadataYaml {
            path: PathBuf::from("metadata.yaml"),
            source,
        })
    }
}

/// One offered QoS profile as rosbag2 (Humble..Jazzy, metadata version <= 8) records it: a YAML list
/// with integer enums (history 1 = keep last; reliability 1 = reliable, 2 = best effort; durability
/// 1 = transient local, 2 = volatile; liveliness 1 = automatic) and unspecified (0, 0) durations.
pub fn qos_profiles_yaml(reliable: bool, transient_local: bool, depth: u32) -> String {
    let reliability = if reliable { 1 } else { 2 };
    let durability = if transient_local { 1 } else { 2 };
    format!(
        "- history: 1\n  depth: {depth}\n  reliability: {reliability}\n  durability: {durability}\n  \
         deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n  \
         liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_version_9_qos_list_into_yaml_text() {
        let text = "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n  \
                    relative_file_paths: [a_0.mcap]\n  message_count: 3\n  topics_with_message_count:\n  \
                    - message_count: 3\n    topic_metadata:\n      name: /x\n      type: std_msgs/msg/String\n      \
                    serialization_format: cdr\n      offered_qos_profiles:\n      - history: keep_last\n        depth: 7\n";
        let md = BagMetadata::parse(text, Path::new("m.yaml")).expect("parses");
        assert_eq!(md.storage, StorageKind::Mcap);
        assert_eq!(md.topics[0].message_count, 3);
        assert!(md.topics[0].offered_qos_profiles.contains("depth: 7"));
    }

    #[test]
    fn rejects_file_compression_with_a_clear_reason() {
        let text = "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n  \
                    compression_mode: FILE\n  compression_format: zstd\n";
        let err = BagMetadata::parse(text, Path::new("m.yaml")).expect_err("file compression");
        assert!(err.to_string().contains("FILE compression"), "{err}");
    }

    #[test]
    fn written_yaml_parses_back() {
        let md = BagMetadata {
            version: WRITTEN_VERSION,
            storage: StorageKind::Mcap,
            relative_file_paths: vec!["b_0.mcap".into()],
            topics: vec![TopicInfo {
                name: "/p".into(),
                type_name: "sensor_msgs/msg/PointCloud2".into(),
                serialization_format: "cdr".into(),
                message_count: 4,
                offered_qos_profiles: qos_profiles_yaml(false, false, 10),
                type_description_hash: None,
                message_definition: None,
            }],
            message_count: 4,
            starting_time_ns: 17,
            duration_ns: 300,
        };
        let back = BagMetadata::parse(&md.to_yaml().expect("serializes"), Path::new("m.yaml"))
            .expect("parses");
        assert_eq!(back, md);
    }
}
