//! Our prediction file (JSON lines, [`crate::dataset::prediction`]): one line per tracked object
//! per frame, which `icaps eval` scores against a dataset's ground truth.
//!
//! `sequence` is the scene folder name (given at creation, since one run tracks one scene),
//! `frame` the report's frame index (the frame number in the scene for a replay), `track_id`
//! the object's track id, and `time_ms` the object's total tracker time.

use super::{PoseReport, PoseSink, SinkError};
use crate::dataset::prediction::Prediction;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Writes [`Prediction`] JSON lines. Every line reaches the buffered writer whole, and the
/// writer empties its buffer only before a line that does not fit: the file never ends in a
/// partial line, however the process stops.
pub struct JsonlSink {
    path: PathBuf,
    sequence: String,
    out: BufWriter<File>,
    /// The line being written (reused).
    line: Vec<u8>,
}

/// The writer's buffer, bytes: many lines (a line with a 64-float latent is about 1.5 kB).
const BUFFER_BYTES: usize = 1 << 16;

impl JsonlSink {
    /// Create (or truncate) `path` and write the predictions of scene `sequence` to it.
    ///
    /// # Errors
    /// [`SinkError::Io`] when the file cannot be created.
    pub fn create(path: impl Into<PathBuf>, sequence: &str) -> Result<Self, SinkError> {
        let path = path.into();
        let file = File::create(&path).map_err(|source| io(&path, source))?;
        Ok(JsonlSink::with_file(path, sequence, file))
    }

    /// Append the predictions of scene `sequence` to `path` (created if absent), to gather the
    /// scenes of a dataset in one file.
    ///
    /// # Errors
    /// [`SinkError::Io`] when the file cannot be opened.
    pub fn append(path: impl Into<PathBuf>, sequence: &str) -> Result<Self, SinkError> {
        let path = path.into();
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|source| io(&path, source))?;
        Ok(JsonlSink::with_file(path, sequence, file))
    }

    fn with_file(path: PathBuf, sequence: &str, file: File) -> Self {
        JsonlSink {
            path,
            sequence: sequence.to_string(),
            out: BufWriter::with_capacity(BUFFER_BYTES, file),
            line: Vec::with_capacity(4096),
        }
    }
}

fn io(path: &Path, source: std::io::Error) -> SinkError {
    SinkError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl PoseSink for JsonlSink {
    fn publish(&mut self, out: &PoseReport) -> Result<(), SinkError> {
        let frame = u32::try_from(out.frame_index).map_err(|_| SinkError::Unrepresentable {
            path: self.path.clone(),
            frame: out.frame_index,
            what: "the prediction format numbers frames with 32 bits",
        })?;
        for o in &out.objects {
            let mut p = Prediction::of_object(&self.sequence, frame, o);
            p.latent = (!o.latent.is_empty()).then(|| o.latent.to_vec());
            self.line.clear();
            serde_json::to_writer(&mut self.line, &p).map_err(|e| io(&self.path, e.into()))?;
            self.line.push(b'\n');
            self.out
                .write_all(&self.line)
                .map_err(|e| io(&self.path, e))?;
        }
        Ok(())
    }

    /// Flush, then sync the file to its disk: a robot powered off after the run keeps it.
    fn finish(&mut self) -> Result<(), SinkError> {
        self.out.flush().map_err(|e| io(&self.path, e))?;
        self.out.get_ref().sync_all().map_err(|e| io(&self.path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::prediction::read_predictions;
    use crate::report::tests::report;

    fn temp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("icaps-jsonl-{}-{name}", std::process::id()))
    }

    #[test]
    fn writes_predictions_that_eval_reads() {
        let path = temp("basic.jsonl");
        let mut sink = JsonlSink::create(&path, "scene_2").unwrap();
        let a = report(0, &[1, 2]);
        let b = report(1, &[1]);
        sink.publish(&a).unwrap();
        sink.publish(&b).unwrap();
        sink.publish(&report(2, &[])).unwrap();
        sink.finish().unwrap();
        let preds = read_predictions(&path).unwrap();
        std::fs::remove_file(&path).ok();
        let keys: Vec<_> = preds.iter().map(|p| p.key()).collect();
        assert_eq!(
            keys,
            vec![("scene_2", 0, 1), ("scene_2", 0, 2), ("scene_2", 1, 1)]
        );
        let o = &a.objects[1];
        let p = &preds[1];
        assert_eq!(p.category, o.category);
        assert!(p.rotation().angle_to(&o.camera_from_object.rotation) < 1e-6);
        assert_eq!(p.translation(), o.camera_from_object.translation_m);
        assert_eq!(p.size_m, o.camera_from_object.size_m);
        assert_eq!(p.extents_m, o.extents_m);
        assert_eq!(p.latent.as_deref(), Some(&[0.5, -0.25][..]));
        assert_eq!(p.time_ms, Some(4.5));
    }

    #[test]
    fn append_gathers_scenes_in_one_file() {
        let path = temp("append.jsonl");
        std::fs::remove_file(&path).ok();
        for scene in ["scene_1", "scene_2"] {
            let mut sink = JsonlSink::append(&path, scene).unwrap();
            sink.publish(&report(0, &[1])).unwrap();
            sink.finish().unwrap();
        }
        let preds = read_predictions(&path).unwrap();
        std::fs::remove_file(&path).ok();
        assert_eq!(preds.len(), 2);
        assert_eq!(preds[1].sequence, "scene_2");
    }

    #[test]
    fn errors_name_the_file() {
        let path = temp("no-such-dir").join("x.jsonl");
        let err = JsonlSink::create(&path, "s").err().unwrap();
        assert!(err.to_string().contains("no-such-dir"), "{err}");
        let ok = temp("big.jsonl");
        let mut sink = JsonlSink::create(&ok, "s").unwrap();
        let err = sink.publish(&report(1 << 33, &[1])).unwrap_err();
        std::fs::remove_file(&ok).ok();
        assert!(matches!(err, SinkError::Unrepresentable { frame, .. } if frame == 1 << 33));
    }
}
