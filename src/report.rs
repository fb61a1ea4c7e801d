//! The tracker's per-frame messages, shared by every layer: what a [`FrameProcessor`] writes
//! for each frame ([`PoseReport`], one [`TrackedObject`] per track with an estimate), the
//! stages its time is split into ([`Stage`], [`StageTimings`]), a track's life
//! ([`TrackState`]) and what went wrong without stopping the stream ([`FrameFaults`],
//! [`StepError`]).
//!
//! Everything here has a fixed size: a report holds up to [`MAX_TRACKS`] objects, as many as
//! a stream tracks at once, so every track fits; filling one allocates nothing.

use crate::Category;
use crate::frame::{DepthFrame, NAME_CAPACITY};
use crate::geometry::ObjectPose;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::time::Duration;

/// Most tracks one stream runs, and so most objects one report carries.
pub const MAX_TRACKS: usize = 16;

/// Longest shape latent a report carries.
pub const MAX_LATENT_DIM: usize = 128;

/// A named step of the per-frame work. The pipeline records `Capture`, `Queue`, `Track`,
/// `Publish` and `Total`; a [`FrameProcessor`] reports the stages inside `Track` in
/// each object's [`StageTimings`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// The source producing a frame (read, decode or render), without pacing waits.
    Capture,
    /// From publishing a frame to the tracker starting on it (latency in the exchange).
    Queue,
    /// Cutting and normalising the observation crops.
    Crop,
    /// Running the encoder on the crops.
    Encode,
    /// Codebook similarity and the rotation posterior.
    Similarity,
    /// The rest of the particle filter step (motion, weights, resampling, estimate).
    Filter,
    /// Shape and pose refinement (optional work, skipped when over budget).
    Refine,
    /// The whole [`FrameProcessor::process`] call.
    Track,
    /// Writing the frame's report to the sinks.
    Publish,
    /// From taking a frame out of the exchange to the end of publishing it.
    Total,
}

impl Stage {
    /// Number of stages.
    pub const COUNT: usize = 10;

    /// All stages, in data-flow order.
    pub const ALL: [Stage; Stage::COUNT] = [
        Stage::Capture,
        Stage::Queue,
        Stage::Crop,
        Stage::Encode,
        Stage::Similarity,
        Stage::Filter,
        Stage::Refine,
        Stage::Track,
        Stage::Publish,
        Stage::Total,
    ];

    /// Lower-case name, as in reports.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Capture => "capture",
            Stage::Queue => "queue",
            Stage::Crop => "crop",
            Stage::Encode => "encode",
            Stage::Similarity => "similarity",
            Stage::Filter => "filter",
            Stage::Refine => "refine",
            Stage::Track => "track",
            Stage::Publish => "publish",
            Stage::Total => "total",
        }
    }
}

impl fmt::Display for Stage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Time the tracker spent on one object in one frame, per stage, milliseconds (0 = did not
/// run). The one timing type of the tracker: the observer, the tracker and the report fill it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageTimings {
    pub crop_ms: f32,
    pub encode_ms: f32,
    pub similarity_ms: f32,
    /// Motion model, update, estimate and resampling.
    pub filter_ms: f32,
    /// Shape and pose refinement (0 on frames without).
    pub refine_ms: f32,
    /// Everything spent on this object, the stages above included.
    pub total_ms: f32,
}

impl StageTimings {
    /// The stages a tracker reports per object, in data-flow order.
    pub const STAGES: [Stage; 5] = [
        Stage::Crop,
        Stage::Encode,
        Stage::Similarity,
        Stage::Filter,
        Stage::Refine,
    ];

    fn slot(&mut self, stage: Stage) -> &mut f32 {
        match stage {
            Stage::Crop => &mut self.crop_ms,
            Stage::Encode => &mut self.encode_ms,
            Stage::Similarity => &mut self.similarity_ms,
            Stage::Filter => &mut self.filter_ms,
            Stage::Refine => &mut self.refine_ms,
            Stage::Capture | Stage::Queue | Stage::Track | Stage::Publish | Stage::Total => {
                &mut self.total_ms
            }
        }
    }

    /// Milliseconds of `stage`; the stages outside an object's work (capture, queue, publish,
    /// the frame totals) read `total_ms`.
    pub fn get(&self, stage: Stage) -> f32 {
        // A copy (six floats) lets `slot` name the field once for both directions.
        let mut copy = *self;
        *copy.slot(stage)
    }

    /// Add `duration` to `stage`'s time (stages outside an object's work go to `total_ms`).
    /// Allocation-free.
    pub fn add(&mut self, stage: Stage, duration: Duration) {
        *self.slot(stage) += (duration.as_secs_f64() * 1e3) as f32;
    }
}

/// Where a track is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrackState {
    /// No detection has started it yet.
    Waiting,
    /// Following the object.
    Tracking,
    /// The object was lost; the next detection re-initialises.
    Lost,
}

impl TrackState {
    /// The name used in the outputs: `waiting`, `tracking` or `lost`.
    pub fn name(self) -> &'static str {
        match self {
            TrackState::Waiting => "waiting",
            TrackState::Tracking => "tracking",
            TrackState::Lost => "lost",
        }
    }
}

impl fmt::Display for TrackState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why one track's step failed on one frame. The track keeps the state it had and the stream
/// goes on; the frame's [`FrameFaults`] count it. `Copy`, no text: the tracker keeps the full
/// error for whoever asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepError {
    /// The auto-encoder could not run on the crops.
    Encoder,
    /// LatentNet could not run on the object's points (keyframe refinement).
    LatentNet,
}

impl fmt::Display for StepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            StepError::Encoder => "the encoder failed",
            StepError::LatentNet => "LatentNet failed",
        })
    }
}

/// What went wrong in one frame without stopping the stream. All zero on a good frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameFaults {
    /// Tracks whose step failed (they report no estimate this frame).
    pub step_errors: u32,
    /// The last failed step: its track id and why.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_step_error: Option<(u32, StepError)>,
    /// Estimates that did not fit the report (more than [`MAX_TRACKS`]).
    pub overflow: u32,
}

impl FrameFaults {
    /// Whether nothing went wrong.
    pub fn is_clear(&self) -> bool {
        self.step_errors == 0 && self.overflow == 0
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
    pub state: TrackState,
    /// This frame started the track, or restarted it on a detection (a re-initialisation when
    /// `starts > 1`).
    #[serde(default)]
    pub initialised: bool,
    /// Times the track was started so far, this frame's start included.
    #[serde(default)]
    pub starts: u32,
    /// This frame was a keyframe and shape and pose were refined.
    #[serde(default)]
    pub refined: bool,
    /// The shape latent, empty when the tracker has none.
    #[serde(default, skip_serializing_if = "no_latent")]
    pub latent: heapless::Vec<f32, MAX_LATENT_DIM>,
    pub timings: StageTimings,
    /// Whether shape and pose refinement was due on this frame but left out to stay in budget.
    pub skipped_refinement: bool,
    /// On a keyframe that reached the sanity limits: the refined pose and the pose reported
    /// had it been turned down, for evaluation to tell whether the verdict was right.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keyframe: Option<KeyframeRecord>,
}

/// What a keyframe's refinement proposed and what became of it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KeyframeRecord {
    /// The refined pose (with size) the sanity limits judged.
    pub refined: ObjectPose,
    /// The pose reported when the refinement is turned down (the filter's estimate with the
    /// last accepted keyframe's correction).
    pub fallback: ObjectPose,
    /// Whether the refinement was accepted (and `refined` reported).
    pub accepted: bool,
    /// What the sanity limits judged it by.
    pub checks: RefinementChecks,
}

/// The quantities a keyframe refinement is judged by (see
/// [`crate::tracker::refine::ShapeParams`] for the limits).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RefinementChecks {
    /// How far the centre moved, in object sizes.
    pub shift_sizes: f32,
    /// How far the rotation turned (symmetry-aware), degrees.
    pub turn_deg: f32,
    /// Refined size over the start's.
    pub size_ratio: f32,
    /// Share of the points within the truncation band at the refined pose.
    pub inlier_fraction: f32,
    /// Mean truncated |SDF| of the points at the start pose and at the refined pose, both
    /// with the refined shape (canonical units of the start's size: a metric distance over the
    /// start's size, so both costs compare).
    pub start_cost: f32,
    pub final_cost: f32,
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
    pub objects: heapless::Vec<TrackedObject, MAX_TRACKS>,
    /// What went wrong in this frame without stopping the stream.
    #[serde(default)]
    pub faults: FrameFaults,
    /// Time of the whole [`FrameProcessor::process`] call, milliseconds (set by the pipeline).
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
            faults: FrameFaults::default(),
            track_ms: 0.0,
        }
    }

    /// Empty this report and stamp it with `frame`'s index, name and timestamp, to be filled
    /// again. Allocation-free; called once per frame on the tracker thread.
    pub fn reset_for(&mut self, frame: &DepthFrame) {
        self.frame_index = frame.index;
        self.name.clone_from(&frame.name);
        self.timestamp_s = frame.timestamp_s;
        self.objects.clear();
        self.faults = FrameFaults::default();
        self.track_ms = 0.0;
    }

    /// Add `object`; one that does not fit (more than [`MAX_TRACKS`]) is counted in
    /// [`FrameFaults::overflow`] instead. Allocation-free.
    pub fn push(&mut self, object: TrackedObject) {
        if self.objects.push(object).is_err() {
            self.faults.overflow += 1;
        }
    }

    /// Count a failed step of track `track_id`.
    pub fn step_failed(&mut self, track_id: u32, error: StepError) {
        self.faults.step_errors += 1;
        self.faults.last_step_error = Some((track_id, error));
    }
}

/// The tracker's side of the pipeline: one frame in, one report out.
///
/// Every command runs its frames through one implementation,
/// [`crate::tracker::processor::StreamTracker`]; the pipeline calls it on the tracker thread.
pub trait FrameProcessor {
    /// Process one frame into `report`, which the caller has reset for this frame
    /// ([`PoseReport::reset_for`]). Each object's [`TrackedObject::timings`] carry the stages
    /// inside ([`Stage::Crop`] … [`Stage::Refine`]); the pipeline records them and the rest.
    fn process(&mut self, frame: &DepthFrame, report: &mut PoseReport);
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
            r.push(object(t, frame));
        }
        r
    }

    /// A tracked can with track id `track`, a little further away on each frame.
    pub(crate) fn object(track: u32, frame: u64) -> TrackedObject {
        TrackedObject {
            track_id: track,
            category: Category::Can,
            camera_from_object: ObjectPose::new(
                UnitQuaternion::from_euler_angles(0.1 * track as f32, 0.2, 0.3),
                Vector3::new(0.1, -0.05, 0.7 + 0.01 * frame as f32),
                0.2,
            ),
            extents_m: [0.08, 0.16, 0.08],
            confidence: 0.9,
            state: TrackState::Tracking,
            initialised: frame == 0,
            starts: 1,
            refined: false,
            latent: heapless::Vec::from_slice(&[0.5, -0.25]).unwrap(),
            timings: StageTimings {
                total_ms: 4.5,
                ..StageTimings::default()
            },
            skipped_refinement: false,
            keyframe: None,
        }
    }

    #[test]
    fn report_round_trips_through_json() {
        let r = report(3, &[1, 2]);
        assert_eq!(r.name.as_str(), "scene_2/0003");
        let text = serde_json::to_string(&r).unwrap();
        assert!(text.contains("\"state\":\"tracking\""), "{text}");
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
        assert_eq!(t.get(Stage::Encode), 2.0);
        assert_eq!(t.total_ms, 3.0);
        assert_eq!(t.crop_ms, 0.0);
    }

    #[test]
    fn every_track_fits_a_report_and_one_more_is_counted() {
        let tracks: Vec<u32> = (0..MAX_TRACKS as u32).collect();
        let mut r = report(0, &tracks);
        assert_eq!(r.objects.len(), MAX_TRACKS);
        assert!(r.faults.is_clear());
        r.push(object(99, 0));
        assert_eq!(r.objects.len(), MAX_TRACKS);
        assert_eq!(r.faults.overflow, 1);
        r.step_failed(3, StepError::Encoder);
        assert_eq!(r.faults.step_errors, 1);
        assert_eq!(r.faults.last_step_error, Some((3, StepError::Encoder)));
        let mut frame = DepthFrame::new(1, 1);
        frame.index = 5;
        r.reset_for(&frame);
        assert!(r.objects.is_empty() && r.faults.is_clear());
        assert_eq!(r.frame_index, 5);
    }
}
