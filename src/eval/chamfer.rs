//! Chamfer distance between point clouds, and area-weighted surface sampling of meshes.
//!
//! The Chamfer distance is the paper's (the iCaps evaluation's: chamferdist's bidirectional sum):
//! `CD(A, B) = (Σ_{a∈A} min_b ‖a − b‖² + Σ_{b∈B} min_a ‖b − a‖²) / (N_A + N_B)`, in the input
//! units squared (m² for metric points). Tables report it ×10³.
//!
//! Nearest neighbours come from a kd-tree stored implicitly in a permuted copy of the points
//! (median split, axes in turn), so 10k × 10k clouds take milliseconds, not the 10⁸ distance
//! evaluations of brute force.

use super::EvalError;
use crate::rng::Rng;
use nalgebra::Point3;

/// Ranges of at most this many points are searched linearly.
const LEAF_SIZE: usize = 8;

/// A kd-tree over a point set, stored as the points reordered so that every range `[lo, hi)`
/// is split at its middle element on axis `depth % 3`: points before it are ≤ on that axis,
/// points after it ≥.
struct KdTree {
    points: Vec<[f64; 3]>,
}

impl KdTree {
    fn new(points: &[Point3<f32>]) -> Self {
        let mut pts: Vec<[f64; 3]> = points
            .iter()
            .map(|p| [p.x as f64, p.y as f64, p.z as f64])
            .collect();
        build(&mut pts, 0);
        KdTree { points: pts }
    }

    /// The squared distance from `q` to its nearest point (∞ for an empty tree).
    fn nearest_sq(&self, q: &[f64; 3]) -> f64 {
        let mut best = f64::INFINITY;
        search(&self.points, 0, q, &mut best);
        best
    }
}

fn build(pts: &mut [[f64; 3]], depth: usize) {
    if pts.len() <= LEAF_SIZE {
        return;
    }
    let axis = depth % 3;
    let mid = pts.len() / 2;
    pts.select_nth_unstable_by(mid, |a, b| a[axis].total_cmp(&b[axis]));
    let (left, rest) = pts.split_at_mut(mid);
    build(left, depth + 1);
    build(&mut rest[1..], depth + 1);
}

fn dist_sq(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    dx * dx + dy * dy + dz * dz
}

fn search(pts: &[[f64; 3]], depth: usize, q: &[f64; 3], best: &mut f64) {
    if pts.len() <= LEAF_SIZE {
        for p in pts {
            *best = best.min(dist_sq(p, q));
        }
        return;
    }
    let axis = depth % 3;
    let mid = pts.len() / 2;
    let split = &pts[mid];
    *best = best.min(dist_sq(split, q));
    let diff = q[axis] - split[axis];
    let (near, far) = if diff < 0.0 {
        (&pts[..mid], &pts[mid + 1..])
    } else {
        (&pts[mid + 1..], &pts[..mid])
    };
    search(near, depth + 1, q, best);
    // Every point of the far side is at least |diff| away along `axis`.
    if diff * diff < *best {
        search(far, depth + 1, q, best);
    }
}

/// Sum over `from` of the squared distance to the nearest point of `tree`.
fn one_way_sum(from: &[Point3<f32>], tree: &KdTree) -> f64 {
    from.iter()
        .map(|p| tree.nearest_sq(&[p.x as f64, p.y as f64, p.z as f64]))
        .sum()
}

/// The Chamfer distance `(Σ_a min_b‖a−b‖² + Σ_b min_a‖b−a‖²)/(N_a + N_b)`, in the points'
/// units squared; computed in f64.
///
/// Two empty clouds give 0; one empty cloud against a non-empty one gives +∞ (no neighbour
/// exists), which any "lower is better" comparison treats as a failure.
pub fn chamfer_distance(a: &[Point3<f32>], b: &[Point3<f32>]) -> f64 {
    match (a.is_empty(), b.is_empty()) {
        (true, true) => return 0.0,
        (true, false) | (false, true) => return f64::INFINITY,
        (false, false) => {}
    }
    let tree_a = KdTree::new(a);
    let tree_b = KdTree::new(b);
    let sum = one_way_sum(a, &tree_b) + one_way_sum(b, &tree_a);
    sum / (a.len() + b.len()) as f64
}

/// `n` points sampled uniformly on the surface of a triangle mesh: a triangle is drawn with
/// probability proportional to its area, then a point uniformly inside it (the square-root-free
/// reflection method: `(r₁, r₂)` uniform in the unit square, reflected to `(1−r₁, 1−r₂)` when
/// `r₁ + r₂ > 1`). Same `rng` state, same points.
///
/// # Errors
/// [`EvalError::InvalidInput`] when a triangle names a vertex that does not exist, or when
/// `n > 0` and the mesh has no area (no triangles, or all degenerate).
pub fn sample_surface(
    vertices: &[Point3<f32>],
    triangles: &[[u32; 3]],
    n: usize,
    rng: &mut Rng,
) -> Result<Vec<Point3<f32>>, EvalError> {
    let mut cumulative = Vec::with_capacity(triangles.len());
    let mut total = 0.0f64;
    for (t, tri) in triangles.iter().enumerate() {
        let corner = |i: usize| {
            vertices
                .get(tri[i] as usize)
                .map(|p| p.cast::<f64>())
                .ok_or_else(|| EvalError::InvalidInput {
                    what: format!(
                        "triangle {t} names vertex {} but the mesh has {} vertices",
                        tri[i],
                        vertices.len()
                    ),
                })
        };
        let (a, b, c) = (corner(0)?, corner(1)?, corner(2)?);
        total += 0.5 * (b - a).cross(&(c - a)).norm();
        cumulative.push(total);
    }
    if n == 0 {
        return Ok(Vec::new());
    }
    if !(total > 0.0 && total.is_finite()) {
        return Err(EvalError::InvalidInput {
            what: format!(
                "cannot sample a surface with zero area ({} triangles)",
                triangles.len()
            ),
        });
    }
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let target = rng.uniform() * total;
        // First triangle whose cumulative area exceeds the target; zero-area triangles are
        // never chosen because their cumulative value equals the previous one.
        let t = cumulative
            .partition_point(|&c| c <= target)
            .min(triangles.len() - 1);
        let tri = triangles[t];
        let [a, b, c] = tri.map(|i| vertices[i as usize].coords);
        let (mut r1, mut r2) = (rng.uniform_f32(), rng.uniform_f32());
        if r1 + r2 > 1.0 {
            (r1, r2) = (1.0 - r1, 1.0 - r2);
        }
        out.push(Point3::from(a + (b - a) * r1 + (c - a) * r2));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute_force(a: &[Point3<f32>], b: &[Point3<f32>]) -> f64 {
        let one_way = |x: &[Point3<f32>], y: &[Point3<f32>]| -> f64 {
            x.iter()
                .map(|p| {
                    y.iter()
                        .map(|q| (p.cast::<f64>() - q.cast::<f64>()).norm_squared())
                        .fold(f64::INFINITY, f64::min)
                })
                .sum()
        };
        (one_way(a, b) + one_way(b, a)) / (a.len() + b.len()) as f64
    }

    fn cloud(rng: &mut Rng, n: usize, spread: f32) -> Vec<Point3<f32>> {
        (0..n)
            .map(|_| {
                Point3::new(
                    rng.range(-spread, spread),
                    rng.range(-spread, spread),
                    rng.range(-spread, spread),
                )
            })
            .collect()
    }

    #[test]
    fn two_single_points() {
        let a = [Point3::new(0.0, 0.0, 0.0)];
        let b = [Point3::new(0.3, 0.0, 0.4)];
        // Each side contributes 0.25; (0.25 + 0.25) / 2.
        assert!((chamfer_distance(&a, &b) - 0.25).abs() < 1e-7);
        assert_eq!(chamfer_distance(&a, &a), 0.0);
    }

    #[test]
    fn shifted_copy_gives_the_shift_squared() {
        // A grid with spacing 0.25 and a copy shifted by 0.0625 along x (both exact in binary):
        // every point's nearest neighbour is its own copy, so CD = 0.0625² exactly.
        let mut a = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                for k in 0..10 {
                    a.push(Point3::new(
                        i as f32 * 0.25,
                        j as f32 * 0.25,
                        k as f32 * 0.25,
                    ));
                }
            }
        }
        let b: Vec<_> = a
            .iter()
            .map(|p| Point3::new(p.x + 0.0625, p.y, p.z))
            .collect();
        assert_eq!(chamfer_distance(&a, &b), 0.0625 * 0.0625);
    }

    #[test]
    fn empty_clouds() {
        let a = [Point3::new(1.0, 2.0, 3.0)];
        assert_eq!(chamfer_distance(&[], &[]), 0.0);
        assert_eq!(chamfer_distance(&a, &[]), f64::INFINITY);
    }

    #[test]
    fn kd_tree_matches_brute_force() {
        let mut rng = Rng::new(17);
        for &(na, nb) in &[(1usize, 300usize), (7, 9), (500, 800), (1000, 13)] {
            let a = cloud(&mut rng, na, 0.2);
            let mut b = cloud(&mut rng, nb, 0.15);
            // Duplicates and coplanar points exercise ties on the split axis.
            b.extend_from_slice(&a[..na.min(5)]);
            b.extend((0..20).map(|i| Point3::new(0.01 * i as f32, 0.05, 0.05)));
            let fast = chamfer_distance(&a, &b);
            let slow = brute_force(&a, &b);
            assert!(
                (fast - slow).abs() <= 1e-12 * slow.max(1e-30),
                "{fast} vs {slow}"
            );
        }
    }

    #[test]
    fn ten_thousand_points_are_fast() {
        let mut rng = Rng::new(23);
        let a = cloud(&mut rng, 10_000, 0.1);
        let b = cloud(&mut rng, 10_000, 0.1);
        let start = std::time::Instant::now();
        let cd = chamfer_distance(&a, &b);
        let elapsed = start.elapsed();
        assert!(cd > 0.0 && cd.is_finite());
        eprintln!("chamfer 10k × 10k: {elapsed:?}");
        // Brute force is 2·10⁸ distances (≈ 0.2–1 s); the tree takes 50–120 ms under load on a
        // 2-core machine. The bound leaves room for more load.
        assert!(elapsed.as_secs_f64() < 0.5, "took {elapsed:?}");
    }

    #[test]
    fn surface_samples_are_area_weighted_and_on_the_triangles() {
        // Two triangles in the z = 0 plane: area 0.5 (x ∈ [0,1]) and area 1.5 (x ∈ [2,5]).
        let vertices = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(2.0, 0.0, 0.0),
            Point3::new(5.0, 0.0, 0.0),
            Point3::new(2.0, 1.0, 0.0),
        ];
        let triangles = vec![[0, 1, 2], [3, 4, 5]];
        let mut rng = Rng::new(5);
        let n = 40_000;
        let pts = sample_surface(&vertices, &triangles, n, &mut rng).unwrap();
        assert_eq!(pts.len(), n);
        let mut in_second = 0;
        for p in &pts {
            assert_eq!(p.z, 0.0);
            if p.x >= 2.0 {
                in_second += 1;
                // Inside triangle 2: x ≥ 2, y ≥ 0, (x − 2)/3 + y ≤ 1.
                assert!(p.y >= 0.0 && (p.x - 2.0) / 3.0 + p.y <= 1.0 + 1e-6);
            } else {
                assert!(p.x >= 0.0 && p.y >= 0.0 && p.x + p.y <= 1.0 + 1e-6);
            }
        }
        // Expected share 0.75; binomial sd √(0.75·0.25/n) ≈ 0.0022, allow 4.5σ.
        let share = in_second as f64 / n as f64;
        assert!((share - 0.75).abs() < 0.01, "{share}");
        // Uniform within a triangle: the mean of the first triangle's samples is its centroid.
        let first: Vec<_> = pts.iter().filter(|p| p.x < 2.0).collect();
        let mean_x = first.iter().map(|p| p.x as f64).sum::<f64>() / first.len() as f64;
        let mean_y = first.iter().map(|p| p.y as f64).sum::<f64>() / first.len() as f64;
        // sd of x in the triangle is √(1/18) ≈ 0.236; standard error over 10k ≈ 0.0024.
        assert!((mean_x - 1.0 / 3.0).abs() < 0.012 && (mean_y - 1.0 / 3.0).abs() < 0.012);
        // Same seed, same points.
        let again = sample_surface(&vertices, &triangles, n, &mut Rng::new(5)).unwrap();
        assert_eq!(pts, again);
    }

    #[test]
    fn surface_sampling_rejects_bad_meshes() {
        let vertices = vec![Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0)];
        let mut rng = Rng::new(1);
        let err = sample_surface(&vertices, &[[0, 1, 2]], 10, &mut rng).unwrap_err();
        assert!(err.to_string().contains("vertex 2"), "{err}");
        let err = sample_surface(&vertices, &[[0, 1, 1]], 10, &mut rng).unwrap_err();
        assert!(err.to_string().contains("zero area"), "{err}");
        assert!(
            sample_surface(&vertices, &[], 0, &mut rng)
                .unwrap()
                .is_empty()
        );
    }
}
