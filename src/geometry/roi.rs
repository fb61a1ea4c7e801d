//! The region of interest (RoI) of a (translation, size) hypothesis: the square image window
//! whose metric side is proportional to the object's size, as the paper's crop (§III-B).
//!
//! A hypothesis is the object centre's pixel `(u, v)`, its depth `z` (metres along the optical
//! axis) and its size `s` (box diagonal, metres). Its crop covers a square of metric side
//! `side_per_size · s` at depth `z`, centred on `(u, v)`, so its image window is
//! `fx·side/z × fy·side/z` pixels (the iCaps code's RoI side: `Su = 128·z0·(fu/500)·s/z`, i.e.
//! `side_per_size = 128·z0/500 = 0.896` for the paper's `z0 = 3.5 m`; `529.6·s/z` px at the NOCS
//! `fx`).
//!
//! Pixel coordinates are OpenCV's (the centre of pixel `(i, j)` is at `(i, j)`). The window's
//! corners `(u0, v0)` and `(u0 + width_px, v0 + height_px)` are in those same coordinates, as the
//! reference's RoIAlign box (`aligned=False`): crop pixel `i` of an `n`-pixel crop samples the
//! ray through `u0 + (i + 0.5)·width_px/n`.

use super::Intrinsics;
use nalgebra::{Point2, Vector3};

/// The paper's `side_per_size`: `128 · z0 / 500` with the render distance `z0 = 3.5 m`.
pub const PAPER_SIDE_PER_SIZE: f32 = 128.0 * 3.5 / 500.0;

/// An axis-aligned image window in continuous pixel coordinates (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Roi {
    /// Left edge, pixels.
    pub u0: f32,
    /// Top edge, pixels.
    pub v0: f32,
    /// Width, pixels (> 0).
    pub width_px: f32,
    /// Height, pixels (> 0).
    pub height_px: f32,
}

impl Roi {
    /// The crop window of the hypothesis centred at pixel `(u, v)`, depth `z_m` and size
    /// `size_m`, whose metric side is `side_per_size · size_m` (`width_px = fx·side/z`,
    /// `height_px = fy·side/z`).
    ///
    /// `None` when `z_m`, `size_m` or `side_per_size` is not positive and finite (no window
    /// exists for a point on or behind the camera). Allocation-free; called once per particle.
    pub fn of_hypothesis(
        k: &Intrinsics,
        u: f32,
        v: f32,
        z_m: f32,
        size_m: f32,
        side_per_size: f32,
    ) -> Option<Roi> {
        let positive = |x: f32| x > 0.0 && x.is_finite();
        if !(positive(z_m) && positive(size_m) && positive(side_per_size)) {
            return None;
        }
        let side_m = side_per_size * size_m;
        let width_px = k.fx * side_m / z_m;
        let height_px = k.fy * side_m / z_m;
        Some(Roi {
            u0: u - 0.5 * width_px,
            v0: v - 0.5 * height_px,
            width_px,
            height_px,
        })
    }

    /// The window's centre, pixels.
    pub fn centre(&self) -> Point2<f32> {
        Point2::new(
            self.u0 + 0.5 * self.width_px,
            self.v0 + 0.5 * self.height_px,
        )
    }

    /// Whether the point `(u, v)` (pixels) lies in the window (left/top edges included,
    /// right/bottom excluded).
    pub fn contains(&self, u: f32, v: f32) -> bool {
        u >= self.u0 && v >= self.v0 && u < self.u0 + self.width_px && v < self.v0 + self.height_px
    }

    /// The full-image position that pixel `(i, j)` of an `out_px × out_px` crop of this window
    /// samples: the centre of its bin, `(u0 + (i + 0.5)·width_px/out_px, v0 + (j + 0.5)·…)`.
    pub fn crop_pixel_centre(&self, i: f32, j: f32, out_px: u32) -> Point2<f32> {
        let n = out_px as f32;
        Point2::new(
            self.u0 + (i + 0.5) * self.width_px / n,
            self.v0 + (j + 0.5) * self.height_px / n,
        )
    }

    /// The intrinsics of the `out_px × out_px` crop of this window: a renderer with these
    /// intrinsics draws exactly the crop (its pixel `(i, j)` looks along the ray of
    /// [`Roi::crop_pixel_centre`]).
    ///
    /// Each axis goes through [`Intrinsics::crop`] with its own step (`width_px/out_px`,
    /// `height_px/out_px`; they differ when `fx ≠ fy`). `Intrinsics::crop` takes its window in
    /// coordinates whose origin is the image's left edge, hence the `+ 0.5`. For a window from
    /// [`Roi::of_hypothesis`] the two focal lengths come out equal (`out_px · z / side`): the
    /// crop has square pixels in metric terms, whatever the camera.
    pub fn crop_intrinsics(&self, k: &Intrinsics, out_px: u32) -> Intrinsics {
        let n = out_px as f32;
        let (step_u, step_v) = (self.width_px / n, self.height_px / n);
        let (u0, v0) = (self.u0 + 0.5, self.v0 + 0.5);
        let along_u = k.crop(u0, v0, step_u, out_px, out_px);
        let along_v = k.crop(u0, v0, step_v, out_px, out_px);
        Intrinsics {
            fx: along_u.fx,
            cx: along_u.cx,
            fy: along_v.fy,
            cy: along_v.cy,
            width: out_px,
            height: out_px,
        }
    }
}

/// The camera-frame translation of the point at pixel `(u, v)` and depth `z` (metres along the
/// optical axis): `K⁻¹ [u, v, 1]ᵀ · z`.
pub fn translation_from_uvz(k: &Intrinsics, u: f32, v: f32, z: f32) -> Vector3<f32> {
    k.backproject(u, v, z).coords
}

/// The pixel `(u, v)` and depth `z` of a camera-frame translation, as `[u, v, z]`; `None` on or
/// behind the camera plane. Inverse of [`translation_from_uvz`].
pub fn uvz_from_translation(k: &Intrinsics, t: &Vector3<f32>) -> Option<Vector3<f32>> {
    let uv = k.project(&nalgebra::Point3::from(*t))?;
    Some(Vector3::new(uv.x, uv.y, t.z))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_side_per_size_is_0_896() {
        assert!((PAPER_SIDE_PER_SIZE - 0.896).abs() < 1e-6);
    }

    #[test]
    fn box_side_is_529_6_s_over_z_at_nocs_fx() {
        let k = Intrinsics::NOCS_REAL;
        for &(s, z) in &[(0.2f32, 0.8f32), (0.35, 1.2), (0.15, 0.5)] {
            let roi = Roi::of_hypothesis(&k, 300.0, 200.0, z, s, PAPER_SIDE_PER_SIZE).unwrap();
            let expected_w = k.fx * 0.896 * s / z;
            let expected_h = k.fy * 0.896 * s / z;
            assert!((roi.width_px - expected_w).abs() < 1e-3 * expected_w);
            assert!((roi.height_px - expected_h).abs() < 1e-3 * expected_h);
            // ... which the reference quotes as 529.6·s/z (591.0125 · 0.896 = 529.547).
            assert!((roi.width_px * z / s - 529.6).abs() < 0.06);
            let c = roi.centre();
            assert!((c.x - 300.0).abs() < 1e-3 && (c.y - 200.0).abs() < 1e-3);
            assert!((roi.u0 - (300.0 - expected_w / 2.0)).abs() < 1e-3);
        }
    }

    #[test]
    fn box_has_the_metric_side_at_the_object_depth() {
        // The window's edges back-project, at depth z, to points side_per_size·s apart.
        let k = Intrinsics::NOCS_REAL;
        let (u, v, z, s) = (250.0, 310.0, 0.9, 0.3);
        let roi = Roi::of_hypothesis(&k, u, v, z, s, 1.024).unwrap();
        let left = k.backproject(roi.u0, v, z);
        let right = k.backproject(roi.u0 + roi.width_px, v, z);
        let top = k.backproject(u, roi.v0, z);
        let bottom = k.backproject(u, roi.v0 + roi.height_px, z);
        assert!(((right - left).norm() - 1.024 * s).abs() < 1e-5);
        assert!(((bottom - top).norm() - 1.024 * s).abs() < 1e-5);
    }

    #[test]
    fn invalid_hypotheses_have_no_window() {
        let k = Intrinsics::NOCS_REAL;
        assert!(Roi::of_hypothesis(&k, 0.0, 0.0, 0.0, 0.2, 0.896).is_none());
        assert!(Roi::of_hypothesis(&k, 0.0, 0.0, -1.0, 0.2, 0.896).is_none());
        assert!(Roi::of_hypothesis(&k, 0.0, 0.0, 1.0, 0.0, 0.896).is_none());
        assert!(Roi::of_hypothesis(&k, 0.0, 0.0, f32::NAN, 0.2, 0.896).is_none());
    }

    #[test]
    fn crop_intrinsics_reproduce_the_crop_sampling() {
        let k = Intrinsics::NOCS_REAL;
        let roi = Roi::of_hypothesis(&k, 410.3, 180.7, 0.75, 0.22, PAPER_SIDE_PER_SIZE).unwrap();
        let out = 64;
        let c = roi.crop_intrinsics(&k, out);
        assert_eq!((c.width, c.height), (out, out));
        // Square metric pixels: fx = fy = out · z / side.
        let f = out as f32 * 0.75 / (PAPER_SIDE_PER_SIZE * 0.22);
        assert!((c.fx - f).abs() < 1e-3 * f && (c.fy - f).abs() < 1e-3 * f);
        // A point seen at crop pixel (i, j) sits, in the full image, where that crop pixel samples.
        for &(i, j) in &[(0.0f32, 0.0f32), (31.5, 31.5), (63.0, 10.0), (5.25, 60.75)] {
            let full = roi.crop_pixel_centre(i, j, out);
            let p = k.backproject(full.x, full.y, 0.8);
            let in_crop = c.project(&p).unwrap();
            assert!((in_crop.x - i).abs() < 2e-3, "{i}: {}", in_crop.x);
            assert!((in_crop.y - j).abs() < 2e-3, "{j}: {}", in_crop.y);
        }
        // The crop centre looks at the hypothesis centre.
        let p = k.backproject(410.3, 180.7, 0.75);
        let centre = c.project(&p).unwrap();
        assert!((centre.x - 31.5).abs() < 2e-3 && (centre.y - 31.5).abs() < 2e-3);
    }

    #[test]
    fn contains_uses_half_open_edges() {
        let roi = Roi {
            u0: 10.0,
            v0: 20.0,
            width_px: 5.0,
            height_px: 4.0,
        };
        assert!(roi.contains(10.0, 20.0));
        assert!(roi.contains(14.99, 23.99));
        assert!(!roi.contains(15.0, 21.0));
        assert!(!roi.contains(12.0, 24.0));
        assert!(!roi.contains(9.99, 21.0));
    }

    #[test]
    fn uvz_translation_round_trip() {
        let k = Intrinsics::NOCS_REAL;
        for &(u, v, z) in &[
            (322.525f32, 244.11084f32, 1.0f32),
            (0.0, 479.0, 0.4),
            (630.0, 5.0, 2.7),
        ] {
            let t = translation_from_uvz(&k, u, v, z);
            let uvz = uvz_from_translation(&k, &t).unwrap();
            assert!((uvz.x - u).abs() < 1e-3 && (uvz.y - v).abs() < 1e-3);
            assert_eq!(uvz.z, z);
        }
        // The principal point lies on the optical axis.
        let t = translation_from_uvz(&k, k.cx, k.cy, 1.5);
        assert!(t.x.abs() < 1e-6 && t.y.abs() < 1e-6 && t.z == 1.5);
        let p = Vector3::new(0.1, -0.2, 1.0);
        let uvz = uvz_from_translation(&k, &p).unwrap();
        assert!((translation_from_uvz(&k, uvz.x, uvz.y, uvz.z) - p).norm() < 1e-6);
        assert!(uvz_from_translation(&k, &Vector3::new(0.0, 0.0, -1.0)).is_none());
    }
}
