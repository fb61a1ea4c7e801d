//! The support plane: a RANSAC fit on back-projected depth samples, refined by least squares.
//!
//! Pure maths on caller-owned sample buffers (camera frame, metres); no allocation.

use crate::rng::Rng;
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// A plane `n · p + d = 0` in the camera frame (OpenCV, metres), with `|n| = 1` and the normal
/// oriented towards the camera (`d > 0`: the camera's own height above the plane), so that
/// [`Plane::height_m`] is positive on the camera's side, where the objects stand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal, camera frame, pointing to the camera's side.
    pub normal: Vector3<f32>,
    /// Offset, metres: the camera's height above the plane.
    pub offset_m: f32,
}

impl Plane {
    /// The plane through `point` with normal `normal` (any length, not zero), oriented towards
    /// the camera. `None` when the normal is degenerate or the plane passes through the camera.
    pub fn from_point_normal(point: &Vector3<f32>, normal: &Vector3<f32>) -> Option<Plane> {
        let len = normal.norm();
        if len.is_nan() || len <= 1e-12 {
            return None;
        }
        let mut n = normal / len;
        let mut d = -n.dot(point);
        if d.abs() < 1e-6 {
            return None;
        }
        if d < 0.0 {
            n = -n;
            d = -d;
        }
        Some(Plane {
            normal: n,
            offset_m: d,
        })
    }

    /// The plane through three points, or `None` when they are (nearly) collinear.
    pub fn through(a: &Vector3<f32>, b: &Vector3<f32>, c: &Vector3<f32>) -> Option<Plane> {
        let n = (b - a).cross(&(c - a));
        // Reject slivers: the normal's length is twice the triangle's area.
        if n.norm() < 1e-3 * (b - a).norm() * (c - a).norm() {
            return None;
        }
        Plane::from_point_normal(a, &n)
    }

    /// Signed height of a camera-frame point above the plane, metres (positive on the camera's
    /// side).
    pub fn height_m(&self, p: &Vector3<f32>) -> f32 {
        self.normal.dot(p) + self.offset_m
    }

    /// Angle between two planes' normals, degrees.
    pub fn angle_deg(&self, other: &Plane) -> f32 {
        self.normal
            .dot(&other.normal)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees()
    }
}

/// Number of samples within `inlier_m` of `plane`. Allocation-free.
pub fn count_inliers(plane: &Plane, samples: &[Vector3<f32>], inlier_m: f32) -> usize {
    samples
        .iter()
        .filter(|p| plane.height_m(p).abs() <= inlier_m)
        .count()
}

/// The least-squares plane of the samples within `band_m` of `plane` (the centroid and the
/// covariance's smallest eigenvector), or `None` with fewer than 3 such samples or a
/// degenerate (collinear) set. Accumulates in f64. Allocation-free.
pub fn refine(plane: &Plane, samples: &[Vector3<f32>], band_m: f32) -> Option<Plane> {
    let mut count = 0usize;
    let mut sum = Vector3::<f64>::zeros();
    let mut outer = Matrix3::<f64>::zeros();
    for p in samples {
        if plane.height_m(p).abs() <= band_m {
            let q = p.cast::<f64>();
            count += 1;
            sum += q;
            outer += q * q.transpose();
        }
    }
    if count < 3 {
        return None;
    }
    let mean = sum / count as f64;
    let covariance = outer / count as f64 - mean * mean.transpose();
    let eigen = SymmetricEigen::new(covariance);
    let (mut smallest, mut second) = (0, 1);
    if eigen.eigenvalues[1] < eigen.eigenvalues[smallest] {
        (smallest, second) = (1, 0);
    }
    if eigen.eigenvalues[2] < eigen.eigenvalues[smallest] {
        (smallest, second) = (2, smallest);
    } else if eigen.eigenvalues[2] < eigen.eigenvalues[second] {
        second = 2;
    }
    // Collinear inliers leave two near-zero eigenvalues and no defined normal.
    if eigen.eigenvalues[second] <= 1e-12 {
        return None;
    }
    let normal = eigen
        .eigenvectors
        .column(smallest)
        .into_owned()
        .cast::<f32>();
    let fitted = Plane::from_point_normal(&mean.cast::<f32>(), &normal)?;
    Some(fitted)
}

/// The best plane of `iterations` three-point RANSAC hypotheses (and `first`, when given, tried
/// before them) by inlier count within `inlier_m`; `None` when every hypothesis is degenerate.
/// Returns the plane and its inlier count. Allocation-free.
pub fn ransac(
    samples: &[Vector3<f32>],
    first: Option<Plane>,
    iterations: u32,
    inlier_m: f32,
    rng: &mut Rng,
) -> Option<(Plane, usize)> {
    let mut best: Option<(Plane, usize)> = first.map(|p| (p, count_inliers(&p, samples, inlier_m)));
    if samples.len() < 3 {
        return best;
    }
    for _ in 0..iterations {
        let i = rng.below(samples.len());
        let j = rng.below(samples.len());
        let k = rng.below(samples.len());
        if i == j || j == k || i == k {
            continue;
        }
        let Some(plane) = Plane::through(&samples[i], &samples[j], &samples[k]) else {
            continue;
        };
        let inliers = count_inliers(&plane, samples, inlier_m);
        if best.is_none_or(|(_, b)| inliers > b) {
            best = Some((plane, inliers));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points of the plane through `(0, 0.3, 1)` with normal `(0, -0.8, -0.6)` (a table seen
    /// from above and in front), on a grid, plus `outliers` points well above it.
    fn table_points(outliers: usize) -> (Plane, Vec<Vector3<f32>>) {
        let n = Vector3::new(0.0, -0.8, -0.6);
        let origin = Vector3::new(0.0, 0.3, 1.0);
        let truth = Plane::from_point_normal(&origin, &n).unwrap();
        let u = Vector3::new(1.0, 0.0, 0.0);
        let v = n.cross(&u).normalize();
        let mut pts = Vec::new();
        let mut rng = Rng::new(3);
        for a in 0..20 {
            for b in 0..20 {
                let noise = rng.normal(0.0, 0.002);
                pts.push(
                    origin
                        + u * (a as f32 * 0.03 - 0.3)
                        + v * (b as f32 * 0.03 - 0.3)
                        + truth.normal * noise,
                );
            }
        }
        for i in 0..outliers {
            pts.push(origin + truth.normal * (0.05 + 0.001 * i as f32) + u * 0.01 * i as f32);
        }
        (truth, pts)
    }

    #[test]
    fn orientation_faces_the_camera() {
        let p = Plane::from_point_normal(&Vector3::new(0.0, 0.0, 1.0), &Vector3::z()).unwrap();
        assert_eq!(p.normal, -Vector3::z());
        assert!((p.offset_m - 1.0).abs() < 1e-6);
        assert!(p.height_m(&Vector3::zeros()) > 0.0, "the camera is above");
        assert!(p.height_m(&Vector3::new(0.0, 0.0, 0.9)) > 0.0);
        assert!(p.height_m(&Vector3::new(0.0, 0.0, 1.1)) < 0.0);
        assert!(Plane::from_point_normal(&Vector3::zeros(), &Vector3::z()).is_none());
        let a = Vector3::new(0.0, 0.0, 1.0);
        assert!(Plane::through(&a, &(a * 2.0), &(a * 3.0)).is_none());
    }

    #[test]
    fn ransac_and_refinement_recover_the_plane_despite_outliers() {
        let (truth, pts) = table_points(150);
        let (plane, inliers) = ransac(&pts, None, 100, 0.008, &mut Rng::new(1)).unwrap();
        assert!(inliers >= 390, "{inliers} of 400 plane points");
        let refined = refine(&plane, &pts, 0.008).unwrap();
        assert!(
            refined.angle_deg(&truth) < 0.5,
            "{}",
            refined.angle_deg(&truth)
        );
        assert!((refined.offset_m - truth.offset_m).abs() < 0.002);
    }

    #[test]
    fn a_good_first_hypothesis_is_kept() {
        let (truth, pts) = table_points(0);
        let (plane, _) = ransac(&pts, Some(truth), 0, 0.008, &mut Rng::new(1)).unwrap();
        assert_eq!(plane, truth);
        assert!(ransac(&pts[..2], None, 50, 0.008, &mut Rng::new(1)).is_none());
    }

    #[test]
    fn collinear_points_have_no_least_squares_plane() {
        let line: Vec<_> = (0..10)
            .map(|i| Vector3::new(i as f32 * 0.1, 0.0, 1.0))
            .collect();
        let guess = Plane::from_point_normal(&line[0], &Vector3::z()).unwrap();
        assert!(refine(&guess, &line, 0.01).is_none());
    }
}
