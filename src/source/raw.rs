//! Replay of a raw depth dump, and a writer of one: back-to-back frames of `width × height`
//! little-endian u16 values, row-major, no header. The size comes from the camera, the depth
//! unit and the rate are given (the file records neither); frame `i` is at byte
//! `i · width · height · 2` and time `i / rate_hz`. No detections.

use super::recorded::DepthScale;
use super::recorded::release_depth_frame;
use super::{DepthSource, Pacer, Pacing, SourceError, SourceStatus};
use crate::dataset::DatasetError;
use crate::frame::DepthFrame;
use crate::geometry::Intrinsics;
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What a raw dump does not say about itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawFormat {
    /// The camera; its image size is the frame size.
    pub intrinsics: Intrinsics,
    pub scale: DepthScale,
    /// Frames per second the dump was recorded at.
    pub rate_hz: f32,
}

impl RawFormat {
    /// Bytes of one frame.
    pub fn frame_bytes(&self) -> u64 {
        self.intrinsics.pixel_count() as u64 * 2
    }
}

/// A raw depth dump, frame by frame.
pub struct RawSource {
    path: PathBuf,
    /// The file's stem, for frame names.
    name: String,
    file: std::fs::File,
    format: RawFormat,
    /// Complete frames in the file.
    frames: u64,
    /// Bytes of an incomplete last frame (0 when the file ends on a frame boundary).
    tail_bytes: u64,
    next: u64,
    /// One frame's bytes, reused.
    bytes: Vec<u8>,
    pacer: Pacer,
}

impl RawSource {
    /// Open the dump at `path`.
    ///
    /// # Errors
    /// [`SourceError::Recording`] naming the file when it cannot be opened, is empty, or the
    /// scale or rate is not positive.
    pub fn open(
        path: impl Into<PathBuf>,
        format: RawFormat,
        pacing: Pacing,
    ) -> Result<Self, SourceError> {
        let path = path.into();
        let fatal = |what: String| SourceError::Recording(DatasetError::invalid(&path, what));
        if !format.scale.is_valid() {
            return Err(fatal(format!(
                "depth unit {} mm must be positive",
                format.scale.mm_per_unit
            )));
        }
        if !(format.rate_hz.is_finite() && format.rate_hz > 0.0) {
            return Err(fatal(format!(
                "rate {} Hz must be positive",
                format.rate_hz
            )));
        }
        let file = std::fs::File::open(&path)
            .map_err(|e| SourceError::Recording(DatasetError::io(&path, e, "raw depth dump")))?;
        let len = file
            .metadata()
            .map_err(|e| SourceError::Recording(DatasetError::io(&path, e, "raw depth dump")))?
            .len();
        let frame_bytes = format.frame_bytes();
        if len == 0 {
            return Err(fatal("empty: no frame".into()));
        }
        Ok(RawSource {
            file,
            frames: len / frame_bytes,
            tail_bytes: len % frame_bytes,
            next: 0,
            bytes: vec![0; frame_bytes as usize],
            pacer: Pacer::new(pacing, format.rate_hz),
            format,
            name: path
                .file_stem()
                .map_or_else(|| "raw".into(), |n| n.to_string_lossy().into_owned()),
            path,
        })
    }

    /// Complete frames in the file.
    pub fn frame_count(&self) -> u64 {
        self.frames
    }
}

impl DepthSource for RawSource {
    fn pacing_faults(&self) -> super::PacingFaults {
        self.pacer.faults()
    }

    fn intrinsics(&self) -> Intrinsics {
        self.format.intrinsics
    }

    fn nominal_rate_hz(&self) -> Option<f32> {
        Some(self.format.rate_hz)
    }

    fn frames_hint(&self) -> Option<u64> {
        Some(self.frames + u64::from(self.tail_bytes > 0))
    }

    /// Read the next frame's bytes and convert them into `frame`'s depth. Allocation-free
    /// (but for errors); called once per frame on the capture thread. A truncated last frame is a transient [`SourceError::BadFrame`] naming its byte offset,
    /// then the stream ends.
    fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
        let index = self.next;
        let frame_bytes = self.format.frame_bytes();
        let offset = index * frame_bytes;
        if index > self.frames || (index == self.frames && self.tail_bytes == 0) {
            return Ok(SourceStatus::EndOfStream);
        }
        self.next += 1;
        let bad = |what: String| SourceError::BadFrame {
            frame: index,
            source: DatasetError::invalid(&self.path, what),
        };
        if index == self.frames {
            return Err(bad(format!(
                "frame {index} is truncated: it starts at byte offset {offset} and needs \
                 {frame_bytes} bytes, the file ends after {}",
                self.tail_bytes
            )));
        }
        let start = Instant::now();
        let does_not_fit = |source| SourceError::DoesNotFit {
            frame: index,
            source,
        };
        frame
            .set_intrinsics(self.format.intrinsics)
            .map_err(does_not_fit)?;
        if frame.pixel_count() as u64 * 2 != frame_bytes {
            return Err(does_not_fit(crate::frame::FrameError::SizeMismatch {
                buffer: crate::frame::FrameBuffer::Depth,
                expected: frame.pixel_count(),
                got: (frame_bytes / 2) as usize,
            }));
        }
        self.file
            .seek(SeekFrom::Start(offset))
            .and_then(|_| self.file.read_exact(&mut self.bytes))
            .map_err(|e| bad(format!("frame {index} at byte offset {offset}: {e}")))?;
        let scale = self.format.scale;
        for (out, b) in frame
            .depth_mm_mut()
            .iter_mut()
            .zip(self.bytes.chunks_exact(2))
        {
            *out = scale.to_mm(u16::from_le_bytes([b[0], b[1]]));
        }
        Ok(release_depth_frame(
            frame,
            index,
            index as f64 * (1.0 / self.format.rate_hz as f64),
            &self.name,
            start,
            &mut self.pacer,
        ))
    }
}

/// Writes a raw depth dump (little-endian u16 at `scale`).
#[derive(Debug)]
pub struct RawWriter {
    path: PathBuf,
    out: BufWriter<std::fs::File>,
    pixels: usize,
    scale: DepthScale,
    frames: u64,
    clipped_px: u64,
}

impl RawWriter {
    /// Create (or truncate) the dump at `path` for frames of `pixels` pixels.
    ///
    /// # Errors
    /// `Invalid` for a non-positive scale; `Io` when the file cannot be created.
    pub fn create(
        path: impl Into<PathBuf>,
        pixels: usize,
        scale: DepthScale,
    ) -> Result<Self, DatasetError> {
        let path = path.into();
        if !scale.is_valid() {
            return Err(DatasetError::invalid(&path, "depth unit must be positive"));
        }
        let file =
            std::fs::File::create(&path).map_err(|e| DatasetError::io(&path, e, "raw dump"))?;
        Ok(RawWriter {
            out: BufWriter::new(file),
            path,
            pixels,
            scale,
            frames: 0,
            clipped_px: 0,
        })
    }

    /// Append one frame (millimetres, row-major).
    ///
    /// # Errors
    /// `Invalid` for a wrong pixel count; `Io` on write errors.
    pub fn write_frame(&mut self, depth_mm: &[u16]) -> Result<(), DatasetError> {
        if depth_mm.len() != self.pixels {
            return Err(DatasetError::invalid(
                &self.path,
                format!(
                    "frame {}: {} pixels, frames are {}",
                    self.frames,
                    depth_mm.len(),
                    self.pixels
                ),
            ));
        }
        for &mm in depth_mm {
            let raw = self.scale.from_mm(mm).unwrap_or_else(|| {
                self.clipped_px += 1;
                0
            });
            self.out
                .write_all(&raw.to_le_bytes())
                .map_err(|e| DatasetError::io(&self.path, e, "raw dump"))?;
        }
        self.frames += 1;
        Ok(())
    }

    /// Flush the file. Returns the frames written and the pixels stored as 0 because their
    /// depth did not fit 16 bits at this scale.
    ///
    /// # Errors
    /// `Io` on write errors.
    pub fn finish(mut self) -> Result<(u64, u64), DatasetError> {
        self.out
            .flush()
            .map_err(|e| DatasetError::io(&self.path, e, "raw dump"))?;
        Ok((self.frames, self.clipped_px))
    }

    /// The dump's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Dataset;
    use crate::source::test_data;

    fn format() -> RawFormat {
        RawFormat {
            intrinsics: test_data::intrinsics(),
            scale: DepthScale::MILLIMETRES,
            rate_hz: 30.0,
        }
    }

    /// Dump scene_1 of a fresh test dataset to `<root>/depth.raw` at `scale`.
    fn export(tag: &str, frames: u32, scale: DepthScale) -> (Dataset, PathBuf) {
        let root = test_data::dataset(tag, frames);
        let ds = Dataset::open(&root).unwrap();
        let path = root.join("depth.raw");
        let mut w = RawWriter::create(&path, ds.intrinsics().pixel_count(), scale).unwrap();
        for i in 0..frames {
            w.write_frame(&ds.read_frame("scene_1", i).unwrap().depth_mm)
                .unwrap();
        }
        assert_eq!(w.finish().unwrap(), (frames as u64, 0));
        (ds, path)
    }

    #[test]
    fn replays_the_dump_bit_for_bit_at_the_given_rate() {
        for (tag, scale) in [
            ("raw_mm", DepthScale::MILLIMETRES),
            ("raw_tum", DepthScale::per_metre(5000.0)),
        ] {
            let (ds, path) = export(tag, 3, scale);
            assert_eq!(
                std::fs::metadata(&path).unwrap().len(),
                3 * format().frame_bytes()
            );
            let mut src = RawSource::open(
                &path,
                RawFormat { scale, ..format() },
                Pacing::AsFastAsPossible,
            )
            .unwrap();
            assert_eq!(src.frames_hint(), Some(3));
            let mut frame = DepthFrame::new(test_data::WIDTH, test_data::HEIGHT);
            for i in 0..3u32 {
                assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
                let f = ds.read_frame("scene_1", i).unwrap();
                assert_eq!(frame.depth_mm(), &f.depth_mm[..], "{tag} frame {i}");
                assert_eq!(frame.index, i as u64);
                assert_eq!(frame.timestamp_s, i as f64 * (1.0 / 30.0));
                assert!(frame.detections.is_empty());
            }
            assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::EndOfStream);
            std::fs::remove_dir_all(ds.root()).ok();
        }
    }

    #[test]
    fn the_bytes_are_little_endian_u16() {
        let dir = test_data::temp_dir("raw_le");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("d.raw");
        std::fs::write(&path, [0x34, 0x12, 0x00, 0x01]).unwrap();
        let k = Intrinsics {
            fx: 2.0,
            fy: 2.0,
            cx: 0.5,
            cy: 0.0,
            width: 2,
            height: 1,
        };
        let f = RawFormat {
            intrinsics: k,
            scale: DepthScale::MILLIMETRES,
            rate_hz: 10.0,
        };
        let mut src = RawSource::open(&path, f, Pacing::AsFastAsPossible).unwrap();
        let mut frame = DepthFrame::new(2, 1);
        src.fill(&mut frame).unwrap();
        assert_eq!(frame.depth_mm(), &[0x1234, 0x0100]);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_truncated_last_frame_names_its_byte_offset_then_the_stream_ends() {
        let (ds, path) = export("raw_truncated", 2, DepthScale::MILLIMETRES);
        let full = std::fs::read(&path).unwrap();
        let cut = full.len() - 1000;
        std::fs::write(&path, &full[..cut]).unwrap();
        let mut src = RawSource::open(&path, format(), Pacing::AsFastAsPossible).unwrap();
        assert_eq!(src.frame_count(), 1);
        assert_eq!(src.frames_hint(), Some(2));
        let mut frame = DepthFrame::new(test_data::WIDTH, test_data::HEIGHT);
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
        let err = src.fill(&mut frame).unwrap_err();
        assert!(err.is_transient());
        let msg = err.to_string();
        let offset = format().frame_bytes();
        assert!(
            msg.contains(&path.display().to_string())
                && msg.contains(&format!("byte offset {offset}"))
                && msg.contains(&format!("ends after {}", cut as u64 - offset)),
            "{msg}"
        );
        assert_eq!(frame.index, 0, "the failed frame left the frame alone");
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::EndOfStream);
        std::fs::remove_dir_all(ds.root()).ok();
    }

    #[test]
    fn missing_or_empty_dumps_and_bad_formats_are_fatal() {
        let dir = test_data::temp_dir("raw_errors");
        std::fs::create_dir_all(&dir).unwrap();
        let missing = dir.join("none.raw");
        let err = RawSource::open(&missing, format(), Pacing::AsFastAsPossible)
            .err()
            .unwrap();
        assert!(!err.is_transient());
        assert!(err.to_string().contains("none.raw"), "{err}");
        let empty = dir.join("empty.raw");
        std::fs::write(&empty, []).unwrap();
        let err = RawSource::open(&empty, format(), Pacing::AsFastAsPossible)
            .err()
            .unwrap();
        assert!(err.to_string().contains("empty"), "{err}");
        std::fs::write(&empty, [0; 4]).unwrap();
        let f = RawFormat {
            rate_hz: 0.0,
            ..format()
        };
        let err = RawSource::open(&empty, f, Pacing::AsFastAsPossible)
            .err()
            .unwrap();
        assert!(err.to_string().contains("rate 0 Hz"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
