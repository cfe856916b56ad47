//! The whole seed network, `SceneFilter`: encoder -> ConvLSTM geometric filter -> segmentation
//! and depth decoders; filtered features + flow -> motion encoder -> camera encoder ->
//! ego-motion LSTM -> camera decoder -> relative pose.
//!
//! Two ways in, one computation:
//! - [`SceneFilter::forward_sequence`] on clips (training): frames `[B,T,3,H,W]` in [0,1] and
//!   flows `[B,T,2,H,W]` in pixels of the input resolution (flow of frame 0 is zero);
//! - [`SceneFilter::step`] one frame at a time with an explicit [`State`] (streaming).
//!
//! Outputs per frame: segmentation logits `[..,C,H,W]`, depth `[..,1,H,W]` in metres (positive,
//! `exp` of the decoder output, see `depth_decoder`), and the relative pose `[..,6]`
//! (translation in m, then axis-angle in rad) of frame t relative to frame t-1; the first frame
//! of a stream gets identity (all zeros) by construction.
//!
//! In pretrain mode (the first of the three training regimes) both recurrent filters are
//! bypassed: the ConvLSTM is the identity and the ego-motion LSTM starts from the zero state
//! at every frame, so no memory crosses frames.

use burn::prelude::*;
use burn::tensor::Int;

use crate::camera_decoder::{CameraDecoder, CameraDecoderConfig};
use crate::camera_encoder::{CameraEncoder, CameraEncoderConfig};
use crate::depth_decoder::{DepthDecoder, DepthDecoderConfig};
use crate::ego_motion::{EgoMotion, EgoMotionConfig};
use crate::encoder::{Encoder, EncoderConfig};
use crate::error::{ModelError, Result};
use crate::geometric_filter::{ConvLstmCell, ConvLstmConfig};
use crate::motion_encoder::{MotionEncoder, MotionEncoderConfig};
use crate::seg_decoder::{SegDecoder, SegDecoderConfig};
use crate::state::State;
use crate::upsample::UpsampleMode;

/// Configuration of the whole network; defaults are the PyTorch original's sizes (256x512 input,
/// 64-channel features at 64x128, 22 classes).
#[derive(Config, Debug)]
pub struct SceneFilterConfig {
    /// Image encoder.
    #[config(default = "EncoderConfig::new()")]
    pub encoder: EncoderConfig,
    /// ConvLSTM geometric filter.
    #[config(default = "ConvLstmConfig::new()")]
    pub geometric_filter: ConvLstmConfig,
    /// Segmentation decoder.
    #[config(default = "SegDecoderConfig::new()")]
    pub seg_decoder: SegDecoderConfig,
    /// Depth decoder.
    #[config(default = "DepthDecoderConfig::new()")]
    pub depth_decoder: DepthDecoderConfig,
    /// Motion encoder.
    #[config(default = "MotionEncoderConfig::new()")]
    pub motion_encoder: MotionEncoderConfig,
    /// Camera encoder.
    #[config(default = "CameraEncoderConfig::new()")]
    pub camera_encoder: CameraEncoderConfig,
    /// Ego-motion LSTM + linear.
    #[config(default = "EgoMotionConfig::new()")]
    pub ego_motion: EgoMotionConfig,
    /// Camera decoder.
    #[config(default = "CameraDecoderConfig::new()")]
    pub camera_decoder: CameraDecoderConfig,
    /// Start in pretrain mode (recurrent filters bypassed); see [`SceneFilter::with_pretrain`].
    #[config(default = false)]
    pub pretrain: bool,
}

impl SceneFilterConfig {
    /// The PyTorch original's sizes (the defaults; the `seed` model preset).
    pub fn seed() -> Self {
        Self::new()
    }

    /// A small network with the same structure, for tests and quick experiments: encoder
    /// 8/16 channels, ConvLSTM 16, decoders 8/8, camera encoder 8/16/16 pooled to 2x2, LSTM 32.
    pub fn tiny(num_classes: usize) -> Self {
        Self::scaled(num_classes, 8, [8, 16, 16], 2, 32, 32)
    }

    /// The original's structure with a quarter to a half of its widths (an earlier default's
    /// preset; the weights in `model/weights/` are the `seed` config):
    /// encoder 16/32, ConvLSTM 32, decoders 16/16, motion encoder 32, camera encoder
    /// 32/64/64 pooled to 4x4, LSTM 128, camera decoder 64.
    pub fn small(num_classes: usize) -> Self {
        Self::scaled(num_classes, 16, [32, 64, 64], 4, 128, 64)
    }

    /// The original's structure at base width `b`: encoder `b`/`2b`, ConvLSTM, motion encoder
    /// and features `2b`, decoders `b`/`b`, camera encoder `camera` pooled to `pooled` x
    /// `pooled`, an LSTM of `lstm` and a camera decoder hidden layer of `decoder_hidden`.
    fn scaled(
        num_classes: usize,
        b: usize,
        camera: [usize; 3],
        pooled: usize,
        lstm: usize,
        decoder_hidden: usize,
    ) -> Self {
        let feat = 2 * b;
        Self::new()
            .with_encoder(EncoderConfig::new().with_channels(vec![b, feat]))
            .with_geometric_filter(
                ConvLstmConfig::new()
                    .with_in_channels(feat)
                    .with_hidden_channels(feat),
            )
            .with_seg_decoder(
                SegDecoderConfig::new()
                    .with_in_channels(feat)
                    .with_channels(vec![b, b])
                    .with_num_classes(num_classes),
            )
            .with_depth_decoder(
                DepthDecoderConfig::new()
                    .with_in_channels(feat)
                    .with_channels(vec![b, b]),
            )
            .with_motion_encoder(
                MotionEncoderConfig::new()
                    .with_in_channels(feat)
                    .with_out_channels(feat),
            )
            .with_camera_encoder(
                CameraEncoderConfig::new()
                    .with_in_channels(feat)
                    .with_channels(camera)
                    .with_pooled_size(pooled),
            )
            .with_ego_motion(
                EgoMotionConfig::new()
                    .with_in_features(camera[2] * pooled * pooled)
                    .with_hidden(lstm)
                    .with_out_features(lstm),
            )
            .with_camera_decoder(
                CameraDecoderConfig::new()
                    .with_in_features(lstm)
                    .with_hidden(decoder_hidden),
            )
    }

    /// The same config with `mode` upsampling in both decoders.
    pub fn with_upsample(mut self, mode: UpsampleMode) -> Self {
        self.seg_decoder.upsample = mode;
        self.depth_decoder.upsample = mode;
        self
    }

    /// Number of segmentation classes.
    pub fn num_classes(&self) -> usize {
        self.seg_decoder.num_classes
    }

    /// The factor between input and feature resolution; inputs must be divisible by it.
    pub fn downsampling(&self) -> usize {
        self.encoder.downsampling()
    }

    /// Checks that the parts fit together, naming the first field that does not.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| Err(ModelError::Config { field, reason });
        let feat = self.encoder.out_channels();
        if self.encoder.channels.is_empty() {
            return bad("encoder.channels", "needs at least one block".into());
        }
        if self.geometric_filter.in_channels != feat {
            return bad(
                "geometric_filter.in_channels",
                format!(
                    "{} != encoder output {feat}",
                    self.geometric_filter.in_channels
                ),
            );
        }
        if self.geometric_filter.kernel_size.is_multiple_of(2) {
            return bad("geometric_filter.kernel_size", "must be odd".into());
        }
        let hidden = self.geometric_filter.hidden_channels;
        if hidden != feat {
            // Pretrain mode replaces the ConvLSTM by the identity, so both widths must agree.
            return bad(
                "geometric_filter.hidden_channels",
                format!("{hidden} != encoder output {feat} (needed for pretrain mode)"),
            );
        }
        let stages = self.encoder.channels.len();
        if self.seg_decoder.in_channels != hidden {
            return bad(
                "seg_decoder.in_channels",
                format!("{} != {hidden}", self.seg_decoder.in_channels),
            );
        }
        if self.seg_decoder.channels.len() != stages {
            return bad(
                "seg_decoder.channels",
                format!("needs {stages} stages to restore the input resolution"),
            );
        }
        if self.seg_decoder.num_classes == 0 {
            return bad("seg_decoder.num_classes", "must be positive".into());
        }
        if self.depth_decoder.in_channels != hidden {
            return bad(
                "depth_decoder.in_channels",
                format!("{} != {hidden}", self.depth_decoder.in_channels),
            );
        }
        if self.depth_decoder.channels.len() != stages {
            return bad(
                "depth_decoder.channels",
                format!("needs {stages} stages to restore the input resolution"),
            );
        }
        if self.motion_encoder.in_channels != hidden {
            return bad(
                "motion_encoder.in_channels",
                format!("{} != {hidden}", self.motion_encoder.in_channels),
            );
        }
        if self.camera_encoder.in_channels != self.motion_encoder.out_channels {
            return bad(
                "camera_encoder.in_channels",
                format!(
                    "{} != motion_encoder.out_channels {}",
                    self.camera_encoder.in_channels, self.motion_encoder.out_channels
                ),
            );
        }
        if self.camera_encoder.pooled_size == 0 {
            return bad("camera_encoder.pooled_size", "must be positive".into());
        }
        if self.ego_motion.in_features != self.camera_encoder.out_features() {
            return bad(
                "ego_motion.in_features",
                format!(
                    "{} != camera encoder output {}",
                    self.ego_motion.in_features,
                    self.camera_encoder.out_features()
                ),
            );
        }
        if self.camera_decoder.in_features != self.ego_motion.out_features {
            return bad(
                "camera_decoder.in_features",
                format!(
                    "{} != ego_motion.out_features {}",
                    self.camera_decoder.in_features, self.ego_motion.out_features
                ),
            );
        }
        Ok(())
    }

    /// Builds the network on `device` after [`validate`](Self::validate).
    pub fn init(&self, device: &Device) -> Result<SceneFilter> {
        self.validate()?;
        Ok(SceneFilter {
            encoder: self.encoder.init(device),
            geometric_filter: self.geometric_filter.init(device),
            seg_decoder: self.seg_decoder.init(device),
            depth_decoder: self.depth_decoder.init(device),
            motion_encoder: self.motion_encoder.init(device),
            camera_encoder: self.camera_encoder.init(device),
            ego_motion: self.ego_motion.init(device),
            camera_decoder: self.camera_decoder.init(device),
            pretrain: self.pretrain,
            downsampling: self.downsampling(),
        })
    }
}

/// The multi-task recurrent network.
#[derive(Module, Debug)]
pub struct SceneFilter {
    /// Image encoder.
    pub encoder: Encoder,
    /// ConvLSTM geometric filter.
    pub geometric_filter: ConvLstmCell,
    /// Segmentation decoder.
    pub seg_decoder: SegDecoder,
    /// Depth decoder.
    pub depth_decoder: DepthDecoder,
    /// Motion encoder.
    pub motion_encoder: MotionEncoder,
    /// Camera encoder.
    pub camera_encoder: CameraEncoder,
    /// Ego-motion LSTM + linear.
    pub ego_motion: EgoMotion,
    /// Camera decoder.
    pub camera_decoder: CameraDecoder,
    pretrain: bool,
    downsampling: usize,
}

/// Outputs of [`SceneFilter::forward_sequence`].
#[derive(Clone, Debug)]
pub struct SequenceOutput {
    /// Segmentation logits `[B,T,C,H,W]`.
    pub segmentation: Tensor<5>,
    /// Depth in metres `[B,T,1,H,W]`.
    pub depth: Tensor<5>,
    /// Relative pose `[B,T,6]` (t vs t-1; zeros at t=0).
    pub pose: Tensor<3>,
}

/// Outputs of [`SceneFilter::step`].
#[derive(Clone, Debug)]
pub struct StepOutput {
    /// Segmentation logits `[B,C,H,W]`.
    pub segmentation: Tensor<4>,
    /// Depth in metres `[B,1,H,W]`.
    pub depth: Tensor<4>,
    /// Relative pose `[B,6]` to the previous frame (zeros on a stream's first frame).
    pub pose: Tensor<2>,
}

/// [`StepOutput`] as plain buffers, for callers that do not use burn (the node).
#[derive(Clone, Debug, PartialEq)]
pub struct PlainStepOutput {
    /// Batch size.
    pub batch: usize,
    /// Height of the maps.
    pub height: usize,
    /// Width of the maps.
    pub width: usize,
    /// Arg-max class id per pixel, `[B,H,W]` row-major.
    pub class_ids: Vec<u8>,
    /// Depth in metres per pixel, `[B,H,W]` row-major.
    pub depth_m: Vec<f32>,
    /// Relative pose per batch item: tx, ty, tz (m), rx, ry, rz (axis-angle, rad).
    pub pose: Vec<[f32; 6]>,
}

impl StepOutput {
    /// Arg-max class ids `[B,H,W]`.
    pub fn class_ids(&self) -> Tensor<3, Int> {
        let [b, _, h, w] = self.segmentation.dims();
        self.segmentation.clone().argmax(1).reshape([b, h, w])
    }

    /// The outputs as plain buffers (class ids saturate at 255).
    pub fn to_plain(&self) -> PlainStepOutput {
        let [batch, _, height, width] = self.segmentation.dims();
        let (ids, _) = crate::backend::int_tensor_to_vec(self.class_ids());
        let (depth_m, _) = crate::backend::tensor_to_vec(self.depth.clone());
        let (pose_flat, _) = crate::backend::tensor_to_vec(self.pose.clone());
        let pose = pose_flat
            .chunks_exact(6)
            .map(|c| [c[0], c[1], c[2], c[3], c[4], c[5]])
            .collect();
        PlainStepOutput {
            batch,
            height,
            width,
            class_ids: ids.into_iter().map(|i| i.clamp(0, 255) as u8).collect(),
            depth_m,
            pose,
        }
    }
}

impl SceneFilter {
    /// Whether the recurrent filters are bypassed.
    pub fn is_pretrain(&self) -> bool {
        self.pretrain
    }

    /// The same network with the recurrent filters bypassed (`true`, pretraining) or in use.
    pub fn with_pretrain(mut self, pretrain: bool) -> Self {
        self.pretrain = pretrain;
        self
    }

    /// The factor between input and feature resolution; inputs must be divisible by it.
    pub fn downsampling(&self) -> usize {
        self.downsampling
    }

    fn check_image(&self, name: &'static str, dims: &[usize], channels: usize) -> Result<()> {
        let n = dims.len();
        let k = self.downsampling;
        let ok = dims[n - 3] == channels
            && dims[n - 2] > 0
            && dims[n - 1] > 0
            && dims[n - 2].is_multiple_of(k)
            && dims[n - 1].is_multiple_of(k)
            && dims.iter().all(|&d| d > 0);
        if ok {
            Ok(())
        } else {
            let lead = if n == 5 { "B,T," } else { "B," };
            Err(ModelError::Shape {
                name,
                expected: format!("[{lead}{channels},H,W] with H and W positive multiples of {k}"),
                actual: dims.to_vec(),
            })
        }
    }

    /// The relative pose of every frame of a clip, with the first frame's forced to identity.
    fn mask_first_pose(pose: Tensor<3>) -> Tensor<3> {
        let [_, t, _] = pose.dims();
        let mut mask = vec![1.0f32; t];
        mask[0] = 0.0;
        let mask = Tensor::<1>::from_floats(mask.as_slice(), &pose.device()).reshape([1, t, 1]);
        pose * mask
    }

    /// Runs a whole clip from the zero state. `frames` `[B,T,3,H,W]` in [0,1], `flows`
    /// `[B,T,2,H,W]` in input pixels (frame 0's flow is zero). The non-recurrent parts run
    /// batched over B*T; the recurrences run frame by frame, as [`step`](Self::step) does.
    pub fn forward_sequence(&self, frames: Tensor<5>, flows: Tensor<5>) -> Result<SequenceOutput> {
        let dims = frames.dims();
        self.check_image("frames", &dims, 3)?;
        let flow_dims = flows.dims();
        if flow_dims != [dims[0], dims[1], 2, dims[3], dims[4]] {
            return Err(ModelError::Shape {
                name: "flows",
                expected: format!("[{}, {}, 2, {}, {}]", dims[0], dims[1], dims[3], dims[4]),
                actual: flow_dims.to_vec(),
            });
        }
        let [b, t, _, height, width] = dims;
        let features = self
            .encoder
            .forward(frames.reshape([b * t, 3, height, width]));
        let [_, c, h, w] = features.dims();
        let filtered = if self.pretrain {
            features
        } else {
            let per_frame = features.reshape([b, t, c, h, w]);
            let mut state = None;
            let mut hidden = Vec::with_capacity(t);
            for i in 0..t {
                let x = per_frame.clone().slice(s![.., i]).reshape([b, c, h, w]);
                let next = self.geometric_filter.forward(x, state);
                hidden.push(next.hidden.clone());
                state = Some(next);
            }
            let hc = self.geometric_filter.hidden_channels();
            Tensor::stack::<5>(hidden, 1).reshape([b * t, hc, h, w])
        };
        let segmentation = self.seg_decoder.forward(filtered.clone());
        let classes = segmentation.dims()[1];
        let segmentation = segmentation.reshape([b, t, classes, height, width]);
        let depth = self
            .depth_decoder
            .forward(filtered.clone())
            .reshape([b, t, 1, height, width]);
        let motion = self
            .motion_encoder
            .forward(filtered, flows.reshape([b * t, 2, height, width]));
        let camera = self.camera_encoder.forward(motion);
        let f = camera.dims()[1];
        let ego = if self.pretrain {
            // Each frame its own length-1 sequence: the LSTM starts from zero every frame.
            let e = self
                .ego_motion
                .forward_sequence(camera.reshape([b * t, 1, f]));
            let o = e.dims()[2];
            e.reshape([b, t, o])
        } else {
            self.ego_motion.forward_sequence(camera.reshape([b, t, f]))
        };
        let pose = Self::mask_first_pose(self.camera_decoder.forward(ego));
        Ok(SequenceOutput {
            segmentation,
            depth,
            pose,
        })
    }

    /// One streaming step: `frame` `[B,3,H,W]` in [0,1] and `flow` `[B,2,H,W]` (from the previous
    /// frame, input pixels; zero for a stream's first frame). Updates `state`; on error the
    /// state is left as it was.
    pub fn step(&self, state: &mut State, frame: Tensor<4>, flow: Tensor<4>) -> Result<StepOutput> {
        let dims = frame.dims();
        self.check_image("frame", &dims, 3)?;
        let flow_dims = flow.dims();
        if flow_dims != [dims[0], 2, dims[2], dims[3]] {
            return Err(ModelError::Shape {
                name: "flow",
                expected: format!("[{}, 2, {}, {}]", dims[0], dims[2], dims[3]),
                actual: flow_dims.to_vec(),
            });
        }
        let k = self.downsampling;
        let expected_state = [
            dims[0],
            self.geometric_filter.hidden_channels(),
            dims[2] / k,
            dims[3] / k,
        ];
        if let Some(g) = &state.geometric {
            if g.hidden.dims() != expected_state {
                return Err(ModelError::State(format!(
                    "ConvLSTM state is {:?} but this frame needs {:?} (batch or resolution \
                     changed: reset the state)",
                    g.hidden.dims(),
                    expected_state
                )));
            }
        }
        if let Some(e) = &state.ego {
            if e.hidden.dims()[0] != dims[0] {
                return Err(ModelError::State(format!(
                    "ego-motion state has batch {} but this frame has batch {}",
                    e.hidden.dims()[0],
                    dims[0]
                )));
            }
        }

        let features = self.encoder.forward(frame);
        let filtered = if self.pretrain {
            features
        } else {
            let next = self
                .geometric_filter
                .forward(features, state.geometric.take());
            let hidden = next.hidden.clone();
            state.geometric = Some(next);
            hidden
        };
        let segmentation = self.seg_decoder.forward(filtered.clone());
        let depth = self.depth_decoder.forward(filtered.clone());
        let motion = self.motion_encoder.forward(filtered, flow);
        let camera = self.camera_encoder.forward(motion);
        let ego = if self.pretrain {
            self.ego_motion.step(camera, None).0
        } else {
            let (ego, next) = self.ego_motion.step(camera, state.ego.take());
            state.ego = Some(next);
            ego
        };
        let pose = self.camera_decoder.forward(ego);
        let pose = if state.frames_seen == 0 {
            pose.zeros_like()
        } else {
            pose
        };
        state.frames_seen += 1;
        Ok(StepOutput {
            segmentation,
            depth,
            pose,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    fn clip(b: usize, t: usize, h: usize, w: usize, device: &Device) -> (Tensor<5>, Tensor<5>) {
        let frames = Tensor::random([b, t, 3, h, w], Distribution::Uniform(0.0, 1.0), device);
        let flows = Tensor::random([b, t, 2, h, w], Distribution::Uniform(-2.0, 2.0), device);
        (frames, flows)
    }

    #[test]
    fn seed_config_is_valid_and_tiny_is_valid() {
        SceneFilterConfig::seed().validate().unwrap();
        SceneFilterConfig::tiny(5).validate().unwrap();
    }

    #[test]
    fn the_seed_preset_is_the_shipped_weights_config() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../weights/scenefilter_default.config.json"
        );
        let shipped: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let seed = serde_json::to_value(SceneFilterConfig::seed()).unwrap();
        assert_eq!(seed, shipped);
    }

    #[test]
    fn a_mismatched_config_names_its_field() {
        let config =
            SceneFilterConfig::new().with_ego_motion(EgoMotionConfig::new().with_in_features(100));
        let err = config.validate().unwrap_err().to_string();
        assert!(err.contains("ego_motion.in_features"), "{err}");
    }

    #[test]
    fn sequence_output_shapes_and_identity_first_pose() {
        let device = crate::backend::default_device();
        for pretrain in [false, true] {
            let model = SceneFilterConfig::tiny(5)
                .with_pretrain(pretrain)
                .init(&device)
                .unwrap();
            let (frames, flows) = clip(2, 3, 32, 64, &device);
            let out = model.forward_sequence(frames, flows).unwrap();
            assert_eq!(out.segmentation.dims(), [2, 3, 5, 32, 64]);
            assert_eq!(out.depth.dims(), [2, 3, 1, 32, 64]);
            assert_eq!(out.pose.dims(), [2, 3, 6]);
            let first = out
                .pose
                .clone()
                .slice(s![.., 0])
                .abs()
                .max()
                .into_scalar::<f32>();
            assert_eq!(first, 0.0);
            let later = out.pose.slice(s![.., 1..]).abs().max().into_scalar::<f32>();
            assert!(later > 0.0);
        }
    }

    #[test]
    fn seed_model_shapes_at_small_size() {
        let device = crate::backend::default_device();
        let model = SceneFilterConfig::seed().init(&device).unwrap();
        let mut state = State::new();
        let out = model
            .step(
                &mut state,
                Tensor::zeros([1, 3, 32, 64], &device),
                Tensor::zeros([1, 2, 32, 64], &device),
            )
            .unwrap();
        assert_eq!(out.segmentation.dims(), [1, 22, 32, 64]);
        assert_eq!(out.depth.dims(), [1, 1, 32, 64]);
        assert_eq!(out.pose.dims(), [1, 6]);
        let plain = out.to_plain();
        assert_eq!(plain.class_ids.len(), 32 * 64);
        assert_eq!(plain.depth_m.len(), 32 * 64);
        assert_eq!(plain.pose, vec![[0.0; 6]]);
        assert_eq!(state.frames_seen(), 1);
    }

    #[test]
    fn bad_inputs_are_typed_errors_and_leave_the_state_alone() {
        let device = crate::backend::default_device();
        let model = SceneFilterConfig::tiny(3).init(&device).unwrap();
        let mut state = State::new();
        let ok = |s: &mut State| {
            model.step(
                s,
                Tensor::zeros([1, 3, 32, 64], &device),
                Tensor::zeros([1, 2, 32, 64], &device),
            )
        };
        ok(&mut state).unwrap();
        // Not divisible by 4.
        let err = model
            .step(
                &mut state,
                Tensor::zeros([1, 3, 30, 64], &device),
                Tensor::zeros([1, 2, 30, 64], &device),
            )
            .unwrap_err();
        assert!(
            matches!(err, ModelError::Shape { name: "frame", .. }),
            "{err}"
        );
        // Flow of another size.
        let err = model
            .step(
                &mut state,
                Tensor::zeros([1, 3, 32, 64], &device),
                Tensor::zeros([1, 2, 16, 64], &device),
            )
            .unwrap_err();
        assert!(
            matches!(err, ModelError::Shape { name: "flow", .. }),
            "{err}"
        );
        // Resolution change with a live state.
        let err = model
            .step(
                &mut state,
                Tensor::zeros([1, 3, 64, 64], &device),
                Tensor::zeros([1, 2, 64, 64], &device),
            )
            .unwrap_err();
        assert!(matches!(err, ModelError::State(_)), "{err}");
        assert_eq!(state.frames_seen(), 1);
        state.reset();
        assert!(state.is_empty());
        ok(&mut state).unwrap();
    }
}
