//! The tracker thread's work in the pipeline: every object tracked in a stream, as a
//! [`FrameProcessor`]. A track starts either on the detection whose detector track hint is the
//! one the user asked for ([`StartOn::Hint`]), or on any detection of its category that no
//! other track has taken ([`StartOn::Unclaimed`]: a live camera, a recording without
//! annotations); after that each track picks its own detection by box overlap.
//!
//! The tracks are created up front (a fixed pool: no allocation while streaming); a lost track
//! returns to the pool and restarts on the next unclaimed detection.

use super::{ObjectMask, TrackState, Tracker};
use crate::filter::crop::DepthView;
use crate::frame::DepthFrame;
use crate::pipeline::FrameProcessor;
use crate::pipeline::telemetry::{Stage, Telemetry};
use crate::sink::{PoseReport, StageTimings, TrackedObject};
use crate::viz::stream::StreamViz;
use std::time::Duration;

/// Which detection a waiting (or lost) track starts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartOn {
    /// The detection with this detector track hint (the object the user picked).
    Hint(u32),
    /// The first detection of the track's category that no running track uses this frame.
    Unclaimed,
}

/// One track of the stream: its tracker, its id in the outputs and how it starts.
#[derive(Debug)]
pub struct Track {
    pub tracker: Tracker,
    pub track_id: u32,
    pub start: StartOn,
    /// Box extents (diagonal 1) used until the shape is decoded.
    pub default_extents: [f32; 3],
}

/// All tracks of a stream, and optionally the overlay pictures.
#[derive(Debug)]
pub struct StreamTracker {
    pub tracks: Vec<Track>,
    /// Overlay pictures (`icaps track --viz`), drawn after each frame's tracking.
    pub viz: Option<StreamViz>,
}

/// Grid resolution of the shapes drawn in the overlay pictures.
const VIZ_SHAPE_RESOLUTION: usize = 24;

impl StreamTracker {
    /// The stream's tracks (at most [`MAX_TRACKS`]; more are never stepped).
    pub fn new(tracks: Vec<Track>) -> StreamTracker {
        StreamTracker { tracks, viz: None }
    }
}

/// Most tracks one stream runs.
pub const MAX_TRACKS: usize = 16;

fn ms(d: f32) -> Duration {
    Duration::from_secs_f32(d.max(0.0) * 1e-3)
}

impl FrameProcessor for StreamTracker {
    fn process(&mut self, frame: &DepthFrame, telemetry: &mut Telemetry) -> PoseReport {
        let mut report = PoseReport::for_frame(frame);
        let depth = DepthView {
            width: frame.width(),
            height: frame.height(),
            depth_mm: frame.depth_mm(),
        };
        // Running tracks go first and claim their detections; waiting ones may then start only
        // on what is left, so two tracks never follow one object.
        let mut claimed = [false; crate::frame::MAX_DETECTIONS];
        let running_first = |t: &Track| t.tracker.state() != TrackState::Tracking;
        let mut order: heapless::Vec<usize, MAX_TRACKS> = heapless::Vec::new();
        for (i, _) in self.tracks.iter().enumerate().take(MAX_TRACKS) {
            let _ = order.push(i);
        }
        order.sort_unstable_by_key(|&i| running_first(&self.tracks[i]));
        for &ti in &order {
            let track = &mut self.tracks[ti];
            let category = track.tracker.category();
            let state = track.tracker.state();
            // The mask list borrows the frame only for this call: a fixed-capacity stack list,
            // with the index of each entry in `frame.detections`.
            let mut masks: heapless::Vec<ObjectMask<'_>, { crate::frame::MAX_DETECTIONS }> =
                heapless::Vec::new();
            let mut index: heapless::Vec<usize, { crate::frame::MAX_DETECTIONS }> =
                heapless::Vec::new();
            for (di, d) in frame.detections.iter().enumerate() {
                let eligible = d.category == category
                    && match (state, track.start) {
                        (TrackState::Tracking, _) => true,
                        // A picked object, once lost, restarts on the detection nearest its
                        // last estimate (the tracker associates).
                        (TrackState::Lost, StartOn::Hint(_)) => true,
                        (TrackState::Waiting, StartOn::Hint(h)) => d.track_hint == Some(h),
                        (_, StartOn::Unclaimed) => !claimed[di],
                    };
                if eligible {
                    let _ = masks.push(ObjectMask {
                        bbox_px: d.box_px,
                        mask: frame.detection_mask(),
                        id: d.mask_id,
                    });
                    let _ = index.push(di);
                }
            }
            let Ok(out) = track.tracker.step(depth, &masks) else {
                continue;
            };
            if let Some(&di) = out.detection.and_then(|i| index.get(i)) {
                claimed[di] = true;
            }
            let t = out.times;
            telemetry.record(Stage::Crop, ms(t.crop_ms));
            telemetry.record(Stage::Encode, ms(t.encode_ms));
            telemetry.record(Stage::Similarity, ms(t.similarity_ms));
            telemetry.record(Stage::Filter, ms(t.filter_ms));
            if out.refined {
                telemetry.record(Stage::Refine, ms(t.refine_ms));
                if let Some(viz) = &mut self.viz
                    && let Some(mesh) = track.tracker.surface(VIZ_SHAPE_RESOLUTION)
                {
                    viz.set_shape(track.track_id, mesh);
                }
            }
            if out.skipped_refinement {
                telemetry.record_skip(Stage::Refine);
            }
            let Some(pose) = out.pose else { continue };
            let extents = out.extents.unwrap_or(track.default_extents);
            let mut latent = heapless::Vec::new();
            if let Some(z) = track.tracker.latent() {
                for &v in z {
                    let _ = latent.push(v);
                }
            }
            let mut state_name = heapless::String::new();
            let _ = state_name.push_str(match out.state {
                TrackState::Waiting => "waiting",
                TrackState::Tracking => "tracking",
                TrackState::Lost => "lost",
            });
            let _ = report.objects.push(TrackedObject {
                track_id: track.track_id,
                category,
                camera_from_object: pose,
                extents_m: extents.map(|e| e * pose.size_m),
                confidence: out.confidence,
                state: state_name,
                latent,
                timings: StageTimings {
                    crop_ms: t.crop_ms,
                    encode_ms: t.encode_ms,
                    similarity_ms: t.similarity_ms,
                    filter_ms: t.filter_ms,
                    refine_ms: t.refine_ms,
                    total_ms: t.total_ms,
                },
                skipped_refinement: out.skipped_refinement,
            });
        }
        if let Some(viz) = &mut self.viz {
            viz.record(frame, &report);
        }
        report
    }
}
