//! rosbag2 files: reading MCAP and sqlite3 bags, writing MCAP bags, and the
//! `metadata.yaml` model they share.
//!
//! - [`Bag::open`] takes a bag directory (with its `metadata.yaml`) or a single `.mcap` /
//!   `.db3` file and yields [`BagMessage`]s (topic, type, receive stamp, raw CDR) in
//!   log-time order across all of the bag's files.
//! - [`BagWriter`] writes a Jazzy-style MCAP bag: `ros2` profile, `ros2msg` schemas, `cdr`
//!   messages, and a version 9 `metadata.yaml` that is refreshed at every chunk boundary,
//!   so a writer that dies leaves a bag readable up to its last complete chunk.
//! - [`decode`] turns raw CDR of the types this crate defines into printable values.
//!
//! Every error names the file at fault and, where it has one, the byte offset (MCAP),
//! row (sqlite3) or line (YAML).

pub mod decode;
mod error;
mod mcap_file;
mod message;
pub mod metadata;
pub mod qos;
mod reader;
mod sqlite_file;
mod writer;

pub use error::BagError;
pub use message::{BagMessage, TopicInfo};
pub use metadata::{BagMetadata, FileInfo, TopicMetadata, TopicWithCount};
pub use qos::QosProfile;
pub use reader::{Bag, BagMessages, OnError, ReadOptions, StorageKind};
pub use writer::{BagWriter, Compression, TopicId, WriterOptions};
