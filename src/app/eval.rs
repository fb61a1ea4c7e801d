//! `icaps eval`: score a prediction file against a dataset's ground truth.

use crate::Error;
use crate::dataset::Dataset;
use crate::dataset::ObjectAnnotation;
use crate::dataset::annotation::FrameAnnotation;
use crate::dataset::prediction::{Prediction, read_predictions};
use crate::eval::EvalError;
use crate::eval::chamfer::sample_surface;
use crate::eval::failures::{FailureInput, failure_report};
use crate::eval::report::{GroundTruthFrame, Report, ShapeLookup, evaluate};
use crate::mesh::Mesh;
use crate::rng::Rng;
use nalgebra::Point3;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Surface samples per shape for the Chamfer distance (the reference uses 10,000).
pub const CHAMFER_SAMPLES: usize = 10_000;

/// Shapes for the Chamfer distance: predicted PLYs named by the predictions, ground-truth
/// models from the mesh each one's `dataset.json` entry names.
struct FileShapes {
    root: PathBuf,
    pred_dir: PathBuf,
    /// Model name and its mesh, relative to `root`.
    meshes: HashMap<String, String>,
}

fn surface_points(path: &Path, seed: u64) -> Result<Vec<Point3<f32>>, EvalError> {
    let mesh = Mesh::read(path).map_err(|e| EvalError::InvalidInput {
        what: e.to_string(),
    })?;
    if mesh.triangles.is_empty() {
        return Ok(mesh.vertices);
    }
    sample_surface(
        &mesh.vertices,
        &mesh.triangles,
        CHAMFER_SAMPLES,
        &mut Rng::new(seed),
    )
}

impl ShapeLookup for FileShapes {
    fn predicted_points(&self, prediction: &Prediction) -> Result<Vec<Point3<f32>>, EvalError> {
        let rel = prediction.shape_ply.as_deref().unwrap_or_default();
        surface_points(&self.pred_dir.join(rel), 1)
    }

    fn model_points(&self, model: &str) -> Result<Vec<Point3<f32>>, EvalError> {
        let mesh = self
            .meshes
            .get(model)
            .ok_or_else(|| EvalError::InvalidInput {
                what: format!("model `{model}` is not listed in dataset.json"),
            })?;
        surface_points(&self.root.join(mesh), 2)
    }
}

/// Evaluate `pred` against the dataset at `dataset`, write the JSON report to `json`, and
/// return the Markdown tables.
///
/// # Errors
/// The dataset or the predictions cannot be read, or they do not fit together.
pub fn run(
    dataset: &Path,
    pred: &Path,
    json: &Path,
    max_frames: Option<u32>,
) -> crate::Result<String> {
    let report = evaluate_first_frames(dataset, pred, max_frames)?;
    let text = serde_json::to_string_pretty(&report)
        .map_err(|e| Error::Usage(format!("cannot serialise the report: {e}")))?;
    std::fs::write(json, text).map_err(|source| Error::Io {
        path: json.to_path_buf(),
        source,
    })?;
    Ok(report.to_markdown())
}

/// Evaluate a prediction file against a dataset.
///
/// # Errors
/// As [`run`].
pub fn evaluate_files(dataset: &Path, pred: &Path) -> crate::Result<Report> {
    evaluate_first_frames(dataset, pred, None)
}

/// Evaluate a prediction file against the first `max_frames` frames of every sequence (all
/// when `None`), for runs that tracked only the start of each sequence.
///
/// # Errors
/// As [`run`].
pub fn evaluate_first_frames(
    dataset: &Path,
    pred: &Path,
    max_frames: Option<u32>,
) -> crate::Result<Report> {
    evaluate_scenes(dataset, pred, max_frames, None)
}

/// The ground truth an evaluation reads: every scene's annotations and target instance ids.
struct Truth {
    scenes: Vec<(String, Vec<FrameAnnotation>, Vec<u8>)>,
    intrinsics: crate::geometry::Intrinsics,
}

impl Truth {
    fn read(ds: &Dataset, scenes: Option<&[String]>) -> crate::Result<Truth> {
        let mut per_scene = Vec::new();
        for scene in ds
            .info()
            .scenes
            .iter()
            .filter(|s| scenes.is_none_or(|names| names.contains(&s.name)))
        {
            per_scene.push((
                scene.name.clone(),
                ds.annotations(&scene.name)?.to_vec(),
                scene.target_ids(),
            ));
        }
        Ok(Truth {
            scenes: per_scene,
            intrinsics: ds.intrinsics(),
        })
    }

    /// Every target of every frame below `limit`, with the frame's annotation.
    fn targets(
        &self,
        limit: u32,
    ) -> impl Iterator<Item = (&str, &FrameAnnotation, &ObjectAnnotation)> + '_ {
        self.scenes.iter().flat_map(move |(name, frames, targets)| {
            frames
                .iter()
                .filter(move |f| f.frame < limit)
                .flat_map(move |f| {
                    f.objects
                        .iter()
                        .filter(|o| targets.contains(&o.instance_id))
                        .map(move |o| (name.as_str(), f, o))
                })
        })
    }
}

/// As [`evaluate_first_frames`], on the named scenes only (all when `None`).
///
/// # Errors
/// As [`evaluate_files`].
pub fn evaluate_scenes(
    dataset: &Path,
    pred: &Path,
    max_frames: Option<u32>,
    scenes: Option<&[String]>,
) -> crate::Result<Report> {
    let limit = max_frames.unwrap_or(u32::MAX);
    let ds = Dataset::open(dataset)?;
    let predictions = read_predictions(pred)?;
    let truth = Truth::read(&ds, scenes)?;
    let gt: Vec<GroundTruthFrame<'_>> = truth
        .targets(limit)
        .map(|(sequence, f, object)| GroundTruthFrame {
            sequence,
            frame: f.frame,
            object,
        })
        .collect();
    let shapes = FileShapes {
        root: dataset.to_path_buf(),
        pred_dir: pred.parent().map(Path::to_path_buf).unwrap_or_default(),
        meshes: ds
            .info()
            .models
            .iter()
            .map(|m| (m.name.clone(), m.mesh.clone()))
            .collect(),
    };
    Ok(evaluate(&gt, &predictions, Some(&shapes))?)
}

/// The failure report of `pred` against the dataset at `dataset` (first `max_frames` frames of
/// every sequence): written as Markdown to `out` and as JSON beside it (`.json`). Returns the
/// Markdown. The target's detection is the one whose track hint is the target's instance
/// (the simulated detector's; evaluation only).
///
/// # Errors
/// The dataset or the predictions cannot be read, or a file cannot be written.
pub fn failures(
    dataset: &Path,
    pred: &Path,
    out: &Path,
    max_frames: Option<u32>,
) -> crate::Result<String> {
    let ds = Dataset::open(dataset)?;
    let predictions = read_predictions(pred)?;
    let truth = Truth::read(&ds, None)?;
    let k = truth.intrinsics;
    let inputs: Vec<FailureInput<'_>> = truth
        .targets(max_frames.unwrap_or(u32::MAX))
        .map(|(sequence, f, object)| FailureInput {
            sequence,
            frame: f.frame,
            object,
            detection_box_px: f
                .detections
                .iter()
                .find(|d| d.track_hint == Some(u32::from(object.instance_id)))
                .map(|d| d.box_px),
            intrinsics: &k,
        })
        .collect();
    let report = failure_report(&inputs, &predictions);
    let markdown = report.to_markdown();
    let json = serde_json::to_string_pretty(&report)
        .map_err(|e| Error::Usage(format!("cannot serialise the failure report: {e}")))?;
    for (path, text) in [
        (out.to_path_buf(), &markdown),
        (out.with_extension("json"), &json),
    ] {
        std::fs::write(&path, text).map_err(|source| Error::Io { path, source })?;
    }
    Ok(markdown)
}
