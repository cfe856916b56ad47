//! The node's health as `diagnostic_msgs/DiagnosticArray` (about once a second): latency
//! percentiles (camera frame received to outputs published) and the network's step time,
//! input and output rates, frames dropped and rejected by cause, repairs and resets.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use scenefilter_msgs::std_msgs::Header;

use crate::pipeline::PipelineCounters;
use crate::slot::SlotCounters;
use crate::sync::SyncCounters;

/// The `p`-th percentile (0..=100) of `values` by nearest rank; `None` when empty.
pub fn percentile(values: &[f64], p: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

/// Most latency samples kept per window, so memory stays bounded.
const MAX_SAMPLES: usize = 4096;

/// Everything counted since the start, and the samples of the current window.
#[derive(Debug)]
pub struct Diagnostics {
    name: String,
    hardware_id: String,
    window_start: Instant,
    window_inputs: u64,
    window_outputs: u64,
    latencies_s: Vec<f64>,
    step_times_s: Vec<f64>,
    outputs_total: u64,
    publish_errors: u64,
}

/// Everything outside this module that feeds a report.
#[derive(Debug, Clone, Default)]
pub struct Sources {
    pub sync: SyncCounters,
    pub slot: SlotCounters,
    pub pipeline: PipelineCounters,
    /// Image outputs skipped because nobody subscribed.
    pub unsubscribed_skips: u64,
    /// Pose, odometry and tf messages not published because nobody reads them.
    pub unread_state_skips: u64,
}

impl Diagnostics {
    pub fn new(name: impl Into<String>, hardware_id: impl Into<String>) -> Self {
        Diagnostics {
            name: name.into(),
            hardware_id: hardware_id.into(),
            window_start: Instant::now(),
            window_inputs: 0,
            window_outputs: 0,
            latencies_s: Vec::new(),
            step_times_s: Vec::new(),
            outputs_total: 0,
            publish_errors: 0,
        }
    }

    /// A camera frame arrived.
    pub fn input(&mut self) {
        self.window_inputs += 1;
    }

    /// A frame's outputs were published `latency` after its camera frame arrived.
    pub fn output(&mut self, latency: Duration, step_time: Duration) {
        self.window_outputs += 1;
        self.outputs_total += 1;
        if self.latencies_s.len() < MAX_SAMPLES {
            self.latencies_s.push(latency.as_secs_f64());
            self.step_times_s.push(step_time.as_secs_f64());
        }
    }

    pub fn publish_error(&mut self) {
        self.publish_errors += 1;
    }

    pub fn outputs_total(&self) -> u64 {
        self.outputs_total
    }

    /// The report for the window since the last one; starts a new window.
    pub fn report(&mut self, stamp: Time, sources: &Sources) -> DiagnosticArray {
        let now = Instant::now();
        let window = now
            .duration_since(self.window_start)
            .as_secs_f64()
            .max(1e-9);
        let mut values: Vec<KeyValue> = Vec::new();
        let mut kv = |key: &str, value: String| {
            values.push(KeyValue {
                key: key.to_owned(),
                value,
            })
        };
        kv("window_s", format!("{window:.3}"));
        kv(
            "input_rate_hz",
            format!("{:.2}", self.window_inputs as f64 / window),
        );
        kv(
            "output_rate_hz",
            format!("{:.2}", self.window_outputs as f64 / window),
        );
        for (label, samples) in [
            ("latency", &self.latencies_s),
            ("step_time", &self.step_times_s),
        ] {
            for p in [50.0, 90.0, 99.0] {
                if let Some(v) = percentile(samples, p) {
                    kv(&format!("{label}_p{p:.0}_ms"), format!("{:.2}", v * 1e3));
                }
            }
        }
        let s = &sources.sync;
        kv("frames_in", s.cameras.to_string());
        kv("flows_in", s.flows.to_string());
        kv("frames_out", self.outputs_total.to_string());
        kv("frames_processed", sources.pipeline.processed.to_string());
        let mut drops: BTreeMap<&str, u64> = BTreeMap::new();
        drops.insert("newest_wins", sources.slot.dropped);
        drops.insert("missing_flow_skipped", s.missing_flow_skipped);
        drops.insert("camera_queue_full", s.camera_overflow);
        drops.insert("duplicate_in_sync", s.duplicate_camera);
        for (cause, n) in &drops {
            kv(&format!("dropped.{cause}"), n.to_string());
        }
        kv("missing_flow_zero", s.missing_flow_zero.to_string());
        kv("flow_unmatched", s.flow_unmatched.to_string());
        for (cause, n) in &sources.pipeline.rejected {
            kv(&format!("rejected.{cause}"), n.to_string());
        }
        for (cause, n) in &sources.pipeline.repaired {
            kv(&format!("repaired.{cause}"), n.to_string());
        }
        // Which flow the frames ran with: the last frame's source, and counts by source.
        if let Some(last) = sources.pipeline.last_flow_source {
            kv("flow_source", last.to_owned());
        }
        for (source, n) in &sources.pipeline.flow_sources {
            kv(&format!("flow_source.{source}"), n.to_string());
        }
        kv("flow_to_compute", s.flow_to_compute.to_string());
        kv("flow_ignored", s.flow_ignored.to_string());
        for (cause, n) in &sources.pipeline.resets {
            kv(&format!("resets.{cause}"), n.to_string());
        }
        kv("resets", sources.pipeline.resets_total().to_string());
        kv(
            "unsubscribed_image_skips",
            sources.unsubscribed_skips.to_string(),
        );
        kv("unread_state_skips", sources.unread_state_skips.to_string());
        kv("publish_errors", self.publish_errors.to_string());

        let dropped: u64 = drops.values().sum();
        let rejected = sources.pipeline.rejected_total();
        let (level, message) = if self.window_inputs > 0 && self.window_outputs == 0 {
            (
                DiagnosticStatus::WARN,
                "frames arrive but none were output".to_owned(),
            )
        } else if dropped + rejected > 0 {
            (
                DiagnosticStatus::OK,
                format!("running; {dropped} dropped, {rejected} rejected since start"),
            )
        } else {
            (DiagnosticStatus::OK, "running".to_owned())
        };
        self.window_start = now;
        self.window_inputs = 0;
        self.window_outputs = 0;
        self.latencies_s.clear();
        self.step_times_s.clear();
        DiagnosticArray {
            header: Header::new(stamp, ""),
            status: vec![DiagnosticStatus {
                level,
                name: self.name.clone(),
                message,
                hardware_id: self.hardware_id.clone(),
                values,
            }],
        }
    }
}

/// The value of `key` in the first status of `array`.
pub fn value<'a>(array: &'a DiagnosticArray, key: &str) -> Option<&'a str> {
    array
        .status
        .first()?
        .values
        .iter()
        .find(|kv| kv.key == key)
        .map(|kv| kv.value.as_str())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_by_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 50.0), Some(50.0));
        assert_eq!(percentile(&v, 90.0), Some(90.0));
        assert_eq!(percentile(&v, 99.0), Some(99.0));
        assert_eq!(percentile(&[3.0], 99.0), Some(3.0));
        assert_eq!(percentile(&[], 50.0), None);
    }

    #[test]
    fn report_carries_counts_and_starts_a_new_window() {
        let mut d = Diagnostics::new("scenefilter: perception", "/scenefilter");
        for i in 0..10 {
            d.input();
            d.output(Duration::from_millis(10 + i), Duration::from_millis(5));
        }
        let mut sources = Sources::default();
        sources.slot.dropped = 3;
        sources.pipeline.rejected.insert("camera_encoding", 2);
        sources.pipeline.resets.insert("gap", 1);
        let a = d.report(Time::default(), &sources);
        assert_eq!(value(&a, "dropped.newest_wins"), Some("3"));
        assert_eq!(value(&a, "rejected.camera_encoding"), Some("2"));
        assert_eq!(value(&a, "resets"), Some("1"));
        assert_eq!(value(&a, "latency_p50_ms"), Some("14.00"));
        assert_eq!(value(&a, "frames_out"), Some("10"));
        let b = d.report(Time::default(), &sources);
        assert_eq!(
            value(&b, "latency_p50_ms"),
            None,
            "new window has no samples"
        );
        assert_eq!(b.status[0].level, DiagnosticStatus::OK);
    }
}
