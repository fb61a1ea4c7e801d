//! The observation crop: the RoI of a (u, v, z, s) hypothesis resampled to a small square and
//! normalised as the auto-encoder expects (paper §III-B, "the depth is normalised by the
//! hypothesised translation and size").
//!
//! `x = clamp((d − z)/s + 0.5, 0, 1)` on the *unmasked* depth `d` (metres), with `z` the
//! hypothesised object-centre depth and `s` the size (box diagonal, metres); holes and pixels
//! outside the image give 0, far background saturates at 1. The same function makes the
//! training inputs (`icaps datagen`) and the tracker's observations, so train and test agree.

use crate::geometry::roi::Roi;

/// Most sub-samples per output pixel and axis (area averaging of large RoIs).
pub const MAX_SUBSAMPLES: usize = 4;

/// A depth image borrowed for cropping: row-major millimetres, 0 = no data.
#[derive(Debug, Clone, Copy)]
pub struct DepthView<'a> {
    pub width: u32,
    pub height: u32,
    pub depth_mm: &'a [u16],
}

/// Largest crop side [`crop_normalised`] makes (its index tables live on the stack).
pub const MAX_CROP_PX: usize = 256;

/// The source index along one axis of each sub-sample of each output bin: sub-sample `k` of
/// bin `i` sits at `start + (i + (k + 0.5)/g)·bin − 0.5` and takes the nearest pixel (ties
/// away from zero, as `f32::round`); −1 where that pixel is outside `[0, limit)`.
fn sample_indices(start: f32, bin: f32, g: usize, out_px: usize, limit: i64, out: &mut [i32]) {
    for i in 0..out_px {
        for k in 0..g {
            let x = start + (i as f32 + (k as f32 + 0.5) / g as f32) * bin - 0.5;
            // For x > −0.5, truncating x + 0.5 is rounding x (and avoids a libm call).
            out[i * g + k] = if x > -0.5 {
                let xi = (x + 0.5) as i64;
                if xi < limit { xi as i32 } else { -1 }
            } else {
                -1
            };
        }
    }
}

/// Resample the window `roi` of `depth` to `out_px × out_px` and normalise it by the
/// hypothesis `(z_m, size_m)` into `out` (row-major, length `out_px²`).
///
/// Each output pixel averages the valid (non-zero) depths of up to
/// [`MAX_SUBSAMPLES`]² nearest-pixel sub-samples spread over its bin; a bin with no valid
/// sample is a hole (0). Allocation-free (index tables on the stack); called once per particle
/// per frame.
///
/// # Panics
/// Never; a short `out` is filled as far as it goes, and an `out_px` above [`MAX_CROP_PX`]
/// leaves `out` zero.
pub fn crop_normalised(
    depth: DepthView<'_>,
    roi: &Roi,
    z_m: f32,
    size_m: f32,
    out_px: usize,
    out: &mut [f32],
) {
    if out_px > MAX_CROP_PX {
        out.fill(0.0);
        return;
    }
    let bin_u = roi.width_px / out_px as f32;
    let bin_v = roi.height_px / out_px as f32;
    let gu = (bin_u.ceil() as usize).clamp(1, MAX_SUBSAMPLES);
    let gv = (bin_v.ceil() as usize).clamp(1, MAX_SUBSAMPLES);
    let mut xs = [0i32; MAX_CROP_PX * MAX_SUBSAMPLES];
    let mut ys = [0i32; MAX_CROP_PX * MAX_SUBSAMPLES];
    sample_indices(roi.u0, bin_u, gu, out_px, depth.width as i64, &mut xs);
    sample_indices(roi.v0, bin_v, gv, out_px, depth.height as i64, &mut ys);
    let inv_s = 1.0 / size_m.max(1e-6);
    let width = depth.width as usize;
    for (j, row_out) in out.chunks_mut(out_px).take(out_px).enumerate() {
        let rows = &ys[j * gv..(j + 1) * gv];
        for (i, o) in row_out.iter_mut().enumerate() {
            let cols = &xs[i * gu..(i + 1) * gu];
            let mut sum_mm = 0u32;
            let mut n = 0u32;
            for &y in rows {
                if y < 0 {
                    continue;
                }
                let row = &depth.depth_mm[y as usize * width..(y as usize + 1) * width];
                for &x in cols {
                    if x < 0 {
                        continue;
                    }
                    let d = row[x as usize];
                    sum_mm += d as u32;
                    n += (d > 0) as u32;
                }
            }
            *o = if n == 0 {
                0.0
            } else {
                let d_m = sum_mm as f32 / n as f32 * 1e-3;
                ((d_m - z_m) * inv_s + 0.5).clamp(0.0, 1.0)
            };
        }
    }
}

/// Normalise a rendered crop in metres (0 = nothing) in place, as [`crop_normalised`] does.
/// Allocation-free.
pub fn normalise_rendered(depth_m: &mut [f32], z_m: f32, size_m: f32) {
    let inv_s = 1.0 / size_m.max(1e-6);
    for d in depth_m {
        *d = if *d > 0.0 {
            ((*d - z_m) * inv_s + 0.5).clamp(0.0, 1.0)
        } else {
            0.0
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first implementation (per-sample `f32::round`), kept as the oracle: the training
    /// data was made with it, so the fast version must give the same bits.
    fn crop_reference(
        depth: DepthView<'_>,
        roi: &Roi,
        z_m: f32,
        size_m: f32,
        out_px: usize,
        out: &mut [f32],
    ) {
        let (w, h) = (depth.width as i64, depth.height as i64);
        let bin_u = roi.width_px / out_px as f32;
        let bin_v = roi.height_px / out_px as f32;
        let gu = (bin_u.ceil() as usize).clamp(1, MAX_SUBSAMPLES);
        let gv = (bin_v.ceil() as usize).clamp(1, MAX_SUBSAMPLES);
        let inv_s = 1.0 / size_m.max(1e-6);
        for (idx, o) in out.iter_mut().take(out_px * out_px).enumerate() {
            let (i, j) = (idx % out_px, idx / out_px);
            let (mut sum_mm, mut n) = (0u32, 0u32);
            for sv in 0..gv {
                let v = roi.v0 + (j as f32 + (sv as f32 + 0.5) / gv as f32) * bin_v - 0.5;
                let y = v.round() as i64;
                if y < 0 || y >= h {
                    continue;
                }
                for su in 0..gu {
                    let u = roi.u0 + (i as f32 + (su as f32 + 0.5) / gu as f32) * bin_u - 0.5;
                    let x = u.round() as i64;
                    if x < 0 || x >= w {
                        continue;
                    }
                    let d = depth.depth_mm[y as usize * depth.width as usize + x as usize];
                    if d > 0 {
                        sum_mm += d as u32;
                        n += 1;
                    }
                }
            }
            *o = if n == 0 {
                0.0
            } else {
                ((sum_mm as f32 / n as f32 * 1e-3 - z_m) * inv_s + 0.5).clamp(0.0, 1.0)
            };
        }
    }

    #[test]
    fn the_fast_crop_matches_the_reference_sampling_bit_for_bit() {
        let (w, h) = (120u32, 90u32);
        let mut rng = crate::rng::Rng::new(4);
        let d: Vec<u16> = (0..w * h)
            .map(|_| {
                if rng.chance(0.1) {
                    0
                } else {
                    600 + rng.below(600) as u16
                }
            })
            .collect();
        let view = DepthView {
            width: w,
            height: h,
            depth_mm: &d,
        };
        for _ in 0..200 {
            let side = rng.range(5.0, 300.0);
            let roi = Roi {
                u0: rng.range(-150.0, 130.0),
                v0: rng.range(-150.0, 100.0),
                width_px: side,
                height_px: side * rng.range(0.8, 1.2),
            };
            let px = [16usize, 32, 64][rng.below(3)];
            let (mut a, mut b) = (vec![9.0; px * px], vec![7.0; px * px]);
            crop_normalised(view, &roi, 0.9, 0.2, px, &mut a);
            crop_reference(view, &roi, 0.9, 0.2, px, &mut b);
            assert_eq!(a, b, "{roi:?} at {px} px");
        }
    }

    fn plane(w: u32, h: u32, mm: u16) -> Vec<u16> {
        vec![mm; (w * h) as usize]
    }

    #[test]
    fn a_plane_at_the_hypothesis_depth_normalises_to_one_half() {
        let d = plane(100, 80, 800);
        let view = DepthView {
            width: 100,
            height: 80,
            depth_mm: &d,
        };
        let roi = Roi {
            u0: 10.0,
            v0: 10.0,
            width_px: 40.0,
            height_px: 40.0,
        };
        let mut out = vec![9.0; 16 * 16];
        crop_normalised(view, &roi, 0.8, 0.2, 16, &mut out);
        assert!(out.iter().all(|&x| (x - 0.5).abs() < 1e-6), "{out:?}");
        // 2 cm behind the centre at size 0.2 → 0.5 + 0.1
        crop_normalised(view, &roi, 0.78, 0.2, 16, &mut out);
        assert!(out.iter().all(|&x| (x - 0.6).abs() < 1e-5));
    }

    #[test]
    fn holes_and_outside_pixels_are_zero_and_far_background_saturates() {
        let mut d = plane(50, 50, 3000);
        d[25 * 50 + 25] = 0;
        let view = DepthView {
            width: 50,
            height: 50,
            depth_mm: &d,
        };
        // Window half outside the image on the left.
        let roi = Roi {
            u0: -25.0,
            v0: 0.0,
            width_px: 50.0,
            height_px: 50.0,
        };
        let mut out = vec![9.0; 10 * 10];
        crop_normalised(view, &roi, 0.8, 0.2, 10, &mut out);
        assert_eq!(out[0], 0.0, "outside the image");
        assert_eq!(out[9], 1.0, "far background");
        // One hole among 25 sub-samples is ignored, not averaged in.
        let roi = Roi {
            u0: 20.0,
            v0: 20.0,
            width_px: 10.0,
            height_px: 10.0,
        };
        let mut one = vec![0.0; 1];
        crop_normalised(view, &roi, 2.95, 0.2, 1, &mut one);
        assert!((one[0] - 0.75).abs() < 1e-5, "{}", one[0]);
    }

    #[test]
    fn rendered_normalisation_matches_the_formula() {
        let mut d = vec![0.0, 1.0, 1.05, 5.0];
        normalise_rendered(&mut d, 1.0, 0.2);
        for (got, want) in d.iter().zip([0.0, 0.5, 0.75, 1.0]) {
            assert!((got - want).abs() < 1e-5, "{got} vs {want}");
        }
    }
}
