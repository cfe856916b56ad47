//! The state the receive side (tokio), the inference thread and the housekeeping share.

use std::sync::atomic::{AtomicBool, AtomicU64};
use std::sync::{Arc, Mutex};

use scenefilter_msgs::sensor_msgs::{CameraInfo, Image};

use super::param_services::LiveParams;
use super::sink::{Audience, DdsSink};
use crate::diagnostics::Diagnostics;
use crate::pipeline::PipelineCounters;
use crate::prepare::PreparedFrame;
use crate::reject::Reject;
use crate::slot::LatestSlot;
use crate::sync::{Paired, Synchronizer};

/// A pair as the preparing thread hands it to the inference thread.
pub(super) struct Prepared {
    pub(super) pair: Paired<Image, Image>,
    pub(super) frame: Result<PreparedFrame, Reject>,
}

/// State shared between the tokio side and the inference thread.
pub(super) struct Shared {
    /// Paired inputs, to the preparing thread.
    pub(super) slot: LatestSlot<Paired<Image, Image>>,
    /// Prepared frames, to the inference thread.
    pub(super) prepared: LatestSlot<Prepared>,
    pub(super) sync: Mutex<Synchronizer<Image, Image>>,
    pub(super) diagnostics: Mutex<Diagnostics>,
    /// The pipeline's counters as of its last frame.
    pub(super) counters: Mutex<PipelineCounters>,
    /// Messages the receive side could not deserialise, by cause.
    pub(super) receive_rejects: Mutex<std::collections::BTreeMap<&'static str, u64>>,
    pub(super) audience: Audience,
    pub(super) sink: DdsSink,
    pub(super) unsubscribed_skips: AtomicU64,
    pub(super) unread_state_skips: AtomicU64,
    pub(super) live: Arc<LiveParams>,
    pub(super) reset: Arc<AtomicBool>,
    /// The latest `camera_info`: the intrinsics of the Rerun pinhole.
    pub(super) camera_info: Mutex<Option<CameraInfo>>,
}
