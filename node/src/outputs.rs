//! The ROS messages a processed frame becomes: `mono8` class ids, `rgb8` colours in the
//! CARLA palette, depth as `32FC1` metres or `16UC1` millimetres (REP-118, the
//! `depth_encoding` parameter), `PoseStamped` and `Odometry` in the
//! odom frame with the camera as child (REP-105), the twist from the relative motion over
//! dt, the `odom -> camera_link` transform, and the `32FC2` optical flow the network ran
//! with (the topic's or its own, at the model's input size).
//!
//! [`OUTPUTS`] describes every output once (name, type, QoS, when it is made); live mode
//! publishes them to DDS and offline mode writes them to a bag, both through [`deliver`]
//! and a [`Sink`].

use nalgebra::Vector3;
use scenefilter_data::palette;
use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_msgs::geometry_msgs::{PoseStamped, TransformStamped};
use scenefilter_msgs::image::{self, ImageError, RgbImage};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_msgs::std_msgs::Header;
use scenefilter_msgs::tf2_msgs::TFMessage;
use scenefilter_msgs::RosMessage;

use crate::params::{DepthEncoding, NodeParams};
use crate::pipeline::{FrameOutput, Wants};

/// How the outputs are labelled and encoded: the frame names of the state outputs and
/// the depth image's encoding.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frames {
    pub odom: String,
    pub camera: String,
    pub depth_encoding: DepthEncoding,
}

impl Frames {
    /// `odom_frame`, `camera_frame`, `depth_encoding`.
    pub fn from_params(p: &NodeParams) -> Self {
        Frames {
            odom: p.odom_frame.clone(),
            camera: p.camera_frame.clone(),
            depth_encoding: p.depth_encoding,
        }
    }
}

/// The node's outputs: the seven of each frame, then `/diagnostics`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Output {
    Segmentation,
    SegmentationColor,
    Depth,
    Pose,
    Odom,
    Tf,
    /// The flow the network ran with, for looking at (the internal flow above all).
    FlowUsed,
    Diagnostics,
}

/// The ROS type of an output's messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Image,
    PoseStamped,
    Odometry,
    TFMessage,
    DiagnosticArray,
}

impl Kind {
    /// Package and short name, `("sensor_msgs", "Image")`.
    pub fn ros_name(self) -> (&'static str, &'static str) {
        fn of<T: RosMessage>() -> (&'static str, &'static str) {
            (T::PACKAGE, T::NAME)
        }
        match self {
            Kind::Image => of::<Image>(),
            Kind::PoseStamped => of::<PoseStamped>(),
            Kind::Odometry => of::<Odometry>(),
            Kind::TFMessage => of::<TFMessage>(),
            Kind::DiagnosticArray => of::<DiagnosticArray>(),
        }
    }
}

/// Which QoS parameters an output is offered with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QosClass {
    /// `image_reliable` (else best effort), `image_qos_depth`.
    Image,
    /// Reliable, `state_qos_depth`.
    State,
}

impl QosClass {
    /// (reliable, history depth) from the parameters.
    pub fn of(self, p: &NodeParams) -> (bool, usize) {
        match self {
            QosClass::Image => (p.image_reliable, p.image_qos_depth),
            QosClass::State => (true, p.state_qos_depth),
        }
    }
}

/// When an output is made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum When {
    /// Built only when somebody reads it: its decoder is skipped otherwise.
    Read,
    /// Built every frame (the pose is computed anyway).
    EveryFrame,
    /// Every frame while the `publish_tf` parameter is set.
    PublishTf,
    /// Every `diagnostics_period`.
    Report,
}

/// One row of [`OUTPUTS`].
#[derive(Debug, Clone, Copy)]
pub struct OutputSpec {
    pub output: Output,
    /// The name in logs.
    pub name: &'static str,
    pub kind: Kind,
    pub qos: QosClass,
    pub when: When,
    /// The topic parameter's value (before name resolution).
    pub topic: fn(&NodeParams) -> &str,
}

/// The node's outputs: the one description live and offline mode both build from.
pub const OUTPUTS: [OutputSpec; 8] = [
    OutputSpec {
        output: Output::Segmentation,
        name: "segmentation",
        kind: Kind::Image,
        qos: QosClass::Image,
        when: When::Read,
        topic: |p| &p.segmentation_topic,
    },
    OutputSpec {
        output: Output::SegmentationColor,
        name: "segmentation_color",
        kind: Kind::Image,
        qos: QosClass::Image,
        when: When::Read,
        topic: |p| &p.segmentation_color_topic,
    },
    OutputSpec {
        output: Output::Depth,
        name: "depth",
        kind: Kind::Image,
        qos: QosClass::Image,
        when: When::Read,
        topic: |p| &p.depth_topic,
    },
    OutputSpec {
        output: Output::Pose,
        name: "pose",
        kind: Kind::PoseStamped,
        qos: QosClass::State,
        when: When::EveryFrame,
        topic: |p| &p.pose_topic,
    },
    OutputSpec {
        output: Output::Odom,
        name: "odom",
        kind: Kind::Odometry,
        qos: QosClass::State,
        when: When::EveryFrame,
        topic: |p| &p.odom_topic,
    },
    OutputSpec {
        output: Output::Tf,
        name: "tf",
        kind: Kind::TFMessage,
        qos: QosClass::State,
        when: When::PublishTf,
        topic: |p| &p.tf_topic,
    },
    OutputSpec {
        output: Output::FlowUsed,
        name: "optical_flow",
        kind: Kind::Image,
        qos: QosClass::Image,
        when: When::Read,
        topic: |p| &p.flow_used_topic,
    },
    OutputSpec {
        output: Output::Diagnostics,
        name: "diagnostics",
        kind: Kind::DiagnosticArray,
        qos: QosClass::State,
        when: When::Report,
        topic: |p| &p.diagnostics_topic,
    },
];

impl Output {
    /// Its row of [`OUTPUTS`].
    pub fn spec(self) -> &'static OutputSpec {
        &OUTPUTS[self as usize]
    }
}

/// A set of outputs: those somebody reads, those to build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OutputSet(u16);

impl OutputSet {
    pub const NONE: OutputSet = OutputSet(0);
    pub const ALL: OutputSet = OutputSet((1 << OUTPUTS.len()) - 1);

    pub fn contains(self, o: Output) -> bool {
        self.0 & (1 << o as u16) != 0
    }

    pub fn with(self, o: Output) -> OutputSet {
        OutputSet(self.0 | (1 << o as u16))
    }

    /// The outputs built only when read ([`When::Read`]) that are in the set.
    pub fn images(self) -> OutputSet {
        OUTPUTS
            .iter()
            .filter(|s| s.when == When::Read && self.contains(s.output))
            .map(|s| s.output)
            .collect()
    }

    /// How many of the outputs built only when read this set leaves out.
    pub fn images_left_out(self) -> u64 {
        OUTPUTS
            .iter()
            .filter(|s| s.when == When::Read && !self.contains(s.output))
            .count() as u64
    }

    /// The decoders the pipeline must run to build this set's images.
    pub fn decoders(self) -> Wants {
        Wants {
            class_ids: self.contains(Output::Segmentation)
                || self.contains(Output::SegmentationColor),
            depth: self.contains(Output::Depth),
        }
    }
}

impl FromIterator<Output> for OutputSet {
    fn from_iter<I: IntoIterator<Item = Output>>(iter: I) -> Self {
        iter.into_iter().fold(OutputSet::NONE, OutputSet::with)
    }
}

/// A message of one of the outputs.
// Each is made, moved to its sink and dropped at once: no collection holds many of them,
// so the size of the largest variant (Odometry's covariances) costs nothing worth a box.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum OutputMessage {
    Image(Image),
    PoseStamped(PoseStamped),
    Odometry(Odometry),
    TFMessage(TFMessage),
    DiagnosticArray(DiagnosticArray),
}

/// Where the outputs go: the DDS publishers (live) or the output bag (offline).
pub trait Sink {
    type Error;
    /// Sends `msg` on `output`'s topic; `log_ns` is the log time a bag records.
    fn send(&mut self, output: Output, msg: OutputMessage, log_ns: u64) -> Result<(), Self::Error>;
}

/// The messages of one frame; image outputs are `None` when not built.
#[derive(Debug, Clone)]
pub struct OutputMessages {
    pub segmentation: Option<Image>,
    pub segmentation_color: Option<Image>,
    pub depth: Option<Image>,
    pub flow_used: Option<Image>,
    pub pose: PoseStamped,
    pub odom: Odometry,
    pub tf: TFMessage,
}

impl OutputMessages {
    /// Each message with its output, what is cheap first: the state outputs, then the
    /// images from the smallest to the largest (a reader short of buffer loses the last).
    pub fn into_messages(self) -> impl Iterator<Item = (Output, OutputMessage)> {
        let mut images: Vec<(Output, Image)> = [
            (Output::Segmentation, self.segmentation),
            (Output::SegmentationColor, self.segmentation_color),
            (Output::Depth, self.depth),
            (Output::FlowUsed, self.flow_used),
        ]
        .into_iter()
        .filter_map(|(o, m)| m.map(|m| (o, m)))
        .collect();
        images.sort_by_key(|(_, m)| m.data.len());
        [
            (Output::Pose, OutputMessage::PoseStamped(self.pose)),
            (Output::Odom, OutputMessage::Odometry(self.odom)),
            (Output::Tf, OutputMessage::TFMessage(self.tf)),
        ]
        .into_iter()
        .chain(
            images
                .into_iter()
                .map(|(o, m)| (o, OutputMessage::Image(m))),
        )
    }
}

/// What [`deliver`] did besides sending.
#[derive(Debug)]
pub struct Delivery<E> {
    /// Outputs of the frame made every frame but not sent, for want of a reader.
    pub unread_state: u64,
    /// The first failed send (the others were still tried).
    pub error: Option<E>,
}

/// After the step, live and offline alike: builds the frame's messages (the images in
/// `built`) and sends each one `read` holds to `sink`; `tf` only while `publish_tf` is set.
pub fn deliver<S: Sink>(
    sink: &mut S,
    out: &FrameOutput,
    frames: &Frames,
    built: OutputSet,
    read: OutputSet,
    publish_tf: bool,
    log_ns: u64,
) -> Result<Delivery<S::Error>, ImageError> {
    let mut delivery = Delivery {
        unread_state: 0,
        error: None,
    };
    for (output, msg) in build(out, frames, built)?.into_messages() {
        let when = output.spec().when;
        if when == When::PublishTf && !publish_tf {
            continue;
        }
        if !read.contains(output) {
            delivery.unread_state += u64::from(when != When::Read);
            continue;
        }
        if let Err(e) = sink.send(output, msg, log_ns) {
            delivery.error.get_or_insert(e);
        }
    }
    Ok(delivery)
}

/// `mono8` class ids.
pub fn segmentation_image(out: &FrameOutput) -> Option<Result<Image, ImageError>> {
    out.class_ids
        .as_ref()
        .map(|ids| image::from_mono8(out.header.clone(), ids))
}

/// `rgb8` class colours.
pub fn segmentation_color_image(out: &FrameOutput) -> Option<Result<Image, ImageError>> {
    out.class_ids.as_ref().map(|ids| {
        let rgb = palette::colorize(ids.as_raw());
        match RgbImage::from_raw(ids.width(), ids.height(), rgb) {
            Some(buf) => image::from_rgb8(out.header.clone(), &buf),
            None => Err(ImageError::Empty {
                width: ids.width(),
                height: ids.height(),
            }),
        }
    })
}

/// Depth: `32FC1` in metres, or `16UC1` in millimetres (REP-118: 0 where the depth is
/// not finite or not positive; saturated at 65535 mm).
pub fn depth_image(
    out: &FrameOutput,
    encoding: DepthEncoding,
) -> Option<Result<Image, ImageError>> {
    out.depth.as_ref().map(|d| match encoding {
        DepthEncoding::Metres32F => image::from_float1(out.header.clone(), d),
        DepthEncoding::Millimetres16U => {
            let mm = image::Mono16Image::from_fn(d.width(), d.height(), |x, y| {
                image::Luma([millimetres(d.get_pixel(x, y).0[0])])
            });
            image::encode(
                out.header.clone(),
                image::BufferRef::Mono16(&mm),
                image::EncodeOptions::new(image::Encoding::U16C1),
            )
        }
    })
}

/// `32FC2` (u, v) pixel pairs of the flow the network ran with, at the model's input size.
pub fn flow_used_image(out: &FrameOutput) -> Option<Result<Image, ImageError>> {
    out.flow_used.as_ref().map(|f| {
        match image::FlowImage::from_raw(f.width as u32, f.height as u32, f.interleaved()) {
            Some(buf) => image::from_flow(out.header.clone(), &buf),
            None => Err(ImageError::Empty {
                width: f.width as u32,
                height: f.height as u32,
            }),
        }
    })
}

/// Metres to REP-118 `16UC1` millimetres: 0 (no reading) unless finite and positive.
fn millimetres(metres: f32) -> u16 {
    if metres.is_finite() && metres > 0.0 {
        (metres * 1000.0).round().min(f32::from(u16::MAX)) as u16
    } else {
        0
    }
}

/// Linear (m/s) and angular (rad/s) velocity in the camera frame from the relative motion.
pub fn twist(out: &FrameOutput) -> (Vector3<f64>, Vector3<f64>) {
    if out.dt > 0.0 && out.dt.is_finite() {
        (
            out.relative.translation.vector / out.dt,
            out.relative.rotation.scaled_axis() / out.dt,
        )
    } else {
        (Vector3::zeros(), Vector3::zeros())
    }
}

/// All messages of a frame.
pub fn build(
    out: &FrameOutput,
    frames: &Frames,
    wants: OutputSet,
) -> Result<OutputMessages, ImageError> {
    let state_header = Header::new(out.header.stamp, frames.odom.clone());
    let (linear, angular) = twist(out);
    Ok(OutputMessages {
        segmentation: if wants.contains(Output::Segmentation) {
            segmentation_image(out).transpose()?
        } else {
            None
        },
        segmentation_color: if wants.contains(Output::SegmentationColor) {
            segmentation_color_image(out).transpose()?
        } else {
            None
        },
        depth: if wants.contains(Output::Depth) {
            depth_image(out, frames.depth_encoding).transpose()?
        } else {
            None
        },
        flow_used: if wants.contains(Output::FlowUsed) {
            flow_used_image(out).transpose()?
        } else {
            None
        },
        pose: PoseStamped {
            header: state_header.clone(),
            pose: (&out.pose).into(),
        },
        odom: Odometry::from_isometry(
            state_header.clone(),
            frames.camera.clone(),
            &out.pose,
            linear,
            angular,
        ),
        tf: TFMessage {
            transforms: vec![TransformStamped::from_isometry(
                state_header,
                frames.camera.clone(),
                &out.pose,
            )],
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_is_in_the_order_of_the_outputs() {
        for (i, spec) in OUTPUTS.iter().enumerate() {
            assert_eq!(spec.output as usize, i, "{}", spec.name);
        }
        assert_eq!(OutputSet::ALL.images_left_out(), 0);
        assert_eq!(OutputSet::NONE.images_left_out(), 4);
    }

    #[test]
    fn millimetres_follow_rep_118() {
        assert_eq!(millimetres(1.2345), 1235);
        assert_eq!(millimetres(0.0), 0);
        assert_eq!(millimetres(-1.0), 0);
        assert_eq!(millimetres(f32::NAN), 0);
        assert_eq!(millimetres(f32::INFINITY), 0);
        assert_eq!(millimetres(1000.0), u16::MAX);
    }
}
