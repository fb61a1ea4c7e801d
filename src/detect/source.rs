//! [`DetectingSource`]: any depth source with the tabletop detector's detections.

use super::tabletop::{DetectError, Outcome, Selection, TabletopDetector, TabletopParams};
use crate::frame::{DepthFrame, FrameBuffer, FrameError};
use crate::source::{DepthSource, SourceError, SourceStatus};

/// A [`DepthSource`] adapter that runs a [`TabletopDetector`] on every frame its inner source
/// fills, so a TUM recording or a camera without a detector gains detections. The frame's own
/// detections and detection mask (if the inner source has any) are replaced.
pub struct DetectingSource<S: DepthSource> {
    inner: S,
    detector: TabletopDetector,
    selection: Selection,
    last: Option<Outcome>,
}

impl<S: DepthSource> DetectingSource<S> {
    /// Wrap `inner`; the detector is built for its frame size.
    ///
    /// # Errors
    /// [`DetectError::InvalidParams`] when `params` are out of range.
    pub fn new(
        inner: S,
        params: TabletopParams,
        selection: Selection,
    ) -> Result<Self, DetectError> {
        let (w, h) = inner.size();
        Ok(DetectingSource {
            inner,
            detector: TabletopDetector::new(params, w, h)?,
            selection,
            last: None,
        })
    }

    /// What the detector made of the last frame (`None` before the first).
    pub fn last_outcome(&self) -> Option<Outcome> {
        self.last
    }

    /// Label the proposals of a [`super::Selection::Categories`] with `model`.
    pub fn set_labels(&mut self, model: super::labels::LabelModel) {
        self.detector.set_labels(model);
    }

    /// The detector, e.g. for its last plane and proposals.
    pub fn detector(&self) -> &TabletopDetector {
        &self.detector
    }

    /// The wrapped source.
    pub fn inner(&self) -> &S {
        &self.inner
    }
}

impl<S: DepthSource> DepthSource for DetectingSource<S> {
    crate::source::forward_to_inner!(inner);

    fn notes(&self, out: &mut Vec<String>) {
        self.inner.notes(out);
    }

    /// Fill the frame from the inner source, then replace its detections with the detector's.
    /// The detector's time counts into `capture_ms`. Allocation-free past the inner source.
    fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
        let status = self.inner.fill(frame)?;
        if status == SourceStatus::EndOfStream {
            return Ok(status);
        }
        let start = std::time::Instant::now();
        match self.detector.detect(frame, self.selection) {
            Ok(outcome) => self.last = Some(outcome),
            Err(e) => {
                self.last = None;
                let (expected, got) = match e {
                    DetectError::FrameTooLarge {
                        capacity_px,
                        got_px,
                    } => (capacity_px, got_px),
                    DetectError::SizeMismatch {
                        expected_px,
                        got_px,
                    } => (expected_px, got_px),
                    // Parameters were validated when the detector was built.
                    DetectError::InvalidParams { .. } => (0, 0),
                };
                return Err(SourceError::DoesNotFit {
                    frame: frame.index,
                    source: FrameError::SizeMismatch {
                        buffer: FrameBuffer::Depth,
                        expected,
                        got,
                    },
                });
            }
        }
        frame.capture_ms += (start.elapsed().as_secs_f64() * 1e3) as f32;
        Ok(SourceStatus::Frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Category;
    use crate::source::{Pacing, SyntheticSource, test_data};

    #[test]
    fn detections_of_any_source_are_replaced_by_the_detector() {
        let inner =
            SyntheticSource::new("live", test_data::scene_spec(3), Pacing::AsFastAsPossible)
                .unwrap();
        let mut src = DetectingSource::new(
            inner,
            TabletopParams::default(),
            Selection::Category(Category::Bottle),
        )
        .unwrap();
        assert_eq!(src.size(), (test_data::WIDTH, test_data::HEIGHT));
        assert_eq!(src.intrinsics(), test_data::intrinsics());
        let mut frame = DepthFrame::new(test_data::WIDTH, test_data::HEIGHT);
        let mut frames = 0;
        while src.fill(&mut frame).unwrap() == SourceStatus::Frame {
            frames += 1;
            let outcome = src.last_outcome().unwrap();
            assert!(
                matches!(outcome, Outcome::Detected { proposals, .. } if proposals >= 1),
                "{outcome}"
            );
            assert_eq!(frame.detections.len(), src.detector().proposals().len());
            // The scene's only target is a mug: every detection now says what the user named.
            assert!(
                frame
                    .detections
                    .iter()
                    .all(|d| d.category == Category::Bottle)
            );
            assert_eq!(frame.detection_mask(), src.detector().proposal_mask());
        }
        assert_eq!(frames, 3);
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::EndOfStream);
    }
}
