//! The golden check: tract runs each of a category's networks on the inputs the training
//! framework recorded (`golden_*` in the model folder) and must reproduce the recorded outputs.
//!
//! A pair with a `tolerance` must agree within it (largest absolute difference). A pair without
//! one (the int8 encoder, whose integer kernels round differently in tract and onnxruntime) must
//! keep each output row's direction instead: cosine ≥ [`MIN_COSINE`]. Used by `icaps models
//! check` (and so by the training smoke test) and by the `models_golden` test.

use super::manifest::{Manifest, NetSpec, verified_path};
use super::{ModelError, Net};
use crate::Category;
use crate::npy::read_f32;
use std::path::Path;

/// Smallest cosine between tract's and the recorded output rows of a pair without tolerance.
pub const MIN_COSINE: f32 = 0.995;

/// Tolerance assumed for a pair that names neither a tolerance nor is an int8 net.
const DEFAULT_TOLERANCE: f32 = 1e-4;

/// How one golden pair came out.
#[derive(Debug, Clone, PartialEq)]
pub struct GoldenResult {
    /// The pair's name in the manifest (`encoder`, `encoder_int8`, …).
    pub name: String,
    /// The ONNX file it ran.
    pub net: String,
    /// Largest absolute difference between tract's and the recorded outputs.
    pub max_abs_diff: f32,
    /// Smallest cosine between output rows.
    pub min_cosine: f32,
    /// The bound the pair is held to: `Some(tolerance)` on `max_abs_diff`, `None` for the
    /// cosine bound [`MIN_COSINE`].
    pub tolerance: Option<f32>,
    pub passed: bool,
}

/// Run every golden pair of the category in `dir` whose network the manifest lists.
///
/// # Errors
/// The manifest, a golden file or a network cannot be read, does not match its hash, or tract
/// cannot run it; a golden input that is not a whole number of batches. A pair that runs but
/// disagrees is not an error: its result says `passed: false`.
pub fn check_category(dir: &Path, category: Category) -> Result<Vec<GoldenResult>, ModelError> {
    let m = Manifest::load(dir, category)?;
    let n = &m.nets;
    let nets: Vec<&NetSpec> = [
        Some(&n.encoder),
        n.encoder_b1.as_ref(),
        n.encoder_int8.as_ref(),
        Some(&n.latentnet),
        Some(&n.sdf_decoder),
    ]
    .into_iter()
    .flatten()
    .collect();
    let mut results = Vec::new();
    for (name, g) in &m.golden {
        let Some(spec) = nets.iter().find(|s| s.file == g.net) else {
            continue;
        };
        let read = |file: &str, sha: &str| -> Result<Vec<f32>, ModelError> {
            let path = verified_path(dir, file, sha)?;
            read_f32(&path)
                .map(|a| a.data)
                .map_err(|e| ModelError::Manifest {
                    path: path.clone(),
                    message: e.to_string(),
                })
        };
        let input = read(&g.input_file, &g.input_sha256)?;
        let want = read(&g.output_file, &g.output_sha256)?;
        let path = verified_path(dir, &spec.file, &spec.sha256)?;
        let mut net = Net::load(&path, spec)?;
        let per_in: usize = spec.input_shape.iter().product();
        let per_out: usize = spec.output_shape.iter().product();
        let whole = per_in > 0 && input.len() % per_in == 0;
        if !whole || input.len() / per_in * per_out != want.len() {
            return Err(ModelError::Shape {
                path: dir.join(&g.input_file),
                message: format!(
                    "golden `{name}`: {} input and {} output values are not whole batches of \
                     {per_in} → {per_out}",
                    input.len(),
                    want.len()
                ),
            });
        }
        let mut got = vec![0.0f32; want.len()];
        for (i, o) in input.chunks(per_in).zip(got.chunks_mut(per_out)) {
            net.run(i, o)?;
        }
        let max_abs_diff = got
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        let row = spec.output_shape.last().copied().unwrap_or(1).max(1);
        let min_cosine = got
            .chunks(row)
            .zip(want.chunks(row))
            .map(|(a, b)| cosine(a, b))
            .fold(1.0f32, f32::min);
        let tolerance = match g.tolerance {
            Some(t) => Some(t),
            None if Some(&g.net) == n.encoder_int8.as_ref().map(|s| &s.file) => None,
            None => Some(DEFAULT_TOLERANCE),
        };
        let passed = match tolerance {
            Some(t) => max_abs_diff <= t,
            None => min_cosine >= MIN_COSINE,
        };
        results.push(GoldenResult {
            name: name.clone(),
            net: g.net.clone(),
            max_abs_diff,
            min_cosine,
            tolerance,
            passed,
        });
    }
    Ok(results)
}

/// Cosine of two rows; two zero rows agree (1).
fn cosine(a: &[f32], b: &[f32]) -> f32 {
    let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    let na = a.iter().map(|x| x * x).sum::<f32>().sqrt();
    let nb = b.iter().map(|x| x * x).sum::<f32>().sqrt();
    if na == 0.0 && nb == 0.0 {
        1.0
    } else {
        dot / (na * nb).max(1e-12)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_of_rows() {
        assert!((cosine(&[1.0, 0.0], &[2.0, 0.0]) - 1.0).abs() < 1e-6);
        assert!(cosine(&[1.0, 0.0], &[0.0, 1.0]).abs() < 1e-6);
        assert_eq!(cosine(&[0.0; 3], &[0.0; 3]), 1.0);
    }
}
