//! The tabletop detector: the support plane by RANSAC, the pixels standing on it, grouped
//! into clusters by 4-connected components with a depth-jump threshold.
//!
//! Why image components and not Euclidean clustering in 3D: on an organised depth image the
//! pixel grid already is the neighbourhood structure, so one flood fill over the object pixels
//! (O(pixels), a fixed queue, no k-d tree or voxel hash to build per frame) finds the clusters;
//! the depth-jump test (a ratio of the depth, since the depth noise and the metric size of a
//! pixel both grow with it) splits objects that touch in the image but stand apart in depth,
//! which is the only case where a 3D distance would decide differently.
//!
//! An object comes apart into fragments (a mug's handle behind a depth jump, a shallow bowl's
//! far and near rims), and parts of it fall in the plane band or have no depth (a bowl's floor,
//! a laptop's keyboard behind dropouts). Fragments join by their footprints on the table
//! (overlapping, or nearly touching where they touch in the image or where an enclosed region
//! lies between them), and a mask takes the undecided and slightly raised regions it touches
//! whose footprint lies within its own. On the generated scenes (`tests/tabletop.rs`) every
//! unoccluded target gets IoU ≥ 0.7.

use super::plane::{self, Plane};
use crate::Category;
use crate::frame::{DepthFrame, FrameDetection, MAX_DETECTIONS, NO_DETECTION};
use crate::geometry::Intrinsics;
use crate::rng::Rng;
use nalgebra::Vector3;
use std::fmt;

/// Fragments of at least [`FRAGMENT_PX`] pixels measured per frame (further ones are dropped
/// as noise; a table holds far fewer).
const MAX_CANDIDATES: usize = 1024;

/// Connected fragments smaller than this are noise and dropped before merging, pixels.
const FRAGMENT_PX: u32 = 20;

/// Fewest valid depth samples worth fitting a plane to.
const MIN_SAMPLES: usize = 30;

/// Component label of object pixels whose cluster was dropped (too small, or no room).
const REJECTED: u16 = u16::MAX;

/// The tracked plane is kept while it explains at least this share of the samples it explained
/// when it was fitted (and [`TabletopParams::min_plane_fraction`]); otherwise RANSAC refits.
const KEEP_PLANE_RATIO: f32 = 0.95;

/// Fragments whose pixels come within this many pixels along a row or a column touch in the
/// image (the cleaning's opening removes up to a 2-pixel seam between them).
const ADJACENT_PX: usize = 3;

/// Fragments that touch in the image join when their footprints on the table are at most this
/// far apart, metres (a mug's handle and its body). The scene generator keeps separate objects'
/// bounding discs at least 2 cm apart; half of that leaves room for the footprint's error.
const MERGE_GAP_M: f64 = 0.01;

/// A plane-band pixel at least this fraction of `plane_inlier_m` above the plane may belong to
/// an object standing over it (a bowl's floor, a laptop's base): 4 mm with the default band,
/// twice the table's depth noise at 1 m, so few table pixels qualify on their own.
const RAISED_FRACTION: f32 = 0.4;

/// A region of undecided and raised pixels joins a mask only when at least 1/this of its pixels
/// has depth, so that it is judged by its 3D footprint. The emitter's shadow band beside an
/// object has depth only on the mixed pixels along the object's outline (12 % measured beside a
/// bottle, whose footprint then holds it) and stays out; a laptop's keyboard behind its
/// dropouts has 17–25 % in one view, 30–52 % in others, a bowl's floor 90 %
/// (`tests/tabletop.rs`).
const MIN_DEPTH_FRACTION: u32 = 6;

/// Most groups of fragments one enclosed region may touch and still bridge two of them (the
/// floor of a bowl touches its two rims, and maybe a neighbour through a dropout band).
const BRIDGE_GROUPS: usize = 4;

/// Slack of the footprint containment test for such a region, metres.
const ENCLOSED_SLACK_M: f64 = 0.01;

/// The detector's parameters, SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TabletopParams {
    /// A point within this distance of the plane is a plane inlier, metres.
    pub plane_inlier_m: f32,
    /// Object points stand at least this high above the plane, metres (≥ `plane_inlier_m`;
    /// lower points count as table).
    pub min_height_m: f32,
    /// Object points stand at most this high above the plane, metres (higher is background,
    /// e.g. a person or a shelf).
    pub max_height_m: f32,
    /// Smallest cluster kept, pixels of the full-resolution image.
    pub min_cluster_px: u32,
    /// Pixel stride of the depth samples the plane is fitted to (in both directions).
    pub stride_px: u32,
    /// RANSAC hypotheses per refit.
    pub ransac_iterations: u32,
    /// Seed of the RANSAC sampling (each frame draws from `Rng::derive(seed, [frame index])`,
    /// so a frame replays bit for bit).
    pub seed: u64,
    /// Neighbouring object pixels belong to one cluster when their depths differ by at most
    /// this fraction of the nearer depth.
    pub depth_jump_ratio: f32,
    /// The plane must explain at least this fraction of the valid samples, or the frame has no
    /// table.
    pub min_plane_fraction: f32,
    /// A cluster keeps the previous frame's track hint when its centroid moved at most this
    /// far, metres (camera frame).
    pub track_gate_m: f32,
}

impl Default for TabletopParams {
    fn default() -> Self {
        TabletopParams {
            plane_inlier_m: 0.01,
            min_height_m: 0.01,
            max_height_m: 0.5,
            min_cluster_px: 200,
            stride_px: 8,
            ransac_iterations: 150,
            seed: 0x7AB1E,
            depth_jump_ratio: 0.05,
            min_plane_fraction: 0.15,
            track_gate_m: 0.1,
        }
    }
}

impl TabletopParams {
    /// Check ranges and cross-field rules.
    ///
    /// # Errors
    /// [`DetectError::InvalidParams`] naming the field.
    pub fn validate(&self) -> Result<(), DetectError> {
        let bad = |key, reason| Err(DetectError::InvalidParams { key, reason });
        let positive = |x: f32| x.is_finite() && x > 0.0;
        if !positive(self.plane_inlier_m) {
            return bad("plane_inlier_m", "must be a positive distance");
        }
        if !(self.min_height_m.is_finite() && self.min_height_m >= self.plane_inlier_m) {
            return bad("min_height_m", "must be at least plane_inlier_m");
        }
        if !(self.max_height_m.is_finite() && self.max_height_m > self.min_height_m) {
            return bad("max_height_m", "must exceed min_height_m");
        }
        if self.min_cluster_px == 0 {
            return bad("min_cluster_px", "must be at least 1");
        }
        if self.stride_px == 0 {
            return bad("stride_px", "must be at least 1");
        }
        if !positive(self.depth_jump_ratio) {
            return bad("depth_jump_ratio", "must be positive");
        }
        if !(self.min_plane_fraction > 0.0 && self.min_plane_fraction <= 1.0) {
            return bad("min_plane_fraction", "must be in (0, 1]");
        }
        if !positive(self.track_gate_m) {
            return bad("track_gate_m", "must be a positive distance");
        }
        Ok(())
    }
}

/// Why the detector cannot run on a frame. Copy and allocation-free, for the hot path.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum DetectError {
    /// A parameter is out of range (at construction).
    #[error("tabletop detector: {key} {reason}")]
    InvalidParams {
        key: &'static str,
        reason: &'static str,
    },
    /// The image has more pixels than the detector was built for.
    #[error(
        "tabletop detector: an image of {got_px} pixels exceeds the {capacity_px} it was built for"
    )]
    FrameTooLarge { capacity_px: usize, got_px: usize },
    /// The depth buffer's length is not the intrinsics' image size.
    #[error("tabletop detector: {got_px} depth pixels for a {expected_px}-pixel camera")]
    SizeMismatch { expected_px: usize, got_px: usize },
}

/// What a frame gave: proposals, or the reason there are none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// A plane was found (`plane_tracked`: the previous frame's plane still explained the image,
    /// no RANSAC was needed) and `proposals` clusters stand on it.
    Detected {
        proposals: usize,
        plane_tracked: bool,
    },
    /// Too few pixels have depth to fit a plane.
    NoDepth { valid_samples: usize },
    /// No plane explains [`TabletopParams::min_plane_fraction`] of the depth samples.
    NoPlane { best_inlier_fraction: f32 },
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Outcome::Detected {
                proposals,
                plane_tracked,
            } => write!(
                f,
                "{proposals} proposals on the {} plane",
                if plane_tracked { "tracked" } else { "refitted" }
            ),
            Outcome::NoDepth { valid_samples } => write!(
                f,
                "no detections: only {valid_samples} depth samples (need {MIN_SAMPLES})"
            ),
            Outcome::NoPlane {
                best_inlier_fraction,
            } => write!(
                f,
                "no detections: no support plane (the best explains {:.0} % of the depth samples)",
                best_inlier_fraction * 100.0
            ),
        }
    }
}

/// A set of categories (a bit per [`Category::index`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CategorySet(u8);

impl CategorySet {
    /// The set of `categories`.
    pub fn of(categories: &[Category]) -> CategorySet {
        CategorySet(categories.iter().fold(0, |s, c| s | 1 << c.index()))
    }

    /// Its categories, in [`Category::ALL`] order. Allocation-free.
    pub fn categories(self) -> heapless::Vec<Category, 6> {
        Category::ALL
            .into_iter()
            .filter(|c| self.0 & (1 << c.index()) != 0)
            .collect()
    }
}

/// Which proposals become the frame's detections.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Selection {
    /// Every proposal, all labelled with the category the user names.
    Category(Category),
    /// Every proposal, each labelled with the one of these categories its shape is likeliest
    /// to be ([`super::labels`]; the detector needs a model, [`TabletopDetector::set_labels`]).
    /// A proposal too small to measure is left out.
    Categories(CategorySet),
    /// Only the proposal at `index` (0-based, in the detector's order along the table),
    /// labelled `category`; none when the frame has fewer proposals.
    Cluster { index: usize, category: Category },
}

/// What each pixel of the last frame was taken for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelClass {
    /// No depth, or no plane to measure it against.
    Unknown,
    /// Within `plane_inlier_m` of the plane.
    Plane,
    /// Between `min_height_m` and `max_height_m` above the plane, kept after cleaning (it may
    /// still belong to a cluster too small to propose).
    Object,
    /// Below the plane (the floor beyond the table's edge, its sides).
    Below,
    /// Anything else: too high, between the plane band and `min_height_m`, or speckle removed
    /// by the cleaning.
    Other,
}

/// Whether a pixel of class `class` at `height_m` above the plane may belong to an object the
/// height test missed: undecided ([`PixelClass::Unknown`], [`PixelClass::Other`] no higher than
/// `max_m`) or a plane-band pixel at least `raised_m` above the plane.
fn joinable(class: PixelClass, height_m: f32, raised_m: f32, max_m: f32) -> bool {
    match class {
        PixelClass::Unknown => true,
        PixelClass::Other => height_m <= max_m,
        PixelClass::Plane => height_m >= raised_m,
        PixelClass::Object | PixelClass::Below => false,
    }
}

/// One object candidate standing on the plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proposal {
    /// Its value in [`TabletopDetector::proposal_mask`]: the index in the order + 1.
    pub mask_id: u8,
    /// `[x0, y0, x1, y1]` of the mask, pixels, inclusive-exclusive.
    pub box_px: [f32; 4],
    /// Mask pixels.
    pub pixels: u32,
    /// Mean of the cluster's back-projected points, camera frame, metres.
    pub centroid_m: Vector3<f32>,
    /// Height of its highest point above the plane, metres.
    pub height_m: f32,
    /// The centroid's coordinate along the table (the camera's x axis projected onto the
    /// plane), metres: the proposals' order.
    pub along_table_m: f32,
    /// Same number as the previous frame's cluster whose centroid it matched (within
    /// `track_gate_m`), a fresh one otherwise.
    pub track_hint: u32,
    /// Size-based confidence `pixels / (pixels + min_cluster_px)`, in `[0.5, 1)`.
    pub score: f32,
}

/// A fragment being measured (before merging and ordering); camera frame, metres.
#[derive(Debug, Clone, Copy)]
struct Cluster {
    /// Component label in `component`.
    label: u16,
    /// Index of the fragment it was merged into (its own index when none).
    group: u16,
    pixels: u32,
    sum_m: Vector3<f64>,
    /// Σ |p|², for the in-plane spread.
    sum_sq_m2: f64,
    /// Σ h and Σ h² of the points' heights above the plane.
    sum_h: f64,
    sum_h2: f64,
    /// Highest point above the plane.
    height_m: f32,
}

impl Cluster {
    fn empty(label: u16) -> Self {
        Cluster {
            label,
            group: 0,
            pixels: 0,
            sum_m: Vector3::zeros(),
            sum_sq_m2: 0.0,
            sum_h: 0.0,
            sum_h2: 0.0,
            height_m: 0.0,
        }
    }

    fn add(&mut self, p: &Vector3<f32>, height_m: f32) {
        let q = p.cast::<f64>();
        let h = height_m as f64;
        self.pixels += 1;
        self.sum_m += q;
        self.sum_sq_m2 += q.norm_squared();
        self.sum_h += h;
        self.sum_h2 += h * h;
        self.height_m = self.height_m.max(height_m);
    }

    fn absorb(&mut self, other: &Cluster) {
        self.pixels += other.pixels;
        self.sum_m += other.sum_m;
        self.sum_sq_m2 += other.sum_sq_m2;
        self.sum_h += other.sum_h;
        self.sum_h2 += other.sum_h2;
        self.height_m = self.height_m.max(other.height_m);
    }

    /// The footprint on the table: the in-plane centroid (camera frame, the normal component
    /// removed) and radius √2 × the points' in-plane RMS distance from it (exact for a uniform
    /// disc), metres. `normal` is the plane's unit normal.
    fn footprint(&self, normal: &Vector3<f64>) -> (Vector3<f64>, f64) {
        let m = self.pixels.max(1) as f64;
        let mean = self.sum_m / m;
        let h = normal.dot(&mean);
        let trace = self.sum_sq_m2 / m - mean.norm_squared();
        let normal_var = self.sum_h2 / m - (self.sum_h / m).powi(2);
        let radius = (2.0 * (trace - normal_var).max(0.0)).sqrt();
        (mean - normal * h, radius)
    }
}

/// The tabletop detector (see the module docs). Every buffer is allocated at construction for
/// a maximum image size; [`TabletopDetector::detect`] allocates nothing.
pub struct TabletopDetector {
    params: TabletopParams,
    capacity_px: usize,
    /// Back-projected depth samples of the plane fit, camera frame.
    samples: Box<[Vector3<f32>]>,
    classes: Box<[PixelClass]>,
    /// Per pixel its height above the plane, metres (0 where no depth).
    heights_m: Box<[f32]>,
    /// Eroded object mask of the cleaning (1 = object).
    eroded: Box<[u8]>,
    /// Per pixel its cluster's label, 0 where none, [`REJECTED`] for dropped clusters.
    component: Box<[u16]>,
    /// Flood-fill queue: the pixels of the cluster being filled.
    queue: Box<[u32]>,
    proposal_mask: Box<[u8]>,
    /// Fragments being measured and merged (capacity [`MAX_CANDIDATES`], never exceeded).
    candidates: Vec<Cluster>,
    /// Per fragment index its footprint (in-plane centroid, radius; metres), then per group
    /// root its group's footprint.
    footprints: Box<[(Vector3<f64>, f64)]>,
    /// Per group root the sums of its group while [`TabletopDetector::merge`] joins them.
    group_sums: Box<[Cluster]>,
    proposals: heapless::Vec<Proposal, MAX_DETECTIONS>,
    /// The previous frame's proposals' centroids and track hints.
    previous: heapless::Vec<(Vector3<f32>, u32), MAX_DETECTIONS>,
    next_hint: u32,
    /// The last plane and the fraction of the samples it explained when fitted.
    plane: Option<(Plane, f32)>,
    /// Size of the last image, pixels.
    size: (u32, u32),
    /// The shape classifier of [`Selection::Categories`].
    labels: Option<super::labels::LabelModel>,
}

impl TabletopDetector {
    /// A detector for images of at most `max_width × max_height` pixels (any shape with that
    /// many pixels or fewer).
    ///
    /// # Errors
    /// [`DetectError::InvalidParams`] when `params` fail [`TabletopParams::validate`].
    pub fn new(
        params: TabletopParams,
        max_width: u32,
        max_height: u32,
    ) -> Result<Self, DetectError> {
        params.validate()?;
        let n = max_width as usize * max_height as usize;
        let stride = params.stride_px as usize;
        let max_samples =
            (max_width as usize).div_ceil(stride) * (max_height as usize).div_ceil(stride);
        Ok(TabletopDetector {
            params,
            capacity_px: n,
            // Sized for the maximum image's shape; an image of fewer pixels but an odd shape
            // (far narrower, far taller) may have more grid points, and samples the first ones.
            samples: vec![Vector3::zeros(); max_samples].into_boxed_slice(),
            classes: vec![PixelClass::Unknown; n].into_boxed_slice(),
            heights_m: vec![0.0; n].into_boxed_slice(),
            eroded: vec![0; n].into_boxed_slice(),
            component: vec![0; n].into_boxed_slice(),
            queue: vec![0; n].into_boxed_slice(),
            proposal_mask: vec![NO_DETECTION; n].into_boxed_slice(),
            candidates: Vec::with_capacity(MAX_CANDIDATES),
            footprints: vec![(Vector3::zeros(), 0.0); MAX_CANDIDATES].into_boxed_slice(),
            group_sums: vec![Cluster::empty(0); MAX_CANDIDATES].into_boxed_slice(),
            proposals: heapless::Vec::new(),
            previous: heapless::Vec::new(),
            next_hint: 0,
            plane: None,
            size: (0, 0),
            labels: None,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &TabletopParams {
        &self.params
    }

    /// The last frame's plane, if it had one.
    pub fn plane(&self) -> Option<Plane> {
        self.plane.map(|(p, _)| p)
    }

    /// The last frame's proposals, in order along the table.
    pub fn proposals(&self) -> &[Proposal] {
        &self.proposals
    }

    /// The last frame's proposal masks: per pixel the [`Proposal::mask_id`], [`NO_DETECTION`]
    /// where none (row-major, the last image's size).
    pub fn proposal_mask(&self) -> &[u8] {
        &self.proposal_mask[..self.pixels()]
    }

    /// What each pixel of the last frame was taken for (row-major, the last image's size).
    pub fn pixel_classes(&self) -> &[PixelClass] {
        &self.classes[..self.pixels()]
    }

    /// Forget the tracked plane and the track hints (a new sequence starts).
    pub fn reset(&mut self) {
        self.plane = None;
        self.previous.clear();
    }

    fn pixels(&self) -> usize {
        self.size.0 as usize * self.size.1 as usize
    }

    /// Find the plane and the proposals of one depth image (u16 mm, row-major, 0 = no data)
    /// taken with camera `k`; `frame_index` seeds the RANSAC draw. The results are in
    /// [`TabletopDetector::proposals`], [`TabletopDetector::proposal_mask`] and
    /// [`TabletopDetector::pixel_classes`]. Allocation-free; called once per frame on the
    /// capture thread.
    ///
    /// # Errors
    /// [`DetectError::FrameTooLarge`] or [`DetectError::SizeMismatch`]; the previous results
    /// are then left as they were.
    pub fn propose(
        &mut self,
        depth_mm: &[u16],
        k: &Intrinsics,
        frame_index: u64,
    ) -> Result<Outcome, DetectError> {
        let n = k.pixel_count();
        if n > self.capacity_px {
            return Err(DetectError::FrameTooLarge {
                capacity_px: self.capacity_px,
                got_px: n,
            });
        }
        if depth_mm.len() != n {
            return Err(DetectError::SizeMismatch {
                expected_px: n,
                got_px: depth_mm.len(),
            });
        }
        self.size = (k.width, k.height);
        self.proposals.clear();
        self.proposal_mask[..n].fill(NO_DETECTION);
        self.classes[..n].fill(PixelClass::Unknown);
        self.heights_m[..n].fill(0.0);

        let count = self.sample(depth_mm, k);
        if count < MIN_SAMPLES {
            self.reset();
            return Ok(Outcome::NoDepth {
                valid_samples: count,
            });
        }
        let (plane, plane_tracked) = match self.fit_plane(count, frame_index) {
            Ok(found) => found,
            Err(best_inlier_fraction) => {
                self.reset();
                return Ok(Outcome::NoPlane {
                    best_inlier_fraction,
                });
            }
        };
        self.classify(depth_mm, k, &plane);
        self.clean(k.width as usize, k.height as usize);
        self.cluster(depth_mm, k, &plane);
        self.merge(depth_mm, k, &plane);
        self.order_and_track(depth_mm, k, &plane);
        Ok(Outcome::Detected {
            proposals: self.proposals.len(),
            plane_tracked,
        })
    }

    /// Run [`TabletopDetector::propose`] on the frame's depth and camera and make the selected
    /// proposals its detections and detection mask, replacing what was there (with no plane or
    /// no depth the frame ends up with no detections). Allocation-free; called once per frame
    /// on the capture thread.
    ///
    /// # Errors
    /// As [`TabletopDetector::propose`]; the frame's detections are then cleared as well.
    pub fn detect(
        &mut self,
        frame: &mut DepthFrame,
        selection: Selection,
    ) -> Result<Outcome, DetectError> {
        let k = *frame.intrinsics();
        let result = self.propose(frame.depth_mm(), &k, frame.index);
        frame.reset_detections();
        frame.detection_mask_mut().fill(NO_DETECTION);
        let outcome = result?;
        let (keep, category) = match selection {
            Selection::Category(c) => (None, c),
            Selection::Cluster { index, category } => match self.proposals.get(index) {
                Some(p) => (Some(p.mask_id), category),
                None => return Ok(outcome),
            },
            Selection::Categories(set) => {
                self.detect_labelled(frame, set);
                return Ok(outcome);
            }
        };
        let mask = frame.detection_mask_mut();
        for (out, &id) in mask.iter_mut().zip(self.proposal_mask.iter()) {
            if id != NO_DETECTION && keep.is_none_or(|k| k == id) {
                *out = id;
            }
        }
        for p in &self.proposals {
            if keep.is_none_or(|k| k == p.mask_id) {
                // At most MAX_DETECTIONS proposals, the frame's capacity: the push cannot fail.
                let _ = frame.detections.push(FrameDetection {
                    category,
                    box_px: p.box_px,
                    score: p.score,
                    mask_id: p.mask_id,
                    track_hint: Some(p.track_hint),
                });
            }
        }
        Ok(outcome)
    }

    /// Use `model` to label the proposals of a [`Selection::Categories`].
    pub fn set_labels(&mut self, model: super::labels::LabelModel) {
        self.labels = Some(model);
    }

    /// The category and posterior of proposal `p` among `allowed` (the last frame's depth
    /// and plane), `None` without a model or plane, or for a cluster too small to measure.
    pub fn label(
        &self,
        p: &Proposal,
        depth_mm: &[u16],
        k: &Intrinsics,
        allowed: &[Category],
    ) -> Option<(Category, f32)> {
        let model = self.labels.as_ref()?;
        let (plane, _) = self.plane?;
        let n = k.pixel_count();
        let mask = &self.proposal_mask[..n];
        let f = super::labels::measure(depth_mm, mask, p.mask_id, p.box_px, k, &plane)?;
        model.classify(&f, allowed)
    }

    /// The proposals as detections, each labelled by its shape among `set`.
    fn detect_labelled(&mut self, frame: &mut DepthFrame, set: CategorySet) {
        let allowed = set.categories();
        let k = *frame.intrinsics();
        for i in 0..self.proposals.len() {
            let p = self.proposals[i];
            let Some((category, posterior)) = self.label(&p, frame.depth_mm(), &k, &allowed) else {
                continue;
            };
            let _ = frame.detections.push(FrameDetection {
                category,
                box_px: p.box_px,
                score: p.score * posterior,
                mask_id: p.mask_id,
                track_hint: Some(p.track_hint),
            });
        }
        let mut kept = [false; 256];
        for d in &frame.detections {
            kept[d.mask_id as usize] = true;
        }
        let n = k.pixel_count();
        let mask = frame.detection_mask_mut();
        for (out, &id) in mask.iter_mut().zip(&self.proposal_mask[..n]) {
            if id != NO_DETECTION && kept[id as usize] {
                *out = id;
            }
        }
    }

    /// Back-project every `stride_px`-th pixel with depth into `samples`; returns their number.
    fn sample(&mut self, depth_mm: &[u16], k: &Intrinsics) -> usize {
        let (w, h) = (k.width as usize, k.height as usize);
        let stride = self.params.stride_px as usize;
        let mut count = 0;
        for v in (stride / 2..h).step_by(stride) {
            for u in (stride / 2..w).step_by(stride) {
                let d = depth_mm[v * w + u];
                if d > 0 && count < self.samples.len() {
                    let p = k.backproject(u as f32, v as f32, d as f32 * 1e-3);
                    self.samples[count] = p.coords;
                    count += 1;
                }
            }
        }
        count
    }

    /// The plane of this frame: the previous one refined while it still explains the samples,
    /// else a RANSAC refit (with the previous as its first hypothesis), refined by least
    /// squares. `Err(best inlier fraction)` when no plane explains enough.
    fn fit_plane(&mut self, count: usize, frame_index: u64) -> Result<(Plane, bool), f32> {
        let samples = &self.samples[..count];
        let tol = self.params.plane_inlier_m;
        let fraction = |p: &Plane| plane::count_inliers(p, samples, tol) as f32 / count as f32;
        let polish = |p: Plane| {
            // Two rounds in the inlier band: a wider band would pull the plane up onto flat
            // object parts just above it (a laptop's base stands 1–2 cm high).
            let once = plane::refine(&p, samples, tol).unwrap_or(p);
            plane::refine(&once, samples, tol).unwrap_or(once)
        };
        let mut first = None;
        if let Some((previous, previous_fraction)) = self.plane {
            let tracked = polish(previous);
            let f = fraction(&tracked);
            if f >= self.params.min_plane_fraction && f >= KEEP_PLANE_RATIO * previous_fraction {
                self.plane = Some((tracked, f));
                return Ok((tracked, true));
            }
            first = Some(tracked);
        }
        let mut rng = Rng::derive(self.params.seed, &[frame_index]);
        let Some((found, _)) =
            plane::ransac(samples, first, self.params.ransac_iterations, tol, &mut rng)
        else {
            return Err(0.0);
        };
        let fitted = polish(found);
        let f = fraction(&fitted);
        if f < self.params.min_plane_fraction {
            return Err(f);
        }
        self.plane = Some((fitted, f));
        Ok((fitted, false))
    }

    /// Label every pixel by its height above the plane.
    fn classify(&mut self, depth_mm: &[u16], k: &Intrinsics, plane: &Plane) {
        let (w, h) = (k.width as usize, k.height as usize);
        let p = &self.params;
        let n = plane.normal;
        for v in 0..h {
            // height = z · (n · ((u − cx)/fx, (v − cy)/fy, 1)) + d
            let row = n.y * (v as f32 - k.cy) / k.fy + n.z;
            for u in 0..w {
                let i = v * w + u;
                let d = depth_mm[i];
                if d == 0 {
                    continue;
                }
                let z = d as f32 * 1e-3;
                let height = z * (n.x * (u as f32 - k.cx) / k.fx + row) + plane.offset_m;
                self.heights_m[i] = height;
                self.classes[i] = if height.abs() <= p.plane_inlier_m {
                    PixelClass::Plane
                } else if height < 0.0 {
                    PixelClass::Below
                } else if height >= p.min_height_m && height <= p.max_height_m {
                    PixelClass::Object
                } else {
                    PixelClass::Other
                };
            }
        }
    }

    /// A 3×3 morphological opening of the object pixels: speckle and one-pixel bridges (noise
    /// at the plane's edge, flying pixels at depth edges) become [`PixelClass::Other`].
    fn clean(&mut self, w: usize, h: usize) {
        let is_object = |c: &[PixelClass], x: usize, y: usize| c[y * w + x] == PixelClass::Object;
        for y in 0..h {
            for x in 0..w {
                let inside = x > 0 && y > 0 && x + 1 < w && y + 1 < h;
                let all = inside
                    && (y - 1..=y + 1)
                        .all(|yy| (x - 1..=x + 1).all(|xx| is_object(&self.classes, xx, yy)));
                self.eroded[y * w + x] = all as u8;
            }
        }
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if self.classes[i] != PixelClass::Object {
                    continue;
                }
                let (x0, x1) = (x.saturating_sub(1), (x + 1).min(w - 1));
                let (y0, y1) = (y.saturating_sub(1), (y + 1).min(h - 1));
                let kept = (y0..=y1).any(|yy| (x0..=x1).any(|xx| self.eroded[yy * w + xx] != 0));
                if !kept {
                    self.classes[i] = PixelClass::Other;
                }
            }
        }
    }

    /// Flood-fill the object pixels into fragments (4-neighbours whose depths differ by at
    /// most `depth_jump_ratio` of the nearer), measure those of at least [`FRAGMENT_PX`] pixels
    /// into `candidates` and label the rest [`REJECTED`].
    fn cluster(&mut self, depth_mm: &[u16], k: &Intrinsics, plane: &Plane) {
        let (w, h) = (k.width as usize, k.height as usize);
        let n = w * h;
        self.component[..n].fill(0);
        self.candidates.clear();
        let ratio = self.params.depth_jump_ratio;
        for seed in 0..n {
            if self.classes[seed] != PixelClass::Object || self.component[seed] != 0 {
                continue;
            }
            let room = self.candidates.len() < self.candidates.capacity();
            let label = if room {
                self.candidates.len() as u16 + 1
            } else {
                REJECTED
            };
            self.component[seed] = label;
            self.queue[0] = seed as u32;
            let (mut head, mut tail) = (0usize, 1usize);
            let mut c = Cluster::empty(label);
            while head < tail {
                let i = self.queue[head] as usize;
                head += 1;
                let (x, y) = (i % w, i / w);
                let z = depth_mm[i] as f32;
                let p = k.backproject(x as f32, y as f32, z * 1e-3).coords;
                c.add(&p, plane.height_m(&p));
                let mut visit = |j: usize, queue: &mut [u32], component: &mut [u16]| {
                    if self.classes[j] == PixelClass::Object && component[j] == 0 {
                        let zj = depth_mm[j] as f32;
                        if (z - zj).abs() <= ratio * z.min(zj) {
                            component[j] = label;
                            queue[tail] = j as u32;
                            tail += 1;
                        }
                    }
                };
                if x > 0 {
                    visit(i - 1, &mut self.queue, &mut self.component);
                }
                if x + 1 < w {
                    visit(i + 1, &mut self.queue, &mut self.component);
                }
                if y > 0 {
                    visit(i - w, &mut self.queue, &mut self.component);
                }
                if y + 1 < h {
                    visit(i + w, &mut self.queue, &mut self.component);
                }
            }
            if label == REJECTED || c.pixels < FRAGMENT_PX {
                for &j in &self.queue[..tail] {
                    self.component[j as usize] = REJECTED;
                }
            } else {
                // Within capacity (checked above): no reallocation.
                self.candidates.push(c);
            }
        }
    }

    /// Merge fragments that are parts of one object, in two tests on their footprints on the
    /// table ([`Cluster::footprint`]):
    /// - overlap: objects stand apart on the table, so two fragments whose in-plane centroids
    ///   are closer than the sum of their footprint radii are parts of one object (a bottle's
    ///   cap and body, a mug's inside seen over its rim, a laptop's screen and keyboard);
    /// - contact: fragments that touch in the image (within [`ADJACENT_PX`]) and whose
    ///   footprints are at most [`MERGE_GAP_M`] apart (a mug's handle, split from the body by
    ///   a depth jump or the cleaning's seam, has a footprint beside the body's, not over it);
    /// - bridge: fragments joined by an enclosed region ([`TabletopDetector::bridge`]).
    ///
    /// Merged fragments share the first fragment's `group`.
    fn merge(&mut self, depth_mm: &[u16], k: &Intrinsics, plane: &Plane) {
        let count = self.candidates.len();
        let n = plane.normal.cast::<f64>();
        for (i, c) in self.candidates.iter_mut().enumerate() {
            c.group = i as u16;
            self.footprints[i] = c.footprint(&n);
            self.group_sums[i] = *c;
        }
        for i in 0..count {
            for j in i + 1..count {
                let ((ci, ri), (cj, rj)) = (self.footprints[i], self.footprints[j]);
                if (ci - cj).norm() < ri + rj {
                    self.union(i, j);
                }
            }
        }
        let (w, h) = (k.width as usize, k.height as usize);
        let fragment = |label: u16| (label != 0 && label != REJECTED).then(|| label as usize - 1);
        for y in 0..h {
            for x in 0..w {
                let Some(a) = fragment(self.component[y * w + x]) else {
                    continue;
                };
                for d in 1..=ADJACENT_PX {
                    for (ok, j) in [(x + d < w, y * w + x + d), (y + d < h, (y + d) * w + x)] {
                        let Some(b) = ok.then(|| fragment(self.component[j])).flatten() else {
                            continue;
                        };
                        if b == a || self.root(a) == self.root(b) {
                            continue;
                        }
                        let ((ca, ra), (cb, rb)) = (self.footprints[a], self.footprints[b]);
                        if (ca - cb).norm() - ra - rb <= MERGE_GAP_M {
                            self.union(a, b);
                        }
                    }
                }
            }
        }
        self.bridge(depth_mm, k, plane);
        // Fold every fragment into its group's root (roots come first: a root's index is the
        // smallest of its group).
        for i in 0..count {
            let r = self.root(i);
            self.candidates[i].group = r as u16;
            if r != i {
                let c = self.candidates[i];
                self.candidates[r].absorb(&c);
                self.candidates[i].pixels = 0;
            }
        }
    }

    /// Join fragments that an enclosed region lies between: a 4-connected region of
    /// [`joinable`] pixels that touches fragments of two to [`BRIDGE_GROUPS`] groups and has
    /// depth on at least 1/[`MIN_DEPTH_FRACTION`] of its pixels joins two of those groups when
    /// their footprints are at most [`MERGE_GAP_M`] apart (as for fragments in contact:
    /// separate objects stand farther apart) and the region's footprint lies within the two
    /// groups' joint footprint (centroid inside its
    /// disc, radius no larger, with [`ENCLOSED_SLACK_M`] slack). A shallow bowl seen from above
    /// splits into its far rim and its near rim with its floor, in the plane band, between
    /// them. Uses `eroded` as the visited marks.
    fn bridge(&mut self, depth_mm: &[u16], k: &Intrinsics, plane: &Plane) {
        let (w, h) = (k.width as usize, k.height as usize);
        let n = w * h;
        let raised_m = RAISED_FRACTION * self.params.plane_inlier_m;
        let max_m = self.params.max_height_m;
        let normal = plane.normal.cast::<f64>();
        self.eroded[..n].fill(0);
        let fragment = |label: u16| (label != 0 && label != REJECTED).then(|| label as usize - 1);
        for seed in 0..n {
            let open = |i: usize| {
                self.eroded[i] == 0
                    && self.component[i] == 0
                    && joinable(self.classes[i], self.heights_m[i], raised_m, max_m)
            };
            if !open(seed) {
                continue;
            }
            let (x, y) = (seed % w, seed / w);
            let next_to_fragment = [
                (x > 0, seed.wrapping_sub(1)),
                (x + 1 < w, seed + 1),
                (y > 0, seed.wrapping_sub(w)),
                (y + 1 < h, seed + w),
            ]
            .iter()
            .any(|&(ok, j)| ok && fragment(self.component[j]).is_some());
            if !next_to_fragment {
                continue;
            }
            self.eroded[seed] = 1;
            self.queue[0] = seed as u32;
            let (mut head, mut tail) = (0usize, 1usize);
            // The first fragment touched of each group; `crowded` once more groups are.
            let mut touched = [0usize; BRIDGE_GROUPS];
            let (mut count, mut crowded) = (0usize, false);
            let mut region = Cluster::empty(0);
            while head < tail {
                let i = self.queue[head] as usize;
                head += 1;
                let (x, y) = (i % w, i / w);
                if depth_mm[i] != 0 {
                    let p = k.backproject(x as f32, y as f32, depth_mm[i] as f32 * 1e-3);
                    region.add(&p.coords, self.heights_m[i]);
                }
                for (ok, j) in [
                    (x > 0, i.wrapping_sub(1)),
                    (x + 1 < w, i + 1),
                    (y > 0, i.wrapping_sub(w)),
                    (y + 1 < h, i + w),
                ] {
                    if !ok {
                        continue;
                    }
                    if let Some(f) = fragment(self.component[j]) {
                        let r = self.root(f);
                        if !touched[..count].iter().any(|&g| self.root(g) == r) {
                            if count < touched.len() {
                                touched[count] = f;
                                count += 1;
                            } else {
                                crowded = true;
                            }
                        }
                    } else if self.eroded[j] == 0
                        && self.component[j] == 0
                        && joinable(self.classes[j], self.heights_m[j], raised_m, max_m)
                    {
                        self.eroded[j] = 1;
                        self.queue[tail] = j as u32;
                        tail += 1;
                    }
                }
            }
            if crowded || count < 2 || region.pixels * MIN_DEPTH_FRACTION < tail as u32 {
                continue;
            }
            let (centre, radius) = region.footprint(&normal);
            let slack = ENCLOSED_SLACK_M;
            for (ia, &a) in touched[..count].iter().enumerate() {
                for &b in &touched[ia + 1..count] {
                    let (group_a, group_b) = (self.group(a), self.group(b));
                    let (ca, ra) = group_a.footprint(&normal);
                    let (cb, rb) = group_b.footprint(&normal);
                    let mut both = group_a;
                    both.absorb(&group_b);
                    let (cab, rab) = both.footprint(&normal);
                    if (ca - cb).norm() - ra - rb <= MERGE_GAP_M
                        && (centre - cab).norm() <= rab + slack
                        && radius <= rab + slack
                    {
                        self.union(a, b);
                    }
                }
            }
        }
    }

    /// The sums of fragment `i`'s group so far (before [`TabletopDetector::merge`] folds it).
    fn group(&self, i: usize) -> Cluster {
        self.group_sums[self.root(i)]
    }

    /// Join the groups of fragments `i` and `j` under the smaller root index.
    fn union(&mut self, i: usize, j: usize) {
        let (gi, gj) = (self.root(i), self.root(j));
        if gi != gj {
            let (lo, hi) = (gi.min(gj), gi.max(gj));
            self.candidates[hi].group = lo as u16;
            let absorbed = self.group_sums[hi];
            self.group_sums[lo].absorb(&absorbed);
        }
    }

    /// The root of fragment `i`'s group (union-find without path compression: a few hundred
    /// fragments at most).
    fn root(&self, mut i: usize) -> usize {
        while self.candidates[i].group as usize != i {
            i = self.candidates[i].group as usize;
        }
        i
    }

    /// Keep the largest [`MAX_DETECTIONS`] groups of at least `min_cluster_px` pixels, order
    /// them along the table, write the proposal mask (with the masks cleaned: holes filled, a
    /// one-pixel rim of undecided pixels added), and give them their track hints.
    fn order_and_track(&mut self, depth_mm: &[u16], k: &Intrinsics, plane: &Plane) {
        // Fragment label → its group root's index; read before the sort reorders them.
        let mut mask_of_label = [NO_DETECTION; MAX_CANDIDATES + 1];
        let mut root_of_label = [u16::MAX; MAX_CANDIDATES + 1];
        for c in self.candidates.iter() {
            root_of_label[c.label as usize] = c.group;
        }
        let roots = &mut self.candidates[..];
        roots.sort_unstable_by(|a, b| b.pixels.cmp(&a.pixels).then(a.label.cmp(&b.label)));
        let min_px = self.params.min_cluster_px;
        let kept = roots
            .iter()
            .take(MAX_DETECTIONS)
            .take_while(|c| c.pixels >= min_px)
            .count();
        // The camera's x axis projected onto the plane: "left to right along the table".
        let nrm = plane.normal;
        let x_axis = Vector3::x() - nrm * nrm.x;
        let axis = if x_axis.norm() > 1e-3 {
            x_axis.normalize()
        } else {
            (Vector3::y() - nrm * nrm.y).normalize()
        };
        let n64 = nrm.cast::<f64>();
        for c in &roots[..kept] {
            // The group's footprint, now that its fragments are absorbed into the root.
            self.footprints[c.group as usize] = c.footprint(&n64);
            let centroid_m = (c.sum_m / c.pixels as f64).cast::<f32>();
            // `kept` ≤ MAX_DETECTIONS, the capacity.
            let _ = self.proposals.push(Proposal {
                mask_id: 0,
                box_px: [0.0; 4],
                pixels: 0,
                centroid_m,
                height_m: c.height_m,
                along_table_m: axis.dot(&centroid_m),
                // Carries the group's root index until the track hints are assigned.
                track_hint: c.group as u32,
                score: 0.0,
            });
        }
        self.proposals
            .sort_unstable_by(|a, b| a.along_table_m.total_cmp(&b.along_table_m));
        let mut mask_of_root = [NO_DETECTION; MAX_CANDIDATES + 1];
        let mut mask_footprints = [(Vector3::zeros(), 0.0); MAX_DETECTIONS];
        for (i, p) in self.proposals.iter_mut().enumerate() {
            mask_of_root[p.track_hint as usize] = i as u8 + 1;
            mask_footprints[i] = self.footprints[p.track_hint as usize];
            p.mask_id = i as u8 + 1;
        }
        for (label, root) in root_of_label.iter().enumerate() {
            if *root != u16::MAX {
                mask_of_label[label] = mask_of_root[*root as usize];
            }
        }
        let n = self.pixels();
        for (out, &label) in self.proposal_mask[..n].iter_mut().zip(&self.component[..n]) {
            if label != 0 && label != REJECTED {
                *out = mask_of_label[label as usize];
            }
        }
        self.join_enclosed(depth_mm, k, plane, &mask_footprints);
        self.refine_masks(k);
        self.assign_track_hints();
    }

    /// Give each mask the regions it encloses that the height test missed: 4-connected
    /// regions of [`joinable`] pixels (undecided, or raised plane-band pixels at least
    /// [`RAISED_FRACTION`] of the band above the plane) that touch the mask, have depth on at
    /// least 1/[`MIN_DEPTH_FRACTION`] of their pixels, and whose footprint on the table lies
    /// within the mask's (`mask_footprints`, per mask id − 1: the centroid inside the mask's
    /// disc and the radius no larger, with [`ENCLOSED_SLACK_M`] slack) and within no other
    /// touched mask's. A shallow bowl's floor and a
    /// laptop's keyboard seen from above lie within the plane band; the table around an object
    /// is far wider than the object's footprint and stays out.
    fn join_enclosed(
        &mut self,
        depth_mm: &[u16],
        k: &Intrinsics,
        plane: &Plane,
        mask_footprints: &[(Vector3<f64>, f64); MAX_DETECTIONS],
    ) {
        let (w, h) = (k.width as usize, k.height as usize);
        let n = w * h;
        let raised_m = RAISED_FRACTION * self.params.plane_inlier_m;
        let max_m = self.params.max_height_m;
        let normal = plane.normal.cast::<f64>();
        // `component` now marks the pixels visited by this pass (1), the fragments are written.
        self.component[..n].fill(0);
        let (classes, heights, mask) = (&self.classes, &self.heights_m, &mut self.proposal_mask);
        let joinable = |i: usize| joinable(classes[i], heights[i], raised_m, max_m);
        for seed in 0..n {
            if self.component[seed] != 0 || mask[seed] != NO_DETECTION || !joinable(seed) {
                continue;
            }
            let (x, y) = (seed % w, seed / w);
            let next_to_mask = (x > 0 && mask[seed - 1] != NO_DETECTION)
                || (x + 1 < w && mask[seed + 1] != NO_DETECTION)
                || (y > 0 && mask[seed - w] != NO_DETECTION)
                || (y + 1 < h && mask[seed + w] != NO_DETECTION);
            if !next_to_mask {
                continue;
            }
            self.component[seed] = 1;
            self.queue[0] = seed as u32;
            let (mut head, mut tail) = (0usize, 1usize);
            // Bit `id − 1` for every mask id touched (ids ≤ MAX_DETECTIONS = 32).
            let mut touched = 0u64;
            let mut region = Cluster::empty(0);
            while head < tail {
                let i = self.queue[head] as usize;
                head += 1;
                let (x, y) = (i % w, i / w);
                if depth_mm[i] != 0 {
                    let p = k.backproject(x as f32, y as f32, depth_mm[i] as f32 * 1e-3);
                    region.add(&p.coords, heights[i]);
                }
                for (ok, j) in [
                    (x > 0, i.wrapping_sub(1)),
                    (x + 1 < w, i + 1),
                    (y > 0, i.wrapping_sub(w)),
                    (y + 1 < h, i + w),
                ] {
                    if !ok {
                        continue;
                    }
                    if mask[j] != NO_DETECTION {
                        touched |= 1 << (mask[j] - 1);
                    } else if self.component[j] == 0 && joinable(j) {
                        self.component[j] = 1;
                        self.queue[tail] = j as u32;
                        tail += 1;
                    }
                }
            }
            if region.pixels * MIN_DEPTH_FRACTION < tail as u32 {
                continue;
            }
            let (centre, radius) = region.footprint(&normal);
            let mut owner = None;
            let mut owners = 0;
            for (m, &(mask_centre, mask_radius)) in mask_footprints.iter().enumerate() {
                let within = (centre - mask_centre).norm() <= mask_radius + ENCLOSED_SLACK_M
                    && radius <= mask_radius + ENCLOSED_SLACK_M;
                if touched & (1 << m) != 0 && within {
                    owner = Some(m as u8 + 1);
                    owners += 1;
                }
            }
            if let (Some(id), 1) = (owner, owners) {
                for &j in &self.queue[..tail] {
                    mask[j as usize] = id;
                }
            }
        }
    }

    /// Clean the proposal masks: fill each mask's holes (pixels inside its box that its
    /// outline encloses, e.g. a bowl's inside at table height, dropouts), then add the
    /// undecided pixels ([`PixelClass::Unknown`], [`PixelClass::Other`]) next to a mask (the
    /// silhouette's flying pixels and edge dropouts); then measure box, pixels and score.
    fn refine_masks(&mut self, k: &Intrinsics) {
        let (w, h) = (k.width as usize, k.height as usize);
        let mask = &mut self.proposal_mask;
        // Boxes of the masks as they stand.
        let mut boxes = [(usize::MAX, usize::MAX, 0usize, 0usize); MAX_DETECTIONS];
        for y in 0..h {
            for x in 0..w {
                let id = mask[y * w + x];
                if id != NO_DETECTION {
                    let b = &mut boxes[id as usize - 1];
                    *b = (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y));
                }
            }
        }
        for (m, &(x0, y0, x1, y1)) in boxes.iter().enumerate().take(self.proposals.len()) {
            let id = m as u8 + 1;
            // Flood the box from its border through pixels not of this mask; what stays
            // unreached and is not another mask is a hole.
            for y in y0..=y1 {
                self.eroded[y * w + x0..=y * w + x1].fill(0);
            }
            let mut tail = 0usize;
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let border = x == x0 || x == x1 || y == y0 || y == y1;
                    let i = y * w + x;
                    if border && mask[i] != id {
                        self.eroded[i] = 1;
                        self.queue[tail] = i as u32;
                        tail += 1;
                    }
                }
            }
            let mut head = 0usize;
            while head < tail {
                let i = self.queue[head] as usize;
                head += 1;
                let (x, y) = (i % w, i / w);
                for (ok, j) in [
                    (x > x0, i.wrapping_sub(1)),
                    (x < x1, i + 1),
                    (y > y0, i.wrapping_sub(w)),
                    (y < y1, i + w),
                ] {
                    if ok && self.eroded[j] == 0 && mask[j] != id {
                        self.eroded[j] = 1;
                        self.queue[tail] = j as u32;
                        tail += 1;
                    }
                }
            }
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let i = y * w + x;
                    if self.eroded[i] == 0 && mask[i] == NO_DETECTION {
                        mask[i] = id;
                    }
                }
            }
        }
        // One-pixel rim: undecided pixels with a 4-neighbour in exactly one mask join it. The
        // decisions read `eroded` (a copy of the ids before the rim), so the rim is one pixel.
        self.eroded[..w * h].copy_from_slice(&mask[..w * h]);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if self.eroded[i] != NO_DETECTION
                    || !matches!(self.classes[i], PixelClass::Unknown | PixelClass::Other)
                {
                    continue;
                }
                let mut found = NO_DETECTION;
                let mut conflict = false;
                for (ok, j) in [
                    (x > 0, i.wrapping_sub(1)),
                    (x + 1 < w, i + 1),
                    (y > 0, i.wrapping_sub(w)),
                    (y + 1 < h, i + w),
                ] {
                    if ok && self.eroded[j] != NO_DETECTION {
                        conflict |= found != NO_DETECTION && found != self.eroded[j];
                        found = self.eroded[j];
                    }
                }
                if found != NO_DETECTION && !conflict {
                    mask[i] = found;
                }
            }
        }
        let mut stats = [(usize::MAX, usize::MAX, 0usize, 0usize, 0u32); MAX_DETECTIONS];
        for y in 0..h {
            for x in 0..w {
                let id = mask[y * w + x];
                if id != NO_DETECTION {
                    let b = &mut stats[id as usize - 1];
                    *b = (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y), b.4 + 1);
                }
            }
        }
        let min_px = self.params.min_cluster_px;
        for (p, &(x0, y0, x1, y1, count)) in self.proposals.iter_mut().zip(&stats) {
            p.box_px = [x0 as f32, y0 as f32, x1 as f32 + 1.0, y1 as f32 + 1.0];
            p.pixels = count;
            p.score = count as f32 / (count + min_px) as f32;
        }
    }

    /// Greedy nearest-centroid matching to the previous frame's proposals within
    /// `track_gate_m`; unmatched proposals get fresh hints.
    fn assign_track_hints(&mut self) {
        const PAIRS: usize = MAX_DETECTIONS * MAX_DETECTIONS;
        let mut pairs = [(0.0f32, 0u8, 0u8); PAIRS];
        let mut count = 0;
        for (i, p) in self.proposals.iter().enumerate() {
            for (j, (c, _)) in self.previous.iter().enumerate() {
                let d = (p.centroid_m - c).norm();
                if d <= self.params.track_gate_m {
                    pairs[count] = (d, i as u8, j as u8);
                    count += 1;
                }
            }
        }
        let pairs = &mut pairs[..count];
        pairs.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2).cmp(&(b.1, b.2))));
        let mut matched_now = [false; MAX_DETECTIONS];
        let mut matched_before = [false; MAX_DETECTIONS];
        for &(_, i, j) in pairs.iter() {
            let (i, j) = (i as usize, j as usize);
            if !matched_now[i] && !matched_before[j] {
                matched_now[i] = true;
                matched_before[j] = true;
                self.proposals[i].track_hint = self.previous[j].1;
            }
        }
        for (i, p) in self.proposals.iter_mut().enumerate() {
            if !matched_now[i] {
                p.track_hint = self.next_hint;
                self.next_hint = self.next_hint.wrapping_add(1);
            }
        }
        self.previous.clear();
        for p in &self.proposals {
            // Same capacity as `proposals`.
            let _ = self.previous.push((p.centroid_m, p.track_hint));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: u32 = 160;
    const H: u32 = 120;

    fn camera() -> Intrinsics {
        Intrinsics {
            fx: 150.0,
            fy: 150.0,
            cx: 79.5,
            cy: 59.5,
            width: W,
            height: H,
        }
    }

    /// A table 1 m in front of the camera, facing it, with two boxes 10 cm high (depth 900 mm)
    /// at columns 20..50 and 100..140, rows 40..80, and a 3×3 speck in between.
    fn table_frame() -> DepthFrame {
        let mut f = DepthFrame::new(W, H);
        f.set_intrinsics(camera()).unwrap();
        let depth = f.depth_mm_mut();
        for v in 0..H as usize {
            for u in 0..W as usize {
                let on_box =
                    (40..80).contains(&v) && ((20..50).contains(&u) || (100..140).contains(&u));
                let speck = (60..63).contains(&v) && (70..73).contains(&u);
                depth[v * W as usize + u] = if on_box || speck { 900 } else { 1000 };
            }
        }
        f
    }

    fn detector() -> TabletopDetector {
        TabletopDetector::new(TabletopParams::default(), W, H).unwrap()
    }

    #[test]
    fn boxes_on_a_table_become_two_ordered_proposals() {
        let mut d = detector();
        let mut f = table_frame();
        f.push_detection(FrameDetection {
            category: Category::Bowl,
            box_px: [0.0; 4],
            score: 1.0,
            mask_id: 9,
            track_hint: None,
        })
        .unwrap();
        let outcome = d
            .detect(&mut f, Selection::Category(Category::Can))
            .unwrap();
        assert_eq!(
            outcome,
            Outcome::Detected {
                proposals: 2,
                plane_tracked: false
            }
        );
        let plane = d.plane().unwrap();
        assert!(
            plane.normal.dot(&-Vector3::z()) > 0.9999,
            "{:?}",
            plane.normal
        );
        assert!((plane.offset_m - 1.0).abs() < 1e-3);
        assert_eq!(f.detections.len(), 2, "the old detection is replaced");
        let [a, b] = [f.detections[0], f.detections[1]];
        assert_eq!((a.mask_id, b.mask_id), (1, 2));
        assert_eq!(a.category, Category::Can);
        // Left box first (along the table = the camera's x axis here).
        assert_eq!(a.box_px, [20.0, 40.0, 50.0, 80.0]);
        assert_eq!(b.box_px, [100.0, 40.0, 140.0, 80.0]);
        let p = d.proposals()[0];
        assert_eq!(p.pixels, 30 * 40);
        assert!((p.height_m - 0.1).abs() < 1e-3, "{}", p.height_m);
        assert!(p.along_table_m < d.proposals()[1].along_table_m);
        let in_mask = |id| f.detection_mask().iter().filter(|&&m| m == id).count();
        assert_eq!((in_mask(1), in_mask(2)), (1200, 1600));
        assert_eq!(
            in_mask(NO_DETECTION),
            (W * H) as usize - 2800,
            "the speck is cleaned away"
        );
    }

    /// A shallow bowl on the table of [`table_frame`] without its boxes: a rim 3 cm high
    /// (depth 970 mm) at 17–22.5 px from pixel (80, 60), only where |dx| < 18 px (a far and a
    /// near arc, 16 rows apart in the image), around a floor 6 mm high (994 mm, inside the
    /// 10 mm plane band) that fills the rest of the 22.5 px disc.
    fn bowl_frame() -> DepthFrame {
        let mut f = table_frame();
        let depth = f.depth_mm_mut();
        for v in 0..H as usize {
            for u in 0..W as usize {
                let (dx, dy) = (u as f32 - 80.0, v as f32 - 60.0);
                let r = dx.hypot(dy);
                depth[v * W as usize + u] = if r >= 22.5 {
                    1000
                } else if r >= 17.0 && dx.abs() < 18.0 {
                    970
                } else {
                    994
                };
            }
        }
        f
    }

    #[test]
    fn a_shallow_bowl_is_one_proposal_with_its_floor() {
        let mut d = detector();
        let mut f = bowl_frame();
        let outcome = d
            .detect(&mut f, Selection::Category(Category::Bowl))
            .unwrap();
        // The two arcs' footprints are 5 mm apart after the opening (not overlapping), and
        // 236 px each: without the floor between them bridging them there would be two
        // proposals, and without the floor joining the mask only the arcs.
        assert!(
            matches!(outcome, Outcome::Detected { proposals: 1, .. }),
            "{outcome}"
        );
        let (mut inside, mut covered, mut outside) = (0, 0, 0);
        for (i, &m) in f.detection_mask().iter().enumerate() {
            let (u, v) = ((i % W as usize) as f32, (i / W as usize) as f32);
            let r = (u - 80.0).hypot(v - 60.0);
            if r < 22.5 {
                inside += 1;
                covered += (m == 1) as u32;
            } else if m != NO_DETECTION {
                outside += 1;
            }
        }
        // The opening trims a few rim pixels at the arcs' corners; the floor is all in.
        assert!(covered * 100 >= inside * 97, "{covered} of {inside}");
        assert_eq!(outside, 0, "the table around the bowl stays out");
    }

    #[test]
    fn raised_table_between_two_objects_joins_neither() {
        let mut d = detector();
        let mut f = table_frame();
        let depth = f.depth_mm_mut();
        for v in 40..80 {
            for u in 50..100 {
                // 6 mm above the table: in the plane band, raised; the speck is covered.
                depth[v * W as usize + u] = 994;
            }
        }
        let outcome = d
            .detect(&mut f, Selection::Category(Category::Can))
            .unwrap();
        assert!(
            matches!(outcome, Outcome::Detected { proposals: 2, .. }),
            "{outcome}"
        );
        let in_mask = |id| f.detection_mask().iter().filter(|&&m| m == id).count();
        assert_eq!((in_mask(1), in_mask(2)), (1200, 1600));
    }

    #[test]
    fn cluster_selection_keeps_one_and_hints_persist() {
        let mut d = detector();
        let mut f = table_frame();
        d.detect(&mut f, Selection::Category(Category::Mug))
            .unwrap();
        let hints: Vec<_> = f.detections.iter().map(|x| x.track_hint).collect();
        let outcome = d
            .detect(
                &mut f,
                Selection::Cluster {
                    index: 1,
                    category: Category::Laptop,
                },
            )
            .unwrap();
        assert!(matches!(
            outcome,
            Outcome::Detected {
                proposals: 2,
                plane_tracked: true
            }
        ));
        assert_eq!(f.detections.len(), 1);
        assert_eq!(f.detections[0].mask_id, 2);
        assert_eq!(f.detections[0].category, Category::Laptop);
        assert_eq!(
            f.detections[0].track_hint, hints[1],
            "same object, same hint"
        );
        assert!(
            f.detection_mask()
                .iter()
                .all(|&m| m == 2 || m == NO_DETECTION)
        );
        d.detect(
            &mut f,
            Selection::Cluster {
                index: 5,
                category: Category::Mug,
            },
        )
        .unwrap();
        assert!(f.detections.is_empty());
        assert!(f.detection_mask().iter().all(|&m| m == NO_DETECTION));
    }

    #[test]
    fn no_depth_gives_no_detections_and_says_why() {
        let mut d = detector();
        let mut f = table_frame();
        d.detect(&mut f, Selection::Category(Category::Mug))
            .unwrap();
        f.depth_mm_mut().fill(0);
        let outcome = d
            .detect(&mut f, Selection::Category(Category::Mug))
            .unwrap();
        assert_eq!(outcome, Outcome::NoDepth { valid_samples: 0 });
        assert!(outcome.to_string().contains("depth samples"), "{outcome}");
        assert!(f.detections.is_empty());
        assert!(f.detection_mask().iter().all(|&m| m == NO_DETECTION));
        assert!(d.plane().is_none());
        assert!(d.proposals().is_empty());
        // An empty image does not panic either.
        let mut tiny = TabletopDetector::new(TabletopParams::default(), 0, 0).unwrap();
        let mut empty = DepthFrame::new(0, 0);
        empty
            .set_intrinsics(Intrinsics {
                width: 0,
                height: 0,
                ..camera()
            })
            .unwrap();
        let outcome = tiny
            .detect(&mut empty, Selection::Category(Category::Mug))
            .unwrap();
        assert_eq!(outcome, Outcome::NoDepth { valid_samples: 0 });
    }

    #[test]
    fn a_frame_without_a_plane_gives_no_detections_and_says_why() {
        let mut d = detector();
        let mut f = table_frame();
        let mut rng = Rng::new(5);
        for z in f.depth_mm_mut() {
            *z = 500 + rng.below(2500) as u16;
        }
        let outcome = d
            .detect(&mut f, Selection::Category(Category::Mug))
            .unwrap();
        let Outcome::NoPlane {
            best_inlier_fraction,
        } = outcome
        else {
            panic!("{outcome}");
        };
        assert!(best_inlier_fraction < 0.15, "{best_inlier_fraction}");
        assert!(
            outcome.to_string().contains("no support plane"),
            "{outcome}"
        );
        assert!(f.detections.is_empty());
        assert!(d.plane().is_none());
    }

    #[test]
    fn bad_sizes_and_parameters_are_errors() {
        let mut d = TabletopDetector::new(TabletopParams::default(), 80, 60).unwrap();
        let mut f = table_frame();
        assert_eq!(
            d.detect(&mut f, Selection::Category(Category::Mug)),
            Err(DetectError::FrameTooLarge {
                capacity_px: 4800,
                got_px: 19200
            })
        );
        assert!(f.detections.is_empty());
        assert!(matches!(
            d.propose(
                &[0; 10],
                &Intrinsics {
                    width: 4,
                    height: 2,
                    ..camera()
                },
                0
            ),
            Err(DetectError::SizeMismatch {
                expected_px: 8,
                got_px: 10
            })
        ));
        type Spoil = fn(&mut TabletopParams);
        let cases: [(&str, Spoil); 5] = [
            ("plane_inlier_m", |p| p.plane_inlier_m = 0.0),
            ("min_height_m", |p| p.min_height_m = 0.005),
            ("max_height_m", |p| p.max_height_m = 0.01),
            ("stride_px", |p| p.stride_px = 0),
            ("min_plane_fraction", |p| p.min_plane_fraction = 1.5),
        ];
        for (key, spoil) in cases {
            let mut p = TabletopParams::default();
            spoil(&mut p);
            let err = TabletopDetector::new(p, 10, 10).err().unwrap();
            assert!(err.to_string().contains(key), "{key}: {err}");
        }
    }
}
