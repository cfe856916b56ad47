//! The rosbag2 `metadata.yaml` model (read: versions 4 to 9; written: version 9, as
//! Jazzy writes it).

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::error::BagError;
use super::qos::{self, QosProfile};

/// The newest metadata version, the one Jazzy writes.
pub const METADATA_VERSION: u32 = 9;

/// `metadata.yaml`'s top level: everything sits under one key.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: BagMetadata,
}

/// A nanosecond duration, as `{nanoseconds: N}`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Nanoseconds {
    pub nanoseconds: u64,
}

/// A point in time, as `{nanoseconds_since_epoch: N}`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SinceEpoch {
    pub nanoseconds_since_epoch: u64,
}

/// The bag as a whole.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BagMetadata {
    pub version: u32,
    pub storage_identifier: String,
    pub duration: Nanoseconds,
    pub starting_time: SinceEpoch,
    pub message_count: u64,
    pub topics_with_message_count: Vec<TopicWithCount>,
    #[serde(default)]
    pub compression_format: String,
    #[serde(default)]
    pub compression_mode: String,
    pub relative_file_paths: Vec<String>,
    #[serde(default)]
    pub files: Vec<FileInfo>,
    #[serde(default)]
    pub custom_data: Option<BTreeMap<String, String>>,
    #[serde(default)]
    pub ros_distro: String,
}

/// One topic and how many messages it has.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TopicWithCount {
    pub topic_metadata: TopicMetadata,
    pub message_count: u64,
}

/// A topic as rosbag2 records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TopicMetadata {
    pub name: String,
    #[serde(rename = "type")]
    pub type_name: String,
    pub serialization_format: String,
    #[serde(default, with = "qos::list_or_text")]
    pub offered_qos_profiles: Vec<QosProfile>,
    #[serde(default)]
    pub type_description_hash: String,
}

/// One storage file of the bag (metadata version 5 and later).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FileInfo {
    pub path: String,
    pub starting_time: SinceEpoch,
    pub duration: Nanoseconds,
    pub message_count: u64,
}

impl BagMetadata {
    /// Parses metadata.yaml text; `path` names the file in errors (with line and column).
    pub fn from_yaml(text: &str, path: &Path) -> Result<Self, BagError> {
        let file: MetadataFile = serde_yaml::from_str(text).map_err(|e| BagError::Metadata {
            path: path.to_owned(),
            message: match e.location() {
                Some(loc) => format!("line {}, column {}: {e}", loc.line(), loc.column()),
                None => e.to_string(),
            },
        })?;
        let meta = file.rosbag2_bagfile_information;
        if !(1..=METADATA_VERSION).contains(&meta.version) {
            return Err(BagError::Metadata {
                path: path.to_owned(),
                message: format!(
                    "metadata version {} is not one this reader knows (1 to {METADATA_VERSION})",
                    meta.version
                ),
            });
        }
        Ok(meta)
    }

    /// Reads and parses a metadata.yaml file.
    pub fn read(path: &Path) -> Result<Self, BagError> {
        let text = std::fs::read_to_string(path).map_err(|e| BagError::io(path, e))?;
        Self::from_yaml(&text, path)
    }

    /// The YAML text, as rosbag2 writes it (everything under `rosbag2_bagfile_information`).
    pub fn to_yaml(&self) -> String {
        let file = MetadataFile {
            rosbag2_bagfile_information: self.clone(),
        };
        // Plain structs of strings and integers always serialise.
        serde_yaml::to_string(&file).unwrap_or_default()
    }

    /// Writes metadata.yaml atomically (a temporary file renamed over the old one), so a
    /// reader never sees half of it.
    pub fn write(&self, path: &Path) -> Result<(), BagError> {
        let tmp = path.with_extension("yaml.tmp");
        std::fs::write(&tmp, self.to_yaml()).map_err(|e| BagError::io(&tmp, e))?;
        std::fs::rename(&tmp, path).map_err(|e| BagError::io(path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn garbage_names_line_and_column() {
        let err = BagMetadata::from_yaml(
            "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: [oops\n",
            Path::new("/x/metadata.yaml"),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("/x/metadata.yaml"), "{err}");
        assert!(err.contains("line"), "{err}");
    }

    #[test]
    fn reads_v8_string_qos() {
        let text = "rosbag2_bagfile_information:\n  version: 8\n  storage_identifier: sqlite3\n  duration: {nanoseconds: 5}\n  starting_time: {nanoseconds_since_epoch: 7}\n  message_count: 1\n  topics_with_message_count:\n    - message_count: 1\n      topic_metadata:\n        name: /a\n        type: std_msgs/msg/String\n        serialization_format: cdr\n        offered_qos_profiles: \"- history: 3\\n  depth: 0\\n  reliability: 1\\n  durability: 2\\n  deadline:\\n    sec: 2147483647\\n    nsec: 4294967295\\n  lifespan:\\n    sec: 2147483647\\n    nsec: 4294967295\\n  liveliness: 1\\n  liveliness_lease_duration:\\n    sec: 2147483647\\n    nsec: 4294967295\\n  avoid_ros_namespace_conventions: false\"\n  relative_file_paths: [a.db3]\n";
        let meta = BagMetadata::from_yaml(text, Path::new("m.yaml")).unwrap();
        let qos = &meta.topics_with_message_count[0]
            .topic_metadata
            .offered_qos_profiles;
        assert_eq!(qos.len(), 1);
        assert_eq!(qos[0].reliability, super::super::qos::Reliability::Reliable);
        let again = BagMetadata::from_yaml(&meta.to_yaml(), Path::new("m.yaml")).unwrap();
        assert_eq!(again, meta);
    }
}
