//! `icaps oracle`: a prediction file made from the ground truth, optionally perturbed by known
//! offsets, to check the yardstick (and any third-party evaluation) against hand-computed
//! numbers. It reads ground truth by design; it is an evaluation tool, never part of tracking.

use crate::dataset::Dataset;
use crate::dataset::prediction::{Prediction, write_predictions};
use nalgebra::{UnitQuaternion, Vector3};
use std::path::Path;

/// A known perturbation applied to every ground-truth pose.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Perturbation {
    /// Added to the translation (camera frame), metres.
    pub translate_m: [f32; 3],
    /// Rotation applied in the object frame, as a rotation vector in degrees (`R · ΔR`).
    pub rotate_deg: [f32; 3],
    /// Multiplies the size and the extents.
    pub scale: f32,
}

/// Write the ground truth of every target of the dataset, perturbed, as predictions.
/// Returns the number of lines written.
///
/// # Errors
/// The dataset cannot be read or the file cannot be written.
pub fn run(dataset: &Path, perturb: &Perturbation, out: &Path) -> crate::Result<usize> {
    let ds = Dataset::open(dataset)?;
    let delta =
        UnitQuaternion::from_scaled_axis(Vector3::from(perturb.rotate_deg).map(f32::to_radians));
    let scale = if perturb.scale > 0.0 {
        perturb.scale
    } else {
        1.0
    };
    let mut preds = Vec::new();
    for scene in &ds.info().scenes {
        let targets = scene.target_ids();
        for f in ds.annotations(&scene.name)? {
            for o in f
                .objects
                .iter()
                .filter(|o| targets.contains(&o.instance_id))
            {
                let mut pose = o.pose;
                pose.rotation *= delta;
                pose.translation_m += Vector3::from(perturb.translate_m);
                pose.size_m *= scale;
                let extents = o.extents_m.map(|e| e * scale);
                preds.push(Prediction::new(
                    &scene.name,
                    f.frame,
                    o.instance_id as u32,
                    o.category,
                    &pose,
                    extents,
                ));
            }
        }
    }
    write_predictions(out, &preds)?;
    Ok(preds.len())
}
