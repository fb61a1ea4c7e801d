//! `DepthFrame`: one depth image with its detections, preallocated once and reused for the
//! life of the pipeline.
//!
//! A frame's pixel buffers are sized at construction ([`DepthFrame::new`]) and never change
//! size: the buffers are private and only handed out as slices, and every copy into a frame
//! checks the size and fails with a [`FrameError`] instead of reallocating. This is what lets
//! the [`crate::pipeline::exchange::FrameExchange`] pass frames between threads with no
//! allocation after start-up.

use crate::Category;
use crate::geometry::Intrinsics;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::time::Instant;

/// Most detections a frame carries (the simulated detector gives at most 4 targets, a
/// NOCS-REAL275 frame about 10 objects).
pub const MAX_DETECTIONS: usize = 32;

/// The largest image side anything reads, pixels: camera files, intrinsics and image headers
/// are checked against it before a buffer is sized (depth cameras give at most a few thousand;
/// a frame set this size is some 100 MiB, a bound on what a corrupt header or a typo can make
/// the process allocate).
pub const MAX_IMAGE_SIDE_PX: u32 = 4096;

/// Value of `detection_mask` where no detection covers the pixel (the NOCS convention).
pub const NO_DETECTION: u8 = 255;

/// Bytes of a frame's name.
pub const NAME_CAPACITY: usize = 64;

/// One 2D detection with its mask, as a detector and segmenter give it to the tracker: the one
/// detection type of the project, on a frame, in a dataset's `annotations.json` (under the
/// names in brackets) and in the tracker.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameDetection {
    /// The value of this detection's pixels in [`DepthFrame::detection_mask`] (1..=254)
    /// (`det_id`).
    #[serde(rename = "det_id")]
    pub mask_id: u8,
    /// The detector's own track id for this detection, if it has a 2D tracker (`track_id`): a
    /// hint for association, never ground truth. The simulated detector gives the instance it
    /// saw, a real one numbers its own tracks.
    #[serde(rename = "track_id", default, skip_serializing_if = "Option::is_none")]
    pub track_hint: Option<u32>,
    pub category: Category,
    /// `[x0, y0, x1, y1]` in pixels (x to the right, y down), inclusive-exclusive (`bbox_px`).
    #[serde(rename = "bbox_px")]
    pub box_px: [f32; 4],
    /// Detector confidence in `[0, 1]`.
    pub score: f32,
}

/// Which of a frame's buffers a [`FrameError`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameBuffer {
    /// `depth_mm` (pixels).
    Depth,
    /// `detection_mask` (pixels).
    DetectionMask,
    /// The image size of the intrinsics (pixels).
    Intrinsics,
    /// `detections` (entries).
    Detections,
}

impl fmt::Display for FrameBuffer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FrameBuffer::Depth => "depth image",
            FrameBuffer::DetectionMask => "detection mask",
            FrameBuffer::Intrinsics => "intrinsics image size",
            FrameBuffer::Detections => "detection list",
        })
    }
}

/// Data that does not fit a frame. Copy and allocation-free, for the hot path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// A buffer or image size differs from the frame's fixed size (`width × height` pixels);
    /// `expected` and `got` are pixel counts, or `width · 65536 + height` for intrinsics.
    #[error("{buffer}: {got} elements do not fit a frame of {expected}")]
    SizeMismatch {
        buffer: FrameBuffer,
        expected: usize,
        got: usize,
    },
    /// More detections than [`MAX_DETECTIONS`].
    #[error("more than {capacity} detections in one frame")]
    TooManyDetections { capacity: usize },
}

/// A depth image with its detections and masks, `width × height` pixels, row-major.
#[derive(Debug, Clone)]
pub struct DepthFrame {
    width: u32,
    height: u32,
    /// Depth in millimetres, 0 = no data.
    depth_mm: Box<[u16]>,
    /// Per pixel the `mask_id` of the detection it belongs to, [`NO_DETECTION`] where none.
    detection_mask: Box<[u8]>,
    intrinsics: Intrinsics,
    /// The frame's detections (their `mask_id`s are the values in `detection_mask`).
    pub detections: heapless::Vec<FrameDetection, MAX_DETECTIONS>,
    /// Detections the source had for this frame beyond [`MAX_DETECTIONS`], not kept (the
    /// lowest-scoring go: [`DepthFrame::offer_detection`]). Reset by
    /// [`DepthFrame::reset_detections`].
    pub detections_dropped: u32,
    /// The source's sequence number (for a recording, the frame index in the scene).
    pub index: u64,
    /// Capture time in seconds from the start of the stream (recorded time for a replay).
    pub timestamp_s: f64,
    /// A name for logs and outputs, e.g. `scene_3/0017` for a replay.
    pub name: heapless::String<NAME_CAPACITY>,
    /// Time the source spent producing this frame (reading, decoding, rendering), excluding any
    /// pacing wait, milliseconds. Set by the source.
    pub capture_ms: f32,
    /// When the frame was handed to the tracker side (set by the exchange on publish).
    pub published_at: Option<Instant>,
}

impl DepthFrame {
    /// A frame of `width × height` pixels: no depth, no detections, and placeholder intrinsics
    /// (a centred pinhole with `fx = fy = width`) until a source sets the camera's.
    pub fn new(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        DepthFrame {
            width,
            height,
            depth_mm: vec![0; n].into_boxed_slice(),
            detection_mask: vec![NO_DETECTION; n].into_boxed_slice(),
            intrinsics: Intrinsics {
                fx: width as f32,
                fy: width as f32,
                cx: (width as f32 - 1.0) / 2.0,
                cy: (height as f32 - 1.0) / 2.0,
                width,
                height,
            },
            detections: heapless::Vec::new(),
            detections_dropped: 0,
            index: 0,
            timestamp_s: 0.0,
            name: heapless::String::new(),
            capture_ms: 0.0,
            published_at: None,
        }
    }

    /// Image width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Image height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Number of pixels.
    pub fn pixel_count(&self) -> usize {
        self.depth_mm.len()
    }

    /// Depth in millimetres, row-major, 0 = no data.
    pub fn depth_mm(&self) -> &[u16] {
        &self.depth_mm
    }

    /// Depth in millimetres, to fill in place (the length is fixed).
    pub fn depth_mm_mut(&mut self) -> &mut [u16] {
        &mut self.depth_mm
    }

    /// Per pixel the `mask_id` of its detection, [`NO_DETECTION`] where none.
    pub fn detection_mask(&self) -> &[u8] {
        &self.detection_mask
    }

    /// The detection mask, to fill in place (the length is fixed).
    pub fn detection_mask_mut(&mut self) -> &mut [u8] {
        &mut self.detection_mask
    }

    /// The camera this frame was taken with.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// Set the camera. Allocation-free.
    ///
    /// # Errors
    /// [`FrameError::SizeMismatch`] when the intrinsics' image size is not the frame's.
    pub fn set_intrinsics(&mut self, intrinsics: Intrinsics) -> Result<(), FrameError> {
        if intrinsics.width != self.width || intrinsics.height != self.height {
            return Err(FrameError::SizeMismatch {
                buffer: FrameBuffer::Intrinsics,
                expected: packed_size(self.width, self.height),
                got: packed_size(intrinsics.width, intrinsics.height),
            });
        }
        self.intrinsics = intrinsics;
        Ok(())
    }

    /// Copy a depth image (row-major millimetres) into the frame. Allocation-free.
    ///
    /// # Errors
    /// [`FrameError::SizeMismatch`] when `depth_mm` is not `width × height` long; the frame is
    /// left unchanged.
    pub fn copy_depth(&mut self, depth_mm: &[u16]) -> Result<(), FrameError> {
        check_len(FrameBuffer::Depth, self.depth_mm.len(), depth_mm.len())?;
        self.depth_mm.copy_from_slice(depth_mm);
        Ok(())
    }

    /// Copy a detection mask (row-major `mask_id`s, [`NO_DETECTION`] where none) into the
    /// frame. Allocation-free.
    ///
    /// # Errors
    /// [`FrameError::SizeMismatch`] when `mask` is not `width × height` long; the frame is left
    /// unchanged.
    pub fn copy_detection_mask(&mut self, mask: &[u8]) -> Result<(), FrameError> {
        check_len(
            FrameBuffer::DetectionMask,
            self.detection_mask.len(),
            mask.len(),
        )?;
        self.detection_mask.copy_from_slice(mask);
        Ok(())
    }

    /// Append a detection. Allocation-free.
    ///
    /// # Errors
    /// [`FrameError::TooManyDetections`] when the frame already holds [`MAX_DETECTIONS`].
    pub fn push_detection(&mut self, detection: FrameDetection) -> Result<(), FrameError> {
        self.detections
            .push(detection)
            .map_err(|_| FrameError::TooManyDetections {
                capacity: MAX_DETECTIONS,
            })
    }

    /// Add a detection, keeping the frame's best [`MAX_DETECTIONS`] by score: when the frame is
    /// full, the lowest-scoring of its detections and `detection` is dropped and counted in
    /// [`DepthFrame::detections_dropped`] (a crowded frame keeps its most confident objects
    /// instead of being skipped whole). Returns whether `detection` was kept. Allocation-free.
    pub fn offer_detection(&mut self, detection: FrameDetection) -> bool {
        let Err(detection) = self.detections.push(detection) else {
            return true;
        };
        self.detections_dropped += 1;
        let weakest = self
            .detections
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.score.total_cmp(&b.1.score))
            .map(|(i, d)| (i, d.score));
        match weakest {
            Some((i, score)) if detection.score > score => {
                self.detections[i] = detection;
                true
            }
            _ => false,
        }
    }

    /// No detections, none dropped (the detection mask is left as it is).
    pub fn reset_detections(&mut self) {
        self.detections.clear();
        self.detections_dropped = 0;
    }

    /// Replace the name with `args`, truncated to [`NAME_CAPACITY`] bytes at a character
    /// boundary. Allocation-free.
    pub fn set_name(&mut self, args: fmt::Arguments<'_>) {
        self.name.clear();
        // The truncating writer never fails; a formatting error of `args` itself would only
        // shorten the name.
        let _ = fmt::write(&mut Truncating(&mut self.name), args);
    }

    /// Make this frame a copy of `other`: pixels, detections, camera, index, time and name.
    /// Allocation-free.
    ///
    /// # Errors
    /// [`FrameError::SizeMismatch`] when the two frames differ in size; the frame is left
    /// unchanged.
    pub fn copy_from(&mut self, other: &DepthFrame) -> Result<(), FrameError> {
        check_len(
            FrameBuffer::Depth,
            self.depth_mm.len(),
            other.depth_mm.len(),
        )?;
        if (self.width, self.height) != (other.width, other.height) {
            return Err(FrameError::SizeMismatch {
                buffer: FrameBuffer::Intrinsics,
                expected: packed_size(self.width, self.height),
                got: packed_size(other.width, other.height),
            });
        }
        self.depth_mm.copy_from_slice(&other.depth_mm);
        self.detection_mask.copy_from_slice(&other.detection_mask);
        self.intrinsics = other.intrinsics;
        self.detections.clone_from(&other.detections);
        self.index = other.index;
        self.timestamp_s = other.timestamp_s;
        self.name.clone_from(&other.name);
        self.capture_ms = other.capture_ms;
        self.published_at = other.published_at;
        Ok(())
    }
}

/// An image size packed into one number for [`FrameError::SizeMismatch`]: `width · 65536 +
/// height`.
fn packed_size(width: u32, height: u32) -> usize {
    ((width as usize) << 16) + height as usize
}

fn check_len(buffer: FrameBuffer, expected: usize, got: usize) -> Result<(), FrameError> {
    if expected == got {
        Ok(())
    } else {
        Err(FrameError::SizeMismatch {
            buffer,
            expected,
            got,
        })
    }
}

/// A `fmt::Write` into a fixed-capacity string that keeps what fits and drops the rest.
struct Truncating<'a>(&'a mut heapless::String<NAME_CAPACITY>);

impl fmt::Write for Truncating<'_> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        let room = NAME_CAPACITY - self.0.len();
        let mut end = s.len().min(room);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        // `end` bytes fit by construction.
        let _ = self.0.push_str(&s[..end]);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn detection(mask_id: u8) -> FrameDetection {
        FrameDetection {
            category: Category::Mug,
            box_px: [1.0, 2.0, 3.0, 4.0],
            score: 0.9,
            mask_id,
            track_hint: Some(7),
        }
    }

    #[test]
    fn new_frame_is_empty_and_sized() {
        let f = DepthFrame::new(8, 4);
        assert_eq!(f.pixel_count(), 32);
        assert!(f.depth_mm().iter().all(|&d| d == 0));
        assert!(f.detection_mask().iter().all(|&m| m == NO_DETECTION));
        assert!(f.detections.is_empty());
        assert_eq!((f.intrinsics().width, f.intrinsics().height), (8, 4));
    }

    #[test]
    fn copies_check_sizes_and_keep_buffers() {
        let mut f = DepthFrame::new(4, 3);
        let depth_ptr = f.depth_mm().as_ptr();
        let depth: Vec<u16> = (0..12).collect();
        f.copy_depth(&depth).unwrap();
        assert_eq!(f.depth_mm(), &depth[..]);
        assert_eq!(
            f.copy_depth(&depth[..11]),
            Err(FrameError::SizeMismatch {
                buffer: FrameBuffer::Depth,
                expected: 12,
                got: 11
            })
        );
        assert_eq!(f.depth_mm(), &depth[..], "a failed copy changes nothing");
        assert!(matches!(
            f.copy_detection_mask(&[0; 13]),
            Err(FrameError::SizeMismatch {
                buffer: FrameBuffer::DetectionMask,
                ..
            })
        ));
        assert_eq!(f.depth_mm().as_ptr(), depth_ptr);
    }

    #[test]
    fn copy_from_copies_everything_and_rejects_other_sizes() {
        let mut a = DepthFrame::new(3, 2);
        a.copy_depth(&[1, 2, 3, 4, 5, 6]).unwrap();
        a.copy_detection_mask(&[1, 1, 255, 255, 2, 2]).unwrap();
        a.push_detection(detection(1)).unwrap();
        a.index = 41;
        a.timestamp_s = 1.5;
        a.set_name(format_args!("scene_1/{:04}", 41));
        let mut b = DepthFrame::new(3, 2);
        b.copy_from(&a).unwrap();
        assert_eq!(b.depth_mm(), a.depth_mm());
        assert_eq!(b.detection_mask(), a.detection_mask());
        assert_eq!(b.detections, a.detections);
        assert_eq!((b.index, b.timestamp_s), (41, 1.5));
        assert_eq!(b.name.as_str(), "scene_1/0041");
        let mut c = DepthFrame::new(2, 3);
        assert!(matches!(
            c.copy_from(&a),
            Err(FrameError::SizeMismatch {
                buffer: FrameBuffer::Intrinsics,
                ..
            })
        ));
    }

    #[test]
    fn intrinsics_must_match_the_size() {
        let mut f = DepthFrame::new(640, 480);
        f.set_intrinsics(Intrinsics::NOCS_REAL).unwrap();
        assert_eq!(*f.intrinsics(), Intrinsics::NOCS_REAL);
        let mut g = DepthFrame::new(320, 240);
        assert!(g.set_intrinsics(Intrinsics::NOCS_REAL).is_err());
    }

    #[test]
    fn a_crowded_frame_keeps_its_best_detections() {
        let mut f = DepthFrame::new(1, 1);
        let scored = |id: u8, score: f32| FrameDetection {
            score,
            ..detection(id)
        };
        for i in 0..MAX_DETECTIONS + 8 {
            // Scores 0.5, 0.51, ... with two weak ones at the end.
            f.offer_detection(scored(i as u8 + 1, 0.5 + 0.01 * i as f32));
        }
        assert!(!f.offer_detection(scored(100, 0.1)));
        assert_eq!(f.detections.len(), MAX_DETECTIONS);
        assert_eq!(f.detections_dropped, 9);
        let lowest = f
            .detections
            .iter()
            .map(|d| d.score)
            .fold(f32::INFINITY, f32::min);
        assert!((lowest - 0.58).abs() < 1e-6, "kept down to {lowest}");
        f.reset_detections();
        assert!(f.detections.is_empty() && f.detections_dropped == 0);
    }

    #[test]
    fn detections_are_capped() {
        let mut f = DepthFrame::new(1, 1);
        for i in 0..MAX_DETECTIONS {
            f.push_detection(detection(i as u8 + 1)).unwrap();
        }
        assert_eq!(
            f.push_detection(detection(200)),
            Err(FrameError::TooManyDetections {
                capacity: MAX_DETECTIONS
            })
        );
    }

    #[test]
    fn long_names_are_truncated_at_a_char_boundary() {
        let mut f = DepthFrame::new(1, 1);
        let long = "é".repeat(40); // 80 bytes
        f.set_name(format_args!("{long}"));
        assert_eq!(f.name.len(), 64);
        assert!(f.name.chars().all(|c| c == 'é'));
        f.set_name(format_args!("x{}", "é".repeat(40)));
        assert_eq!(
            f.name.len(),
            63,
            "the 2-byte char that would cross 64 is dropped"
        );
    }
}
