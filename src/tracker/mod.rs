//! One tracked object: its state machine (waiting → tracking → lost → re-initialising), the
//! particle filter and its observation, and, on keyframes, shape and pose refinement.
//!
//! [`Tracker::step`] takes a depth frame and the frame's detections of the category; it picks
//! the detection that belongs to the track itself (box overlap with the predicted box, never a
//! ground-truth id), runs one filter step, refines on keyframes, and reports the pose, the 3D
//! box, a confidence and what it skipped.

pub mod init;
pub mod kit;
pub mod observe;
pub mod processor;
pub mod refine;

use crate::Category;
use crate::codebook::Codebook;
use crate::filter::crop::DepthView;
use crate::filter::{DetectionEvidence, Estimate, FilterParams, Rbpf, ShapePrior};
use crate::frame::FrameDetection;
use crate::geometry::rotation::viewing_ray_rotation;
use crate::geometry::{Intrinsics, ObjectPose};
use crate::nn::ModelError;
pub use crate::report::{KeyframeRecord, StageTimings, StepError, TrackState};
use crate::rng::Rng;
use init::{InitParams, MaskScratch, draw_hypotheses, mask_statistics};
use observe::Observer;
use refine::{ShapeParams, ShapeStage};

/// When a track counts as lost.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LostParams {
    /// Below this best cosine similarity a frame counts as a miss.
    pub min_similarity: f32,
    /// Consecutive misses before the track is lost and re-initialised.
    pub frames_to_lose: u32,
    /// A detection overlapping the predicted box less than this (IoU) is not the object's.
    pub min_box_iou: f32,
    /// Consecutive keyframes whose refinement the sanity limits turned down after which the
    /// track is lost and re-initialised (0: never): the depth keeps disagreeing with the pose.
    pub rejected_keyframes: u32,
}

/// All parameters of a tracker, in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerParams {
    pub filter: FilterParams,
    pub init: InitParams,
    pub lost: LostParams,
    pub shape: ShapeParams,
    /// The category's sizes.
    pub size: ShapePrior,
    /// The frame budget, milliseconds: a keyframe whose refinement would not fit after the
    /// filter step is postponed to the next frame (and the output says so). 0: no budget.
    pub frame_budget_ms: f32,
    pub seed: u64,
}

/// What one step reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackOutput {
    pub state: TrackState,
    /// `camera_from_object` with the size (box diagonal); `None` while waiting.
    pub pose: Option<ObjectPose>,
    /// In (0, 1]: the estimate's mean best similarity.
    pub confidence: f32,
    /// This step (re-)initialised the track.
    pub initialised: bool,
    /// The detection the track used this frame (index into the given slice).
    pub detection: Option<usize>,
    pub times: StageTimings,
    /// This frame was a keyframe and the shape and pose were refined.
    pub refined: bool,
    /// A keyframe's refinement was postponed because it would not fit the frame budget.
    pub skipped_refinement: bool,
    /// Box side lengths of the decoded shape, canonical units (×`size_m` for metres); `None`
    /// before the first refinement.
    pub extents: Option<[f32; 3]>,
    /// This frame's keyframe refinement, when it reached the sanity limits.
    pub keyframe: Option<KeyframeRecord>,
}

/// The correction a keyframe's refinement measured for the filter's estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
struct KeyframeBias {
    rotation: nalgebra::UnitQuaternion<f32>,
    translation_m: nalgebra::Vector3<f32>,
    size_m: f32,
}

/// A tracker of one object of one category.
#[derive(Debug)]
pub struct Tracker {
    category: Category,
    k: Intrinsics,
    params: TrackerParams,
    codebook: Codebook,
    observer: Observer,
    filter: Rbpf,
    rng: Rng,
    mask_scratch: MaskScratch,
    state: TrackState,
    misses: u32,
    last: Option<Estimate>,
    times: StageTimings,
    /// The largest visible extent (box diagonal lower bound) the object's masks showed, m.
    size_floor_m: f32,
    shape: Option<ShapeStage>,
    frames_since_refine: u32,
    /// Keyframes refined since the track's last (re)start, the start's own not counted: with
    /// `shape.ramp_keyframes` the gap before the next is `min(2^n, refine_every_frames)`.
    keyframes_since_start: u32,
    /// This frame's refined pose, on a keyframe whose refinement was accepted.
    refined_pose: Option<ObjectPose>,
    /// This frame's pose refined against the track's shape between keyframes
    /// ([`ShapeStage::track`]); reported, never fed back into the filter or the correction.
    frame_refined_pose: Option<ObjectPose>,
    /// Running estimate of that per-frame refinement's cost, milliseconds (for the budget).
    frame_refine_cost_ms: f32,
    /// Frames between keyframes whose pose the per-frame refinement moved.
    frame_refinements: u32,
    extents: Option<[f32; 3]>,
    /// Running estimate of a refinement's cost, milliseconds (for the budget).
    refine_cost_ms: f32,
    refined_now: bool,
    skipped_now: bool,
    /// The filter's bias measured at the last accepted keyframe: `camera_from_object` of the
    /// refinement is `bias_rotation · R_filter` and `t_filter + bias_translation`. The
    /// auto-encoder's estimate is biased by a few degrees and centimetres in a way that changes
    /// slowly with the view, so the output between keyframes is the filter's corrected by it.
    /// With it, the size that keyframe measured.
    bias: Option<KeyframeBias>,
    /// This frame's mask anchor: the associated detection's mask centroid back-projected at
    /// the mask's median depth (camera frame, m); `None` without a detection with depth.
    anchor_m: Option<nalgebra::Vector3<f32>>,
    /// Where the last accepted keyframe put the centre relative to that frame's anchor, in the
    /// anchor's viewing-ray frame ([`crate::geometry::rotation::viewing_ray_rotation`]): the
    /// centre reported between keyframes is this frame's anchor plus this offset (with
    /// `shape.anchor_to_mask`). The mask moves with the object on every frame; the offset from
    /// its visible surface to the centre changes only with the view.
    anchor_offset_m: Option<nalgebra::Vector3<f32>>,
    /// Times the track was started (the first start and every re-initialisation).
    starts: u32,
    /// Keyframe refinements turned down in a row since the last accepted one.
    rejected_in_row: u32,
    /// Times the track was declared lost.
    losses: u32,
    /// This frame's keyframe refinement, when it reached the sanity limits.
    keyframe: Option<KeyframeRecord>,
    /// The full error of the last failed step (the step itself returns a `Copy` kind).
    last_error: Option<ModelError>,
}

/// A stage's running cost estimate after one more call of `ms` milliseconds (the first call
/// sets it): the budget's guess of what the next call will take.
fn running_cost(estimate_ms: f32, ms: f32) -> f32 {
    if estimate_ms > 0.0 {
        0.8 * estimate_ms + 0.2 * ms
    } else {
        ms
    }
}

/// Intersection over union of two `[x0, y0, x1, y1]` boxes.
pub fn box_iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let area = |r: &[f32; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

impl Tracker {
    /// A tracker with the given codebook and encoders (one per encoding thread; the codebook
    /// must come from the same encoder). Every buffer is allocated here.
    pub fn new(
        category: Category,
        k: Intrinsics,
        params: TrackerParams,
        codebook: Codebook,
        encoders: Vec<Box<dyn crate::nn::CropEncoder>>,
        shape: Option<ShapeStage>,
    ) -> Tracker {
        let rows = params.filter.particles.max(params.init.hypotheses);
        let observer = Observer::new(encoders, codebook.header.side_per_size, rows);
        let filter = Rbpf::new(
            params.filter,
            params.size,
            codebook.len(),
            params.init.hypotheses,
        );
        Tracker {
            category,
            k,
            rng: Rng::derive(params.seed, &[category.index() as u64]),
            params,
            codebook,
            observer,
            filter,
            mask_scratch: MaskScratch::new(k.width, k.height),
            state: TrackState::Waiting,
            misses: 0,
            last: None,
            times: StageTimings::default(),
            size_floor_m: 0.0,
            shape,
            frames_since_refine: 0,
            keyframes_since_start: 0,
            refined_pose: None,
            frame_refined_pose: None,
            frame_refine_cost_ms: 0.0,
            frame_refinements: 0,
            extents: None,
            refine_cost_ms: 0.0,
            refined_now: false,
            skipped_now: false,
            bias: None,
            anchor_m: None,
            anchor_offset_m: None,
            starts: 0,
            rejected_in_row: 0,
            losses: 0,
            keyframe: None,
            last_error: None,
        }
    }

    pub fn state(&self) -> TrackState {
        self.state
    }

    pub fn category(&self) -> Category {
        self.category
    }

    /// Times the track was started so far: 1 after the first detection, one more for every
    /// re-initialisation.
    pub fn starts(&self) -> u32 {
        self.starts
    }

    /// Times the track was declared lost (each followed by a re-initialisation as soon as a
    /// detection allows).
    pub fn losses(&self) -> u32 {
        self.losses
    }

    /// The full error behind the last [`StepError`], if a step failed.
    pub fn last_error(&self) -> Option<&ModelError> {
        self.last_error.as_ref()
    }

    pub fn codebook(&self) -> &Codebook {
        &self.codebook
    }

    pub fn filter(&self) -> &Rbpf {
        &self.filter
    }

    /// The last estimate, if tracking.
    pub fn estimate(&self) -> Option<&Estimate> {
        self.last.as_ref()
    }

    /// The box the current estimate projects to (a square of the crop's side), pixels.
    pub fn predicted_box(&self) -> Option<[f32; 4]> {
        let e = self.last?;
        let half = 0.5 * self.k.fx * 0.7 * e.mean.s / e.mean.z.max(0.05);
        Some([
            e.mean.u - half,
            e.mean.v - half,
            e.mean.u + half,
            e.mean.v + half,
        ])
    }

    /// The detection among `detections` that belongs to this track: the best box overlap with
    /// the predicted box, if at least `min_box_iou`.
    pub fn associate(&self, detections: &[FrameDetection]) -> Option<usize> {
        let predicted = self.predicted_box()?;
        detections
            .iter()
            .enumerate()
            .map(|(i, d)| (i, box_iou(&predicted, &d.box_px)))
            .filter(|(_, iou)| *iou >= self.params.lost.min_box_iou)
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }

    /// The detection whose box centre is nearest the predicted box's (the first without an
    /// estimate); `None` without detections.
    fn nearest(&self, detections: &[FrameDetection]) -> Option<usize> {
        let centre = |b: &[f32; 4]| (0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]));
        let Some(predicted) = self.predicted_box() else {
            return (!detections.is_empty()).then_some(0);
        };
        let (pu, pv) = centre(&predicted);
        detections
            .iter()
            .enumerate()
            .map(|(i, d)| {
                let (u, v) = centre(&d.box_px);
                (i, (u - pu).hypot(v - pv))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }

    /// Start (or restart) the track from `detection` on this frame: score the initial
    /// hypotheses, seed the particles from the best modes, and run the first-frame filter
    /// steps. Returns `false` (and stays as it was) when the mask has no valid depth.
    ///
    /// # Errors
    /// The encoder or LatentNet fails ([`Tracker::last_error`] has the details).
    pub fn initialise(
        &mut self,
        depth: DepthView<'_>,
        detection_mask: &[u8],
        detection: &FrameDetection,
    ) -> Result<bool, StepError> {
        let Some(stats) = mask_statistics(
            depth,
            self.k.fx,
            detection_mask,
            detection,
            &mut self.mask_scratch,
        ) else {
            return Ok(false);
        };
        let p = self.params;
        self.anchor_m = Some(self.anchor_of(&stats));
        self.anchor_offset_m = None;
        self.size_floor_m = stats.width_m.hypot(stats.height_m);
        self.filter.set_size_window(
            self.size_floor_m,
            self.size_floor_m * (1.0 + p.init.size_spread),
        );
        let count = p.init.hypotheses.min(self.filter.max_hypotheses());
        draw_hypotheses(
            &p.init,
            detection,
            &stats,
            &p.size,
            &mut self.rng,
            &mut self.filter.hypotheses_mut()[..count],
        );
        self.observe_hypotheses(depth, count)?;
        self.filter
            .initialise(count, p.init.likelihood_sigma, p.init.modes, &mut self.rng);
        let evidence = DetectionEvidence {
            centre_px: (stats.cu, stats.cv),
            box_px: detection.box_px,
            surface_z_m: stats.median_z,
        };
        self.last = None;
        for _ in 0..p.init.steps.max(1) {
            self.filter_step(depth, Some(&evidence))?;
        }
        self.state = TrackState::Tracking;
        self.starts += 1;
        self.misses = 0;
        self.rejected_in_row = 0;
        // The first keyframe: the size (which the auto-encoder barely sees) and the shape.
        self.refined_pose = None;
        self.extents = None;
        self.bias = None;
        self.keyframes_since_start = 0;
        self.refine_keyframe(depth, detection_mask, detection, true)?;
        Ok(true)
    }

    fn observe_hypotheses(&mut self, depth: DepthView<'_>, count: usize) -> Result<(), StepError> {
        // The hypotheses live in the filter; copy-free: observe reads them, then writes the
        // similarity rows of the same filter.
        let (hyps, sim) = self.filter.hypotheses_and_similarity(count);
        self.observer
            .observe(depth, &self.k, hyps, &self.codebook, sim)
            .map_err(|e| {
                self.last_error = Some(e);
                StepError::Encoder
            })
    }

    /// One filter step on this frame: predict, observe, update, estimate, resample.
    fn filter_step(
        &mut self,
        depth: DepthView<'_>,
        detection: Option<&DetectionEvidence>,
    ) -> Result<Option<Estimate>, StepError> {
        let t0 = std::time::Instant::now();
        let grid = self.codebook.grid();
        self.filter.predict(grid, detection, &mut self.rng);
        let n = self.filter.len();
        let t1 = std::time::Instant::now();
        self.observe_hypotheses(depth, n)?;
        let t2 = std::time::Instant::now();
        self.filter.update();
        let e = self.filter.estimate(
            &self.k,
            self.codebook.grid(),
            self.category.is_y_symmetric(),
        );
        self.filter.resample(&mut self.rng);
        if e.is_some() {
            self.last = e;
        }
        let o = self.observer.times;
        let filter_ms = ((t1 - t0) + t2.elapsed()).as_secs_f32() * 1e3;
        self.times = StageTimings {
            filter_ms,
            refine_ms: 0.0,
            total_ms: t0.elapsed().as_secs_f32() * 1e3,
            ..o
        };
        Ok(e)
    }

    /// Track through one frame. `detections` are this frame's detections of the category,
    /// `detection_mask` the frame's mask image (a detection's pixels hold its `mask_id`).
    ///
    /// Allocation-free after warm-up outside tract; called once per frame on the tracker thread.
    ///
    /// # Errors
    /// The encoder or LatentNet fails (the track keeps its state; [`Tracker::last_error`] has
    /// the details).
    pub fn step(
        &mut self,
        depth: DepthView<'_>,
        detection_mask: &[u8],
        detections: &[FrameDetection],
    ) -> Result<TrackOutput, StepError> {
        let t0 = std::time::Instant::now();
        let mut initialised = false;
        let mut used = None;
        self.refined_now = false;
        self.skipped_now = false;
        self.keyframe = None;
        self.anchor_m = None;
        // A keyframe's refined pose is this frame's only: a keyframe turned down or postponed
        // right after an accepted one reports the filter's, not the last frame's pose.
        self.refined_pose = None;
        self.frame_refined_pose = None;
        match self.state {
            TrackState::Waiting | TrackState::Lost => {
                // The detection overlapping the last estimate, else the nearest to it (the
                // first before any estimate; the caller puts the object to follow first).
                let pick = self
                    .associate(detections)
                    .or_else(|| self.nearest(detections));
                if let Some((i, d)) = pick.map(|i| (i, &detections[i]))
                    && self.initialise(depth, detection_mask, d)?
                {
                    initialised = true;
                    used = Some(i);
                }
            }
            TrackState::Tracking => {
                used = self.associate(detections);
                let mut evidence = None;
                if let Some(i) = used
                    && let Some(stats) = mask_statistics(
                        depth,
                        self.k.fx,
                        detection_mask,
                        &detections[i],
                        &mut self.mask_scratch,
                    )
                {
                    // A slowly forgetting maximum: occlusion only shrinks the visible extent.
                    let seen = stats.width_m.hypot(stats.height_m);
                    self.size_floor_m = (self.size_floor_m * 0.998).max(seen);
                    let spread = 1.0 + self.params.init.size_spread;
                    self.filter
                        .set_size_window(self.size_floor_m, self.size_floor_m * spread);
                    evidence = Some(DetectionEvidence {
                        centre_px: (stats.cu, stats.cv),
                        box_px: detections[i].box_px,
                        surface_z_m: stats.median_z,
                    });
                    self.anchor_m = Some(self.anchor_of(&stats));
                }
                let e = self.filter_step(depth, evidence.as_ref())?;
                // A miss: the codes no longer match, the estimate left the image, or no
                // detection overlaps the track (it walked off, or the object is out of view).
                let miss = match e {
                    None => true,
                    Some(e) => {
                        e.max_similarity < self.params.lost.min_similarity
                            || !self.k.contains(&nalgebra::Point2::new(e.mean.u, e.mean.v))
                    }
                } || used.is_none();
                self.misses = if miss { self.misses + 1 } else { 0 };
                if self.misses >= self.params.lost.frames_to_lose {
                    // Lost: the next frame starts again from a detection (lost tracks step
                    // after running ones, so they start only on what those leave).
                    self.state = TrackState::Lost;
                    self.losses += 1;
                }
                self.frames_since_refine += 1;
                let k_every = self.keyframe_gap();
                if let Some(i) = used
                    && k_every > 0
                    && self.frames_since_refine >= k_every
                    && self.state == TrackState::Tracking
                {
                    let budget = self.params.frame_budget_ms;
                    let spent = self.times.total_ms;
                    if budget > 0.0 && spent + self.refine_cost_ms > budget {
                        self.skipped_now = true;
                    } else {
                        self.refine_keyframe(depth, detection_mask, &detections[i], false)?;
                        self.keyframes_since_start += 1;
                        let limit = self.params.lost.rejected_keyframes;
                        if limit > 0 && self.rejected_in_row >= limit {
                            // The depth has disagreed with the pose on every keyframe for a
                            // while: start again from the next detection.
                            self.state = TrackState::Lost;
                            self.losses += 1;
                        }
                    }
                }
                if let Some(i) = used
                    && self.refined_pose.is_none()
                    && self.state == TrackState::Tracking
                {
                    self.refine_frame(depth, detection_mask, &detections[i], t0);
                }
            }
        }
        // The whole step, initialisation and refinement included.
        self.times.total_ms = t0.elapsed().as_secs_f32() * 1e3;
        Ok(self.output(initialised, used))
    }

    /// Between keyframes: refine the pose this frame reports (the filter's with the last
    /// keyframe's correction) against the track's shape, when the frame budget leaves room
    /// (`t0`: the step's start). The refined pose is reported; the filter and the correction
    /// stay as they were, so one poor fit does not carry into the next frames.
    fn refine_frame(
        &mut self,
        depth: DepthView<'_>,
        detection_mask: &[u8],
        detection: &FrameDetection,
        t0: std::time::Instant,
    ) {
        let (Some(e), Some(stage)) = (self.last, self.shape.as_ref()) else {
            return;
        };
        if stage.params().track_iterations == 0 || self.bias.is_none() {
            return;
        }
        let budget = self.params.frame_budget_ms;
        let spent = t0.elapsed().as_secs_f32() * 1e3;
        if budget > 0.0 && spent + self.frame_refine_cost_ms > budget {
            return;
        }
        let start = self.corrected(&e);
        let t1 = std::time::Instant::now();
        let refined = self.shape.as_mut().and_then(|stage| {
            stage.track(&self.k, depth.depth_mm, detection_mask, detection, &start)
        });
        let ms = t1.elapsed().as_secs_f32() * 1e3;
        self.times.refine_ms += ms;
        self.frame_refine_cost_ms = running_cost(self.frame_refine_cost_ms, ms);
        if refined.is_some() {
            self.frame_refinements += 1;
        }
        self.frame_refined_pose = refined;
    }

    /// Frames between keyframes whose pose the per-frame refinement moved, so far.
    pub fn frame_refinements(&self) -> u32 {
        self.frame_refinements
    }

    /// Start afresh from `detection` on this frame, whatever the track's state (the paper's
    /// single-frame mode: every frame initialised from its detection). `None` when the mask has
    /// no valid depth (the frame has no estimate then).
    ///
    /// # Errors
    /// The encoder or LatentNet fails ([`Tracker::last_error`] has the details).
    pub fn restart(
        &mut self,
        depth: DepthView<'_>,
        detection_mask: &[u8],
        detection: &FrameDetection,
    ) -> Result<Option<TrackOutput>, StepError> {
        let t0 = std::time::Instant::now();
        self.refined_now = false;
        self.skipped_now = false;
        self.keyframe = None;
        // Afresh means without the past: this frame's refinement is the shape.
        if let Some(stage) = self.shape.as_mut() {
            stage.forget_shape();
        }
        let started = self.initialise(depth, detection_mask, detection)?;
        self.times.total_ms = t0.elapsed().as_secs_f32() * 1e3;
        Ok(started.then(|| self.output(true, Some(0))))
    }

    /// Frames from one keyframe to the next: `refine_every_frames` (0: never), or, with
    /// `shape.ramp_keyframes`, 1, 2, 4, 8, … frames after a (re)start until that. A new track
    /// has its size and shape from one view and its correction from one refinement; the first
    /// frames are where more views pay most.
    fn keyframe_gap(&self) -> u32 {
        let every = self.params.shape.refine_every_frames;
        if !self.params.shape.ramp_keyframes || every == 0 {
            return every;
        }
        1u32.checked_shl(self.keyframes_since_start)
            .map_or(every, |ramp| ramp.min(every))
    }

    /// Refine the current estimate against `detection`'s points and feed an accepted result
    /// back: the particles take the refined size (when the size is refined), and the offset of
    /// the refined pose from the filter's becomes the correction of the poses reported until the
    /// next accepted keyframe ([`Tracker::corrected`]).
    fn refine_keyframe(
        &mut self,
        depth: DepthView<'_>,
        detection_mask: &[u8],
        detection: &FrameDetection,
        search_size: bool,
    ) -> Result<(), StepError> {
        let Some(e) = self.last else {
            return Ok(());
        };
        let fallback = self.corrected(&e);
        let Some(stage) = self.shape.as_mut() else {
            return Ok(());
        };
        let t0 = std::time::Instant::now();
        // From the filter's own estimate, not the corrected one: started from the correction,
        // the keyframes compound their errors (`icaps track --dataset <synth275>` and `icaps
        // eval`, shipped defaults then: 59.1 % 5°5cm and 1.85 cm against 61.8 % and 1.68 cm
        // from the filter's; docs/FAILURES.md, "tried and left out").
        let pose = ObjectPose::new(e.rotation, e.translation_m, e.mean.s);
        let outcome = stage
            .refine(
                &self.k,
                depth.depth_mm,
                detection_mask,
                detection,
                &pose,
                search_size,
            )
            .map_err(|e| {
                self.last_error = Some(e);
                StepError::LatentNet
            })?;
        let ms = t0.elapsed().as_secs_f32() * 1e3;
        self.times.refine_ms = ms;
        self.times.total_ms += ms;
        self.refine_cost_ms = running_cost(self.refine_cost_ms, ms);
        self.frames_since_refine = 0;
        self.keyframe = stage.candidate().map(|(refined, checks)| KeyframeRecord {
            refined,
            fallback,
            accepted: outcome.is_some(),
            checks,
        });
        let Some(o) = outcome else {
            if self.keyframe.is_some() {
                self.rejected_in_row += 1;
            }
            return Ok(());
        };
        self.rejected_in_row = 0;
        self.refined_now = true;
        self.extents = Some(o.extents);
        let refined = o.pose;
        if self.params.shape.refine.refine_size {
            let s = refined.size_m;
            self.filter.set_sizes(s);
            self.filter.set_size_window(0.95 * s, 1.05 * s);
            self.size_floor_m = self.size_floor_m.min(0.95 * s);
        }
        self.bias = Some(KeyframeBias {
            rotation: refined.rotation * e.rotation.inverse(),
            translation_m: refined.translation_m - e.translation_m,
            size_m: refined.size_m,
        });
        self.anchor_offset_m = self.anchor_m.map(|a| {
            viewing_ray_rotation(&a).inverse_transform_vector(&(refined.translation_m - a))
        });
        self.refined_pose = Some(refined);
        Ok(())
    }

    /// The decoded surface of the current shape latent (canonical frame), for export.
    pub fn surface(&mut self, resolution: usize) -> Option<crate::mesh::Mesh> {
        self.shape.as_mut()?.surface(resolution)
    }

    /// The track's shape for export: the decoded surface in the object frame, metres (the
    /// canonical surface times the estimated size). `None` before an accepted refinement,
    /// without a pose, or when the latent decodes to no surface. Allocates.
    pub fn shape_mesh_m(&mut self, resolution: usize) -> Option<crate::mesh::Mesh> {
        let size_m = self.pose()?.size_m;
        let mut mesh = self
            .surface(resolution)
            .filter(|m| !m.triangles.is_empty())?;
        mesh.map_vertices(|p| p * size_m);
        Some(mesh)
    }

    /// Keyframe refinements accepted and rejected so far.
    pub fn refinement_counts(&self) -> (u32, u32) {
        self.shape
            .as_ref()
            .map_or((0, 0), |s| (s.accepted, s.rejected))
    }

    /// The current shape latent.
    pub fn latent(&self) -> Option<&[f32]> {
        self.shape.as_ref()?.latent()
    }

    /// The pose the tracker reports now: the refined pose on a keyframe, else this frame's
    /// per-frame refinement of the corrected estimate, else the filter's estimate corrected by
    /// the last keyframe's bias; `None` before the first estimate.
    pub fn pose(&self) -> Option<ObjectPose> {
        self.refined_pose
            .or(self.frame_refined_pose)
            .or(self.last.map(|e| self.corrected(&e)))
    }

    /// The mask anchor of `stats`: its centroid at its median depth, camera frame.
    fn anchor_of(&self, stats: &init::MaskStats) -> nalgebra::Vector3<f32> {
        self.k
            .backproject(stats.cu, stats.cv, stats.median_z)
            .coords
    }

    /// The filter's estimate `e` with the last accepted keyframe's correction (as it is
    /// reported between keyframes): its rotation and size, and its centre, which follows this
    /// frame's mask anchor when there is one (`shape.anchor_to_mask`) and the anchored centre
    /// stays within `shape.max_shift_sizes` of the filter's corrected one (an occluded or
    /// clipped mask moves its centroid: the filter is trusted then).
    fn corrected(&self, e: &Estimate) -> ObjectPose {
        let Some(b) = self.bias else {
            return ObjectPose::new(e.rotation, e.translation_m, e.mean.s);
        };
        let filtered = e.translation_m + b.translation_m;
        let anchored = match (self.anchor_m, self.anchor_offset_m) {
            (Some(a), Some(o)) if self.params.shape.anchor_to_mask => {
                Some(a + viewing_ray_rotation(&a) * o)
            }
            _ => None,
        };
        let limit = self.params.shape.max_shift_sizes * b.size_m;
        let translation = anchored
            .filter(|t| (t - filtered).norm() <= limit)
            .unwrap_or(filtered);
        ObjectPose::new(b.rotation * e.rotation, translation, b.size_m)
    }

    fn output(&self, initialised: bool, detection: Option<usize>) -> TrackOutput {
        let pose = self.pose();
        TrackOutput {
            state: self.state,
            pose: if self.state == TrackState::Waiting {
                None
            } else {
                pose
            },
            confidence: self.last.map_or(0.0, |e| e.mean_similarity.clamp(0.0, 1.0)),
            initialised,
            detection,
            times: self.times,
            refined: self.refined_now,
            skipped_refinement: self.skipped_now,
            extents: self.extents,
            keyframe: self.keyframe,
        }
    }
}
