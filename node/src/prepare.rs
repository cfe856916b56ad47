//! The stateless half of the pipeline: a camera image and its flow checked, decoded and
//! brought to the network's input size, on whatever thread has the time (the live node
//! runs it on a thread of its own, beside inference). Nothing here reads or changes the
//! recurrent state, and nothing is counted here: [`Pipeline::process_prepared`] counts
//! what a frame's preparation found, in the order the frame reaches the state.
//!
//! Both images are read in place from the message: the camera's taps straight from its
//! (possibly padded) rows, the flow's `(u, v)` pairs into planes in one pass.
//!
//! [`Pipeline::process_prepared`]: crate::pipeline::Pipeline::process_prepared

use std::time::{Duration, Instant};

use scenefilter_data::resize::{self, Interleaved};
use scenefilter_data::FlowField;
use scenefilter_flow::Gray;
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::image::{self, ImageError, Layout};
use scenefilter_msgs::sensor_msgs::Image;

use crate::params::{FlowSource, RuntimeParams};
use crate::reject::Reject;

/// Flow whose aspect ratio differs from the camera's by more than this is not used.
pub const FLOW_ASPECT_TOLERANCE: f64 = 0.02;

/// The camera encodings the node accepts: bytes per pixel, and where red, green and blue
/// lie in a pixel.
pub const CAMERA_ENCODINGS: [(&str, usize, [usize; 3]); 4] = [
    ("rgb8", 3, [0, 1, 2]),
    ("bgr8", 3, [2, 1, 0]),
    ("rgba8", 4, [0, 1, 2]),
    ("bgra8", 4, [2, 1, 0]),
];

/// What preparing needs of the pipeline's settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PrepareConfig {
    /// The network's input size.
    pub input_width: usize,
    pub input_height: usize,
    /// Larger camera or flow images are refused before anything is decoded.
    pub max_input_pixels: u64,
}

/// A camera frame at the network's input, with its flow when one came.
#[derive(Debug, Clone)]
pub struct PreparedFrame {
    pub stamp: Time,
    pub frame_id: String,
    /// Camera resolution (width, height).
    pub input_size: (u32, u32),
    /// Planar RGB `[3,H,W]` in [0,1] at the network's input size.
    pub values: Vec<f32>,
    /// The grey image of `values`, when the flow may be computed from it (`flow_source`
    /// internal or auto).
    pub gray: Option<Gray>,
    /// The paired flow message, prepared, or why it cannot be used; `None` when none came
    /// or `flow_source` is internal.
    pub flow: Option<Result<PreparedFlow, &'static str>>,
    /// The time preparing took.
    pub time: Duration,
}

/// A flow message at the network's input size.
#[derive(Debug, Clone)]
pub struct PreparedFlow {
    pub field: FlowField,
    /// What was repaired on the way (`flow_resized`, `flow_nonfinite_zeroed`).
    pub repaired: Vec<&'static str>,
}

/// Checks, decodes and resizes `camera` and `flow` for the network; a camera that cannot
/// be used is the frame's [`Reject`], a flow that cannot be used is recorded in the frame.
pub fn prepare(
    config: &PrepareConfig,
    runtime: &RuntimeParams,
    camera: &Image,
    flow: Option<&Image>,
) -> Result<PreparedFrame, Reject> {
    let started = Instant::now();
    let values = camera_values(config, camera)?;
    let stamp = camera.header.stamp;
    if stamp.validate().is_err() {
        return Err(Reject::BadStamp {
            stamp_ns: stamp.to_nanos(),
        });
    }
    let (mw, mh) = (config.input_width, config.input_height);
    let gray = match runtime.flow_source {
        FlowSource::Topic => None,
        _ => Gray::from_planar_rgb01(&values, mw, mh).ok(),
    };
    let camera_size = (camera.width, camera.height);
    let flow = match runtime.flow_source {
        FlowSource::Internal => None,
        _ => flow.map(|f| prepare_flow(config, runtime.max_nonfinite_flow, f, camera_size)),
    };
    Ok(PreparedFrame {
        stamp,
        frame_id: camera.header.frame_id.clone(),
        input_size: camera_size,
        values,
        gray,
        flow,
        time: started.elapsed(),
    })
}

/// The camera's pixels as the network's planar input: encoding and size checked before
/// anything is read, then resized straight from the message's rows.
fn camera_values(config: &PrepareConfig, camera: &Image) -> Result<Vec<f32>, Reject> {
    let Some(&(_, pixel_stride, rgb_offsets)) = CAMERA_ENCODINGS
        .iter()
        .find(|(name, ..)| *name == camera.encoding)
    else {
        return Err(Reject::CameraEncoding(camera.encoding.clone()));
    };
    let pixels = camera.width as u64 * camera.height as u64;
    if pixels > config.max_input_pixels {
        return Err(Reject::CameraTooLarge {
            width: camera.width,
            height: camera.height,
            max: config.max_input_pixels,
        });
    }
    let layout = image::validate(camera).map_err(Reject::CameraImage)?;
    let interleaved = Interleaved {
        row_stride: layout.step,
        pixel_stride,
        rgb_offsets,
    };
    Ok(resize::interleaved_to_planar(
        &camera.data,
        interleaved,
        (camera.width as usize, camera.height as usize),
        (config.input_width, config.input_height),
    ))
}

/// Decodes a flow image and brings it to the network's input size, or names why not.
fn prepare_flow(
    config: &PrepareConfig,
    max_nonfinite: f64,
    flow: &Image,
    camera_size: (u32, u32),
) -> Result<PreparedFlow, &'static str> {
    if flow.encoding != "32FC2" {
        return Err("flow_encoding");
    }
    let pixels = flow.width as u64 * flow.height as u64;
    if pixels > config.max_input_pixels {
        return Err("flow_too_large");
    }
    let layout = image::validate(flow).map_err(|e| match e {
        ImageError::Empty { .. } => "flow_empty",
        ImageError::TooLarge { .. } => "flow_too_large",
        ImageError::DataLength { .. } => "flow_data_length",
        ImageError::StepTooSmall { .. } => "flow_step",
        _ => "flow_invalid",
    })?;
    let mut repaired = Vec::new();
    if (flow.width, flow.height) != camera_size {
        let flow_aspect = flow.width as f64 / flow.height as f64;
        let cam_aspect = camera_size.0 as f64 / camera_size.1 as f64;
        if (flow_aspect / cam_aspect - 1.0).abs() > FLOW_ASPECT_TOLERANCE {
            return Err("flow_size_mismatch");
        }
        repaired.push("flow_resized");
    }
    let (field, nonfinite) = planar_flow(flow, &layout);
    if nonfinite > 0 {
        let fraction = nonfinite as f64 / (field.width * field.height) as f64;
        if fraction > max_nonfinite {
            return Err("flow_nonfinite");
        }
        repaired.push("flow_nonfinite_zeroed");
    }
    Ok(PreparedFlow {
        field: resize::flow(&field, config.input_width, config.input_height),
        repaired,
    })
}

/// The interleaved `(u, v)` pairs of a validated `32FC2` message as planar `[2,H,W]`, a
/// pair with a non-finite value set to zero; with the number of such pairs.
fn planar_flow(flow: &Image, layout: &Layout) -> (FlowField, usize) {
    let (w, h) = (layout.width as usize, layout.height as usize);
    let n = w * h;
    let mut data = vec![0f32; 2 * n];
    let (us, vs) = data.split_at_mut(n);
    let read = |b: &[u8]| {
        let b = [b[0], b[1], b[2], b[3]];
        match layout.big_endian {
            true => f32::from_be_bytes(b),
            false => f32::from_le_bytes(b),
        }
    };
    let mut nonfinite = 0;
    for (y, row) in flow.data.chunks_exact(layout.step).enumerate() {
        let pairs = row[..8 * w].chunks_exact(8);
        for ((uv, u), v) in pairs.zip(&mut us[y * w..]).zip(&mut vs[y * w..]) {
            let (pu, pv) = (read(&uv[..4]), read(&uv[4..]));
            if pu.is_finite() && pv.is_finite() {
                (*u, *v) = (pu, pv);
            } else {
                nonfinite += 1;
            }
        }
    }
    let field = FlowField {
        width: w,
        height: h,
        data,
    };
    (field, nonfinite)
}

#[cfg(test)]
mod tests {
    use super::*;
    use scenefilter_msgs::image::{encode, BufferRef, EncodeOptions, Encoding};
    use scenefilter_msgs::std_msgs::Header;

    const CONFIG: PrepareConfig = PrepareConfig {
        input_width: 8,
        input_height: 4,
        max_input_pixels: 1 << 20,
    };

    fn flow_message(w: u32, h: u32, options: EncodeOptions, poison: &[usize]) -> (Image, Vec<f32>) {
        let mut uv: Vec<f32> = (0..2 * w * h).map(|i| i as f32 * 0.25 - 3.0).collect();
        for &p in poison {
            uv[2 * p + 1] = f32::NAN;
        }
        let img = image::FlowImage::from_raw(w, h, uv.clone()).unwrap();
        let msg = encode(Header::default(), BufferRef::Flow(&img), options).unwrap();
        (msg, uv)
    }

    #[test]
    fn camera_values_read_in_place_equal_the_decoded_image_resized() {
        let (w, h) = (21u32, 11u32);
        let rgb = image::RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([(x * 12) as u8, (y * 23) as u8, (x * y % 256) as u8])
        });
        let want = resize::rgb_to_planar(rgb.as_raw(), 21, 11, 8, 4);
        let rgba = image::RgbaImage::from_fn(w, h, |x, y| {
            let [r, g, b] = rgb.get_pixel(x, y).0;
            image::Rgba([r, g, b, 255])
        });
        for encoding in [
            Encoding::Rgb8,
            Encoding::Bgr8,
            Encoding::Rgba8,
            Encoding::Bgra8,
        ] {
            let options = EncodeOptions {
                encoding,
                row_alignment: 32,
                big_endian: false,
            };
            let buf = match encoding {
                Encoding::Rgb8 | Encoding::Bgr8 => BufferRef::Rgb8(&rgb),
                _ => BufferRef::Rgba8(&rgba),
            };
            let msg = encode(Header::default(), buf, options).unwrap();
            let got = camera_values(&CONFIG, &msg).unwrap();
            assert_eq!(got, want, "{encoding:?}");
        }
    }

    #[test]
    fn flow_planes_match_the_decoded_message_in_either_byte_order() {
        for big_endian in [false, true] {
            let options = EncodeOptions {
                encoding: Encoding::F32C2,
                row_alignment: 64,
                big_endian,
            };
            let (msg, uv) = flow_message(6, 3, options, &[4, 13]);
            let layout = image::validate(&msg).unwrap();
            let (field, nonfinite) = planar_flow(&msg, &layout);
            assert_eq!(nonfinite, 2);
            for p in 0..18 {
                let want = if [4, 13].contains(&p) {
                    (0.0, 0.0)
                } else {
                    (uv[2 * p], uv[2 * p + 1])
                };
                assert_eq!((field.data[p], field.data[18 + p]), want, "pixel {p}");
            }
        }
    }

    #[test]
    fn a_flow_with_too_many_nonfinite_pairs_is_unusable() {
        let options = EncodeOptions {
            encoding: Encoding::F32C2,
            row_alignment: 1,
            big_endian: false,
        };
        let (msg, _) = flow_message(8, 4, options, &[0, 1, 2, 3]);
        let at = |max| prepare_flow(&CONFIG, max, &msg, (8, 4)).map(|f| f.repaired);
        assert_eq!(at(0.1).unwrap_err(), "flow_nonfinite");
        assert_eq!(at(0.2).unwrap(), vec!["flow_nonfinite_zeroed"]);
        let half = prepare_flow(&CONFIG, 0.2, &msg, (16, 8)).unwrap();
        assert_eq!(half.repaired, vec!["flow_resized", "flow_nonfinite_zeroed"]);
        assert_eq!(
            prepare_flow(&CONFIG, 0.2, &msg, (16, 4)).unwrap_err(),
            "flow_size_mismatch"
        );
    }
}
