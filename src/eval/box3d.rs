//! 3D box overlap: the exact IoU of two oriented boxes, and the legacy NOCS "IoU" that the
//! paper's tables use (the NOCS-REAL275 evaluation that the iCaps code inherits).
//!
//! Boxes are in the camera frame, metres, f64. A box is the object's tight box: centred on the
//! object origin (NOCS convention), sides `extents` along the object's axes, placed by the
//! object pose (`p_camera = R · p_box + t`).
//!
//! * [`true_iou`] is the volume IoU: the intersection is computed exactly by clipping one box's
//!   polyhedron against the six half-spaces of the other (Sutherland–Hodgman on every face, plus
//!   the cap polygon that closes each cut), and its volume by the divergence theorem.
//! * [`legacy_iou`] reproduces `compute_3d_iou_new` of the NOCS evaluation as iCaps calls it:
//!   the 8 transformed corners form a 3×8 array and `np.amax/amin(axis=0)` is taken over the
//!   *coordinates* of each corner (NOCS_CVPR2019 issue #47), so the "box" has 8 per-corner extents
//!   `max(x, y, z) − min(x, y, z)` and the "IoU" is a product over those 8 numbers. It is neither
//!   rotation- nor translation-invariant and says little about the overlap; it is here only to
//!   compare with published numbers.
//!
//! For y-symmetric categories both take the maximum over [`SYMMETRY_STEPS`] rotations by
//! `2πk/20` about a box's own y axis, as NOCS does. Which box is turned follows each variant's
//! source: the legacy function turns its first argument (`RT_1`, the ground truth in iCaps'
//! call `compute_3d_iou_new(T_gt, T_est, …)`); the true IoU turns the estimate.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// Number of rotations about y tried for symmetric categories (NOCS: `n = 20`).
pub const SYMMETRY_STEPS: usize = 20;

/// Relative tolerance (of the larger box's largest side) for a vertex to count as lying on a
/// clipping plane. Far above f64 rounding of metre-scale coordinates, far below any volume that
/// matters.
const PLANE_EPS_REL: f64 = 1e-10;

/// An oriented box in the camera frame: `p_camera = rotation · p_box + centre`, with
/// `p_box ∈ [−e/2, e/2]` per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientedBox {
    /// Box centre, metres.
    pub centre: Vector3<f64>,
    /// `camera_from_box` rotation (orthonormal, det +1).
    pub rotation: Matrix3<f64>,
    /// Full side lengths along the box's x, y, z axes, metres (≥ 0).
    pub extents: Vector3<f64>,
}

impl OrientedBox {
    /// The box of an object with rotation `rotation`, centre `centre_m` and side lengths
    /// `extents_m` (metres, object axes).
    pub fn new(
        rotation: &UnitQuaternion<f32>,
        centre_m: &Vector3<f32>,
        extents_m: &[f32; 3],
    ) -> Self {
        let q = UnitQuaternion::new_normalize(rotation.quaternion().cast::<f64>());
        OrientedBox {
            centre: centre_m.cast::<f64>(),
            rotation: *q.to_rotation_matrix().matrix(),
            extents: Vector3::new(
                extents_m[0] as f64,
                extents_m[1] as f64,
                extents_m[2] as f64,
            ),
        }
    }

    /// Volume, cubic metres.
    pub fn volume(&self) -> f64 {
        self.extents.x * self.extents.y * self.extents.z
    }

    /// The same box turned by `angle_rad` about its own y axis (`R · R_y(angle)`, NOCS'
    /// `RT @ y_rotation_matrix(θ)`).
    pub fn rotated_about_own_y(&self, angle_rad: f64) -> Self {
        let (s, c) = angle_rad.sin_cos();
        let ry = Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c);
        OrientedBox {
            rotation: self.rotation * ry,
            ..*self
        }
    }

    /// The 8 corners in the camera frame, in the order of NOCS' `get_3d_bbox`: `(+,+,+)`,
    /// `(+,+,−)`, `(−,+,+)`, `(−,+,−)`, then the same with `−y` (corner `i` takes the sign of z
    /// from bit 0, of x from bit 1, of y from bit 2; bit set = minus). The legacy IoU pairs
    /// corners by index; any order used for both boxes gives the same value.
    pub fn corners(&self) -> [Vector3<f64>; 8] {
        let h = self.extents * 0.5;
        std::array::from_fn(|i| {
            let sign = |bit: usize| if (i >> bit) & 1 == 1 { -1.0 } else { 1.0 };
            let local = Vector3::new(sign(1) * h.x, sign(2) * h.y, sign(0) * h.z);
            self.rotation * local + self.centre
        })
    }

    /// The 6 faces as corner loops, counter-clockwise seen from outside.
    fn faces(&self) -> Vec<Vec<Vector3<f64>>> {
        let h = self.extents * 0.5;
        let mut faces = Vec::with_capacity(6);
        for k in 0..3 {
            // (k, a, b) is a cyclic, right-handed permutation of the axes, so the loop
            // (−,−), (+,−), (+,+), (−,+) in the (a, b) plane turns counter-clockwise about +k.
            let (a, b) = ((k + 1) % 3, (k + 2) % 3);
            for side in [1.0, -1.0] {
                let mut loop_ = Vec::with_capacity(4);
                for (sa, sb) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                    let mut local = Vector3::zeros();
                    local[k] = side * h[k];
                    local[a] = sa * h[a];
                    local[b] = sb * h[b];
                    loop_.push(self.rotation * local + self.centre);
                }
                if side < 0.0 {
                    loop_.reverse();
                }
                faces.push(loop_);
            }
        }
        faces
    }

    /// The 6 half-spaces `n·x ≤ d` whose intersection is the box (`n` outward, unit).
    fn half_spaces(&self) -> [(Vector3<f64>, f64); 6] {
        std::array::from_fn(|i| {
            let k = i / 2;
            let side = if i % 2 == 0 { 1.0 } else { -1.0 };
            let n: Vector3<f64> = self.rotation.column(k) * side;
            (n, n.dot(&self.centre) + 0.5 * self.extents[k])
        })
    }
}

/// The volume of the intersection of two oriented boxes, cubic metres (exact up to rounding).
pub fn intersection_volume(a: &OrientedBox, b: &OrientedBox) -> f64 {
    let scale = a.extents.max().max(b.extents.max());
    if !(scale > 0.0 && scale.is_finite()) {
        return 0.0;
    }
    let eps = PLANE_EPS_REL * scale;
    let mut faces = a.faces();
    for (n, d) in b.half_spaces() {
        faces = clip(faces, &n, d, eps);
        if faces.is_empty() {
            return 0.0;
        }
    }
    polyhedron_volume(&faces).max(0.0)
}

/// The volume IoU of two oriented boxes, in `[0, 1]`; 0 when both are empty.
///
/// With `y_symmetric`, the maximum over [`SYMMETRY_STEPS`] rotations of `estimate` about its own
/// y axis by `2πk/20`. The IoU is symmetric in its arguments otherwise.
pub fn true_iou(ground_truth: &OrientedBox, estimate: &OrientedBox, y_symmetric: bool) -> f64 {
    let once = |e: &OrientedBox| {
        let inter = intersection_volume(ground_truth, e);
        let union = ground_truth.volume() + e.volume() - inter;
        if union > 0.0 {
            (inter / union).clamp(0.0, 1.0)
        } else {
            0.0
        }
    };
    if !y_symmetric {
        return once(estimate);
    }
    (0..SYMMETRY_STEPS)
        .map(|k| once(&estimate.rotated_about_own_y(symmetry_angle(k))))
        .fold(0.0, f64::max)
}

/// The legacy NOCS "IoU" of `compute_3d_iou_new(RT_1, RT_2, cube_1, cube_2)`, bug included (see
/// the module docs). `box_1` plays `RT_1`: with `y_symmetric` it is the one turned about its own
/// y axis, and the maximum over the [`SYMMETRY_STEPS`] turns is returned. iCaps passes the
/// ground truth as `RT_1` and the *ground-truth* extents for both boxes.
///
/// Where the reference divides 0 by 0 (NaN, which fails every threshold) this returns 0. The
/// value is unit-free: scaling every coordinate (the reference works in mm) does not change it.
pub fn legacy_iou(box_1: &OrientedBox, box_2: &OrientedBox, y_symmetric: bool) -> f64 {
    if !y_symmetric {
        return legacy_once(box_1, box_2);
    }
    (0..SYMMETRY_STEPS)
        .map(|k| legacy_once(&box_1.rotated_about_own_y(symmetry_angle(k)), box_2))
        .fold(0.0, f64::max)
}

/// `asymmetric_3d_iou` of the NOCS code: per-corner coordinate max/min (`axis=0` of a 3×8
/// array), intersection = product over the 8 overlaps if none is negative.
fn legacy_once(box_1: &OrientedBox, box_2: &OrientedBox) -> f64 {
    let span = |c: &Vector3<f64>| (c.max(), c.min());
    let c1 = box_1.corners();
    let c2 = box_2.corners();
    let mut inter = 1.0;
    let mut prod_1 = 1.0;
    let mut prod_2 = 1.0;
    let mut negative = false;
    for (p, q) in c1.iter().zip(&c2) {
        let (max_1, min_1) = span(p);
        let (max_2, min_2) = span(q);
        let overlap = max_1.min(max_2) - min_1.max(min_2);
        negative |= overlap < 0.0;
        inter *= overlap;
        prod_1 *= max_1 - min_1;
        prod_2 *= max_2 - min_2;
    }
    if negative {
        inter = 0.0;
    }
    let union = prod_1 + prod_2 - inter;
    if union > 0.0 && union.is_finite() {
        inter / union
    } else {
        0.0
    }
}

/// The k-th symmetry angle `2πk/20`, radians.
fn symmetry_angle(k: usize) -> f64 {
    std::f64::consts::TAU * k as f64 / SYMMETRY_STEPS as f64
}

/// Clip a closed convex polyhedron (faces as CCW-outside loops) to the half-space `n·x ≤ d`.
///
/// Sutherland–Hodgman on each face keeps the inside part; the points on the plane (vertices
/// within `eps` of it and edge crossings) form the cap polygon that closes the cut. If no vertex
/// is outside the polyhedron is returned as is (a face lying in the plane is kept once, not
/// doubled by a cap); if none is strictly inside the result is empty.
fn clip(
    faces: Vec<Vec<Vector3<f64>>>,
    n: &Vector3<f64>,
    d: f64,
    eps: f64,
) -> Vec<Vec<Vector3<f64>>> {
    let dist = |p: &Vector3<f64>| n.dot(p) - d;
    let all = || faces.iter().flatten();
    if !all().any(|p| dist(p) > eps) {
        return faces;
    }
    if !all().any(|p| dist(p) < -eps) {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(faces.len() + 1);
    let mut cap: Vec<Vector3<f64>> = Vec::new();
    for face in &faces {
        let mut kept = Vec::with_capacity(face.len() + 1);
        for (i, p) in face.iter().enumerate() {
            let q = &face[(i + 1) % face.len()];
            let (dp, dq) = (dist(p), dist(q));
            if dp <= eps {
                kept.push(*p);
                if dp >= -eps {
                    cap.push(*p);
                }
            }
            if (dp < -eps && dq > eps) || (dp > eps && dq < -eps) {
                let x = p + (q - p) * (dp / (dp - dq));
                kept.push(x);
                cap.push(x);
            }
        }
        if kept.len() >= 3 {
            out.push(kept);
        }
    }
    if let Some(cap) = cap_polygon(cap, n, eps) {
        out.push(cap);
    }
    out
}

/// Order the points of a planar convex cut counter-clockwise about its outward normal `n`,
/// dropping duplicates; `None` if fewer than 3 distinct points remain.
fn cap_polygon(points: Vec<Vector3<f64>>, n: &Vector3<f64>, eps: f64) -> Option<Vec<Vector3<f64>>> {
    let mut unique: Vec<Vector3<f64>> = Vec::with_capacity(points.len());
    for p in points {
        if unique.iter().all(|u| (u - p).norm() > eps) {
            unique.push(p);
        }
    }
    if unique.len() < 3 {
        return None;
    }
    let centroid = unique.iter().sum::<Vector3<f64>>() / unique.len() as f64;
    // e1 ⟂ n, e2 = n × e1, so (e1, e2, n) is right-handed and increasing atan2 is CCW about n.
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = n.cross(&helper).normalize();
    let e2 = n.cross(&e1);
    let angle = |p: &Vector3<f64>| {
        let r = p - centroid;
        r.dot(&e2).atan2(r.dot(&e1))
    };
    unique.sort_by(|a, b| angle(a).total_cmp(&angle(b)));
    Some(unique)
}

/// Volume of a closed polyhedron with CCW-outside faces: `Σ (a−r)·((b−r)×(c−r))/6` over a fan
/// triangulation of every face (divergence theorem), relative to a vertex `r` for precision.
fn polyhedron_volume(faces: &[Vec<Vector3<f64>>]) -> f64 {
    let Some(r) = faces.first().and_then(|f| f.first()).copied() else {
        return 0.0;
    };
    let mut six_v = 0.0;
    for face in faces {
        let a = face[0] - r;
        for w in face[1..].windows(2) {
            six_v += a.dot(&(w[0] - r).cross(&(w[1] - r)));
        }
    }
    six_v / 6.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use nalgebra::Quaternion;

    fn axis_box(centre: [f64; 3], extents: [f64; 3]) -> OrientedBox {
        OrientedBox {
            centre: Vector3::from(centre),
            rotation: Matrix3::identity(),
            extents: Vector3::from(extents),
        }
    }

    fn rotated(b: &OrientedBox, axis: Vector3<f64>, angle: f64) -> OrientedBox {
        let r = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle);
        OrientedBox {
            rotation: r.matrix() * b.rotation,
            ..*b
        }
    }

    #[test]
    fn corners_follow_the_nocs_order() {
        let b = axis_box([0.0, 0.0, 0.0], [2.0, 4.0, 6.0]);
        let c = b.corners();
        let expected = [
            [1.0, 2.0, 3.0],
            [1.0, 2.0, -3.0],
            [-1.0, 2.0, 3.0],
            [-1.0, 2.0, -3.0],
            [1.0, -2.0, 3.0],
            [1.0, -2.0, -3.0],
            [-1.0, -2.0, 3.0],
            [-1.0, -2.0, -3.0],
        ];
        for (got, want) in c.iter().zip(expected) {
            assert_eq!(*got, Vector3::from(want));
        }
    }

    #[test]
    fn a_box_alone_has_its_volume() {
        let b = rotated(
            &axis_box([0.1, -0.2, 0.9], [0.3, 0.2, 0.5]),
            Vector3::new(1.0, 2.0, -0.5),
            0.7,
        );
        assert!((intersection_volume(&b, &b) - 0.03).abs() < 1e-15);
        assert!((polyhedron_volume(&b.faces()) - 0.03).abs() < 1e-15);
    }

    #[test]
    fn identical_boxes_have_iou_one() {
        let b = rotated(
            &axis_box([0.0, 0.1, 1.2], [0.1, 0.25, 0.17]),
            Vector3::new(0.3, -1.0, 0.2),
            2.1,
        );
        assert!((true_iou(&b, &b, false) - 1.0).abs() < 1e-12);
        assert!((true_iou(&b, &b, true) - 1.0).abs() < 1e-12);
        assert!((legacy_iou(&b, &b, false) - 1.0).abs() < 1e-12);
        assert!((legacy_iou(&b, &b, true) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn half_width_shift_gives_one_third() {
        // Intersection 1/2 of each, union 3/2: IoU = 1/3, for any common orientation.
        let a = axis_box([0.0, 0.0, 2.0], [1.0, 1.0, 1.0]);
        let b = axis_box([0.5, 0.0, 2.0], [1.0, 1.0, 1.0]);
        assert!((true_iou(&a, &b, false) - 1.0 / 3.0).abs() < 1e-12);
        let axis = Vector3::new(0.2, 0.9, -0.4);
        let ra = rotated(&a, axis, 1.1);
        let shift = ra.rotation.column(0) * 0.5;
        let rb = OrientedBox {
            centre: ra.centre + shift,
            ..ra
        };
        assert!((true_iou(&ra, &rb, false) - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn disjoint_and_touching_boxes_have_iou_zero() {
        let a = axis_box([0.0, 0.0, 1.0], [0.2, 0.2, 0.2]);
        let far = axis_box([0.5, 0.0, 1.0], [0.2, 0.2, 0.2]);
        let touching = axis_box([0.2, 0.0, 1.0], [0.2, 0.2, 0.2]);
        assert_eq!(true_iou(&a, &far, false), 0.0);
        assert!(true_iou(&a, &touching, false).abs() < 1e-9);
        // Separated only along a diagonal: the bounding slabs overlap on every axis of `a`.
        let diag = rotated(
            &axis_box([0.19, 0.19, 1.0], [0.2, 0.2, 0.2]),
            Vector3::z(),
            std::f64::consts::FRAC_PI_4,
        );
        assert_eq!(true_iou(&a, &diag, false), 0.0);
    }

    #[test]
    fn cube_turned_45_degrees_about_y_gives_the_octagonal_prism() {
        // The intersection is a regular octagonal prism of height 1 whose octagon has inradius
        // 1/2: area 8·(1/2)²·tan(π/8) = 2(√2 − 1). IoU = 2(√2−1) / (2 − 2(√2−1)) = 1/√2.
        let a = axis_box([0.0, 0.0, 1.5], [1.0, 1.0, 1.0]);
        let b = a.rotated_about_own_y(std::f64::consts::FRAC_PI_4);
        let octagon = 2.0 * (2f64.sqrt() - 1.0);
        assert!((intersection_volume(&a, &b) - octagon).abs() < 1e-12);
        assert!((true_iou(&a, &b, false) - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
    }

    #[test]
    fn box_inside_a_bigger_box_gives_the_volume_ratio() {
        let big = rotated(
            &axis_box([0.0, 0.0, 3.0], [2.0, 3.0, 4.0]),
            Vector3::new(1.0, 1.0, 0.0),
            0.4,
        );
        // A unit cube at the centre, turned: its half diagonal √3/2 < 1 keeps it inside.
        let small = rotated(
            &axis_box([0.0, 0.0, 3.0], [1.0, 1.0, 1.0]),
            Vector3::new(-0.3, 0.5, 1.0),
            1.3,
        );
        assert!((intersection_volume(&big, &small) - 1.0).abs() < 1e-12);
        assert!((true_iou(&big, &small, false) - 1.0 / 24.0).abs() < 1e-12);
        assert!((true_iou(&small, &big, false) - 1.0 / 24.0).abs() < 1e-12);
    }

    #[test]
    fn intersection_matches_monte_carlo_on_random_boxes() {
        // Independent check of the clipper: the fraction of uniform samples of `a` inside `b`.
        let mut rng = Rng::new(41);
        for _ in 0..5 {
            let quat = |rng: &mut Rng| {
                let [w, x, y, z] = rng.unit_quaternion();
                UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z))
            };
            let make = |rng: &mut Rng, q: UnitQuaternion<f64>| OrientedBox {
                centre: Vector3::new(
                    rng.range_f64(-0.05, 0.05),
                    rng.range_f64(-0.05, 0.05),
                    1.0 + rng.range_f64(-0.05, 0.05),
                ),
                rotation: *q.to_rotation_matrix().matrix(),
                extents: Vector3::new(
                    rng.range_f64(0.1, 0.3),
                    rng.range_f64(0.1, 0.3),
                    rng.range_f64(0.1, 0.3),
                ),
            };
            let qa = quat(&mut rng);
            let qb = quat(&mut rng);
            let a = make(&mut rng, qa);
            let b = make(&mut rng, qb);
            let n = 200_000;
            let mut inside = 0usize;
            for _ in 0..n {
                let local = Vector3::new(
                    rng.range_f64(-0.5, 0.5) * a.extents.x,
                    rng.range_f64(-0.5, 0.5) * a.extents.y,
                    rng.range_f64(-0.5, 0.5) * a.extents.z,
                );
                let p = a.rotation * local + a.centre;
                if b.half_spaces().iter().all(|(nrm, d)| nrm.dot(&p) <= *d) {
                    inside += 1;
                }
            }
            let frac = inside as f64 / n as f64;
            let exact = intersection_volume(&a, &b) / a.volume();
            // Binomial standard error ≤ 0.5/√n ≈ 0.0011; allow 4.5σ.
            assert!((frac - exact).abs() < 0.005, "mc {frac} vs exact {exact}");
            let sym = intersection_volume(&b, &a) / a.volume();
            assert!((sym - exact).abs() < 1e-9, "{sym} vs {exact}");
        }
    }

    #[test]
    fn symmetric_true_iou_searches_turns_of_the_estimate() {
        // The search turns the estimate by 18°·k; k = 18 (324° = −36°) undoes the 36° turn.
        let gt = axis_box([0.0, 0.0, 1.0], [0.1, 0.3, 0.1]);
        let est = gt.rotated_about_own_y(36f64.to_radians());
        assert!(true_iou(&gt, &est, false) < 0.9);
        assert!((true_iou(&gt, &est, true) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn legacy_iou_reproduces_the_per_corner_bug() {
        // GT: axis-aligned box (0.2, 0.1, 0.4) at (0, 0, 1); estimate shifted by +0.05 in z.
        // Every corner's max coordinate is its z (1 ± 0.2), its min is min(±0.1, ±0.05), so the
        // 8 per-corner widths are 1.2 − {0.05, −0.05, −0.1, −0.1} and 0.8 − the same. The shift
        // raises each max by 0.05 and leaves each min, so overlap_i = w_i and the estimate's
        // widths are w_i + 0.05: legacy = Π w_i / Π (w_i + 0.05).
        let gt = axis_box([0.0, 0.0, 1.0], [0.2, 0.1, 0.4]);
        let est = axis_box([0.0, 0.0, 1.05], [0.2, 0.1, 0.4]);
        let widths = [1.15, 1.25, 1.3, 1.3, 0.75, 0.85, 0.9, 0.9];
        let expected: f64 = widths.iter().map(|w| w / (w + 0.05)).product();
        assert!((legacy_iou(&gt, &est, false) - expected).abs() < 1e-12);
        // The true IoU of the same pair is 0.35/0.45.
        assert!((true_iou(&gt, &est, false) - 0.35 / 0.45).abs() < 1e-12);
        // Unit-free, as the reference's millimetres require.
        let mm = |b: &OrientedBox| OrientedBox {
            centre: b.centre * 1000.0,
            extents: b.extents * 1000.0,
            ..*b
        };
        assert!((legacy_iou(&mm(&gt), &mm(&est), false) - expected).abs() < 1e-12);
    }

    #[test]
    fn legacy_iou_is_zero_only_when_a_corner_overlap_is_negative() {
        let gt = axis_box([0.0, 0.0, 1.0], [0.2, 0.1, 0.4]);
        // 1 m behind the ground truth: disjoint, yet every per-corner max moves up by 1 and
        // every min stays, so the bug still reports Π w_i / Π (w_i + 1) (widths as above).
        let behind = axis_box([0.0, 0.0, 2.0], [0.2, 0.1, 0.4]);
        assert_eq!(true_iou(&gt, &behind, false), 0.0);
        let widths = [1.15, 1.25, 1.3, 1.3, 0.75, 0.85, 0.9, 0.9];
        let expected: f64 = widths.iter().map(|w| w / (w + 1.0)).product();
        assert!(expected > 0.004);
        assert!((legacy_iou(&gt, &behind, false) - expected).abs() < 1e-12);
        // Every coordinate of every corner beyond the ground truth's largest: overlaps < 0.
        let beyond = axis_box([2.0, 2.0, 2.0], [0.2, 0.1, 0.4]);
        assert_eq!(legacy_iou(&gt, &beyond, false), 0.0);
        // A box at the camera origin has zero per-corner width at (+,+,+): 0/0 → 0, not NaN.
        let origin = axis_box([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]);
        assert_eq!(legacy_iou(&origin, &origin, false), 0.0);
    }

    #[test]
    fn legacy_symmetric_turns_its_first_box() {
        // Turning box 1 by 18° about its own y and passing it as box 1 is undone by the search.
        let gt = rotated(
            &axis_box([0.05, -0.02, 0.9], [0.12, 0.2, 0.12]),
            Vector3::new(0.3, 0.2, 1.0),
            0.5,
        );
        let est = gt.rotated_about_own_y(-18f64.to_radians());
        assert!(legacy_iou(&gt, &est, false) < 0.999);
        assert!((legacy_iou(&gt, &est, true) - 1.0).abs() < 1e-12);
    }
}
