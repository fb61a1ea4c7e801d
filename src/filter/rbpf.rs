//! The Rao-Blackwellised particle filter (paper eq. 1–5): particles over the
//! object's image centre `(u, v)`, depth `z` and size `s`, each carrying a discrete posterior
//! over the rotation grid.
//!
//! One frame is `predict` → (the caller crops every particle's RoI, encodes it and fills
//! [`Rbpf::similarity_mut`] from the codebook) → `update` → `estimate` → `resample`.
//! The filter never sees depth, networks or threads; everything it touches is allocated in
//! [`Rbpf::new`] from the configured maxima, as structure-of-arrays with a spare set swapped in
//! at resampling.

use super::resample::systematic;
use super::rotation_estimate::{RotationEstimator, RotationMeanParams};
use crate::geometry::Intrinsics;
use crate::geometry::roi::translation_from_uvz;
use crate::geometry::rotation_grid::RotationGrid;
use crate::rng::Rng;
use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

/// The filter's parameters in SI units (`config` converts the TOML into these).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FilterParams {
    /// Particles during tracking.
    pub particles: usize,
    /// σ of the per-frame random walk of `(u, v)`, pixels.
    pub uv_noise_px: f32,
    /// σ of the per-frame random walk of `z`, metres.
    pub z_noise_m: f32,
    /// σ of the per-frame random walk of the size, metres.
    pub size_noise_m: f32,
    /// Gain α on the last frame's mean motion of `(u, v, z)` (paper eq. 2; 0 = random walk).
    pub velocity_gain: f32,
    /// Passes of the neighbour blur over the rotation posterior per frame.
    pub rotation_diffusion: usize,
    /// σ of the likelihood Gaussian on `C / max C` (paper eq. 4).
    pub likelihood_sigma: f32,
    /// Share of the particles re-drawn around the detection each frame: the image centre about
    /// the detection's, the depth uniform in the depth window ([`Rbpf::keep_inside`]).
    pub detection_prior_fraction: f32,
    /// Half-width of the uniform noise of those particles' `(u, v)`, pixels.
    pub detection_prior_uv_noise_px: f32,
    /// The part of the detection box (a fraction of its width and height about its centre)
    /// that every particle's image centre is kept inside.
    pub centre_box_fraction: f32,
    /// Every particle's depth is kept behind the mask's median surface depth within the
    /// category's [`ShapePrior::depth_offset_sizes`] widened by this on each side, in object
    /// sizes.
    pub depth_margin_sizes: f32,
    /// The rotation mean.
    pub rotation_mean: RotationMeanParams,
    /// Floor of the rotation prior before the update (a heavy tail that allows re-capture).
    pub posterior_floor: f32,
}

/// What a category's shapes say before any frame (`[category.<name>]` in the configuration):
/// its sizes (box diagonal, metres: where a new track starts when its mask shows no extent, and
/// the limits every size estimate is clamped to), and how far its centre lies behind the
/// median depth of its visible surface.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ShapePrior {
    pub prior_m: f32,
    pub min_m: f32,
    pub max_m: f32,
    /// `(centre depth − median visible depth) / size` lies in `[near, far]` (the training
    /// shapes' 2nd to 98th percentile over the views of a table-top sweep).
    pub depth_offset_sizes: (f32, f32),
}

/// What the frame's detection of the object says about its centre (evidence on every frame,
/// not only at the start).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectionEvidence {
    /// Where a share of the particles is re-drawn (the mask's centroid), pixels.
    pub centre_px: (f32, f32),
    /// The detection box `[x0, y0, x1, y1]`, pixels.
    pub box_px: [f32; 4],
    /// The median depth of the mask's pixels with valid depth, metres.
    pub surface_z_m: f32,
}

/// One `(u, v, z, s)` hypothesis: image centre (pixels), depth and size (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hypothesis {
    pub u: f32,
    pub v: f32,
    pub z: f32,
    pub s: f32,
}

/// What the filter believes after an update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Weighted mean image centre, depth and size.
    pub mean: Hypothesis,
    /// The centre back-projected: camera-frame translation, metres.
    pub translation_m: Vector3<f32>,
    /// Egocentric `camera_from_object` rotation.
    pub rotation: UnitQuaternion<f32>,
    /// Largest cosine similarity of any particle with any code this frame.
    pub max_similarity: f32,
    /// Weighted mean over particles of each particle's best similarity.
    pub mean_similarity: f32,
    /// Effective sample size over the particle count, in (0, 1].
    pub ess_fraction: f32,
}

/// The particle set and every buffer a frame needs.
#[derive(Debug, Clone)]
pub struct Rbpf {
    params: FilterParams,
    /// The category's size limits `(min, max)`, metres.
    size_limits: (f32, f32),
    /// The depth window behind a detection's surface, object sizes.
    depth_window: (f32, f32),
    bins: usize,
    n: usize,
    // Live particles (structure of arrays) and the spare set resampling writes into. Boxed
    // slices: sized once in `new`, never grown.
    hyp: Box<[Hypothesis]>,
    hyp_spare: Box<[Hypothesis]>,
    rot: Box<[f32]>,
    rot_spare: Box<[f32]>,
    /// Which row of `rot` each particle's prior comes from (set by resampling).
    parents: Box<[u32]>,
    /// For each parent row, the particle whose new row already holds its blurred copy.
    blurred_into: Box<[u32]>,
    weights: Box<[f32]>,
    best_similarity: Box<[f32]>,
    /// `n × bins` cosine similarities; the caller fills it, `update` turns it into likelihoods.
    sim: Box<[f32]>,
    hist: Box<[f32]>,
    blur_tmp: Box<[f32]>,
    estimator: RotationEstimator,
    last_mean: Option<Hypothesis>,
    velocity: [f32; 3],
    rotation_reference: Option<UnitQuaternion<f32>>,
    /// Sizes the motion model keeps particles within (from the mask's extent; the limits by
    /// default).
    size_window: (f32, f32),
}

const NONE: u32 = u32::MAX;

impl Rbpf {
    /// A filter for `params.particles` particles (and at most `max_hypotheses` rows of
    /// similarities at initialisation) over a grid of `bins` rotations.
    pub fn new(params: FilterParams, size: ShapePrior, bins: usize, max_hypotheses: usize) -> Rbpf {
        let n = params.particles.max(1);
        let rows = n.max(max_hypotheses);
        let zero = Hypothesis {
            u: 0.0,
            v: 0.0,
            z: 1.0,
            s: 0.2,
        };
        Rbpf {
            params,
            size_limits: (size.min_m, size.max_m),
            depth_window: (
                size.depth_offset_sizes.0 - params.depth_margin_sizes,
                size.depth_offset_sizes.1 + params.depth_margin_sizes,
            ),
            bins,
            n,
            hyp: vec![zero; rows].into_boxed_slice(),
            hyp_spare: vec![zero; rows].into_boxed_slice(),
            rot: vec![1.0 / bins.max(1) as f32; n * bins].into_boxed_slice(),
            rot_spare: vec![0.0; n * bins].into_boxed_slice(),
            parents: (0..n as u32).collect::<Vec<_>>().into_boxed_slice(),
            blurred_into: vec![NONE; n].into_boxed_slice(),
            weights: vec![1.0 / n as f32; rows].into_boxed_slice(),
            best_similarity: vec![0.0; rows].into_boxed_slice(),
            sim: vec![0.0; rows * bins].into_boxed_slice(),
            hist: vec![0.0; bins].into_boxed_slice(),
            blur_tmp: vec![0.0; bins].into_boxed_slice(),
            estimator: RotationEstimator::new(bins, params.rotation_mean.top_k),
            last_mean: None,
            velocity: [0.0; 3],
            rotation_reference: None,
            size_window: (size.min_m, size.max_m),
        }
    }

    /// The sizes the motion model keeps particles within from now on, clamped to the limits.
    /// The auto-encoder's likelihood barely tells sizes apart (its training jitters the RoI's
    /// scale), so the tracker bounds the size by geometry: below by the extent the mask shows.
    pub fn set_size_window(&mut self, lo: f32, hi: f32) {
        let (min, max) = self.size_limits;
        let lo = lo.clamp(min, max);
        self.size_window = (lo, hi.clamp(lo, max));
    }

    pub fn params(&self) -> &FilterParams {
        &self.params
    }

    /// Particles during tracking.
    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Rows of hypotheses that [`Rbpf::evaluate_hypotheses`] accepts at once.
    pub fn max_hypotheses(&self) -> usize {
        self.hyp.len()
    }

    /// The live particles' hypotheses (crop each of these).
    pub fn particles(&self) -> &[Hypothesis] {
        &self.hyp[..self.n]
    }

    /// The similarity rows to fill: `rows × bins` for the first `rows` hypotheses.
    pub fn similarity_mut(&mut self, rows: usize) -> &mut [f32] {
        let rows = rows.min(self.hyp.len());
        &mut self.sim[..rows * self.bins]
    }

    /// The first `rows` hypotheses (the live particles when `rows == len()`) together with
    /// their similarity rows to fill, borrowed at once so an observer can read one and write
    /// the other.
    pub fn hypotheses_and_similarity(&mut self, rows: usize) -> (&[Hypothesis], &mut [f32]) {
        let rows = rows.min(self.hyp.len());
        (&self.hyp[..rows], &mut self.sim[..rows * self.bins])
    }

    /// The rotation posterior of particle `i` (one value per grid bin).
    pub fn posterior(&self, i: usize) -> &[f32] {
        &self.rot[i * self.bins..(i + 1) * self.bins]
    }

    /// Seed the hypotheses to evaluate at initialisation (at most [`Rbpf::max_hypotheses`]).
    pub fn hypotheses_mut(&mut self) -> &mut [Hypothesis] {
        &mut self.hyp
    }

    /// Start the filter from evaluated hypotheses: the first `count` rows of
    /// [`Rbpf::hypotheses_mut`] with their similarities filled in. Likelihoods use `sigma`
    /// (init: the reference's 0.1); the `modes` best hypotheses (by their best similarity,
    /// distinct in centre) each get particles in proportion to their likelihood mass, and each
    /// particle starts with its hypothesis's rotation likelihood as its rotation posterior.
    ///
    /// Allocation-free; called on the first frame and on re-initialisation.
    pub fn initialise(&mut self, count: usize, sigma: f32, modes: usize, rng: &mut Rng) {
        let count = count.clamp(1, self.hyp.len());
        let bins = self.bins;
        let max = max_of(&self.sim[..count * bins]);
        for h in 0..count {
            let row = &mut self.sim[h * bins..(h + 1) * bins];
            self.best_similarity[h] = max_of(row);
            self.weights[h] = likelihood_in_place(row, max, sigma);
        }
        // Pick the modes: best similarity first, skipping near-duplicates of a chosen centre.
        let mut chosen: heapless::Vec<(u32, f32), 16> = heapless::Vec::new();
        let modes = modes.clamp(1, 16);
        for _ in 0..modes {
            let mut best: Option<usize> = None;
            for h in 0..count {
                let hy = self.hyp[h];
                let near = chosen.iter().any(|&(c, _)| {
                    let c = self.hyp[c as usize];
                    (c.u - hy.u).hypot(c.v - hy.v) < 3.0 && (c.z - hy.z).abs() < 0.01
                });
                if near || chosen.iter().any(|&(c, _)| c as usize == h) {
                    continue;
                }
                if best.is_none_or(|b| self.best_similarity[h] > self.best_similarity[b]) {
                    best = Some(h);
                }
            }
            let Some(b) = best else { break };
            let _ = chosen.push((b as u32, self.weights[b]));
        }
        let total: f32 = chosen.iter().map(|c| c.1).sum::<f32>().max(1e-30);
        // Particles per mode ∝ likelihood mass, at least one for the best.
        let mut i = 0usize;
        for (k, &(h, w)) in chosen.iter().enumerate() {
            let share = if k + 1 == chosen.len() {
                self.n - i
            } else {
                (((w / total) * self.n as f32).round() as usize).min(self.n - i)
            };
            let h = h as usize;
            let row_sum: f32 = self.sim[h * bins..(h + 1) * bins].iter().sum();
            for _ in 0..share {
                self.hyp_spare[i] = self.hyp[h];
                let dst = &mut self.rot[i * bins..(i + 1) * bins];
                for (d, &l) in dst.iter_mut().zip(&self.sim[h * bins..(h + 1) * bins]) {
                    *d = l / row_sum.max(1e-30);
                }
                i += 1;
            }
        }
        let _ = rng;
        std::mem::swap(&mut self.hyp, &mut self.hyp_spare);
        for (p, i) in self.parents.iter_mut().zip(0u32..) {
            *p = i;
        }
        self.weights[..self.n].fill(1.0 / self.n as f32);
        self.last_mean = None;
        self.velocity = [0.0; 3];
        self.rotation_reference = None;
    }

    /// Motion prior (paper eq. 2): move every particle by α times the last mean motion plus
    /// Gaussian noise, and blur its rotation posterior over grid neighbours and floor it. With
    /// the frame's `detection`: re-draw a share of the particles' image centres around its
    /// centre (the detection prior), and keep every particle's centre inside its box and depth
    /// window ([`FilterParams::centre_box_fraction`], [`FilterParams::depth_margin_sizes`]).
    ///
    /// Allocation-free; called once per frame on the tracker thread.
    pub fn predict(
        &mut self,
        grid: &RotationGrid,
        detection: Option<&DetectionEvidence>,
        rng: &mut Rng,
    ) {
        let p = self.params;
        let [du, dv, dz] = self.velocity.map(|x| x * p.velocity_gain);
        for h in &mut self.hyp[..self.n] {
            h.u += du + rng.normal(0.0, p.uv_noise_px);
            h.v += dv + rng.normal(0.0, p.uv_noise_px);
            h.z = (h.z + dz + rng.normal(0.0, p.z_noise_m)).max(0.05);
            h.s = (h.s + rng.normal(0.0, p.size_noise_m))
                .clamp(self.size_window.0, self.size_window.1);
        }
        if let Some(d) = detection {
            let (cu, cv) = d.centre_px;
            let k = ((self.n as f32) * p.detection_prior_fraction).round() as usize;
            let w = p.detection_prior_uv_noise_px;
            let (near, far) = self.depth_window;
            for h in &mut self.hyp[self.n - k.min(self.n)..self.n] {
                h.u = cu + rng.range(-w, w);
                h.v = cv + rng.range(-w, w);
                h.z = d.surface_z_m + rng.range(near, far) * h.s;
            }
            self.keep_inside(d);
        }
        self.diffuse_rotations(grid);
    }

    /// Clamp every particle's image centre into the central [`FilterParams::centre_box_fraction`]
    /// of `d`'s box and its depth into the window behind `d`'s surface. Allocation-free.
    pub fn keep_inside(&mut self, d: &DetectionEvidence) {
        let p = &self.params;
        let [x0, y0, x1, y1] = d.box_px;
        let (hu, hv) = (
            0.5 * (x1 - x0).max(0.0) * p.centre_box_fraction,
            0.5 * (y1 - y0).max(0.0) * p.centre_box_fraction,
        );
        let (bu, bv) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let (near, far) = self.depth_window;
        for h in &mut self.hyp[..self.n] {
            h.u = h.u.clamp(bu - hu, bu + hu);
            h.v = h.v.clamp(bv - hv, bv + hv);
            let z0 = d.surface_z_m + near * h.s;
            h.z =
                h.z.clamp(z0.max(0.05), (d.surface_z_m + far * h.s).max(z0.max(0.05)));
        }
    }

    /// Blur each particle's prior row (its parent's posterior) into the spare buffer, once per
    /// distinct parent, then swap. Allocation-free.
    fn diffuse_rotations(&mut self, grid: &RotationGrid) {
        let bins = self.bins;
        let floor = self.params.posterior_floor;
        self.blurred_into.fill(NONE);
        for i in 0..self.n {
            let parent = self.parents[i] as usize;
            let dst = i * bins..(i + 1) * bins;
            if self.blurred_into[parent] != NONE {
                let j = self.blurred_into[parent] as usize;
                self.rot_spare
                    .copy_within(j * bins..(j + 1) * bins, dst.start);
                continue;
            }
            self.blur_tmp
                .copy_from_slice(&self.rot[parent * bins..(parent + 1) * bins]);
            for _ in 0..self.params.rotation_diffusion {
                let out = &mut self.rot_spare[dst.clone()];
                blur_once(grid, &self.blur_tmp, out);
                self.blur_tmp.copy_from_slice(out);
            }
            let out = &mut self.rot_spare[dst];
            for (o, &b) in out.iter_mut().zip(&self.blur_tmp) {
                *o = b.max(floor);
            }
            self.blurred_into[parent] = i as u32;
        }
        std::mem::swap(&mut self.rot, &mut self.rot_spare);
        for (p, i) in self.parents.iter_mut().zip(0u32..) {
            *p = i;
        }
    }

    /// Observation update (paper eq. 3–4): turn the filled similarities into likelihoods
    /// `exp(−(C/max C − 1)² / 2σ²)`, multiply each particle's rotation prior by them, and set
    /// its weight to the resulting mass; rows are renormalised.
    ///
    /// Allocation-free; called once per frame after the similarities are filled.
    pub fn update(&mut self) {
        let bins = self.bins;
        let n = self.n;
        let max = max_of(&self.sim[..n * bins]);
        for i in 0..n {
            let row = &mut self.sim[i * bins..(i + 1) * bins];
            self.best_similarity[i] = max_of(row);
            likelihood_in_place(row, max, self.params.likelihood_sigma);
            let prior = &mut self.rot[i * bins..(i + 1) * bins];
            let mut mass = 0.0f32;
            for (p, &l) in prior.iter_mut().zip(row.iter()) {
                *p *= l;
                mass += *p;
            }
            if mass > 0.0 && mass.is_finite() {
                let inv = 1.0 / mass;
                prior.iter_mut().for_each(|p| *p *= inv);
            } else {
                prior.fill(1.0 / bins as f32);
                mass = 0.0;
            }
            self.weights[i] = mass;
        }
        let total: f32 = self.weights[..n].iter().sum();
        if total > 0.0 && total.is_finite() {
            self.weights[..n].iter_mut().for_each(|w| *w /= total);
        } else {
            self.weights[..n].fill(1.0 / n as f32);
        }
    }

    /// The weighted estimate after [`Rbpf::update`] (paper eq. 5); the rotation mean anchors at
    /// the previous estimate (or the refined pose given to [`Rbpf::set_rotation_reference`]).
    /// `None` if the posterior carries no mass.
    ///
    /// Allocation-free; called once per frame.
    pub fn estimate(
        &mut self,
        k: &Intrinsics,
        grid: &RotationGrid,
        y_symmetric: bool,
    ) -> Option<Estimate> {
        let n = self.n;
        let bins = self.bins;
        let w = &self.weights[..n];
        let mut mean = Hypothesis {
            u: 0.0,
            v: 0.0,
            z: 0.0,
            s: 0.0,
        };
        let (mut mean_best, mut ess_den) = (0.0f32, 0.0f32);
        for (h, (&wi, &b)) in self.hyp[..n]
            .iter()
            .zip(w.iter().zip(&self.best_similarity[..n]))
        {
            mean.u += wi * h.u;
            mean.v += wi * h.v;
            mean.z += wi * h.z;
            mean.s += wi * h.s;
            mean_best += wi * b;
            ess_den += wi * wi;
        }
        self.hist.fill(0.0);
        for (i, &wi) in w.iter().enumerate() {
            for (hv, &p) in self
                .hist
                .iter_mut()
                .zip(&self.rot[i * bins..(i + 1) * bins])
            {
                *hv += wi * p;
            }
        }
        let t = translation_from_uvz(k, mean.u, mean.v, mean.z);
        let rotation = self.estimator.estimate(
            &self.hist,
            grid,
            &t,
            self.rotation_reference.as_ref(),
            &self.params.rotation_mean,
            y_symmetric,
        )?;
        self.rotation_reference = Some(rotation);
        if let Some(last) = self.last_mean {
            self.velocity = [mean.u - last.u, mean.v - last.v, mean.z - last.z];
        }
        self.last_mean = Some(mean);
        Some(Estimate {
            mean,
            translation_m: t,
            rotation,
            max_similarity: max_of(&self.best_similarity[..n]),
            mean_similarity: mean_best,
            ess_fraction: 1.0 / (ess_den.max(1e-12) * n as f32),
        })
    }

    /// Anchor the next rotation mean at `rotation` (the refined pose, paper §III-D: the only way
    /// refinement feeds back into the filter in the reference).
    pub fn set_rotation_reference(&mut self, rotation: UnitQuaternion<f32>) {
        self.rotation_reference = Some(rotation);
    }

    /// Keep every particle's size in `[lo, hi]` metres (within the configured limits), e.g.
    /// above what the object's mask shows it spans. Allocation-free.
    pub fn clamp_sizes(&mut self, lo: f32, hi: f32) {
        let lo = lo.max(self.size_limits.0);
        let hi = hi.min(self.size_limits.1).max(lo);
        for h in &mut self.hyp[..self.n] {
            h.s = h.s.clamp(lo, hi);
        }
    }

    /// Set every particle's size to `s` metres (after refinement measured it).
    pub fn set_sizes(&mut self, s: f32) {
        let s = s.clamp(self.size_limits.0, self.size_limits.1);
        for h in &mut self.hyp[..self.n] {
            h.s = s;
        }
    }

    /// Move every particle's centre and depth by the same offset (after a refinement moved the
    /// estimate), keeping the spread.
    pub fn shift(&mut self, du: f32, dv: f32, dz: f32) {
        for h in &mut self.hyp[..self.n] {
            h.u += du;
            h.v += dv;
            h.z += dz;
        }
        if let Some(m) = self.last_mean.as_mut() {
            m.u += du;
            m.v += dv;
            m.z += dz;
        }
    }

    /// Systematic resampling of the particles by weight; rotation rows follow lazily in the next
    /// [`Rbpf::predict`]. Allocation-free; called once per frame.
    pub fn resample(&mut self, rng: &mut Rng) {
        let n = self.n;
        systematic(
            &self.weights[..n],
            rng.uniform_f32(),
            &mut self.parents[..n],
        );
        for (dst, &p) in self.hyp_spare[..n].iter_mut().zip(&self.parents[..n]) {
            *dst = self.hyp[p as usize];
        }
        std::mem::swap(&mut self.hyp, &mut self.hyp_spare);
        self.weights[..n].fill(1.0 / n as f32);
    }

    /// Addresses of the big buffers (for the test that proves nothing is reallocated).
    pub fn buffer_addresses(&self) -> [usize; 4] {
        let mut a = [
            self.rot.as_ptr() as usize,
            self.rot_spare.as_ptr() as usize,
            self.sim.as_ptr() as usize,
            self.hyp.as_ptr() as usize,
        ];
        a[..2].sort_unstable();
        a
    }
}

/// One pass of the neighbour blur: each bin becomes the mean of itself and its grid
/// neighbours. Allocation-free.
fn blur_once(grid: &RotationGrid, src: &[f32], out: &mut [f32]) {
    let k = grid.neighbour_count();
    let inv = 1.0 / (k + 1) as f32;
    for (r, o) in out.iter_mut().enumerate() {
        let mut acc = src[r];
        for &j in grid.neighbours(r) {
            acc += src[j as usize];
        }
        *o = acc * inv;
    }
}

fn max_of(v: &[f32]) -> f32 {
    v.iter().copied().fold(f32::NEG_INFINITY, f32::max)
}

/// Replace similarities by the likelihood `exp(−(c/max − 1)² / 2σ²)` (paper eq. 4; the
/// Gaussian's constant cancels in every normalisation) and return the row's mass.
/// Allocation-free.
pub fn likelihood_in_place(row: &mut [f32], max: f32, sigma: f32) -> f32 {
    let inv_max = if max > 1e-6 { 1.0 / max } else { 0.0 };
    let k = -0.5 / (sigma * sigma);
    let mut mass = 0.0;
    for c in row.iter_mut() {
        let d = *c * inv_max - 1.0;
        // Below e^-30 the value is zero for every purpose and exp is skipped.
        *c = if d * d * -k > 30.0 {
            0.0
        } else {
            (k * d * d).exp()
        };
        mass += *c;
    }
    mass
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rotation_grid::GridSpec;

    pub(crate) fn params(n: usize) -> FilterParams {
        FilterParams {
            particles: n,
            uv_noise_px: 2.0,
            z_noise_m: 0.005,
            size_noise_m: 0.002,
            velocity_gain: 0.0,
            rotation_diffusion: 1,
            likelihood_sigma: 0.075,
            detection_prior_fraction: 0.0,
            detection_prior_uv_noise_px: 10.0,
            rotation_mean: RotationMeanParams {
                top_k: 30,
                gate_rad: 25f32.to_radians(),
                weight_sigma_rad: 8f32.to_radians(),
                min_gated_mass: 0.1,
            },
            posterior_floor: 1e-6,
            centre_box_fraction: 1.0,
            depth_margin_sizes: 0.1,
        }
    }

    pub(crate) const SIZE: ShapePrior = ShapePrior {
        prior_m: 0.2,
        min_m: 0.05,
        max_m: 0.6,
        depth_offset_sizes: (-0.3, 0.3),
    };

    /// A synthetic observation model: the similarity of a particle with code `r` is high when
    /// the particle is near the true `(u, v, z)` and `r` is near the true rotation bin.
    fn fill_similarity(f: &mut Rbpf, grid: &RotationGrid, truth: Hypothesis, bin: usize) {
        let hyp: Vec<Hypothesis> = f.particles().to_vec();
        fill_rows(&hyp, f.similarity_mut(hyp.len()), grid, truth, bin);
    }

    fn fill_rows(
        hyp: &[Hypothesis],
        sim: &mut [f32],
        grid: &RotationGrid,
        truth: Hypothesis,
        bin: usize,
    ) {
        let bins = grid.len();
        let q = grid.rotations()[bin];
        for (i, h) in hyp.iter().enumerate() {
            let off = ((h.u - truth.u).powi(2) + (h.v - truth.v).powi(2)).sqrt() / 20.0
                + (h.z - truth.z).abs() / 0.05
                + (h.s - truth.s).abs() / 0.05;
            for r in 0..bins {
                let ang = grid.rotations()[r].angle_to(&q);
                sim[i * bins + r] = 0.9 - 0.3 * ang / std::f32::consts::PI - 0.2 * off.min(2.0);
            }
        }
    }

    #[test]
    fn the_filter_converges_on_a_synthetic_observation_model() {
        let grid = RotationGrid::new(GridSpec::level(0));
        let k = Intrinsics::NOCS_REAL;
        let truth = Hypothesis {
            u: 330.0,
            v: 250.0,
            z: 0.8,
            s: 0.2,
        };
        let bin = 123;
        let mut f = Rbpf::new(params(60), SIZE, grid.len(), 200);
        let mut rng = Rng::new(5);
        // Initialisation: 200 hypotheses scattered around the truth.
        let count = 200;
        for h in &mut f.hypotheses_mut()[..count] {
            *h = Hypothesis {
                u: truth.u + rng.range(-30.0, 30.0),
                v: truth.v + rng.range(-30.0, 30.0),
                z: truth.z + rng.range(-0.1, 0.1),
                s: truth.s + rng.normal(0.0, 0.03),
            };
        }
        let hyp: Vec<Hypothesis> = f.hypotheses_mut()[..count].to_vec();
        fill_rows(&hyp, f.similarity_mut(count), &grid, truth, bin);
        f.initialise(count, 0.1, 4, &mut rng);
        let mut est = None;
        for _ in 0..15 {
            f.predict(&grid, None, &mut rng);
            fill_similarity(&mut f, &grid, truth, bin);
            f.update();
            est = f.estimate(&k, &grid, false);
            f.resample(&mut rng);
        }
        let e = est.unwrap();
        assert!((e.mean.u - truth.u).abs() < 6.0, "{:?}", e.mean);
        assert!((e.mean.z - truth.z).abs() < 0.02, "{:?}", e.mean);
        let want = crate::geometry::rotation::egocentric_from_allocentric(
            &grid.rotations()[bin],
            &e.translation_m,
        );
        let err = e.rotation.angle_to(&want).to_degrees();
        assert!(err < 6.0, "rotation error {err}");
        assert!(e.ess_fraction > 0.0 && e.ess_fraction <= 1.0 + 1e-4);
    }

    #[test]
    fn posteriors_stay_normalised_and_buffers_are_never_reallocated() {
        let grid = RotationGrid::new(GridSpec::level(0));
        let mut f = Rbpf::new(params(20), SIZE, grid.len(), 20);
        let mut rng = Rng::new(1);
        let addresses = f.buffer_addresses();
        let truth = Hypothesis {
            u: 300.0,
            v: 200.0,
            z: 1.0,
            s: 0.2,
        };
        for h in f.hypotheses_mut()[..20].iter_mut() {
            *h = truth;
        }
        fill_rows(&[truth; 20], f.similarity_mut(20), &grid, truth, 7);
        f.initialise(20, 0.1, 2, &mut rng);
        for _ in 0..5 {
            f.predict(&grid, Some(&evidence(300.0, 200.0, 1.0)), &mut rng);
            fill_similarity(&mut f, &grid, truth, 7);
            f.update();
            for i in 0..f.len() {
                let s: f32 = f.posterior(i).iter().sum();
                assert!((s - 1.0).abs() < 1e-3, "row {i} sums to {s}");
            }
            f.estimate(&Intrinsics::NOCS_REAL, &grid, false).unwrap();
            f.resample(&mut rng);
        }
        assert_eq!(f.buffer_addresses(), addresses);
    }

    fn evidence(u: f32, v: f32, z: f32) -> DetectionEvidence {
        DetectionEvidence {
            centre_px: (u, v),
            box_px: [u - 30.0, v - 30.0, u + 30.0, v + 30.0],
            surface_z_m: z,
        }
    }

    #[test]
    fn the_detection_keeps_every_centre_inside_its_box_and_depth_window() {
        let grid = RotationGrid::new(GridSpec::level(0));
        let mut p = params(50);
        p.centre_box_fraction = 0.5;
        p.depth_margin_sizes = 0.1;
        let prior = ShapePrior {
            depth_offset_sizes: (0.0, 0.2),
            ..SIZE
        };
        let mut f = Rbpf::new(p, prior, grid.len(), 50);
        let mut rng = Rng::new(3);
        // Particles scattered far from the detection (a track that walked off).
        for h in f.hypotheses_mut()[..50].iter_mut() {
            *h = Hypothesis {
                u: rng.range(0.0, 640.0),
                v: rng.range(0.0, 480.0),
                z: rng.range(0.3, 2.0),
                s: 0.2,
            };
        }
        let d = evidence(400.0, 100.0, 0.9);
        f.predict(&grid, Some(&d), &mut rng);
        for h in f.hypotheses_mut()[..50].iter() {
            assert!((h.u - 400.0).abs() <= 15.0 + 1e-3, "u {}", h.u);
            assert!((h.v - 100.0).abs() <= 15.0 + 1e-3, "v {}", h.v);
            let behind = (h.z - 0.9) / h.s;
            assert!((-0.1 - 1e-4..=0.3 + 1e-4).contains(&behind), "{behind}");
        }
        // Without a detection nothing is clamped: the random walk may leave the box.
        f.predict(&grid, None, &mut rng);
        f.predict(&grid, None, &mut rng);
        let moved = f.hypotheses_mut()[..50]
            .iter()
            .any(|h| (h.u - 400.0).abs() > 15.0);
        assert!(moved);
    }

    /// After an abrupt camera move the surface is 25 cm nearer than every particle's depth; the
    /// share redrawn around the detection spans its depth window, so the filter can find the
    /// object again (clamping alone would leave every particle at the window's far edge).
    #[test]
    fn particles_redrawn_at_the_detection_span_its_depth_window() {
        let grid = RotationGrid::new(GridSpec::level(0));
        let mut p = params(100);
        p.detection_prior_fraction = 0.3;
        p.z_noise_m = 0.0;
        let mut f = Rbpf::new(p, SIZE, grid.len(), 100);
        let mut rng = Rng::new(4);
        for h in f.hypotheses_mut()[..100].iter_mut() {
            *h = Hypothesis {
                u: 300.0,
                v: 200.0,
                z: 1.05,
                s: 0.2,
            };
        }
        f.initialise(100, 0.1, 1, &mut rng);
        // Window: 0.8 + (−0.3 − 0.1 .. 0.3 + 0.1) × 0.2 m.
        f.predict(&grid, Some(&evidence(300.0, 200.0, 0.8)), &mut rng);
        // Depth behind the surface in sizes: 0.4 at the far edge.
        let behind: Vec<f32> = f.particles().iter().map(|h| (h.z - 0.8) / h.s).collect();
        let at_edge = behind.iter().filter(|&&b| (b - 0.4).abs() < 1e-3).count();
        let spread: Vec<f32> = behind
            .iter()
            .copied()
            .filter(|&b| (b - 0.4).abs() >= 1e-3)
            .collect();
        assert_eq!(at_edge + spread.len(), 100, "{behind:?}");
        assert_eq!(spread.len(), 30, "the redrawn share");
        let lo = spread.iter().copied().fold(f32::INFINITY, f32::min);
        assert!((-0.4 - 1e-3..-0.1).contains(&lo), "{spread:?}");
        assert!(spread.iter().all(|&b| b >= -0.4 - 1e-3));
    }

    #[test]
    fn the_likelihood_peaks_at_the_best_similarity() {
        let mut row = [0.5f32, 0.8, 0.79, 0.2];
        let mass = likelihood_in_place(&mut row, 0.8, 0.075);
        assert!((row[1] - 1.0).abs() < 1e-6);
        // (0.79/0.8 − 1)² / (2 · 0.075²) = 0.0139 → e^−0.0139 = 0.986
        assert!((row[2] - 0.986).abs() < 1e-3, "{}", row[2]);
        assert!(row[0] < 1e-3 && row[3] == 0.0);
        assert!((mass - row.iter().sum::<f32>()).abs() < 1e-6);
    }

    #[test]
    fn blurring_spreads_mass_to_neighbours_only() {
        let grid = RotationGrid::new(GridSpec::level(0));
        let mut src = vec![0.0; grid.len()];
        src[40] = 1.0;
        let mut out = vec![0.0; grid.len()];
        blur_once(&grid, &src, &mut out);
        let k = grid.neighbour_count() as f32;
        assert!((out[40] - 1.0 / (k + 1.0)).abs() < 1e-6);
        let nonzero = out.iter().filter(|&&x| x > 0.0).count();
        // Bins that list 40 as a neighbour (kNN is not symmetric, so about k of them) + itself.
        assert!(
            nonzero >= 2 && nonzero <= 2 * grid.neighbour_count() + 1,
            "{nonzero}"
        );
    }
}
