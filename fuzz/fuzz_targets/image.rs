//! sensor_msgs/Image to buffer conversion, for each encoding (msgs/src/image.rs).
//!
//! Byte 0 even: the rest is a CDR `sensor_msgs/Image` sample. Byte 0 odd: a structured
//! image: byte 1 picks the encoding (the 9 REP-118 ones scenefilter reads, or a bogus
//! one), bytes 2-3 width, 4-5 height (each 0..=511 with the low 9 bits), byte 6
//! is_bigendian, bytes 7-10 a step delta (added to width x bytes-per-pixel, or used as the
//! step itself when bit 31 is set), byte 11 bit 0: fit data to step x height; the rest is
//! data.
//!
//! Byte 0 == 2 (mod 4): a `sensor_msgs/CompressedImage` (msgs/src/compressed.rs): byte 1
//! picks the `format` (jpeg, png, image_transport's long forms, a compressedDepth one, a
//! bogus one), the rest is the file.
//!
//! Checks: no panic; a decoded image has the message's size; re-encoding the decoded
//! buffer with the same encoding and byte order gives the message's rows back bit for bit;
//! a compressed image decodes to a valid rgb8 image within the size limit, or is refused.
#![no_main]

use libfuzzer_sys::fuzz_target;
use scenefilter_msgs::image::{self, EncodeOptions, Encoding};
use scenefilter_msgs::sensor_msgs::{CompressedImage, Image};

const NAMES: [&str; 10] = [
    "rgb8", "bgr8", "rgba8", "bgra8", "mono8", "mono16", "16UC1", "32FC1", "32FC2", "yuv422",
];

fn structured(d: &[u8]) -> Option<Image> {
    if d.len() < 12 {
        return None;
    }
    let encoding = NAMES[d[1] as usize % NAMES.len()].to_owned();
    let width = u16::from_le_bytes([d[2], d[3]]) as u32 & 0x1ff;
    let height = u16::from_le_bytes([d[4], d[5]]) as u32 & 0x1ff;
    let is_bigendian = d[6] % 3;
    let delta = u32::from_le_bytes([d[7], d[8], d[9], d[10]]);
    let bpp = Encoding::parse(&encoding)
        .map(|e| e.bytes_per_pixel())
        .unwrap_or(2) as u32;
    let step = if delta & 0x8000_0000 != 0 {
        delta & 0x7fff_ffff
    } else {
        width * bpp + (delta & 0xff)
    };
    let mut data = d[12..].to_vec();
    if d[11] & 1 == 1 {
        let want = step as usize * height as usize;
        if want > 1 << 20 {
            return None;
        }
        data.resize(want, 0xa5);
    }
    Some(Image {
        height,
        width,
        encoding,
        is_bigendian,
        step,
        data,
        ..Default::default()
    })
}

fn check(img: &Image) {
    let layout = image::validate(img);
    let decoded = image::decode(img);
    assert_eq!(layout.is_ok(), decoded.is_ok());
    // Every typed accessor must refuse or succeed without panicking.
    let rgb = image::to_rgb8(img);
    let f1 = image::to_float1(img);
    let flow = image::to_flow(img);
    let mono = image::to_mono8(img);
    let Ok(decoded) = decoded else {
        assert!(rgb.is_err() && f1.is_err() && flow.is_err() && mono.is_err());
        return;
    };
    let layout = layout.unwrap();
    let buf = decoded.as_buffer();
    assert_eq!(buf.dimensions(), (img.width, img.height));
    if let Ok(rgb) = rgb {
        assert_eq!(rgb.dimensions(), (img.width, img.height));
    }
    let opts = EncodeOptions {
        encoding: layout.encoding,
        row_alignment: 1,
        big_endian: layout.big_endian,
    };
    let back = image::encode(img.header.clone(), buf, opts).expect("a decoded image re-encodes");
    let row = img.width as usize * layout.encoding.bytes_per_pixel();
    assert_eq!(back.step as usize, row);
    for (y, (orig, again)) in img
        .data
        .chunks_exact(layout.step)
        .zip(back.data.chunks_exact(row))
        .enumerate()
    {
        assert!(orig[..row] == *again, "row {y} differs after decode/encode");
    }
}

const FORMATS: [&str; 6] = [
    "jpeg",
    "png",
    "rgb8; jpeg compressed bgr8",
    "mono8; png compressed mono8",
    "16UC1; compressedDepth png",
    "tiff",
];

fn check_compressed(d: &[u8]) {
    let Some((&f, file)) = d.split_first() else {
        return;
    };
    let msg = CompressedImage {
        format: FORMATS[f as usize % FORMATS.len()].to_owned(),
        data: file.to_vec(),
        ..Default::default()
    };
    if let Ok(img) = scenefilter_msgs::compressed::decode(&msg) {
        assert!(img.width <= image::MAX_SIDE && img.height <= image::MAX_SIDE);
        assert_eq!(img.encoding, "rgb8");
        assert!(image::validate(&img).is_ok());
        assert_eq!(img.data.len(), img.width as usize * img.height as usize * 3);
    }
}

fuzz_target!(|data: &[u8]| {
    let Some(&sel) = data.first() else { return };
    if sel % 4 == 2 {
        check_compressed(&data[1..]);
    } else if sel & 1 == 0 {
        if let Ok(img) = scenefilter_msgs::from_cdr::<Image>(&data[1..]) {
            check(&img);
        }
    } else if let Some(img) = structured(data) {
        check(&img);
    }
});
