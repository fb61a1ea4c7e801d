//! The signed distance functions the refiner and the surface extraction consume: the trait, two
//! analytic shapes (sphere, box) and a finite-difference wrapper around any point function (for
//! tests against procedural instances).
//!
//! Every implementation works in the NOCS canonical frame (box centred, y up, box diagonal 1) and
//! returns canonical units, negative inside.

use nalgebra::{Point3, Vector3};

/// A signed distance function evaluated on batches of canonical-frame points.
pub trait Sdf {
    /// Write the signed distance at each of `points` into `sdf[..points.len()]` and, when `grad`
    /// is given, `d sdf / d p` into `grad[..points.len()]`.
    ///
    /// Values may leave the truncation band of a truncated SDF (the decoder is trained against
    /// `clamp(sdf, −δ, δ)`); consumers that need truncation apply it themselves.
    /// Implementations are allocation-free.
    ///
    /// # Panics
    /// When `sdf` or `grad` is shorter than `points` (a bug in the caller).
    fn evaluate(
        &mut self,
        points: &[Point3<f32>],
        sdf: &mut [f32],
        grad: Option<&mut [Vector3<f32>]>,
    );
}

/// The exact signed distance of a sphere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SphereSdf {
    /// Centre (canonical frame).
    pub centre: Point3<f32>,
    /// Radius (canonical units), > 0.
    pub radius: f32,
}

impl Sdf for SphereSdf {
    fn evaluate(
        &mut self,
        points: &[Point3<f32>],
        sdf: &mut [f32],
        grad: Option<&mut [Vector3<f32>]>,
    ) {
        let sdf = &mut sdf[..points.len()];
        for (p, f) in points.iter().zip(sdf.iter_mut()) {
            *f = (p - self.centre).norm() - self.radius;
        }
        if let Some(grad) = grad {
            for (p, g) in points.iter().zip(grad[..points.len()].iter_mut()) {
                // At the centre the gradient is undefined; any unit vector is a subgradient.
                *g = (p - self.centre)
                    .try_normalize(1e-12)
                    .unwrap_or_else(Vector3::x);
            }
        }
    }
}

/// The exact signed distance of an axis-aligned box centred at the origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxSdf {
    /// Half side lengths (canonical units), all > 0.
    pub half_extents: Vector3<f32>,
}

impl BoxSdf {
    /// Distance and gradient at one point. Outside: the distance to the nearest box point `c`
    /// and `(p − c)/|p − c|`; inside: the largest (least negative) face distance and that face's
    /// outward normal.
    fn at(&self, p: &Point3<f32>) -> (f32, Vector3<f32>) {
        let q = p.coords.abs() - self.half_extents;
        let outside = q.map(|v| v.max(0.0));
        let sign = p.coords.map(|v| if v < 0.0 { -1.0 } else { 1.0 });
        let d_out = outside.norm();
        if d_out > 0.0 {
            (d_out, outside.component_mul(&sign) / d_out)
        } else {
            let axis = q.imax();
            let mut g = Vector3::zeros();
            g[axis] = sign[axis];
            (q[axis], g)
        }
    }
}

impl Sdf for BoxSdf {
    fn evaluate(
        &mut self,
        points: &[Point3<f32>],
        sdf: &mut [f32],
        mut grad: Option<&mut [Vector3<f32>]>,
    ) {
        for (j, p) in points.iter().enumerate() {
            let (f, g) = self.at(p);
            sdf[j] = f;
            if let Some(grad) = grad.as_deref_mut() {
                grad[j] = g;
            }
        }
    }
}

/// Any point function made an [`Sdf`], the gradient by central differences
/// (`(f(p + h e_k) − f(p − h e_k)) / 2h`, seven calls a point with the gradient, one without).
///
/// Meant for tests and tools with procedural shapes, e.g.
/// `FiniteDifferenceSdf::new(|p| shape.sdf(p), 1e-4)` for a `world::shapes::Shape`.
#[derive(Debug, Clone)]
pub struct FiniteDifferenceSdf<F> {
    f: F,
    step: f32,
}

impl<F: FnMut(&Point3<f32>) -> f32> FiniteDifferenceSdf<F> {
    /// Wrap `f` (canonical frame in, canonical units out) with difference step `step` (canonical
    /// units, > 0; small against the features of the shape, large against f32 rounding:
    /// 1e-4 to 1e-3 for unit-diagonal shapes).
    pub fn new(f: F, step: f32) -> Self {
        FiniteDifferenceSdf { f, step }
    }
}

impl<F: FnMut(&Point3<f32>) -> f32> Sdf for FiniteDifferenceSdf<F> {
    fn evaluate(
        &mut self,
        points: &[Point3<f32>],
        sdf: &mut [f32],
        mut grad: Option<&mut [Vector3<f32>]>,
    ) {
        let h = self.step;
        for (j, p) in points.iter().enumerate() {
            sdf[j] = (self.f)(p);
            if let Some(grad) = grad.as_deref_mut() {
                let mut g = Vector3::zeros();
                for k in 0..3 {
                    let mut e = Vector3::zeros();
                    e[k] = h;
                    g[k] = ((self.f)(&(p + e)) - (self.f)(&(p - e))) / (2.0 * h);
                }
                grad[j] = g;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_gradient_matches_differences(sdf: &mut impl Sdf, points: &[Point3<f32>]) {
        let n = points.len();
        let (mut f, mut g) = (vec![0.0; n], vec![Vector3::zeros(); n]);
        sdf.evaluate(points, &mut f, Some(&mut g));
        let h = 1e-3;
        for (j, p) in points.iter().enumerate() {
            for k in 0..3 {
                let mut e = Vector3::zeros();
                e[k] = h;
                let (mut fp, mut fm) = ([0.0], [0.0]);
                sdf.evaluate(&[p + e], &mut fp, None);
                sdf.evaluate(&[p - e], &mut fm, None);
                let fd = (fp[0] - fm[0]) / (2.0 * h);
                assert!(
                    (fd - g[j][k]).abs() < 1e-2,
                    "point {p:?} axis {k}: {fd} vs {}",
                    g[j][k]
                );
            }
        }
    }

    #[test]
    fn sphere_distance_and_gradient() {
        let mut s = SphereSdf {
            centre: Point3::new(0.1, 0.0, 0.0),
            radius: 0.3,
        };
        let pts = [
            Point3::new(0.5, 0.0, 0.0),
            Point3::new(0.1, -0.1, 0.0),
            Point3::new(0.3, 0.2, -0.4),
        ];
        let mut f = [0.0; 3];
        s.evaluate(&pts, &mut f, None);
        assert!((f[0] - 0.1).abs() < 1e-6 && (f[1] + 0.2).abs() < 1e-6);
        check_gradient_matches_differences(&mut s, &pts);
    }

    #[test]
    fn box_distance_and_gradient() {
        let mut b = BoxSdf {
            half_extents: Vector3::new(0.3, 0.2, 0.1),
        };
        let pts = [
            Point3::new(0.5, 0.0, 0.0),     // outside a face: 0.2
            Point3::new(0.4, 0.4, 0.0),     // outside an edge: √(0.1² + 0.2²)
            Point3::new(0.0, 0.0, 0.05),    // inside, nearest the z faces: −0.05
            Point3::new(-0.25, 0.1, -0.02), // inside, nearest the −x face: −0.05
        ];
        let mut f = [0.0; 4];
        b.evaluate(&pts, &mut f, None);
        let want = [0.2, 0.05f32.sqrt(), -0.05, -0.05];
        for (got, want) in f.iter().zip(want) {
            assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        }
        check_gradient_matches_differences(&mut b, &pts);
    }

    #[test]
    fn finite_differences_match_the_analytic_sphere() {
        let mut fd = FiniteDifferenceSdf::new(|p: &Point3<f32>| p.coords.norm() - 0.25, 1e-3);
        let mut exact = SphereSdf {
            centre: Point3::origin(),
            radius: 0.25,
        };
        let pts = [Point3::new(0.2, -0.1, 0.3), Point3::new(-0.05, 0.02, 0.01)];
        let (mut f1, mut f2) = ([0.0; 2], [0.0; 2]);
        let (mut g1, mut g2) = ([Vector3::zeros(); 2], [Vector3::zeros(); 2]);
        fd.evaluate(&pts, &mut f1, Some(&mut g1));
        exact.evaluate(&pts, &mut f2, Some(&mut g2));
        for j in 0..2 {
            assert_eq!(f1[j], f2[j]);
            assert!((g1[j] - g2[j]).norm() < 1e-3, "{:?} vs {:?}", g1[j], g2[j]);
        }
    }
}
