//! Writing a rosbag2 bag as Jazzy does: one MCAP file (profile `ros2`, `ros2msg` schemas,
//! `cdr` messages, QoS in each channel's metadata) and a version 9 `metadata.yaml`.
//!
//! Chunks are cut by this writer (every `chunk_size` uncompressed bytes, or on
//! [`BagWriter::flush_chunk`]); after each one the file is flushed to the OS and
//! metadata.yaml is rewritten to describe exactly the messages in complete chunks. A
//! process killed mid-write thus leaves a bag whose metadata.yaml matches what the MCAP
//! file holds up to its last complete chunk, and [`super::Bag`] reads it back (reporting
//! the cut).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use super::error::BagError;
use super::metadata::{
    BagMetadata, FileInfo, Nanoseconds, SinceEpoch, TopicMetadata, TopicWithCount, METADATA_VERSION,
};
use super::qos::{qos_to_text, QosProfile};
use crate::ros_message::RosMessage;

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// Jazzy's default MCAP storage preset.
    #[default]
    None,
    Zstd,
    Lz4,
}

/// How to write.
#[derive(Debug, Clone)]
pub struct WriterOptions {
    pub compression: Compression,
    /// Uncompressed bytes after which a chunk is closed (rosbag2's MCAP default is 768 KiB).
    pub chunk_size: u64,
    /// `ros_distro` in metadata.yaml.
    pub ros_distro: String,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            compression: Compression::None,
            chunk_size: 768 * 1024,
            ros_distro: "jazzy".into(),
        }
    }
}

/// A topic added to a [`BagWriter`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TopicId(usize);

struct WriterTopic {
    metadata: TopicMetadata,
    channel_id: u16,
    sequence: u32,
    /// Messages in closed chunks.
    committed: u64,
    /// Messages in the open chunk.
    pending: u64,
    /// Its channel record is in a closed chunk.
    channel_committed: bool,
}

/// Writes a bag directory: `<dir>/<dir name>_0.mcap` and `<dir>/metadata.yaml`.
pub struct BagWriter {
    dir: PathBuf,
    file_name: String,
    mcap: Option<mcap::Writer<BufWriter<File>>>,
    topics: Vec<WriterTopic>,
    options: WriterOptions,
    bytes_in_chunk: u64,
    /// (first, last) log time in closed chunks and in all writes.
    committed_span: Option<(u64, u64)>,
    pending_span: Option<(u64, u64)>,
}

impl BagWriter {
    /// Creates the bag directory (which must not exist yet, as with `ros2 bag record -o`).
    pub fn create(dir: impl AsRef<Path>, options: WriterOptions) -> Result<Self, BagError> {
        let dir = dir.as_ref().to_owned();
        if dir.exists() {
            return Err(BagError::Write {
                path: dir,
                message: "already exists (a bag is written into a new directory)".into(),
            });
        }
        std::fs::create_dir_all(&dir).map_err(|e| BagError::io(&dir, e))?;
        let stem = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .filter(|n| !n.is_empty())
            .unwrap_or_else(|| "bag".into());
        let file_name = format!("{stem}_0.mcap");
        let file_path = dir.join(&file_name);
        let file = File::create(&file_path).map_err(|e| BagError::io(&file_path, e))?;
        let mut write_options = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("scenefilter-msgs/", env!("CARGO_PKG_VERSION")))
            .chunk_size(None)
            .compression(match options.compression {
                Compression::None => None,
                Compression::Zstd => Some(mcap::Compression::Zstd),
                Compression::Lz4 => Some(mcap::Compression::Lz4),
            });
        if options.compression == Compression::Zstd {
            write_options = write_options.compression_threads(0);
        }
        let mcap = write_options
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| mcap_write_error(&file_path, e))?;
        let writer = BagWriter {
            dir,
            file_name,
            mcap: Some(mcap),
            topics: Vec::new(),
            options,
            bytes_in_chunk: 0,
            committed_span: None,
            pending_span: None,
        };
        writer.write_metadata()?;
        Ok(writer)
    }

    fn file_path(&self) -> PathBuf {
        self.dir.join(&self.file_name)
    }

    /// Adds a topic with its type, `ros2msg` definition text and offered QoS profiles.
    pub fn add_topic(
        &mut self,
        name: &str,
        type_name: &str,
        definition: &str,
        qos: &[QosProfile],
    ) -> Result<TopicId, BagError> {
        if self.topics.iter().any(|t| t.metadata.name == name) {
            return Err(BagError::Topic {
                path: self.file_path(),
                topic: name.into(),
                message: "added twice".into(),
            });
        }
        let path = self.file_path();
        let mcap = self.mcap_mut()?;
        let schema_id = mcap
            .add_schema(type_name, "ros2msg", definition.as_bytes())
            .map_err(|e| mcap_write_error(&path, e))?;
        let mut channel_meta = BTreeMap::new();
        channel_meta.insert("offered_qos_profiles".to_owned(), qos_to_text(qos));
        let channel_id = mcap
            .add_channel(schema_id, name, "cdr", &channel_meta)
            .map_err(|e| mcap_write_error(&path, e))?;
        self.topics.push(WriterTopic {
            metadata: TopicMetadata {
                name: name.into(),
                type_name: type_name.into(),
                serialization_format: "cdr".into(),
                offered_qos_profiles: qos.to_vec(),
                type_description_hash: String::new(),
            },
            channel_id,
            sequence: 0,
            committed: 0,
            pending: 0,
            channel_committed: false,
        });
        Ok(TopicId(self.topics.len() - 1))
    }

    /// [`BagWriter::add_topic`] for a message type of this crate.
    pub fn add_topic_for<M: RosMessage>(
        &mut self,
        name: &str,
        qos: &[QosProfile],
    ) -> Result<TopicId, BagError> {
        self.add_topic(name, &M::type_name(), &M::definition(), qos)
    }

    /// Writes a serialised message (CDR with its encapsulation header) received at `log_time_ns`.
    pub fn write_raw(
        &mut self,
        topic: TopicId,
        log_time_ns: u64,
        cdr: &[u8],
    ) -> Result<(), BagError> {
        let path = self.file_path();
        let Some(entry) = self.topics.get_mut(topic.0) else {
            return Err(BagError::Write {
                path,
                message: format!("unknown topic id {}", topic.0),
            });
        };
        let header = mcap::records::MessageHeader {
            channel_id: entry.channel_id,
            sequence: entry.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        entry.sequence = entry.sequence.wrapping_add(1);
        entry.pending += 1;
        self.mcap_mut()?
            .write_to_known_channel(&header, cdr)
            .map_err(|e| mcap_write_error(&path, e))?;
        self.pending_span = Some(match self.pending_span {
            None => (log_time_ns, log_time_ns),
            Some((a, b)) => (a.min(log_time_ns), b.max(log_time_ns)),
        });
        self.bytes_in_chunk += cdr.len() as u64 + 31;
        if self.bytes_in_chunk >= self.options.chunk_size {
            self.flush_chunk()?;
        }
        Ok(())
    }

    /// Serialises `msg` and writes it.
    pub fn write<M: RosMessage>(
        &mut self,
        topic: TopicId,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<(), BagError> {
        let cdr = crate::cdr::to_cdr(msg).map_err(|e| BagError::Write {
            path: self.file_path(),
            message: e.to_string(),
        })?;
        self.write_raw(topic, log_time_ns, &cdr)
    }

    /// Closes the open chunk, flushes the file and rewrites metadata.yaml to match.
    pub fn flush_chunk(&mut self) -> Result<(), BagError> {
        let path = self.file_path();
        self.mcap_mut()?
            .flush()
            .map_err(|e| mcap_write_error(&path, e))?;
        self.commit();
        self.write_metadata()
    }

    fn commit(&mut self) {
        for t in &mut self.topics {
            t.committed += t.pending;
            t.pending = 0;
            t.channel_committed = true;
        }
        if let Some((a, b)) = self.pending_span.take() {
            self.committed_span = Some(match self.committed_span {
                None => (a, b),
                Some((c, d)) => (a.min(c), b.max(d)),
            });
        }
        self.bytes_in_chunk = 0;
    }

    /// Finishes the MCAP file (summary, indexes, footer) and writes the final metadata.yaml.
    pub fn finish(mut self) -> Result<BagMetadata, BagError> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<BagMetadata, BagError> {
        let path = self.file_path();
        let Some(mut mcap) = self.mcap.take() else {
            return Err(BagError::Write {
                path,
                message: "already finished".into(),
            });
        };
        self.commit();
        let metadata = self.metadata();
        // rosbag2 keeps its metadata inside the MCAP file too.
        let mut record = BTreeMap::new();
        record.insert("serialized_metadata".to_owned(), metadata.to_yaml());
        record.insert("ROS_DISTRO".to_owned(), self.options.ros_distro.clone());
        mcap.write_metadata(&mcap::records::Metadata {
            name: "rosbag2".into(),
            metadata: record,
        })
        .map_err(|e| mcap_write_error(&path, e))?;
        mcap.finish().map_err(|e| mcap_write_error(&path, e))?;
        let mut inner = mcap.into_inner();
        std::io::Write::flush(&mut inner).map_err(|e| BagError::io(&path, e))?;
        metadata.write(&self.dir.join("metadata.yaml"))?;
        Ok(metadata)
    }

    fn mcap_mut(&mut self) -> Result<&mut mcap::Writer<BufWriter<File>>, BagError> {
        let path = self.file_path();
        self.mcap.as_mut().ok_or(BagError::Write {
            path,
            message: "already finished".into(),
        })
    }

    /// metadata.yaml describing the closed chunks.
    fn metadata(&self) -> BagMetadata {
        let (start, end) = self.committed_span.unwrap_or((0, 0));
        let topics: Vec<TopicWithCount> = self
            .topics
            .iter()
            .filter(|t| t.channel_committed)
            .map(|t| TopicWithCount {
                topic_metadata: t.metadata.clone(),
                message_count: t.committed,
            })
            .collect();
        let count: u64 = topics.iter().map(|t| t.message_count).sum();
        BagMetadata {
            version: METADATA_VERSION,
            storage_identifier: "mcap".into(),
            duration: Nanoseconds {
                nanoseconds: end - start,
            },
            starting_time: SinceEpoch {
                nanoseconds_since_epoch: start,
            },
            message_count: count,
            topics_with_message_count: topics,
            compression_format: String::new(),
            compression_mode: String::new(),
            relative_file_paths: vec![self.file_name.clone()],
            files: vec![FileInfo {
                path: self.file_name.clone(),
                starting_time: SinceEpoch {
                    nanoseconds_since_epoch: start,
                },
                duration: Nanoseconds {
                    nanoseconds: end - start,
                },
                message_count: count,
            }],
            custom_data: None,
            ros_distro: self.options.ros_distro.clone(),
        }
    }

    fn write_metadata(&self) -> Result<(), BagError> {
        self.metadata().write(&self.dir.join("metadata.yaml"))
    }

    /// The bag directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Leaves the bag as a killed process would: nothing after the last closed chunk is
    /// written, no summary, no final metadata. For tests of the recovery path.
    #[doc(hidden)]
    pub fn abandon(mut self) {
        if let Some(mcap) = self.mcap.take() {
            // Dropping mcap's writer would finish the file; a crash does not.
            std::mem::forget(mcap);
        }
    }
}

impl Drop for BagWriter {
    /// A writer dropped without [`BagWriter::finish`] (an error or panic elsewhere) still
    /// finishes its file, as rosbag2's recorder does on shutdown.
    fn drop(&mut self) {
        if self.mcap.is_some() {
            let _ = self.finish_inner();
        }
    }
}

fn mcap_write_error(path: &Path, e: mcap::McapError) -> BagError {
    BagError::Write {
        path: path.to_owned(),
        message: format!("MCAP: {e}"),
    }
}
