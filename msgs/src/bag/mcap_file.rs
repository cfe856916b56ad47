//! Reading one MCAP storage file of a rosbag2 bag, record by record, with the byte offset
//! of every record known so errors can name it.
//!
//! Records are framed by `mcap`'s sans-io linear reader with chunks handed over whole;
//! each chunk is decompressed and CRC-checked by `mcap::read::ChunkReader` and its
//! messages are released only once the whole chunk has been read, so a file cut in the
//! middle of a chunk yields exactly the messages of the complete chunks before the cut.
//!
//! Order: messages are sorted by log time across neighbouring chunks: a buffered message
//! is released once the next chunk starts later than it (each chunk header carries its
//! earliest log time), which puts rosbag2's and rosbags' files (written in receive order,
//! chunks overlapping at most their neighbours) in exact log-time order.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap, HashSet};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{op, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::error::BagError;
use super::message::{BagMessage, TopicInfo, TopicTable};
use super::qos::parse_qos_text;

/// Checks that the records of an uncompressed chunk (opcode, u64 length, body) each fit in
/// what is left of it. `mcap` 0.26 frames chunk records without a length limit, and a
/// length near `u64::MAX` overflowed there and panicked (found by fuzzing).
fn check_chunk_framing(records: &[u8]) -> Result<(), String> {
    let mut at = 0usize;
    while at < records.len() {
        let left = records.len() - at;
        if left < 9 {
            return Err(format!(
                "chunk: {left} stray bytes at chunk offset {at}, shorter than a record header"
            ));
        }
        let len = u64::from_le_bytes(records[at + 1..at + 9].try_into().unwrap());
        if len > (left - 9) as u64 {
            return Err(format!(
                "chunk: record (opcode 0x{:02x}) at chunk offset {at} claims {len} bytes, {} are left",
                records[at],
                left - 9
            ));
        }
        at += 9 + len as usize;
    }
    Ok(())
}

/// The magic at the start of every MCAP file.
pub(crate) const MCAP_MAGIC: &[u8] = mcap::MAGIC;

/// A message waiting in the reorder buffer, ordered by (log time, arrival).
struct Pending {
    log_time: u64,
    arrival: u64,
    message: BagMessage,
}

impl PartialEq for Pending {
    fn eq(&self, other: &Self) -> bool {
        (self.log_time, self.arrival) == (other.log_time, other.arrival)
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Pending {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        (self.log_time, self.arrival).cmp(&(other.log_time, other.arrival))
    }
}

/// Streams the messages of one MCAP file in log-time order.
pub(crate) struct McapFileReader {
    path: PathBuf,
    file: File,
    file_len: u64,
    reader: LinearReader,
    /// Offset of the next record to come out of `reader` (the magic is 8 bytes).
    next_record_offset: u64,
    /// Schema id -> (type name, ros2msg text).
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, Option<Arc<TopicInfo>>>,
    topics: TopicTable,
    wanted: Option<HashSet<String>>,
    time_range: (u64, u64),
    pending: BinaryHeap<Reverse<Pending>>,
    /// Messages with log time up to this may leave the buffer.
    watermark: u64,
    arrivals: u64,
    messages_read: u64,
    finished_reading: bool,
    deferred_error: Option<BagError>,
}

impl McapFileReader {
    pub(crate) fn open(
        path: &Path,
        topics: TopicTable,
        wanted: Option<HashSet<String>>,
        time_range: (u64, u64),
    ) -> Result<Self, BagError> {
        let mut file = File::open(path).map_err(|e| BagError::io(path, e))?;
        let file_len = file.metadata().map_err(|e| BagError::io(path, e))?.len();
        let mut magic = [0u8; 8];
        let got = read_up_to(&mut file, &mut magic).map_err(|e| BagError::io(path, e))?;
        if got < MCAP_MAGIC.len() || magic != MCAP_MAGIC {
            return Err(BagError::Mcap {
                path: path.to_owned(),
                offset: 0,
                message: "does not start with the MCAP magic".into(),
            });
        }
        let reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_skip_start_magic(true)
                .with_emit_chunks(true)
                // A corrupt length must not make us allocate the moon: no record is longer
                // than the file (the reader zero-fills a buffer of the length it is told).
                .with_record_length_limit(
                    usize::try_from(file_len.min(1 << 32)).unwrap_or(1 << 32),
                ),
        );
        Ok(McapFileReader {
            path: path.to_owned(),
            file,
            file_len,
            reader,
            next_record_offset: MCAP_MAGIC.len() as u64,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            topics,
            wanted,
            time_range,
            pending: BinaryHeap::new(),
            watermark: 0,
            arrivals: 0,
            messages_read: 0,
            finished_reading: false,
            deferred_error: None,
        })
    }

    /// How many messages have come out of complete records so far.
    pub(crate) fn messages_read(&self) -> u64 {
        self.messages_read
    }

    fn mcap_error(&self, offset: u64, err: impl std::fmt::Display) -> BagError {
        BagError::Mcap {
            path: self.path.clone(),
            offset,
            message: err.to_string(),
        }
    }

    fn truncated(&self, message: impl Into<String>) -> BagError {
        BagError::Truncated {
            path: self.path.clone(),
            offset: self.next_record_offset,
            file_len: self.file_len,
            messages_read: self.messages_read + self.pending.len() as u64,
            message: message.into(),
        }
    }

    /// Reads the next record; false when the data section ended (or failed: the error
    /// is deferred until the buffered messages are out).
    fn read_record(&mut self) -> bool {
        loop {
            let event = match self.reader.next_event() {
                None => {
                    // The linear reader ends after the footer and end magic.
                    return false;
                }
                Some(Ok(event)) => event,
                Some(Err(err)) => {
                    let error = match err {
                        mcap::McapError::UnexpectedEof => {
                            self.truncated("the file ends in the middle of a record")
                        }
                        // A writer that died mid-chunk leaves the chunk's length unwritten
                        // (all ones) or pointing past the end of the file.
                        mcap::McapError::RecordTooLarge { len, .. }
                            if self
                                .next_record_offset
                                .saturating_add(9)
                                .saturating_add(len)
                                > self.file_len =>
                        {
                            self.truncated(if len == u64::MAX {
                                "a chunk was never finished".to_owned()
                            } else {
                                format!("a record of {len} bytes runs past the end of the file")
                            })
                        }
                        other => self.mcap_error(self.next_record_offset, other),
                    };
                    self.deferred_error = Some(error);
                    return false;
                }
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let buf = self.reader.insert(need);
                    match read_up_to(&mut self.file, buf) {
                        Ok(n) => self.reader.notify_read(n),
                        Err(e) => {
                            self.deferred_error = Some(BagError::io(&self.path, e));
                            return false;
                        }
                    }
                }
                LinearReadEvent::Record { data, opcode } => {
                    let offset = self.next_record_offset;
                    let len = data.len() as u64;
                    let record = match mcap::parse_record(opcode, data) {
                        Ok(r) => r.into_owned(),
                        Err(e) => {
                            self.deferred_error = Some(self.mcap_error(offset, e));
                            return false;
                        }
                    };
                    self.next_record_offset = offset + 1 + 8 + len;
                    if opcode == op::DATA_END || opcode == op::FOOTER {
                        return false;
                    }
                    if let Err(e) = self.take_record(record, offset) {
                        self.deferred_error = Some(e);
                        return false;
                    }
                    return true;
                }
            }
        }
    }

    fn take_record(&mut self, record: Record<'static>, offset: u64) -> Result<(), BagError> {
        match record {
            Record::Chunk { header, data } => {
                // Everything buffered that starts before this chunk can go.
                self.watermark = self.watermark.max(header.message_start_time);
                let mut messages = Vec::new();
                if header.compression.is_empty() {
                    check_chunk_framing(&data).map_err(|e| self.mcap_error(offset, e))?;
                }
                let inner = mcap::read::ChunkReader::new(header, &data)
                    .map_err(|e| self.mcap_error(offset, format!("chunk: {e}")))?;
                for item in inner {
                    let rec = item.map_err(|e| self.mcap_error(offset, format!("chunk: {e}")))?;
                    match rec {
                        Record::Message { header, data } => messages.push((header, data)),
                        other => self.take_definition(other, offset)?,
                    }
                }
                // Only a complete, CRC-checked chunk releases its messages.
                for (header, data) in messages {
                    self.push_message(header, data.into_owned(), offset)?;
                }
            }
            Record::Message { header, data } => {
                self.watermark = self.watermark.max(header.log_time);
                self.push_message(header, data.into_owned(), offset)?;
            }
            other => self.take_definition(other, offset)?,
        }
        Ok(())
    }

    fn take_definition(&mut self, record: Record<'_>, offset: u64) -> Result<(), BagError> {
        match record {
            Record::Schema { header, data } => {
                let text = String::from_utf8_lossy(&data).into_owned();
                self.schemas.insert(header.id, (header.name, text));
            }
            Record::Channel(channel) => {
                if self.channels.contains_key(&channel.id) {
                    return Ok(());
                }
                let wanted = self
                    .wanted
                    .as_ref()
                    .is_none_or(|w| w.contains(&channel.topic));
                let info = if wanted {
                    let qos = match channel.metadata.get("offered_qos_profiles") {
                        Some(text) => parse_qos_text(text).map_err(|m| BagError::Topic {
                            path: self.path.clone(),
                            topic: channel.topic.clone(),
                            message: format!("channel record at byte {offset}: {m}"),
                        })?,
                        None => Vec::new(),
                    };
                    let schema = self.schemas.get(&channel.schema_id);
                    let definition = schema.map(|(_, text)| text.clone());
                    let type_name = self
                        .topics
                        .type_of(&channel.topic)
                        .or_else(|| schema.map(|(name, _)| name.clone()))
                        .unwrap_or_default();
                    Some(self.topics.resolve(
                        &channel.topic,
                        &type_name,
                        &channel.message_encoding,
                        qos,
                        definition,
                    ))
                } else {
                    None
                };
                self.channels.insert(channel.id, info);
            }
            _ => {}
        }
        Ok(())
    }

    fn push_message(
        &mut self,
        header: mcap::records::MessageHeader,
        data: Vec<u8>,
        offset: u64,
    ) -> Result<(), BagError> {
        let topic = match self.channels.get(&header.channel_id) {
            Some(Some(info)) => info.clone(),
            Some(None) => return Ok(()),
            None => {
                return Err(self.mcap_error(
                    offset,
                    format!(
                        "message on channel {} that was never defined",
                        header.channel_id
                    ),
                ))
            }
        };
        if header.log_time < self.time_range.0 || header.log_time > self.time_range.1 {
            return Ok(());
        }
        self.arrivals += 1;
        self.pending.push(Reverse(Pending {
            log_time: header.log_time,
            arrival: self.arrivals,
            message: BagMessage {
                topic,
                log_time_ns: header.log_time,
                publish_time_ns: header.publish_time,
                data,
            },
        }));
        Ok(())
    }
}

impl Iterator for McapFileReader {
    type Item = Result<BagMessage, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(Reverse(top)) = self.pending.peek() {
                if self.finished_reading || top.log_time <= self.watermark {
                    let Reverse(p) = self.pending.pop()?;
                    self.messages_read += 1;
                    return Some(Ok(p.message));
                }
            }
            if self.finished_reading {
                return self.deferred_error.take().map(Err);
            }
            if !self.read_record() {
                self.finished_reading = true;
            }
        }
    }
}

/// Reads as many bytes as are there, up to `buf.len()` (fewer only at end of file).
pub(crate) fn read_up_to(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        match file.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}
