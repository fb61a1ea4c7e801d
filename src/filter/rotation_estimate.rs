//! The rotation estimate of the filter (paper eq. 5): the Markley mean of the
//! top-K bins of the particles' summed rotation posterior, placed egocentrically at the
//! estimated translation, gated around a reference rotation and weighted by a Gaussian of the
//! angle to it.
//!
//! Two changes from the reference: when the gate holds almost none of the top-K mass, the
//! reference is replaced by the posterior's mode (the reference code would keep a wrong
//! estimate forever); and for y-symmetric categories each candidate is first turned about its
//! own y axis to the angle nearest the reference, so the free angle does not blur the mean.

use crate::geometry::rotation::{egocentric_from_allocentric, weighted_quaternion_mean};
use crate::geometry::rotation_grid::RotationGrid;
use nalgebra::{UnitQuaternion, Vector3};

/// Parameters of the rotation mean.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RotationMeanParams {
    /// Bins of the summed posterior that enter the mean.
    pub top_k: usize,
    /// Gate around the reference rotation, radians.
    pub gate_rad: f32,
    /// Standard deviation of the Gaussian weight on the angle to the reference, radians.
    pub weight_sigma_rad: f32,
    /// Below this share of the top-K mass inside the gate, re-anchor at the mode.
    pub min_gated_mass: f32,
}

/// The rotation about the object's y axis applied to `r` that brings it nearest `reference`:
/// `r · R_y(φ*)` with `φ* = argmax tr(referenceᵀ · r · R_y(φ))`.
pub fn align_about_y(
    r: &UnitQuaternion<f32>,
    reference: &UnitQuaternion<f32>,
) -> UnitQuaternion<f32> {
    let m = (reference.inverse() * r).to_rotation_matrix();
    let m = m.matrix();
    // tr(M R_y(φ)) = (M00 + M22) cos φ + (M20 − M02) sin φ + M11
    let phi = (m[(2, 0)] - m[(0, 2)]).atan2(m[(0, 0)] + m[(2, 2)]);
    r * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), phi)
}

/// Angle between two rotations, radians, folded for the y symmetry when asked.
fn distance_rad(a: &UnitQuaternion<f32>, b: &UnitQuaternion<f32>, y_symmetric: bool) -> f32 {
    if y_symmetric {
        let (ya, yb) = (a * Vector3::y(), b * Vector3::y());
        ya.cross(&yb).norm().atan2(ya.dot(&yb))
    } else {
        a.angle_to(b)
    }
}

/// Scratch for the rotation mean, sized for the grid at construction.
#[derive(Debug, Clone)]
pub struct RotationEstimator {
    order: Vec<u32>,
    quats: Vec<UnitQuaternion<f32>>,
    weights: Vec<f32>,
}

impl RotationEstimator {
    /// Scratch for a grid of `bins` rotations and at most `top_k` candidates.
    pub fn new(bins: usize, top_k: usize) -> RotationEstimator {
        RotationEstimator {
            order: (0..bins as u32).collect(),
            quats: Vec::with_capacity(top_k),
            weights: Vec::with_capacity(top_k),
        }
    }

    /// The egocentric rotation estimate from the summed posterior `hist` (one value per grid
    /// bin) at translation `t`, near `reference` if given. `None` if `hist` carries no mass.
    ///
    /// Allocation-free (capacities are reserved in `new`); called once per frame.
    pub fn estimate(
        &mut self,
        hist: &[f32],
        grid: &RotationGrid,
        t: &Vector3<f32>,
        reference: Option<&UnitQuaternion<f32>>,
        params: &RotationMeanParams,
        y_symmetric: bool,
    ) -> Option<UnitQuaternion<f32>> {
        let m = hist.len().min(grid.len()).min(self.order.len());
        if m == 0 {
            return None;
        }
        let k = params.top_k.clamp(1, m).min(self.quats.capacity().max(1));
        let order = &mut self.order[..m];
        for (i, o) in order.iter_mut().enumerate() {
            *o = i as u32;
        }
        order.select_nth_unstable_by(k - 1, |a, b| {
            hist[*b as usize].total_cmp(&hist[*a as usize])
        });
        let top = &mut order[..k];
        top.sort_unstable_by(|a, b| hist[*b as usize].total_cmp(&hist[*a as usize]));
        let mass: f32 = top.iter().map(|&i| hist[i as usize]).sum();
        if !(mass > 0.0 && mass.is_finite()) {
            return None;
        }
        let mode = egocentric_from_allocentric(&grid.rotations()[top[0] as usize], t);
        let gated = |anchor: &UnitQuaternion<f32>,
                     quats: &mut Vec<UnitQuaternion<f32>>,
                     weights: &mut Vec<f32>|
         -> f32 {
            quats.clear();
            weights.clear();
            let mut inside = 0.0;
            for &i in top.iter() {
                let mut q = egocentric_from_allocentric(&grid.rotations()[i as usize], t);
                if y_symmetric {
                    q = align_about_y(&q, anchor);
                }
                let d = distance_rad(&q, anchor, y_symmetric);
                if d <= params.gate_rad {
                    let g = (-0.5 * (d / params.weight_sigma_rad).powi(2)).exp();
                    quats.push(q);
                    weights.push(hist[i as usize] * g);
                    inside += hist[i as usize];
                }
            }
            inside / mass
        };
        let anchor = reference.copied().unwrap_or(mode);
        let share = gated(&anchor, &mut self.quats, &mut self.weights);
        if share < params.min_gated_mass || self.quats.is_empty() {
            gated(&mode, &mut self.quats, &mut self.weights);
        }
        weighted_quaternion_mean(&self.quats, &self.weights).or(Some(mode))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rotation_grid::GridSpec;

    fn params() -> RotationMeanParams {
        RotationMeanParams {
            top_k: 20,
            gate_rad: 25f32.to_radians(),
            weight_sigma_rad: 8f32.to_radians(),
            min_gated_mass: 0.1,
        }
    }

    #[test]
    fn a_peaked_posterior_gives_its_peak_rotation() {
        let grid = RotationGrid::new(GridSpec::level(0));
        let mut hist = vec![0.0f32; grid.len()];
        let peak = 77;
        hist[peak] = 1.0;
        for &j in grid.neighbours(peak) {
            hist[j as usize] = 0.3;
        }
        let t = Vector3::new(0.0, 0.0, 1.0);
        let mut est = RotationEstimator::new(grid.len(), 20);
        let r = est
            .estimate(&hist, &grid, &t, None, &params(), false)
            .unwrap();
        let truth = grid.rotations()[peak];
        assert!(
            r.angle_to(&truth).to_degrees() < 5.0,
            "{}",
            r.angle_to(&truth).to_degrees()
        );
    }

    #[test]
    fn off_axis_objects_are_placed_egocentrically() {
        let grid = RotationGrid::new(GridSpec::level(0));
        let mut hist = vec![0.0f32; grid.len()];
        hist[10] = 1.0;
        let t = Vector3::new(0.4, -0.1, 1.0);
        let mut est = RotationEstimator::new(grid.len(), 5);
        let r = est
            .estimate(&hist, &grid, &t, None, &params(), false)
            .unwrap();
        let want = egocentric_from_allocentric(&grid.rotations()[10], &t);
        assert!(r.angle_to(&want) < 1e-3);
        assert!(r.angle_to(&grid.rotations()[10]).to_degrees() > 10.0);
    }

    #[test]
    fn a_far_reference_is_abandoned_for_the_mode() {
        let grid = RotationGrid::new(GridSpec::level(0));
        let mut hist = vec![0.0f32; grid.len()];
        hist[3] = 1.0;
        let t = Vector3::new(0.0, 0.0, 1.0);
        let far = grid.rotations()[3]
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 90f32.to_radians());
        let mut est = RotationEstimator::new(grid.len(), 5);
        let r = est
            .estimate(&hist, &grid, &t, Some(&far), &params(), false)
            .unwrap();
        assert!(r.angle_to(&grid.rotations()[3]) < 1e-3);
    }

    #[test]
    fn alignment_about_y_removes_only_the_free_angle() {
        let base = UnitQuaternion::from_euler_angles(0.3, -0.2, 0.9);
        let spun = base * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1.3);
        let aligned = align_about_y(&spun, &base);
        assert!(
            aligned.angle_to(&base) < 1e-4,
            "{}",
            aligned.angle_to(&base)
        );
        // The y axis never moves.
        assert!(((aligned * Vector3::y()) - (spun * Vector3::y())).norm() < 1e-5);
    }

    #[test]
    fn empty_posteriors_give_none() {
        let grid = RotationGrid::new(GridSpec::level(0));
        let hist = vec![0.0f32; grid.len()];
        let mut est = RotationEstimator::new(grid.len(), 5);
        let t = Vector3::new(0.0, 0.0, 1.0);
        assert!(
            est.estimate(&hist, &grid, &t, None, &params(), false)
                .is_none()
        );
    }
}
