//! SDF pose (and size) refinement (paper §III-D, eq. 10): Levenberg–Marquardt on the robust SDF
//! residual of the camera points against a decoded shape, with the SDF's analytic input
//! gradient, instead of the 150 Adam steps of the iCaps code.
//!
//! # Residual and robust cost
//! Each camera point `p_j` is moved into the canonical frame by the pose (eq. 6),
//! `q_j = Rᵀ(p_j − t)/s`, and its residual is the signed distance there in units of the size the
//! call started from, `r_j = (s/s₀)·f(q_j)` (1 = the starting box diagonal).
//!
//! Eq. 10 measures `f(q_j)` alone, in the canonical units of the pose being refined: once the
//! size is refined too, a point 1 cm off the surface of an object made 20 % larger costs 20 %
//! less, and a shape that does not quite match the points is fitted by growing it (and moving it
//! away along the viewing ray to keep the visible surface where it is). Scaling by `s/s₀` makes
//! the residual a metric distance (`s·f` over a constant), so no size is preferred for its own
//! sake; at `s = s₀` the two agree. The band stays canonical: a point is inside it while
//! `|f(q)| < δ` at the pose's own size, where the decoder learned its distances (a shrinking
//! object would otherwise keep every point inside, its truncated distances times a vanishing
//! size). Eq. 10 minimises `Σ |clamp(f, −δ, δ)|`: an L1 cost
//! truncated at the decoder's band `δ`, outside which the SDF is not learned (points there are
//! background, or the pose is far off) and carry no information. We minimise the same cost with
//! its kink at zero rounded off, a Huber kernel truncated at `δ`:
//!
//! `ρ(r) = r²/2k` for `|r| ≤ k`, `|r| − k/2` for `k < |r| < δ`, `δ − k/2` beyond,
//!
//! which differs from eq. 10 by at most `k/2` a point. With pure L1 the IRLS weight `1/|r|` grows
//! without bound as points reach the surface and the normal equations become ill-conditioned;
//! below `k` (default 0.01, ≈ 1.5 mm on a 15 cm mug, the depth noise at 0.8 m) residuals are noise
//! and a quadratic is the right model. Each Gauss-Newton step solves the IRLS normal equations
//! with weights `w = 1` (`|r| ≤ k`), `k/|r|` (`k < |r| < δ`), `0` (`|r| ≥ δ`).
//!
//! # Visibility gate (beyond the paper)
//! A depth point lies on a surface that faces the camera. Objects with thin walls (a mug's wall
//! is 0.02–0.04 canonical units) give the plain objective wrong minima: after a pose error of a
//! few wall thicknesses, points of the inner wall settle on the outer side of the wall behind
//! them. On the test mug, 3 cm / 8° off, the plain objective stops at 7.5 mm / 1.9° whatever the
//! iteration count; dropping the points whose SDF gradient points away from the camera (cosine
//! with the viewing ray above [`RefineConfig::visibility_cos`], default 0.5) reaches 0.1 mm /
//! 0.1° within 10 steps. Gated points count as outliers in the cost.
//!
//! # Parameters and update
//! `ξ = (ω, v, σ)`: a rotation vector `ω` (rad), a translation `v` (canonical units) and the log
//! size change `σ` (only with [`RefineConfig::refine_size`]), all in the **object's canonical
//! frame**. A step moves the canonical points by the similarity `q ↦ e^{−σ}(Exp(ω) q + v)`, i.e.
//! it is **left-multiplied on object_from_camera** (right-multiplied, as its inverse, on
//! camera_from_object):
//!
//! `R' = R·Exp(−ω)`, `s' = s·e^{σ}`, `t' = t − s·R'·v`.
//!
//! In this frame rotation is about the object's centre, so the rotation and translation columns
//! of the Jacobian are nearly decoupled and of the same scale (`|q| ≲ 0.6`); in the camera frame a
//! rotation about the camera centre, 0.8 m away, is mostly a translation of the object. The
//! retraction is SO(3) × ℝ³ (rotate, then translate) rather than the SE(3) exponential; both have
//! the same derivative at `ξ = 0`, which is all Gauss-Newton uses. The Jacobian row of point `j`,
//! with `g_j = (s/s₀)∇f(q_j)`: `∂r/∂ω = q_j × g_j`, `∂r/∂v = g_j`, `∂r/∂σ = r_j − g_j·q_j` (the
//! first term from the residual's scale `s/s₀`).
//!
//! # Damping and stopping
//! Marquardt damping `(H + λ diag H) δξ = −b`, `λ` shrunk ×0.3 after an accepted step and grown
//! ×10 after a rejected one. A step is taken only if it lowers the cost over the points it was
//! computed from (the inliers at the current pose; IRLS with the weights' support fixed for the
//! step): the visibility gate may switch points off as the pose improves, and counting those as
//! a cost increase stalls the damping. The reported costs are over all points. The loop stops
//! after [`RefineConfig::iterations`] trial steps (one SDF evaluation with gradient each), when a
//! step is smaller than [`RefineConfig::min_step`], when the cost falls by less than
//! [`RefineConfig::min_relative_decrease`], or when `λ` exceeds `1e4` (no damping finds a
//! descent: a minimum of the model).

use crate::geometry::ObjectPose;
use crate::geometry::rotation::so3_exp;
use crate::shape::sdf::Sdf;
use nalgebra::{Cholesky, Point3, SMatrix, SVector, Vector3};

/// Parameters of [`PoseRefiner`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RefineConfig {
    /// Most trial steps (SDF evaluations after the first) per call.
    pub iterations: usize,
    /// Truncation `δ` of the robust cost (canonical units): the decoder's clamp, 0.1.
    pub truncation: f32,
    /// Huber threshold `k` (canonical units), `0 < k < δ`: residuals below it count quadratically.
    pub huber: f32,
    /// Refine the size `s` (as `log s`) with the pose.
    pub refine_size: bool,
    /// Visibility gate: a point counts only while the cosine between its SDF gradient and its
    /// viewing ray (camera to point) is at most this. A visible surface faces the camera
    /// (cosine ≤ 0); 0.5 leaves room for a pose error of tens of degrees and for silhouettes.
    /// 1 disables the gate.
    pub visibility_cos: f32,
    /// Fewer camera points than this: the pose is returned unchanged.
    pub min_points: usize,
    /// Fewer points inside the band `|r| < δ` at the start: the pose is returned unchanged.
    pub min_inliers: usize,
    /// Initial Marquardt damping `λ`.
    pub initial_damping: f32,
    /// Stop when the step's norm (rad and canonical units together) falls below this.
    pub min_step: f32,
    /// Stop when an accepted step lowers the cost by less than this fraction.
    pub min_relative_decrease: f32,
}

impl Default for RefineConfig {
    fn default() -> Self {
        RefineConfig {
            iterations: 10,
            truncation: 0.1,
            huber: 0.01,
            refine_size: false,
            visibility_cos: 0.5,
            min_points: 30,
            min_inliers: 20,
            initial_damping: 1e-3,
            min_step: 1e-5,
            min_relative_decrease: 1e-4,
        }
    }
}

/// A [`RefineConfig`] value out of range.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RefineConfigError {
    /// `truncation` is not finite and > 0, or `huber` is not in `(0, truncation)`.
    #[error("refinement truncation {truncation} must be > 0 and huber {huber} in (0, truncation)")]
    Kernel { truncation: f32, huber: f32 },
    /// `initial_damping`, `min_step` or `min_relative_decrease` is negative or not finite, or
    /// `visibility_cos` is not finite.
    #[error("refinement damping, stopping and visibility thresholds must be finite (and >= 0)")]
    Thresholds,
    /// `min_inliers` is below the number of parameters (6, or 7 with the size).
    #[error("refinement min_inliers {0} is below the number of parameters")]
    TooFewInliers(usize),
    /// `max_points` passed to [`PoseRefiner::new`] is below `min_points`.
    #[error("refiner max_points {max_points} is below min_points {min_points}")]
    Capacity {
        max_points: usize,
        min_points: usize,
    },
}

impl RefineConfig {
    /// Check the ranges documented on the fields.
    ///
    /// # Errors
    /// [`RefineConfigError`] naming the offending value.
    pub fn validate(&self) -> Result<(), RefineConfigError> {
        let (d, k) = (self.truncation, self.huber);
        if !(d.is_finite() && d > 0.0 && k > 0.0 && k < d) {
            return Err(RefineConfigError::Kernel {
                truncation: d,
                huber: k,
            });
        }
        let ok = |v: f32| v.is_finite() && v >= 0.0;
        if !(ok(self.initial_damping)
            && ok(self.min_step)
            && ok(self.min_relative_decrease)
            && self.visibility_cos.is_finite())
        {
            return Err(RefineConfigError::Thresholds);
        }
        let params = if self.refine_size { 7 } else { 6 };
        if self.min_inliers < params {
            return Err(RefineConfigError::TooFewInliers(self.min_inliers));
        }
        Ok(())
    }
}

/// What one [`PoseRefiner::refine`] call did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineOutcome {
    /// The refined pose (the input pose when nothing was done).
    pub pose: ObjectPose,
    /// Mean robust cost `ρ` per point at the input pose (canonical units of the input's size;
    /// 0 without points).
    pub initial_cost: f32,
    /// Mean robust cost per point at the returned pose.
    pub final_cost: f32,
    /// Fraction of the used points with `|r| < δ` at the returned pose.
    pub inlier_fraction: f32,
    /// Trial steps taken (SDF evaluations after the first).
    pub iterations: usize,
    /// A stopping test was met (small step, small decrease, no descent). False when the
    /// iteration limit ended the loop or the input was degenerate (too few points or inliers, a
    /// non-finite pose), in which case the pose is the input pose.
    pub converged: bool,
}

/// Parameters: `ω (3), v (3), σ (1)`.
const N: usize = 7;
type Mat = SMatrix<f64, N, N>;
type Vec7 = SVector<f64, N>;

/// Largest damping before the loop gives up looking for a descent.
const MAX_DAMPING: f64 = 1e4;

/// Canonical points, residuals and their gradients at one pose.
#[derive(Debug, Clone)]
struct Evaluation {
    /// The camera centre in the canonical frame, `−Rᵀt/s`.
    camera: Point3<f32>,
    /// `s/s₀`: the pose's size over the size the call started from.
    scale: f32,
    q: Vec<Point3<f32>>,
    f: Vec<f32>,
    g: Vec<Vector3<f32>>,
}

/// Gauss-Newton / Levenberg–Marquardt refinement of a pose against an [`Sdf`]; holds the per-point
/// buffers, so a call allocates nothing.
#[derive(Debug, Clone)]
pub struct PoseRefiner {
    config: RefineConfig,
    max_points: usize,
    current: Evaluation,
    candidate: Evaluation,
}

impl PoseRefiner {
    /// A refiner for up to `max_points` points a call (more are subsampled evenly).
    ///
    /// # Errors
    /// [`RefineConfigError`] when the config is out of range or `max_points < min_points`.
    pub fn new(config: RefineConfig, max_points: usize) -> Result<PoseRefiner, RefineConfigError> {
        config.validate()?;
        if max_points < config.min_points {
            return Err(RefineConfigError::Capacity {
                max_points,
                min_points: config.min_points,
            });
        }
        let buffers = || Evaluation {
            camera: Point3::origin(),
            scale: 1.0,
            q: vec![Point3::origin(); max_points],
            f: vec![0.0; max_points],
            g: vec![Vector3::zeros(); max_points],
        };
        Ok(PoseRefiner {
            config,
            max_points,
            current: buffers(),
            candidate: buffers(),
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &RefineConfig {
        &self.config
    }

    /// Refine `pose` (camera_from_object with its size) so that `points_camera` (metres, camera
    /// frame; object surface points, e.g. from the eroded mask) lie on the zero level set of
    /// `sdf`. With more than `max_points` points, an even subsample (every `n/max_points`-th) is
    /// used. Degenerate input returns `pose` unchanged with `converged = false`; the result is
    /// never NaN.
    ///
    /// Allocation-free; called once per refinement round on the tracker thread.
    pub fn refine(
        &mut self,
        sdf: &mut impl Sdf,
        points_camera: &[Point3<f32>],
        pose: &ObjectPose,
    ) -> RefineOutcome {
        let n = points_camera.len().min(self.max_points);
        let mut outcome = RefineOutcome {
            pose: *pose,
            initial_cost: 0.0,
            final_cost: 0.0,
            inlier_fraction: 0.0,
            iterations: 0,
            converged: false,
        };
        if n < self.config.min_points || !is_finite_pose(pose) {
            return outcome;
        }
        let cfg = self.config;
        let stride = points_camera.len() as f64 / n as f64;
        let pick =
            |i: usize| points_camera[((i as f64 * stride) as usize).min(points_camera.len() - 1)];

        let mut pose_now = *pose;
        let start_size = pose.size_m;
        transform(&pose_now, start_size, n, pick, &mut self.current);
        evaluate(sdf, &mut self.current, n);
        let (mut cost, inliers) = cost_of(&self.current, n, &cfg);
        outcome.initial_cost = cost;
        outcome.final_cost = cost;
        outcome.inlier_fraction = inliers as f32 / n as f32;
        if inliers < cfg.min_inliers || !cost.is_finite() {
            return outcome;
        }
        let (mut h, mut b) = normal_equations(&self.current, n, &cfg);
        let mut lambda = f64::from(cfg.initial_damping);
        for it in 1..=cfg.iterations {
            outcome.iterations = it;
            let Some(step) = solve(&h, &b, lambda, cfg.refine_size) else {
                lambda *= 10.0;
                if lambda > MAX_DAMPING {
                    outcome.converged = true;
                    break;
                }
                continue;
            };
            let trial = apply(&pose_now, &step);
            if !is_finite_pose(&trial) {
                lambda *= 10.0;
                continue;
            }
            transform(&trial, start_size, n, pick, &mut self.candidate);
            evaluate(sdf, &mut self.candidate, n);
            let (trial_cost, trial_inliers) = cost_of(&self.candidate, n, &cfg);
            // The step is judged on the points it was computed from (IRLS with the current
            // inlier set): the gate can switch points off as the pose improves, which would
            // otherwise read as a cost increase and stall the damping.
            let kept = kept_cost(&self.current, &self.candidate, n, &cfg);
            if kept.0.is_finite() && kept.0 < kept.1 {
                let decrease = (kept.1 - kept.0) / kept.1.max(f32::MIN_POSITIVE);
                pose_now = trial;
                cost = trial_cost;
                std::mem::swap(&mut self.current, &mut self.candidate);
                outcome.pose = pose_now;
                outcome.final_cost = cost;
                outcome.inlier_fraction = trial_inliers as f32 / n as f32;
                if step.norm() < f64::from(cfg.min_step) || decrease < cfg.min_relative_decrease {
                    outcome.converged = true;
                    break;
                }
                (h, b) = normal_equations(&self.current, n, &cfg);
                lambda = (lambda * 0.3).max(1e-9);
            } else {
                lambda *= 10.0;
                if lambda > MAX_DAMPING {
                    outcome.converged = true;
                    break;
                }
            }
        }
        outcome
    }
}

/// `q_i = Rᵀ(p_i − t)/s` (eq. 6) for the `n` picked points, the camera centre, and the
/// residuals' scale `s/s₀`.
fn transform(
    pose: &ObjectPose,
    start_size: f32,
    n: usize,
    pick: impl Fn(usize) -> Point3<f32>,
    e: &mut Evaluation,
) {
    let rt = pose.rotation_matrix().transpose();
    let inv_s = 1.0 / pose.size_m;
    e.scale = pose.size_m / start_size;
    e.camera = Point3::from(rt * (-pose.translation_m) * inv_s);
    for (i, q) in e.q[..n].iter_mut().enumerate() {
        *q = Point3::from(rt * (pick(i).coords - pose.translation_m) * inv_s);
    }
}

/// The residuals `r_i = (s/s₀)·f(q_i)` and their gradients in `q` (module docs: metric
/// residuals).
fn evaluate(sdf: &mut impl Sdf, e: &mut Evaluation, n: usize) {
    sdf.evaluate(&e.q[..n], &mut e.f[..n], Some(&mut e.g[..n]));
    if e.scale != 1.0 {
        for (f, g) in e.f[..n].iter_mut().zip(e.g[..n].iter_mut()) {
            *f *= e.scale;
            *g *= e.scale;
        }
    }
}

/// The truncated Huber cost `ρ` (module docs) of one residual.
fn rho(r: f32, cfg: &RefineConfig) -> f32 {
    let a = r.abs();
    let k = cfg.huber;
    if a <= k {
        0.5 * a * a / k
    } else if a < cfg.truncation {
        a - 0.5 * k
    } else {
        cfg.truncation - 0.5 * k
    }
}

/// Whether a residual `r` of an evaluation at scale `s/s₀` lies inside the decoder's band: the
/// band is where the SDF was learned, `|f| < δ` in the canonical units of the pose's own size
/// (the residual's `|r|/(s/s₀)`). Judged in metric units instead, a shrinking object would keep
/// every point "inside" as the truncated SDF times the size goes to zero.
fn in_band(r: f32, scale: f32, cfg: &RefineConfig) -> bool {
    (r / scale).abs() < cfg.truncation
}

/// Whether point `i` informs the fit: a finite residual inside the band ([`in_band`]), a finite
/// gradient, and a matched surface that does not face away from the camera (see
/// [`RefineConfig::visibility_cos`]).
fn is_inlier(e: &Evaluation, i: usize, cfg: &RefineConfig) -> bool {
    let (r, g) = (e.f[i], e.g[i]);
    // A NaN residual fails `is_finite` and is dropped too.
    if !r.is_finite() || !in_band(r, e.scale, cfg) || !g.iter().all(|v| v.is_finite()) {
        return false;
    }
    // A depth point lies on a surface seen from the camera, whose outward normal (the SDF
    // gradient) points back along the viewing ray: cos(g, q − c) ≤ 0. A point that the SDF
    // pulls towards a clearly back-facing surface (the far side of a thin wall after a large
    // pose error) is a wrong match.
    let d = e.q[i] - e.camera;
    g.dot(&d) <= cfg.visibility_cos * g.norm() * d.norm()
}

/// Mean `ρ` over the `n` points (outliers cost the ceiling `δ − k/2`) and the inlier count.
fn cost_of(e: &Evaluation, n: usize, cfg: &RefineConfig) -> (f32, usize) {
    let ceiling = f64::from(cfg.truncation - 0.5 * cfg.huber);
    let mut sum = 0.0f64;
    let mut inliers = 0;
    for i in 0..n {
        if is_inlier(e, i, cfg) {
            inliers += 1;
            sum += f64::from(rho(e.f[i], cfg));
        } else {
            sum += ceiling;
        }
    }
    ((sum / n.max(1) as f64) as f32, inliers)
}

/// Mean `ρ` over the current inliers, at the trial pose and at the current pose (a trial
/// residual that leaves the band, or is not finite, costs the ceiling).
fn kept_cost(current: &Evaluation, trial: &Evaluation, n: usize, cfg: &RefineConfig) -> (f32, f32) {
    let (mut at_trial, mut at_current, mut count) = (0.0f64, 0.0f64, 0usize);
    for i in 0..n {
        if is_inlier(current, i, cfg) {
            let r = trial.f[i];
            at_trial += f64::from(if in_band(r, trial.scale, cfg) {
                rho(r, cfg)
            } else {
                cfg.truncation - 0.5 * cfg.huber
            });
            at_current += f64::from(rho(current.f[i], cfg));
            count += 1;
        }
    }
    let c = count.max(1) as f64;
    ((at_trial / c) as f32, (at_current / c) as f32)
}

/// IRLS normal equations `H = Σ w J Jᵀ`, `b = Σ w J r` over the inliers (accumulated in f64).
fn normal_equations(e: &Evaluation, n: usize, cfg: &RefineConfig) -> (Mat, Vec7) {
    let mut h = Mat::zeros();
    let mut b = Vec7::zeros();
    for i in 0..n {
        if !is_inlier(e, i, cfg) {
            continue;
        }
        let r = e.f[i];
        let a = r.abs();
        let w = if a <= cfg.huber { 1.0 } else { cfg.huber / a };
        let j = jacobian_row(&e.q[i], &e.g[i], r);
        let w = f64::from(w);
        h.ger(w, &j, &j, 1.0);
        b.axpy(w * f64::from(r), &j, 1.0);
    }
    (h, b)
}

/// `∂r/∂ξ` of the residual `r = (s/s₀)·f(q)` whose gradient in `q` is `g = (s/s₀)·∇f`:
/// `(q × g, g, r − g·q)` (module docs).
fn jacobian_row(q: &Point3<f32>, g: &Vector3<f32>, r: f32) -> Vec7 {
    let rot = q.coords.cross(g);
    Vec7::from([
        f64::from(rot.x),
        f64::from(rot.y),
        f64::from(rot.z),
        f64::from(g.x),
        f64::from(g.y),
        f64::from(g.z),
        f64::from(r - g.dot(&q.coords)),
    ])
}

/// The damped step `δξ = −(H + λ diag H + ε I)⁻¹ b`; the size row is pinned without
/// `refine_size`. `ε` keeps directions the data do not constrain (rotation about a symmetry
/// axis) at zero instead of singular.
fn solve(h: &Mat, b: &Vec7, lambda: f64, refine_size: bool) -> Option<Vec7> {
    let mean_diag = h.trace() / N as f64;
    let mut a = *h;
    for k in 0..N {
        a[(k, k)] += lambda * h[(k, k)] + 1e-6 * mean_diag.max(1e-12);
    }
    let mut rhs = -*b;
    if !refine_size {
        for k in 0..N {
            a[(N - 1, k)] = 0.0;
            a[(k, N - 1)] = 0.0;
        }
        a[(N - 1, N - 1)] = 1.0;
        rhs[N - 1] = 0.0;
    }
    let step = Cholesky::new(a)?.solve(&rhs);
    step.iter().all(|v| v.is_finite()).then_some(step)
}

/// The pose after step `ξ = (ω, v, σ)` (module docs): `R' = R·Exp(−ω)`, `s' = s·e^σ`,
/// `t' = t − s·R'·v`.
fn apply(pose: &ObjectPose, step: &Vec7) -> ObjectPose {
    let omega = Vector3::new(step[0], step[1], step[2]).cast::<f32>();
    let v = Vector3::new(step[3], step[4], step[5]).cast::<f32>();
    let rotation = pose.rotation * so3_exp(&(-omega));
    let size_m = pose.size_m * (step[6] as f32).exp();
    let translation_m = pose.translation_m - pose.size_m * (rotation * v);
    ObjectPose::new(rotation, translation_m, size_m)
}

/// Finite parts and a positive size.
fn is_finite_pose(p: &ObjectPose) -> bool {
    p.size_m.is_finite()
        && p.size_m > 0.0
        && p.translation_m.iter().all(|v| v.is_finite())
        && p.rotation.coords.iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::category::Category;
    use crate::geometry::{Intrinsics, rotation_angle_deg};
    use crate::mesh::render::{DepthBuffer, Rasterizer};
    use crate::rng::Rng;
    use crate::shape::points::farthest_point_sampling;
    use crate::shape::sdf::FiniteDifferenceSdf;
    use crate::world::shapes::{Shape, Split, instance};
    use nalgebra::UnitQuaternion;

    /// The visible surface of `shape` at `pose`: rendered at NOCS-REAL intrinsics, back-projected,
    /// farthest-point sampled to `n` points.
    fn visible_points(shape: &Shape, pose: &ObjectPose, n: usize) -> Vec<Point3<f32>> {
        let k = Intrinsics::NOCS_REAL;
        let mut buf = DepthBuffer::new(k.width, k.height);
        Rasterizer::new().draw(&mut buf, &k, &shape.mesh, pose, 1);
        let mut all = Vec::new();
        for y in 0..k.height {
            for x in 0..k.width {
                if buf.instance_at(x, y) == 1 {
                    all.push(k.backproject(x as f32, y as f32, buf.depth_at(x, y)));
                }
            }
        }
        assert!(all.len() > 2 * n, "only {} object pixels", all.len());
        let mut d2 = vec![0.0; all.len()];
        let mut idx = vec![0; n];
        farthest_point_sampling(&all, &mut d2, &mut idx);
        idx.iter().map(|&i| all[i]).collect()
    }

    /// A test mug at 0.8 m seen from above the table, its true pose, and a start pose 3 cm and
    /// 8° off (and `size_error` off in size).
    fn mug_case(size_error: f32) -> (Shape, ObjectPose, ObjectPose) {
        let shape = instance(Category::Mug, Split::Test, 0);
        // Object y up → camera −y, tilted 35° towards the camera, turned so the handle shows.
        let rotation = UnitQuaternion::from_euler_angles(std::f32::consts::PI + 0.6, 0.7, 0.0);
        let truth = ObjectPose::new(rotation, Vector3::new(0.02, -0.03, 0.8), shape.size_m);
        let axis = Vector3::new(0.3, -0.8, 0.5).normalize();
        let start = ObjectPose::new(
            truth.rotation * so3_exp(&(axis * 8f32.to_radians())),
            truth.translation_m + Vector3::new(0.6, 0.5, -0.62).normalize() * 0.03,
            truth.size_m * (1.0 + size_error),
        );
        (shape, truth, start)
    }

    fn assert_close(got: &ObjectPose, truth: &ObjectPose, mm: f32, deg: f64, size: f32) {
        let dt = (got.translation_m - truth.translation_m).norm() * 1e3;
        let dr = rotation_angle_deg(&got.rotation, &truth.rotation);
        let ds = (got.size_m / truth.size_m - 1.0).abs();
        assert!(
            dt < mm && dr < deg && ds < size,
            "{dt:.2} mm, {dr:.3}°, size {ds:.4}"
        );
    }

    #[test]
    fn pose_converges_from_3cm_8deg_off() {
        let (shape, truth, start) = mug_case(0.0);
        let points = visible_points(&shape, &truth, 500);
        let mut sdf = FiniteDifferenceSdf::new(|p: &Point3<f32>| shape.sdf(p), 1e-4);
        let mut refiner = PoseRefiner::new(RefineConfig::default(), 500).unwrap();
        let out = refiner.refine(&mut sdf, &points, &start);
        assert_close(&out.pose, &truth, 2.0, 0.5, 1e-6);
        assert!(out.final_cost < 0.05 * out.initial_cost, "{out:?}");
        assert!(
            out.inlier_fraction > 0.99 && out.iterations <= 10,
            "{out:?}"
        );
    }
    #[test]
    fn pose_and_size_converge_from_5_percent_off() {
        let (shape, truth, start) = mug_case(0.05);
        let points = visible_points(&shape, &truth, 500);
        let mut sdf = FiniteDifferenceSdf::new(|p: &Point3<f32>| shape.sdf(p), 1e-4);
        let config = RefineConfig {
            refine_size: true,
            // Size and distance trade off along the viewing ray: the seventh parameter takes
            // more steps (10 reach 3.5 mm / 2° / 3 %).
            iterations: 20,
            ..RefineConfig::default()
        };
        let mut refiner = PoseRefiner::new(config, 500).unwrap();
        let out = refiner.refine(&mut sdf, &points, &start);
        assert_close(&out.pose, &truth, 3.0, 1.0, 0.01);
        assert!(out.final_cost < 0.05 * out.initial_cost, "{out:?}");
    }

    #[test]
    fn thirty_percent_background_points_do_not_stop_convergence() {
        let (shape, truth, start) = mug_case(0.0);
        let mut points = visible_points(&shape, &truth, 350);
        // 150 background points: a wall 10 cm behind the object and clutter around it.
        let mut rng = Rng::new(99);
        let centre = truth.translation_m;
        for i in 0..150 {
            let p = if i % 2 == 0 {
                centre + Vector3::new(rng.range(-0.15, 0.15), rng.range(-0.15, 0.15), 0.1)
            } else {
                centre
                    + Vector3::new(
                        rng.range(-0.2, 0.2),
                        rng.range(-0.2, 0.2),
                        rng.range(-0.1, 0.1),
                    )
            };
            points.push(Point3::from(p));
        }
        rng.shuffle(&mut points);
        let mut sdf = FiniteDifferenceSdf::new(|p: &Point3<f32>| shape.sdf(p), 1e-4);
        let mut refiner = PoseRefiner::new(RefineConfig::default(), 500).unwrap();
        let out = refiner.refine(&mut sdf, &points, &start);
        assert_close(&out.pose, &truth, 4.0, 1.5, 1e-6);
        assert!(
            out.inlier_fraction < 0.9,
            "background counted as object: {out:?}"
        );
    }

    #[test]
    fn too_few_points_or_inliers_return_the_input_unchanged() {
        let (shape, truth, start) = mug_case(0.0);
        let points = visible_points(&shape, &truth, 500);
        let mut sdf = FiniteDifferenceSdf::new(|p: &Point3<f32>| shape.sdf(p), 1e-4);
        let mut refiner = PoseRefiner::new(RefineConfig::default(), 500).unwrap();
        let few = refiner.refine(&mut sdf, &points[..29], &start);
        assert_eq!(few.pose, start);
        assert!(!few.converged && few.iterations == 0 && few.initial_cost == 0.0);
        // The object 0.5 m away from where the points are: nothing inside the band.
        let far = ObjectPose {
            translation_m: start.translation_m + Vector3::new(0.5, 0.0, 0.0),
            ..start
        };
        let none = refiner.refine(&mut sdf, &points, &far);
        assert_eq!(none.pose, far);
        assert!(!none.converged && none.inlier_fraction == 0.0 && none.initial_cost > 0.0);
        let broken = ObjectPose {
            size_m: 0.0,
            ..start
        };
        assert_eq!(refiner.refine(&mut sdf, &points, &broken).pose, broken);
        // NaN points are outliers, never NaN poses.
        let mut nan_points = points.clone();
        for p in nan_points.iter_mut().step_by(3) {
            *p = Point3::new(f32::NAN, 0.0, 0.8);
        }
        let out = refiner.refine(&mut sdf, &nan_points, &start);
        assert!(out.pose.translation_m.iter().all(|v| v.is_finite()) && out.final_cost.is_finite());
    }

    /// A sphere of radius 0.3 about `c`, and its gradient.
    struct Sphere(Vector3<f32>);
    impl Sdf for Sphere {
        fn evaluate(&mut self, q: &[Point3<f32>], f: &mut [f32], g: Option<&mut [Vector3<f32>]>) {
            for (fi, qi) in f.iter_mut().zip(q) {
                *fi = (qi.coords - self.0).norm() - 0.3;
            }
            if let Some(g) = g {
                for (gi, qi) in g.iter_mut().zip(q) {
                    *gi = (qi.coords - self.0).normalize();
                }
            }
        }
    }

    /// The decoder's view of a shape: the distance clamped to the band, flat outside it.
    struct Truncated<'a>(&'a Shape);
    impl Sdf for Truncated<'_> {
        fn evaluate(&mut self, q: &[Point3<f32>], f: &mut [f32], g: Option<&mut [Vector3<f32>]>) {
            for (fi, qi) in f.iter_mut().zip(q) {
                *fi = self.0.sdf(qi).clamp(-0.1, 0.1);
            }
            if let Some(g) = g {
                g.fill(Vector3::zeros());
            }
        }
    }

    #[test]
    fn a_shrunk_object_does_not_fit_better() {
        let (shape, truth, _) = mug_case(0.0);
        let points = visible_points(&shape, &truth, 300);
        let cfg = RefineConfig::default();
        let mut sdf = Truncated(&shape);
        let cost = |size_factor: f32, sdf: &mut Truncated<'_>| {
            let mut e = Evaluation {
                camera: Point3::origin(),
                scale: 1.0,
                q: vec![Point3::origin(); 300],
                f: vec![0.0; 300],
                g: vec![Vector3::zeros(); 300],
            };
            let pose = ObjectPose {
                size_m: truth.size_m * size_factor,
                ..truth
            };
            transform(&pose, truth.size_m, 300, |i| points[i], &mut e);
            evaluate(sdf, &mut e, 300);
            cost_of(&e, 300, &cfg)
        };
        let (at_truth, inliers) = cost(1.0, &mut sdf);
        assert!(inliers > 290 && at_truth < 0.01, "{at_truth} {inliers}");
        // A twentieth of the size: the points lie far outside the box, beyond the band, and
        // cost the ceiling (metric residuals alone would be 0.05 × the clamp, all "inside").
        let (shrunk, inliers) = cost(0.05, &mut sdf);
        assert_eq!(inliers, 0);
        assert!(
            (shrunk - (cfg.truncation - 0.5 * cfg.huber)).abs() < 1e-6,
            "{shrunk}"
        );
    }

    #[test]
    fn jacobian_rows_match_finite_differences_of_the_metric_residual() {
        let start = ObjectPose::new(
            UnitQuaternion::from_euler_angles(0.3, -0.5, 1.1),
            Vector3::new(0.05, -0.02, 0.7),
            0.2,
        );
        // The pose being refined has moved on from the start: its residuals carry s/s₀ ≠ 1.
        let pose = apply(
            &start,
            &Vec7::from([0.02, -0.01, 0.03, 0.01, 0.02, -0.01, 0.15]),
        );
        let mut sdf = Sphere(Vector3::new(0.05, -0.1, 0.02));
        let points = [
            Point3::new(0.08, -0.01, 0.66),
            Point3::new(0.0, 0.03, 0.72),
            Point3::new(0.1, -0.06, 0.69),
        ];
        let residuals = |p: &ObjectPose, sdf: &mut Sphere| {
            let mut e = Evaluation {
                camera: Point3::origin(),
                scale: 1.0,
                q: vec![Point3::origin(); 3],
                f: vec![0.0; 3],
                g: vec![Vector3::zeros(); 3],
            };
            transform(p, start.size_m, 3, |i| points[i], &mut e);
            evaluate(sdf, &mut e, 3);
            e
        };
        let at = residuals(&pose, &mut sdf);
        assert!((at.scale - 0.15f32.exp()).abs() < 1e-5);
        for i in 0..3 {
            let j = jacobian_row(&at.q[i], &at.g[i], at.f[i]);
            for k in 0..N {
                let h = 1e-3;
                let mut step = Vec7::zeros();
                step[k] = h;
                let plus = residuals(&apply(&pose, &step), &mut sdf).f[i];
                step[k] = -h;
                let minus = residuals(&apply(&pose, &step), &mut sdf).f[i];
                let numeric = f64::from(plus - minus) / (2.0 * h);
                assert!(
                    (numeric - j[k]).abs() < 2e-3 * (1.0 + j[k].abs()),
                    "point {i} parameter {k}: analytic {} numeric {numeric}",
                    j[k]
                );
            }
        }
    }

    #[test]
    fn bad_configs_are_rejected() {
        let d = RefineConfig::default();
        let bad = [
            RefineConfig { huber: 0.2, ..d },
            RefineConfig {
                truncation: f32::NAN,
                ..d
            },
            RefineConfig {
                min_step: -1.0,
                ..d
            },
            RefineConfig {
                min_inliers: 6,
                refine_size: true,
                ..d
            },
        ];
        for c in bad {
            assert!(PoseRefiner::new(c, 500).is_err(), "{c:?}");
        }
        assert_eq!(
            PoseRefiner::new(d, 10).unwrap_err(),
            RefineConfigError::Capacity {
                max_points: 10,
                min_points: 30
            }
        );
    }
}
