//! Pairing camera frames with their optical flow by header stamp.
//!
//! A camera frame and a flow image are a pair when their stamps differ by at most
//! `sync_slop`. Either may arrive first; each waits at most `flow_timeout` for the other.
//! A camera frame whose flow does not come in time is released with no flow
//! ([`MissingFlow::Zero`]: the pipeline runs it with zero flow) or dropped
//! ([`MissingFlow::Skip`]), and counted. When a frame is paired, every pending frame with
//! an earlier stamp is released first (flows arrive in order, so theirs is lost), so
//! frames leave in stamp order. Memory is bounded: at most [`MAX_PENDING`] of each kind.
//!
//! With `flow_source` internal nothing waits (the pipeline computes the flow) and flows
//! are ignored; with auto a camera frame waits for its flow only while flows arrive (one
//! came within [`AUTO_FLOW_RECENT`]), else it leaves at once and the pipeline computes it.
//!
//! The synchroniser does no I/O and reads no clock: callers pass `now`, so it is tested
//! deterministically and the DDS receive tasks only lock it briefly.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use crate::params::{FlowSource, MissingFlow};

/// Most camera frames and most flows held while waiting for their partner.
pub const MAX_PENDING: usize = 8;

/// With `flow_source` auto, camera frames wait for flow while one arrived this recently.
pub const AUTO_FLOW_RECENT: Duration = Duration::from_secs(1);

/// Settings (a copy of the runtime parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyncConfig {
    pub slop: Duration,
    pub timeout: Duration,
    pub missing_flow: MissingFlow,
    /// A camera frame stamped more than this before one that waits starts a new stream.
    pub reorder_window: Duration,
    pub flow_source: FlowSource,
}

/// A camera frame leaving the synchroniser, with its flow if one was paired.
#[derive(Debug, Clone, PartialEq)]
pub struct Paired<C, F> {
    pub camera: C,
    pub stamp_ns: i64,
    pub flow: Option<F>,
    /// When the camera frame arrived (latency is measured from here).
    pub received: Instant,
}

/// What happened to inputs, for diagnostics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SyncCounters {
    pub cameras: u64,
    pub flows: u64,
    pub paired: u64,
    /// Released without flow (missing_flow = zero).
    pub missing_flow_zero: u64,
    /// Dropped for lack of flow (missing_flow = skip).
    pub missing_flow_skipped: u64,
    /// Flows that never met their camera frame (timed out or pushed out).
    pub flow_unmatched: u64,
    /// Camera frames pushed out of a full queue.
    pub camera_overflow: u64,
    /// A camera frame with the stamp of one already waiting.
    pub duplicate_camera: u64,
    /// A flow with the stamp of one already waiting.
    pub duplicate_flow: u64,
    /// Released without flow for the pipeline to compute it (flow_source internal or auto).
    pub flow_to_compute: u64,
    /// Flows received with flow_source internal (not used).
    pub flow_ignored: u64,
}

struct Pending<T> {
    stamp_ns: i64,
    item: T,
    arrived: Instant,
}

/// The camera/flow synchroniser.
pub struct Synchronizer<C, F> {
    config: SyncConfig,
    cameras: VecDeque<Pending<C>>,
    flows: VecDeque<Pending<F>>,
    counters: SyncCounters,
    /// When the last flow arrived.
    last_flow: Option<Instant>,
}

impl<C, F> Synchronizer<C, F> {
    pub fn new(config: SyncConfig) -> Self {
        Synchronizer {
            config,
            cameras: VecDeque::new(),
            flows: VecDeque::new(),
            counters: SyncCounters::default(),
            last_flow: None,
        }
    }

    pub fn set_config(&mut self, config: SyncConfig) {
        self.config = config;
    }

    pub fn config(&self) -> SyncConfig {
        self.config
    }

    pub fn counters(&self) -> SyncCounters {
        self.counters
    }

    /// Items waiting (cameras, flows).
    pub fn pending(&self) -> (usize, usize) {
        (self.cameras.len(), self.flows.len())
    }

    fn within_slop(&self, a: i64, b: i64) -> bool {
        (a as i128 - b as i128).unsigned_abs() <= self.config.slop.as_nanos()
    }

    /// Releases a camera frame without flow, per the missing-flow policy.
    fn release_unpaired(&mut self, p: Pending<C>, out: &mut Vec<Paired<C, F>>) {
        if self.config.flow_source != FlowSource::Topic {
            self.counters.flow_to_compute += 1;
            out.push(Paired {
                camera: p.item,
                stamp_ns: p.stamp_ns,
                flow: None,
                received: p.arrived,
            });
            return;
        }
        match self.config.missing_flow {
            MissingFlow::Zero => {
                self.counters.missing_flow_zero += 1;
                out.push(Paired {
                    camera: p.item,
                    stamp_ns: p.stamp_ns,
                    flow: None,
                    received: p.arrived,
                });
            }
            MissingFlow::Skip => self.counters.missing_flow_skipped += 1,
        }
    }

    /// Releases waiting cameras stamped before `stamp_ns` (their flow will not come).
    fn release_older_than(&mut self, stamp_ns: i64, out: &mut Vec<Paired<C, F>>) {
        while let Some(pos) = self.cameras.iter().position(|c| c.stamp_ns < stamp_ns) {
            if let Some(p) = self.cameras.remove(pos) {
                self.release_unpaired(p, out);
            }
        }
    }

    /// Releases waiting cameras stamped more than the reorder window after `stamp_ns`: a
    /// camera that far back starts a new stream (a bag that loops, a restarted source), and
    /// the old stream's frames must leave before the new one's, or the pipeline would see
    /// the stamps jump back twice.
    fn release_previous_stream(&mut self, stamp_ns: i64, out: &mut Vec<Paired<C, F>>) {
        let window = i128::try_from(self.config.reorder_window.as_nanos()).unwrap_or(i128::MAX);
        let ahead = |c: &Pending<C>| c.stamp_ns as i128 - stamp_ns as i128 > window;
        while let Some(pos) = self.cameras.iter().position(ahead) {
            if let Some(p) = self.cameras.remove(pos) {
                self.release_unpaired(p, out);
            }
        }
    }

    /// A camera frame arrived. Returns the frames ready to run, in stamp order within a
    /// stream.
    pub fn push_camera(&mut self, stamp_ns: i64, camera: C, now: Instant) -> Vec<Paired<C, F>> {
        self.counters.cameras += 1;
        let mut out = self.poll(now);
        if self.cameras.iter().any(|c| c.stamp_ns == stamp_ns) {
            self.counters.duplicate_camera += 1;
            return out;
        }
        self.release_previous_stream(stamp_ns, &mut out);
        // The flow closest in stamp within the slop.
        let best = self
            .flows
            .iter()
            .enumerate()
            .filter(|(_, f)| self.within_slop(f.stamp_ns, stamp_ns))
            .min_by_key(|(_, f)| (f.stamp_ns as i128 - stamp_ns as i128).unsigned_abs())
            .map(|(i, _)| i);
        if let Some(i) = best {
            let flow = self.flows.remove(i).map(|f| f.item);
            // Flows stamped earlier than this one can no longer meet a camera in order.
            let before = self.flows.len();
            self.flows.retain(|f| f.stamp_ns > stamp_ns);
            self.counters.flow_unmatched += (before - self.flows.len()) as u64;
            self.release_older_than(stamp_ns, &mut out);
            self.counters.paired += 1;
            out.push(Paired {
                camera,
                stamp_ns,
                flow,
                received: now,
            });
            return out;
        }
        if self.config.timeout.is_zero() || !self.waits_for_flow(now) {
            self.release_unpaired(
                Pending {
                    stamp_ns,
                    item: camera,
                    arrived: now,
                },
                &mut out,
            );
            return out;
        }
        if self.cameras.len() >= MAX_PENDING {
            // Newest wins: the oldest waiting frame goes without flow.
            if let Some(oldest) = self.cameras.pop_front() {
                self.counters.camera_overflow += 1;
                self.release_unpaired(oldest, &mut out);
            }
        }
        self.cameras.push_back(Pending {
            stamp_ns,
            item: camera,
            arrived: now,
        });
        out
    }

    /// Whether a camera frame without its flow yet waits for it.
    fn waits_for_flow(&self, now: Instant) -> bool {
        match self.config.flow_source {
            FlowSource::Topic => true,
            FlowSource::Internal => false,
            FlowSource::Auto => self
                .last_flow
                .is_some_and(|t| now.saturating_duration_since(t) < AUTO_FLOW_RECENT),
        }
    }

    /// A flow image arrived. Returns the frames ready to run, in stamp order.
    pub fn push_flow(&mut self, stamp_ns: i64, flow: F, now: Instant) -> Vec<Paired<C, F>> {
        self.counters.flows += 1;
        let mut out = self.poll(now);
        if self.config.flow_source == FlowSource::Internal {
            self.counters.flow_ignored += 1;
            return out;
        }
        self.last_flow = Some(now);
        let best = self
            .cameras
            .iter()
            .enumerate()
            .filter(|(_, c)| self.within_slop(c.stamp_ns, stamp_ns))
            .min_by_key(|(_, c)| (c.stamp_ns as i128 - stamp_ns as i128).unsigned_abs())
            .map(|(i, _)| i);
        if let Some(i) = best {
            if let Some(cam) = self.cameras.remove(i) {
                self.release_older_than(cam.stamp_ns, &mut out);
                self.counters.paired += 1;
                out.push(Paired {
                    camera: cam.item,
                    stamp_ns: cam.stamp_ns,
                    flow: Some(flow),
                    received: cam.arrived,
                });
            }
            return out;
        }
        if self.flows.iter().any(|f| f.stamp_ns == stamp_ns) {
            self.counters.duplicate_flow += 1;
            return out;
        }
        if self.flows.len() >= MAX_PENDING {
            self.flows.pop_front();
            self.counters.flow_unmatched += 1;
        }
        self.flows.push_back(Pending {
            stamp_ns,
            item: flow,
            arrived: now,
        });
        out
    }

    /// Releases what has waited longer than the timeout. Call it periodically.
    pub fn poll(&mut self, now: Instant) -> Vec<Paired<C, F>> {
        let timeout = self.config.timeout;
        let expired = |arrived: Instant| now.saturating_duration_since(arrived) >= timeout;
        let mut out = Vec::new();
        while self.cameras.front().is_some_and(|c| expired(c.arrived)) {
            if let Some(p) = self.cameras.pop_front() {
                self.release_unpaired(p, &mut out);
            }
        }
        let before = self.flows.len();
        self.flows.retain(|f| !expired(f.arrived));
        self.counters.flow_unmatched += (before - self.flows.len()) as u64;
        out.sort_by_key(|p| p.stamp_ns);
        out
    }

    /// Releases everything waiting (shutdown, end of a bag).
    pub fn flush(&mut self) -> Vec<Paired<C, F>> {
        let mut out = Vec::new();
        while let Some(p) = self.cameras.pop_front() {
            self.release_unpaired(p, &mut out);
        }
        self.counters.flow_unmatched += self.flows.len() as u64;
        self.flows.clear();
        out.sort_by_key(|p| p.stamp_ns);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    fn sync(policy: MissingFlow) -> Synchronizer<&'static str, &'static str> {
        Synchronizer::new(SyncConfig {
            slop: Duration::from_millis(2),
            timeout: Duration::from_millis(50),
            missing_flow: policy,
            reorder_window: Duration::from_millis(250),
            flow_source: FlowSource::Topic,
        })
    }

    fn stamps<C, F>(v: &[Paired<C, F>]) -> Vec<(i64, bool)> {
        v.iter().map(|p| (p.stamp_ns, p.flow.is_some())).collect()
    }

    #[test]
    fn pairs_either_order_within_slop() {
        let t0 = Instant::now();
        let mut s = sync(MissingFlow::Zero);
        assert!(s.push_camera(100 * MS, "c1", t0).is_empty());
        let out = s.push_flow(101 * MS, "f1", t0);
        assert_eq!(stamps(&out), vec![(100 * MS, true)]);
        assert_eq!(out[0].flow, Some("f1"));
        // Flow first, then camera.
        assert!(s.push_flow(200 * MS, "f2", t0).is_empty());
        let out = s.push_camera(200 * MS, "c2", t0);
        assert_eq!(out[0].camera, "c2");
        assert_eq!(out[0].flow, Some("f2"));
        // Outside the slop: no pair.
        assert!(s.push_flow(305 * MS, "f3", t0).is_empty());
        assert!(s.push_camera(300 * MS, "c3", t0).is_empty());
        assert_eq!(s.counters().paired, 2);
        assert_eq!(s.pending(), (1, 1));
    }

    #[test]
    fn timeout_releases_with_zero_flow_or_skips() {
        let t0 = Instant::now();
        let later = t0 + Duration::from_millis(60);
        let mut zero = sync(MissingFlow::Zero);
        zero.push_camera(0, "c", t0);
        assert!(zero.poll(t0 + Duration::from_millis(10)).is_empty());
        assert_eq!(stamps(&zero.poll(later)), vec![(0, false)]);
        assert_eq!(zero.counters().missing_flow_zero, 1);

        let mut skip = sync(MissingFlow::Skip);
        skip.push_camera(0, "c", t0);
        assert!(skip.poll(later).is_empty());
        assert_eq!(skip.counters().missing_flow_skipped, 1);
        assert_eq!(skip.pending(), (0, 0));
    }

    #[test]
    fn a_pair_releases_older_waiting_frames_first() {
        let t0 = Instant::now();
        let mut s = sync(MissingFlow::Zero);
        s.push_camera(100 * MS, "c1", t0);
        s.push_camera(200 * MS, "c2", t0);
        let out = s.push_flow(200 * MS, "f2", t0);
        assert_eq!(stamps(&out), vec![(100 * MS, false), (200 * MS, true)]);
        // A stale flow that arrives after its camera left is dropped when it expires.
        s.push_flow(100 * MS, "late", t0);
        s.poll(t0 + Duration::from_millis(60));
        assert_eq!(s.counters().flow_unmatched, 1);
    }

    #[test]
    fn duplicates_and_bounded_queues_are_counted() {
        let t0 = Instant::now();
        let mut s = sync(MissingFlow::Skip);
        s.push_camera(5, "a", t0);
        s.push_camera(5, "b", t0);
        assert_eq!(s.counters().duplicate_camera, 1);
        for i in 0..(MAX_PENDING as i64 + 3) {
            s.push_camera(1000 * MS + i * 100 * MS, "c", t0);
            s.push_flow(-(1000 * MS) - i * 100 * MS, "f", t0);
        }
        let (c, f) = s.pending();
        assert!(c <= MAX_PENDING && f <= MAX_PENDING);
        assert_eq!(s.counters().camera_overflow, 4);
        assert_eq!(s.counters().flow_unmatched, 3);
        assert!(s.flush().is_empty()); // skip policy: nothing released
    }

    #[test]
    fn zero_timeout_never_waits() {
        let t0 = Instant::now();
        let mut s: Synchronizer<u8, u8> = Synchronizer::new(SyncConfig {
            slop: Duration::ZERO,
            timeout: Duration::ZERO,
            missing_flow: MissingFlow::Zero,
            reorder_window: Duration::from_millis(250),
            flow_source: FlowSource::Topic,
        });
        assert_eq!(s.push_camera(1, 1, t0).len(), 1);
    }

    fn sync_from(source: FlowSource) -> Synchronizer<&'static str, &'static str> {
        let mut s = sync(MissingFlow::Skip);
        let mut c = s.config();
        c.flow_source = source;
        s.set_config(c);
        s
    }

    #[test]
    fn internal_never_waits_and_ignores_flows() {
        let t0 = Instant::now();
        let mut s = sync_from(FlowSource::Internal);
        assert!(s.push_flow(100 * MS, "f", t0).is_empty());
        // Even with its flow waiting, the camera leaves at once without it.
        assert_eq!(
            stamps(&s.push_camera(100 * MS, "c", t0)),
            vec![(100 * MS, false)]
        );
        let c = s.counters();
        assert_eq!(
            (c.flow_ignored, c.flow_to_compute, c.missing_flow_skipped),
            (1, 1, 0)
        );
        assert_eq!(s.pending(), (0, 0));
    }

    #[test]
    fn auto_waits_only_while_flows_arrive() {
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        let mut s = sync_from(FlowSource::Auto);
        // No flow seen yet: the camera leaves at once, for the pipeline to compute it.
        assert_eq!(stamps(&s.push_camera(0, "c0", t0)), vec![(0, false)]);
        // Flows start: the next camera waits for its flow and pairs.
        assert!(s.push_flow(100 * MS, "f1", ms(100)).is_empty());
        assert_eq!(
            stamps(&s.push_camera(100 * MS, "c1", ms(101))),
            vec![(100 * MS, true)]
        );
        assert!(s.push_camera(200 * MS, "c2", ms(200)).is_empty());
        // Its flow never comes: released after the timeout without it (skip does not
        // apply: the pipeline computes the flow).
        assert_eq!(stamps(&s.poll(ms(260))), vec![(200 * MS, false)]);
        // Over a second without flow: cameras no longer wait.
        assert_eq!(
            stamps(&s.push_camera(1200 * MS, "c3", ms(1200))),
            vec![(1200 * MS, false)]
        );
        assert_eq!(s.counters().flow_to_compute, 3);
        assert_eq!(s.counters().missing_flow_skipped, 0);
    }

    #[test]
    fn a_stream_that_starts_again_leaves_after_the_old_one() {
        let t0 = Instant::now();
        let mut s = sync(MissingFlow::Zero);
        // The last frame of a pass waits for its flow when the bag starts again.
        assert!(s.push_camera(900 * MS, "last", t0).is_empty());
        let out = s.push_camera(0, "first", t0);
        assert_eq!(stamps(&out), vec![(900 * MS, false)]);
        assert_eq!(stamps(&s.push_flow(0, "f0", t0)), vec![(0, true)]);
        // Within the reorder window a later frame keeps waiting for its flow.
        assert!(s.push_camera(200 * MS, "b", t0).is_empty());
        assert!(s.push_camera(100 * MS, "a", t0).is_empty());
        assert_eq!(s.pending(), (2, 0));
    }
}
