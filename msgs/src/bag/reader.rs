//! Opening a bag (directory with `metadata.yaml`, or one `.mcap` / `.db3` file) and
//! streaming its messages in log-time order across all of its files.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs::File;
use std::io::{Read, Seek};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::error::BagError;
use super::mcap_file::{read_up_to, McapFileReader, MCAP_MAGIC};
use super::message::{BagMessage, TopicInfo, TopicTable};
use super::metadata::BagMetadata;
use super::qos::parse_qos_text;
use super::sqlite_file::{self, SqliteFileReader, SQLITE_MAGIC};

/// The storage plugin a bag's files use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StorageKind {
    Mcap,
    Sqlite3,
}

impl StorageKind {
    /// rosbag2's `storage_identifier`.
    pub fn identifier(self) -> &'static str {
        match self {
            StorageKind::Mcap => "mcap",
            StorageKind::Sqlite3 => "sqlite3",
        }
    }
}

/// What to do when a file turns out truncated or corrupt part-way.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OnError {
    /// Yield the error and end the stream.
    #[default]
    Stop,
    /// Keep what was readable, note the error in [`BagMessages::problems`], and go on with
    /// the bag's other files.
    SkipRest,
}

/// Which messages to read.
#[derive(Debug, Clone, Default)]
pub struct ReadOptions {
    /// Only these topics (all when `None`).
    pub topics: Option<Vec<String>>,
    /// Only messages with log time at or after this (ns since the epoch).
    pub start_ns: Option<u64>,
    /// Only messages with log time at or before this.
    pub end_ns: Option<u64>,
    pub on_error: OnError,
}

/// An opened bag: its files, topics and time span. Reading starts with [`Bag::messages`].
#[derive(Debug, Clone)]
pub struct Bag {
    path: PathBuf,
    storage: StorageKind,
    files: Vec<PathBuf>,
    metadata: Option<BagMetadata>,
    topics: Vec<Arc<TopicInfo>>,
    start_ns: u64,
    end_ns: u64,
    message_count: u64,
    warnings: Vec<String>,
}

impl Bag {
    /// Opens a bag directory (reading its metadata.yaml) or a single `.mcap` / `.db3` file.
    ///
    /// A directory without metadata.yaml (a recorder that died before writing it) is read
    /// from the storage files it holds, with a warning in [`Bag::warnings`].
    pub fn open(path: impl AsRef<Path>) -> Result<Bag, BagError> {
        let path = path.as_ref();
        let meta = std::fs::metadata(path).map_err(|e| BagError::io(path, e))?;
        if meta.is_dir() {
            let meta_path = path.join("metadata.yaml");
            if meta_path.exists() {
                Self::open_with_metadata(path, &meta_path)
            } else {
                let files = storage_files_in(path)?;
                if files.is_empty() {
                    return Err(BagError::NotABag {
                        path: path.to_owned(),
                    });
                }
                let storage = sniff(&files[0])?;
                let mut bag = Self::open_files(path, storage, files)?;
                bag.warnings.insert(
                    0,
                    format!(
                        "{}: no metadata.yaml; read the storage files directly",
                        path.display()
                    ),
                );
                Ok(bag)
            }
        } else {
            let storage = sniff(path)?;
            Self::open_files(path, storage, vec![path.to_owned()])
        }
    }

    fn open_with_metadata(dir: &Path, meta_path: &Path) -> Result<Bag, BagError> {
        let metadata = BagMetadata::read(meta_path)?;
        if !metadata.compression_mode.is_empty()
            && !metadata.compression_mode.eq_ignore_ascii_case("none")
        {
            return Err(BagError::Unsupported {
                path: meta_path.to_owned(),
                what: format!(
                    "rosbag2 compression mode `{}` ({}); decompress with `ros2 bag convert` first",
                    metadata.compression_mode, metadata.compression_format
                ),
            });
        }
        let storage = match metadata.storage_identifier.as_str() {
            "mcap" => StorageKind::Mcap,
            "sqlite3" => StorageKind::Sqlite3,
            other => {
                return Err(BagError::UnsupportedStorage {
                    path: meta_path.to_owned(),
                    storage: other.to_owned(),
                })
            }
        };
        let mut files = Vec::new();
        for rel in &metadata.relative_file_paths {
            let file = dir.join(rel);
            if !file.is_file() {
                return Err(BagError::MissingFile {
                    path: file,
                    listed_in: meta_path.to_owned(),
                });
            }
            files.push(file);
        }
        let topics = metadata
            .topics_with_message_count
            .iter()
            .map(|t| {
                Arc::new(TopicInfo {
                    name: t.topic_metadata.name.clone(),
                    type_name: t.topic_metadata.type_name.clone(),
                    serialization_format: t.topic_metadata.serialization_format.clone(),
                    offered_qos_profiles: t.topic_metadata.offered_qos_profiles.clone(),
                    type_description_hash: t.topic_metadata.type_description_hash.clone(),
                    message_count: t.message_count,
                    definition: None,
                })
            })
            .collect();
        let start_ns = metadata.starting_time.nanoseconds_since_epoch;
        Ok(Bag {
            path: dir.to_owned(),
            storage,
            files,
            start_ns,
            end_ns: start_ns + metadata.duration.nanoseconds,
            message_count: metadata.message_count,
            metadata: Some(metadata),
            topics,
            warnings: Vec::new(),
        })
    }

    /// A bag from storage files alone: topics, counts and times from the files.
    fn open_files(path: &Path, storage: StorageKind, files: Vec<PathBuf>) -> Result<Bag, BagError> {
        let mut topics: BTreeMap<String, TopicInfo> = BTreeMap::new();
        let mut span: Option<(u64, u64)> = None;
        let mut warnings = Vec::new();
        let mut widen = |lo: u64, hi: u64| {
            span = Some(match span {
                None => (lo, hi),
                Some((a, b)) => (a.min(lo), b.max(hi)),
            });
        };
        for file in &files {
            match storage {
                StorageKind::Mcap => {
                    if let Some(summary) = mcap_summary(file)? {
                        let counts = summary
                            .stats
                            .as_ref()
                            .map(|s| s.channel_message_counts.clone())
                            .unwrap_or_default();
                        for (id, ch) in &summary.channels {
                            let qos = match ch.metadata.get("offered_qos_profiles") {
                                Some(t) => parse_qos_text(t).map_err(|m| BagError::Topic {
                                    path: file.clone(),
                                    topic: ch.topic.clone(),
                                    message: m,
                                })?,
                                None => Vec::new(),
                            };
                            let entry =
                                topics.entry(ch.topic.clone()).or_insert_with(|| TopicInfo {
                                    name: ch.topic.clone(),
                                    type_name: ch
                                        .schema
                                        .as_ref()
                                        .map(|s| s.name.clone())
                                        .unwrap_or_default(),
                                    serialization_format: ch.message_encoding.clone(),
                                    offered_qos_profiles: qos,
                                    type_description_hash: ch
                                        .metadata
                                        .get("topic_type_hash")
                                        .cloned()
                                        .unwrap_or_default(),
                                    message_count: 0,
                                    definition: ch
                                        .schema
                                        .as_ref()
                                        .map(|s| String::from_utf8_lossy(&s.data).into_owned()),
                                });
                            entry.message_count += counts.get(id).copied().unwrap_or(0);
                        }
                        if let Some(stats) = &summary.stats {
                            if stats.message_count > 0 {
                                widen(stats.message_start_time, stats.message_end_time);
                            }
                        }
                    } else {
                        // No summary (an interrupted writer): count by reading through.
                        let table = TopicTable::default();
                        let mut reader =
                            McapFileReader::open(file, table.clone(), None, (0, u64::MAX))?;
                        let mut counts: HashMap<String, u64> = HashMap::new();
                        for item in reader.by_ref() {
                            match item {
                                Ok(m) => {
                                    *counts.entry(m.topic.name.clone()).or_default() += 1;
                                    widen(m.log_time_ns, m.log_time_ns);
                                }
                                Err(e) => warnings.push(e.to_string()),
                            }
                        }
                        for info in table.all() {
                            let name = &info.name;
                            let entry = topics.entry(name.clone()).or_insert_with(|| TopicInfo {
                                message_count: 0,
                                ..(*info).clone()
                            });
                            entry.message_count += counts.get(name).copied().unwrap_or(0);
                        }
                        warnings.push(format!(
                            "{}: no summary section (the writer did not finish); {} messages readable",
                            file.display(),
                            reader.messages_read()
                        ));
                    }
                }
                StorageKind::Sqlite3 => {
                    let conn = sqlite_file::open_read_only(file)?;
                    let counts = sqlite_file::read_counts(&conn, file)?;
                    let definitions = sqlite_file::read_definitions(&conn);
                    for row in sqlite_file::read_topics(&conn, file)? {
                        let qos = parse_qos_text(&row.offered_qos_profiles).map_err(|m| {
                            BagError::Topic {
                                path: file.clone(),
                                topic: row.name.clone(),
                                message: m,
                            }
                        })?;
                        let (count, lo, hi) = counts.get(&row.id).copied().unwrap_or((0, 0, 0));
                        if count > 0 {
                            widen(lo.max(0) as u64, hi.max(0) as u64);
                        }
                        let entry = topics.entry(row.name.clone()).or_insert_with(|| TopicInfo {
                            name: row.name.clone(),
                            definition: definitions.get(&row.type_name).cloned(),
                            type_name: row.type_name,
                            serialization_format: row.serialization_format,
                            offered_qos_profiles: qos,
                            type_description_hash: row.type_description_hash,
                            message_count: 0,
                        });
                        entry.message_count += count;
                    }
                }
            }
        }
        let (start_ns, end_ns) = span.unwrap_or((0, 0));
        let topics: Vec<Arc<TopicInfo>> = topics.into_values().map(Arc::new).collect();
        Ok(Bag {
            path: path.to_owned(),
            storage,
            files,
            metadata: None,
            message_count: topics.iter().map(|t| t.message_count).sum(),
            topics,
            start_ns,
            end_ns,
            warnings,
        })
    }

    /// What was opened.
    pub fn path(&self) -> &Path {
        &self.path
    }
    pub fn storage(&self) -> StorageKind {
        self.storage
    }
    /// The storage files, in the order the bag lists them.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
    /// metadata.yaml, when the bag has one.
    pub fn metadata(&self) -> Option<&BagMetadata> {
        self.metadata.as_ref()
    }
    pub fn topics(&self) -> &[Arc<TopicInfo>] {
        &self.topics
    }
    pub fn topic(&self, name: &str) -> Option<&Arc<TopicInfo>> {
        self.topics.iter().find(|t| t.name == name)
    }
    /// Log time of the first message, ns since the epoch.
    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }
    /// Log time of the last message.
    pub fn end_ns(&self) -> u64 {
        self.end_ns
    }
    pub fn duration_ns(&self) -> u64 {
        self.end_ns.saturating_sub(self.start_ns)
    }
    pub fn message_count(&self) -> u64 {
        self.message_count
    }
    /// Things found wrong but survivable while opening (missing metadata, truncation).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// Streams the bag's messages in log-time order.
    pub fn messages(&self, options: &ReadOptions) -> Result<BagMessages, BagError> {
        let wanted: Option<HashSet<String>> =
            options.topics.as_ref().map(|t| t.iter().cloned().collect());
        let range = (
            options.start_ns.unwrap_or(0),
            options.end_ns.unwrap_or(u64::MAX),
        );
        let table = TopicTable::from_topics(&self.topics);
        let mut sources: Vec<Source> = Vec::new();
        let mut problems = Vec::new();
        for file in &self.files {
            let opened: Result<
                Box<dyn Iterator<Item = Result<BagMessage, BagError>> + Send>,
                BagError,
            > = match self.storage {
                StorageKind::Mcap => {
                    McapFileReader::open(file, table.clone(), wanted.clone(), range)
                        .map(|r| Box::new(r) as Box<_>)
                }
                StorageKind::Sqlite3 => {
                    SqliteFileReader::open(file, table.clone(), wanted.clone(), range)
                        .map(|r| Box::new(r) as Box<_>)
                }
            };
            match opened {
                Ok(iter) => sources.push(Source { iter, head: None }),
                Err(e) if options.on_error == OnError::SkipRest => problems.push(e),
                Err(e) => return Err(e),
            }
        }
        Ok(BagMessages {
            sources,
            primed: false,
            on_error: options.on_error,
            problems,
            pending_error: None,
            stopped: false,
        })
    }

    /// Reads every message into memory (for small bags and tests).
    pub fn read_all(&self) -> Result<Vec<BagMessage>, BagError> {
        self.messages(&ReadOptions::default())?.collect()
    }
}

struct Source {
    iter: Box<dyn Iterator<Item = Result<BagMessage, BagError>> + Send>,
    head: Option<BagMessage>,
}

/// The bag's messages in log-time order: a merge of its files' streams.
pub struct BagMessages {
    sources: Vec<Source>,
    primed: bool,
    on_error: OnError,
    problems: Vec<BagError>,
    pending_error: Option<BagError>,
    stopped: bool,
}

impl BagMessages {
    /// Errors met and stepped over with [`OnError::SkipRest`] (truncated or corrupt files).
    pub fn problems(&self) -> &[BagError] {
        &self.problems
    }

    /// Pulls the next message of source `i` into its head; an error is returned to yield
    /// (Stop) or noted (SkipRest).
    fn refill(&mut self, i: usize) -> Option<BagError> {
        match self.sources[i].iter.next() {
            Some(Ok(m)) => {
                self.sources[i].head = Some(m);
                None
            }
            Some(Err(e)) => {
                self.sources[i].head = None;
                self.sources[i].iter = Box::new(std::iter::empty());
                if self.on_error == OnError::SkipRest {
                    self.problems.push(e);
                    None
                } else {
                    Some(e)
                }
            }
            None => None,
        }
    }
}

impl Iterator for BagMessages {
    type Item = Result<BagMessage, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.stopped {
            return None;
        }
        if let Some(e) = self.pending_error.take() {
            self.stopped = true;
            return Some(Err(e));
        }
        if !self.primed {
            self.primed = true;
            for i in 0..self.sources.len() {
                if let Some(e) = self.refill(i) {
                    self.stopped = true;
                    return Some(Err(e));
                }
            }
        }
        let best = self
            .sources
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.head.as_ref().map(|m| (m.log_time_ns, i)))
            .min()?
            .1;
        let message = self.sources[best].head.take()?;
        // An error in this source comes out after the message already in hand.
        self.pending_error = self.refill(best);
        Some(Ok(message))
    }
}

/// The storage kind of a file, from its first bytes.
fn sniff(path: &Path) -> Result<StorageKind, BagError> {
    let mut file = File::open(path).map_err(|e| BagError::io(path, e))?;
    let mut head = [0u8; 16];
    let n = read_up_to(&mut file, &mut head).map_err(|e| BagError::io(path, e))?;
    if n >= MCAP_MAGIC.len() && &head[..MCAP_MAGIC.len()] == MCAP_MAGIC {
        Ok(StorageKind::Mcap)
    } else if n >= SQLITE_MAGIC.len() && &head[..] == SQLITE_MAGIC {
        Ok(StorageKind::Sqlite3)
    } else {
        Err(BagError::NotABag {
            path: path.to_owned(),
        })
    }
}

/// The `.mcap` and `.db3` files directly in a directory, sorted by name.
fn storage_files_in(dir: &Path) -> Result<Vec<PathBuf>, BagError> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| BagError::io(dir, e))? {
        let entry = entry.map_err(|e| BagError::io(dir, e))?;
        let p = entry.path();
        if p.is_file() && matches!(p.extension().and_then(|e| e.to_str()), Some("mcap" | "db3")) {
            files.push(p);
        }
    }
    files.sort();
    Ok(files)
}

/// The summary section of an MCAP file, `None` when it has none (an unfinished file).
fn mcap_summary(path: &Path) -> Result<Option<mcap::Summary>, BagError> {
    use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    let mut file = File::open(path).map_err(|e| BagError::io(path, e))?;
    let len = file.metadata().map_err(|e| BagError::io(path, e))?.len();
    let mut reader =
        SummaryReader::new_with_options(SummaryReaderOptions::default().with_file_size(len));
    while let Some(event) = reader.next_event() {
        match event {
            Ok(SummaryReadEvent::ReadRequest(n)) => {
                let got = file
                    .read(reader.insert(n))
                    .map_err(|e| BagError::io(path, e))?;
                reader.notify_read(got);
            }
            Ok(SummaryReadEvent::SeekRequest(to)) => {
                let pos = file.seek(to).map_err(|e| BagError::io(path, e))?;
                reader.notify_seeked(pos);
            }
            // A missing or damaged footer just means no summary: read linearly instead.
            Err(_) => return Ok(None),
        }
    }
    Ok(reader.finish())
}
