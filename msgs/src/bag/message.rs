//! The types the bag's readers share: a topic ([`TopicInfo`]), a recorded message
//! ([`BagMessage`]) and the topic table the files of one bag fill in while they are read.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use super::error::BagError;
use super::qos::QosProfile;

/// A topic of the bag.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicInfo {
    /// Topic name, e.g. `/camera/image_raw`.
    pub name: String,
    /// ROS type name, e.g. `sensor_msgs/msg/Image`.
    pub type_name: String,
    /// `cdr` for every bag ROS 2 writes.
    pub serialization_format: String,
    /// The QoS profiles the recorded publishers offered (may be empty).
    pub offered_qos_profiles: Vec<QosProfile>,
    /// `RIHS01_...` where the bag has it, else empty.
    pub type_description_hash: String,
    /// Messages on this topic according to the bag's metadata or summary.
    pub message_count: u64,
    /// The message definition text stored with the bag (MCAP schema), if any.
    pub definition: Option<String>,
}

/// One recorded message.
#[derive(Debug, Clone)]
pub struct BagMessage {
    pub topic: Arc<TopicInfo>,
    /// The receive stamp rosbag2 records (`timestamp` / MCAP log time), ns since the epoch.
    pub log_time_ns: u64,
    /// The publish time where MCAP has one (else equal to the log time).
    pub publish_time_ns: u64,
    /// The serialised message: CDR with its 4-byte encapsulation header.
    pub data: Vec<u8>,
}

impl BagMessage {
    /// Decodes the message as `T` (which must be the topic's type).
    pub fn decode<T: crate::ros_message::RosMessage>(&self) -> Result<T, BagError> {
        if self.topic.type_name != T::type_name() {
            return Err(BagError::Topic {
                path: PathBuf::new(),
                topic: self.topic.name.clone(),
                message: format!("has type {}, not {}", self.topic.type_name, T::type_name()),
            });
        }
        crate::cdr::from_cdr::<T>(&self.data).map_err(|e| BagError::Topic {
            path: PathBuf::new(),
            topic: self.topic.name.clone(),
            message: format!("message at log time {}: {e}", self.log_time_ns),
        })
    }
}

/// The topics known while reading, shared by the bag's files: a topic seen in a file
/// but absent from metadata.yaml is added rather than dropped.
#[derive(Clone, Default)]
pub(crate) struct TopicTable(Arc<Mutex<HashMap<String, Arc<TopicInfo>>>>);

impl TopicTable {
    pub(crate) fn from_topics(topics: &[Arc<TopicInfo>]) -> Self {
        let map = topics.iter().map(|t| (t.name.clone(), t.clone())).collect();
        TopicTable(Arc::new(Mutex::new(map)))
    }

    /// Every topic known so far.
    pub(crate) fn all(&self) -> Vec<Arc<TopicInfo>> {
        let map = self.0.lock().unwrap_or_else(|p| p.into_inner());
        map.values().cloned().collect()
    }

    pub(crate) fn type_of(&self, name: &str) -> Option<String> {
        let map = self.0.lock().unwrap_or_else(|p| p.into_inner());
        map.get(name).map(|t| t.type_name.clone())
    }

    pub(crate) fn resolve(
        &self,
        name: &str,
        type_name: &str,
        serialization_format: &str,
        qos: Vec<QosProfile>,
        definition: Option<String>,
    ) -> Arc<TopicInfo> {
        let mut map = self.0.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(existing) = map.get(name) {
            return existing.clone();
        }
        let info = Arc::new(TopicInfo {
            name: name.to_owned(),
            type_name: type_name.to_owned(),
            serialization_format: serialization_format.to_owned(),
            offered_qos_profiles: qos,
            type_description_hash: String::new(),
            message_count: 0,
            definition,
        });
        map.insert(name.to_owned(), info.clone());
        info
    }
}
