//! `sensor_msgs/Image` <-> `image` crate buffers, honouring `step` (row padding) and
//! `is_bigendian`, and rejecting images whose size, step or data length do not add up.
//!
//! Optical flow (`32FC2`) is held as an `ImageBuffer<LumaA<f32>>`: channel 0 is u
//! (pixels to the right), channel 1 is v (pixels down).

pub use image::{GrayImage, ImageBuffer, Luma, LumaA, Rgb, RgbImage, Rgba, RgbaImage};

use crate::sensor_msgs::Image;
use crate::std_msgs::Header;

/// The largest width or height accepted: anything bigger is a corrupt or hostile message.
pub const MAX_SIDE: u32 = 16384;

/// 16-bit single channel (`mono16`, `16UC1`).
pub type Mono16Image = ImageBuffer<Luma<u16>, Vec<u16>>;
/// 32-bit float single channel (`32FC1`, e.g. depth in metres).
pub type Float1Image = ImageBuffer<Luma<f32>, Vec<f32>>;
/// 32-bit float two channels (`32FC2`, optical flow u, v in pixels).
pub type FlowImage = ImageBuffer<LumaA<f32>, Vec<f32>>;

/// The REP-118 encodings scenefilter reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Encoding {
    Rgb8,
    Bgr8,
    Rgba8,
    Bgra8,
    Mono8,
    Mono16,
    U16C1,
    F32C1,
    F32C2,
}

impl Encoding {
    pub const ALL: [Encoding; 9] = [
        Encoding::Rgb8,
        Encoding::Bgr8,
        Encoding::Rgba8,
        Encoding::Bgra8,
        Encoding::Mono8,
        Encoding::Mono16,
        Encoding::U16C1,
        Encoding::F32C1,
        Encoding::F32C2,
    ];

    /// The encoding string as it appears in `Image::encoding`.
    pub fn as_str(self) -> &'static str {
        match self {
            Encoding::Rgb8 => "rgb8",
            Encoding::Bgr8 => "bgr8",
            Encoding::Rgba8 => "rgba8",
            Encoding::Bgra8 => "bgra8",
            Encoding::Mono8 => "mono8",
            Encoding::Mono16 => "mono16",
            Encoding::U16C1 => "16UC1",
            Encoding::F32C1 => "32FC1",
            Encoding::F32C2 => "32FC2",
        }
    }

    pub fn parse(s: &str) -> Result<Encoding, ImageError> {
        Encoding::ALL
            .into_iter()
            .find(|e| e.as_str() == s)
            .ok_or_else(|| ImageError::UnknownEncoding(s.to_owned()))
    }

    pub fn channels(self) -> usize {
        match self {
            Encoding::Rgb8 | Encoding::Bgr8 => 3,
            Encoding::Rgba8 | Encoding::Bgra8 => 4,
            Encoding::Mono8 | Encoding::Mono16 | Encoding::U16C1 | Encoding::F32C1 => 1,
            Encoding::F32C2 => 2,
        }
    }

    /// Bytes of one channel value.
    pub fn channel_bytes(self) -> usize {
        match self {
            Encoding::Mono16 | Encoding::U16C1 => 2,
            Encoding::F32C1 | Encoding::F32C2 => 4,
            _ => 1,
        }
    }

    pub fn bytes_per_pixel(self) -> usize {
        self.channels() * self.channel_bytes()
    }
}

impl std::fmt::Display for Encoding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ImageError {
    #[error("encoding: unknown image encoding {0:?}")]
    UnknownEncoding(String),
    #[error("width/height: empty image ({width}x{height})")]
    Empty { width: u32, height: u32 },
    #[error("width/height: {width}x{height} exceeds the limit of {MAX_SIDE} on a side")]
    TooLarge { width: u32, height: u32 },
    #[error(
        "step: {step} bytes per row is below width {width} x {bytes_per_pixel} bytes per pixel"
    )]
    StepTooSmall {
        step: u32,
        width: u32,
        bytes_per_pixel: usize,
    },
    #[error("data: {actual} bytes, but step {step} x height {height} needs {expected}")]
    DataLength {
        actual: usize,
        expected: usize,
        step: u32,
        height: u32,
    },
    #[error("is_bigendian: {0} is neither 0 nor 1")]
    Endianness(u8),
    #[error("encoding: {found} cannot be read as {wanted}")]
    Mismatch {
        found: Encoding,
        wanted: &'static str,
    },
}

/// A decoded image in the buffer type matching its encoding. BGR(A) is swapped to RGB(A).
#[derive(Debug, Clone, PartialEq)]
pub enum DecodedImage {
    Rgb8(RgbImage),
    Rgba8(RgbaImage),
    Mono8(GrayImage),
    Mono16(Mono16Image),
    Float1(Float1Image),
    Flow(FlowImage),
}

/// The checked layout of an image message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    pub encoding: Encoding,
    pub width: u32,
    pub height: u32,
    pub step: usize,
    pub big_endian: bool,
}

impl Layout {
    fn row_bytes(&self) -> usize {
        self.width as usize * self.encoding.bytes_per_pixel()
    }
}

/// Checks encoding, size, step, endianness flag and data length; returns the layout.
pub fn validate(img: &Image) -> Result<Layout, ImageError> {
    let encoding = Encoding::parse(&img.encoding)?;
    check_size(img.width, img.height)?;
    if img.is_bigendian > 1 {
        return Err(ImageError::Endianness(img.is_bigendian));
    }
    let bpp = encoding.bytes_per_pixel();
    if (img.step as usize) < img.width as usize * bpp {
        return Err(ImageError::StepTooSmall {
            step: img.step,
            width: img.width,
            bytes_per_pixel: bpp,
        });
    }
    let expected = img.step as usize * img.height as usize;
    if img.data.len() != expected {
        return Err(ImageError::DataLength {
            actual: img.data.len(),
            expected,
            step: img.step,
            height: img.height,
        });
    }
    Ok(Layout {
        encoding,
        width: img.width,
        height: img.height,
        step: img.step as usize,
        big_endian: img.is_bigendian == 1,
    })
}

fn check_size(width: u32, height: u32) -> Result<(), ImageError> {
    if width == 0 || height == 0 {
        return Err(ImageError::Empty { width, height });
    }
    if width > MAX_SIDE || height > MAX_SIDE {
        return Err(ImageError::TooLarge { width, height });
    }
    Ok(())
}

/// The rows of the image without their padding, concatenated.
fn packed_rows<'a>(img: &'a Image, layout: &Layout) -> impl Iterator<Item = &'a [u8]> + 'a {
    let row = layout.row_bytes();
    img.data.chunks_exact(layout.step).map(move |r| &r[..row])
}

fn packed_bytes(img: &Image, layout: &Layout) -> Vec<u8> {
    let mut out = Vec::with_capacity(layout.row_bytes() * layout.height as usize);
    for r in packed_rows(img, layout) {
        out.extend_from_slice(r);
    }
    out
}

fn swap_rb(data: &mut [u8], channels: usize) {
    for px in data.chunks_exact_mut(channels) {
        px.swap(0, 2);
    }
}

fn packed_u16(img: &Image, layout: &Layout) -> Vec<u16> {
    let mut out = Vec::with_capacity(layout.width as usize * layout.height as usize);
    for r in packed_rows(img, layout) {
        out.extend(r.chunks_exact(2).map(|b| {
            let b = [b[0], b[1]];
            if layout.big_endian {
                u16::from_be_bytes(b)
            } else {
                u16::from_le_bytes(b)
            }
        }));
    }
    out
}

fn packed_f32(img: &Image, layout: &Layout) -> Vec<f32> {
    let n = layout.width as usize * layout.height as usize * layout.encoding.channels();
    let mut out = Vec::with_capacity(n);
    for r in packed_rows(img, layout) {
        out.extend(r.chunks_exact(4).map(|b| {
            let b = [b[0], b[1], b[2], b[3]];
            if layout.big_endian {
                f32::from_be_bytes(b)
            } else {
                f32::from_le_bytes(b)
            }
        }));
    }
    out
}

/// Decodes any supported encoding into its buffer type.
pub fn decode(img: &Image) -> Result<DecodedImage, ImageError> {
    let layout = validate(img)?;
    let (w, h) = (layout.width, layout.height);
    // The buffers below always have exactly w*h*channels values, so from_raw cannot fail.
    let sized = "buffer sized from a validated layout";
    Ok(match layout.encoding {
        Encoding::Rgb8 | Encoding::Bgr8 => {
            let mut data = packed_bytes(img, &layout);
            if layout.encoding == Encoding::Bgr8 {
                swap_rb(&mut data, 3);
            }
            DecodedImage::Rgb8(RgbImage::from_raw(w, h, data).expect(sized))
        }
        Encoding::Rgba8 | Encoding::Bgra8 => {
            let mut data = packed_bytes(img, &layout);
            if layout.encoding == Encoding::Bgra8 {
                swap_rb(&mut data, 4);
            }
            DecodedImage::Rgba8(RgbaImage::from_raw(w, h, data).expect(sized))
        }
        Encoding::Mono8 => {
            DecodedImage::Mono8(GrayImage::from_raw(w, h, packed_bytes(img, &layout)).expect(sized))
        }
        Encoding::Mono16 | Encoding::U16C1 => DecodedImage::Mono16(
            Mono16Image::from_raw(w, h, packed_u16(img, &layout)).expect(sized),
        ),
        Encoding::F32C1 => DecodedImage::Float1(
            Float1Image::from_raw(w, h, packed_f32(img, &layout)).expect(sized),
        ),
        Encoding::F32C2 => {
            DecodedImage::Flow(FlowImage::from_raw(w, h, packed_f32(img, &layout)).expect(sized))
        }
    })
}

/// Decodes a colour or mono8 image as RGB (alpha dropped, grey replicated): what the
/// network takes as input.
pub fn to_rgb8(img: &Image) -> Result<RgbImage, ImageError> {
    match decode(img)? {
        DecodedImage::Rgb8(rgb) => Ok(rgb),
        DecodedImage::Rgba8(rgba) => Ok(image::DynamicImage::ImageRgba8(rgba).into_rgb8()),
        DecodedImage::Mono8(g) => Ok(image::DynamicImage::ImageLuma8(g).into_rgb8()),
        _ => Err(ImageError::Mismatch {
            found: Encoding::parse(&img.encoding)?,
            wanted: "an 8-bit colour image",
        }),
    }
}

/// Decodes a `32FC1` image (depth in metres).
pub fn to_float1(img: &Image) -> Result<Float1Image, ImageError> {
    match decode(img)? {
        DecodedImage::Float1(d) => Ok(d),
        _ => Err(ImageError::Mismatch {
            found: Encoding::parse(&img.encoding)?,
            wanted: "32FC1",
        }),
    }
}

/// Decodes a `32FC2` image (optical flow u, v in pixels).
pub fn to_flow(img: &Image) -> Result<FlowImage, ImageError> {
    match decode(img)? {
        DecodedImage::Flow(f) => Ok(f),
        _ => Err(ImageError::Mismatch {
            found: Encoding::parse(&img.encoding)?,
            wanted: "32FC2",
        }),
    }
}

/// Decodes a `mono8` image (e.g. class ids).
pub fn to_mono8(img: &Image) -> Result<GrayImage, ImageError> {
    match decode(img)? {
        DecodedImage::Mono8(g) => Ok(g),
        _ => Err(ImageError::Mismatch {
            found: Encoding::parse(&img.encoding)?,
            wanted: "mono8",
        }),
    }
}

/// Options for [`encode`]: the encoding to write, rows padded to a multiple of
/// `row_alignment` bytes, multi-byte values in big-endian order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EncodeOptions {
    pub encoding: Encoding,
    pub row_alignment: usize,
    pub big_endian: bool,
}

impl EncodeOptions {
    pub fn new(encoding: Encoding) -> Self {
        Self {
            encoding,
            row_alignment: 1,
            big_endian: false,
        }
    }
}

/// A borrowed buffer to encode; see [`DecodedImage`] for what each variant holds.
#[derive(Debug, Clone, Copy)]
pub enum BufferRef<'a> {
    Rgb8(&'a RgbImage),
    Rgba8(&'a RgbaImage),
    Mono8(&'a GrayImage),
    Mono16(&'a Mono16Image),
    Float1(&'a Float1Image),
    Flow(&'a FlowImage),
}

impl BufferRef<'_> {
    pub fn dimensions(&self) -> (u32, u32) {
        match self {
            BufferRef::Rgb8(b) => b.dimensions(),
            BufferRef::Rgba8(b) => b.dimensions(),
            BufferRef::Mono8(b) => b.dimensions(),
            BufferRef::Mono16(b) => b.dimensions(),
            BufferRef::Float1(b) => b.dimensions(),
            BufferRef::Flow(b) => b.dimensions(),
        }
    }

    fn kind(&self) -> &'static str {
        match self {
            BufferRef::Rgb8(_) => "an RGB buffer (rgb8 or bgr8)",
            BufferRef::Rgba8(_) => "an RGBA buffer (rgba8 or bgra8)",
            BufferRef::Mono8(_) => "a mono8 buffer",
            BufferRef::Mono16(_) => "a 16-bit buffer (mono16 or 16UC1)",
            BufferRef::Float1(_) => "a 32FC1 buffer",
            BufferRef::Flow(_) => "a 32FC2 buffer",
        }
    }
}

/// Encodes a buffer as an `Image` message. The buffer type must fit the encoding:
/// Rgb8 as rgb8/bgr8, Rgba8 as rgba8/bgra8, Mono8 as mono8, Mono16 as mono16/16UC1,
/// Float1 as 32FC1, Flow as 32FC2.
pub fn encode(
    header: Header,
    buf: BufferRef<'_>,
    opts: EncodeOptions,
) -> Result<Image, ImageError> {
    let (w, h) = buf.dimensions();
    check_size(w, h)?;
    let enc = opts.encoding;
    let fits = matches!(
        (buf, enc),
        (BufferRef::Rgb8(_), Encoding::Rgb8 | Encoding::Bgr8)
            | (BufferRef::Rgba8(_), Encoding::Rgba8 | Encoding::Bgra8)
            | (BufferRef::Mono8(_), Encoding::Mono8)
            | (BufferRef::Mono16(_), Encoding::Mono16 | Encoding::U16C1)
            | (BufferRef::Float1(_), Encoding::F32C1)
            | (BufferRef::Flow(_), Encoding::F32C2)
    );
    if !fits {
        return Err(ImageError::Mismatch {
            found: enc,
            wanted: buf.kind(),
        });
    }
    let row = w as usize * enc.bytes_per_pixel();
    let align = opts.row_alignment.max(1);
    let step = row.div_ceil(align) * align;
    let mut packed: Vec<u8> = match buf {
        BufferRef::Rgb8(b) => b.as_raw().clone(),
        BufferRef::Rgba8(b) => b.as_raw().clone(),
        BufferRef::Mono8(b) => b.as_raw().clone(),
        BufferRef::Mono16(b) => b
            .as_raw()
            .iter()
            .flat_map(|v| {
                if opts.big_endian {
                    v.to_be_bytes()
                } else {
                    v.to_le_bytes()
                }
            })
            .collect(),
        BufferRef::Float1(b) => f32_bytes(b.as_raw(), opts.big_endian),
        BufferRef::Flow(b) => f32_bytes(b.as_raw(), opts.big_endian),
    };
    match enc {
        Encoding::Bgr8 => swap_rb(&mut packed, 3),
        Encoding::Bgra8 => swap_rb(&mut packed, 4),
        _ => {}
    }
    let data = if step == row {
        packed
    } else {
        let mut data = vec![0u8; step * h as usize];
        for (dst, src) in data.chunks_exact_mut(step).zip(packed.chunks_exact(row)) {
            dst[..row].copy_from_slice(src);
        }
        data
    };
    Ok(Image {
        header,
        height: h,
        width: w,
        encoding: enc.as_str().to_owned(),
        is_bigendian: u8::from(opts.big_endian && enc.channel_bytes() > 1),
        step: u32::try_from(step).map_err(|_| ImageError::TooLarge {
            width: w,
            height: h,
        })?,
        data,
    })
}

fn f32_bytes(values: &[f32], big_endian: bool) -> Vec<u8> {
    values
        .iter()
        .flat_map(|v| {
            if big_endian {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        })
        .collect()
}

impl DecodedImage {
    pub fn dimensions(&self) -> (u32, u32) {
        self.as_buffer().dimensions()
    }

    pub fn as_buffer(&self) -> BufferRef<'_> {
        match self {
            DecodedImage::Rgb8(b) => BufferRef::Rgb8(b),
            DecodedImage::Rgba8(b) => BufferRef::Rgba8(b),
            DecodedImage::Mono8(b) => BufferRef::Mono8(b),
            DecodedImage::Mono16(b) => BufferRef::Mono16(b),
            DecodedImage::Float1(b) => BufferRef::Float1(b),
            DecodedImage::Flow(b) => BufferRef::Flow(b),
        }
    }
}

/// rgb8 from an RGB buffer, rows unpadded.
pub fn from_rgb8(header: Header, buf: &RgbImage) -> Result<Image, ImageError> {
    encode(
        header,
        BufferRef::Rgb8(buf),
        EncodeOptions::new(Encoding::Rgb8),
    )
}

/// mono8 from a grey buffer (class ids), rows unpadded.
pub fn from_mono8(header: Header, buf: &GrayImage) -> Result<Image, ImageError> {
    encode(
        header,
        BufferRef::Mono8(buf),
        EncodeOptions::new(Encoding::Mono8),
    )
}

/// 32FC1 from a float buffer (depth in metres), little-endian, rows unpadded.
pub fn from_float1(header: Header, buf: &Float1Image) -> Result<Image, ImageError> {
    encode(
        header,
        BufferRef::Float1(buf),
        EncodeOptions::new(Encoding::F32C1),
    )
}

/// 32FC2 from a flow buffer (u, v), little-endian, rows unpadded.
pub fn from_flow(header: Header, buf: &FlowImage) -> Result<Image, ImageError> {
    encode(
        header,
        BufferRef::Flow(buf),
        EncodeOptions::new(Encoding::F32C2),
    )
}
