//! What a person wants to see on a frame: depth, masks, detections, and projected 3D boxes.

use super::canvas::{Canvas, Rgb};
use super::colormap::{auto_range, depth_to_rgb, id_colour};
use crate::dataset::annotation::MASK_BACKGROUND;
use crate::frame::FrameDetection;
use crate::geometry::Intrinsics;
use nalgebra::{Point3, UnitQuaternion, Vector3};

/// Colour of ground-truth boxes.
pub const GT_COLOUR: Rgb = [40, 230, 60];
/// Colour of predicted boxes.
pub const PRED_COLOUR: Rgb = [255, 60, 40];

/// A canvas with the depth colour-mapped (near = red, far = blue, holes black) and shaded by
/// the surface normal (light from the camera's upper left), so shapes stand out from a table
/// at nearly the same depth.
pub fn depth_canvas(width: u32, height: u32, depth_mm: &[u16]) -> Canvas {
    let (lo, hi) = auto_range(depth_mm);
    let mut pixels = depth_to_rgb(depth_mm, lo, hi);
    let (w, h) = (width as usize, height as usize);
    let light = Vector3::new(-0.4f32, -0.5, -0.77).normalize();
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let i = y * w + x;
            let d = |j: usize| depth_mm[j] as f32;
            if [i, i - 1, i + 1, i - w, i + w]
                .iter()
                .any(|&j| depth_mm[j] == 0)
            {
                continue;
            }
            // Normal from depth gradients in millimetres per pixel, scaled by the depth so the
            // shading does not fade with distance (a pixel spans ~depth/f mm).
            let scale = 600.0 / d(i);
            let n = Vector3::new(
                (d(i + 1) - d(i - 1)) * 0.5 * scale,
                (d(i + w) - d(i - w)) * 0.5 * scale,
                -1.0,
            )
            .normalize();
            let shade = 0.35 + 0.65 * n.dot(&light).max(0.0);
            pixels[i] = pixels[i].map(|c| (c as f32 * shade).round() as u8);
        }
    }
    Canvas {
        width,
        height,
        pixels,
    }
}

/// Tint the pixels of each id in `mask` with its colour and outline its border.
pub fn draw_mask(canvas: &mut Canvas, mask: &[u8], alpha: f32) {
    let (w, h) = (canvas.width as i64, canvas.height as i64);
    let at = |x: i64, y: i64| -> u8 {
        if x < 0 || y < 0 || x >= w || y >= h {
            MASK_BACKGROUND
        } else {
            mask[(y * w + x) as usize]
        }
    };
    for y in 0..h {
        for x in 0..w {
            let id = at(x, y);
            if id == MASK_BACKGROUND {
                continue;
            }
            let c = id_colour(id as u32);
            let border = at(x - 1, y) != id
                || at(x + 1, y) != id
                || at(x, y - 1) != id
                || at(x, y + 1) != id;
            if border {
                canvas.put(x, y, c);
            } else {
                canvas.blend(x, y, c, alpha);
            }
        }
    }
}

/// Outline a 2D detection box and label it.
pub fn draw_detection(canvas: &mut Canvas, d: &FrameDetection) {
    let [x0, y0, x1, y1] = d.box_px;
    let c = [255, 255, 255];
    canvas.rect(x0, y0, x1, y1, c, 1);
    canvas.text(
        x0 as i64 + 2,
        y0 as i64 + 2,
        &format!("{} {:.2}", d.category, d.score),
        c,
        1,
    );
}

/// The 8 corners of a box with side lengths `extents_m` placed by `rotation`, `translation_m`.
pub fn box_corners(
    rotation: &UnitQuaternion<f32>,
    translation_m: &Vector3<f32>,
    extents_m: &[f32; 3],
) -> [Point3<f32>; 8] {
    let h = Vector3::from(*extents_m) / 2.0;
    std::array::from_fn(|i| {
        let c = Vector3::new(
            if i & 1 == 0 { -h.x } else { h.x },
            if i & 2 == 0 { -h.y } else { h.y },
            if i & 4 == 0 { -h.z } else { h.z },
        );
        Point3::from(rotation * c + translation_m)
    })
}

/// Draw a projected 3D box and the object's axes (x red, y green, z blue).
/// Edges with a corner behind the camera are skipped.
pub fn draw_box3d(
    canvas: &mut Canvas,
    k: &Intrinsics,
    rotation: &UnitQuaternion<f32>,
    translation_m: &Vector3<f32>,
    extents_m: &[f32; 3],
    colour: Rgb,
) {
    let corners = box_corners(rotation, translation_m, extents_m);
    let uv: Vec<_> = corners.iter().map(|p| k.project(p)).collect();
    for a in 0..8usize {
        for bit in [1usize, 2, 4] {
            let b = a | bit;
            if b == a {
                continue;
            }
            if let (Some(pa), Some(pb)) = (uv[a], uv[b]) {
                canvas.line((pa.x, pa.y), (pb.x, pb.y), colour, 2);
            }
        }
    }
    let centre = Point3::from(*translation_m);
    let len = 0.5 * extents_m.iter().cloned().fold(0.0, f32::max);
    let axes: [(Vector3<f32>, Rgb); 3] = [
        (Vector3::x(), [255, 0, 0]),
        (Vector3::y(), [0, 255, 0]),
        (Vector3::z(), [0, 128, 255]),
    ];
    if let Some(o) = k.project(&centre) {
        for (axis, c) in axes {
            if let Some(e) = k.project(&(centre + rotation * axis * len)) {
                canvas.line((o.x, o.y), (e.x, e.y), c, 1);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_in_front_of_the_camera_draws_inside_its_projection() {
        let k = Intrinsics::NOCS_REAL;
        let mut c = Canvas::new(k.width, k.height, [0, 0, 0]);
        let t = Vector3::new(0.0, 0.0, 1.0);
        draw_box3d(
            &mut c,
            &k,
            &UnitQuaternion::identity(),
            &t,
            &[0.2, 0.2, 0.2],
            GT_COLOUR,
        );
        let lit: Vec<_> = (0..c.pixels.len())
            .filter(|&i| c.pixels[i] == GT_COLOUR)
            .map(|i| ((i % 640) as f32, (i / 640) as f32))
            .collect();
        assert!(!lit.is_empty());
        // The near face (z = 0.9) spans fx·0.1/0.9 ≈ 65.7 px either side of the principal point.
        let max_dx = lit.iter().map(|p| (p.0 - k.cx).abs()).fold(0.0, f32::max);
        assert!((max_dx - 65.7).abs() < 2.5, "{max_dx}");
    }
}
