//! The prediction file: JSON lines, one object in one frame per line.
//!
//! ```text
//! {"sequence":"scene_3","frame":17,"track_id":2,"category":"mug",
//!  "rotation_wxyz":[w,x,y,z],"translation_m":[x,y,z],"extents_m":[x,y,z],"size_m":0.19,
//!  "latent":[...],"shape_ply":"shapes/scene_3_2_0017.ply","time_ms":12.5}
//! ```
//!
//! (one line in the file). `sequence` is the scene folder name; `track_id` is the detection
//! track id, which is the ground-truth instance id of the target the track was started on; the
//! pose is `camera_from_object` (NOCS canonical object frame, metres) with the size `size_m`
//! (box diagonal) and the box side lengths `extents_m` (metres). `latent`, `shape_ply` (a PLY of
//! the reconstructed surface in the object frame, metres) and `time_ms` (tracker time for the
//! frame) are optional. Unknown fields are rejected, and so is a second line for the same
//! `(sequence, frame, track_id)`.

use crate::Category;
use crate::geometry::ObjectPose;
use crate::report::{KeyframeRecord, TrackState};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

/// Why a prediction file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum PredictionError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    /// A line is not a prediction (bad JSON, an unknown or missing field, a value out of
    /// range, or a second line for the same sequence, frame and track).
    #[error("{path}:{line}: {what}")]
    Bad {
        path: std::path::PathBuf,
        line: usize,
        what: String,
    },
}

/// How far from 1 the norm of `rotation_wxyz` may be (printing with 4 decimals stays inside;
/// a vector that is not a unit quaternion at all does not).
const QUATERNION_NORM_TOLERANCE: f32 = 1e-3;

/// One line of the prediction file: the estimate for one tracked object in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Prediction {
    /// Scene folder name, e.g. `scene_3`.
    pub sequence: String,
    /// Frame index in the scene.
    pub frame: u32,
    /// The track's id: the ground-truth instance id of the target it was started on.
    pub track_id: u32,
    pub category: Category,
    /// `camera_from_object` rotation as a unit quaternion `[w, x, y, z]`.
    pub rotation_wxyz: [f32; 4],
    /// Object centre in the camera frame, metres.
    pub translation_m: [f32; 3],
    /// Side lengths of the estimated box along the object axes, metres.
    pub extents_m: [f32; 3],
    /// Estimated box diagonal, metres.
    pub size_m: f32,
    /// Shape latent code, if the tracker estimates shape.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latent: Option<Vec<f32>>,
    /// Path of a PLY of the reconstructed surface (object frame, metres).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shape_ply: Option<String>,
    /// Tracker time spent on this object in this frame, milliseconds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_ms: Option<f32>,
    /// The track's state in this frame (`tracking`, or `lost` while it waits for a detection
    /// to start again from).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state: Option<TrackState>,
    /// Times the track was started so far (1 + its re-initialisations).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub starts: Option<u32>,
    /// On a keyframe: the refined pose, the pose had it been turned down, and the verdict
    /// (for `icaps eval --failures` to tell whether the verdict was right).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keyframe: Option<KeyframeRecord>,
}

impl Prediction {
    /// The prediction of one object of a frame's report: its pose, box and tracker time (when
    /// measured); no latent (a caller that wants it per line adds it).
    pub fn of_object(sequence: &str, frame: u32, o: &crate::report::TrackedObject) -> Self {
        let mut p = Prediction::new(
            sequence,
            frame,
            o.track_id,
            o.category,
            &o.camera_from_object,
            o.extents_m,
        );
        p.time_ms = (o.timings.total_ms > 0.0).then_some(o.timings.total_ms);
        p.state = Some(o.state);
        p.starts = Some(o.starts);
        p.keyframe = o.keyframe;
        p
    }

    /// A prediction without the optional fields, from a pose and box extents.
    pub fn new(
        sequence: &str,
        frame: u32,
        track_id: u32,
        category: Category,
        pose: &ObjectPose,
        extents_m: [f32; 3],
    ) -> Self {
        let q = pose.rotation.quaternion();
        Prediction {
            sequence: sequence.to_string(),
            frame,
            track_id,
            category,
            rotation_wxyz: [q.w, q.i, q.j, q.k],
            translation_m: pose.translation_m.into(),
            extents_m,
            size_m: pose.size_m,
            latent: None,
            shape_ply: None,
            time_ms: None,
            state: None,
            starts: None,
            keyframe: None,
        }
    }

    /// The rotation, renormalised.
    pub fn rotation(&self) -> UnitQuaternion<f32> {
        let [w, x, y, z] = self.rotation_wxyz;
        UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z))
    }

    /// The translation, metres.
    pub fn translation(&self) -> Vector3<f32> {
        Vector3::from(self.translation_m)
    }

    /// The pose and size as an [`ObjectPose`].
    pub fn pose(&self) -> ObjectPose {
        ObjectPose::new(self.rotation(), self.translation(), self.size_m)
    }

    /// The key a prediction is matched to ground truth by: `(sequence, frame, track_id)`.
    pub fn key(&self) -> (&str, u32, u32) {
        (&self.sequence, self.frame, self.track_id)
    }

    /// Check the values a parsed line can still get wrong; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.sequence.is_empty() {
            return Err("`sequence` is empty".into());
        }
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        let norm = self.rotation_wxyz.iter().map(|x| x * x).sum::<f32>().sqrt();
        if !finite(&self.rotation_wxyz) || (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(format!(
                "`rotation_wxyz` {:?} is not a unit quaternion (norm {norm})",
                self.rotation_wxyz
            ));
        }
        if !finite(&self.translation_m) {
            return Err(format!(
                "`translation_m` {:?} is not finite",
                self.translation_m
            ));
        }
        if !finite(&self.extents_m) || self.extents_m.iter().any(|&e| e < 0.0) {
            return Err(format!(
                "`extents_m` {:?} must be finite and ≥ 0",
                self.extents_m
            ));
        }
        if !(self.size_m > 0.0 && self.size_m.is_finite()) {
            return Err(format!("`size_m` {} must be finite and > 0", self.size_m));
        }
        if let Some(latent) = &self.latent
            && !finite(latent)
        {
            return Err("`latent` has a value that is not finite".into());
        }
        if let Some(t) = self.time_ms
            && !(t >= 0.0 && t.is_finite())
        {
            return Err(format!("`time_ms` {t} must be finite and ≥ 0"));
        }
        Ok(())
    }
}

/// Read a prediction file. Blank lines are skipped.
///
/// # Errors
/// [`PredictionError::Io`] when the file cannot be read; [`PredictionError::Bad`], naming the file
/// and the 1-based line, for a line that is not valid JSON, has an unknown or missing field or a
/// value out of range (see [`Prediction::validate`]), or repeats an earlier line's
/// `(sequence, frame, track_id)`.
pub fn read_predictions(path: &Path) -> Result<Vec<Prediction>, PredictionError> {
    let text = std::fs::read_to_string(path).map_err(|source| PredictionError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |line: usize, what: String| PredictionError::Bad {
        path: path.to_path_buf(),
        line,
        what,
    };
    // A byte-order mark (editors on some systems write one) is not part of the first line.
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let mut out = Vec::new();
    let mut seen: HashMap<(String, u32, u32), usize> = HashMap::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        if raw.trim().is_empty() {
            continue;
        }
        let p: Prediction = serde_json::from_str(raw).map_err(|e| bad(line, e.to_string()))?;
        p.validate().map_err(|what| bad(line, what))?;
        let key = (p.sequence.clone(), p.frame, p.track_id);
        if let Some(first) = seen.insert(key, line) {
            return Err(bad(
                line,
                format!(
                    "second prediction for sequence `{}`, frame {}, track {} (first on line {first})",
                    p.sequence, p.frame, p.track_id
                ),
            ));
        }
        out.push(p);
    }
    Ok(out)
}

/// Write predictions as JSON lines (creating or truncating the file).
///
/// # Errors
/// [`PredictionError::Io`] when the file cannot be created or written.
pub fn write_predictions(path: &Path, predictions: &[Prediction]) -> Result<(), PredictionError> {
    let io = |source: std::io::Error| PredictionError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut w = std::io::BufWriter::new(file);
    for p in predictions {
        serde_json::to_writer(&mut w, p).map_err(|e| io(e.into()))?;
        w.write_all(b"\n").map_err(io)?;
    }
    w.flush().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_path(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!(
            "icaps_prediction_{}_{}_{name}",
            std::process::id(),
            std::thread::current()
                .name()
                .unwrap_or("t")
                .replace("::", "_")
        ))
    }

    fn sample() -> Prediction {
        let pose = ObjectPose::new(
            UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
            Vector3::new(0.1, -0.05, 0.8),
            0.19,
        );
        Prediction::new("scene_3", 17, 2, Category::Mug, &pose, [0.1, 0.12, 0.09])
    }

    #[test]
    fn documented_line_parses() {
        let line = r#"{"sequence":"scene_3","frame":17,"track_id":2,"category":"mug","rotation_wxyz":[1,0,0,0],"translation_m":[0.1,0.2,0.9],"extents_m":[0.1,0.12,0.09],"size_m":0.19,"latent":[0.5,-0.25],"shape_ply":"shapes/a.ply","time_ms":12.5}"#;
        let p: Prediction = serde_json::from_str(line).unwrap();
        assert_eq!(p.key(), ("scene_3", 17, 2));
        assert_eq!(p.category, Category::Mug);
        assert_eq!(p.latent.as_deref(), Some(&[0.5, -0.25][..]));
        assert_eq!(p.shape_ply.as_deref(), Some("shapes/a.ply"));
        assert_eq!(p.time_ms, Some(12.5));
        assert!(p.validate().is_ok());
        assert_eq!(p.rotation(), UnitQuaternion::identity());
    }

    #[test]
    fn write_read_round_trip() {
        let mut a = sample();
        let mut b = sample();
        b.frame = 18;
        b.latent = Some(vec![0.25; 4]);
        b.time_ms = Some(3.5);
        a.shape_ply = Some("x.ply".into());
        let path = temp_path("round_trip.jsonl");
        write_predictions(&path, &[a.clone(), b.clone()]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count(), 2);
        assert!(!text.lines().next().unwrap().contains("latent"), "{text}");
        let back = read_predictions(&path).unwrap();
        assert_eq!(back, vec![a.clone(), b.clone()]);
        // The same file with a byte-order mark reads the same.
        std::fs::write(&path, format!("\u{feff}{text}")).unwrap();
        let back = read_predictions(&path).unwrap();
        std::fs::remove_file(&path).ok();
        assert_eq!(back, vec![a, b]);
    }

    #[test]
    fn errors_name_the_file_and_line() {
        let good = serde_json::to_string(&sample()).unwrap();
        let mut other = sample();
        other.frame = 99;
        let other = serde_json::to_string(&other).unwrap();
        let mut scaled = sample();
        scaled.rotation_wxyz = scaled.rotation_wxyz.map(|c| 2.0 * c);
        let scaled = serde_json::to_string(&scaled).unwrap();
        let cases: Vec<(String, &str)> = vec![
            (format!("{good}\n\n{{not json"), ":3:"),
            (good.replace("\"frame\"", "\"frames\""), "unknown field"),
            (good.replace("\"size_m\":0.19", "\"size_m\":-1.0"), "size_m"),
            (format!("{other}\n{good}\n{good}"), "first on line 2"),
            (scaled, "not a unit quaternion"),
            (
                good.replace("\"category\":\"mug\"", "\"category\":\"cup\""),
                "cup",
            ),
        ];
        for (i, (text, needle)) in cases.into_iter().enumerate() {
            let path = temp_path(&format!("bad_{i}.jsonl"));
            std::fs::write(&path, &text).unwrap();
            let err = read_predictions(&path).unwrap_err();
            std::fs::remove_file(&path).ok();
            let msg = err.to_string();
            assert!(msg.contains(&path.display().to_string()), "{msg}");
            assert!(msg.contains(needle), "case {i}: `{msg}` lacks `{needle}`");
            assert!(matches!(err, PredictionError::Bad { .. }));
        }
        let missing = temp_path("does_not_exist.jsonl");
        assert!(matches!(
            read_predictions(&missing),
            Err(PredictionError::Io { .. })
        ));
    }
}
