//! Replay of a TUM RGB-D style recording, and a writer of one.
//!
//! # Layout
//!
//! ```text
//! DIR/depth.txt        `# comment` lines, then one line per frame: `timestamp path`, the
//!                      timestamp in seconds (TUM: Unix time), the path relative to DIR,
//!                      in time order
//! DIR/depth/*.png      16-bit grey depth, `scale` units per metre (TUM: 5000), 0 = no data
//! DIR/camera.toml      (optional, written by TumWriter) the camera, in the
//!                      `firmware_config/cameras/*.toml` format
//! ```
//!
//! TUM ships no detections: frames carry none (a detector adapter adds them). Timestamps are
//! passed on as recorded (absolute for the TUM sequences), so a [`crate::sink::tum::TumSink`]
//! trajectory lines up with the sequence's own ground truth.

use super::recorded::{
    DepthScale, rate_from_timestamps, read_depth_png, release_depth_frame, write_camera_file,
};
use super::{DepthSource, Pacer, Pacing, SourceError, SourceStatus};
use crate::dataset::{DatasetError, png, read_text, write_atomically};
use crate::frame::DepthFrame;
use crate::geometry::Intrinsics;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// TUM's depth scale: 5000 raw units per metre (0.2 mm a unit).
pub const TUM_UNITS_PER_M: f64 = 5000.0;

/// One line of `depth.txt`.
#[derive(Debug, Clone, PartialEq)]
pub struct TumEntry {
    /// Recorded time, seconds.
    pub timestamp_s: f64,
    /// The depth PNG, relative to the recording's folder.
    pub path: PathBuf,
    /// 1-based line in `depth.txt` (for messages).
    pub line: usize,
}

/// Parse a `depth.txt` (or `rgb.txt`) list: `#` comments and blank lines skipped, then
/// `timestamp path` per line, timestamps finite and non-decreasing.
///
/// # Errors
/// `Invalid` naming the file and the line for a malformed line.
pub fn parse_depth_list(path: &Path, text: &str) -> Result<Vec<TumEntry>, DatasetError> {
    let mut entries: Vec<TumEntry> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = |why: &str| {
            DatasetError::invalid(
                path,
                format!("line {}: {why}, expected `timestamp path`: `{line}`", i + 1),
            )
        };
        let mut fields = line.split_whitespace();
        let (Some(t), Some(file), None) = (fields.next(), fields.next(), fields.next()) else {
            return Err(bad("not two fields"));
        };
        let timestamp_s: f64 = t
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite())
            .ok_or_else(|| bad("the timestamp is not a number"))?;
        if let Some(prev) = entries.last()
            && timestamp_s < prev.timestamp_s
        {
            return Err(bad(&format!(
                "the timestamp goes back in time (line {} has {})",
                prev.line, prev.timestamp_s
            )));
        }
        entries.push(TumEntry {
            timestamp_s,
            path: PathBuf::from(file),
            line: i + 1,
        });
    }
    Ok(entries)
}

/// A TUM RGB-D style recording, frame by frame.
pub struct TumSource {
    dir: PathBuf,
    name: String,
    entries: Vec<TumEntry>,
    intrinsics: Intrinsics,
    scale: DepthScale,
    rate_hz: f32,
    next: usize,
    /// The PNG decoder's output, reused for every frame.
    bytes: Vec<u8>,
    pacer: Pacer,
}

impl TumSource {
    /// Open the recording in `dir` for a camera `intrinsics` (its size is the images' size),
    /// depth `scale` (TUM: [`DepthScale::per_metre`]`(`[`TUM_UNITS_PER_M`]`)`).
    ///
    /// # Errors
    /// [`SourceError::Recording`] when `depth.txt` is missing or has a malformed line (the
    /// error names file and line), lists no frame, or the scale is not positive.
    pub fn open(
        dir: impl Into<PathBuf>,
        intrinsics: Intrinsics,
        scale: DepthScale,
        pacing: Pacing,
    ) -> Result<Self, SourceError> {
        let dir = dir.into();
        let list = dir.join("depth.txt");
        let text = read_text(&list, "TUM depth list `timestamp path` per line")
            .map_err(SourceError::Recording)?;
        let entries = parse_depth_list(&list, &text).map_err(SourceError::Recording)?;
        if entries.is_empty() {
            return Err(SourceError::Recording(DatasetError::invalid(
                &list,
                "lists no frame",
            )));
        }
        if !scale.is_valid() {
            return Err(SourceError::Recording(DatasetError::invalid(
                &list,
                format!(
                    "depth scale {} mm per unit must be positive",
                    scale.mm_per_unit
                ),
            )));
        }
        let rate_hz = rate_from_timestamps(entries.iter().map(|e| e.timestamp_s));
        let name = dir
            .file_name()
            .map_or_else(|| "tum".to_string(), |n| n.to_string_lossy().into_owned());
        Ok(TumSource {
            dir,
            name,
            entries,
            intrinsics,
            scale,
            rate_hz,
            next: 0,
            bytes: Vec::new(),
            pacer: Pacer::new(pacing, rate_hz),
        })
    }

    /// Play at `pacing` from the next frame on (e.g. once [`TumSource::rate_hz`] is known).
    pub fn set_pacing(&mut self, pacing: Pacing) {
        self.pacer = Pacer::new(pacing, self.rate_hz);
    }

    /// The frames `depth.txt` lists.
    pub fn entries(&self) -> &[TumEntry] {
        &self.entries
    }

    /// The nominal rate: one over the median spacing of the timestamps, Hz.
    pub fn rate_hz(&self) -> f32 {
        self.rate_hz
    }
}

impl DepthSource for TumSource {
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
        Some(self.entries.len() as u64)
    }

    /// Decode the next PNG (the decoder allocates its temporaries) straight into `frame`'s
    /// depth; no detections.
    fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
        let Some(entry) = self.entries.get(self.next) else {
            return Ok(SourceStatus::EndOfStream);
        };
        let index = self.next as u64;
        self.next += 1;
        let start = Instant::now();
        frame
            .set_intrinsics(self.intrinsics)
            .map_err(|source| SourceError::DoesNotFit {
                frame: index,
                source,
            })?;
        read_depth_png(
            &self.dir.join(&entry.path),
            index,
            self.scale,
            &mut self.bytes,
            frame,
        )?;
        Ok(release_depth_frame(
            frame,
            index,
            entry.timestamp_s,
            &self.name,
            start,
            &mut self.pacer,
        ))
    }
}

/// Writes a TUM RGB-D style recording: `depth/<timestamp>.png`, then `depth.txt` and
/// `camera.toml` on [`TumWriter::finish`].
#[derive(Debug)]
pub struct TumWriter {
    dir: PathBuf,
    intrinsics: Intrinsics,
    scale: DepthScale,
    list: String,
    frames: u32,
    /// Pixels written as 0 because their depth did not fit 16 bits at this scale.
    clipped_px: u64,
    raw: Vec<u16>,
    bytes: Vec<u8>,
    png: Vec<u8>,
}

impl TumWriter {
    /// Start a recording in `dir` (created, with `dir/depth/`).
    ///
    /// # Errors
    /// `Invalid` for a non-positive scale or a folder that already holds a `depth.txt`; `Io`
    /// when the folders cannot be created.
    pub fn create(
        dir: impl Into<PathBuf>,
        intrinsics: Intrinsics,
        scale: DepthScale,
    ) -> Result<Self, DatasetError> {
        let dir = dir.into();
        let list = dir.join("depth.txt");
        if !scale.is_valid() {
            return Err(DatasetError::invalid(&list, "depth scale must be positive"));
        }
        if list.exists() {
            return Err(DatasetError::invalid(
                &list,
                "a recording is already there; remove it or write elsewhere",
            ));
        }
        let depth = dir.join("depth");
        std::fs::create_dir_all(&depth).map_err(|e| DatasetError::io(&depth, e, "depth folder"))?;
        Ok(TumWriter {
            dir,
            intrinsics,
            scale,
            list: format!(
                "# depth maps\n# {} units per metre, 0 = no data\n# timestamp filename\n",
                1000.0 / scale.mm_per_unit
            ),
            frames: 0,
            clipped_px: 0,
            raw: Vec::new(),
            bytes: Vec::new(),
            png: Vec::new(),
        })
    }

    /// Write one depth image (millimetres, row-major, the intrinsics' size) taken at
    /// `timestamp_s`, which must not be earlier than the previous frame's.
    ///
    /// # Errors
    /// `Invalid` for a wrong pixel count; `Io` on write errors.
    pub fn write_frame(&mut self, timestamp_s: f64, depth_mm: &[u16]) -> Result<(), DatasetError> {
        let k = self.intrinsics;
        let file = format!("depth/{timestamp_s:.6}.png");
        let path = self.dir.join(&file);
        if depth_mm.len() != k.pixel_count() {
            return Err(DatasetError::invalid(
                &path,
                format!(
                    "{} pixels, the camera is {}×{}",
                    depth_mm.len(),
                    k.width,
                    k.height
                ),
            ));
        }
        self.raw.clear();
        for &mm in depth_mm {
            let raw = self.scale.from_mm(mm).unwrap_or_else(|| {
                self.clipped_px += 1;
                0
            });
            self.raw.push(raw);
        }
        png::write_l16(
            &path,
            k.width,
            k.height,
            &self.raw,
            &mut self.bytes,
            &mut self.png,
        )?;
        // `{}` writes the shortest text that parses back to the same f64: timestamps replay
        // bit for bit.
        let _ = writeln!(self.list, "{timestamp_s} {file}");
        self.frames += 1;
        Ok(())
    }

    /// Finish: write `depth.txt` (temp file + rename) and `camera.toml`. Returns the frames
    /// written and the pixels stored as 0 because their depth did not fit 16 bits.
    ///
    /// # Errors
    /// `Io` on write errors.
    pub fn finish(self) -> Result<(u32, u64), DatasetError> {
        write_camera_file(
            &self.dir.join("camera.toml"),
            &self.intrinsics,
            self.scale.mm_per_unit,
            "The camera of this TUM-style recording (written by icaps).\n\
             fx, fy, cx, cy: pixels. depth_unit_mm: millimetres per raw depth unit.",
        )?;
        write_atomically(&self.dir.join("depth.txt"), self.list.as_bytes())?;
        Ok((self.frames, self.clipped_px))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Dataset;
    use crate::source::test_data;

    fn tum_scale() -> DepthScale {
        DepthScale::per_metre(TUM_UNITS_PER_M)
    }

    /// Export scene_1 of a fresh test dataset as TUM into `<root>/tum`.
    fn export(tag: &str, frames: u32) -> (Dataset, PathBuf) {
        let root = test_data::dataset(tag, frames);
        let ds = Dataset::open(&root).unwrap();
        let dir = root.join("tum");
        let mut w = TumWriter::create(&dir, ds.intrinsics(), tum_scale()).unwrap();
        for i in 0..frames {
            let f = ds.read_frame("scene_1", i).unwrap();
            w.write_frame(f.annotation.timestamp_s, &f.depth_mm)
                .unwrap();
        }
        assert_eq!(w.finish().unwrap(), (frames, 0));
        (ds, dir)
    }

    fn open(dir: &Path, pacing: Pacing) -> Result<TumSource, SourceError> {
        TumSource::open(dir, test_data::intrinsics(), tum_scale(), pacing)
    }

    #[test]
    fn replays_the_exported_depth_bit_for_bit_with_its_timestamps() {
        let (ds, dir) = export("tum_roundtrip", 4);
        let mut src = open(&dir, Pacing::AsFastAsPossible).unwrap();
        assert_eq!(src.frames_hint(), Some(4));
        assert!((src.rate_hz() - 30.0).abs() < 0.01, "{}", src.rate_hz());
        let mut frame = DepthFrame::new(test_data::WIDTH, test_data::HEIGHT);
        // Stale detections must be cleared: TUM has none.
        frame.detection_mask_mut().fill(3);
        let mut n = 0;
        while src.fill(&mut frame).unwrap() == SourceStatus::Frame {
            let f = ds.read_frame("scene_1", n).unwrap();
            assert_eq!(frame.depth_mm(), &f.depth_mm[..], "frame {n}");
            assert_eq!(frame.timestamp_s, f.annotation.timestamp_s);
            assert_eq!(frame.index, n as u64);
            assert!(frame.detections.is_empty());
            assert!(frame.detection_mask().iter().all(|&m| m == 255));
            assert_eq!(*frame.intrinsics(), test_data::intrinsics());
            n += 1;
        }
        assert_eq!(n, 4);
        assert!(frame.depth_mm().iter().filter(|&&d| d > 0).count() > 1000);
        std::fs::remove_dir_all(ds.root()).ok();
    }

    #[test]
    fn the_camera_file_written_beside_it_reads_back() {
        let (ds, dir) = export("tum_camera", 1);
        let c = crate::source::camera::CameraConfig::load(&dir.join("camera.toml")).unwrap();
        assert_eq!(c.intrinsics, ds.intrinsics());
        assert!((c.depth_unit_m - 0.0002).abs() < 1e-9);
        std::fs::remove_dir_all(ds.root()).ok();
    }

    #[test]
    fn recorded_pacing_takes_the_recorded_time() {
        let (ds, dir) = export("tum_paced", 4);
        let a = ds.annotations("scene_1").unwrap();
        let span = a[3].timestamp_s - a[0].timestamp_s;
        let mut src = open(&dir, Pacing::Recorded { fps: 30.0 }).unwrap();
        let mut frame = DepthFrame::new(test_data::WIDTH, test_data::HEIGHT);
        let t0 = Instant::now();
        while src.fill(&mut frame).unwrap() == SourceStatus::Frame {}
        let wall = t0.elapsed().as_secs_f64();
        // Never early; late by at most the decoding of four small PNGs and the scheduler.
        assert!(wall >= span, "{wall} s for {span} s recorded");
        assert!(wall < span + 0.25, "{wall} s for {span} s recorded");
        std::fs::remove_dir_all(ds.root()).ok();
    }

    #[test]
    fn list_errors_name_the_file_and_line() {
        let p = Path::new("rec/depth.txt");
        let ok = parse_depth_list(p, "# c\n\n1.5 depth/a.png\n1.5 depth/b.png\n").unwrap();
        assert_eq!(ok.len(), 2);
        assert_eq!(ok[1].line, 4);
        for (text, needle) in [
            ("# c\n1.0\n", "line 2: not two fields"),
            ("1.0 a.png extra\n", "line 1: not two fields"),
            ("x a.png\n", "line 1: the timestamp is not a number"),
            ("nan a.png\n", "line 1: the timestamp is not a number"),
            ("2.0 a.png\n1.0 b.png\n", "line 2: the timestamp goes back"),
        ] {
            let e = parse_depth_list(p, text).unwrap_err().to_string();
            assert!(e.contains("rec/depth.txt") && e.contains(needle), "{e}");
        }
    }

    #[test]
    fn a_missing_list_is_fatal_and_names_it() {
        let dir = test_data::temp_dir("tum_nolist");
        std::fs::create_dir_all(&dir).unwrap();
        let err = open(&dir, Pacing::AsFastAsPossible).err().unwrap();
        assert!(!err.is_transient());
        assert!(
            err.to_string()
                .contains(&dir.join("depth.txt").display().to_string()),
            "{err}"
        );
        std::fs::write(dir.join("depth.txt"), "# only comments\n").unwrap();
        let err = open(&dir, Pacing::AsFastAsPossible).err().unwrap();
        assert!(err.to_string().contains("lists no frame"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn missing_and_truncated_pngs_are_transient_and_a_wrong_size_is_fatal() {
        let (ds, dir) = export("tum_bad", 4);
        let entries = open(&dir, Pacing::AsFastAsPossible)
            .unwrap()
            .entries()
            .to_vec();
        let truncated = dir.join(&entries[1].path);
        let bytes = std::fs::read(&truncated).unwrap();
        std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
        let missing = dir.join(&entries[2].path);
        std::fs::remove_file(&missing).unwrap();
        let small = dir.join(&entries[3].path);
        png::write_l16(&small, 4, 4, &[0; 16], &mut Vec::new(), &mut Vec::new()).unwrap();

        let mut src = open(&dir, Pacing::AsFastAsPossible).unwrap();
        let mut frame = DepthFrame::new(test_data::WIDTH, test_data::HEIGHT);
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
        let before = frame.depth_mm().to_vec();
        for (path, index) in [(&truncated, 1), (&missing, 2)] {
            let err = src.fill(&mut frame).unwrap_err();
            assert!(err.is_transient(), "{err}");
            assert!(matches!(err, SourceError::BadFrame { frame, .. } if frame == index));
            assert!(
                err.to_string().contains(&path.display().to_string()),
                "{err}"
            );
            assert_eq!(
                frame.depth_mm(),
                &before[..],
                "a failed frame changes nothing"
            );
        }
        let err = src.fill(&mut frame).unwrap_err();
        assert!(!err.is_transient(), "{err}");
        let msg = err.to_string();
        assert!(
            msg.contains(&small.display().to_string()) && msg.contains("4×4"),
            "{msg}"
        );
        std::fs::remove_dir_all(ds.root()).ok();
    }
}
