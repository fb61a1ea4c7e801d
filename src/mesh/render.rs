//! A z-buffer depth rasteriser for triangle meshes, with a per-pixel instance id, for full
//! frames and for small crops with their own intrinsics.
//!
//! What a pixel holds: the camera-frame Z (metres) of the nearest surface point on the ray
//! through the pixel centre (pixel `(x, y)` is centred at `(x, y)`, as in [`Intrinsics`]), and
//! the instance id of the object that point belongs to; `0.0` / `0` where nothing was drawn.
//!
//! How:
//! - Vertices are moved into the camera frame and projected once per draw; screen coordinates
//!   are snapped to 1/256 pixel and the edge functions are evaluated exactly in integers, with
//!   a top-left fill rule, so triangles that share an edge leave no cracks and cover no pixel
//!   twice.
//! - Depth does not come from the snapped corners: over a planar triangle `1/z` is an affine
//!   function of the pixel coordinates (perspective-correct by construction), fitted through
//!   the unsnapped projected corners and evaluated per pixel in f32 relative to the triangle's
//!   own bounding box, then clamped to the triangle's depth range so that snapping can never
//!   extrapolate a sliver far off its triangle. Clipped triangles use the same plane from the
//!   camera-frame triangle in f64: `1/z = (n_x (u − c_x)/f_x + n_y (v − c_y)/f_y + n_z) / d`.
//! - Triangles are clipped in the camera frame against the near plane `z = NEAR_PLANE_M` and a
//!   guard band of [`GUARD_BAND_PX`] pixels around the image (which bounds the integer
//!   coordinates); clipping interpolates from the inside corner to the outside one, so two
//!   triangles that share a clipped edge get bit-identical new corners.
//! - Nothing is culled by orientation unless asked ([`Rasterizer::set_back_face_culling`]):
//!   for closed meshes back faces never win the z-test, culling only saves time.
//! - Most triangles of a detailed mesh in a crop are sub-pixel: their box is tested first, and
//!   boxes of at most 2 × 2 pixel centres get a branch-free coverage mask; only triangles that
//!   cover a centre are set up for depth.
//! - Where nothing needs clipping (an object in view: every crop), triangles go through in
//!   batches of 64: their corners are gathered into structure-of-arrays, and box, area sign,
//!   culling and that 2 × 2 mask are computed for the whole batch in `i32` lanes (vectorised;
//!   the rasteriser is also compiled for AVX2 and picked at run time). Only the triangles that
//!   cover a centre, or need the general path, are visited again, in mesh order, so the result
//!   is bit for bit that of the per-triangle path.

use nalgebra::{Point3, Vector3};

use crate::geometry::{Intrinsics, ObjectPose};
use crate::mesh::Mesh;

/// The near clipping plane, metres: surfaces closer to the camera than this are not drawn.
/// Scene planes (the table) pass beside and behind the camera and are clipped here.
pub const NEAR_PLANE_M: f32 = 0.05;

/// How far outside the image, in pixels, geometry is kept before it is clipped. Keeps the
/// fixed-point coordinates below 2²³ so the integer edge functions cannot overflow.
pub const GUARD_BAND_PX: f32 = 4096.0;

/// The largest image side drawn, pixels; a larger buffer is drawn in its top-left
/// `MAX_IMAGE_PX × MAX_IMAGE_PX` only. With the guard band it keeps every fixed-point
/// coordinate below 2²² (see [`to_fixed`]).
pub const MAX_IMAGE_PX: usize = 8192;

/// Fractional bits of the fixed-point screen coordinates (1/256 pixel).
const SUBPIXEL_BITS: u32 = 8;
const SUBPIXEL: f32 = (1 << SUBPIXEL_BITS) as f32;

/// Outcode bit of a vertex that is not finite. Bits 0..5 say which clip plane of
/// [`View::planes`] a vertex is outside of.
const INVALID: i32 = 1 << 5;

/// Most corners a triangle can have after clipping against five planes.
const MAX_CLIPPED: usize = 3 + 5;

/// A depth image (metres) with a per-pixel instance id, row-major, `width × height`.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthBuffer {
    /// Columns, pixels.
    pub width: u32,
    /// Rows, pixels.
    pub height: u32,
    /// Camera-frame Z of the nearest surface, metres; `0.0` where nothing was drawn.
    pub depth_m: Vec<f32>,
    /// The instance id of the surface in `depth_m`; `0` where nothing was drawn.
    pub instance: Vec<u16>,
}

impl DepthBuffer {
    /// An empty buffer of `width × height` pixels.
    pub fn new(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        DepthBuffer {
            width,
            height,
            depth_m: vec![0.0; n],
            instance: vec![0; n],
        }
    }

    /// Reset every pixel to nothing. Allocation-free; touches only this buffer's pixels.
    pub fn clear(&mut self) {
        self.depth_m.fill(0.0);
        self.instance.fill(0);
    }

    /// The depth at pixel `(x, y)`, metres; `0.0` for nothing or outside the buffer.
    pub fn depth_at(&self, x: u32, y: u32) -> f32 {
        self.index(x, y).map_or(0.0, |i| self.depth_m[i])
    }

    /// The instance id at pixel `(x, y)`; `0` for nothing or outside the buffer.
    pub fn instance_at(&self, x: u32, y: u32) -> u16 {
        self.index(x, y).map_or(0, |i| self.instance[i])
    }

    fn index(&self, x: u32, y: u32) -> Option<usize> {
        let i = y as usize * self.width as usize + x as usize;
        (x < self.width && y < self.height && i < self.depth_m.len() && i < self.instance.len())
            .then_some(i)
    }
}

/// The triangle rasteriser. Holds scratch buffers (the projected vertices) that grow to the
/// largest mesh drawn and are then reused.
#[derive(Debug, Clone, Default)]
pub struct Rasterizer {
    /// Per vertex (structure of arrays, so the transform vectorises): fixed-point pixel
    /// coordinates (1/256 pixel, valid where the outcode is 0) and the outcode, which is all
    /// the triangle loop reads to reject a triangle.
    x_fixed: Vec<i32>,
    y_fixed: Vec<i32>,
    code: Vec<i32>,
    /// Per vertex: pixel coordinates and 1/z (metres⁻¹), read for triangles that cover pixels.
    u: Vec<f32>,
    v: Vec<f32>,
    inv_z: Vec<f32>,
    /// Skip triangles that face away from the camera (see [`Rasterizer::set_back_face_culling`]).
    cull_back_faces: bool,
    /// Tests only: always take the per-triangle path, to compare the batched one with it.
    #[cfg(test)]
    per_triangle_only: bool,
}

/// `camera_from_object` as a matrix and translation: `p_cam = m · p + t`.
struct CameraFrom {
    m: [[f32; 3]; 3],
    t: [f32; 3],
}

impl CameraFrom {
    fn new(pose: &ObjectPose) -> Self {
        let r = pose.rotation.to_rotation_matrix().into_inner() * pose.size_m;
        CameraFrom {
            m: [0, 1, 2].map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]),
            t: pose.translation_m.into(),
        }
    }

    /// The camera-frame point, with one fixed order of operations (the vectorised transform and
    /// the clipper recompute the same bits).
    #[inline(always)]
    fn apply(&self, p: &Point3<f32>) -> Vector3<f32> {
        let m = &self.m;
        Vector3::new(
            m[0][0] * p.x + m[0][1] * p.y + m[0][2] * p.z + self.t[0],
            m[1][0] * p.x + m[1][1] * p.y + m[1][2] * p.z + self.t[1],
            m[2][0] * p.x + m[2][1] * p.y + m[2][2] * p.z + self.t[2],
        )
    }
}

/// Outcode of a vertex that failed the quick inside test and still needs the planes.
const NEEDS_PLANES: i32 = 1 << 6;

/// The camera and image a draw renders into.
struct View {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: usize,
    height: usize,
    /// Clip planes `f(p) = n · (x, y, z, 1) ≥ 0` inside: near, then the guard band's left,
    /// right, top and bottom (`u ≥ −G`, `u ≤ W + G`, `v ≥ −G`, `v ≤ H + G`, multiplied by z).
    planes: [[f32; 4]; 5],
}

impl View {
    fn new(k: &Intrinsics, width: usize, height: usize) -> Self {
        let g = GUARD_BAND_PX;
        let (w, h) = (width as f32, height as f32);
        View {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            width,
            height,
            planes: [
                [0.0, 0.0, 1.0, -NEAR_PLANE_M],
                [k.fx, 0.0, k.cx + g, 0.0],
                [-k.fx, 0.0, w + g - k.cx, 0.0],
                [0.0, k.fy, k.cy + g, 0.0],
                [0.0, -k.fy, h + g - k.cy, 0.0],
            ],
        }
    }

    fn plane(&self, j: usize, p: &Vector3<f32>) -> f32 {
        let n = &self.planes[j];
        n[0] * p.x + n[1] * p.y + n[2] * p.z + n[3]
    }

    fn outcode(&self, p: &Vector3<f32>) -> i32 {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return INVALID;
        }
        let mut code = 0;
        for j in 0..5 {
            // A NaN plane value (from NaN intrinsics) counts as outside.
            let f = self.plane(j, p);
            if f < 0.0 || f.is_nan() {
                code |= 1 << j;
            }
        }
        code
    }

    /// Project a camera-frame point: fixed-point pixel coordinates with a quick outcode (`0`
    /// in front of the near plane and inside the guard band, else [`NEEDS_PLANES`]), and the
    /// pixel coordinates with 1/z. Branch-free, so the transform loop vectorises.
    #[inline(always)]
    fn project(&self, p: &Vector3<f32>) -> ([i32; 3], [f32; 3]) {
        let inv_z = 1.0 / p.z;
        let u = self.fx * p.x * inv_z + self.cx;
        let v = self.fy * p.y * inv_z + self.cy;
        let g = GUARD_BAND_PX;
        // `z ≥ near` is exactly the near plane's test; the guard band tests agree with the
        // planes up to rounding, which only moves clipping by a hair far outside the image.
        let inside = (p.z >= NEAR_PLANE_M)
            & (u >= -g)
            & (v >= -g)
            & (u <= self.width as f32 + g)
            & (v <= self.height as f32 + g);
        (
            [to_fixed(u), to_fixed(v), i32::from(!inside) * NEEDS_PLANES],
            [u, v, inv_z],
        )
    }

    /// The plane of 1/z over the image for the camera-frame triangle `p`: `1/z(u, v) =
    /// a·u + b·v + c`; `None` when the plane passes through the camera centre (the triangle is
    /// seen edge-on) or is not finite.
    fn inv_z_plane(&self, p: &[Vector3<f32>; 3]) -> Option<[f64; 3]> {
        let q = p.map(|v| v.cast::<f64>());
        let n = (q[1] - q[0]).cross(&(q[2] - q[0]));
        let d = n.dot(&q[0]);
        if !(d.abs() > 0.0 && d.is_finite()) {
            return None;
        }
        let (fx, fy, cx, cy) = (
            f64::from(self.fx),
            f64::from(self.fy),
            f64::from(self.cx),
            f64::from(self.cy),
        );
        let a = n.x / (fx * d);
        let b = n.y / (fy * d);
        let c = (n.z - n.x * cx / fx - n.y * cy / fy) / d;
        Some([a, b, c])
    }
}

/// Round to the nearest 1/256 pixel (ties to even), exactly for `|x| < 2¹⁴` pixels, which
/// covers the guard band of any image up to [`MAX_IMAGE_PX`]; other values give meaningless
/// (but defined) results that the outcode keeps unused. Adding `1.5·2²³` leaves the rounded
/// integer in the low mantissa bits: plain float and integer adds, so the transform
/// vectorises (a saturating `as i32` does not).
#[inline(always)]
fn to_fixed(x: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5 · 2²³
    ((x * SUBPIXEL + MAGIC).to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32)
}

/// A triangle in fixed-point screen coordinates, set up for scanning: its pixel bounding box
/// (clamped to the image), the three edge functions at the box's first pixel, and their steps.
struct Raster {
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
    /// Edge functions at pixel `(x0, y0)`, with the top-left bias applied (inside ⇔ all ≥ 0).
    e: [i64; 3],
    step_x: [i64; 3],
    step_y: [i64; 3],
}

impl Raster {
    /// Set up the triangle `v` (fixed point) for an image of `width × height` pixels; `None`
    /// if its box holds no pixel centre or it has no area.
    #[inline(always)]
    fn new(v: [[i32; 2]; 3], width: usize, height: usize, cull_back: bool) -> Option<Raster> {
        let min_x = v[0][0].min(v[1][0]).min(v[2][0]);
        let max_x = v[0][0].max(v[1][0]).max(v[2][0]);
        let min_y = v[0][1].min(v[1][1]).min(v[2][1]);
        let max_y = v[0][1].max(v[1][1]).max(v[2][1]);
        // Pixel centres inside [min, max]: ceil(min / 256) ..= floor(max / 256).
        let round_up = (1 << SUBPIXEL_BITS) - 1;
        let x0 = ((min_x + round_up) >> SUBPIXEL_BITS).max(0);
        let y0 = ((min_y + round_up) >> SUBPIXEL_BITS).max(0);
        let x1 = (max_x >> SUBPIXEL_BITS).min(width as i32 - 1);
        let y1 = (max_y >> SUBPIXEL_BITS).min(height as i32 - 1);
        if x0 > x1 || y0 > y1 {
            return None;
        }
        let q = [
            (i64::from(v[0][0]), i64::from(v[0][1])),
            (i64::from(v[1][0]), i64::from(v[1][1])),
            (i64::from(v[2][0]), i64::from(v[2][1])),
        ];
        let area2 = (q[1].0 - q[0].0) * (q[2].1 - q[0].1) - (q[1].1 - q[0].1) * (q[2].0 - q[0].0);
        // In image coordinates (y down) a triangle that is counter-clockwise seen from the
        // camera, i.e. faces it, has a negative `area2`.
        if area2 == 0 || (cull_back && area2 > 0) {
            return None;
        }
        // Edge i → j: E(q) = (x_j − x_i)(q_y − y_i) − (y_j − y_i)(q_x − x_i), positive inside a
        // triangle of positive area. A negative area is handled by negating the edge vectors
        // (`flip` is 0 or −1; `(x ^ flip) − flip` is x or −x), which equals reversing every
        // edge, without a data-dependent branch: the sign of small triangles is a coin toss.
        // In image coordinates (y down) an edge is top (dy = 0, dx > 0) or left (dy < 0) when
        // its interior lies below or to its right; pixels exactly on such an edge are drawn,
        // on the others they are not.
        let flip = area2 >> 63;
        let (qx, qy) = (
            i64::from(x0) << SUBPIXEL_BITS,
            i64::from(y0) << SUBPIXEL_BITS,
        );
        let mut e = [0i64; 3];
        let mut step_x = [0i64; 3];
        let mut step_y = [0i64; 3];
        for k in 0..3 {
            let (xi, yi) = q[k];
            let (xj, yj) = q[(k + 1) % 3];
            let (dx, dy) = (((xj - xi) ^ flip) - flip, ((yj - yi) ^ flip) - flip);
            let top_left = (dy < 0) | ((dy == 0) & (dx > 0));
            e[k] = dx * (qy - yi) - dy * (qx - xi) - i64::from(!top_left);
            step_x[k] = -dy << SUBPIXEL_BITS;
            step_y[k] = dx << SUBPIXEL_BITS;
        }
        Some(Raster {
            x0: x0 as usize,
            x1: x1 as usize,
            y0: y0 as usize,
            y1: y1 as usize,
            e,
            step_x,
            step_y,
        })
    }

    /// Call `plot(pixel index, 1/z)` for every pixel centre inside the triangle, with 1/z
    /// from `d`.
    #[inline(always)]
    fn scan(&self, d: InvDepth, width: usize, mut plot: impl FnMut(usize, f32)) {
        let mut row_e = self.e;
        for y in self.y0..=self.y1 {
            let mut e = row_e;
            let row = y * width;
            let mut entered = false;
            for x in self.x0..=self.x1 {
                if (e[0] | e[1] | e[2]) >= 0 {
                    entered = true;
                    plot(row + x, d.at((x - self.x0) as f32, (y - self.y0) as f32));
                } else if entered {
                    break; // the row's span is convex: once out, out for good
                }
                e[0] += self.step_x[0];
                e[1] += self.step_x[1];
                e[2] += self.step_x[2];
            }
            row_e[0] += self.step_y[0];
            row_e[1] += self.step_y[1];
            row_e[2] += self.step_y[2];
        }
    }

    /// For a box of at most 2 × 2 pixels (the common case for the small triangles of
    /// detailed meshes in crops), which of its four candidate centres are covered, as bits
    /// `dx + 2·dy`, tested at once without data-dependent branches; `None` for larger boxes.
    #[inline(always)]
    fn small_mask(&self) -> Option<u32> {
        let (w, h) = (self.x1 - self.x0, self.y1 - self.y0);
        if w > 1 || h > 1 {
            return None;
        }
        let mut mask = 0u32;
        for (bit, (dx, dy)) in [(0, 0), (1, 0), (0, 1), (1, 1)].into_iter().enumerate() {
            let e0 = self.e[0] + dx * self.step_x[0] + dy * self.step_y[0];
            let e1 = self.e[1] + dx * self.step_x[1] + dy * self.step_y[1];
            let e2 = self.e[2] + dx * self.step_x[2] + dy * self.step_y[2];
            let inside = ((e0 | e1 | e2) >= 0) & (dx as usize <= w) & (dy as usize <= h);
            mask |= u32::from(inside) << bit;
        }
        Some(mask)
    }
}

/// Plot the pixels of a coverage mask of a box whose first pixel is `(x0, y0)` (bits
/// `dx + 2·dy`, see [`Raster::small_mask`]), with 1/z from `d` fitted for that box.
#[inline(always)]
fn plot_mask(
    x0: usize,
    y0: usize,
    mut mask: u32,
    d: InvDepth,
    width: usize,
    plot: &mut impl FnMut(usize, f32),
) {
    while mask != 0 {
        let bit = mask.trailing_zeros() as usize;
        mask &= mask - 1;
        let (dx, dy) = (bit & 1, bit >> 1);
        plot((y0 + dy) * width + x0 + dx, d.at(dx as f32, dy as f32));
    }
}

/// Triangles classified at once by [`Rasterizer::rasterize_batched`].
const BATCH: usize = 64;

/// The class of a triangle that needs the general path ([`Rasterizer::inside_triangle`]): its
/// box holds more than 2 × 2 pixel centres, or it spans 3 pixels or more (too large for the
/// `i32` edge functions of [`classify`]). Classes `1..=15` are 2 × 2 coverage masks; `0` is
/// nothing to draw.
const GENERAL: u8 = 1 << 4;

/// A batch of triangles in structure-of-arrays form, so that [`classify`] vectorises.
struct Batch {
    /// Corner `k` of triangle `j` at `[k][j]`, fixed point (1/256 pixel).
    x: [[i32; BATCH]; 3],
    y: [[i32; BATCH]; 3],
    /// Out: per triangle, `0`, a coverage mask (bits `dx + 2·dy`) or [`GENERAL`].
    class: [u8; BATCH],
    /// Out: the first pixel (column, row) of a coverage mask's box; non-negative there.
    x0: [i32; BATCH],
    y0: [i32; BATCH],
}

impl Default for Batch {
    fn default() -> Self {
        Batch {
            x: [[0; BATCH]; 3],
            y: [[0; BATCH]; 3],
            class: [0; BATCH],
            x0: [0; BATCH],
            y0: [0; BATCH],
        }
    }
}

/// Classify every triangle of `b` as [`Raster::new`] followed by [`Raster::small_mask`] would
/// (the same box clamped to the image, the same area sign and culling, the same top-left edge
/// functions), branch-free so that it vectorises. The edge functions are `i32` here: a
/// triangle spanning less than 3 pixels (768 in fixed point) each way has every edge product
/// below 2²⁰; larger ones, whose lanes may wrap, are sent to the general path. Allocation-free;
/// called per batch of [`BATCH`] triangles.
#[inline(always)]
fn classify(b: &mut Batch, width: usize, height: usize, cull_back: bool) {
    // Both sides are at most MAX_IMAGE_PX.
    let (w, h) = (width as i32, height as i32);
    let round_up = (1 << SUBPIXEL_BITS) - 1;
    let span = 3 << SUBPIXEL_BITS;
    for j in 0..BATCH {
        let (ax, bx, cx) = (b.x[0][j], b.x[1][j], b.x[2][j]);
        let (ay, by, cy) = (b.y[0][j], b.y[1][j], b.y[2][j]);
        let (min_x, max_x) = (ax.min(bx).min(cx), ax.max(bx).max(cx));
        let (min_y, max_y) = (ay.min(by).min(cy), ay.max(by).max(cy));
        let tiny = (max_x - min_x < span) & (max_y - min_y < span);
        // Pixel centres inside [min, max], clamped to the image.
        let x0 = ((min_x + round_up) >> SUBPIXEL_BITS).max(0);
        let y0 = ((min_y + round_up) >> SUBPIXEL_BITS).max(0);
        let x1 = (max_x >> SUBPIXEL_BITS).min(w - 1);
        let y1 = (max_y >> SUBPIXEL_BITS).min(h - 1);
        let empty = (x0 > x1) | (y0 > y1);
        let small = (x1 - x0 <= 1) & (y1 - y0 <= 1);
        // Exact where `tiny` (products below 2²⁰), as `area2` of `Raster::new`.
        let area2 = (bx - ax)
            .wrapping_mul(cy - ay)
            .wrapping_sub((by - ay).wrapping_mul(cx - ax));
        let drop = (area2 == 0) | (cull_back & (area2 > 0));
        let flip = area2 >> 31;
        let (qx, qy) = (x0 << SUBPIXEL_BITS, y0 << SUBPIXEL_BITS);
        let mut acc = [0i32; 4];
        for (xi, yi, xj, yj) in [(ax, ay, bx, by), (bx, by, cx, cy), (cx, cy, ax, ay)] {
            let (dx, dy) = (((xj - xi) ^ flip) - flip, ((yj - yi) ^ flip) - flip);
            let top_left = (dy < 0) | ((dy == 0) & (dx > 0));
            let e = dx
                .wrapping_mul(qy - yi)
                .wrapping_sub(dy.wrapping_mul(qx - xi))
                .wrapping_sub(i32::from(!top_left));
            let (sx, sy) = (dy.wrapping_neg() << SUBPIXEL_BITS, dx << SUBPIXEL_BITS);
            acc[0] |= e;
            acc[1] |= e.wrapping_add(sx);
            acc[2] |= e.wrapping_add(sy);
            acc[3] |= e.wrapping_add(sx).wrapping_add(sy);
        }
        let (c1, r1) = (x1 > x0, y1 > y0);
        let mask = u8::from(acc[0] >= 0)
            | u8::from((acc[1] >= 0) & c1) << 1
            | u8::from((acc[2] >= 0) & r1) << 2
            | u8::from((acc[3] >= 0) & c1 & r1) << 3;
        let general = !tiny | !small;
        b.class[j] = if empty | (tiny & drop) {
            0
        } else if general {
            GENERAL
        } else {
            mask
        };
        b.x0[j] = x0;
        b.y0[j] = y0;
    }
}

/// 1/z over a triangle's box: `origin + a·(x − x0) + b·(y − y0)` at pixel `(x, y)`, clamped to
/// `[lo, hi]` (the inverse of the triangle's depth range).
#[derive(Debug, Clone, Copy)]
struct InvDepth {
    origin: f32,
    a: f32,
    b: f32,
    lo: f32,
    hi: f32,
}

impl InvDepth {
    /// 1/z at `(dx, dy)` pixels from the box's first pixel.
    #[inline(always)]
    fn at(&self, dx: f32, dy: f32) -> f32 {
        let v = self.origin + self.b * dy + self.a * dx;
        // Plain compares (maxss/minss) rather than `f32::max/min`, whose NaN rules cost more;
        // the inputs are finite.
        let v = if v < self.lo { self.lo } else { v };
        if v > self.hi { self.hi } else { v }
    }

    /// Fit through the projected corners `[u, v, 1/z]` (`1/z` is affine in `(u, v)` over a
    /// plane), for the box whose first pixel is `(x0, y0)`; `None` for a triangle without area
    /// in float.
    #[inline(always)]
    fn fit(p: [[f32; 3]; 3], x0: usize, y0: usize) -> Option<InvDepth> {
        let (du1, dv1, dz1) = (p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]);
        let (du2, dv2, dz2) = (p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]);
        let det = du1 * dv2 - du2 * dv1;
        if det == 0.0 {
            return None;
        }
        let inv_det = 1.0 / det;
        let a = (dz1 * dv2 - dz2 * dv1) * inv_det;
        let b = (du1 * dz2 - du2 * dz1) * inv_det;
        let origin = p[0][2] + a * (x0 as f32 - p[0][0]) + b * (y0 as f32 - p[0][1]);
        Some(InvDepth {
            origin,
            a,
            b,
            lo: p[0][2].min(p[1][2]).min(p[2][2]),
            hi: p[0][2].max(p[1][2]).max(p[2][2]),
        })
    }

    /// From the exact plane of [`View::inv_z_plane`], for the box of `r`.
    fn from_plane(plane: [f64; 3], r: &Raster, lo: f32, hi: f32) -> InvDepth {
        let [a, b, c] = plane;
        InvDepth {
            origin: (a * r.x0 as f64 + b * r.y0 as f64 + c) as f32,
            a: a as f32,
            b: b as f32,
            lo,
            hi,
        }
    }
}

impl Rasterizer {
    /// A rasteriser with empty scratch buffers.
    pub fn new() -> Self {
        Rasterizer::default()
    }

    /// Skip triangles that face away from the camera (off by default). For a closed,
    /// outward-oriented mesh seen from outside the result is the same, since its back faces
    /// never win the z-test, and about half the triangles are dropped before setup. Do not use
    /// it for open meshes, or where the near plane cuts into an object (its inside would show
    /// as empty instead of as its far wall).
    pub fn set_back_face_culling(&mut self, on: bool) {
        self.cull_back_faces = on;
    }

    /// Draw `mesh` (canonical or metric coordinates) placed by `pose` (camera_from_object:
    /// `p_cam = R·(size_m·p) + t`) with intrinsics `k` into `buf`, keeping the nearer surface
    /// per pixel and writing `instance_id` where it wins. `k.width/height` must equal the
    /// buffer's; the buffer's size is the one used. Triangles with an index out of range or a
    /// non-finite corner are skipped.
    ///
    /// Allocation-free after the scratch has grown to the largest mesh; called per frame and
    /// per crop (a crop is this call with crop intrinsics and a small buffer).
    pub fn draw(
        &mut self,
        buf: &mut DepthBuffer,
        k: &Intrinsics,
        mesh: &Mesh,
        pose: &ObjectPose,
        instance_id: u16,
    ) {
        let depth = &mut buf.depth_m;
        let instance = &mut buf.instance;
        self.rasterize(buf.width, buf.height, k, mesh, pose, |i, inv_z| {
            // `get_mut` keeps a buffer whose public fields disagree from panicking.
            if let (Some(d), Some(id)) = (depth.get_mut(i), instance.get_mut(i)) {
                // Nearer: z < d, i.e. d · (1/z) > 1; the division is only paid on a write.
                if *d == 0.0 || *d * inv_z > 1.0 {
                    *d = 1.0 / inv_z;
                    *id = instance_id;
                }
            }
        });
    }

    /// Transform and project the mesh, then call `plot(pixel index, 1/z)` for every pixel
    /// centre covered by each triangle (each pixel at most once per triangle; shared edges
    /// belong to exactly one side). Compiled for AVX2 as well, and run so where the CPU has
    /// it: 8 lanes rather than SSE2's 4 for the vertex transform and [`classify`]. No fused
    /// multiply-adds either way, so both give the same bits.
    fn rasterize(
        &mut self,
        width: u32,
        height: u32,
        k: &Intrinsics,
        mesh: &Mesh,
        pose: &ObjectPose,
        plot: impl FnMut(usize, f32),
    ) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above; nothing else is required.
            unsafe { self.rasterize_avx2(width, height, k, mesh, pose, plot) };
            return;
        }
        self.rasterize_any(width, height, k, mesh, pose, plot);
    }

    /// [`Rasterizer::rasterize_any`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn rasterize_avx2(
        &mut self,
        width: u32,
        height: u32,
        k: &Intrinsics,
        mesh: &Mesh,
        pose: &ObjectPose,
        plot: impl FnMut(usize, f32),
    ) {
        self.rasterize_any(width, height, k, mesh, pose, plot);
    }

    /// The body of [`Rasterizer::rasterize`], for any target.
    #[inline(always)]
    fn rasterize_any(
        &mut self,
        width: u32,
        height: u32,
        k: &Intrinsics,
        mesh: &Mesh,
        pose: &ObjectPose,
        mut plot: impl FnMut(usize, f32),
    ) {
        let (width, height) = (
            (width as usize).min(MAX_IMAGE_PX),
            (height as usize).min(MAX_IMAGE_PX),
        );
        if width == 0 || height == 0 || mesh.triangles.is_empty() {
            return;
        }
        let view = View::new(k, width, height);
        let camera_from = CameraFrom::new(pose);
        let (and_code, or_code) = self.transform(mesh, &camera_from, &view);
        if and_code != 0 {
            return; // every vertex is outside the same plane
        }
        if or_code == 0 && self.batched() {
            // Nothing to clip (the common case: an object in view, every crop).
            self.rasterize_batched(&mesh.triangles, width, height, &mut plot);
            return;
        }
        let inv_near = 1.0 / NEAR_PLANE_M;
        let n = mesh.vertices.len();
        let codes = &self.code[..n];
        for tri in &mesh.triangles {
            let (i0, i1, i2) = (tri[0] as usize, tri[1] as usize, tri[2] as usize);
            if i0.max(i1).max(i2) >= n {
                continue;
            }
            let (c0, c1, c2) = (codes[i0], codes[i1], codes[i2]);
            let (or, and) = (c0 | c1 | c2, c0 & c1 & c2);
            if or == 0 {
                self.inside_triangle([i0, i1, i2], width, height, &mut plot);
            } else if and == 0 && (or & INVALID) == 0 {
                let p = [i0, i1, i2].map(|i| camera_from.apply(&mesh.vertices[i]));
                draw_clipped(&view, &p, or, inv_near, self.cull_back_faces, &mut plot);
            }
        }
    }

    /// Whether to take the batched path for meshes that need no clipping (tests compare it
    /// with the per-triangle path).
    #[inline(always)]
    fn batched(&self) -> bool {
        #[cfg(test)]
        let per_triangle = self.per_triangle_only;
        #[cfg(not(test))]
        let per_triangle = false;
        !per_triangle
    }

    /// Rasterise the triangle with corners `i` (valid indices, all with outcode 0), one at a
    /// time: the general path behind [`Rasterizer::rasterize_batched`].
    #[inline(always)]
    fn inside_triangle(
        &self,
        i: [usize; 3],
        width: usize,
        height: usize,
        plot: &mut impl FnMut(usize, f32),
    ) {
        let (xs, ys) = (&self.x_fixed, &self.y_fixed);
        let Some(raster) = Raster::new(
            [
                [xs[i[0]], ys[i[0]]],
                [xs[i[1]], ys[i[1]]],
                [xs[i[2]], ys[i[2]]],
            ],
            width,
            height,
            self.cull_back_faces,
        ) else {
            return;
        };
        let mask = raster.small_mask();
        if mask == Some(0) {
            return; // a small triangle between pixel centres
        }
        let Some(d) = InvDepth::fit(self.corners(i), raster.x0, raster.y0) else {
            return;
        };
        match mask {
            Some(mask) => plot_mask(raster.x0, raster.y0, mask, d, width, plot),
            None => raster.scan(d, width, plot),
        }
    }

    /// The projected corners `[u, v, 1/z]` of the vertices `i`.
    #[inline(always)]
    fn corners(&self, i: [usize; 3]) -> [[f32; 3]; 3] {
        let (u, v, iz) = (&self.u, &self.v, &self.inv_z);
        [
            [u[i[0]], v[i[0]], iz[i[0]]],
            [u[i[1]], v[i[1]], iz[i[1]]],
            [u[i[2]], v[i[2]], iz[i[2]]],
        ]
    }

    /// [`Rasterizer::rasterize`] for meshes whose vertices all have outcode 0, in batches of
    /// [`BATCH`] triangles: their corners are gathered into a [`Batch`], classified at once by
    /// [`classify`] (vectorised: box, area sign, culling and the 2 × 2 coverage mask of the
    /// sub-pixel triangles that dominate crops), and only those that cover a pixel centre or
    /// need the general path are visited again, in mesh order, so the output is bit for bit
    /// that of the per-triangle path. Allocation-free.
    #[inline(always)]
    fn rasterize_batched(
        &self,
        triangles: &[[u32; 3]],
        width: usize,
        height: usize,
        plot: &mut impl FnMut(usize, f32),
    ) {
        let n = self.x_fixed.len().min(self.y_fixed.len());
        let (xs, ys) = (&self.x_fixed[..n], &self.y_fixed[..n]);
        let mut batch = Batch::default();
        let mut todo = [0u8; BATCH];
        for chunk in triangles.chunks(BATCH) {
            for (j, tri) in chunk.iter().enumerate() {
                let i = [tri[0] as usize, tri[1] as usize, tri[2] as usize];
                // A triangle with an index out of range becomes a point (vertex 0; `n > 0`
                // here): no area, nothing drawn.
                let ok = i[0].max(i[1]).max(i[2]) < n;
                for k in 0..3 {
                    let i = if ok { i[k] } else { 0 };
                    batch.x[k][j] = xs[i];
                    batch.y[k][j] = ys[i];
                }
            }
            classify(&mut batch, width, height, self.cull_back_faces);
            // The triangles left to draw, in order (branch-free compaction).
            let mut m = 0;
            for (j, &class) in batch.class[..chunk.len()].iter().enumerate() {
                todo[m] = j as u8;
                m += usize::from(class != 0);
            }
            for &j in &todo[..m] {
                let j = usize::from(j);
                let i = [
                    chunk[j][0] as usize,
                    chunk[j][1] as usize,
                    chunk[j][2] as usize,
                ];
                let class = batch.class[j];
                if class == GENERAL {
                    self.inside_triangle(i, width, height, plot);
                } else {
                    let (x0, y0) = (batch.x0[j] as usize, batch.y0[j] as usize);
                    if let Some(d) = InvDepth::fit(self.corners(i), x0, y0) {
                        plot_mask(x0, y0, u32::from(class), d, width, plot);
                    }
                }
            }
        }
    }

    /// Fill the scratch with the projected vertices and their outcodes. Returns the AND of
    /// all outcodes (non-zero: every vertex is outside one plane, nothing to draw) and their OR
    /// (zero: nothing to clip).
    #[inline(always)]
    fn transform(&mut self, mesh: &Mesh, camera_from: &CameraFrom, view: &View) -> (i32, i32) {
        let n = mesh.vertices.len();
        for buf in [&mut self.x_fixed, &mut self.y_fixed, &mut self.code] {
            buf.resize(n, 0);
        }
        for buf in [&mut self.u, &mut self.v, &mut self.inv_z] {
            buf.resize(n, 0.0);
        }
        let (xs, ys, codes) = (
            &mut self.x_fixed[..n],
            &mut self.y_fixed[..n],
            &mut self.code[..n],
        );
        let (us, vs, izs) = (&mut self.u[..n], &mut self.v[..n], &mut self.inv_z[..n]);
        // Branch-free, so it vectorises; most vertices pass the quick test.
        for i in 0..n {
            let ([x, y, code], [u, v, iz]) = view.project(&camera_from.apply(&mesh.vertices[i]));
            (xs[i], ys[i], codes[i]) = (x, y, code);
            (us[i], vs[i], izs[i]) = (u, v, iz);
        }
        // The few that did not get their real outcode from the planes.
        let (mut and_code, mut or_code) = (-1, 0);
        for (v, code) in mesh.vertices.iter().zip(codes.iter_mut()) {
            if *code != 0 {
                *code = view.outcode(&camera_from.apply(v));
            }
            and_code &= *code;
            or_code |= *code;
        }
        (and_code, or_code)
    }
}

/// Clip the camera-frame triangle `p` against the planes in `planes_out` (a set of outcode
/// bits), then rasterise the resulting convex polygon as a fan. Depth comes from the
/// original triangle's plane.
fn draw_clipped(
    view: &View,
    p: &[Vector3<f32>; 3],
    planes_out: i32,
    inv_near: f32,
    cull_back: bool,
    plot: &mut impl FnMut(usize, f32),
) {
    let Some(plane) = view.inv_z_plane(p) else {
        return;
    };
    let mut poly = [Vector3::zeros(); MAX_CLIPPED];
    let mut next = [Vector3::zeros(); MAX_CLIPPED];
    poly[..3].copy_from_slice(p);
    let mut n = 3;
    for j in 0..5 {
        if planes_out & (1 << j) == 0 {
            continue;
        }
        let mut m = 0;
        for i in 0..n {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            let (fa, fb) = (view.plane(j, &a), view.plane(j, &b));
            if fa >= 0.0 && m < MAX_CLIPPED {
                next[m] = a;
                m += 1;
            }
            if (fa >= 0.0) != (fb >= 0.0) && m < MAX_CLIPPED {
                // Always from the inside corner to the outside one, so the neighbour that
                // shares this edge computes the same point bit for bit.
                let (inside, outside, fi, fo) = if fa >= 0.0 {
                    (a, b, fa, fb)
                } else {
                    (b, a, fb, fa)
                };
                let t = fi / (fi - fo);
                next[m] = inside + (outside - inside) * t;
                m += 1;
            }
        }
        poly = next;
        n = m;
        if n < 3 {
            return;
        }
    }
    let mut fixed = [[0i32; 2]; MAX_CLIPPED];
    let (mut z_min, mut z_max) = (f32::INFINITY, 0.0f32);
    for (f, q) in fixed.iter_mut().zip(&poly[..n]) {
        // Rounding can leave a clipped corner a hair in front of the near plane.
        let q = Vector3::new(q.x, q.y, q.z.max(NEAR_PLANE_M));
        let (fixed_q, _) = view.project(&q);
        *f = [fixed_q[0], fixed_q[1]];
        z_min = z_min.min(q.z);
        z_max = z_max.max(q.z);
    }
    let inv_hi = (1.0 / z_min).min(inv_near);
    for k in 1..n - 1 {
        if let Some(raster) = Raster::new(
            [fixed[0], fixed[k], fixed[k + 1]],
            view.width,
            view.height,
            cull_back,
        ) {
            let depth = InvDepth::from_plane(plane, &raster, 1.0 / z_max, inv_hi);
            raster.scan(depth, view.width, &mut *plot);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_shapes::{cuboid, torus, uv_sphere};
    use crate::rng::Rng;
    use nalgebra::{Point3, UnitQuaternion};

    const K: Intrinsics = Intrinsics::NOCS_REAL;

    /// The ray through pixel `(u, v)`, scaled so that its z is 1 (so `t` along it is depth).
    fn ray(k: &Intrinsics, u: f32, v: f32) -> Vector3<f64> {
        Vector3::new(
            f64::from((u - k.cx) / k.fx),
            f64::from((v - k.cy) / k.fy),
            1.0,
        )
    }

    fn render(k: &Intrinsics, items: &[(&Mesh, ObjectPose, u16)]) -> DepthBuffer {
        let mut buf = DepthBuffer::new(k.width, k.height);
        let mut r = Rasterizer::new();
        for (mesh, pose, id) in items {
            r.draw(&mut buf, k, mesh, pose, *id);
        }
        buf
    }

    /// How many triangles cover each pixel centre.
    fn coverage(k: &Intrinsics, mesh: &Mesh, pose: &ObjectPose) -> Vec<u32> {
        let mut count = vec![0u32; k.pixel_count()];
        Rasterizer::new().rasterize(k.width, k.height, k, mesh, pose, |i, _| count[i] += 1);
        count
    }

    /// A square of side `2·half` in the plane through `centre` spanned by unit `e1`, `e2`,
    /// split into `n × n` quads whose inner vertices are jittered within the plane.
    fn plane_grid(
        centre: Vector3<f32>,
        e1: Vector3<f32>,
        e2: Vector3<f32>,
        half: f32,
        n: u32,
        rng: &mut Rng,
    ) -> Mesh {
        let step = 2.0 * half / n as f32;
        let mut vertices = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                let inner = i > 0 && j > 0 && i < n && j < n;
                let jitter = |rng: &mut Rng| {
                    if inner {
                        rng.range(-0.3, 0.3) * step
                    } else {
                        0.0
                    }
                };
                let (a, b) = (jitter(rng), jitter(rng));
                let s = -half + i as f32 * step + a;
                let t = -half + j as f32 * step + b;
                vertices.push(Point3::from(centre + e1 * s + e2 * t));
            }
        }
        let id = |i: u32, j: u32| j * (n + 1) + i;
        let mut triangles = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i, j + 1), id(i + 1, j + 1));
                // Alternate the diagonal so vertices see fans of 4 and 8 triangles.
                if (i + j) % 2 == 0 {
                    triangles.extend([[a, b, d], [a, d, c]]);
                } else {
                    triangles.extend([[a, b, c], [b, d, c]]);
                }
            }
        }
        Mesh::new(vertices, triangles)
    }

    #[test]
    fn tilted_plane_depth_is_exact() {
        let n = Vector3::new(0.2f32, -0.3, -1.0).normalize();
        let e1 = n.cross(&Vector3::y()).normalize();
        let e2 = n.cross(&e1);
        let centre = Vector3::new(0.05f32, -0.02, 1.2);
        let mesh = plane_grid(centre, e1, e2, 1.5, 1, &mut Rng::new(0));
        let buf = render(&K, &[(&mesh, ObjectPose::at(Vector3::zeros()), 7)]);
        let (n64, c64) = (n.cast::<f64>(), centre.cast::<f64>());
        let mut worst = 0.0f64;
        for y in 0..K.height {
            for x in 0..K.width {
                let r = ray(&K, x as f32, y as f32);
                let want = n64.dot(&c64) / n64.dot(&r);
                let got = f64::from(buf.depth_at(x, y));
                assert_eq!(buf.instance_at(x, y), 7, "({x}, {y})");
                worst = worst.max((got - want).abs() / want);
            }
        }
        assert!(worst < 1e-5, "worst relative error {worst}");
    }

    /// Analytic ray–box hit: depth and which face (axis, sign) the ray enters through.
    fn ray_box(
        k: &Intrinsics,
        pose: &ObjectPose,
        h: Vector3<f64>,
        u: f32,
        v: f32,
    ) -> Option<(f64, usize)> {
        let inv = pose.rotation.inverse().cast::<f64>();
        let s = f64::from(pose.size_m);
        let o = -(inv * pose.translation_m.cast::<f64>()) / s;
        let d = inv * ray(k, u, v) / s;
        let (mut t0, mut t1, mut face) = (f64::NEG_INFINITY, f64::INFINITY, 0);
        for a in 0..3 {
            let (ta, tb) = ((-h[a] - o[a]) / d[a], (h[a] - o[a]) / d[a]);
            let (lo, hi) = (ta.min(tb), ta.max(tb));
            if lo > t0 {
                t0 = lo;
                face = 2 * a + usize::from(ta > tb);
            }
            t1 = t1.min(hi);
        }
        (t0 <= t1 && t0 > 0.0).then_some((t0, face))
    }

    fn check_box(pose: ObjectPose) {
        let h = Vector3::new(0.1, 0.06, 0.04);
        let mesh = cuboid(h.x as f32, h.y as f32, h.z as f32);
        let buf = render(&K, &[(&mesh, pose, 3)]);
        let hit = |x: i64, y: i64| ray_box(&K, &pose, h, x as f32, y as f32);
        let (mut exact, mut silhouette) = (0, 0);
        for y in 1..K.height as i64 - 1 {
            for x in 1..K.width as i64 - 1 {
                let got = buf.depth_at(x as u32, y as u32);
                let centre = hit(x, y);
                let around: Vec<_> = (-1..=1)
                    .flat_map(|dy| (-1..=1).map(move |dx| (dx, dy)))
                    .map(|(dx, dy)| hit(x + dx, y + dy))
                    .collect();
                if around.iter().all(|a| a.is_none()) {
                    assert_eq!(got, 0.0, "({x}, {y}) is outside the silhouette");
                } else if around.iter().all(|a| a.is_some()) {
                    let (want, face) = centre.unwrap();
                    let err = (f64::from(got) - want).abs() / want;
                    if around.iter().all(|a| a.unwrap().1 == face) {
                        // One face seen around the pixel: exact.
                        assert!(err < 1e-5, "({x}, {y}): {got} vs {want}");
                        exact += 1;
                    } else {
                        // On a crease, snapping may give the neighbour face's plane.
                        assert!(err < 1e-3, "({x}, {y}): {got} vs {want}");
                    }
                } else {
                    // Within one pixel of the silhouette: either, but a real depth if drawn.
                    silhouette += 1;
                    if got != 0.0 {
                        assert!(got > 0.5 && got < 1.0, "({x}, {y}): {got}");
                        assert_eq!(buf.instance_at(x as u32, y as u32), 3);
                    }
                }
            }
        }
        assert!(exact > 2000 && silhouette > 100, "{exact} {silhouette}");
    }

    #[test]
    fn box_face_on_is_exact() {
        check_box(ObjectPose::new(
            UnitQuaternion::identity(),
            Vector3::new(0.03, -0.02, 0.7),
            1.0,
        ));
    }

    #[test]
    fn rotated_box_is_exact_per_face() {
        let mut rng = Rng::new(21);
        for _ in 0..4 {
            let [w, x, y, z] = rng.unit_quaternion();
            let q = UnitQuaternion::new_normalize(nalgebra::Quaternion::new(w, x, y, z));
            check_box(ObjectPose::new(
                q.cast::<f32>(),
                Vector3::new(rng.range(-0.1, 0.1), rng.range(-0.1, 0.1), 0.75),
                1.5,
            ));
        }
    }

    #[test]
    fn sphere_within_tessellation_error() {
        let r = 0.5f32;
        let mesh = uv_sphere(r, 48, 96);
        let pose = ObjectPose::new(
            UnitQuaternion::identity(),
            Vector3::new(0.03, -0.02, 0.6),
            0.2,
        );
        // Largest gap between the inscribed mesh and the sphere, in metres.
        let sag = mesh
            .triangles
            .iter()
            .map(|t| {
                let p = t.map(|i| mesh.vertices[i as usize].coords.cast::<f64>());
                let n = (p[1] - p[0]).cross(&(p[2] - p[0])).normalize();
                f64::from(r) - n.dot(&p[0])
            })
            .fold(0.0, f64::max)
            * f64::from(pose.size_m);
        let buf = render(&K, &[(&mesh, pose, 1)]);
        let c = pose.translation_m.cast::<f64>();
        let rr = f64::from(r * pose.size_m);
        let hit = |x: i64, y: i64| {
            let d = ray(&K, x as f32, y as f32);
            let b = d.dot(&c);
            let disc = b * b - d.norm_squared() * (c.norm_squared() - rr * rr);
            (disc >= 0.0).then(|| {
                let t = (b - disc.sqrt()) / d.norm_squared();
                let cos = (c - d * t).normalize().dot(&d.normalize());
                (t, cos)
            })
        };
        let mut checked = 0;
        for y in 1..K.height as i64 - 1 {
            for x in 1..K.width as i64 - 1 {
                let got = f64::from(buf.depth_at(x as u32, y as u32));
                let around: Vec<_> = [
                    (0, 0),
                    (-1, 0),
                    (1, 0),
                    (0, -1),
                    (0, 1),
                    (-1, -1),
                    (1, 1),
                    (-1, 1),
                    (1, -1),
                ]
                .iter()
                .map(|(dx, dy)| hit(x + dx, y + dy))
                .collect();
                if around.iter().all(|a| a.is_none()) {
                    assert_eq!(got, 0.0, "({x}, {y})");
                } else if let (true, Some((want, cos))) =
                    (around.iter().all(|a| a.is_some()), around[0])
                {
                    assert!(got > 0.0, "({x}, {y}) inside the silhouette is empty");
                    // The mesh lies inside the sphere, within `sag` of it: the ray meets it
                    // behind the sphere, by at most sag / cos(incidence).
                    if cos > 0.5 {
                        assert!(
                            got >= want - 1e-6 && got <= want + sag / cos + 1e-6,
                            "({x}, {y}): {got} vs {want} (sag {sag}, cos {cos})"
                        );
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 10_000, "{checked}");
    }

    #[test]
    fn tessellated_plane_has_no_cracks_and_no_double_coverage() {
        let mut rng = Rng::new(4);
        for trial in 0..3 {
            let n = Vector3::new(rng.range(-0.3, 0.3), rng.range(-0.3, 0.3), -1.0).normalize();
            let e1 = n.cross(&Vector3::x()).normalize();
            let e2 = n.cross(&e1);
            // Large triangles (tens of pixels) and sub-pixel ones (the small-box path).
            let n_quads = if trial == 0 { 400 } else { 60 };
            let mesh = plane_grid(Vector3::new(0.0, 0.0, 1.0), e1, e2, 0.7, n_quads, &mut rng);
            let pose = ObjectPose::at(Vector3::zeros());
            let count = coverage(&K, &mesh, &pose);
            let bad: Vec<_> = count
                .iter()
                .enumerate()
                .filter(|(_, c)| **c != 1)
                .take(5)
                .collect();
            assert!(
                bad.is_empty(),
                "trial {trial}: pixels covered ≠ once: {bad:?}"
            );
        }
    }

    #[test]
    fn closed_mesh_pixels_are_covered_twice() {
        // Front and back: a closed mesh covers every pixel inside its silhouette an even number
        // of times, and twice where it is convex.
        let mesh = uv_sphere(0.5, 20, 40);
        let pose = ObjectPose::new(
            UnitQuaternion::from_euler_angles(0.3, 0.2, 0.1),
            Vector3::new(0.0, 0.0, 0.5),
            0.2,
        );
        let count = coverage(&K, &mesh, &pose);
        assert!(
            count.iter().all(|&c| c == 0 || c == 2),
            "{:?}",
            count.iter().filter(|&&c| c != 0 && c != 2).count()
        );
        assert!(count.iter().filter(|&&c| c == 2).count() > 20_000);
    }

    #[test]
    fn nearer_object_wins_whatever_the_order() {
        let a = cuboid(0.05, 0.05, 0.05);
        let b = torus(0.08, 0.03, 40, 20);
        let pa = ObjectPose::new(
            UnitQuaternion::from_euler_angles(0.4, 0.5, 0.0),
            Vector3::new(0.02, 0.0, 0.5),
            1.0,
        );
        let pb = ObjectPose::new(
            UnitQuaternion::from_euler_angles(1.2, 0.0, 0.3),
            Vector3::new(-0.03, 0.01, 0.52),
            1.0,
        );
        let ab = render(&K, &[(&a, pa, 1), (&b, pb, 2)]);
        let ba = render(&K, &[(&b, pb, 2), (&a, pa, 1)]);
        assert_eq!(ab, ba);
        let only_a = render(&K, &[(&a, pa, 1)]);
        let only_b = render(&K, &[(&b, pb, 2)]);
        let (mut overlap, mut a_wins) = (0, 0);
        for i in 0..K.pixel_count() {
            let (da, db) = (only_a.depth_m[i], only_b.depth_m[i]);
            let want = match (da > 0.0, db > 0.0) {
                (true, true) => {
                    overlap += 1;
                    if da < db {
                        a_wins += 1;
                        (da, 1)
                    } else {
                        (db, 2)
                    }
                }
                (true, false) => (da, 1),
                (false, true) => (db, 2),
                (false, false) => (0.0, 0),
            };
            assert_eq!((ab.depth_m[i], ab.instance[i]), want, "pixel {i}");
        }
        assert!(
            overlap > 500 && a_wins > 500 && a_wins < overlap,
            "{overlap} {a_wins}"
        );
    }

    #[test]
    fn ground_plane_behind_the_camera_is_clipped() {
        // A floor y = h (below the camera, y down) from 10 m behind to 30 m ahead.
        for h in [0.3f32, 0.01] {
            let mesh = Mesh::new(
                vec![
                    Point3::new(-20.0, h, -10.0),
                    Point3::new(20.0, h, -10.0),
                    Point3::new(20.0, h, 30.0),
                    Point3::new(-20.0, h, 30.0),
                ],
                vec![[0, 2, 1], [0, 3, 2]],
            );
            let buf = render(&K, &[(&mesh, ObjectPose::at(Vector3::zeros()), 5)]);
            let (mut drawn, mut clipped) = (0, 0);
            for y in 0..K.height {
                for x in 0..K.width {
                    let got = f64::from(buf.depth_at(x, y));
                    let r = ray(&K, x as f32, y as f32);
                    if r.y <= 0.0 {
                        assert_eq!(got, 0.0, "({x}, {y}) above the horizon");
                        continue;
                    }
                    let want = f64::from(h) / r.y;
                    let near = f64::from(NEAR_PLANE_M);
                    if want > near * 1.001 && want < 29.0 {
                        assert!(
                            (got - want).abs() < 1e-5 * want,
                            "({x}, {y}): {got} vs {want}"
                        );
                        drawn += 1;
                    } else if want < near * 0.999 {
                        assert_eq!(got, 0.0, "({x}, {y}) is nearer than the near plane");
                        clipped += 1;
                    }
                }
            }
            assert!(drawn > 50_000, "h {h}: {drawn}");
            if h < 0.05 {
                assert!(clipped > 10_000, "h {h}: {clipped}");
            }
        }
    }

    #[test]
    fn crop_renders_match_the_full_frame() {
        let mesh = torus(0.3, 0.1, 48, 24);
        let pose = ObjectPose::new(
            UnitQuaternion::from_euler_angles(0.7, 0.1, 0.2),
            Vector3::new(0.02, 0.03, 0.7),
            0.4,
        );
        let full = render(&K, &[(&mesh, pose, 9)]);
        let (u0, v0) = (250u32, 180u32);
        let kc = K.crop(u0 as f32, v0 as f32, 1.0, 96, 80);
        let crop = render(&kc, &[(&mesh, pose, 9)]);
        let mut mismatched = 0;
        for j in 0..kc.height {
            for i in 0..kc.width {
                let (c, f) = (crop.depth_at(i, j), full.depth_at(u0 + i, v0 + j));
                if (c > 0.0) != (f > 0.0) {
                    mismatched += 1; // a pixel centre within rounding of an edge
                } else {
                    assert!((c - f).abs() <= 1e-5 * f, "({i}, {j}): {c} vs {f}");
                }
            }
        }
        assert!(mismatched <= 3, "{mismatched}");
        // A scaled crop: pixel (i, j) looks along the full image's ray through
        // (u0 + 2i + 0.5, v0 + 2j + 0.5), the middle of four full-frame pixels; where those
        // four see one smooth patch, its depth lies within theirs.
        let kc2 = K.crop(u0 as f32, v0 as f32, 2.0, 48, 40);
        let crop2 = render(&kc2, &[(&mesh, pose, 9)]);
        let mut checked = 0;
        for j in 0..kc2.height {
            for i in 0..kc2.width {
                let (u, v) = (u0 + 2 * i, v0 + 2 * j);
                let four =
                    [(0, 0), (1, 0), (0, 1), (1, 1)].map(|(a, b)| full.depth_at(u + a, v + b));
                let (lo, hi) = four
                    .iter()
                    .fold((f32::INFINITY, 0.0f32), |(l, h), &d| (l.min(d), h.max(d)));
                if lo > 0.0 && hi < lo * 1.01 {
                    let d = crop2.depth_at(i, j);
                    assert!(
                        d >= lo * (1.0 - 1e-4) && d <= hi * (1.0 + 1e-4),
                        "({i}, {j}): {d} not in [{lo}, {hi}]"
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 1000, "{checked}");
    }

    #[test]
    fn back_face_culling_changes_nothing_for_closed_meshes() {
        let meshes = [
            cuboid(0.1, 0.06, 0.04),
            torus(0.3, 0.1, 48, 24),
            uv_sphere(0.5, 20, 40),
        ];
        let mut rng = Rng::new(8);
        for mesh in &meshes {
            for _ in 0..3 {
                let [w, x, y, z] = rng.unit_quaternion();
                let q = UnitQuaternion::new_normalize(nalgebra::Quaternion::new(w, x, y, z));
                let pose = ObjectPose::new(q.cast::<f32>(), Vector3::new(0.02, -0.01, 0.6), 0.3);
                let plain = render(&K, &[(mesh, pose, 4)]);
                let mut culled = DepthBuffer::new(K.width, K.height);
                let mut r = Rasterizer::new();
                r.set_back_face_culling(true);
                r.draw(&mut culled, &K, mesh, &pose, 4);
                // The same pixels; the same depths, except where a back face meets the front at
                // the silhouette and rounding lets it win by a hair.
                let mut differ = 0;
                for (a, b) in plain.depth_m.iter().zip(&culled.depth_m) {
                    assert_eq!(*a > 0.0, *b > 0.0);
                    if a != b {
                        differ += 1;
                        assert!((a - b).abs() < 1e-3 * b, "{a} vs {b}");
                    }
                }
                let drawn = plain.depth_m.iter().filter(|&&d| d > 0.0).count();
                assert!(differ * 1000 < drawn, "{differ} of {drawn} differ");
                assert!(drawn > 1000, "{drawn}");
                // And it really culls: about half the triangles cover nothing.
                let mut covered = 0;
                r.rasterize(K.width, K.height, &K, mesh, &pose, |_, _| covered += 1);
                let all: u32 = coverage(&K, mesh, &pose).iter().sum();
                assert!(covered * 10 < all * 6, "{covered} of {all}");
            }
        }
    }

    #[test]
    fn batched_path_matches_the_per_triangle_path_bit_for_bit() {
        // Sub-pixel triangles in 64 × 64 crops (the 2 × 2 masks), pixel-sized ones, and large
        // ones in full frames (the general path), with and without culling, and a triangle
        // with an index out of range.
        let mut torus = torus(0.35, 0.12, 100, 50);
        torus.triangles.push([0, 1, 5_000]);
        let meshes = [torus, uv_sphere(0.5, 20, 40), cuboid(0.3, 0.2, 0.1)];
        let mut rng = Rng::new(31);
        let mut drawn = 0;
        for mesh in &meshes {
            for trial in 0..6 {
                let [w, x, y, z] = rng.unit_quaternion();
                let q = UnitQuaternion::new_normalize(nalgebra::Quaternion::new(w, x, y, z));
                let t = Vector3::new(rng.range(-0.1, 0.1), rng.range(-0.1, 0.1), 0.8);
                let pose = ObjectPose::new(q.cast::<f32>(), t, 0.3);
                // Crops of 64, 16 and 4 pixels across the object, and the full frame.
                let k = match trial % 4 {
                    3 => K,
                    s => {
                        let c = K.project(&Point3::from(t)).unwrap();
                        let r = 0.5 * 0.3 * K.fx / t.z;
                        K.crop(
                            c.x - r,
                            c.y - r,
                            2.0 * r / 64.0 * [1.0, 4.0, 16.0][s],
                            64,
                            64,
                        )
                    }
                };
                for cull in [false, true] {
                    let mut out = [0, 1].map(|_| DepthBuffer::new(k.width, k.height));
                    for (per_triangle, buf) in [false, true].into_iter().zip(&mut out) {
                        let mut r = Rasterizer::new();
                        r.set_back_face_culling(cull);
                        r.per_triangle_only = per_triangle;
                        r.draw(buf, &k, mesh, &pose, 7);
                    }
                    assert!(out[0] == out[1], "trial {trial}, cull {cull}");
                    drawn += out[0].depth_m.iter().filter(|&&d| d > 0.0).count();
                }
            }
        }
        assert!(drawn > 100_000, "{drawn}");
    }

    #[test]
    fn bad_input_draws_nothing_and_does_not_panic() {
        let mut mesh = cuboid(0.1, 0.1, 0.1);
        let good = render(
            &K,
            &[(&mesh, ObjectPose::at(Vector3::new(0.0, 0.0, 0.5)), 1)],
        );
        mesh.triangles.push([0, 1, 99]);
        mesh.vertices.push(Point3::new(f32::NAN, 0.0, 0.0));
        mesh.triangles.push([0, 1, 8]);
        let bad = render(
            &K,
            &[(&mesh, ObjectPose::at(Vector3::new(0.0, 0.0, 0.5)), 1)],
        );
        assert_eq!(good, bad);
        // Buffers whose public fields disagree, empty buffers, an object behind the camera.
        let mut r = Rasterizer::new();
        let mut buf = DepthBuffer::new(640, 480);
        buf.depth_m.truncate(1000);
        r.draw(
            &mut buf,
            &K,
            &mesh,
            &ObjectPose::at(Vector3::new(0.0, 0.0, 0.5)),
            1,
        );
        let mut empty = DepthBuffer::new(0, 0);
        r.draw(
            &mut empty,
            &K.crop(0.0, 0.0, 1.0, 0, 0),
            &mesh,
            &ObjectPose::at(Vector3::new(0.0, 0.0, 0.5)),
            1,
        );
        let behind = render(
            &K,
            &[(&mesh, ObjectPose::at(Vector3::new(0.0, 0.0, -0.5)), 1)],
        );
        assert!(behind.depth_m.iter().all(|&d| d == 0.0));
        assert_eq!(buf.depth_at(10_000, 0), 0.0);
    }
}
