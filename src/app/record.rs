//! `icaps record`: pull frames from a source (a live one, or any [`crate::source::SourceSpec`])
//! and write them into our dataset layout, so a field recording can be replayed and evaluated.
//!
//! The recording is one scene `scene_1` with what the source gave: depth, detections and
//! detection masks. A live source has no ground truth, so the scene lists no objects, the
//! instance masks are all background, `camera_from_world` is the identity (unknown), and the
//! frames are renumbered 0, 1, 2, … (timestamps kept). The camera is the source's
//! [`DepthSource::intrinsics`]. Frames the source reports as bad (transient errors) are skipped
//! and counted; a lost source stops the recording with its error.

use crate::Error;
use crate::app::progress;
use crate::dataset::annotation::{DatasetInfo, FORMAT_VERSION, MASK_BACKGROUND, SceneInfo};
use crate::dataset::{DatasetWriter, Detection, FrameAnnotation, FrameData};
use crate::frame::DepthFrame;
use crate::geometry::ObjectPose;
use crate::source::recorded::FALLBACK_RATE_HZ;
use crate::source::{DepthSource, SourceStatus};
use std::path::Path;

/// The scene a recording writes.
pub const RECORDED_SCENE: &str = "scene_1";

/// Options of `icaps record`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordOptions {
    /// Stop after this many frames (default: the end of the stream).
    pub frames: Option<u64>,
    pub show_progress: bool,
}

/// What a recording wrote.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordSummary {
    pub frames: u32,
    /// Frames the source reported as bad and that were skipped.
    pub bad_frames: u32,
    /// The rate written to `dataset.json`, Hz (the source's, else 30).
    pub rate_hz: f32,
}

/// Record `source` into a new dataset at `out`.
///
/// # Errors
/// A source that fails for good (its error), a source that gives no frame, or a file that
/// cannot be written (the error names it; a dataset already at `out` is never overwritten).
pub fn run(
    source: &mut dyn DepthSource,
    out: &Path,
    opts: &RecordOptions,
) -> crate::Result<RecordSummary> {
    let k = source.intrinsics();
    let rate_hz = source.nominal_rate_hz().unwrap_or(FALLBACK_RATE_HZ);
    let info = DatasetInfo {
        format_version: FORMAT_VERSION,
        suite: "recording".into(),
        seed: 0,
        rate_hz,
        intrinsics: k,
        scenes: Vec::new(),
        models: Vec::new(),
    };
    let mut writer = DatasetWriter::create(out, info)?;
    let total = match (opts.frames, source.frames_hint()) {
        (Some(n), Some(h)) => n.min(h),
        (n, h) => n.or(h).unwrap_or(0),
    };
    let bar = progress::bar(total, "frames");
    if !opts.show_progress {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let (w, h) = source.size();
    let mut frame = DepthFrame::new(w, h);
    let n = k.pixel_count();
    let mut data = FrameData {
        width: w,
        height: h,
        depth_mm: Vec::with_capacity(n),
        instance_mask: vec![MASK_BACKGROUND; n],
        detection_mask: Vec::with_capacity(n),
        annotation: FrameAnnotation {
            frame: 0,
            timestamp_s: 0.0,
            camera_from_world: ObjectPose::at(nalgebra::Vector3::zeros()),
            objects: Vec::new(),
            detections: Vec::new(),
        },
    };
    let (mut frames, mut bad_frames) = (0u32, 0u32);
    while opts.frames.is_none_or(|max| u64::from(frames) < max) {
        match source.fill(&mut frame) {
            Ok(SourceStatus::EndOfStream) => break,
            Ok(SourceStatus::Frame) => {}
            Err(e) if e.is_transient() => {
                bad_frames += 1;
                bar.println(format!("skipped a bad frame: {e}"));
                continue;
            }
            Err(e) => return Err(e.into()),
        }
        data.depth_mm.clear();
        data.depth_mm.extend_from_slice(frame.depth_mm());
        data.detection_mask.clear();
        data.detection_mask.extend_from_slice(frame.detection_mask());
        data.annotation.frame = frames;
        data.annotation.timestamp_s = frame.timestamp_s;
        data.annotation.detections.clear();
        data.annotation
            .detections
            .extend(frame.detections.iter().map(|d| Detection {
                det_id: d.mask_id,
                // 0: no 2D track (the layout's track ids are one byte).
                track_id: d.track_hint.and_then(|t| u8::try_from(t).ok()).unwrap_or(0),
                category: d.category,
                bbox_px: d.box_px,
                score: d.score,
            }));
        writer.write_frame(RECORDED_SCENE, &data)?;
        frames += 1;
        bar.inc(1);
    }
    bar.finish_and_clear();
    if frames == 0 {
        return Err(Error::Usage(format!(
            "the source gave no frame ({bad_frames} bad); nothing recorded in {}",
            out.display()
        )));
    }
    writer.finish_scene(SceneInfo {
        name: RECORDED_SCENE.into(),
        frames,
        objects: Vec::new(),
    })?;
    writer.finish()?;
    Ok(RecordSummary {
        frames,
        bad_frames,
        rate_hz,
    })
}
