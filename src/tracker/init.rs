//! Initialisation hypotheses from a 2D detection and its mask alone (paper §III-B.4): centres
//! around the mask's centre, depths behind its median surface depth, sizes around the
//! category prior. No ground truth anywhere.

use super::ObjectMask;
use crate::filter::Hypothesis;
use crate::filter::crop::DepthView;
use crate::rng::Rng;

/// How the first frame's hypotheses are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitParams {
    /// Hypotheses evaluated per initialisation step.
    pub hypotheses: usize,
    /// Filter steps run on the first frame after the hypotheses are scored.
    pub steps: usize,
    /// Distinct hypotheses the particles start from (several when the frame is ambiguous).
    pub modes: usize,
    /// Half-width of the uniform centre noise, as a fraction of the detection box side.
    pub uv_noise_box_fraction: f32,
    /// The object centre lies behind the median mask depth by U(lo, hi) object sizes.
    pub depth_offset_sizes: (f32, f32),
    /// The category's size prior (box diagonal) and its relative spread, metres.
    pub size_prior_m: f32,
    pub size_spread: f32,
    /// σ of the likelihood at initialisation (the reference's 0.1).
    pub likelihood_sigma: f32,
}

/// The centre, median depth and pixel count of the masked pixels with valid depth.
/// `histogram` is caller scratch of 4096 bins (1 mm … 8.2 m at 2 mm). Allocation-free.
pub fn mask_statistics(
    depth: DepthView<'_>,
    mask: &ObjectMask<'_>,
    histogram: &mut [u32],
) -> Option<(f32, f32, f32, usize)> {
    histogram.fill(0);
    let w = depth.width as usize;
    let [x0, y0, x1, y1] = mask.bbox_px;
    let (xa, ya) = (x0.floor().max(0.0) as usize, y0.floor().max(0.0) as usize);
    let xb = (x1.ceil().max(0.0) as usize).min(w);
    let yb = (y1.ceil().max(0.0) as usize).min(depth.height as usize);
    let (mut su, mut sv, mut n) = (0.0f64, 0.0f64, 0usize);
    for y in ya..yb {
        for x in xa..xb {
            let i = y * w + x;
            let d = depth.depth_mm[i];
            if mask.mask[i] != mask.id || d == 0 {
                continue;
            }
            su += x as f64;
            sv += y as f64;
            n += 1;
            histogram[((d / 2) as usize).min(histogram.len() - 1)] += 1;
        }
    }
    if n == 0 {
        return None;
    }
    let (mut acc, half) = (0usize, n.div_ceil(2));
    let mut median_mm = 0.0;
    for (b, &c) in histogram.iter().enumerate() {
        acc += c as usize;
        if acc >= half {
            median_mm = (b * 2 + 1) as f32;
            break;
        }
    }
    Some((
        (su / n as f64) as f32,
        (sv / n as f64) as f32,
        median_mm * 1e-3,
        n,
    ))
}

/// Draw `out.len()` hypotheses for a detection whose masked pixels are centred at `(cu, cv)`
/// with median depth `median_z`. Allocation-free.
pub fn draw_hypotheses(
    params: &InitParams,
    mask: &ObjectMask<'_>,
    (cu, cv, median_z): (f32, f32, f32),
    size_limits: (f32, f32),
    rng: &mut Rng,
    out: &mut [Hypothesis],
) {
    let [x0, y0, x1, y1] = mask.bbox_px;
    let side = (x1 - x0).max(y1 - y0).max(4.0);
    let w = params.uv_noise_box_fraction * side;
    // Half of the centres around the mask centroid, half around the box centre.
    let (bu, bv) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    for (i, h) in out.iter_mut().enumerate() {
        let (u0, v0) = if i % 2 == 0 { (cu, cv) } else { (bu, bv) };
        let s = (params.size_prior_m * (1.0 + params.size_spread * rng.normal(0.0, 1.0)))
            .clamp(size_limits.0, size_limits.1);
        let (lo, hi) = params.depth_offset_sizes;
        *h = Hypothesis {
            u: u0 + rng.range(-w, w),
            v: v0 + rng.range(-w, w),
            z: median_z + s * rng.range(lo, hi),
            s,
        };
    }
}
