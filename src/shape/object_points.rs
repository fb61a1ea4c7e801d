//! The object's points for LatentNet and the refinement (paper §III-C, eq. 6–8): the detection
//! mask eroded (to drop the mixed depth at its boundary), its pixels back-projected, and the
//! points moved into the estimated canonical frame and farthest-point sampled to the network's
//! input size.

use crate::geometry::{Intrinsics, ObjectPose};
use crate::shape::points::{backproject_masked, farthest_point_sampling};
use nalgebra::Point3;

/// A buffer or input that does not fit the call.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ObjectPointsError {
    /// `what` has `got` values where `expected` are needed (a bug in the caller).
    #[error("{what}: {got} values, expected {expected}")]
    BufferSize {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// There are no object points to sample from (the eroded mask hit no valid depth).
    #[error("no object points to sample")]
    NoPoints,
}

fn check_len(what: &'static str, got: usize, expected: usize) -> Result<(), ObjectPointsError> {
    if got == expected {
        Ok(())
    } else {
        Err(ObjectPointsError::BufferSize {
            what,
            expected,
            got,
        })
    }
}

/// Erode the mask `inside(i)` (row-major pixel index, `width × height`) by `iterations` steps of
/// the 3×3 cross (4-connectivity), pixels outside the image counting as outside, into `out`
/// (1 = kept, 0 = not); `scratch` is caller-owned and the same size. Returns the number of
/// pixels kept. Matches `scipy.ndimage.binary_erosion(mask, iterations=n)` as the reference uses
/// it (the 4-connected cross, twice, border value 0).
///
/// Allocation-free; O(pixels × iterations); called once per refinement keyframe.
///
/// # Errors
/// [`ObjectPointsError::BufferSize`] when `out` or `scratch` is not `width · height` long.
pub fn erode_mask(
    inside: impl Fn(usize) -> bool,
    width: usize,
    height: usize,
    iterations: u32,
    out: &mut [u8],
    scratch: &mut [u8],
) -> Result<usize, ObjectPointsError> {
    let pixels = width * height;
    check_len("eroded mask", out.len(), pixels)?;
    check_len("erosion scratch", scratch.len(), pixels)?;
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from(inside(i));
    }
    for _ in 0..iterations {
        scratch.copy_from_slice(out);
        for y in 0..height {
            for x in 0..width {
                let i = y * width + x;
                let keep = scratch[i] != 0
                    && x > 0
                    && x + 1 < width
                    && y > 0
                    && y + 1 < height
                    && scratch[i - 1] != 0
                    && scratch[i + 1] != 0
                    && scratch[i - width] != 0
                    && scratch[i + width] != 0;
                out[i] = u8::from(keep);
            }
        }
    }
    Ok(out.iter().filter(|&&v| v != 0).count())
}

/// Back-project the pixels of `mask` (nonzero = object, e.g. from [`erode_mask`]) with valid
/// depth into camera-frame points (metres; eq. 7: `D(u, v) K⁻¹ (u, v, 1)ᵀ`, integer pixel
/// coordinates), appending to `out`.
///
/// Writes from the start of `out` (one point per pixel) and returns the count. Allocation-free;
/// called once per keyframe.
///
/// # Errors
/// [`ObjectPointsError::BufferSize`] when `depth_mm`, `mask` or `out` is not
/// `k.width · k.height` long.
pub fn backproject_mask(
    k: &Intrinsics,
    depth_mm: &[u16],
    mask: &[u8],
    out: &mut [Point3<f32>],
) -> Result<usize, ObjectPointsError> {
    check_len("depth image", depth_mm.len(), k.pixel_count())?;
    check_len("mask", mask.len(), k.pixel_count())?;
    check_len("point buffer", out.len(), k.pixel_count())?;
    Ok(backproject_masked(k, depth_mm, |i| mask[i] != 0, out))
}

/// Up to `out.len()` object points for a per-frame refinement, without touching the rest of
/// the image: the pixels of `mask` equal to `id` inside `box_px` (widened by 4 pixels, as
/// the mask may stray past its box), taken on an even pixel grid whose step spreads about
/// `out.len()` samples over the mask, and kept only where the whole diamond of radius
/// `erosion_px` around them is in the mask (what `erosion_px` steps of [`erode_mask`] keep,
/// tested at the samples alone) and the depth is valid; back-projected to camera points (metres,
/// eq. 7). Returns the count.
///
/// Allocation-free; O(box pixels) to count the mask, then O(samples · erosion²).
pub fn sample_eroded_points(
    k: &Intrinsics,
    depth_mm: &[u16],
    mask: &[u8],
    id: u8,
    box_px: [f32; 4],
    erosion_px: u32,
    out: &mut [Point3<f32>],
) -> usize {
    let (w, h) = (k.width as usize, k.height as usize);
    if out.is_empty() || depth_mm.len() != w * h || mask.len() != w * h {
        return 0;
    }
    let pad = 4.0;
    let clamp = |v: f32, hi: usize| (v.max(0.0) as usize).min(hi);
    let (xa, ya) = (
        clamp((box_px[0] - pad).floor(), w),
        clamp((box_px[1] - pad).floor(), h),
    );
    let (xb, yb) = (
        clamp((box_px[2] + pad).ceil(), w),
        clamp((box_px[3] + pad).ceil(), h),
    );
    let inside = (ya..yb)
        .map(|y| {
            mask[y * w + xa..y * w + xb.max(xa)]
                .iter()
                .filter(|&&m| m == id)
                .count()
        })
        .sum::<usize>();
    if inside == 0 {
        return 0;
    }
    let step = ((inside as f32 / out.len() as f32).sqrt() as usize).max(1);
    let r = erosion_px as isize;
    let in_mask = |x: isize, y: isize| {
        x >= 0
            && y >= 0
            && (x as usize) < w
            && (y as usize) < h
            && mask[y as usize * w + x as usize] == id
    };
    let kept = |x: usize, y: usize| {
        let i = y * w + x;
        depth_mm[i] != 0
            && mask[i] == id
            && (-r..=r).all(|dy| {
                let reach = r - dy.abs();
                (-reach..=reach).all(|dx| in_mask(x as isize + dx, y as isize + dy))
            })
    };
    // The grid starts half a step in, so a mask narrower than a step is still sampled.
    let grid = || {
        (ya + step / 2..yb)
            .step_by(step)
            .flat_map(move |y| (xa + step / 2..xb).step_by(step).map(move |x| (x, y)))
            .filter(|&(x, y)| kept(x, y))
    };
    // The grid holds at least `out.len()` pixels of the mask; of the `m` the erosion keeps,
    // every (m / out.len())-th on average, so the samples cover the whole mask.
    let m = grid().count();
    let want = out.len().min(m);
    let mut n = 0;
    for (j, (x, y)) in grid().enumerate() {
        if (j + 1) * want / m > j * want / m {
            let d = f32::from(depth_mm[y * w + x]) * 1e-3;
            out[n] = k.backproject(x as f32, y as f32, d);
            n += 1;
        }
    }
    n
}

/// LatentNet's input (eq. 6 and 8): `n` of `points_camera`, chosen by farthest point sampling
/// (start at index 0; every point once and then repeats when there are fewer than `n`), moved
/// into the estimated canonical frame `p = Rᵀ(p_camera − t)/s`, written as rows `x, y, z` into
/// `out` (`n · 3` floats). Sampling happens in the camera frame: a similarity transform scales
/// every distance alike, so the choice is the same as in the canonical frame.
///
/// `dist2` (at least `points_camera.len()`) and `indices` (at least `n`) are caller-owned scratch.
/// Allocation-free; called once per shape round.
///
/// # Errors
/// [`ObjectPointsError::NoPoints`] for an empty cloud; [`ObjectPointsError::BufferSize`] when
/// `out` is not `n · 3` long or `dist2` is shorter than the cloud.
pub fn latentnet_input(
    points_camera: &[Point3<f32>],
    pose: &ObjectPose,
    n: usize,
    dist2: &mut [f32],
    indices: &mut [usize],
    out: &mut [f32],
) -> Result<(), ObjectPointsError> {
    if points_camera.is_empty() {
        return Err(ObjectPointsError::NoPoints);
    }
    check_len("LatentNet input", out.len(), n * 3)?;
    if dist2.len() < points_camera.len() {
        return Err(ObjectPointsError::BufferSize {
            what: "sampling scratch",
            expected: points_camera.len(),
            got: dist2.len(),
        });
    }
    if indices.len() < n {
        return Err(ObjectPointsError::BufferSize {
            what: "sampling indices",
            expected: n,
            got: indices.len(),
        });
    }
    let indices = &mut indices[..n];
    farthest_point_sampling(points_camera, dist2, indices);
    for (row, &i) in out.chunks_exact_mut(3).zip(indices.iter()) {
        let p = pose.inverse_transform_point(&points_camera[i]);
        row.copy_from_slice(&[p.x, p.y, p.z]);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn erosion_matches_the_detector_erosion_and_counts_the_border_as_outside() {
        let (w, h) = (23, 17);
        let mut rng = Rng::new(11);
        // A blob touching the left border, with holes.
        let mask: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                let inside = (x - 4.0).powi(2) / 90.0 + (y - 8.0).powi(2) / 40.0 < 1.0;
                u8::from(inside && !rng.chance(0.05))
            })
            .collect();
        let (mut out, mut scratch) = (vec![0u8; w * h], vec![0u8; w * h]);
        for iterations in 0..4 {
            let kept =
                erode_mask(|i| mask[i] != 0, w, h, iterations, &mut out, &mut scratch).unwrap();
            let mut want = mask.clone();
            crate::world::detector::erode(&mut want, w, h, iterations).unwrap();
            assert_eq!(out, want, "{iterations} iterations");
            assert_eq!(kept, want.iter().filter(|&&v| v != 0).count());
        }
        // Column 0 is set in the input, never in the eroded mask.
        assert!(mask[8 * w] != 0 && out[8 * w] == 0);
        let full = |_| true;
        assert_eq!(
            erode_mask(full, 3, 3, 1, &mut out[..9], &mut scratch[..9]),
            Ok(1)
        );
        assert!(matches!(
            erode_mask(full, 3, 3, 1, &mut out[..8], &mut scratch[..9]),
            Err(ObjectPointsError::BufferSize {
                expected: 9,
                got: 8,
                ..
            })
        ));
    }

    #[test]
    fn eroded_pixels_backproject_with_valid_depth_only() {
        let k = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 2.0,
            cy: 2.0,
            width: 5,
            height: 5,
        };
        let mut depth = vec![800u16; 25];
        depth[12] = 0; // the centre has no depth
        let mut mask = vec![0u8; 25];
        mask[12] = 1;
        mask[13] = 1;
        let mut out = vec![Point3::origin(); 25];
        assert_eq!(backproject_mask(&k, &depth, &mask, &mut out).unwrap(), 1);
        assert!((out[0] - Point3::new(0.008, 0.0, 0.8)).norm() < 1e-6);
        assert!(backproject_mask(&k, &depth[..24], &mask, &mut out).is_err());
    }

    #[test]
    fn sampled_points_are_eroded_mask_pixels_with_depth_spread_over_the_mask() {
        let (w, h) = (40usize, 30usize);
        let k = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 20.0,
            cy: 15.0,
            width: w as u32,
            height: h as u32,
        };
        let mut depth = vec![900u16; w * h];
        depth[15 * w + 20] = 0; // a hole
        let mut mask = vec![0u8; w * h];
        for y in 5..25 {
            for x in 8..32 {
                mask[y * w + x] = 3;
            }
        }
        mask[10 * w + 10] = 7; // another detection's pixel inside the box
        let (mut eroded, mut scratch) = (vec![0u8; w * h], vec![0u8; w * h]);
        erode_mask(|i| mask[i] == 3, w, h, 2, &mut eroded, &mut scratch).unwrap();
        let mut out = vec![Point3::origin(); 50];
        let n = sample_eroded_points(&k, &depth, &mask, 3, [8.0, 5.0, 32.0, 25.0], 2, &mut out);
        assert!((25..=50).contains(&n), "{n} samples");
        let (mut lo, mut hi) = ((f32::MAX, f32::MAX), (f32::MIN, f32::MIN));
        for p in &out[..n] {
            assert!((p.z - 0.9).abs() < 1e-6, "valid depth only");
            let uv = k.project(p).unwrap();
            let (x, y) = (uv.x.round() as usize, uv.y.round() as usize);
            assert_eq!(eroded[y * w + x], 1, "({x}, {y}) is not in the eroded mask");
            lo = (lo.0.min(uv.x), lo.1.min(uv.y));
            hi = (hi.0.max(uv.x), hi.1.max(uv.y));
        }
        // Spread over the eroded mask (x 10..30, y 7..23), not bunched at its top.
        assert!(
            lo.0 < 14.0 && hi.0 > 25.0 && lo.1 < 11.0 && hi.1 > 19.0,
            "{lo:?} {hi:?}"
        );
        // No pixel of the id, a wrong-sized image or no room: nothing.
        assert_eq!(
            sample_eroded_points(&k, &depth, &mask, 9, [0.0, 0.0, 40.0, 30.0], 2, &mut out),
            0
        );
        assert_eq!(
            sample_eroded_points(
                &k,
                &depth[1..],
                &mask,
                3,
                [0.0, 0.0, 40.0, 30.0],
                2,
                &mut out
            ),
            0
        );
        assert_eq!(
            sample_eroded_points(&k, &depth, &mask, 3, [0.0, 0.0, 40.0, 30.0], 2, &mut []),
            0
        );
        // A box far off the image is clamped to it, not a panic.
        let whole = sample_eroded_points(&k, &depth, &mask, 3, [-1e9, -1e9, 1e9, 1e9], 2, &mut out);
        assert!(whole >= 25, "{whole}");
    }

    #[test]
    fn latentnet_input_is_canonical_and_sampled() {
        let pose = ObjectPose::new(
            UnitQuaternion::from_euler_angles(0.4, -0.2, 1.0),
            Vector3::new(0.1, -0.05, 0.7),
            0.2,
        );
        let mut rng = Rng::new(5);
        let canonical: Vec<Point3<f32>> = (0..200)
            .map(|_| {
                Point3::new(
                    rng.range(-0.4, 0.4),
                    rng.range(-0.3, 0.3),
                    rng.range(-0.2, 0.2),
                )
            })
            .collect();
        let camera: Vec<_> = canonical.iter().map(|p| pose.transform_point(p)).collect();
        let mut dist2 = vec![0.0; camera.len()];
        let mut idx = vec![0; 64];
        let mut out = vec![0.0; 64 * 3];
        latentnet_input(&camera, &pose, 64, &mut dist2, &mut idx, &mut out).unwrap();
        let mut want = vec![0; 64];
        farthest_point_sampling(&canonical, &mut dist2, &mut want);
        assert_eq!(
            idx, want,
            "sampling in the camera frame picks the canonical choice"
        );
        for (row, &i) in out.chunks_exact(3).zip(&want) {
            let p = Point3::new(row[0], row[1], row[2]);
            assert!((p - canonical[i]).norm() < 1e-5);
        }
        // Fewer points than asked: all of them, then repeats.
        latentnet_input(&camera[..10], &pose, 64, &mut dist2, &mut idx, &mut out).unwrap();
        assert_eq!(&out[..3], &out[30..33]);
        assert_eq!(
            latentnet_input(&[], &pose, 64, &mut dist2, &mut idx, &mut out),
            Err(ObjectPointsError::NoPoints)
        );
    }
}
