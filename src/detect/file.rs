//! Detections from outside: the boxes and masks of a robot's own 2D detector and segmenter,
//! from a file, matched to the depth frames of any source ([`FileDetections`], `icaps track
//! --source SPEC --detections FILE`).
//!
//! The file is JSON lines, one depth frame's detections a line:
//!
//! ```text
//! {"frame": 17, "timestamp_s": 0.567, "detections": [
//!   {"category": "mug", "score": 0.93, "bbox_px": [212, 140, 301, 236], "track_id": 4,
//!    "mask_rle": {"size": [480, 640], "counts": [153613, 12, 466, 15, ...]}}]}
//! ```
//!
//! (one line in the file). `frame` is the depth frame's index in the stream, `timestamp_s` its
//! time on the stream's clock; a file gives one or the other (or both) on every line, and lines
//! are matched by `frame` when every line has one, else by the nearest timestamp within half a
//! frame interval. `bbox_px` is `[x0, y0, x1, y1]` in pixels; `track_id` is optional (the
//! detector's own 2D track id, a hint for association). A mask is either `mask_rle`, COCO's
//! run-length encoding (`size` `[height, width]`, column-major runs starting with background,
//! `counts` as a list or as COCO's compressed string, as `pycocotools.mask.encode` writes it),
//! or `mask_png`, an 8-bit PNG of the frame's size (non-zero: the object), relative to the
//! file's folder. A detection without a mask is dropped (the tracker needs the pixels).
//!
//! Late or missing detections never block tracking: a frame without a line has no detections
//! (the tracks go on from the depth alone and are lost after `lost.frames_to_lose`). Frames
//! without a line, lines never used and detections dropped (no mask, a mask of another size)
//! are counted and reported at the end of the run.

use crate::Category;
use crate::dataset::DatasetError;
use crate::frame::{DepthFrame, FrameDetection, NO_DETECTION};
use crate::source::{DepthSource, SourceError, SourceStatus};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// One detection as a file gives it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExternalDetection {
    pub category: Category,
    pub score: f32,
    pub bbox_px: [f32; 4],
    #[serde(default)]
    pub track_id: Option<u32>,
    #[serde(default)]
    pub mask_rle: Option<Rle>,
    #[serde(default)]
    pub mask_png: Option<PathBuf>,
}

/// COCO run-length encoding of a binary mask.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rle {
    /// `[height, width]`.
    pub size: [u32; 2],
    pub counts: RleCounts,
}

/// The runs, as a list or as COCO's compressed string.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum RleCounts {
    Runs(Vec<u32>),
    Compressed(String),
}

/// One line of the file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectionLine {
    #[serde(default)]
    pub frame: Option<u64>,
    #[serde(default)]
    pub timestamp_s: Option<f64>,
    pub detections: Vec<ExternalDetection>,
}

impl DetectionLine {
    /// One line of the format, checked: a frame index or a finite `timestamp_s`, scores in
    /// `[0, 1]`, ordered finite boxes, RLE runs that cover their size (a compressed string is
    /// decoded to runs here).
    ///
    /// # Errors
    /// What is wrong, naming the detection.
    pub fn parse(text: &str) -> Result<DetectionLine, String> {
        let mut line: DetectionLine =
            serde_json::from_str(text.trim_start_matches('\u{feff}')).map_err(|e| e.to_string())?;
        if line.frame.is_none() && line.timestamp_s.is_none_or(|t| !t.is_finite()) {
            return Err("neither a frame index nor a finite timestamp_s".into());
        }
        for (j, d) in line.detections.iter_mut().enumerate() {
            let b = d.bbox_px;
            if !(0.0..=1.0).contains(&d.score) {
                return Err(format!("detection {j}: score {} is not in [0, 1]", d.score));
            }
            if !(b.iter().all(|v| v.is_finite()) && b[0] < b[2] && b[1] < b[3]) {
                return Err(format!(
                    "detection {j}: bbox_px {b:?} is not [x0, y0, x1, y1]"
                ));
            }
            if let Some(rle) = &mut d.mask_rle {
                if let RleCounts::Compressed(s) = &rle.counts {
                    let r = decode_compressed(s)
                        .map_err(|e| format!("detection {j}: mask_rle: {e}"))?;
                    rle.counts = RleCounts::Runs(r);
                }
                if let RleCounts::Runs(r) = &rle.counts {
                    let [h, w] = rle.size;
                    let total: u64 = r.iter().map(|&x| u64::from(x)).sum();
                    if total != u64::from(h) * u64::from(w) {
                        return Err(format!(
                            "detection {j}: mask_rle runs cover {total} pixels, its size {h}×{w}"
                        ));
                    }
                }
            }
        }
        Ok(line)
    }
}

/// Replace `frame`'s detections and mask with `line`'s; mask PNGs are read relative to `base`
/// (`None`: a line without files, e.g. from the network, whose PNG masks are dropped), into
/// `png` (reused). Returns the detections dropped: without a usable mask, or beyond the
/// frame's capacity.
pub fn apply_line(
    line: &DetectionLine,
    base: Option<&Path>,
    frame: &mut DepthFrame,
    png: &mut Vec<u8>,
) -> u64 {
    super::arrivals::clear_detections(frame);
    let (mut id, mut dropped) = (0u8, 0u64);
    for d in &line.detections {
        if id == NO_DETECTION - 1 || !paint(d, id + 1, base, frame, png) {
            dropped += 1;
            continue;
        }
        id += 1;
        frame.offer_detection(FrameDetection {
            mask_id: id,
            track_hint: d.track_id,
            category: d.category,
            box_px: d.bbox_px,
            score: d.score,
        });
    }
    dropped
}

/// Paint detection `d` into the frame's mask as `id`; whether it has pixels.
fn paint(
    d: &ExternalDetection,
    id: u8,
    base: Option<&Path>,
    frame: &mut DepthFrame,
    png: &mut Vec<u8>,
) -> bool {
    let (w, h) = (frame.width(), frame.height());
    if let Some(Rle {
        size,
        counts: RleCounts::Runs(runs),
    }) = &d.mask_rle
    {
        if *size != [h, w] {
            return false;
        }
        let mask = frame.detection_mask_mut();
        let (mut p, mut any) = (0usize, false);
        for (k, &run) in runs.iter().enumerate() {
            let run = run as usize;
            if k % 2 == 1 {
                // Column-major: pixel p is at row p % h, column p / h.
                for q in p..p + run {
                    let (row, col) = (q % h as usize, q / h as usize);
                    mask[row * w as usize + col] = id;
                }
                any |= run > 0;
            }
            p += run;
        }
        return any;
    }
    if let (Some(file), Some(dir)) = (&d.mask_png, base) {
        let path = dir.join(file);
        if crate::dataset::png::read_l8(&path, "detection mask", w, h, png).is_err() {
            return false;
        }
        let mask = frame.detection_mask_mut();
        let mut any = false;
        for (m, &v) in mask.iter_mut().zip(png.iter()) {
            if v != 0 {
                *m = id;
                any = true;
            }
        }
        return any;
    }
    false
}

/// How lines are matched to depth frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MatchBy {
    Frame,
    /// The nearest timestamp within this many seconds.
    Time {
        tolerance_s: f64,
    },
}

/// A detection file, read and checked.
#[derive(Debug, Clone)]
pub struct DetectionFile {
    path: PathBuf,
    /// Sorted by frame or by timestamp, whichever the file is matched by; every RLE mask's
    /// counts decoded to [`RleCounts::Runs`] once, here.
    lines: Vec<DetectionLine>,
    by_frame: bool,
}

/// COCO run-length counts of the pixels of `mask` (row-major, `width × height`) equal to `id`:
/// column-major runs starting with background, what [`Rle`] reads back.
pub fn encode_runs(mask: &[u8], width: usize, height: usize, id: u8) -> Vec<u32> {
    let mut runs = vec![0u32];
    let mut inside = false;
    for col in 0..width {
        for row in 0..height {
            let on = mask[row * width + col] == id;
            if on != inside {
                runs.push(0);
                inside = on;
            }
            if let Some(last) = runs.last_mut() {
                *last += 1;
            }
        }
    }
    runs
}

/// Decode COCO's compressed RLE string (`pycocotools`' `rleFrString`): each run a signed
/// varint of 5-bit groups offset by 48, from the third on a difference to the run two before.
///
/// # Errors
/// A character outside the alphabet, a run that ends mid-way or is negative.
pub fn decode_compressed(s: &str) -> Result<Vec<u32>, String> {
    let bytes = s.as_bytes();
    let mut runs: Vec<i64> = Vec::new();
    let mut p = 0;
    while p < bytes.len() {
        let (mut x, mut k, mut more) = (0i64, 0u32, true);
        while more {
            let Some(&b) = bytes.get(p) else {
                return Err("the string ends inside a run".into());
            };
            if !(48..48 + 64).contains(&b) || k > 12 {
                return Err(format!("character {:?} at {p} is not a run", b as char));
            }
            let c = i64::from(b - 48);
            x |= (c & 0x1f) << (5 * k);
            more = c & 0x20 != 0;
            p += 1;
            k += 1;
            if !more && c & 0x10 != 0 {
                x |= -1i64 << (5 * k);
            }
        }
        if runs.len() > 2 {
            x += runs[runs.len() - 2];
        }
        runs.push(x);
    }
    runs.into_iter()
        .map(|r| u32::try_from(r).map_err(|_| format!("run {r} is not a pixel count")))
        .collect()
}

impl DetectionFile {
    /// Read and check the file at `path`.
    ///
    /// # Errors
    /// [`DatasetError::Invalid`] naming the file and line: bad JSON, a score outside [0, 1], a
    /// box that is not finite and ordered, an RLE whose runs do not cover its size, both or
    /// neither of `frame` and `timestamp_s` across lines as described in the module docs, two
    /// lines for one frame.
    pub fn read(path: &Path) -> Result<DetectionFile, DatasetError> {
        let text = crate::dataset::read_text(path, "detection file")?;
        let bad =
            |line: usize, why: String| DatasetError::invalid(path, format!("line {line}: {why}"));
        let mut lines = Vec::new();
        for (i, l) in text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
        {
            let line = DetectionLine::parse(l).map_err(|why| bad(i + 1, why))?;
            lines.push(line);
        }
        let by_frame = lines.iter().all(|l| l.frame.is_some());
        if !by_frame
            && !lines
                .iter()
                .all(|l| l.timestamp_s.is_some_and(f64::is_finite))
        {
            return Err(DatasetError::invalid(
                path,
                "some lines have only a frame index, others only a timestamp: give one of them on every line",
            ));
        }
        if by_frame {
            lines.sort_by_key(|l| l.frame);
            if let Some(w) = lines.windows(2).find(|w| w[0].frame == w[1].frame) {
                return Err(DatasetError::invalid(
                    path,
                    format!("two lines for frame {}", w[0].frame.unwrap_or(0)),
                ));
            }
        } else {
            lines.sort_by(|a, b| {
                let t = |l: &DetectionLine| l.timestamp_s.unwrap_or(0.0);
                t(a).total_cmp(&t(b))
            });
        }
        Ok(DetectionFile {
            path: path.to_path_buf(),
            lines,
            by_frame,
        })
    }

    /// How this file is matched, for a stream at `rate_hz`.
    pub fn match_by(&self, rate_hz: f32) -> MatchBy {
        if self.by_frame {
            MatchBy::Frame
        } else {
            MatchBy::Time {
                tolerance_s: super::arrivals::tolerance_s(Some(rate_hz)),
            }
        }
    }

    /// Lines in the file.
    pub fn len(&self) -> usize {
        self.lines.len()
    }

    pub fn is_empty(&self) -> bool {
        self.lines.is_empty()
    }

    /// The line for a frame with this index and timestamp, if any.
    fn find(&self, index: u64, timestamp_s: f64, by: MatchBy) -> Option<usize> {
        match by {
            MatchBy::Frame => self
                .lines
                .binary_search_by_key(&Some(index), |l| l.frame)
                .ok(),
            MatchBy::Time { tolerance_s } => {
                if !timestamp_s.is_finite() {
                    return None;
                }
                let t = |i: usize| self.lines[i].timestamp_s.unwrap_or(f64::NAN);
                let at = self
                    .lines
                    .partition_point(|l| l.timestamp_s.unwrap_or(0.0) < timestamp_s);
                [at.checked_sub(1), Some(at)]
                    .into_iter()
                    .flatten()
                    .filter(|&i| i < self.lines.len())
                    .filter(|&i| (t(i) - timestamp_s).abs() <= tolerance_s)
                    .min_by(|&a, &b| {
                        (t(a) - timestamp_s)
                            .abs()
                            .total_cmp(&(t(b) - timestamp_s).abs())
                    })
            }
        }
    }
}

/// What a [`FileDetections`] did over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FileDetectionCounts {
    /// Frames that had a line.
    pub matched: u64,
    /// Frames without a line (no detections on them).
    pub missing: u64,
    /// Detections dropped: without a mask, or with a mask of another size or unreadable.
    pub dropped: u64,
}

/// A source whose frames get their detections from a [`DetectionFile`] (any the source had
/// are replaced).
pub struct FileDetections<S> {
    inner: S,
    file: DetectionFile,
    by: MatchBy,
    used: Vec<bool>,
    counts: FileDetectionCounts,
    /// A mask PNG's pixels, reused.
    png: Vec<u8>,
}

impl<S: DepthSource> FileDetections<S> {
    pub fn new(inner: S, file: DetectionFile) -> Self {
        let by = file.match_by(inner.nominal_rate_hz().unwrap_or(30.0));
        let used = vec![false; file.len()];
        FileDetections {
            inner,
            file,
            by,
            used,
            counts: FileDetectionCounts::default(),
            png: Vec::new(),
        }
    }

    pub fn counts(&self) -> FileDetectionCounts {
        self.counts
    }
}

impl<S: DepthSource> DepthSource for FileDetections<S> {
    crate::source::forward_to_inner!(inner);

    fn notes(&self, out: &mut Vec<String>) {
        self.inner.notes(out);
        let c = self.counts;
        let unused = self.used.iter().filter(|u| !**u).count();
        out.push(format!(
            "detections from {}: {} frames matched, {} frames without a line, {} lines never \
             used, {} detections dropped (no mask, or a mask of another size)",
            self.file.path.display(),
            c.matched,
            c.missing,
            unused,
            c.dropped
        ));
    }

    /// Fill from the inner source, then replace the frame's detections and mask with its line's.
    fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
        let status = self.inner.fill(frame)?;
        if status == SourceStatus::EndOfStream {
            return Ok(status);
        }
        let Some(li) = self.file.find(frame.index, frame.timestamp_s, self.by) else {
            super::arrivals::clear_detections(frame);
            self.counts.missing += 1;
            return Ok(status);
        };
        self.counts.matched += 1;
        self.used[li] = true;
        let base = self.file.path.parent().unwrap_or(Path::new("."));
        self.counts.dropped += apply_line(&self.file.lines[li], Some(base), frame, &mut self.png);
        Ok(status)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compressed_rle_decodes_as_pycocotools_writes_it() {
        // pycocotools.mask.encode of a 4×3 mask (column-major) with pixels 3..7 set:
        // runs [3, 4, 5] → "33<" ... checked against the encoder below.
        let encode = |runs: &[i64]| -> String {
            // pycocotools' rleToString.
            let mut s = String::new();
            for (i, &r) in runs.iter().enumerate() {
                let mut x = r;
                if i > 2 {
                    x -= runs[i - 2];
                }
                let mut more = true;
                while more {
                    let mut c = x & 0x1f;
                    x >>= 5;
                    more = if c & 0x10 != 0 { x != -1 } else { x != 0 };
                    if more {
                        c |= 0x20;
                    }
                    s.push((c as u8 + 48) as char);
                }
            }
            s
        };
        for runs in [
            vec![3i64, 4, 5],
            vec![0, 307200],
            vec![153613, 12, 466, 15, 460, 30, 152604],
            vec![5, 1, 1, 1, 100000, 2, 3],
        ] {
            let s = encode(&runs);
            let back = decode_compressed(&s).unwrap();
            assert_eq!(
                back.iter().map(|&r| i64::from(r)).collect::<Vec<_>>(),
                runs,
                "{s}"
            );
        }
        assert!(decode_compressed("3\u{7f}").is_err());
        assert!(decode_compressed("S").is_err(), "a run that never ends");
    }

    fn write(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("icaps-detfile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn lines_are_checked_and_matched_by_frame_or_by_the_nearest_time() {
        let det = r#"{"category":"mug","score":0.9,"bbox_px":[1,0,3,2],"mask_rle":{"size":[2,4],"counts":[2,2,4]}}"#;
        let by_frame = write(
            "frames.jsonl",
            &format!("{{\"frame\":3,\"detections\":[{det}]}}\n{{\"frame\":1,\"detections\":[]}}\n"),
        );
        let f = DetectionFile::read(&by_frame).unwrap();
        assert_eq!(f.match_by(30.0), MatchBy::Frame);
        assert_eq!(f.find(3, 0.0, MatchBy::Frame), Some(1));
        assert_eq!(f.find(2, 0.0, MatchBy::Frame), None);

        let by_time = write(
            "times.jsonl",
            &format!(
                "{{\"timestamp_s\":0.1,\"detections\":[{det}]}}\n{{\"timestamp_s\":0.0333,\"detections\":[]}}\n"
            ),
        );
        let f = DetectionFile::read(&by_time).unwrap();
        let by = f.match_by(30.0);
        assert_eq!(
            by,
            MatchBy::Time {
                tolerance_s: 0.5 / 30.0
            }
        );
        assert_eq!(f.find(0, 0.1 + 0.01, by), Some(1));
        assert_eq!(f.find(0, 0.04, by), Some(0));
        assert_eq!(
            f.find(0, 0.066, by),
            None,
            "between two lines, near neither"
        );

        for (text, why) in [
            (
                format!("{{\"detections\":[{det}]}}"),
                "neither a frame index",
            ),
            (
                det.replace("0.9", "1.5")
                    .replace("{\"category", "{\"frame\":1,\"detections\":[{\"category")
                    + "]}",
                "score 1.5",
            ),
            (
                format!(
                    "{{\"frame\":1,\"detections\":[{}]}}",
                    det.replace("[2,2,4]", "[2,2,5]")
                ),
                "cover 9 pixels, its size 2×4",
            ),
            (
                "{\"frame\":1,\"detections\":[]}\n{\"frame\":1,\"detections\":[]}".into(),
                "two lines for frame 1",
            ),
            (
                "{\"frame\":1,\"detections\":[]}\n{\"timestamp_s\":1.0,\"detections\":[]}".into(),
                "give one of them",
            ),
        ] {
            let e = DetectionFile::read(&write("bad.jsonl", &text))
                .unwrap_err()
                .to_string();
            assert!(e.contains(why), "{text}: {e}");
        }
    }

    #[test]
    fn a_frame_gets_its_lines_masks_and_boxes_and_the_rest_is_counted() {
        use crate::geometry::Intrinsics;
        /// Four 4×2 frames, index i at time i / 30.
        struct Frames(u64);
        impl DepthSource for Frames {
            fn intrinsics(&self) -> Intrinsics {
                *DepthFrame::new(4, 2).intrinsics()
            }
            fn size(&self) -> (u32, u32) {
                (4, 2)
            }
            fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
                if self.0 == 4 {
                    return Ok(SourceStatus::EndOfStream);
                }
                frame.index = self.0;
                frame.timestamp_s = self.0 as f64 / 30.0;
                self.0 += 1;
                Ok(SourceStatus::Frame)
            }
        }
        // Frame 1: one mask (column-major runs: 2 background, then rows 0-1 of column 1);
        // frame 2: a detection without a mask and one of another size; frame 9: never seen.
        let ok = r#"{"category":"can","score":0.8,"bbox_px":[1,0,2,2],"track_id":5,"mask_rle":{"size":[2,4],"counts":[2,2,4]}}"#;
        let other = r#"{"category":"can","score":0.8,"bbox_px":[1,0,2,2],"mask_rle":{"size":[1,8],"counts":[2,2,4]}}"#;
        let bare = r#"{"category":"can","score":0.8,"bbox_px":[1,0,2,2]}"#;
        let path = write(
            "run.jsonl",
            &format!(
                "{{\"frame\":1,\"detections\":[{ok}]}}\n{{\"frame\":2,\"detections\":[{bare},{other}]}}\n{{\"frame\":9,\"detections\":[]}}\n"
            ),
        );
        let mut source = FileDetections::new(Frames(0), DetectionFile::read(&path).unwrap());
        let mut frame = DepthFrame::new(4, 2);
        let mut seen = Vec::new();
        while source.fill(&mut frame).unwrap() == SourceStatus::Frame {
            seen.push((frame.detections.len(), frame.detection_mask().to_vec()));
        }
        let n = NO_DETECTION;
        assert_eq!(seen[0], (0, vec![n; 8]));
        assert_eq!(seen[1], (1, vec![n, 1, n, n, n, 1, n, n]));
        assert_eq!(seen[2].0, 0);
        let c = source.counts();
        assert_eq!((c.matched, c.missing, c.dropped), (2, 2, 2));
        let mut notes = Vec::new();
        source.notes(&mut notes);
        assert!(notes[0].contains("1 lines never used"), "{notes:?}");
    }
}
