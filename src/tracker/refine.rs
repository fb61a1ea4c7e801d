//! Shape and pose, in rounds (paper §III-C/D, eq. 6–10), on keyframes: the object's points from
//! the eroded detection mask are moved into the estimated object frame, LatentNet predicts the
//! shape latent, and the pose (and size) is refined against the decoded SDF; `rounds` times.

use crate::frame::FrameDetection;
use crate::geometry::{Intrinsics, ObjectPose};
use crate::nn::{LatentNet, ModelError};
use crate::report::RefinementChecks;
use crate::shape::object_points::{
    backproject_mask, erode_mask, latentnet_input, sample_eroded_points,
};
use crate::shape::points::farthest_point_sampling;
use crate::shape::refine::{PoseRefiner, RefineConfig, RefineOutcome};
use crate::shape::sdf::Sdf;
use crate::shape::sdf_mlp::{SdfEvaluator, SdfMlp};
use crate::shape::surface::{extents, extract_surface};
use nalgebra::Point3;

/// When and how the shape and pose are refined.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ShapeParams {
    /// Refine every K-th frame (1 = every frame, 0 = never).
    pub refine_every_frames: u32,
    /// Rounds of (LatentNet → pose refinement) per keyframe.
    pub rounds: usize,
    /// Whether LatentNet predicts the latent each round; off, the latent stays the decoder's
    /// prior mean (all zeros), the paper's "w/o LatentNet" ablation.
    pub use_latentnet: bool,
    /// Camera points the refinement uses (farthest-point sampled from the eroded mask).
    pub points: usize,
    /// 3×3-cross erosions of the detection mask before back-projection (reference: 2).
    pub mask_erosion_px: u32,
    /// Grid resolution of the surface the 3D box extents are measured on.
    pub extents_resolution: usize,
    /// The Levenberg–Marquardt refiner's parameters (its `refine_size` refines the size).
    pub refine: RefineConfig,
    /// A refined pose is rejected (the filter's kept) when it moves the centre by more than
    /// this many object sizes, turns by more than `max_turn_deg`, changes the size by more than
    /// the factor `max_size_change`, or keeps fewer than `min_inlier_fraction` of the points in
    /// the SDF's band: a refinement that far is a wrong local minimum, not a correction.
    pub max_shift_sizes: f32,
    pub max_turn_deg: f32,
    pub max_size_change: f32,
    pub min_inlier_fraction: f32,
    /// Between keyframes the reported centre follows the detection's mask: this frame's mask
    /// anchor plus the offset the last accepted keyframe measured from its own anchor
    /// ([`crate::tracker::Tracker`]); off, it is the filter's centre plus the keyframe's bias.
    pub anchor_to_mask: bool,
    /// After a (re)start the keyframes come 1, 2, 4, 8, … frames apart until
    /// `refine_every_frames` ([`crate::tracker::Tracker`]).
    pub ramp_keyframes: bool,
    /// Between keyframes, the reported pose is refined against the track's shape on every
    /// frame: `track_iterations` Levenberg–Marquardt trial steps (0: never), pose only, on
    /// `track_points` points of the eroded mask ([`ShapeStage::track`]).
    pub track_iterations: usize,
    pub track_points: usize,
}

/// Size factors tried on the first keyframe of a track, before the refinement (the filter's
/// size is only a lower bound from the mask then, and the SDF's band is narrow).
pub const SIZE_SEARCH: [f32; 6] = [0.9, 1.0, 1.12, 1.25, 1.4, 1.6];

/// Candidate points per per-frame refinement point ([`ShapeStage::track`]): the grid's
/// candidates are farthest-point sampled down to `track_points`.
pub const FRAME_CANDIDATES: usize = 4;

/// What a keyframe's refinement did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeOutcome {
    pub pose: ObjectPose,
    /// The last round's refiner result.
    pub last: RefineOutcome,
    /// Box side lengths of the decoded shape, canonical units (box diagonal 1 for the truth).
    pub extents: [f32; 3],
    /// Points used.
    pub points: usize,
}

/// The networks and buffers of the shape stage (allocated at construction).
#[derive(Debug)]
pub struct ShapeStage {
    params: ShapeParams,
    latentnet: LatentNet,
    mlp: SdfMlp,
    evaluator: SdfEvaluator,
    refiner: PoseRefiner,
    /// The same refiner with the size fixed (after a size search, the pose first).
    pose_refiner: PoseRefiner,
    /// The per-frame refiner between keyframes: pose only, `track_iterations` steps.
    frame_refiner: PoseRefiner,
    /// Its candidate points, [`FRAME_CANDIDATES`] × `track_points` of the eroded mask on an
    /// even grid, and the `track_points` farthest-point sampled from them.
    frame_candidates: Box<[Point3<f32>]>,
    frame_points: Box<[Point3<f32>]>,
    frame_indices: Box<[usize]>,
    /// The decoder holds the track's shape (`accepted_latent`), not a keyframe round's latent.
    decoder_holds_shape: bool,
    y_symmetric: bool,
    /// The latent of the round in progress.
    latent: Box<[f32]>,
    /// The track's shape: the mean of the latents of its accepted refinements, across its
    /// restarts (a rejected round's latent came from a pose the sanity limits turned down, and
    /// is dropped). Each keyframe sees the object from one side; the mean gathers the views, and
    /// one refinement from a poor view (a restart's first, say) no longer replaces the shape.
    accepted_latent: Box<[f32]>,
    /// Latents in the mean.
    latents_in_mean: u32,
    /// The eroded mask and the erosion's scratch, one byte per pixel.
    eroded: Box<[u8]>,
    scratch: Box<[u8]>,
    /// The back-projected object points, one slot per pixel; the first `cloud_len` are valid.
    cloud: Box<[Point3<f32>]>,
    cloud_len: usize,
    /// The refinement's `points` farthest-point sampled points.
    sampled: Box<[Point3<f32>]>,
    /// Sampling scratch: a distance per pixel, and indices for the larger of the refinement's
    /// and LatentNet's point counts.
    dist2: Box<[f32]>,
    indices: Box<[usize]>,
    net_input: Box<[f32]>,
    /// The pose the last refinement proposed to the sanity limits, accepted or not, with what
    /// they judged.
    candidate: Option<(ObjectPose, RefinementChecks)>,
    /// Refinements whose result was used, and those the sanity limits turned down.
    pub accepted: u32,
    pub rejected: u32,
}

impl ShapeStage {
    /// A shape stage for images of `k`'s size.
    ///
    /// # Errors
    /// The refiner's configuration is out of range, or LatentNet and the decoder disagree on
    /// the latent size.
    pub fn new(
        params: ShapeParams,
        k: &Intrinsics,
        latentnet: LatentNet,
        mlp: SdfMlp,
        y_symmetric: bool,
    ) -> Result<ShapeStage, ModelError> {
        let bad = |message: String| ModelError::Shape {
            path: "shape stage".into(),
            message,
        };
        if latentnet.latent_dim() != mlp.latent_dim() {
            return Err(bad(format!(
                "LatentNet gives {} values, the SDF decoder takes {}",
                latentnet.latent_dim(),
                mlp.latent_dim()
            )));
        }
        let cap = params.points.max(params.refine.min_points);
        let refiner = PoseRefiner::new(params.refine, cap).map_err(|e| bad(e.to_string()))?;
        let pose_only = RefineConfig {
            refine_size: false,
            ..params.refine
        };
        let pose_refiner = PoseRefiner::new(pose_only, cap).map_err(|e| bad(e.to_string()))?;
        let per_frame = RefineConfig {
            iterations: params.track_iterations.max(1),
            ..pose_only
        };
        let frame_cap = params.track_points.max(params.refine.min_points);
        let frame_refiner =
            PoseRefiner::new(per_frame, frame_cap).map_err(|e| bad(e.to_string()))?;
        let pixels = k.pixel_count();
        let n_in = latentnet.points();
        Ok(ShapeStage {
            params,
            evaluator: SdfEvaluator::new(&mlp),
            refiner,
            pose_refiner,
            frame_refiner,
            frame_candidates: vec![Point3::origin(); FRAME_CANDIDATES * params.track_points].into(),
            frame_points: vec![Point3::origin(); params.track_points].into(),
            frame_indices: vec![0; params.track_points].into(),
            decoder_holds_shape: false,
            y_symmetric,
            latent: vec![0.0; mlp.latent_dim()].into(),
            accepted_latent: vec![0.0; mlp.latent_dim()].into(),
            latents_in_mean: 0,
            eroded: vec![0; pixels].into(),
            scratch: vec![0; pixels].into(),
            cloud: vec![Point3::origin(); pixels].into(),
            cloud_len: 0,
            sampled: vec![Point3::origin(); params.points].into(),
            dist2: vec![0.0; pixels].into(),
            indices: vec![0; params.points.max(n_in)].into(),
            net_input: vec![0.0; n_in * 3].into(),
            latentnet,
            mlp,
            candidate: None,
            accepted: 0,
            rejected: 0,
        })
    }

    pub fn params(&self) -> &ShapeParams {
        &self.params
    }

    /// The track's shape latent (the mean of its accepted refinements' latents), if any.
    pub fn latent(&self) -> Option<&[f32]> {
        (self.latents_in_mean > 0).then_some(&self.accepted_latent[..])
    }

    /// Mean truncated |SDF| of the sampled points at `pose`, in units of `reference_m` (the
    /// canonical units of an object that size: a metric distance, so poses of different sizes
    /// compare; outliers count as the truncation). Allocation-free.
    fn cost_at(&mut self, pose: &ObjectPose, reference_m: f32) -> f32 {
        let delta = self.params.refine.truncation;
        let scale = pose.size_m / reference_m;
        let n = self.sampled.len();
        if n == 0 {
            return delta;
        }
        let mut total = 0.0;
        for chunk in self.sampled.chunks(64) {
            let mut q = [Point3::origin(); 64];
            let mut f = [0.0f32; 64];
            for (o, p) in q.iter_mut().zip(chunk) {
                *o = pose.inverse_transform_point(p);
            }
            self.evaluator
                .evaluate(&q[..chunk.len()], &mut f[..chunk.len()], None);
            total += f[..chunk.len()]
                .iter()
                // Outside the band (where the decoder learned nothing, judged at the pose's own
                // size) a point costs the truncation: a shrunk object does not fit better.
                .map(|v| {
                    if v.abs() < delta {
                        v.abs() * scale
                    } else {
                        delta
                    }
                })
                .sum::<f32>();
        }
        total / n as f32
    }

    /// Refine `pose` against the object's points in `detection`'s pixels of the frame's
    /// detection `mask`: `rounds` times LatentNet
    /// then Levenberg–Marquardt; with `search_size` (a new track) the size is first chosen
    /// among [`SIZE_SEARCH`] factors by the SDF cost. `None` when the eroded mask has too few
    /// valid points or the result fails the sanity limits of [`ShapeParams`].
    ///
    /// Allocation-free except for the extents' surface extraction (a small grid); called on
    /// keyframes on the tracker thread.
    ///
    /// # Errors
    /// LatentNet fails.
    pub fn refine(
        &mut self,
        k: &Intrinsics,
        depth_mm: &[u16],
        mask: &[u8],
        detection: &FrameDetection,
        pose: &ObjectPose,
        search_size: bool,
    ) -> Result<Option<ShapeOutcome>, ModelError> {
        let (w, h) = (k.width as usize, k.height as usize);
        let id = detection.mask_id;
        self.candidate = None;
        if mask.len() != w * h || depth_mm.len() != w * h {
            return Ok(None);
        }
        let eroded = erode_mask(
            |i| mask[i] == id,
            w,
            h,
            self.params.mask_erosion_px,
            &mut self.eroded,
            &mut self.scratch,
        );
        self.cloud_len = 0;
        if eroded.is_err() {
            return Ok(None);
        }
        match backproject_mask(k, depth_mm, &self.eroded, &mut self.cloud) {
            Ok(n) if n >= self.params.refine.min_points => self.cloud_len = n,
            _ => return Ok(None),
        }
        let cloud = &self.cloud[..self.cloud_len];
        // The refinement's points: farthest-point sampled, so thin parts keep their share.
        let picked = &mut self.indices[..self.sampled.len()];
        farthest_point_sampling(cloud, &mut self.dist2, picked);
        for (s, &i) in self.sampled.iter_mut().zip(picked.iter()) {
            *s = cloud[i];
        }
        let start = *pose;
        let mut pose = *pose;
        let mut last = None;
        for round in 0..self.params.rounds.max(1) {
            if latentnet_input(
                &self.cloud[..self.cloud_len],
                &pose,
                self.latentnet.points(),
                &mut self.dist2,
                &mut self.indices,
                &mut self.net_input,
            )
            .is_err()
            {
                break;
            }
            if self.params.use_latentnet {
                self.latentnet.predict(&self.net_input, &mut self.latent)?;
            } else {
                self.latent.fill(0.0);
            }
            self.decoder_holds_shape = false;
            if self.evaluator.set_latent(&self.latent).is_err() {
                break;
            }
            let searched = search_size && round == 0;
            if searched {
                // The filter's size is only the mask's lower bound on a new track: choose the
                // size by the SDF cost first, keeping the visible surface in place (the centre
                // moves back along the viewing ray as the size grows).
                let base = pose;
                let mut best = (f32::INFINITY, pose);
                for f in SIZE_SEARCH {
                    let mut p = base;
                    p.size_m = base.size_m * f;
                    let dz = (f - 1.0) * base.size_m * 0.3;
                    p.translation_m += base.translation_m.normalize() * dz;
                    let c = self.cost_at(&p, base.size_m);
                    if c < best.0 {
                        best = (c, p);
                    }
                }
                pose = best.1;
            }
            // Scale and distance trade off along the viewing ray, and an unbounded size collapses
            // the points onto the surface: right after a size search only the pose is refined.
            let refiner = if searched {
                &mut self.pose_refiner
            } else {
                &mut self.refiner
            };
            let outcome = refiner.refine(&mut self.evaluator, &self.sampled, &pose);
            if outcome.final_cost <= outcome.initial_cost {
                pose = outcome.pose;
            }
            last = Some(outcome);
        }
        let Some(last) = last else {
            return Ok(None);
        };
        let (shift, turn) = self.moved(&start, &pose);
        let ratio = pose.size_m / start.size_m.max(1e-6);
        let checks = RefinementChecks {
            shift_sizes: shift,
            turn_deg: turn,
            size_ratio: ratio,
            inlier_fraction: last.inlier_fraction,
            start_cost: self.cost_at(&start, start.size_m),
            final_cost: self.cost_at(&pose, start.size_m),
        };
        self.candidate = Some((pose, checks));
        let p = &self.params;
        let size_limit = if search_size {
            p.max_size_change.max(SIZE_SEARCH[SIZE_SEARCH.len() - 1])
        } else {
            p.max_size_change
        };
        if !(shift <= p.max_shift_sizes
            && turn <= p.max_turn_deg
            && ratio <= size_limit
            && ratio >= 1.0 / size_limit
            && last.inlier_fraction >= p.min_inlier_fraction)
        {
            self.rejected += 1;
            return Ok(None);
        }
        let e = extents(&extract_surface(
            &mut self.evaluator,
            self.params.extents_resolution,
        ));
        if e.min() <= 0.0 {
            // The latent decodes to no surface in the box: nothing was refined against.
            self.rejected += 1;
            return Ok(None);
        }
        self.accepted += 1;
        self.latents_in_mean += 1;
        fold_into_mean(
            &mut self.accepted_latent,
            self.latents_in_mean,
            &self.latent,
        );
        Ok(Some(ShapeOutcome {
            pose,
            last,
            extents: [e.x, e.y, e.z],
            points: self.sampled.len(),
        }))
    }

    /// How far `to` is from `from`, as the sanity limits judge it: the centre's shift in
    /// object sizes (of `from`) and the turn in degrees (symmetry-aware).
    fn moved(&self, from: &ObjectPose, to: &ObjectPose) -> (f32, f32) {
        let shift = (to.translation_m - from.translation_m).norm() / from.size_m.max(1e-3);
        let turn = crate::geometry::rotation::symmetric_rotation_error_deg(
            &to.rotation,
            &from.rotation,
            self.y_symmetric,
        ) as f32;
        (shift, turn)
    }

    /// Refine `pose` on a frame between keyframes against the track's shape (the mean latent
    /// of its accepted refinements), from `track_points` points of `detection`'s eroded mask
    /// ([`sample_eroded_points`]): `track_iterations` Levenberg–Marquardt trial steps, size
    /// fixed, no LatentNet. `None` (the pose stands) before the track has a shape, with too few
    /// points, when the fit did not lower the cost, or when the result fails the keyframe's
    /// sanity limits ([`ShapeParams`]). A frame's pose moves little from the last: a few steps
    /// on a hundred points do what a keyframe's rounds do, at a tenth of the cost.
    ///
    /// Allocation-free; called on every frame between keyframes on the tracker thread.
    pub fn track(
        &mut self,
        k: &Intrinsics,
        depth_mm: &[u16],
        mask: &[u8],
        detection: &FrameDetection,
        pose: &ObjectPose,
    ) -> Option<ObjectPose> {
        if self.params.track_iterations == 0 || self.latents_in_mean == 0 {
            return None;
        }
        let found = sample_eroded_points(
            k,
            depth_mm,
            mask,
            detection.mask_id,
            detection.box_px,
            self.params.mask_erosion_px,
            &mut self.frame_candidates,
        );
        if found < self.params.refine.min_points {
            return None;
        }
        // Farthest-point sampled from the grid's candidates, as a keyframe's points are: on an
        // even grid alone a mug's handle or a camera's lens keeps only its share of the pixels,
        // and those parts are what tell the rotation.
        let n = found.min(self.frame_points.len());
        let candidates = &self.frame_candidates[..found];
        let picked = &mut self.frame_indices[..n];
        farthest_point_sampling(candidates, &mut self.dist2, picked);
        for (p, &i) in self.frame_points.iter_mut().zip(picked.iter()) {
            *p = candidates[i];
        }
        if !self.decoder_holds_shape {
            self.evaluator.set_latent(&self.accepted_latent).ok()?;
            self.decoder_holds_shape = true;
        }
        let o = self
            .frame_refiner
            .refine(&mut self.evaluator, &self.frame_points[..n], pose);
        let (shift, turn) = self.moved(pose, &o.pose);
        let p = &self.params;
        (o.iterations > 0
            && o.final_cost < o.initial_cost
            && shift <= p.max_shift_sizes
            && turn <= p.max_turn_deg
            && o.inlier_fraction >= p.min_inlier_fraction)
            .then_some(o.pose)
    }

    /// Forget the shape (the next accepted refinement starts the mean again): for a track that
    /// must not use its past, as the single-frame mode.
    pub fn forget_shape(&mut self) {
        self.latents_in_mean = 0;
    }

    /// The pose the last [`ShapeStage::refine`] proposed to the sanity limits (accepted or
    /// turned down); `None` when it stopped before (too few points).
    pub fn candidate(&self) -> Option<(ObjectPose, RefinementChecks)> {
        self.candidate
    }

    /// The decoded surface of the current latent at `resolution` (canonical frame), for PLY
    /// export and pictures. `None` before the first refinement. Allocates.
    pub fn surface(&mut self, resolution: usize) -> Option<crate::mesh::Mesh> {
        if self.latents_in_mean == 0 {
            return None;
        }
        let mut evaluator = SdfEvaluator::new(&self.mlp);
        evaluator.set_latent(&self.accepted_latent).ok()?;
        Some(extract_surface(&mut evaluator, resolution))
    }
}

/// Fold `z` into `mean`, the mean of `count - 1` vectors so far (it becomes the mean of
/// `count`). Allocation-free.
fn fold_into_mean(mean: &mut [f32], count: u32, z: &[f32]) {
    let w = 1.0 / count.max(1) as f32;
    for (m, z) in mean.iter_mut().zip(z) {
        *m += w * (z - *m);
    }
}

#[cfg(test)]
mod tests {
    use super::fold_into_mean;

    #[test]
    fn the_shape_is_the_mean_of_the_accepted_latents() {
        let latents = [[1.0, -2.0, 0.5], [3.0, 2.0, 0.5], [-1.0, 3.0, 2.0]];
        let mut mean = [7.0; 3]; // whatever was there: the first latent replaces it
        for (i, z) in latents.iter().enumerate() {
            fold_into_mean(&mut mean, i as u32 + 1, z);
        }
        for (m, want) in mean.iter().zip([1.0, 1.0, 1.0]) {
            assert!((m - want).abs() < 1e-6, "{mean:?}");
        }
    }
}
