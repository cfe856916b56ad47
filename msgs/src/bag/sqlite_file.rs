//! Reading one sqlite3 storage file (`.db3`, rosbag2's Humble default) through `rusqlite`.
//!
//! The message order (ids and timestamps, 24 bytes a message) is read once, sorted by
//! sqlite; each message's data is then fetched by primary key, so memory stays at the
//! index plus one message whatever the bag's size.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rusqlite::{Connection, OpenFlags};

use super::error::BagError;
use super::message::{BagMessage, TopicInfo, TopicTable};
use super::qos::parse_qos_text;

/// The first 16 bytes of every sqlite3 database.
pub(crate) const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";

/// A topic row of the `topics` table.
pub(crate) struct SqliteTopic {
    pub id: i64,
    pub name: String,
    pub type_name: String,
    pub serialization_format: String,
    pub offered_qos_profiles: String,
    pub type_description_hash: String,
}

pub(crate) fn open_read_only(path: &Path) -> Result<Connection, BagError> {
    let conn = Connection::open_with_flags(
        path,
        OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(|e| BagError::sqlite(path, "open", e))?;
    // rosbag2 writes plain tables. A view under one of their names runs arbitrary SQL on
    // every query (a recursive one never ends), so a file with one is not read.
    let view: Option<String> = conn
        .query_row(
            "SELECT name FROM sqlite_master WHERE type = 'view' \
             AND name IN ('topics', 'messages', 'message_definitions', 'metadata') LIMIT 1",
            [],
            |r| r.get(0),
        )
        .map(Some)
        .or_else(|e| match e {
            rusqlite::Error::QueryReturnedNoRows => Ok(None),
            e => Err(BagError::sqlite(path, "reading the schema", e)),
        })?;
    if let Some(name) = view {
        return Err(BagError::Sqlite {
            path: path.to_owned(),
            context: format!("`{name}` is a view, not a table: not a rosbag2 file"),
            source: rusqlite::Error::InvalidQuery,
        });
    }
    Ok(conn)
}

/// The `topics` table (any schema version: missing columns read as empty).
pub(crate) fn read_topics(conn: &Connection, path: &Path) -> Result<Vec<SqliteTopic>, BagError> {
    let mut stmt = conn
        .prepare("SELECT * FROM topics ORDER BY id")
        .map_err(|e| BagError::sqlite(path, "reading table `topics`", e))?;
    // By index, not `column_names()`: that panics on a column name that is not UTF-8.
    let has = |name: &str| stmt.column_index(name).is_ok();
    let (has_qos, has_hash) = (has("offered_qos_profiles"), has("type_description_hash"));
    let rows = stmt
        .query_map([], |row| {
            Ok(SqliteTopic {
                id: row.get("id")?,
                name: row.get("name")?,
                type_name: row.get("type")?,
                serialization_format: row.get("serialization_format")?,
                offered_qos_profiles: if has_qos {
                    row.get("offered_qos_profiles")?
                } else {
                    String::new()
                },
                type_description_hash: if has_hash {
                    row.get("type_description_hash")?
                } else {
                    String::new()
                },
            })
        })
        .map_err(|e| BagError::sqlite(path, "reading table `topics`", e))?;
    rows.collect::<Result<Vec<_>, _>>()
        .map_err(|e| BagError::sqlite(path, "reading table `topics`", e))
}

/// Message definitions by type name (table `message_definitions`, schema version 4).
pub(crate) fn read_definitions(conn: &Connection) -> HashMap<String, String> {
    let mut out = HashMap::new();
    // Older schemas have no such table: no definitions then.
    if let Ok(mut stmt) =
        conn.prepare("SELECT topic_type, encoded_message_definition FROM message_definitions")
    {
        if let Ok(rows) =
            stmt.query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, String>(1)?)))
        {
            out.extend(rows.flatten());
        }
    }
    out
}

/// Per topic id: (count, first timestamp, last timestamp).
pub(crate) fn read_counts(
    conn: &Connection,
    path: &Path,
) -> Result<HashMap<i64, (u64, i64, i64)>, BagError> {
    let mut stmt = conn
        .prepare("SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages GROUP BY topic_id")
        .map_err(|e| BagError::sqlite(path, "counting table `messages`", e))?;
    let rows = stmt
        .query_map([], |r| {
            Ok((
                r.get::<_, i64>(0)?,
                (r.get::<_, i64>(1)? as u64, r.get(2)?, r.get(3)?),
            ))
        })
        .map_err(|e| BagError::sqlite(path, "counting table `messages`", e))?;
    rows.collect::<Result<HashMap<_, _>, _>>()
        .map_err(|e| BagError::sqlite(path, "counting table `messages`", e))
}

/// Streams the messages of one `.db3` file in timestamp order.
pub(crate) struct SqliteFileReader {
    path: PathBuf,
    conn: Connection,
    /// (message id, topic id, timestamp) in timestamp order.
    order: Vec<(i64, i64, i64)>,
    position: usize,
    topics: HashMap<i64, Arc<TopicInfo>>,
    failed: bool,
}

impl SqliteFileReader {
    pub(crate) fn open(
        path: &Path,
        table: TopicTable,
        wanted: Option<HashSet<String>>,
        time_range: (u64, u64),
    ) -> Result<Self, BagError> {
        let conn = open_read_only(path)?;
        let definitions = read_definitions(&conn);
        let mut topics = HashMap::new();
        for row in read_topics(&conn, path)? {
            if wanted.as_ref().is_some_and(|w| !w.contains(&row.name)) {
                continue;
            }
            let qos = parse_qos_text(&row.offered_qos_profiles).map_err(|m| BagError::Topic {
                path: path.to_owned(),
                topic: row.name.clone(),
                message: format!("row {} of table `topics`: {m}", row.id),
            })?;
            let definition = definitions.get(&row.type_name).cloned();
            let info = table.resolve(
                &row.name,
                &row.type_name,
                &row.serialization_format,
                qos,
                definition,
            );
            topics.insert(row.id, info);
        }
        let lo = i64::try_from(time_range.0).unwrap_or(i64::MAX);
        let hi = i64::try_from(time_range.1).unwrap_or(i64::MAX);
        let mut stmt = conn
            .prepare(
                "SELECT id, topic_id, timestamp FROM messages \
                 WHERE timestamp >= ?1 AND timestamp <= ?2 ORDER BY timestamp, id",
            )
            .map_err(|e| BagError::sqlite(path, "reading table `messages`", e))?;
        let rows = stmt
            .query_map([lo, hi], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, i64>(2)?,
                ))
            })
            .map_err(|e| BagError::sqlite(path, "reading table `messages`", e))?;
        let mut order = Vec::new();
        for row in rows {
            let row = row.map_err(|e| BagError::sqlite(path, "reading table `messages`", e))?;
            if topics.contains_key(&row.1) {
                order.push(row);
            } else if wanted.is_none() {
                return Err(BagError::Sqlite {
                    path: path.to_owned(),
                    context: format!(
                        "message id {} names topic id {} that table `topics` lacks",
                        row.0, row.1
                    ),
                    source: rusqlite::Error::QueryReturnedNoRows,
                });
            }
        }
        drop(stmt);
        Ok(SqliteFileReader {
            path: path.to_owned(),
            conn,
            order,
            position: 0,
            topics,
            failed: false,
        })
    }

    fn fetch(&self, id: i64) -> Result<Vec<u8>, rusqlite::Error> {
        let mut stmt = self
            .conn
            .prepare_cached("SELECT data FROM messages WHERE id = ?1")?;
        stmt.query_row([id], |r| r.get::<_, Vec<u8>>(0))
    }
}

impl Iterator for SqliteFileReader {
    type Item = Result<BagMessage, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let &(id, topic_id, timestamp) = self.order.get(self.position)?;
        self.position += 1;
        let data = match self.fetch(id) {
            Ok(d) => d,
            Err(e) => {
                self.failed = true;
                return Some(Err(BagError::sqlite(
                    &self.path,
                    format!(
                        "message id {id} (timestamp {timestamp}, row {} in time order)",
                        self.position
                    ),
                    e,
                )));
            }
        };
        let Ok(log_time_ns) = u64::try_from(timestamp) else {
            self.failed = true;
            return Some(Err(BagError::Sqlite {
                path: self.path.clone(),
                context: format!("message id {id} has a negative timestamp {timestamp}"),
                source: rusqlite::Error::InvalidQuery,
            }));
        };
        let topic = self.topics.get(&topic_id)?.clone();
        Some(Ok(BagMessage {
            topic,
            log_time_ns,
            publish_time_ns: log_time_ns,
            data,
        }))
    }
}
