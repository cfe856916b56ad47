//! Publishing pre-serialised CDR through ros2-client, so a bag's messages go out byte for
//! byte, whatever their type, without a decode and re-encode.
//!
//! ros2-client publishes any `M: Serialize` through RustDDS's CDR serializer, which adds
//! the 4-byte encapsulation header itself and aligns every primitive relative to the start
//! of the body. [`RawCdrBody`] serialises the recorded body as a run of `u128` words (each
//! at an offset that is a multiple of 16, so never padded) and then single bytes: the
//! serializer writes exactly the recorded bytes, in one pass with 1/16 of the calls a byte
//! loop would take.

use serde::ser::{Serialize, SerializeTuple, Serializer};

/// The body of a little-endian CDR sample (the bytes after the encapsulation header).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawCdrBody(pub Vec<u8>);

/// Why a recorded sample cannot go out raw.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RawCdrError {
    #[error("sample of {0} bytes is shorter than the 4-byte encapsulation header")]
    TooShort(usize),
    #[error("encapsulation {0:02x?} is not little-endian plain CDR (00 01); RustDDS publishes only that")]
    NotLittleEndian([u8; 2]),
}

impl RawCdrBody {
    /// Takes a recorded sample with its encapsulation header (`00 01 00 00` for
    /// little-endian CDR, as every x86 and ARM ROS 2 system writes).
    pub fn from_sample(sample: &[u8]) -> Result<Self, RawCdrError> {
        if sample.len() < 4 {
            return Err(RawCdrError::TooShort(sample.len()));
        }
        if sample[..2] != [0x00, 0x01] {
            return Err(RawCdrError::NotLittleEndian([sample[0], sample[1]]));
        }
        Ok(RawCdrBody(sample[4..].to_vec()))
    }

    /// As [`RawCdrBody::from_sample`], taking ownership (avoids one copy for big images).
    pub fn from_sample_vec(mut sample: Vec<u8>) -> Result<Self, RawCdrError> {
        if sample.len() < 4 {
            return Err(RawCdrError::TooShort(sample.len()));
        }
        if sample[..2] != [0x00, 0x01] {
            return Err(RawCdrError::NotLittleEndian([sample[0], sample[1]]));
        }
        sample.drain(..4);
        Ok(RawCdrBody(sample))
    }
}

impl Serialize for RawCdrBody {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let words = self.0.chunks_exact(16);
        let tail = words.remainder();
        let mut tuple = serializer.serialize_tuple(self.0.len() / 16 + tail.len())?;
        for word in words {
            // RustDDS's adapter writes little-endian, so LE bytes round-trip unchanged.
            let value = u128::from_le_bytes(word.try_into().unwrap_or([0; 16]));
            tuple.serialize_element(&value)?;
        }
        for byte in tail {
            tuple.serialize_element(byte)?;
        }
        tuple.end()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use byteorder::LittleEndian;
    use scenefilter_msgs::nav_msgs::Odometry;
    use scenefilter_msgs::sensor_msgs::Image;

    /// What RustDDS's CDR adapter does with the body.
    fn as_rustdds_writes<T: Serialize>(value: &T) -> Vec<u8> {
        cdr_encoding::to_vec::<T, LittleEndian>(value).unwrap()
    }

    #[test]
    fn serialises_to_exactly_the_recorded_body() {
        let mut odom = Odometry {
            child_frame_id: "camera_link".into(),
            ..Default::default()
        };
        odom.pose.pose.position.x = 1.5;
        let img = Image {
            encoding: "rgb8".into(),
            width: 7,
            height: 3,
            step: 21,
            data: (0..63).collect(),
            ..Default::default()
        };
        for sample in [
            scenefilter_msgs::to_cdr(&odom).unwrap(),
            scenefilter_msgs::to_cdr(&img).unwrap(),
        ] {
            let raw = RawCdrBody::from_sample(&sample).unwrap();
            assert_eq!(as_rustdds_writes(&raw), sample[4..].to_vec());
            assert_eq!(RawCdrBody::from_sample_vec(sample.clone()).unwrap(), raw);
        }
    }

    #[test]
    fn refuses_big_endian_and_short_samples() {
        assert_eq!(
            RawCdrBody::from_sample(&[0, 0, 0, 0, 1]),
            Err(RawCdrError::NotLittleEndian([0, 0]))
        );
        assert_eq!(
            RawCdrBody::from_sample(&[0, 1]),
            Err(RawCdrError::TooShort(2))
        );
    }
}
