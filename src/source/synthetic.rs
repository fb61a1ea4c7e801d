//! The live synthetic world as a depth source: a [`SceneGenerator`] renders each frame on
//! demand (depth with sensor noise, the simulated detector's detections and masks), paced at
//! the scene's timestamps or as fast as possible.
//!
//! The generator also makes the ground truth; this source drops it (`instance_mask`, the
//! objects' poses) and passes on only what a sensor and a detector would give.

use super::{DepthSource, Pacer, Pacing, SourceError, SourceStatus};
use crate::dataset::{FrameAnnotation, FrameData};
use crate::frame::DepthFrame;
use crate::geometry::Intrinsics;
use crate::world::scene::{SceneGenerator, SceneSpec};
use std::time::Instant;

/// A synthetic scene rendered frame by frame.
pub struct SyntheticSource {
    name: String,
    generator: SceneGenerator,
    intrinsics: Intrinsics,
    /// The scene's nominal frame rate, Hz.
    rate_hz: f32,
    /// The generator's output buffers, reused for every frame.
    scratch: FrameData,
    /// Frames rendered so far: the index of the next one.
    rendered: u64,
    pacer: Pacer,
}

impl SyntheticSource {
    /// A source for the scene `spec`; frames are named `<name>/XXXX`.
    ///
    /// # Errors
    /// [`SourceError::World`] (frame 0) when the spec's noise model or detector faults are
    /// invalid.
    pub fn new(name: &str, spec: SceneSpec, pacing: Pacing) -> Result<Self, SourceError> {
        let intrinsics = spec.intrinsics;
        let rate_hz = spec.rate_hz;
        let pacer = Pacer::new(pacing, spec.rate_hz);
        let generator = SceneGenerator::new(spec).map_err(|e| SourceError::World {
            frame: 0,
            why: e.to_string(),
        })?;
        let n = intrinsics.pixel_count();
        Ok(SyntheticSource {
            name: name.to_string(),
            generator,
            intrinsics,
            rate_hz,
            scratch: FrameData {
                width: intrinsics.width,
                height: intrinsics.height,
                depth_mm: Vec::with_capacity(n),
                instance_mask: Vec::with_capacity(n),
                detection_mask: Vec::with_capacity(n),
                annotation: FrameAnnotation::empty(),
            },
            rendered: 0,
            pacer,
        })
    }

    /// Number of frames the scene yields.
    pub fn frame_count(&self) -> u32 {
        self.generator.frame_count()
    }
}

impl DepthSource for SyntheticSource {
    fn pacing_faults(&self) -> super::PacingFaults {
        self.pacer.faults()
    }

    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    fn nominal_rate_hz(&self) -> Option<f32> {
        Some(self.rate_hz)
    }

    fn frames_hint(&self) -> Option<u64> {
        Some(self.generator.frame_count() as u64)
    }

    /// Render the next frame (the renderer and detector allocate their temporaries), then copy
    /// depth, detections and detection mask into `frame`.
    fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
        let start = Instant::now();
        let index = self.rendered;
        let more =
            self.generator
                .next_frame(&mut self.scratch)
                .map_err(|e| SourceError::World {
                    frame: index,
                    why: e.to_string(),
                })?;
        if !more {
            return Ok(SourceStatus::EndOfStream);
        }
        self.rendered += 1;
        let stamp = (self.intrinsics, self.name.as_str(), index);
        self.pacer.deliver(&self.scratch, stamp, start, frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::test_data;

    #[test]
    fn renders_the_same_frames_as_the_generator_without_ground_truth() {
        let spec = test_data::scene_spec(4);
        let mut reference = SceneGenerator::new(spec.clone()).unwrap();
        let mut src = SyntheticSource::new("live", spec, Pacing::AsFastAsPossible).unwrap();
        assert_eq!(src.frame_count(), 4);
        assert_eq!(src.size(), (test_data::WIDTH, test_data::HEIGHT));
        let mut frame = DepthFrame::new(test_data::WIDTH, test_data::HEIGHT);
        let mut data = FrameData::empty();
        let mut n = 0;
        while src.fill(&mut frame).unwrap() == SourceStatus::Frame {
            assert!(reference.next_frame(&mut data).unwrap());
            assert_eq!(frame.index, data.annotation.frame as u64);
            assert_eq!(
                frame.name.as_str(),
                format!("live/{:04}", data.annotation.frame)
            );
            assert_eq!(frame.timestamp_s, data.annotation.timestamp_s);
            assert_eq!(frame.depth_mm(), &data.depth_mm[..]);
            assert_eq!(frame.detection_mask(), &data.detection_mask[..]);
            assert_eq!(frame.detections.len(), data.annotation.detections.len());
            assert_eq!(*frame.intrinsics(), test_data::intrinsics());
            n += 1;
        }
        assert_eq!(n, 4);
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::EndOfStream);
    }

    #[test]
    fn a_frame_of_the_wrong_size_is_a_fatal_error() {
        let mut src =
            SyntheticSource::new("live", test_data::scene_spec(1), Pacing::AsFastAsPossible)
                .unwrap();
        let mut small = DepthFrame::new(10, 10);
        let err = src.fill(&mut small).unwrap_err();
        assert!(
            matches!(err, SourceError::DoesNotFit { frame: 0, .. }),
            "{err}"
        );
        assert!(!err.is_transient());
    }
}
