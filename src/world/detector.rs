//! A simulated 2D detector: boxes and masks from the true instance masks, with the faults a real
//! detector makes (box jitter, eroded or dilated masks, ragged borders, occasional misses).
//!
//! The tracker is fed detections, never the truth, so the synthetic benchmarks need a detector
//! that fails like a real one. [`Detector::detect`] takes the true instance mask of a frame and
//! the target objects and produces, per object it finds, a [`FrameDetection`] and that detection's
//! pixels in a detection mask:
//!
//! - misses: an object is missed with a probability that grows as it gets occluded or small;
//!   objects under `min_px` visible pixels are never found;
//! - the box: the tight box of the true mask with Gaussian noise on each corner, proportional to
//!   the box size (a box-regression head);
//! - the mask: the true mask moved in or out by a whole number of pixels (erosion or dilation,
//!   random per detection) plus a smooth random border offset (ragged, wavy outlines), random
//!   flips of border pixels, and clipped to the box (a Mask R-CNN mask head pastes its mask
//!   inside the box);
//! - the score: high for clear views, lower for occluded ones.
//!
//! `det_id`s are numbered 1.. in the order of the targets; `track_id` is the true instance id
//! (the simulated detector carries the association a 2D tracker would give).
//!
//! Also here: [`erode`] and [`dilate`], binary morphology with the 4-connected cross, the same as
//! `scipy.ndimage.binary_erosion`/`binary_dilation` with the default structure and border value 0
//! (what the iCaps code applies to its masks).

use crate::Category;
use crate::dataset::ObjectAnnotation;
use crate::dataset::annotation::MASK_BACKGROUND;
use crate::frame::FrameDetection;
use crate::rng::Rng;
use serde::{Deserialize, Serialize};

/// One object the detector may find.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorTarget {
    /// The object's value in the true instance mask.
    pub instance_id: u8,
    pub category: Category,
    /// Visible pixels in this frame.
    pub visible_px: u32,
    /// Visible over unoccluded pixels, in `[0, 1]`.
    pub visible_fraction: f32,
}

impl From<&ObjectAnnotation> for DetectorTarget {
    fn from(a: &ObjectAnnotation) -> Self {
        DetectorTarget {
            instance_id: a.instance_id,
            category: a.category,
            visible_px: a.visible_px,
            visible_fraction: a.visible_fraction,
        }
    }
}

/// The faults of the simulated detector.
///
/// The [`Default`] resembles a Mask R-CNN-class segmenter on REAL275 (the NOCS and CASS
/// detections the paper's numbers rest on): a few per cent of clear objects missed, more when
/// occluded or small, boxes about 5 % of their size off, masks one to three pixels too large or
/// too small with wavy borders: a mean mask IoU with the truth of about 0.92 on objects 50–180 px
/// across (lower for smaller ones). The numbers are a judgement from the 28×28 mask head of
/// Mask R-CNN (about 2–4 px per mask cell on such objects), not a fit to published statistics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorFaults {
    /// Objects with fewer visible pixels are never detected.
    pub min_px: u32,
    /// Miss probability of a fully visible object of at least `small_px` pixels.
    pub miss_prob: f32,
    /// Added miss probability at full occlusion: `+ occluded_miss_prob · (1 − visible_fraction)`.
    pub occluded_miss_prob: f32,
    /// Below this many visible pixels an object counts as small.
    pub small_px: u32,
    /// Added miss probability of an object at `min_px`, falling linearly to 0 at `small_px`.
    pub small_miss_prob: f32,
    /// Standard deviation of each box corner, as a fraction of the box width (x) or height (y).
    pub box_jitter_frac: f32,
    /// The mask moves in or out by a uniform whole number of pixels in
    /// `[morph_min_px, morph_max_px]`…
    pub morph_min_px: u32,
    pub morph_max_px: u32,
    /// …outwards (dilation) with this probability, else inwards (erosion).
    pub dilate_prob: f32,
    /// Amplitude of a smooth random border offset that makes outlines wavy, pixels (0 = off).
    pub ragged_px: f32,
    /// Spacing of the nodes of that offset field along the border, pixels.
    pub ragged_cell_px: u32,
    /// Probability that a pixel on the mask border flips (in or out).
    pub border_flip_prob: f32,
    /// Whether the mask is clipped to the (jittered) box, as a mask head pasting into its box.
    pub clip_mask_to_box: bool,
    /// Score = `N(score_mean, score_sd) − score_occlusion_drop · (1 − visible_fraction)`,
    /// clamped to `[score_min, 1]`.
    pub score_mean: f32,
    pub score_sd: f32,
    pub score_occlusion_drop: f32,
    pub score_min: f32,
}

impl Default for DetectorFaults {
    fn default() -> Self {
        DetectorFaults {
            min_px: 100,
            miss_prob: 0.02,
            occluded_miss_prob: 0.5,
            small_px: 1500,
            small_miss_prob: 0.3,
            box_jitter_frac: 0.05,
            morph_min_px: 1,
            morph_max_px: 3,
            dilate_prob: 0.5,
            ragged_px: 2.0,
            ragged_cell_px: 10,
            border_flip_prob: 0.15,
            clip_mask_to_box: true,
            score_mean: 0.95,
            score_sd: 0.04,
            score_occlusion_drop: 0.3,
            score_min: 0.3,
        }
    }
}

impl DetectorFaults {
    /// A perfect detector: every object with at least one visible pixel is found, with its tight
    /// box, its exact mask and score 1.
    pub fn none() -> Self {
        DetectorFaults {
            min_px: 1,
            miss_prob: 0.0,
            occluded_miss_prob: 0.0,
            small_px: 0,
            small_miss_prob: 0.0,
            box_jitter_frac: 0.0,
            morph_min_px: 0,
            morph_max_px: 0,
            dilate_prob: 0.0,
            ragged_px: 0.0,
            ragged_cell_px: 8,
            border_flip_prob: 0.0,
            clip_mask_to_box: true,
            score_mean: 1.0,
            score_sd: 0.0,
            score_occlusion_drop: 0.0,
            score_min: 0.0,
        }
    }

    /// Check every parameter's range.
    ///
    /// # Errors
    /// [`DetectorError::InvalidParameter`] naming the first parameter out of range.
    pub fn validate(&self) -> Result<(), DetectorError> {
        fn check(ok: bool, name: &'static str, reason: &'static str) -> Result<(), DetectorError> {
            if ok {
                Ok(())
            } else {
                Err(DetectorError::InvalidParameter { name, reason })
            }
        }
        let prob = |p: f32| (0.0..=1.0).contains(&p);
        check(self.min_px >= 1, "min_px", "must be >= 1")?;
        check(prob(self.miss_prob), "miss_prob", "must be in [0, 1]")?;
        check(
            prob(self.occluded_miss_prob),
            "occluded_miss_prob",
            "must be in [0, 1]",
        )?;
        check(
            prob(self.small_miss_prob),
            "small_miss_prob",
            "must be in [0, 1]",
        )?;
        check(
            (0.0..0.5).contains(&self.box_jitter_frac),
            "box_jitter_frac",
            "must be in [0, 0.5)",
        )?;
        check(
            self.morph_min_px <= self.morph_max_px && self.morph_max_px <= 50,
            "morph_max_px",
            "needs morph_min_px <= morph_max_px <= 50",
        )?;
        check(prob(self.dilate_prob), "dilate_prob", "must be in [0, 1]")?;
        check(
            (0.0..=20.0).contains(&self.ragged_px),
            "ragged_px",
            "must be in [0, 20]",
        )?;
        check(self.ragged_cell_px >= 1, "ragged_cell_px", "must be >= 1")?;
        check(
            prob(self.border_flip_prob),
            "border_flip_prob",
            "must be in [0, 1]",
        )?;
        check(
            prob(self.score_mean) && self.score_sd >= 0.0 && prob(self.score_min),
            "score_mean",
            "needs score_mean and score_min in [0, 1] and score_sd >= 0",
        )?;
        check(
            prob(self.score_occlusion_drop),
            "score_occlusion_drop",
            "must be in [0, 1]",
        )
    }

    /// The probability that `target` is missed (0 or more visible pixels below `min_px`: 1).
    pub fn miss_probability(&self, target: &DetectorTarget) -> f32 {
        if target.visible_px < self.min_px {
            return 1.0;
        }
        let occluded = 1.0 - target.visible_fraction.clamp(0.0, 1.0);
        let small = if self.small_px > self.min_px && target.visible_px < self.small_px {
            (self.small_px - target.visible_px) as f32 / (self.small_px - self.min_px) as f32
        } else {
            0.0
        };
        (self.miss_prob + self.occluded_miss_prob * occluded + self.small_miss_prob * small)
            .clamp(0.0, 1.0)
    }
}

/// Why a detection could not be simulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DetectorError {
    /// A mask's length is not `width · height`.
    #[error("{which} holds {found} pixels, width × height is {expected}")]
    SizeMismatch {
        which: &'static str,
        expected: usize,
        found: usize,
    },
    /// A fault parameter is out of its range.
    #[error("detector faults: `{name}` {reason}")]
    InvalidParameter {
        name: &'static str,
        reason: &'static str,
    },
}

/// The simulated detector: its faults and its reusable per-object buffers.
#[derive(Debug, Clone)]
pub struct Detector {
    faults: DetectorFaults,
    /// Crop of the object's true mask (0/1), then of the faulty mask.
    crop: Vec<u8>,
    /// City-block distance to the background (inside) and to the object (outside), saturated.
    inside: Vec<u8>,
    outside: Vec<u8>,
    /// Nodes of the ragged-border offset field.
    nodes: Vec<f32>,
    /// Crop indices of the border pixels that flip.
    flips: Vec<u32>,
}

/// A window of the image: columns `u0..u1`, rows `v0..v1`.
#[derive(Debug, Clone, Copy)]
struct Window {
    u0: usize,
    v0: usize,
    u1: usize,
    v1: usize,
}

impl Window {
    fn width(&self) -> usize {
        self.u1 - self.u0
    }
    fn height(&self) -> usize {
        self.v1 - self.v0
    }
}

impl Detector {
    /// A detector with these faults.
    ///
    /// # Errors
    /// [`DetectorError::InvalidParameter`] if a fault parameter is out of range.
    pub fn new(faults: DetectorFaults) -> Result<Self, DetectorError> {
        faults.validate()?;
        Ok(Detector {
            faults,
            crop: Vec::new(),
            inside: Vec::new(),
            outside: Vec::new(),
            nodes: Vec::new(),
            flips: Vec::new(),
        })
    }

    /// The faults this detector simulates.
    pub fn faults(&self) -> &DetectorFaults {
        &self.faults
    }

    /// Detect `targets` in one frame.
    ///
    /// `truth` is the true instance mask (row-major, `width × height`, [`MASK_BACKGROUND`] where
    /// no object is). `detection_mask` (same size, caller-owned) receives each detection's
    /// `det_id` on its pixels and [`MASK_BACKGROUND`] elsewhere; where two faulty masks overlap
    /// the pixel goes to the object that is really there, else to the earlier detection. At most
    /// 254 detections. The per-object buffers are reused from call to call; the returned `Vec`
    /// is the only allocation once they have grown.
    ///
    /// # Errors
    /// [`DetectorError::SizeMismatch`] if a mask is not `width × height`.
    pub fn detect(
        &mut self,
        truth: &[u8],
        width: u32,
        height: u32,
        targets: &[DetectorTarget],
        rng: &mut Rng,
        detection_mask: &mut [u8],
    ) -> Result<Vec<FrameDetection>, DetectorError> {
        let (w, h) = (width as usize, height as usize);
        for (which, len) in [
            ("truth mask", truth.len()),
            ("detection mask", detection_mask.len()),
        ] {
            if len != w * h {
                return Err(DetectorError::SizeMismatch {
                    which,
                    expected: w * h,
                    found: len,
                });
            }
        }
        detection_mask.fill(MASK_BACKGROUND);
        let f = self.faults;
        let mut detections = Vec::new();
        for target in targets {
            if detections.len() >= usize::from(MASK_BACKGROUND - 1) {
                break;
            }
            let p_miss = f.miss_probability(target);
            if p_miss >= 1.0 || (p_miss > 0.0 && rng.chance(p_miss)) {
                continue;
            }
            let Some(tight) = bounding_window(truth, w, h, target.instance_id) else {
                continue;
            };
            let bbox = jitter_box(&f, tight, w, h, rng);
            let morph = draw_morph(&f, rng);
            let pad = morph.unsigned_abs() as usize + f.ragged_px.ceil() as usize + 2;
            let window = Window {
                u0: tight.u0.saturating_sub(pad),
                v0: tight.v0.saturating_sub(pad),
                u1: (tight.u1 + pad).min(w),
                v1: (tight.v1 + pad).min(h),
            };
            self.faulty_mask(truth, w, window, target.instance_id, morph, rng);
            if f.clip_mask_to_box {
                clip_to_box(&mut self.crop, window, &bbox);
            }
            if !self.crop.contains(&1) {
                continue;
            }
            let det_id = detections.len() as u8 + 1;
            let cw = window.width();
            for (row, v) in self.crop.chunks_exact(cw).zip(window.v0..window.v1) {
                for (&m, u) in row.iter().zip(window.u0..window.u1) {
                    let i = v * w + u;
                    if m != 0
                        && (detection_mask[i] == MASK_BACKGROUND || truth[i] == target.instance_id)
                    {
                        detection_mask[i] = det_id;
                    }
                }
            }
            let occluded = 1.0 - target.visible_fraction.clamp(0.0, 1.0);
            let noise = if f.score_sd > 0.0 {
                rng.normal(0.0, f.score_sd)
            } else {
                0.0
            };
            let score =
                (f.score_mean + noise - f.score_occlusion_drop * occluded).clamp(f.score_min, 1.0);
            detections.push(FrameDetection {
                mask_id: det_id,
                track_hint: Some(u32::from(target.instance_id)),
                category: target.category,
                box_px: bbox,
                score,
            });
        }
        Ok(detections)
    }

    /// Fill `self.crop` (the window's size) with the object's faulty mask (0/1): the true mask
    /// with its border moved by `morph` px (+ out, − in) plus the ragged offset field, then
    /// border flips.
    fn faulty_mask(
        &mut self,
        truth: &[u8],
        w: usize,
        window: Window,
        instance_id: u8,
        morph: i32,
        rng: &mut Rng,
    ) {
        let f = self.faults;
        let (cw, ch) = (window.width(), window.height());
        self.crop.clear();
        for v in window.v0..window.v1 {
            self.crop.extend(
                truth[v * w + window.u0..v * w + window.u1]
                    .iter()
                    .map(|&id| u8::from(id == instance_id)),
            );
        }
        let ragged = f.ragged_px > 0.0;
        if morph == 0 && !ragged && f.border_flip_prob <= 0.0 {
            return;
        }
        if morph != 0 || ragged {
            self.inside.clone_from(&self.crop);
            // The image border is not the object's border: a detector sees an object cut by
            // the frame edge up to that edge, so only the crop's own pixels are sources.
            distance_to_background(&mut self.inside, cw, ch, false);
            self.outside.clear();
            self.outside
                .extend(self.crop.iter().map(|&m| if m != 0 { 0 } else { 255 }));
            distance_to_foreground_in_place(&mut self.outside, cw, ch);
            let cell = f.ragged_cell_px.max(1) as usize;
            let (nw, nh) = (cw / cell + 2, ch / cell + 2);
            self.nodes.clear();
            if ragged {
                // Node offsets uniform in [−ragged_px, ragged_px].
                self.nodes
                    .extend((0..nw * nh).map(|_| f.ragged_px * rng.range(-1.0, 1.0)));
            }
            for v in 0..ch {
                for u in 0..cw {
                    let i = v * cw + u;
                    let mut offset = morph as f32;
                    if ragged {
                        offset += bilinear(&self.nodes, nw, u, v, cell);
                    }
                    // Inside pixels survive while deeper than the inward move; outside pixels
                    // join while nearer than the outward move (integer offsets are exactly
                    // erosion and dilation by the cross).
                    self.crop[i] = if self.crop[i] != 0 {
                        u8::from(f32::from(self.inside[i]) > -offset)
                    } else {
                        u8::from(f32::from(self.outside[i]) <= offset)
                    };
                }
            }
        }
        if f.border_flip_prob > 0.0 {
            self.flips.clear();
            for v in 0..ch {
                for u in 0..cw {
                    let i = v * cw + u;
                    let m = self.crop[i];
                    let border = (u > 0 && self.crop[i - 1] != m)
                        || (u + 1 < cw && self.crop[i + 1] != m)
                        || (v > 0 && self.crop[i - cw] != m)
                        || (v + 1 < ch && self.crop[i + cw] != m);
                    if border && rng.chance(f.border_flip_prob) {
                        self.flips.push(i as u32);
                    }
                }
            }
            for &i in &self.flips {
                self.crop[i as usize] ^= 1;
            }
        }
    }
}

/// The tight window of the pixels equal to `id`, if there are any.
fn bounding_window(mask: &[u8], w: usize, h: usize, id: u8) -> Option<Window> {
    let mut win: Option<Window> = None;
    for v in 0..h {
        let row = &mask[v * w..(v + 1) * w];
        let Some(first) = row.iter().position(|&m| m == id) else {
            continue;
        };
        let last = row.iter().rposition(|&m| m == id).unwrap_or(first);
        win = Some(match win {
            None => Window {
                u0: first,
                v0: v,
                u1: last + 1,
                v1: v + 1,
            },
            Some(b) => Window {
                u0: b.u0.min(first),
                v0: b.v0,
                u1: b.u1.max(last + 1),
                v1: v + 1,
            },
        });
    }
    win
}

/// The detection box: the tight box with Gaussian corner noise, clipped to the image and kept
/// at least one pixel wide and high.
fn jitter_box(f: &DetectorFaults, tight: Window, w: usize, h: usize, rng: &mut Rng) -> [f32; 4] {
    let [mut x0, mut y0, mut x1, mut y1] = [
        tight.u0 as f32,
        tight.v0 as f32,
        tight.u1 as f32,
        tight.v1 as f32,
    ];
    if f.box_jitter_frac > 0.0 {
        let sx = f.box_jitter_frac * (x1 - x0);
        let sy = f.box_jitter_frac * (y1 - y0);
        x0 += rng.normal(0.0, sx);
        y0 += rng.normal(0.0, sy);
        x1 += rng.normal(0.0, sx);
        y1 += rng.normal(0.0, sy);
    }
    let (w, h) = (w as f32, h as f32);
    let x0c = x0.clamp(0.0, w - 1.0);
    let y0c = y0.clamp(0.0, h - 1.0);
    [x0c, y0c, x1.clamp(x0c + 1.0, w), y1.clamp(y0c + 1.0, h)]
}

/// The signed whole-pixel border move of one detection (+ dilation, − erosion).
fn draw_morph(f: &DetectorFaults, rng: &mut Rng) -> i32 {
    if f.morph_max_px == 0 {
        return 0;
    }
    let span = (f.morph_max_px - f.morph_min_px) as usize + 1;
    let size = f.morph_min_px as i32 + rng.below(span) as i32;
    if f.dilate_prob > 0.0 && rng.chance(f.dilate_prob) {
        size
    } else {
        -size
    }
}

/// Clear the crop pixels whose centre lies outside the box (`[x0, x1) × [y0, y1)`, pixel `u`
/// covering `[u, u + 1)` as the box convention of [`FrameDetection::box_px`]).
fn clip_to_box(crop: &mut [u8], window: Window, bbox: &[f32; 4]) {
    let cw = window.width();
    for (row, v) in crop.chunks_exact_mut(cw).zip(window.v0..window.v1) {
        let cy = v as f32 + 0.5;
        let row_in = cy >= bbox[1] && cy < bbox[3];
        for (m, u) in row.iter_mut().zip(window.u0..window.u1) {
            let cx = u as f32 + 0.5;
            if !(row_in && cx >= bbox[0] && cx < bbox[2]) {
                *m = 0;
            }
        }
    }
}

/// Bilinear interpolation of a node grid (`nw` nodes a row, nodes every `cell` px) at `(u, v)`.
fn bilinear(nodes: &[f32], nw: usize, u: usize, v: usize, cell: usize) -> f32 {
    let (i, j) = (u / cell, v / cell);
    let tx = (u % cell) as f32 / cell as f32;
    let ty = (v % cell) as f32 / cell as f32;
    let at = |i: usize, j: usize| nodes[j * nw + i];
    let top = at(i, j) + tx * (at(i + 1, j) - at(i, j));
    let bottom = at(i, j + 1) + tx * (at(i + 1, j + 1) - at(i, j + 1));
    top + ty * (bottom - top)
}

/// In place: each nonzero pixel becomes its city-block (L1) distance to the nearest zero pixel
/// (saturating at 255); zero pixels stay 0. With `border_is_background` the outside of the image
/// counts as zero pixels (scipy's border value 0).
///
/// Two raster passes (Rosenfeld & Pfaltz) give the exact L1 distance, and erosion by `k` steps
/// of the 4-connected cross keeps exactly the pixels at distance > k.
fn distance_to_background(d: &mut [u8], w: usize, h: usize, border_is_background: bool) {
    for x in d.iter_mut() {
        *x = if *x != 0 { 255 } else { 0 };
    }
    chamfer_passes(d, w, h, if border_is_background { 1 } else { 255 });
}

/// In place on a buffer that holds 0 on the object and 255 elsewhere: each pixel becomes its
/// city-block distance to the nearest object pixel (saturating at 255; the outside of the image
/// holds no object). Dilation by `k` steps of the cross adds exactly the pixels at distance ≤ k.
fn distance_to_foreground_in_place(d: &mut [u8], w: usize, h: usize) {
    chamfer_passes(d, w, h, 255);
}

/// The two raster passes of the L1 distance transform. `outside_step` is the distance a border
/// pixel gets from beyond the image: 1 when the outside is a source, 255 when it is not.
fn chamfer_passes(d: &mut [u8], w: usize, h: usize, outside_step: u8) {
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let left = if u > 0 {
                d[i - 1].saturating_add(1)
            } else {
                outside_step
            };
            let up = if v > 0 {
                d[i - w].saturating_add(1)
            } else {
                outside_step
            };
            d[i] = d[i].min(left).min(up);
        }
    }
    for v in (0..h).rev() {
        for u in (0..w).rev() {
            let i = v * w + u;
            let right = if u + 1 < w {
                d[i + 1].saturating_add(1)
            } else {
                outside_step
            };
            let down = if v + 1 < h {
                d[i + w].saturating_add(1)
            } else {
                outside_step
            };
            d[i] = d[i].min(right).min(down);
        }
    }
}

fn check_mask_size(mask: &[u8], width: usize, height: usize) -> Result<(), DetectorError> {
    if mask.len() == width * height {
        Ok(())
    } else {
        Err(DetectorError::SizeMismatch {
            which: "mask",
            expected: width * height,
            found: mask.len(),
        })
    }
}

/// Erode a binary mask in place by `iterations` steps of the 4-connected cross.
///
/// Nonzero pixels are set; the result holds 1 and 0. Same result as
/// `scipy.ndimage.binary_erosion(mask, iterations=n)` (default cross structure, border value 0:
/// pixels at the image border erode from outside). O(pixels) for any `iterations`, via the
/// city-block distance transform; allocation-free.
///
/// # Errors
/// [`DetectorError::SizeMismatch`] if `mask.len() != width · height` (the mask is untouched).
pub fn erode(
    mask: &mut [u8],
    width: usize,
    height: usize,
    iterations: u32,
) -> Result<(), DetectorError> {
    check_mask_size(mask, width, height)?;
    binarise(mask);
    let mut left = iterations;
    while left > 0 {
        // Distances saturate at 255, so erode by at most 254 per transform.
        let step = left.min(254) as u8;
        distance_to_background(mask, width, height, true);
        for x in mask.iter_mut() {
            *x = u8::from(*x > step);
        }
        left -= u32::from(step);
    }
    Ok(())
}

/// Dilate a binary mask in place by `iterations` steps of the 4-connected cross.
///
/// Nonzero pixels are set; the result holds 1 and 0. Same result as
/// `scipy.ndimage.binary_dilation(mask, iterations=n)` (default cross structure, border value
/// 0). O(pixels) for any `iterations`; allocation-free.
///
/// # Errors
/// [`DetectorError::SizeMismatch`] if `mask.len() != width · height` (the mask is untouched).
pub fn dilate(
    mask: &mut [u8],
    width: usize,
    height: usize,
    iterations: u32,
) -> Result<(), DetectorError> {
    check_mask_size(mask, width, height)?;
    binarise(mask);
    let mut left = iterations;
    while left > 0 {
        let step = left.min(254) as u8;
        for x in mask.iter_mut() {
            *x = if *x != 0 { 0 } else { 255 };
        }
        distance_to_foreground_in_place(mask, width, height);
        for x in mask.iter_mut() {
            *x = u8::from(*x <= step);
        }
        left -= u32::from(step);
    }
    Ok(())
}

/// Map nonzero to 1.
fn binarise(mask: &mut [u8]) {
    for x in mask.iter_mut() {
        *x = u8::from(*x != 0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One step of the cross, the textbook way (border value 0 for erosion).
    fn erode_once(m: &[u8], w: usize, h: usize) -> Vec<u8> {
        let at = |u: isize, v: isize| {
            if u < 0 || v < 0 || u >= w as isize || v >= h as isize {
                0
            } else {
                m[v as usize * w + u as usize]
            }
        };
        (0..w * h)
            .map(|i| {
                let (u, v) = ((i % w) as isize, (i / w) as isize);
                let all = [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)]
                    .iter()
                    .all(|(du, dv)| at(u + du, v + dv) != 0);
                u8::from(all)
            })
            .collect()
    }

    fn dilate_once(m: &[u8], w: usize, h: usize) -> Vec<u8> {
        let at = |u: isize, v: isize| {
            u >= 0
                && v >= 0
                && u < w as isize
                && v < h as isize
                && m[v as usize * w + u as usize] != 0
        };
        (0..w * h)
            .map(|i| {
                let (u, v) = ((i % w) as isize, (i / w) as isize);
                let any = [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)]
                    .iter()
                    .any(|(du, dv)| at(u + du, v + dv));
                u8::from(any)
            })
            .collect()
    }

    #[test]
    fn erode_and_dilate_equal_iterated_cross_steps() {
        let (w, h) = (23, 17);
        let mut rng = Rng::new(4);
        for trial in 0..40 {
            // Random blobs: a few filled discs plus salt noise, touching the borders.
            let mut m = vec![0u8; w * h];
            for _ in 0..3 {
                let (cu, cv, r) = (
                    rng.range(0.0, w as f32),
                    rng.range(0.0, h as f32),
                    rng.range(1.0, 7.0),
                );
                for (i, x) in m.iter_mut().enumerate() {
                    let (du, dv) = ((i % w) as f32 - cu, (i / w) as f32 - cv);
                    if du * du + dv * dv <= r * r {
                        *x = 7;
                    }
                }
            }
            for x in m.iter_mut() {
                if rng.chance(0.05) {
                    *x = 1 - u8::from(*x != 0);
                }
            }
            let iterations = trial % 6;
            let (mut want_e, mut want_d) = (m.clone(), m.clone());
            for x in want_e.iter_mut().chain(want_d.iter_mut()) {
                *x = u8::from(*x != 0);
            }
            for _ in 0..iterations {
                want_e = erode_once(&want_e, w, h);
                want_d = dilate_once(&want_d, w, h);
            }
            let (mut e, mut d) = (m.clone(), m);
            erode(&mut e, w, h, iterations as u32).unwrap();
            dilate(&mut d, w, h, iterations as u32).unwrap();
            assert_eq!(e, want_e, "erosion by {iterations}");
            assert_eq!(d, want_d, "dilation by {iterations}");
        }
        // Past the 255 saturation: a 600-px-long bar dilates by 300 exactly.
        let (w, h) = (700, 1);
        let mut m = vec![0u8; w];
        m[350] = 1;
        dilate(&mut m, w, h, 300).unwrap();
        assert_eq!(m.iter().filter(|&&x| x == 1).count(), 601);
        assert!(erode(&mut m, w, 2, 1).is_err());
    }

    /// A 640×480 frame with `n` random filled ellipses of realistic REAL275 sizes (semi-axes
    /// 25–90 px), instance ids 1..=n; later ellipses occlude earlier ones.
    fn scene(rng: &mut Rng, n: u8) -> (Vec<u8>, Vec<DetectorTarget>) {
        let (w, h) = (640usize, 480usize);
        let mut mask = vec![MASK_BACKGROUND; w * h];
        let mut full = vec![0u32; usize::from(n) + 1];
        for id in 1..=n {
            let (cu, cv) = (rng.range(80.0, 560.0), rng.range(80.0, 400.0));
            let (a, b) = (rng.range(25.0, 90.0), rng.range(25.0, 90.0));
            let (s, c) = rng.range(0.0, std::f32::consts::PI).sin_cos();
            for (i, m) in mask.iter_mut().enumerate() {
                let (du, dv) = ((i % w) as f32 - cu, (i / w) as f32 - cv);
                let (x, y) = (c * du + s * dv, -s * du + c * dv);
                if (x / a).powi(2) + (y / b).powi(2) <= 1.0 {
                    *m = id;
                    full[usize::from(id)] += 1;
                }
            }
        }
        let targets = (1..=n)
            .map(|id| {
                let visible = mask.iter().filter(|&&m| m == id).count() as u32;
                DetectorTarget {
                    instance_id: id,
                    category: Category::ALL[usize::from(id) % 6],
                    visible_px: visible,
                    visible_fraction: visible as f32 / full[usize::from(id)] as f32,
                }
            })
            .collect();
        (mask, targets)
    }

    /// The instance the simulated detector saw (its track hint).
    fn instance(d: &FrameDetection) -> u8 {
        d.track_hint.and_then(|t| u8::try_from(t).ok()).unwrap()
    }

    fn iou(truth: &[u8], id: u8, det: &[u8], det_id: u8) -> f32 {
        let (mut inter, mut union) = (0u32, 0u32);
        for (&t, &d) in truth.iter().zip(det) {
            let (a, b) = (t == id, d == det_id);
            inter += u32::from(a && b);
            union += u32::from(a || b);
        }
        inter as f32 / union as f32
    }

    #[test]
    fn no_faults_reproduce_the_truth_exactly() {
        let mut rng = Rng::new(1);
        let (truth, targets) = scene(&mut rng, 4);
        let mut det = Detector::new(DetectorFaults::none()).unwrap();
        let mut out = vec![0u8; truth.len()];
        let dets = det
            .detect(&truth, 640, 480, &targets, &mut rng, &mut out)
            .unwrap();
        let present: Vec<_> = targets.iter().filter(|t| t.visible_px > 0).collect();
        assert_eq!(dets.len(), present.len());
        for (k, (d, t)) in dets.iter().zip(&present).enumerate() {
            assert_eq!(d.mask_id as usize, k + 1);
            assert_eq!(d.track_hint, Some(u32::from(t.instance_id)));
            assert_eq!(d.category, t.category);
            assert_eq!(d.score, 1.0);
            let tight = bounding_window(&truth, 640, 480, t.instance_id).unwrap();
            assert_eq!(
                d.box_px,
                [
                    tight.u0 as f32,
                    tight.v0 as f32,
                    tight.u1 as f32,
                    tight.v1 as f32
                ]
            );
        }
        // The detection mask is the truth with instance ids renumbered to det ids.
        for (&t, &o) in truth.iter().zip(&out) {
            let want = dets
                .iter()
                .find(|d| d.track_hint == Some(u32::from(t)))
                .map_or(MASK_BACKGROUND, |d| d.mask_id);
            assert_eq!(o, want);
        }
    }

    #[test]
    fn default_faults_give_a_realistic_mask_iou_and_boxes_around_the_masks() {
        let mut rng = Rng::new(2);
        let mut det = Detector::new(DetectorFaults::default()).unwrap();
        let mut out = vec![0u8; 640 * 480];
        let (mut ious, mut inside_true) = (Vec::new(), Vec::new());
        for _ in 0..30 {
            let (truth, targets) = scene(&mut rng, 3);
            let dets = det
                .detect(&truth, 640, 480, &targets, &mut rng, &mut out)
                .unwrap();
            for d in &dets {
                ious.push(iou(&truth, instance(d), &out, d.mask_id));
                // Fraction of the true mask inside the detection box.
                let [x0, y0, x1, y1] = d.box_px;
                let (mut n, mut inside) = (0u32, 0u32);
                for (i, &t) in truth.iter().enumerate() {
                    if t == instance(d) {
                        n += 1;
                        let (cx, cy) = ((i % 640) as f32 + 0.5, (i / 640) as f32 + 0.5);
                        inside += u32::from(cx >= x0 && cx < x1 && cy >= y0 && cy < y1);
                    }
                }
                inside_true.push(inside as f32 / n as f32);
                // The detection mask lies inside its box (the mask is clipped to it).
                for (i, &o) in out.iter().enumerate() {
                    if o == d.mask_id {
                        let (cx, cy) = ((i % 640) as f32 + 0.5, (i / 640) as f32 + 0.5);
                        assert!(cx >= x0 && cx < x1 && cy >= y0 && cy < y1);
                    }
                }
            }
        }
        assert!(ious.len() > 60, "{} detections", ious.len());
        let mean = ious.iter().sum::<f32>() / ious.len() as f32;
        assert!((0.75..0.97).contains(&mean), "mean mask IoU {mean}");
        // Not a constant: the faults vary per detection.
        let min = ious.iter().copied().fold(1.0, f32::min);
        assert!(min < mean - 0.05, "min IoU {min}, mean {mean}");
        let mean_inside = inside_true.iter().sum::<f32>() / inside_true.len() as f32;
        println!(
            "{} detections: mask IoU mean {mean}, min {min}; box holds {mean_inside} of the truth",
            ious.len()
        );
        assert!(
            mean_inside > 0.93,
            "boxes hold {mean_inside} of the true mask on average"
        );
    }

    #[test]
    fn miss_rates_follow_the_parameters() {
        let faults = DetectorFaults {
            miss_prob: 0.2,
            occluded_miss_prob: 0.4,
            small_px: 1000,
            small_miss_prob: 0.5,
            min_px: 100,
            ..DetectorFaults::none()
        };
        let mut det = Detector::new(faults).unwrap();
        // A 40×40 square of instance 1.
        let (w, h) = (64usize, 64usize);
        let mut truth = vec![MASK_BACKGROUND; w * h];
        for v in 10..50 {
            truth[v * w + 10..v * w + 50].fill(1);
        }
        let mut out = vec![0u8; w * h];
        let mut rng = Rng::new(6);
        let trials = 4000;
        let mut rate = |visible_px: u32, visible_fraction: f32| {
            let t = DetectorTarget {
                instance_id: 1,
                category: Category::Mug,
                visible_px,
                visible_fraction,
            };
            let found: usize = (0..trials)
                .map(|_| {
                    det.detect(&truth, 64, 64, &[t], &mut rng, &mut out)
                        .unwrap()
                        .len()
                })
                .sum();
            1.0 - found as f64 / trials as f64
        };
        // Binomial standard error at p ≈ 0.5 over 4000 trials: 0.008; bounds are 4σ.
        for (px, vf, want) in [
            (1600, 1.0, 0.2),
            (1600, 0.5, 0.2 + 0.4 * 0.5),
            (550, 1.0, 0.2 + 0.5 * 0.5),
            (99, 1.0, 1.0),
        ] {
            let got = rate(px, vf);
            assert!(
                (got - want).abs() < 0.032,
                "{px} px, {vf}: miss rate {got} vs {want}"
            );
        }
    }

    #[test]
    fn detection_is_deterministic_by_seed() {
        let mut rng = Rng::new(3);
        let (truth, targets) = scene(&mut rng, 4);
        let run = |seed| {
            let mut det = Detector::new(DetectorFaults::default()).unwrap();
            let mut out = vec![0u8; truth.len()];
            let d = det
                .detect(&truth, 640, 480, &targets, &mut Rng::new(seed), &mut out)
                .unwrap();
            (d, out)
        };
        assert_eq!(run(10), run(10));
        assert_ne!(run(10).1, run(11).1);
    }

    #[test]
    fn bad_sizes_and_parameters_are_errors() {
        let mut det = Detector::new(DetectorFaults::default()).unwrap();
        let e = det
            .detect(&[0; 10], 4, 4, &[], &mut Rng::new(0), &mut [0; 16])
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "truth mask holds 10 pixels, width × height is 16"
        );
        let bad = DetectorFaults {
            morph_min_px: 3,
            morph_max_px: 1,
            ..DetectorFaults::default()
        };
        assert!(Detector::new(bad).is_err());
        let json = serde_json::to_string(&DetectorFaults::default()).unwrap();
        assert_eq!(
            serde_json::from_str::<DetectorFaults>(&json).unwrap(),
            DetectorFaults::default()
        );
    }
}
