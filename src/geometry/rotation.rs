//! SO(3) helpers: exp/log, allocentric ↔ egocentric rotation, weighted quaternion averaging,
//! rotation and translation errors (plain and symmetry-aware).
//!
//! All functions are pure and allocation-free; the averaging uses a fixed-size 4×4 matrix.
//! Rotations act on camera-frame vectors (`camera_from_object`), quaternions are unit
//! quaternions, angles are radians unless the name says `_deg`.

use nalgebra::{Matrix3, Matrix4, Quaternion, SymmetricEigen, UnitQuaternion, Vector3, Vector4};

/// Below this rotation angle (rad) `so3_exp` uses the Taylor series of `sin(θ/2)/θ`; the
/// truncation error (θ⁴/3840) is far below f32 resolution there.
const EXP_TAYLOR_RAD: f32 = 1e-3;

/// Below this norm of a quaternion's vector part `so3_log` uses the series of `atan2(n, w)/n`.
const LOG_TAYLOR_NORM: f32 = 1e-4;

/// When the squared norm of the unnormalised shortest-arc quaternion `(1 + t̂_z, [0,0,1] × t̂)`
/// is below this, the viewing ray points straight back (within 1e-10 rad of `−z`) and the
/// rotation from the optical axis onto it has no unique axis (see [`viewing_ray_rotation`]).
const ANTIPODAL_EPS: f32 = 1e-20;

/// The cross-product matrix `[v]×`, so that `skew(v) · w = v × w`.
pub fn skew(v: &Vector3<f32>) -> Matrix3<f32> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The exponential map: the rotation by angle `|ω|` (rad) about `ω/|ω|`.
///
/// `q = [cos(θ/2), sin(θ/2)·ω/θ]`; for small θ the factor `sin(θ/2)/θ` is evaluated by its
/// series `1/2 − θ²/48`, so `ω = 0` gives the identity without a division by zero.
pub fn so3_exp(omega: &Vector3<f32>) -> UnitQuaternion<f32> {
    let theta = omega.norm();
    let half = 0.5 * theta;
    let k = if theta < EXP_TAYLOR_RAD {
        0.5 - theta * theta / 48.0
    } else {
        half.sin() / theta
    };
    let v = omega * k;
    UnitQuaternion::new_unchecked(Quaternion::new(half.cos(), v.x, v.y, v.z))
}

/// The logarithm map, inverse of [`so3_exp`]: the rotation vector `θ·axis` with `θ ∈ [0, π]`.
///
/// The quaternion is first folded to `w ≥ 0` (q and −q are the same rotation), then
/// `θ = 2·atan2(|v|, w)`, which stays accurate both near 0 (series `2/w·(1 − n²/(3w²))`) and
/// near π (where `w → 0` and an `acos(w)` form would lose all precision). At exactly π the axis
/// is the quaternion's vector part, which is then a unit vector, so the result is well defined.
pub fn so3_log(q: &UnitQuaternion<f32>) -> Vector3<f32> {
    let q = q.quaternion();
    let (w, v) = if q.w < 0.0 {
        (-q.w, -q.vector().into_owned())
    } else {
        (q.w, q.vector().into_owned())
    };
    let n = v.norm();
    let k = if n < LOG_TAYLOR_NORM {
        // w ≈ 1 here: atan2(n, w)/n = (1/w)·(1 − n²/(3w²) + …).
        2.0 / w * (1.0 - n * n / (3.0 * w * w))
    } else {
        2.0 * n.atan2(w) / n
    };
    v * k
}

/// `Rc(t)`: the rotation that takes the optical axis `[0, 0, 1]` onto the viewing ray `t/|t|`
/// of an object centred at `t` (camera frame).
///
/// This is the reference's `Rc = I + [r]× + [r]×²/(1 + t̂_z)` with `r = [0,0,1] × t̂`
/// (in the iCaps code), written as the quaternion `normalise(1 + t̂_z, r)`, the shortest-arc
/// rotation between the two unit vectors. Two degenerate inputs are handled without NaN:
/// `t = 0` gives the identity; a ray pointing straight back along `−z` gives the half turn
/// about the camera x axis, one of the infinitely many rotations taking `+z` to `−z`. Just off
/// that antipode, `1 + t̂_z` is computed as `(t̂_x² + t̂_y²)/(1 − t̂_z)`, so the result stays
/// accurate instead of cancelling to zero.
pub fn viewing_ray_rotation(t: &Vector3<f32>) -> UnitQuaternion<f32> {
    let norm = t.norm();
    if !(norm > 0.0 && norm.is_finite()) {
        return UnitQuaternion::identity();
    }
    let d = t / norm;
    // w = 1 + t̂_z, written without cancellation for rays pointing backwards:
    // 1 + z = (x² + y²)/(1 − z) on the unit sphere.
    let rho2 = d.x * d.x + d.y * d.y;
    let w = if d.z >= 0.0 {
        1.0 + d.z
    } else {
        rho2 / (1.0 - d.z)
    };
    if w * w + rho2 < ANTIPODAL_EPS {
        return UnitQuaternion::new_unchecked(Quaternion::new(0.0, 1.0, 0.0, 0.0));
    }
    UnitQuaternion::new_normalize(Quaternion::new(w, -d.y, d.x, 0.0))
}

/// The egocentric (camera-frame) rotation of an object at `t` whose allocentric rotation (its
/// rotation relative to the viewing ray, as the codebook stores it) is `r_allo`:
/// `R_ego = Rc(t) · R_allo` (the iCaps code's `add_trans_qs_numba`).
pub fn egocentric_from_allocentric(
    r_allo: &UnitQuaternion<f32>,
    t: &Vector3<f32>,
) -> UnitQuaternion<f32> {
    viewing_ray_rotation(t) * r_allo
}

/// The inverse of [`egocentric_from_allocentric`]: `R_allo = Rc(t)ᵀ · R_ego`.
pub fn allocentric_from_egocentric(
    r_ego: &UnitQuaternion<f32>,
    t: &Vector3<f32>,
) -> UnitQuaternion<f32> {
    viewing_ray_rotation(t).inverse() * r_ego
}

/// The weighted mean rotation of Markley et al. (2007): the principal eigenvector of
/// `M = Σ_i w_i q_i q_iᵀ` (4×4, symmetric).
///
/// It is invariant to the sign of each `q_i` (q and −q give the same `q qᵀ`), so no hemisphere
/// folding is needed. The result is returned with `w ≥ 0`. `None` when the slices are empty or
/// of different lengths, a weight is negative or not finite, the weights sum to zero, or a
/// quaternion is not finite. When the top eigenvalue is degenerate (e.g. two rotations 180°
/// apart with equal weights) the mean is not unique and one of the candidates is returned.
///
/// Allocation-free (fixed-size `Matrix4`, eigen-decomposition on the stack, in f64); called once
/// per frame by the filter's rotation estimate.
pub fn weighted_quaternion_mean(
    quats: &[UnitQuaternion<f32>],
    weights: &[f32],
) -> Option<UnitQuaternion<f32>> {
    if quats.is_empty() || quats.len() != weights.len() {
        return None;
    }
    let mut m = Matrix4::<f64>::zeros();
    let mut total = 0.0f64;
    for (q, &w) in quats.iter().zip(weights) {
        if !(w >= 0.0 && w.is_finite()) {
            return None;
        }
        let q = q.quaternion();
        let v = Vector4::new(q.w as f64, q.i as f64, q.j as f64, q.k as f64);
        if !v.iter().all(|c| c.is_finite()) {
            return None;
        }
        m += (v * v.transpose()) * (w as f64);
        total += w as f64;
    }
    if !(total > 0.0 && total.is_finite()) {
        return None;
    }
    let eig = SymmetricEigen::new(m / total);
    let best = eig.eigenvalues.imax();
    let e = eig.eigenvectors.column(best);
    let sign = if e[0] < 0.0 { -1.0 } else { 1.0 };
    let q = Quaternion::new(
        (sign * e[0]) as f32,
        (sign * e[1]) as f32,
        (sign * e[2]) as f32,
        (sign * e[3]) as f32,
    );
    Some(UnitQuaternion::new_normalize(q))
}

/// The geodesic angle between two rotations, in degrees, in `[0, 180]`.
///
/// Equal to the reference's `acos((tr(R₁R₂ᵀ) − 1)/2)` with the argument clipped to `[−1, 1]`,
/// but computed as `2·atan2(|v|, |w|)` of the relative quaternion `q₁⁻¹q₂` in f64, which is
/// accurate near 0° and 180° (where the acos form loses precision) and can never be NaN.
pub fn rotation_angle_deg(r1: &UnitQuaternion<f32>, r2: &UnitQuaternion<f32>) -> f64 {
    let a = quat_f64(r1);
    let b = quat_f64(r2);
    // q₁⁻¹·q₂ = conj(a)·b
    let rel = a.conjugate() * b;
    let n = rel.vector().norm();
    (2.0 * n.atan2(rel.w.abs())).to_degrees()
}

/// The rotation error of the NOCS evaluation, in degrees, in `[0, 180]`.
///
/// With `y_symmetric` (bottle, bowl, can: rotation about the object's y axis is unobservable)
/// it is the angle between the rotated y axes `R₁·ŷ` and `R₂·ŷ`, the reference's
/// `acos(ŷ₁·ŷ₂)` clipped, computed here as `atan2(|ŷ₁×ŷ₂|, ŷ₁·ŷ₂)` so it is never NaN.
/// Otherwise it is [`rotation_angle_deg`].
pub fn symmetric_rotation_error_deg(
    r1: &UnitQuaternion<f32>,
    r2: &UnitQuaternion<f32>,
    y_symmetric: bool,
) -> f64 {
    if !y_symmetric {
        return rotation_angle_deg(r1, r2);
    }
    let y = Vector3::new(0.0, 1.0, 0.0);
    let y1 = quat_f64(r1) * y;
    let y2 = quat_f64(r2) * y;
    y1.cross(&y2).norm().atan2(y1.dot(&y2)).to_degrees()
}

/// The Euclidean distance between two translations, in metres (f64).
pub fn translation_error_m(t1: &Vector3<f32>, t2: &Vector3<f32>) -> f64 {
    (t1.cast::<f64>() - t2.cast::<f64>()).norm()
}

/// A unit quaternion widened to f64 (no renormalisation, it is unit to f32 precision).
fn quat_f64(q: &UnitQuaternion<f32>) -> UnitQuaternion<f64> {
    UnitQuaternion::new_unchecked(q.quaternion().cast::<f64>())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// A rotation vector of any angle up to (just under) a half turn.
    fn rotation_vector() -> impl proptest::strategy::Strategy<Value = Vector3<f32>> {
        use proptest::prelude::*;
        (
            -1.0..1.0f32,
            -1.0..1.0f32,
            -1.0..1.0f32,
            0.0..std::f32::consts::PI - 1e-3,
        )
            .prop_map(|(x, y, z, angle)| {
                let v = Vector3::new(x, y, z);
                if v.norm() < 1e-3 {
                    Vector3::zeros()
                } else {
                    v.normalize() * angle
                }
            })
    }

    proptest::proptest! {
        /// exp and log invert each other below a half turn; the angle between two rotations is
        /// a metric (zero on itself, symmetric, the triangle inequality) and is the angle of
        /// their relative rotation.
        #[test]
        fn exp_log_and_the_rotation_angle_behave_as_the_group_does(
            a in rotation_vector(),
            b in rotation_vector(),
            c in rotation_vector(),
        ) {
            let (qa, qb, qc) = (so3_exp(&a), so3_exp(&b), so3_exp(&c));
            proptest::prop_assert!((so3_log(&qa) - a).norm() < 1e-3, "{a:?} -> {:?}", so3_log(&qa));
            proptest::prop_assert!((qa.norm() - 1.0).abs() < 1e-5);
            let (ab, ba) = (rotation_angle_deg(&qa, &qb), rotation_angle_deg(&qb, &qa));
            proptest::prop_assert!(rotation_angle_deg(&qa, &qa) < 0.05);
            proptest::prop_assert!((ab - ba).abs() < 1e-3);
            proptest::prop_assert!((0.0..=180.0 + 1e-3).contains(&ab));
            let via = rotation_angle_deg(&qa, &qc) + rotation_angle_deg(&qc, &qb);
            proptest::prop_assert!(ab <= via + 0.05, "{ab} > {via}");
            let relative = so3_log(&(qa.inverse() * qb)).norm().to_degrees() as f64;
            proptest::prop_assert!((ab - relative).abs() < 0.05, "{ab} vs {relative}");
        }

        /// Allocentric and egocentric rotations convert both ways for any centre in front of
        /// the camera.
        #[test]
        fn allocentric_and_egocentric_round_trip(
            r in rotation_vector(),
            x in -1.0..1.0f32,
            y in -1.0..1.0f32,
            z in 0.2..3.0f32,
        ) {
            let t = Vector3::new(x, y, z);
            let q = so3_exp(&r);
            let back = egocentric_from_allocentric(&allocentric_from_egocentric(&q, &t), &t);
            proptest::prop_assert!(rotation_angle_deg(&q, &back) < 0.05);
        }
    }

    fn random_rotation(rng: &mut Rng) -> UnitQuaternion<f32> {
        let [w, x, y, z] = rng.unit_quaternion();
        UnitQuaternion::new_normalize(Quaternion::new(w as f32, x as f32, y as f32, z as f32))
    }

    fn random_unit(rng: &mut Rng) -> Vector3<f32> {
        loop {
            let v = Vector3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            );
            let n = v.norm();
            if n > 0.1 && n <= 1.0 {
                return v / n;
            }
        }
    }

    #[test]
    fn skew_is_the_cross_product() {
        let v = Vector3::new(0.3, -1.2, 2.0);
        let w = Vector3::new(-0.7, 0.4, 1.1);
        assert!((skew(&v) * w - v.cross(&w)).norm() < 1e-6);
        assert!((skew(&v) + skew(&v).transpose()).norm() == 0.0);
    }

    #[test]
    fn exp_matches_axis_angle_and_log_inverts_it() {
        let mut rng = Rng::new(7);
        // Small, moderate and near-π angles (π − 1e-3 is where acos-based logs break down).
        for &angle in &[
            0.0f32,
            1e-7,
            1e-4,
            2e-3,
            0.1,
            1.0,
            2.5,
            std::f32::consts::PI - 1e-3,
            std::f32::consts::PI,
        ] {
            for _ in 0..20 {
                let axis = random_unit(&mut rng);
                let omega = axis * angle;
                let q = so3_exp(&omega);
                let reference =
                    UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle);
                assert!(
                    q.angle_to(&reference) < 2e-6,
                    "exp({omega:?}) off by {}",
                    q.angle_to(&reference)
                );
                assert!((q.norm() - 1.0).abs() < 1e-6);
                let back = so3_log(&q);
                if angle < std::f32::consts::PI - 1e-2 {
                    // Unique log: the vector itself comes back.
                    let tol = 1e-6f32.max(2e-6 * angle);
                    assert!(
                        (back - omega).norm() < tol,
                        "log(exp({omega:?})) = {back:?}"
                    );
                } else {
                    // Near π the log may return the antipodal axis; the rotation must agree.
                    assert!((back.norm() - angle).abs() < 1e-5, "{back:?} vs {angle}");
                    assert!(so3_exp(&back).angle_to(&q) < 1e-5);
                }
            }
        }
    }

    #[test]
    fn log_of_negated_quaternion_is_the_same_rotation_vector() {
        let omega = Vector3::new(0.4, -0.2, 0.9);
        let q = so3_exp(&omega);
        let neg = UnitQuaternion::new_unchecked(-q.into_inner());
        assert!((so3_log(&neg) - omega).norm() < 1e-6);
        assert!(so3_log(&UnitQuaternion::identity()).norm() == 0.0);
    }

    #[test]
    fn viewing_ray_rotation_matches_the_reference_matrix_formula() {
        let mut rng = Rng::new(11);
        for _ in 0..50 {
            let t = Vector3::new(
                rng.range(-0.5, 0.5),
                rng.range(-0.4, 0.4),
                rng.range(0.3, 2.0),
            );
            let d = t.normalize();
            let r = Vector3::new(0.0, 0.0, 1.0).cross(&d);
            let s = skew(&r);
            let rc = Matrix3::identity() + s + s * s / (1.0 + d.z);
            let q = viewing_ray_rotation(&t);
            assert!((q.to_rotation_matrix().matrix() - rc).norm() < 1e-5);
            assert!((q * Vector3::z() - d).norm() < 1e-6);
        }
    }

    #[test]
    fn viewing_ray_rotation_degenerate_inputs() {
        assert_eq!(
            viewing_ray_rotation(&Vector3::zeros()),
            UnitQuaternion::identity()
        );
        let back = viewing_ray_rotation(&Vector3::new(0.0, 0.0, -2.0));
        assert!((back * Vector3::z() - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-6);
        // Just off the antipode the shortest arc is still finite and correct.
        for t in [
            Vector3::new(1e-3, 0.0, -1.0),
            Vector3::new(-2e-6, 1e-6, -3.0),
        ] {
            let q = viewing_ray_rotation(&t);
            assert!((q * Vector3::z() - t.normalize()).norm() < 1e-6, "{t:?}");
        }
    }

    #[test]
    fn allocentric_egocentric_round_trip() {
        let mut rng = Rng::new(3);
        for _ in 0..100 {
            let r = random_rotation(&mut rng);
            let t = Vector3::new(
                rng.range(-0.6, 0.6),
                rng.range(-0.5, 0.5),
                rng.range(0.2, 3.0),
            );
            let ego = egocentric_from_allocentric(&r, &t);
            let allo = allocentric_from_egocentric(&ego, &t);
            assert!(allo.angle_to(&r) < 1e-5);
            // The difference between the two is the viewing-ray angle.
            let ray_angle = t.normalize().dot(&Vector3::z()).acos();
            assert!((ego.angle_to(&r) - ray_angle).abs() < 1e-4);
        }
    }

    #[test]
    fn rotation_at_the_principal_point_is_unchanged() {
        let r = UnitQuaternion::from_euler_angles(0.3, -0.8, 1.7);
        let t = Vector3::new(0.0, 0.0, 1.3);
        assert!(egocentric_from_allocentric(&r, &t).angle_to(&r) < 1e-7);
        assert!(allocentric_from_egocentric(&r, &t).angle_to(&r) < 1e-7);
    }

    #[test]
    fn mean_of_one_rotation_is_itself() {
        let mut rng = Rng::new(5);
        for _ in 0..20 {
            let q = random_rotation(&mut rng);
            let m = weighted_quaternion_mean(&[q], &[0.7]).unwrap();
            assert!(m.angle_to(&q) < 1e-5);
            assert!(m.quaternion().w >= 0.0);
        }
    }

    #[test]
    fn mean_is_sign_invariant() {
        let a = UnitQuaternion::from_euler_angles(0.2, 0.1, -0.3);
        let b = UnitQuaternion::from_euler_angles(0.25, 0.05, -0.2);
        let neg_b = UnitQuaternion::new_unchecked(-b.into_inner());
        let m1 = weighted_quaternion_mean(&[a, b], &[1.0, 2.0]).unwrap();
        let m2 = weighted_quaternion_mean(&[a, neg_b], &[1.0, 2.0]).unwrap();
        assert!(m1.angle_to(&m2) < 1e-6);
        // q and −q with equal weights average to q (a naive component mean would give zero).
        let m3 = weighted_quaternion_mean(
            &[a, UnitQuaternion::new_unchecked(-a.into_inner())],
            &[1.0, 1.0],
        )
        .unwrap();
        assert!(m3.angle_to(&a) < 1e-5);
    }

    #[test]
    fn mean_of_symmetric_pairs_is_the_centre() {
        let centre = UnitQuaternion::from_euler_angles(-0.4, 0.9, 0.2);
        let mut quats = Vec::new();
        let mut weights = Vec::new();
        for (axis, angle, w) in [
            (Vector3::x(), 0.3f32, 1.0f32),
            (Vector3::y(), 0.6, 0.5),
            (Vector3::new(1.0, 1.0, -1.0).normalize(), 1.0, 2.0),
        ] {
            for sign in [1.0, -1.0] {
                quats.push(centre * so3_exp(&(axis * angle * sign)));
                weights.push(w);
            }
        }
        let m = weighted_quaternion_mean(&quats, &weights).unwrap();
        assert!(m.angle_to(&centre) < 1e-5, "{}", m.angle_to(&centre));
    }

    #[test]
    fn mean_weights_pull_towards_the_heavier_rotation() {
        // Two rotations about one axis: the Markley mean of 0 and θ with weights (1−a, a) lies
        // at the angle φ with tan(φ) = a·sin θ / ((1−a) + a·cos θ) in half-angle space:
        // the principal eigenvector of the 2×2 problem in the (cos, sin) plane of θ/2.
        let theta = 0.8f32;
        let a = 0.75f32;
        let q0 = UnitQuaternion::identity();
        let q1 = so3_exp(&(Vector3::z() * theta));
        let m = weighted_quaternion_mean(&[q0, q1], &[1.0 - a, a]).unwrap();
        // 2×2 matrix [[1−a + a c², a c s], [a c s, a s²]] with c, s = cos, sin(θ/2).
        let (c, s) = ((theta / 2.0).cos() as f64, (theta / 2.0).sin() as f64);
        let a = a as f64;
        let (m00, m01, m11) = (1.0 - a + a * c * c, a * c * s, a * s * s);
        let half = 0.5 * (2.0 * m01).atan2(m00 - m11);
        let expected = so3_exp(&(Vector3::z() * (2.0 * half) as f32));
        assert!(m.angle_to(&expected) < 1e-5);
        assert!(m.angle_to(&q1) < m.angle_to(&q0));
    }

    #[test]
    fn mean_rejects_bad_input() {
        let q = UnitQuaternion::identity();
        assert!(weighted_quaternion_mean(&[], &[]).is_none());
        assert!(weighted_quaternion_mean(&[q], &[]).is_none());
        assert!(weighted_quaternion_mean(&[q], &[0.0]).is_none());
        assert!(weighted_quaternion_mean(&[q], &[-1.0]).is_none());
        assert!(weighted_quaternion_mean(&[q], &[f32::NAN]).is_none());
    }

    #[test]
    fn rotation_angle_is_geodesic_and_accurate_at_the_ends() {
        let r = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        for &deg in &[0.0f64, 1e-3, 0.5, 7.0, 90.0, 179.0, 179.999, 180.0] {
            let d = so3_exp(&(Vector3::new(0.6, -0.8, 0.0) * (deg.to_radians() as f32)));
            let err = rotation_angle_deg(&r, &(r * d));
            assert!((err - deg).abs() < 1e-4, "{deg}° came out as {err}°");
            assert!((rotation_angle_deg(&(r * d), &r) - err).abs() < 1e-9);
        }
        assert_eq!(rotation_angle_deg(&r, &r), 0.0);
    }

    #[test]
    fn symmetric_error_ignores_rotation_about_y() {
        let r = UnitQuaternion::from_euler_angles(0.4, -0.3, 1.2);
        let about_y = so3_exp(&(Vector3::y() * 2.2));
        assert!(symmetric_rotation_error_deg(&r, &(r * about_y), true) < 1e-4);
        assert!(
            (symmetric_rotation_error_deg(&r, &(r * about_y), false) - 2.2f64.to_degrees()).abs()
                < 1e-3
        );
        // A tilt of the y axis by 20° is seen in full, with or without symmetry.
        let tilt = so3_exp(&(Vector3::x() * 20f32.to_radians()));
        let tilted = r * about_y * tilt;
        assert!((symmetric_rotation_error_deg(&r, &tilted, true) - 20.0).abs() < 1e-4);
        // Flipping y over is the full 180°.
        let flip = so3_exp(&(Vector3::z() * std::f32::consts::PI));
        assert!((symmetric_rotation_error_deg(&r, &(r * flip), true) - 180.0).abs() < 1e-3);
    }

    #[test]
    fn translation_error_is_euclidean() {
        let a = Vector3::new(0.25, -0.5, 1.0);
        let b = Vector3::new(0.25 + 0.03, -0.5 + 0.04, 1.0);
        assert!((translation_error_m(&a, &b) - 0.05).abs() < 1e-7);
        assert_eq!(translation_error_m(&a, &a), 0.0);
    }
}
