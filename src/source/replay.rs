//! Replay of one scene of a dataset in our layout (see [`crate::dataset`]), as a live sensor
//! would deliver it: depth, the recorded detections and their masks, paced at the recorded
//! timestamps or as fast as possible.
//!
//! Only what a detector gives is passed on: the annotations' [`crate::frame::FrameDetection`]s and
//! `XXXX_det_mask.png`. The ground truth (`XXXX_mask.png`, the objects' poses) is never copied
//! into a frame.

use super::{DepthSource, Pacer, Pacing, SourceError, SourceStatus};
use crate::dataset::{Dataset, FrameData};
use crate::frame::DepthFrame;
use crate::geometry::Intrinsics;
use std::path::PathBuf;
use std::time::Instant;

/// One scene of a recorded dataset, frame by frame.
pub struct ReplaySource {
    dataset: Dataset,
    scene: String,
    frames: u32,
    next: u32,
    /// The dataset reader's buffers, reused for every frame.
    scratch: FrameData,
    pacer: Pacer,
}

impl ReplaySource {
    /// Replay `scene` of an opened dataset.
    ///
    /// # Errors
    /// [`SourceError::Recording`] when the dataset has no such scene.
    pub fn new(dataset: Dataset, scene: &str, pacing: Pacing) -> Result<Self, SourceError> {
        let frames = dataset
            .annotations(scene)
            .map_err(SourceError::Recording)?
            .len() as u32;
        let pacer = Pacer::new(pacing, dataset.info().rate_hz);
        Ok(ReplaySource {
            scratch: dataset.empty_frame(),
            dataset,
            scene: scene.to_string(),
            frames,
            next: 0,
            pacer,
        })
    }

    /// Open the dataset at `root` and replay `scene`.
    ///
    /// # Errors
    /// [`SourceError::Recording`] when the dataset cannot be opened (the error names the file)
    /// or has no such scene.
    pub fn open(
        root: impl Into<PathBuf>,
        scene: &str,
        pacing: Pacing,
    ) -> Result<Self, SourceError> {
        let dataset = Dataset::open(root).map_err(SourceError::Recording)?;
        ReplaySource::new(dataset, scene, pacing)
    }

    /// Replay at most the first `frames` frames of the scene (all when `None`).
    pub fn limit_frames(mut self, frames: Option<u32>) -> Self {
        if let Some(n) = frames {
            self.frames = self.frames.min(n);
        }
        self
    }

    /// The scene being replayed.
    pub fn scene(&self) -> &str {
        &self.scene
    }

    /// Number of frames in the scene.
    pub fn frame_count(&self) -> u32 {
        self.frames
    }

    /// The dataset's nominal frame rate, Hz (for [`Pacing::Recorded`] in real time).
    pub fn rate_hz(&self) -> f32 {
        self.dataset.info().rate_hz
    }
}

impl DepthSource for ReplaySource {
    fn pacing_faults(&self) -> super::PacingFaults {
        self.pacer.faults()
    }

    fn intrinsics(&self) -> Intrinsics {
        self.dataset.intrinsics()
    }

    fn nominal_rate_hz(&self) -> Option<f32> {
        Some(self.dataset.info().rate_hz)
    }

    fn sequence(&self) -> Option<&str> {
        Some(&self.scene)
    }

    fn frames_hint(&self) -> Option<u64> {
        Some(self.frames as u64)
    }

    /// Read the next frame's PNGs (the decoder allocates its temporaries), then copy depth,
    /// detections and detection mask into `frame`.
    fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
        if self.next >= self.frames {
            return Ok(SourceStatus::EndOfStream);
        }
        let index = self.next;
        self.next += 1;
        let start = Instant::now();
        self.dataset
            .read_frame_into(&self.scene, index, &mut self.scratch)
            .map_err(|source| SourceError::BadFrame {
                frame: index as u64,
                source,
            })?;
        let stamp = (self.dataset.intrinsics(), self.scene.as_str(), index as u64);
        self.pacer.deliver(&self.scratch, stamp, start, frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::test_data;

    #[test]
    fn replays_every_frame_with_detections_and_no_ground_truth() {
        let root = test_data::dataset("replay_all", 5);
        let ds = Dataset::open(&root).unwrap();
        let mut src = ReplaySource::new(ds.clone(), "scene_1", Pacing::AsFastAsPossible).unwrap();
        assert_eq!(src.size(), (test_data::WIDTH, test_data::HEIGHT));
        assert_eq!(src.frame_count(), 5);
        let mut frame = DepthFrame::new(test_data::WIDTH, test_data::HEIGHT);
        let mut n = 0;
        let mut with_detections = 0;
        let mut masks_differ = 0;
        while src.fill(&mut frame).unwrap() == SourceStatus::Frame {
            let data = ds.read_frame("scene_1", n).unwrap();
            assert_eq!(frame.index, n as u64);
            assert_eq!(frame.name.as_str(), format!("scene_1/{n:04}"));
            assert_eq!(frame.timestamp_s, data.annotation.timestamp_s);
            assert_eq!(frame.depth_mm(), &data.depth_mm[..]);
            assert_eq!(frame.detection_mask(), &data.detection_mask[..]);
            // The detector's masks are eroded or dilated: never the true instance mask.
            masks_differ += usize::from(frame.detection_mask() != &data.instance_mask[..]);
            assert_eq!(frame.detections.len(), data.annotation.detections.len());
            for (f, d) in frame.detections.iter().zip(&data.annotation.detections) {
                assert_eq!(f, d);
            }
            with_detections += usize::from(!frame.detections.is_empty());
            assert!(frame.capture_ms > 0.0);
            n += 1;
        }
        assert_eq!(n, 5);
        assert!(with_detections >= 3, "{with_detections} of 5 frames");
        assert!(masks_differ >= with_detections, "{masks_differ}");
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::EndOfStream);
        std::fs::remove_dir_all(&root).ok();
    }

    #[test]
    fn a_truncated_png_is_a_transient_error_naming_the_file() {
        let root = test_data::dataset("replay_corrupt", 4);
        let bad = root.join("scene_1").join("0001_depth.png");
        let bytes = std::fs::read(&bad).unwrap();
        std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
        let mut src = ReplaySource::open(&root, "scene_1", Pacing::AsFastAsPossible).unwrap();
        let mut frame = DepthFrame::new(test_data::WIDTH, test_data::HEIGHT);
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
        let err = src.fill(&mut frame).unwrap_err();
        assert!(err.is_transient());
        assert!(matches!(err, SourceError::BadFrame { frame: 1, .. }));
        let msg = err.to_string();
        assert!(msg.contains(&bad.display().to_string()), "{msg}");
        assert_eq!(frame.index, 0, "the failed frame left the frame alone");
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
        assert_eq!(frame.index, 2, "the next frame reads fine");
        std::fs::remove_dir_all(&root).ok();
    }

    #[test]
    fn unknown_scene_and_missing_dataset_are_fatal() {
        let root = test_data::dataset("replay_unknown", 1);
        let err = ReplaySource::open(&root, "scene_9", Pacing::AsFastAsPossible)
            .err()
            .unwrap();
        assert!(!err.is_transient());
        assert!(err.to_string().contains("scene_9"), "{err}");
        let missing = root.join("nope");
        let err = ReplaySource::open(&missing, "scene_1", Pacing::AsFastAsPossible)
            .err()
            .unwrap();
        assert!(!err.is_transient());
        assert!(err.to_string().contains("dataset.json"), "{err}");
        std::fs::remove_dir_all(&root).ok();
    }

    #[test]
    fn recorded_pacing_takes_the_recorded_time() {
        let root = test_data::dataset("replay_paced", 4);
        let ds = Dataset::open(&root).unwrap();
        let span = ds.annotations("scene_1").unwrap()[3].timestamp_s
            - ds.annotations("scene_1").unwrap()[0].timestamp_s;
        let rate = ds.info().rate_hz;
        // Twice the recorded rate: half the recorded span.
        let mut src =
            ReplaySource::new(ds, "scene_1", Pacing::Recorded { fps: 2.0 * rate }).unwrap();
        let mut frame = DepthFrame::new(test_data::WIDTH, test_data::HEIGHT);
        let t0 = Instant::now();
        while src.fill(&mut frame).unwrap() == SourceStatus::Frame {}
        let wall = t0.elapsed().as_secs_f64();
        assert!(wall >= span / 2.0, "{wall} s for {span} s recorded at 2×");
        std::fs::remove_dir_all(&root).ok();
    }
}
