//! `sensor_msgs/CompressedImage` <-> RGB: the `compressed` transport of ROS's
//! image_transport, JPEG or PNG.
//!
//! `format` is read as image_transport writes it: `jpeg` or `png`, or the long form
//! `"ENCODING; jpeg compressed ENCODING"` (e.g. `"rgb8; jpeg compressed bgr8"`). The bytes are
//! a standard JPEG or PNG file either way (OpenCV's encoder takes BGR and writes standard
//! colour order), so decoding gives RGB whatever the encodings named. Depth images of the
//! `compressedDepth` transport are refused. Decoding is bounded: a file that claims more
//! than [`MAX_SIDE`] pixels on a side, or more than [`MAX_DECODED_BYTES`], is refused before
//! anything is allocated for it; bad or truncated data is an error, never a panic.

use std::io::Cursor;

use image::{ImageFormat, ImageReader, Limits, RgbImage};

use crate::image::{from_rgb8, ImageError, MAX_SIDE};
use crate::sensor_msgs::{CompressedImage, Image};
use crate::std_msgs::Header;

/// The most memory one decode may allocate (bytes): a 16384 x 16384 RGBA image.
pub const MAX_DECODED_BYTES: u64 = 4 * (MAX_SIDE as u64) * (MAX_SIDE as u64);

/// The file formats of the `compressed` transport.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Jpeg,
    Png,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CompressedError {
    #[error("format: {0:?} is neither jpeg nor png")]
    UnknownFormat(String),
    #[error("format: {0:?} is a compressedDepth image, not a camera image")]
    Depth(String),
    #[error("data: empty")]
    Empty,
    #[error("data: a JPEG without its end marker (cut short?)")]
    Truncated,
    #[error("data: not a readable {format:?} file: {message}")]
    Undecodable { format: Format, message: String },
    #[error(transparent)]
    Image(#[from] ImageError),
}

impl Format {
    /// The file format a `format` field names.
    pub fn parse(format: &str) -> Result<Format, CompressedError> {
        let f = format.to_ascii_lowercase();
        if f.contains("compresseddepth") {
            return Err(CompressedError::Depth(format.to_owned()));
        }
        // The long form names the file format after the `;`: "rgb8; jpeg compressed bgr8".
        let file = f.split_once(';').map_or(f.as_str(), |(_, rest)| rest);
        let names: Vec<&str> = file
            .split(|c: char| !c.is_ascii_alphanumeric())
            .filter(|w| !w.is_empty())
            .collect();
        if names.iter().any(|w| *w == "jpeg" || *w == "jpg") {
            Ok(Format::Jpeg)
        } else if names.contains(&"png") {
            Ok(Format::Png)
        } else {
            Err(CompressedError::UnknownFormat(format.to_owned()))
        }
    }

    fn image_format(self) -> ImageFormat {
        match self {
            Format::Jpeg => ImageFormat::Jpeg,
            Format::Png => ImageFormat::Png,
        }
    }
}

/// Decodes a compressed image to RGB (grey and RGBA files are converted).
pub fn decode_rgb8(msg: &CompressedImage) -> Result<RgbImage, CompressedError> {
    let format = Format::parse(&msg.format)?;
    if msg.data.is_empty() {
        return Err(CompressedError::Empty);
    }
    // JPEG decoders fill a file cut short with grey rather than fail: a JPEG must end with
    // its end-of-image marker (a few bytes of padding after it are allowed).
    if format == Format::Jpeg {
        let tail = &msg.data[msg.data.len().saturating_sub(32)..];
        if !tail.windows(2).any(|w| w == [0xFF, 0xD9]) {
            return Err(CompressedError::Truncated);
        }
    }
    let undecodable = |e: image::ImageError| CompressedError::Undecodable {
        format,
        message: e.to_string(),
    };
    let mut reader = ImageReader::with_format(Cursor::new(&msg.data), format.image_format());
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    limits.max_alloc = Some(MAX_DECODED_BYTES);
    reader.limits(limits);
    let decoded = reader.decode().map_err(undecodable)?;
    let (width, height) = (decoded.width(), decoded.height());
    if width == 0 || height == 0 {
        return Err(ImageError::Empty { width, height }.into());
    }
    Ok(decoded.into_rgb8())
}

/// Decodes a compressed image to an `rgb8` `sensor_msgs/Image` with the same header: what
/// the node's raw camera input takes.
pub fn decode(msg: &CompressedImage) -> Result<Image, CompressedError> {
    let rgb = decode_rgb8(msg)?;
    Ok(from_rgb8(msg.header.clone(), &rgb)?)
}

/// Encodes RGB as a JPEG of `quality` (1-100), `format` "rgb8; jpeg compressed rgb8".
pub fn encode_jpeg(
    header: Header,
    rgb: &RgbImage,
    quality: u8,
) -> Result<CompressedImage, CompressedError> {
    let mut data = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut data, quality.clamp(1, 100))
        .encode_image(rgb)
        .map_err(|e| CompressedError::Undecodable {
            format: Format::Jpeg,
            message: e.to_string(),
        })?;
    Ok(CompressedImage {
        header,
        format: "rgb8; jpeg compressed rgb8".into(),
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| image::Rgb([(x * 4) as u8, (y * 8) as u8, 128]))
    }

    #[test]
    fn formats_as_image_transport_writes_them() {
        for (f, want) in [
            ("jpeg", Format::Jpeg),
            ("JPEG", Format::Jpeg),
            ("rgb8; jpeg compressed bgr8", Format::Jpeg),
            ("bgr8; jpg compressed bgr8", Format::Jpeg),
            ("png", Format::Png),
            ("mono8; png compressed mono8", Format::Png),
        ] {
            assert_eq!(Format::parse(f), Ok(want), "{f}");
        }
        assert!(matches!(
            Format::parse("16UC1; compressedDepth png"),
            Err(CompressedError::Depth(_))
        ));
        assert!(matches!(
            Format::parse("webp"),
            Err(CompressedError::UnknownFormat(_))
        ));
        assert!(matches!(
            Format::parse(""),
            Err(CompressedError::UnknownFormat(_))
        ));
    }

    #[test]
    fn jpeg_round_trip_is_close_and_png_exact() {
        let rgb = gradient(32, 16);
        let msg = encode_jpeg(Header::default(), &rgb, 95).unwrap();
        let back = decode(&msg).unwrap();
        assert_eq!(
            (back.width, back.height, back.encoding.as_str()),
            (32, 16, "rgb8")
        );
        let worst = back
            .data
            .iter()
            .zip(rgb.as_raw())
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap();
        assert!(worst < 24, "JPEG off by {worst}");

        let mut png = Vec::new();
        rgb.write_to(&mut Cursor::new(&mut png), ImageFormat::Png)
            .unwrap();
        let msg = CompressedImage {
            format: "png".into(),
            data: png,
            ..Default::default()
        };
        assert_eq!(decode_rgb8(&msg).unwrap(), rgb);
    }

    #[test]
    fn bad_data_is_an_error_not_a_panic() {
        let rgb = gradient(32, 16);
        let jpeg = encode_jpeg(Header::default(), &rgb, 90).unwrap();
        let mut cases = vec![
            CompressedImage {
                format: "jpeg".into(),
                ..Default::default()
            },
            CompressedImage {
                format: "jpeg".into(),
                data: b"not a jpeg at all".to_vec(),
                ..Default::default()
            },
            // The right bytes under the wrong format.
            CompressedImage {
                format: "png".into(),
                data: jpeg.data.clone(),
                ..Default::default()
            },
        ];
        // Cut short, at every 7th length.
        for n in (0..jpeg.data.len()).step_by(7) {
            cases.push(CompressedImage {
                format: "jpeg".into(),
                data: jpeg.data[..n].to_vec(),
                ..Default::default()
            });
        }
        for (i, c) in cases.iter().enumerate() {
            assert!(
                decode(c).is_err(),
                "case {i} ({} bytes) decoded",
                c.data.len()
            );
        }
        assert_eq!(
            decode(&cases[4]).unwrap_err(),
            CompressedError::Truncated,
            "a JPEG cut short"
        );
    }

    #[test]
    fn a_huge_claimed_size_is_refused_before_allocating() {
        // A PNG header claiming 100000 x 100000 pixels, and nothing after it.
        let mut png = b"\x89PNG\r\n\x1a\n\x00\x00\x00\x0dIHDR".to_vec();
        png.extend_from_slice(&100_000u32.to_be_bytes());
        png.extend_from_slice(&100_000u32.to_be_bytes());
        png.extend_from_slice(&[8, 2, 0, 0, 0]);
        let crc = crc32(&png[12..]);
        png.extend_from_slice(&crc.to_be_bytes());
        let msg = CompressedImage {
            format: "png".into(),
            data: png,
            ..Default::default()
        };
        assert!(decode(&msg).is_err());
    }

    fn crc32(bytes: &[u8]) -> u32 {
        let mut crc = 0xffff_ffffu32;
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 {
                    (crc >> 1) ^ 0xedb8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }
}
