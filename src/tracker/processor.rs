//! The tracker thread's work in the pipeline: every object tracked in a stream, as a
//! [`FrameProcessor`]. Each track is started on the detection whose detector track hint is the
//! one the user asked for (`targets`); after that each track picks its own detection by box
//! overlap.

use super::{ObjectMask, TrackState, Tracker};
use crate::filter::crop::DepthView;
use crate::frame::DepthFrame;
use crate::pipeline::FrameProcessor;
use crate::pipeline::telemetry::{Stage, Telemetry};
use crate::sink::{PoseReport, StageTimings, TrackedObject};
use std::time::Duration;

/// One track of the stream: its tracker and the detector track hint it starts on.
#[derive(Debug)]
pub struct Track {
    pub tracker: Tracker,
    pub track_id: u32,
    /// Box extents (diagonal 1) used until the shape is decoded.
    pub default_extents: [f32; 3],
}

/// All tracks of a stream.
#[derive(Debug)]
pub struct StreamTracker {
    pub tracks: Vec<Track>,
}

impl StreamTracker {
    pub fn new(tracks: Vec<Track>) -> StreamTracker {
        StreamTracker { tracks }
    }
}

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
        for track in &mut self.tracks {
            let category = track.tracker.category();
            let started = track.tracker.state() != TrackState::Waiting;
            // The mask list borrows the frame only for this call: a fixed-capacity stack list.
            let mut masks: heapless::Vec<ObjectMask<'_>, { crate::frame::MAX_DETECTIONS }> =
                heapless::Vec::new();
            for d in frame.detections.iter().filter(|d| d.category == category) {
                if started || d.track_hint == Some(track.track_id) {
                    let _ = masks.push(ObjectMask {
                        bbox_px: d.box_px,
                        mask: frame.detection_mask(),
                        id: d.mask_id,
                    });
                }
            }
            let Ok(out) = track.tracker.step(depth, &masks) else {
                continue;
            };
            let t = out.times;
            telemetry.record(Stage::Crop, ms(t.crop_ms));
            telemetry.record(Stage::Encode, ms(t.encode_ms));
            telemetry.record(Stage::Similarity, ms(t.similarity_ms));
            telemetry.record(Stage::Filter, ms(t.filter_ms));
            if out.refined {
                telemetry.record(Stage::Refine, ms(t.refine_ms));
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
            let mut state = heapless::String::new();
            let _ = state.push_str(match out.state {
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
                state,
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
        report
    }
}
