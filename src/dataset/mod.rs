//! Datasets on disk: our sequences in the NOCS-REAL275 test layout with ground truth and
//! detections in JSON, and a reader for the real NOCS-REAL275 layout.
//!
//! See [`annotation`] for the in-memory types.
//!
//! # Dataset layout
//!
//! ```text
//! ROOT/dataset.json               DatasetInfo: format_version, suite, seed, rate_hz, intrinsics,
//!                                 scenes, models. Written last (temp file + rename): a folder
//!                                 without it is an unfinished dataset.
//! ROOT/models/<model>.ply         canonical mesh of each instance (unit box diagonal, NOCS
//!                                 frame); ModelInfo::mesh holds the path relative to ROOT
//! ROOT/scene_N/XXXX_depth.png     16-bit grey PNG, depth in mm, 0 = no data
//! ROOT/scene_N/XXXX_mask.png      8-bit grey PNG, true instance id, 255 = background (NOCS)
//! ROOT/scene_N/XXXX_meta.txt      one line per object of the scene, visible or not:
//!                                 "instance_id class_id model_name" (NOCS layout)
//! ROOT/scene_N/XXXX_det_mask.png  8-bit grey PNG, detection id, 255 = none
//! ROOT/scene_N/annotations.json   [FrameAnnotation, ...]: ground truth and detections of every
//!                                 frame, in frame order (written when the scene is finished)
//! ```
//!
//! `XXXX` is the frame index zero-padded to 4 digits; frames of a scene are numbered from 0
//! without gaps (dropped frames show as gaps in `timestamp_s`). Images are `width × height` of
//! the dataset's intrinsics. Every JSON object rejects unknown fields.
//!
//! [`DatasetWriter`] writes this layout and [`Dataset`] reads and validates it. The real
//! NOCS-REAL275 test set becomes one of these datasets by `scripts/nocs_to_icaps.py`.

pub mod annotation;
pub mod meta;
pub(crate) mod png;
pub mod prediction;
mod reader;
mod writer;

pub use annotation::{
    DatasetInfo, FrameAnnotation, FrameData, ModelInfo, ObjectAnnotation, SceneInfo, SceneObject,
};
pub use meta::MetaLine;
pub use reader::Dataset;
pub(crate) use reader::check_intrinsics;
pub use writer::DatasetWriter;

use std::path::{Path, PathBuf};

/// Why a dataset could not be written or read. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file could not be opened, read, created or written.
    #[error("{path}: {source}")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    /// A file exists but its content is wrong (truncated PNG, wrong image size, bad JSON, ...).
    #[error("{path}: {what}")]
    Invalid {
        path: std::path::PathBuf,
        what: String,
    },
    /// A file the layout requires is not there.
    #[error("{path}: missing ({what})")]
    Missing {
        path: std::path::PathBuf,
        what: String,
    },
}

impl DatasetError {
    /// An [`DatasetError::Invalid`] for `path`.
    pub(crate) fn invalid(path: &Path, what: impl Into<String>) -> Self {
        DatasetError::Invalid {
            path: path.to_path_buf(),
            what: what.into(),
        }
    }

    /// An I/O error on `path`; "not found" becomes [`DatasetError::Missing`] with `what`.
    pub(crate) fn io(path: &Path, source: std::io::Error, what: &str) -> Self {
        if source.kind() == std::io::ErrorKind::NotFound {
            DatasetError::Missing {
                path: path.to_path_buf(),
                what: what.to_string(),
            }
        } else {
            DatasetError::Io {
                path: path.to_path_buf(),
                source,
            }
        }
    }
}

/// The file name of one of a frame's files: `XXXX_<kind>`.
pub(crate) fn frame_file(dir: &Path, frame: u32, kind: &str) -> PathBuf {
    dir.join(format!("{frame:04}_{kind}"))
}

/// Read a whole file; a missing file is [`DatasetError::Missing`] with `what`.
pub(crate) fn read_text(path: &Path, what: &str) -> Result<String, DatasetError> {
    use crate::settings::TextRead;
    crate::settings::read_text_at_most(path, MAX_TEXT_BYTES).map_err(|e| match e {
        TextRead::Io(e) => DatasetError::io(path, e, what),
        TextRead::TooLarge { bytes } => DatasetError::invalid(
            path,
            format!(
                "{} bytes; at most {} MiB of {what} is read",
                bytes.map_or_else(|| "over".to_string(), |b| b.to_string()),
                MAX_TEXT_BYTES >> 20
            ),
        ),
    })
}

/// The largest text file (JSON, `meta.txt`, `depth.txt`) a reader takes: far more than any
/// annotation file of a long recording, far less than memory.
pub(crate) const MAX_TEXT_BYTES: u64 = 256 << 20;

/// Parse JSON from a file (at most [`MAX_TEXT_BYTES`]); errors name the file and serde's line
/// and column.
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(
    path: &Path,
    what: &str,
) -> Result<T, DatasetError> {
    let text = read_text(path, what)?;
    serde_json::from_str(&text).map_err(|e| DatasetError::invalid(path, format!("bad JSON: {e}")))
}

/// Write `bytes` to `path` through a temporary file and a rename, so a reader never sees a
/// half-written file.
pub(crate) fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(|e| DatasetError::io(&tmp, e, "temporary file"))?;
    std::fs::rename(&tmp, path).map_err(|e| DatasetError::io(path, e, "rename of temporary file"))
}

/// A scene folder name: non-empty ASCII letters, digits, `_` and `-` (no separators, no `..`).
pub(crate) fn is_valid_name(name: &str) -> bool {
    !name.is_empty()
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_text_file_larger_than_any_annotation_file_is_refused_unread() {
        let dir = std::env::temp_dir().join(format!("icaps-read-text-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("annotations.json");
        // Sparse: 300 MiB on paper, nothing on disk.
        let f = std::fs::File::create(&path).unwrap();
        f.set_len(300 << 20).unwrap();
        drop(f);
        let e = read_json::<Vec<u32>>(&path, "scene annotations")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("314572800 bytes; at most 256 MiB of scene annotations is read"),
            "{e}"
        );
        std::fs::write(&path, b"[1, 2]").unwrap();
        assert_eq!(read_json::<Vec<u32>>(&path, "x").unwrap(), vec![1, 2]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
