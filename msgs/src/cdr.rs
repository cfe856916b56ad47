//! CDR as ROS 2 puts it on the wire and in bags: a 4-byte encapsulation header
//! (representation id and options) followed by the serde-serialised body, exactly as
//! RustDDS (and therefore ros2-client) encodes it through `cdr-encoding`.

use byteorder::{BigEndian, LittleEndian};
use serde::{de::DeserializeOwned, Serialize};

/// Representation identifiers of plain CDR (DDS-XTYPES 7.6.3.1.2).
const CDR_BE: [u8; 2] = [0x00, 0x00];
const CDR_LE: [u8; 2] = [0x00, 0x01];

#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    #[error(
        "{type_name}: CDR sample of {len} bytes is shorter than the 4-byte encapsulation header"
    )]
    TooShort { type_name: String, len: usize },
    #[error("{type_name}: unsupported CDR representation {id:02x?} (only plain CDR, little or big endian)")]
    Representation { type_name: String, id: [u8; 2] },
    #[error("{type_name}: cannot decode CDR body: {source}")]
    Decode {
        type_name: String,
        #[source]
        source: cdr_encoding::Error,
    },
    #[error("{type_name}: {extra} unexpected bytes after the end of the message")]
    TrailingBytes { type_name: String, extra: usize },
    #[error("{type_name}: cannot encode: {source}")]
    Encode {
        type_name: String,
        #[source]
        source: cdr_encoding::Error,
    },
}

/// Serialises a message as little-endian CDR with its encapsulation header.
pub fn to_cdr<T: crate::ros_message::RosMessage>(msg: &T) -> Result<Vec<u8>, CdrError> {
    encode_named(msg, &T::type_name())
}

/// Decodes a CDR sample (with its encapsulation header) as `T`.
///
/// Up to three bytes after the body are accepted: writers may pad a sample to a multiple
/// of four (the options field then says how many), anything longer is an error.
pub fn from_cdr<T: crate::ros_message::RosMessage>(bytes: &[u8]) -> Result<T, CdrError> {
    decode_named(bytes, &T::type_name())
}

/// [`from_cdr`] for any serde type, naming it `type_name` in errors.
pub fn decode_named<T: DeserializeOwned>(bytes: &[u8], type_name: &str) -> Result<T, CdrError> {
    if bytes.len() < 4 {
        return Err(CdrError::TooShort {
            type_name: type_name.to_owned(),
            len: bytes.len(),
        });
    }
    let id = [bytes[0], bytes[1]];
    let body = &bytes[4..];
    let decoded = match id {
        CDR_LE => cdr_encoding::from_bytes::<T, LittleEndian>(body),
        CDR_BE => cdr_encoding::from_bytes::<T, BigEndian>(body),
        _ => {
            return Err(CdrError::Representation {
                type_name: type_name.to_owned(),
                id,
            })
        }
    };
    let (value, used) = decoded.map_err(|source| CdrError::Decode {
        type_name: type_name.to_owned(),
        source,
    })?;
    let extra = body.len() - used.min(body.len());
    if extra > 3 {
        return Err(CdrError::TrailingBytes {
            type_name: type_name.to_owned(),
            extra,
        });
    }
    Ok(value)
}

/// Encodes any serde value as little-endian CDR with its header (for types that are not
/// [`crate::ros_message::RosMessage`], such as wrappers used in tests).
pub fn encode_named<T: Serialize>(msg: &T, type_name: &str) -> Result<Vec<u8>, CdrError> {
    let body = cdr_encoding::to_vec::<T, LittleEndian>(msg).map_err(|source| CdrError::Encode {
        type_name: type_name.to_owned(),
        source,
    })?;
    let mut out = Vec::with_capacity(body.len() + 4);
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&[0, 0]);
    out.extend_from_slice(&body);
    Ok(out)
}
