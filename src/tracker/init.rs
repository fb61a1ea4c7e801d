//! Initialisation hypotheses from a 2D detection and its mask alone (paper §III-B.4): centres
//! around the mask's centre, depths behind its median surface depth, sizes around the
//! category prior. No ground truth anywhere.

use crate::filter::crop::DepthView;
use crate::filter::{Hypothesis, ShapePrior};
use crate::frame::FrameDetection;
use crate::rng::Rng;

/// How the first frame's hypotheses are drawn.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct InitParams {
    /// Hypotheses evaluated per initialisation step.
    pub hypotheses: usize,
    /// Filter steps run on the first frame after the hypotheses are scored.
    pub steps: usize,
    /// Distinct hypotheses the particles start from (several when the frame is ambiguous).
    pub modes: usize,
    /// Half-width of the uniform centre noise, as a fraction of the detection box side.
    pub uv_noise_box_fraction: f32,
    /// Sizes are drawn in `[1, 1 + size_spread]` times the mask's visible extent.
    pub size_spread: f32,
    /// σ of the likelihood at initialisation (the reference's 0.1).
    pub likelihood_sigma: f32,
}

/// What the masked pixels with valid depth say about the object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaskStats {
    /// Centroid, pixels.
    pub cu: f32,
    pub cv: f32,
    /// Median depth, metres.
    pub median_z: f32,
    pub pixels: usize,
    /// The mask's 2 %–98 % extent across and down the image, at the median depth, metres: a
    /// lower bound on what the object spans (its depth extent is not seen).
    pub width_m: f32,
    pub height_m: f32,
}

/// Scratch for [`mask_statistics`]: a depth histogram and per-column / per-row counts.
#[derive(Debug, Clone)]
pub struct MaskScratch {
    depth_bins: Vec<u32>,
    cols: Vec<u32>,
    rows: Vec<u32>,
}

impl MaskScratch {
    /// Scratch for images up to `width × height`.
    pub fn new(width: u32, height: u32) -> MaskScratch {
        MaskScratch {
            depth_bins: vec![0; 4096],
            cols: vec![0; width as usize],
            rows: vec![0; height as usize],
        }
    }
}

/// The index below which `frac` of the counts lie (from the start), and from the end.
fn trimmed_range(counts: &[u32], total: usize, frac: f32) -> (usize, usize) {
    let cut = (total as f32 * frac) as usize;
    let (mut acc, mut lo) = (0usize, 0usize);
    for (i, &c) in counts.iter().enumerate() {
        acc += c as usize;
        if acc > cut {
            lo = i;
            break;
        }
    }
    let (mut acc, mut hi) = (0usize, counts.len().saturating_sub(1));
    for (i, &c) in counts.iter().enumerate().rev() {
        acc += c as usize;
        if acc > cut {
            hi = i;
            break;
        }
    }
    (lo, hi.max(lo))
}

/// Statistics of `detection`'s pixels of `detection_mask` (those equal to its `mask_id`) with
/// valid depth, or `None` when there are none (an empty mask, or a mask over holes).
/// Allocation-free with `scratch` sized for the image.
pub fn mask_statistics(
    depth: DepthView<'_>,
    fx: f32,
    detection_mask: &[u8],
    detection: &FrameDetection,
    scratch: &mut MaskScratch,
) -> Option<MaskStats> {
    let w = depth.width as usize;
    let h = depth.height as usize;
    if scratch.cols.len() < w || scratch.rows.len() < h || detection_mask.len() < w * h {
        return None;
    }
    scratch.depth_bins.fill(0);
    scratch.cols[..w].fill(0);
    scratch.rows[..h].fill(0);
    let [x0, y0, x1, y1] = detection.box_px;
    // The mask may stray outside its box by a few pixels (dilated masks); look a little wider.
    let pad = 4.0;
    let xa = (x0 - pad).floor().max(0.0) as usize;
    let ya = (y0 - pad).floor().max(0.0) as usize;
    let xb = ((x1 + pad).ceil().max(0.0) as usize).min(w);
    let yb = ((y1 + pad).ceil().max(0.0) as usize).min(h);
    let (mut su, mut sv, mut n) = (0.0f64, 0.0f64, 0usize);
    let last = scratch.depth_bins.len() - 1;
    for y in ya..yb {
        for x in xa..xb {
            let i = y * w + x;
            let d = depth.depth_mm[i];
            if detection_mask[i] != detection.mask_id || d == 0 {
                continue;
            }
            su += x as f64;
            sv += y as f64;
            n += 1;
            scratch.cols[x] += 1;
            scratch.rows[y] += 1;
            scratch.depth_bins[((d / 2) as usize).min(last)] += 1;
        }
    }
    if n == 0 {
        return None;
    }
    let (mut acc, half) = (0usize, n.div_ceil(2));
    let mut median_mm = 0.0;
    for (b, &c) in scratch.depth_bins.iter().enumerate() {
        acc += c as usize;
        if acc >= half {
            median_mm = (b * 2 + 1) as f32;
            break;
        }
    }
    let median_z = median_mm * 1e-3;
    let (c0, c1) = trimmed_range(&scratch.cols[..w], n, 0.02);
    let (r0, r1) = trimmed_range(&scratch.rows[..h], n, 0.02);
    let to_m = median_z / fx.max(1e-6);
    Some(MaskStats {
        cu: (su / n as f64) as f32,
        cv: (sv / n as f64) as f32,
        median_z,
        pixels: n,
        width_m: (c1 - c0 + 1) as f32 * to_m,
        height_m: (r1 - r0 + 1) as f32 * to_m,
    })
}

/// Draw `out.len()` hypotheses for a detection with mask statistics `stats`.
///
/// Sizes: the mask's visible extent is a lower bound on the box diagonal; hypotheses span
/// `[1, 1 + size_spread]` times it, clamped to the category's limits (the category prior is
/// used when the mask says nothing). Allocation-free.
pub fn draw_hypotheses(
    params: &InitParams,
    detection: &FrameDetection,
    stats: &MaskStats,
    size: &ShapePrior,
    rng: &mut Rng,
    out: &mut [Hypothesis],
) {
    let [x0, y0, x1, y1] = detection.box_px;
    let side = (x1 - x0).max(y1 - y0).max(4.0);
    let w = params.uv_noise_box_fraction * side;
    let seen = stats.width_m.hypot(stats.height_m);
    let base = if seen > 0.0 { seen } else { size.prior_m };
    // Half of the centres around the mask centroid, half around the box centre.
    let (bu, bv) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    for (i, h) in out.iter_mut().enumerate() {
        let (u0, v0) = if i % 2 == 0 {
            (stats.cu, stats.cv)
        } else {
            (bu, bv)
        };
        let s =
            (base * (1.0 + params.size_spread * rng.uniform_f32())).clamp(size.min_m, size.max_m);
        // Behind the median mask depth by U(near, far) object sizes: the category's range.
        let (lo, hi) = size.depth_offset_sizes;
        *h = Hypothesis {
            u: u0 + rng.range(-w, w),
            v: v0 + rng.range(-w, w),
            z: stats.median_z + s * rng.range(lo, hi),
            s,
        };
    }
}
