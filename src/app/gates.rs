//! `icaps gates`: the auto-encoder's quality gate (`models/REPORT.md`), measured the way the
//! tracker uses the encoder: held-out *test* instances (never trained on) rendered in clutter
//! with sensor noise, cropped at the true translation and size, encoded, and matched against
//! the real codebook of the canonical instance; the rotation of the nearest code is compared
//! with the truth (symmetry-aware for bottle, bowl and can).

use crate::Category;
use crate::app::track::{TrackOptions, load_kit};
use crate::codebook::normalise;
use crate::datagen::DatagenSpec;
use crate::datagen::ae::{PairMaker, PairRows};
use crate::datagen::instances::{self, TrainingShape};
use crate::geometry::rotation::symmetric_rotation_error_deg;
use crate::mesh::LodMesh;
use crate::rng::Rng;
use crate::world::shapes::{self, Split};
use nalgebra::{Quaternion, UnitQuaternion};
use serde::Serialize;

/// The rotation-retrieval gate of one category and encoder precision.
#[derive(Debug, Clone, Serialize)]
pub struct RotationGate {
    pub category: Category,
    pub precision: crate::nn::Precision,
    pub views: usize,
    pub codebook_rotations: usize,
    /// % of views whose nearest code's rotation is within 15° of the truth.
    pub pct_within_15deg: f64,
    pub median_deg: f64,
    pub mean_deg: f64,
    /// % of views within 30°.
    pub pct_within_30deg: f64,
    /// % of views off by more than 150°: the nearest code is the view turned round, the
    /// ambiguity of a near-symmetric shape rather than a poor code.
    pub pct_beyond_150deg: f64,
    /// % of views with a rotation within 15° among the [`TOP_K`] most similar codes: what a
    /// particle's rotation distribution can still recover when the nearest code is wrong.
    pub pct_top_k_within_15deg: f64,
}

/// How many of the most similar codes `pct_top_k_within_15deg` looks at.
pub const TOP_K: usize = 5;

/// Measure the gate on `views` held-out views (seeded; the same call gives the same views).
///
/// # Errors
/// The models or codebook cannot be loaded, or rendering fails.
pub fn rotation_gate(
    category: Category,
    opts: &TrackOptions,
    views: usize,
    seed: u64,
) -> crate::Result<RotationGate> {
    let mut kit = load_kit(category, opts)?;
    let spec = DatagenSpec::full(category);
    let canonical = shapes::canonical(category);
    let test: Vec<TrainingShape> = instances::split(category, Split::Test, 3);
    let mut crng = Rng::derive(seed, &[0xC2]);
    let clutter: Vec<TrainingShape> = (0..12)
        .map(|_| TrainingShape::distractor(shapes::distractor(&mut crng)))
        .collect();
    let canonical_lod = LodMesh::new(&canonical.mesh);
    let mut maker = PairMaker::new(&spec, &canonical_lod);
    maker.roi_jitter = 0.0;
    maker.size_jitter = (1.0, 1.0);
    let px2 = spec.crop_px * spec.crop_px;
    let (mut input, mut target, mut mask) = (vec![0u8; px2], vec![0u8; px2], vec![0u8; px2]);
    let mut rot = [0f32; 4];
    let mut rng = Rng::derive(seed, &[category.index() as u64]);
    let chunk = kit.models.encoder.chunk();
    let mut crops = vec![0.0f32; chunk * px2];
    let mut truths = Vec::with_capacity(chunk);
    let d = kit.codebook.code_dim();
    let mut codes = vec![0.0f32; chunk * d];
    let mut sim = vec![0.0f32; chunk * kit.codebook.len()];
    if kit.codebook.is_empty() {
        return Err(crate::Error::Usage(format!(
            "the {category} codebook has no rotations (grid level {})",
            opts.grid_level
        )));
    }
    let mut errors = Vec::with_capacity(views);
    let mut top_k_errors = Vec::with_capacity(views);
    let mut order: Vec<usize> = Vec::with_capacity(kit.codebook.len());
    while errors.len() < views {
        truths.clear();
        for c in crops.chunks_mut(px2) {
            let shape = &test[rng.below(test.len())];
            let others: Vec<&TrainingShape> = (0..rng.below(4))
                .map(|_| &clutter[rng.below(clutter.len())])
                .collect();
            let rows = PairRows {
                input: &mut input,
                target: &mut target,
                mask: &mut mask,
                rotation: &mut rot,
            };
            maker.make(shape, &others, &mut rng, rows)?;
            for (o, &x) in c.iter_mut().zip(&input) {
                *o = x as f32 / 255.0;
            }
            truths.push(UnitQuaternion::from_quaternion(Quaternion::new(
                rot[0], rot[1], rot[2], rot[3],
            )));
        }
        kit.models.encoder.encode(&crops, &mut codes)?;
        codes.chunks_mut(d).for_each(normalise);
        kit.codebook.similarity(&codes, chunk, &mut sim);
        let m = kit.codebook.len();
        for (row, truth) in sim.chunks(m).zip(&truths) {
            order.clear();
            order.extend(0..row.len());
            let k = TOP_K.min(row.len());
            let more_similar = |a: &usize, b: &usize| row[*b].total_cmp(&row[*a]);
            order.select_nth_unstable_by(k - 1, more_similar);
            order[..k].sort_unstable_by(more_similar);
            let error_of = |&i: &usize| {
                let found = kit.codebook.grid().rotations()[i];
                symmetric_rotation_error_deg(&found, truth, category.is_y_symmetric())
            };
            let nearest = error_of(&order[0]);
            errors.push(nearest);
            top_k_errors.push(order[1..k].iter().map(error_of).fold(nearest, f64::min));
        }
    }
    errors.truncate(views);
    top_k_errors.truncate(views);
    let pct = |n: usize| 100.0 * n as f64 / views.max(1) as f64;
    let mut sorted = errors.clone();
    sorted.sort_by(f64::total_cmp);
    Ok(RotationGate {
        category,
        precision: opts.precision,
        views,
        codebook_rotations: kit.codebook.len(),
        pct_within_15deg: pct(errors.iter().filter(|&&e| e < 15.0).count()),
        median_deg: sorted.get(views / 2).copied().unwrap_or(f64::NAN),
        mean_deg: errors.iter().sum::<f64>() / views.max(1) as f64,
        pct_within_30deg: pct(errors.iter().filter(|&&e| e < 30.0).count()),
        pct_beyond_150deg: pct(errors.iter().filter(|&&e| e > 150.0).count()),
        pct_top_k_within_15deg: pct(top_k_errors.iter().filter(|&&e| e < 15.0).count()),
    })
}
