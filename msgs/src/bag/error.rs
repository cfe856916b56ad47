//! The one error type of the bag module: every variant names the file at fault and,
//! where the format has one, the position in it.

use std::path::PathBuf;

/// What went wrong reading or writing a bag, with the file and position at fault.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a rosbag2 bag (expected a directory with metadata.yaml, or a .mcap or .db3 file)")]
    NotABag { path: PathBuf },
    #[error("{path}: {message}")]
    Metadata { path: PathBuf, message: String },
    #[error("{path}: listed in {listed_in} but missing")]
    MissingFile { path: PathBuf, listed_in: PathBuf },
    #[error("{path}: storage `{storage}` is not supported (mcap and sqlite3 are)")]
    UnsupportedStorage { path: PathBuf, storage: String },
    #[error("{path}: {what} is not supported")]
    Unsupported { path: PathBuf, what: String },
    #[error("{path}: at byte {offset}: {message}")]
    Mcap {
        path: PathBuf,
        offset: u64,
        message: String,
    },
    #[error(
        "{path}: truncated at byte {offset} of {file_len}: {message}; \
         {messages_read} messages before it were read"
    )]
    Truncated {
        path: PathBuf,
        offset: u64,
        file_len: u64,
        messages_read: u64,
        message: String,
    },
    #[error("{path}: sqlite3: {context}: {source}")]
    Sqlite {
        path: PathBuf,
        context: String,
        #[source]
        source: rusqlite::Error,
    },
    #[error("{path}: topic `{topic}`: {message}")]
    Topic {
        path: PathBuf,
        topic: String,
        message: String,
    },
    #[error("{path}: {message}")]
    Write { path: PathBuf, message: String },
}

impl BagError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        BagError::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn sqlite(
        path: impl Into<PathBuf>,
        context: impl Into<String>,
        source: rusqlite::Error,
    ) -> Self {
        BagError::Sqlite {
            path: path.into(),
            context: context.into(),
            source,
        }
    }

    /// True when the error is a file cut short (by an interrupted writer or a copy), as
    /// opposed to one that is unreadable from the start.
    pub fn is_truncation(&self) -> bool {
        matches!(self, BagError::Truncated { .. })
    }
}
