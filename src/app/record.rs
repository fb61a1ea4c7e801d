//! `icaps record`: pull frames from a source (a live one, or any [`crate::app::source_spec::SourceSpec`])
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
use crate::dataset::{DatasetWriter, FrameAnnotation, FrameData};
use crate::frame::DepthFrame;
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
        annotation: FrameAnnotation::empty(),
    };
    let (mut frames, mut bad_frames) = (0u32, 0u32);
    // A stop request (Ctrl-C) ends the recording after the frame in hand: the dataset is
    // finished with every frame recorded so far.
    while opts.frames.is_none_or(|max| u64::from(frames) < max)
        && !crate::pipeline::stop_requested()
    {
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
        data.detection_mask
            .extend_from_slice(frame.detection_mask());
        data.annotation.frame = frames;
        data.annotation.timestamp_s = frame.timestamp_s;
        data.annotation.detections.clear();
        data.annotation
            .detections
            .extend_from_slice(&frame.detections);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Dataset;
    use crate::source::bop::{BopCategoryMap, BopDetections, BopSource};
    use crate::source::{Pacing, ReplaySource, SyntheticSource, test_data};

    fn temp(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("icaps-record-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn opts(frames: Option<u64>) -> RecordOptions {
        RecordOptions {
            frames,
            show_progress: false,
        }
    }

    #[test]
    fn a_live_source_replays_from_its_recording_frame_for_frame() {
        let out = temp("live");
        let spec = test_data::scene_spec(4);
        let mut live =
            SyntheticSource::new("live", spec.clone(), Pacing::AsFastAsPossible).unwrap();
        let s = run(&mut live, &out, &opts(Some(3))).unwrap();
        assert_eq!((s.frames, s.bad_frames, s.rate_hz), (3, 0, 30.0));

        let ds = Dataset::open(&out).unwrap();
        assert_eq!(ds.scenes().len(), 1);
        assert!(ds.scenes()[0].objects.is_empty(), "no ground truth");
        assert!(ds.info().models.is_empty());
        assert_eq!(ds.intrinsics(), test_data::intrinsics());
        let mut replay =
            ReplaySource::new(ds.clone(), RECORDED_SCENE, Pacing::AsFastAsPossible).unwrap();
        let mut again = SyntheticSource::new("live", spec, Pacing::AsFastAsPossible).unwrap();
        let mut a = DepthFrame::new(test_data::WIDTH, test_data::HEIGHT);
        let mut b = DepthFrame::new(test_data::WIDTH, test_data::HEIGHT);
        let mut detections = 0;
        for i in 0..3 {
            assert_eq!(replay.fill(&mut a).unwrap(), SourceStatus::Frame);
            assert_eq!(again.fill(&mut b).unwrap(), SourceStatus::Frame);
            assert_eq!(a.depth_mm(), b.depth_mm(), "frame {i}");
            assert_eq!(a.detection_mask(), b.detection_mask());
            assert_eq!(a.detections, b.detections);
            assert_eq!((a.index, a.timestamp_s), (i, b.timestamp_s));
            let f = ds.read_frame(RECORDED_SCENE, i as u32).unwrap();
            assert!(f.instance_mask.iter().all(|&m| m == MASK_BACKGROUND));
            assert!(f.annotation.objects.is_empty());
            detections += a.detections.len();
        }
        assert!(detections >= 2, "{detections}");
        assert_eq!(
            replay.fill(&mut a).unwrap(),
            SourceStatus::EndOfStream,
            "--frames 3"
        );
        // A finished dataset is never overwritten.
        let mut live =
            SyntheticSource::new("live", test_data::scene_spec(1), Pacing::AsFastAsPossible)
                .unwrap();
        let e = run(&mut live, &out, &opts(None)).unwrap_err().to_string();
        assert!(e.contains("already there"), "{e}");
        std::fs::remove_dir_all(&out).ok();
    }

    #[test]
    fn bad_frames_are_skipped_and_counted_and_frames_renumbered() {
        let root = test_data::dataset("record_bad", 4);
        let ds = Dataset::open(&root).unwrap();
        crate::app::export::bop(&ds, "scene_1", &root.join("bop")).unwrap();
        let dir = root.join("bop").join("000001");
        let map: BopCategoryMap = "1=mug".parse().unwrap();
        let mut src = BopSource::open(
            &dir,
            &BopDetections::FromMasks(map.clone()),
            30.0,
            Pacing::AsFastAsPossible,
        )
        .unwrap();
        let second = src.image_ids().nth(1).unwrap();
        std::fs::remove_file(dir.join("depth").join(format!("{second:06}.png"))).unwrap();
        let out = root.join("recorded");
        let s = run(&mut src, &out, &opts(None)).unwrap();
        assert_eq!((s.frames, s.bad_frames), (3, 1));
        let rec = Dataset::open(&out).unwrap();
        let a = rec.annotations(RECORDED_SCENE).unwrap();
        let truth = ds.annotations("scene_1").unwrap();
        assert_eq!(
            a.iter()
                .map(|f| (f.frame, f.timestamp_s))
                .collect::<Vec<_>>(),
            [0, 2, 3]
                .iter()
                .enumerate()
                .map(|(i, &j)| (i as u32, truth[j].timestamp_s))
                .collect::<Vec<_>>()
        );
        for f in a {
            assert!(
                f.detections
                    .iter()
                    .all(|d| d.category == crate::Category::Mug && d.track_hint == Some(1))
            );
        }
        std::fs::remove_dir_all(&root).ok();
    }

    #[test]
    fn a_source_without_frames_records_nothing() {
        let root = test_data::dataset("record_empty", 1);
        let ds = Dataset::open(&root).unwrap();
        crate::app::export::tum(&ds, "scene_1", &root.join("tum")).unwrap();
        let tum = root.join("tum");
        for e in std::fs::read_dir(tum.join("depth")).unwrap() {
            std::fs::remove_file(e.unwrap().path()).unwrap();
        }
        let mut src = crate::source::TumSource::open(
            &tum,
            ds.intrinsics(),
            crate::source::recorded::DepthScale::per_metre(5000.0),
            Pacing::AsFastAsPossible,
        )
        .unwrap();
        let e = run(&mut src, &root.join("rec"), &opts(None))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no frame (1 bad)"), "{e}");
        std::fs::remove_dir_all(&root).ok();
    }
}
