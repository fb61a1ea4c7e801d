//! The rotation grid of the codebook and of every particle's rotation posterior.
//!
//! The paper's grid is 37 × 72 × 72 Euler bins (191,808, 5°), which crowds the poles and costs
//! a 77 MB posterior for 100 particles (191,808 f32 bins each). Ours is a near-uniform sample of
//! SO(3), a *super-Fibonacci spiral* (Alexa, CVPR 2022: sample `i` of `n` is a quaternion from
//! two golden-ratio-like spirals on the 3-sphere), restricted to the views a table-top object
//! shows a hand-held camera: the camera above the object's horizon by at least `min_elevation`
//! and rolled by at most `max_roll` about its optical axis (the auto-encoder is trained on the
//! same distribution, `datagen::ae::random_view`). Each rotation keeps a list of its nearest
//! neighbours, on which the motion model diffuses the posterior.
//!
//! Rotations are *allocentric* `camera_from_object` for an object on the optical axis (the
//! codebook renders them there); `geometry::rotation::egocentric_from_allocentric` places them.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// ψ of the super-Fibonacci spiral: the real root of `ψ⁴ = ψ + 4`.
const PSI: f64 = 1.533_751_168_755_204_3;

/// How a grid is made (stored in the codebook header, so a cached codebook can be matched).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GridSpec {
    /// Samples of the full SO(3) spiral before the view restriction.
    pub full_count: usize,
    /// Lowest camera elevation above the object's x–z plane, degrees.
    pub min_elevation_deg: f32,
    /// Largest camera roll about its optical axis, degrees.
    pub max_roll_deg: f32,
    /// Neighbours kept per rotation.
    pub neighbours: usize,
}

impl GridSpec {
    /// A grid of refinement `level`: `4096 · 2^level` spiral samples (level 2: 16,384, about
    /// 6° between neighbours), views from −20° elevation up, roll within ±45°.
    pub fn level(level: u32) -> GridSpec {
        GridSpec {
            full_count: 4096usize << level.min(6),
            min_elevation_deg: -20.0,
            max_roll_deg: 45.0,
            neighbours: 12,
        }
    }
}

/// A near-uniform set of allocentric rotations with neighbour lists.
#[derive(Debug, Clone, PartialEq)]
pub struct RotationGrid {
    pub spec: GridSpec,
    rotations: Vec<UnitQuaternion<f32>>,
    /// `neighbours[i * k .. (i + 1) * k]`: the `k` nearest other rotations of `i`, nearest first.
    neighbours: Vec<u32>,
    /// Angle to the nearest neighbour, radians, per rotation.
    spacing_rad: Vec<f32>,
}

/// Sample `i` of the `n`-point super-Fibonacci spiral on the 3-sphere (unit quaternion).
fn spiral(i: usize, n: usize) -> UnitQuaternion<f32> {
    let phi = std::f64::consts::SQRT_2;
    let s = i as f64 + 0.5;
    let t = s / n as f64;
    let (r, big_r) = (t.sqrt(), (1.0 - t).sqrt());
    let alpha = std::f64::consts::TAU * s / phi;
    let beta = std::f64::consts::TAU * s / PSI;
    let q = Quaternion::new(
        (big_r * beta.cos()) as f32,
        (r * alpha.sin()) as f32,
        (r * alpha.cos()) as f32,
        (big_r * beta.sin()) as f32,
    );
    UnitQuaternion::from_quaternion(q)
}

/// The camera elevation above the object's x–z plane and the roll of the camera about its
/// optical axis (both radians) of an allocentric `camera_from_object` rotation.
///
/// Elevation: the angle between the object's horizontal plane and the ray from the object to
/// the camera (`−z` of the camera, in the object frame). Roll: the angle of the object's up axis
/// projected into the image, measured from image-up (`−y`).
pub fn view_angles(camera_from_object: &UnitQuaternion<f32>) -> (f32, f32) {
    let object_from_camera = camera_from_object.inverse();
    let to_camera = object_from_camera * -Vector3::z();
    let elevation = to_camera.y.clamp(-1.0, 1.0).asin();
    let up = camera_from_object * Vector3::y();
    // In the image plane (x right, y down): image-up is (0, −1).
    let roll = up.x.atan2(-up.y);
    (elevation, roll)
}

impl RotationGrid {
    /// Build the grid of `spec` (deterministic). O(n²) for the neighbour lists: about a second
    /// for 16k rotations; the codebook caches the result.
    pub fn new(spec: GridSpec) -> RotationGrid {
        let min_el = spec.min_elevation_deg.to_radians();
        let max_roll = spec.max_roll_deg.to_radians();
        let rotations: Vec<UnitQuaternion<f32>> = (0..spec.full_count)
            .map(|i| spiral(i, spec.full_count))
            .filter(|q| {
                let (el, roll) = view_angles(q);
                el >= min_el && roll.abs() <= max_roll
            })
            .collect();
        let (neighbours, spacing_rad) = nearest_neighbours(&rotations, spec.neighbours);
        RotationGrid {
            spec,
            rotations,
            neighbours,
            spacing_rad,
        }
    }

    /// Number of rotations.
    pub fn len(&self) -> usize {
        self.rotations.len()
    }

    /// Whether the grid is empty (a spec that excludes every view).
    pub fn is_empty(&self) -> bool {
        self.rotations.is_empty()
    }

    /// The rotations, allocentric `camera_from_object`.
    pub fn rotations(&self) -> &[UnitQuaternion<f32>] {
        &self.rotations
    }

    /// Neighbours kept per rotation.
    pub fn neighbour_count(&self) -> usize {
        self.spec
            .neighbours
            .min(self.rotations.len().saturating_sub(1))
    }

    /// The neighbours of rotation `i`, nearest first.
    pub fn neighbours(&self, i: usize) -> &[u32] {
        let k = self.neighbour_count();
        &self.neighbours[i * k..(i + 1) * k]
    }

    /// Median angle to the nearest neighbour, degrees (the grid's resolution).
    pub fn median_spacing_deg(&self) -> f32 {
        let mut s = self.spacing_rad.clone();
        s.sort_by(f32::total_cmp);
        s.get(s.len() / 2).map_or(0.0, |v| v.to_degrees())
    }
}

/// For each rotation its `k` nearest others (by |q·p|, sign-invariant) and the nearest angle.
fn nearest_neighbours(rotations: &[UnitQuaternion<f32>], k: usize) -> (Vec<u32>, Vec<f32>) {
    use rayon::prelude::*;
    let n = rotations.len();
    let k = k.min(n.saturating_sub(1));
    let coords: Vec<[f32; 4]> = rotations.iter().map(|q| [q.w, q.i, q.j, q.k]).collect();
    let rows: Vec<(Vec<u32>, f32)> = (0..n)
        .into_par_iter()
        .map(|i| {
            let a = coords[i];
            // Keep the k largest |dot| in a small sorted list (k ≈ 12).
            let mut best: Vec<(f32, u32)> = Vec::with_capacity(k + 1);
            for (j, b) in coords.iter().enumerate() {
                if j == i {
                    continue;
                }
                let d = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]).abs();
                if best.len() < k || d > best[best.len() - 1].0 {
                    let pos = best.partition_point(|(e, _)| *e >= d);
                    best.insert(pos, (d, j as u32));
                    best.truncate(k);
                }
            }
            let nearest = best
                .first()
                .map_or(0.0, |(d, _)| 2.0 * d.clamp(-1.0, 1.0).acos());
            (best.into_iter().map(|(_, j)| j).collect(), nearest)
        })
        .collect();
    let mut neighbours = Vec::with_capacity(n * k);
    let mut spacing = Vec::with_capacity(n);
    for (row, s) in rows {
        neighbours.extend(row);
        spacing.push(s);
    }
    (neighbours, spacing)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rotation::rotation_angle_deg;

    #[test]
    fn the_full_spiral_covers_so3_evenly() {
        // Without the view restriction, every random rotation has a grid rotation nearby:
        // 4096 samples give cells of about (6π/4096)^(1/3) rad ≈ 9.5° radius on average; the
        // spiral's largest gaps are about a third wider.
        let spec = GridSpec {
            full_count: 4096,
            min_elevation_deg: -90.0,
            max_roll_deg: 180.0,
            neighbours: 8,
        };
        let grid = RotationGrid::new(spec);
        assert_eq!(grid.len(), 4096);
        let mut rng = crate::rng::Rng::new(3);
        let mut worst = 0.0f64;
        for _ in 0..300 {
            let q = rng.unit_quaternion();
            let q = UnitQuaternion::from_quaternion(Quaternion::new(
                q[0] as f32,
                q[1] as f32,
                q[2] as f32,
                q[3] as f32,
            ));
            let best = grid
                .rotations()
                .iter()
                .map(|g| rotation_angle_deg(g, &q))
                .fold(f64::INFINITY, f64::min);
            worst = worst.max(best);
        }
        assert!(worst < 14.0, "a rotation {worst:.1}° from the grid");
        let spacing = grid.median_spacing_deg();
        assert!((5.0..12.0).contains(&spacing), "spacing {spacing}");
    }

    #[test]
    fn the_view_restriction_keeps_table_top_views_only() {
        let grid = RotationGrid::new(GridSpec::level(0));
        assert!(grid.len() > 300 && grid.len() < 4096 / 3, "{}", grid.len());
        for q in grid.rotations() {
            let (el, roll) = view_angles(q);
            assert!(el.to_degrees() >= -20.0 && roll.to_degrees().abs() <= 45.0);
        }
    }

    #[test]
    fn view_angles_of_known_rotations() {
        // Object y up → camera −y (image up), camera looking horizontally: elevation 0, roll 0.
        let flip = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI);
        let (el, roll) = view_angles(&flip);
        assert!(el.abs() < 1e-5 && roll.abs() < 1e-5, "{el} {roll}");
        // Tilting the object's top towards the camera by 30° = camera 30° above the horizon.
        let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 30f32.to_radians());
        let (el, _) = view_angles(&(tilt * flip));
        assert!((el.to_degrees() - 30.0).abs() < 1e-3, "{}", el.to_degrees());
        // Rolling the camera by 20° about its optical axis.
        let roll_q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 20f32.to_radians());
        let (_, roll) = view_angles(&(roll_q * flip));
        assert!((roll.to_degrees().abs() - 20.0).abs() < 1e-3);
    }

    #[test]
    fn neighbours_are_the_nearest_rotations() {
        let grid = RotationGrid::new(GridSpec::level(0));
        let k = grid.neighbour_count();
        assert_eq!(k, 12);
        for i in [0, grid.len() / 2, grid.len() - 1] {
            let q = grid.rotations()[i];
            let nb = grid.neighbours(i);
            let d: Vec<f64> = nb
                .iter()
                .map(|&j| rotation_angle_deg(&q, &grid.rotations()[j as usize]))
                .collect();
            assert!(d.windows(2).all(|w| w[0] <= w[1] + 1e-9), "{d:?}");
            // No other rotation is closer than the farthest kept neighbour.
            let closer = grid
                .rotations()
                .iter()
                .enumerate()
                .filter(|(j, r)| *j != i && rotation_angle_deg(&q, r) < d[k - 1] - 1e-6)
                .count();
            assert!(
                closer < k,
                "{closer} rotations closer than the {k}th neighbour"
            );
        }
    }
}
