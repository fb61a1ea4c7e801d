//! Pose sinks: where the tracker's per-frame output goes. [`PoseSink`] takes one
//! [`PoseReport`] per processed frame on the tracker thread; the implementations write our
//! prediction JSON lines ([`jsonl::JsonlSink`], what `icaps eval` scores), one TUM trajectory
//! per object ([`tum::TumSink`]), keep the reports in memory ([`memory::MemorySink`]), send
//! them to the robot as JSON datagrams ([`udp::UdpSink`]) or as ROS 2 `PoseStamped` topics over
//! Zenoh (`zenoh::ZenohSink`, feature `zenoh`; the wire layout in [`ros2`]). [`spec::SinkSpec`]
//! parses `--sink` values and [`fanout::FanOut`] feeds several sinks.

pub mod fanout;
pub mod jsonl;
pub mod memory;
pub mod ros2;
pub mod spec;
pub mod tum;
pub mod udp;
#[cfg(feature = "zenoh")]
pub mod zenoh;

#[cfg(feature = "zenoh")]
pub use self::zenoh::ZenohSink;
pub use fanout::FanOut;
pub use jsonl::JsonlSink;
pub use memory::MemorySink;
pub use spec::{SinkContext, SinkSpec};
pub use tum::TumSink;
pub use udp::UdpSink;

use crate::Category;
use crate::frame::{DepthFrame, NAME_CAPACITY};
use crate::geometry::ObjectPose;
use crate::pipeline::telemetry::Stage;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Duration;

/// Most objects one report carries.
pub const MAX_TRACKED: usize = 8;

/// Longest shape latent a report carries.
pub const MAX_LATENT_DIM: usize = 128;

/// Bytes of an object's state name.
pub const STATE_CAPACITY: usize = 24;

/// Time the tracker spent on one object in one frame, per stage, milliseconds (0 = did not run).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageTimings {
    pub crop_ms: f32,
    pub encode_ms: f32,
    pub similarity_ms: f32,
    pub filter_ms: f32,
    pub refine_ms: f32,
    /// Everything spent on this object, the stages above included.
    pub total_ms: f32,
}

impl StageTimings {
    /// Add `duration` to `stage`'s time. Stages outside an object's work (capture, queue,
    /// publish, the frame totals) go to `total_ms`. Allocation-free.
    pub fn add(&mut self, stage: Stage, duration: Duration) {
        let ms = (duration.as_secs_f64() * 1e3) as f32;
        let slot = match stage {
            Stage::Crop => &mut self.crop_ms,
            Stage::Encode => &mut self.encode_ms,
            Stage::Similarity => &mut self.similarity_ms,
            Stage::Filter => &mut self.filter_ms,
            Stage::Refine => &mut self.refine_ms,
            Stage::Capture | Stage::Queue | Stage::Track | Stage::Publish | Stage::Total => {
                &mut self.total_ms
            }
        };
        *slot += ms;
    }
}

/// One tracked object's estimate in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackedObject {
    /// The track's id (the detector's track hint it was started on, when there is one).
    pub track_id: u32,
    pub category: Category,
    /// `camera_from_object` with the size (box diagonal, metres).
    pub camera_from_object: ObjectPose,
    /// Side lengths of the estimated box along the object axes, metres.
    pub extents_m: [f32; 3],
    /// The tracker's confidence in `[0, 1]`.
    pub confidence: f32,
    /// The track's state, e.g. `tracking` or `lost` (the tracker's names).
    pub state: heapless::String<STATE_CAPACITY>,
    /// The shape latent, empty when the tracker has none.
    #[serde(default, skip_serializing_if = "no_latent")]
    pub latent: heapless::Vec<f32, MAX_LATENT_DIM>,
    pub timings: StageTimings,
    /// Whether shape and pose refinement was due on this frame but left out to stay in budget.
    pub skipped_refinement: bool,
}

/// Whether an object has no latent (its `latent` is left out of JSON).
fn no_latent(latent: &heapless::Vec<f32, MAX_LATENT_DIM>) -> bool {
    latent.is_empty()
}

/// The tracker's output for one frame: what every sink receives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseReport {
    /// The frame's source sequence number ([`DepthFrame::index`]).
    pub frame_index: u64,
    /// The frame's name ([`DepthFrame::name`]).
    pub name: heapless::String<NAME_CAPACITY>,
    /// The frame's capture time, seconds ([`DepthFrame::timestamp_s`]).
    pub timestamp_s: f64,
    /// The objects with an estimate in this frame.
    pub objects: heapless::Vec<TrackedObject, MAX_TRACKED>,
    /// Time of the whole [`crate::pipeline::FrameProcessor::process`] call, milliseconds (set
    /// by the pipeline).
    pub track_ms: f32,
}

impl PoseReport {
    /// An empty report for `frame` (index, name, timestamp; no objects). Allocation-free.
    pub fn for_frame(frame: &DepthFrame) -> Self {
        PoseReport {
            frame_index: frame.index,
            name: frame.name.clone(),
            timestamp_s: frame.timestamp_s,
            objects: heapless::Vec::new(),
            track_ms: 0.0,
        }
    }
}

/// Why a sink could not write.
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    /// A file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A report cannot be written in the sink's format (e.g. a frame index beyond the format's
    /// range).
    #[error("{path}: frame {frame}: {what}")]
    Unrepresentable {
        path: PathBuf,
        frame: u64,
        what: &'static str,
    },
    /// A network address could not be resolved, or a socket not bound or connected (at
    /// opening; sends that fail while running are counted, not errors).
    #[error("{endpoint}: {source}")]
    Network {
        endpoint: String,
        source: std::io::Error,
    },
    /// A report's datagram would be longer than the sink's bound.
    #[error("{endpoint}: frame {frame}: the datagram would exceed the {max_bytes}-byte bound")]
    Oversize {
        endpoint: String,
        frame: u64,
        max_bytes: usize,
    },
    /// The middleware (Zenoh) could not open a session or declare a publisher, or its thread
    /// failed.
    #[error("{endpoint}: {message}")]
    Middleware { endpoint: String, message: String },
    /// A sink specification (`--sink SPEC`) or a sink option is invalid or names a sink this
    /// build does not have.
    #[error("sink {spec:?}: {why}")]
    Spec { spec: String, why: String },
}

/// A consumer of the tracker's output, called on the tracker thread.
pub trait PoseSink: Send {
    /// Take one frame's report.
    ///
    /// # Errors
    /// A [`SinkError`]; the pipeline stops on the first one.
    fn publish(&mut self, out: &PoseReport) -> Result<(), SinkError>;

    /// The stream has ended: flush and close.
    ///
    /// # Errors
    /// A [`SinkError`] when flushing fails.
    fn finish(&mut self) -> Result<(), SinkError>;
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    /// A report with one object per given track id.
    pub(crate) fn report(frame: u64, tracks: &[u32]) -> PoseReport {
        let mut f = DepthFrame::new(1, 1);
        f.index = frame;
        f.timestamp_s = frame as f64 / 30.0;
        f.set_name(format_args!("scene_2/{frame:04}"));
        let mut r = PoseReport::for_frame(&f);
        for &t in tracks {
            let mut state = heapless::String::new();
            state.push_str("tracking").unwrap();
            r.objects
                .push(TrackedObject {
                    track_id: t,
                    category: Category::Can,
                    camera_from_object: ObjectPose::new(
                        UnitQuaternion::from_euler_angles(0.1 * t as f32, 0.2, 0.3),
                        Vector3::new(0.1, -0.05, 0.7 + 0.01 * frame as f32),
                        0.2,
                    ),
                    extents_m: [0.08, 0.16, 0.08],
                    confidence: 0.9,
                    state,
                    latent: heapless::Vec::from_slice(&[0.5, -0.25]).unwrap(),
                    timings: StageTimings {
                        total_ms: 4.5,
                        ..StageTimings::default()
                    },
                    skipped_refinement: false,
                })
                .unwrap();
        }
        r
    }

    #[test]
    fn report_round_trips_through_json() {
        let r = report(3, &[1, 2]);
        assert_eq!(r.name.as_str(), "scene_2/0003");
        let text = serde_json::to_string(&r).unwrap();
        let back: PoseReport = serde_json::from_str(&text).unwrap();
        assert_eq!(back, r);
        let mut no_latent = r.clone();
        no_latent.objects[0].latent.clear();
        assert!(
            !serde_json::to_string(&no_latent.objects[0])
                .unwrap()
                .contains("latent")
        );
    }

    #[test]
    fn stage_timings_add_up() {
        let mut t = StageTimings::default();
        t.add(Stage::Encode, Duration::from_micros(1500));
        t.add(Stage::Encode, Duration::from_micros(500));
        t.add(Stage::Track, Duration::from_millis(3));
        assert_eq!(t.encode_ms, 2.0);
        assert_eq!(t.total_ms, 3.0);
        assert_eq!(t.crop_ms, 0.0);
    }
}
