//! `icaps track --dataset DIR`: track every target sequence of a dataset (ours, or NOCS-REAL275
//! converted) and write the prediction file the evaluation reads.
//!
//! A sequence is one target object of one scene. The tracker starts on the first frame that
//! has a detection of that object (the user's "track this one"); from then on it picks its
//! own detection each frame by box overlap, never by the ground-truth id.

use crate::Category;
use crate::app::progress;
use crate::config::{Config, ConfigError};
use crate::dataset::Dataset;
use crate::dataset::prediction::{Prediction, write_predictions};
use crate::nn::{CategoryModels, Precision};
use crate::pipeline::{self, DropPolicy, PipelineConfig};
use crate::report::{PoseReport, StageTimings};
use crate::sink::{PoseSink, SinkError};
use crate::source::Pacing;
use crate::source::replay::ReplaySource;
use crate::tracker::kit::{CategoryKit, KitOptions};
use crate::tracker::processor::{Mode, StartOn, StreamTracker, Track};
use crate::tracker::{Tracker, TrackerParams};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

pub use crate::tracker::kit::default_cache_dir;

/// Options of `icaps track`.
#[derive(Debug, Clone)]
pub struct TrackOptions {
    /// Model root (`models/` of the crate by default); each category in `<root>/<category>`.
    pub models: PathBuf,
    pub precision: Precision,
    /// Rotation grid refinement level of the codebook.
    pub grid_level: u32,
    /// Where codebooks are cached.
    pub cache: PathBuf,
    /// Particles (overrides the default).
    pub particles: Option<usize>,
    /// Start every frame afresh from its detection (the paper's single-frame mode).
    pub single_frame: bool,
    /// Encoder threads (1 or 2).
    pub threads: usize,
    /// Only these categories.
    pub categories: Option<Vec<Category>>,
    /// At most this many frames per sequence.
    pub max_frames: Option<u32>,
    /// Refine shape and pose every this many frames (0: never; overrides the config's).
    pub refine_every: Option<u32>,
    /// The tracker configuration file (`None`: the shipped `firmware_config/tracker.toml`).
    pub config: Option<PathBuf>,
    /// Use the SDF decoder's prior-mean latent instead of LatentNet's (the paper's
    /// "w/o LatentNet" ablation; overrides the config's `shape.latentnet`).
    pub no_latentnet: bool,
    /// Write each sequence's final reconstructed shape (PLY, object frame, metres) beside the
    /// predictions and name it in the sequence's last prediction, for the Chamfer distance.
    pub shapes: bool,
    /// Apply the config's frame budget (live streams). Off, every keyframe is refined whatever
    /// it costs, so that offline results do not depend on the machine's speed.
    pub frame_budget: bool,
    pub show_progress: bool,
}

impl TrackOptions {
    /// The defaults: shipped models, f32, grid level 2, two encoder threads.
    pub fn new() -> TrackOptions {
        TrackOptions {
            models: CategoryModels::shipped_root(),
            precision: Precision::F32,
            grid_level: 2,
            cache: default_cache_dir(),
            particles: None,
            single_frame: false,
            threads: 2,
            categories: None,
            max_frames: None,
            refine_every: None,
            no_latentnet: false,
            shapes: false,
            config: None,
            frame_budget: false,
            show_progress: true,
        }
    }

    /// The defaults with the tracker configuration `config` (`None`: the shipped one), and
    /// the codebook grid level that configuration names.
    ///
    /// # Errors
    /// The file cannot be read or is invalid (the error names the file and the key).
    pub fn with_config(config: Option<PathBuf>) -> Result<TrackOptions, ConfigError> {
        let mut opts = TrackOptions {
            config,
            ..TrackOptions::new()
        };
        opts.grid_level = opts.load_config()?.codebook.grid_level;
        Ok(opts)
    }

    /// The tracker configuration these options name: [`TrackOptions::config`], else the
    /// shipped defaults.
    ///
    /// # Errors
    /// The file cannot be read or is invalid (the error names the file and the key).
    pub fn load_config(&self) -> Result<Config, ConfigError> {
        match &self.config {
            Some(path) => Config::load(path),
            None => Config::shipped(),
        }
    }

    /// The tracker parameters of `category`: the configuration's, with this run's overrides.
    pub fn tracker_params(&self, config: &Config, category: Category) -> TrackerParams {
        let mut params = TrackerParams::from_config(config, category);
        if let Some(n) = self.particles {
            params.filter.particles = n;
            params.init.hypotheses = params.init.hypotheses.max(n);
        }
        if let Some(every) = self.refine_every {
            params.shape.refine_every_frames = every;
        }
        if self.no_latentnet {
            params.shape.use_latentnet = false;
        }
        if !self.frame_budget {
            params.frame_budget_ms = 0.0;
        }
        params
    }

    /// Where these options take the models and codebooks from.
    pub fn kit(&self) -> KitOptions {
        KitOptions {
            models: self.models.clone(),
            precision: self.precision,
            grid_level: self.grid_level,
            cache: self.cache.clone(),
        }
    }

    /// How the tracks use the past: tracking, or every frame afresh (`single_frame`).
    pub fn mode(&self) -> Mode {
        if self.single_frame {
            Mode::SingleFrame
        } else {
            Mode::Track
        }
    }
}

impl Default for TrackOptions {
    fn default() -> Self {
        TrackOptions::new()
    }
}

/// Load a category's kit ([`CategoryKit::load`]) with a progress bar while its codebook is
/// built.
///
/// # Errors
/// Model loading fails, or a codebook cannot be built or written.
pub fn load_kit(category: Category, opts: &TrackOptions) -> crate::Result<CategoryKit> {
    // Drawn only when a codebook is built (a cached one loads at once).
    let mut bar: Option<indicatif::ProgressBar> = None;
    let kit = CategoryKit::load(category, &opts.kit(), |done, total| {
        let bar = bar.get_or_insert_with(|| {
            let bar = progress::bar(total as u64, "codebook");
            if !opts.show_progress {
                bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
            }
            bar.set_message(format!("{} codebook", category.name()));
            bar
        });
        bar.set_position(done as u64);
    });
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    Ok(kit?)
}

/// What `icaps track` measured.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct TrackSummary {
    /// Target sequences tracked (one target object of one scene each).
    pub sequences: usize,
    /// Frames of the sequences, summed (a frame of a scene with two targets counts twice).
    pub frames: usize,
    pub predictions: usize,
    /// Per-frame tracker time of one object, milliseconds (frames that started a track not
    /// included).
    pub median_ms: f32,
    pub p99_ms: f32,
    /// First-frame initialisation time, milliseconds (median over sequences; in single-frame
    /// mode over every frame).
    pub median_init_ms: f32,
    /// Tracks restarted on a detection after their first start.
    pub reinitialisations: usize,
    /// Track steps that failed (the frame has no estimate for that object).
    pub step_errors: u64,
    /// Frames the source could not read (skipped; the first error is printed).
    pub frames_skipped: u64,
    /// Detections the source could not keep (over a frame's capacity, or without a mask).
    pub detections_dropped: u64,
    /// Calls of a stage (the recording's reader, or the tracker on one frame) the watchdog saw
    /// take longer than `pipeline.stall_after_ms`.
    pub stalls: u64,
    /// Sequences whose final shape was written (with `shapes`).
    pub shapes: usize,
    /// Keyframe refinements accepted and rejected (by the sanity limits).
    pub refinements_accepted: u32,
    pub refinements_rejected: u32,
    /// Median milliseconds of a keyframe's refinement.
    pub median_refine_ms: f32,
    /// Frames between keyframes whose pose the per-frame refinement moved, and the median
    /// milliseconds it took on the frames it ran.
    pub frame_refinements: u32,
    pub median_frame_refine_ms: f32,
    /// Median milliseconds per stage over the tracking frames.
    pub stage_median_ms: StageTimings,
    /// Scenes whose recording failed part-way (each with its error); their frames before the
    /// failure are in the predictions.
    pub failed_scenes: Vec<String>,
    /// A stop request (Ctrl-C) ended the run early: the predictions hold every frame tracked
    /// before it; the sequences after it were not started.
    pub interrupted: bool,
}

fn percentile(v: &mut [f32], q: f32) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f32::total_cmp);
    v[((v.len() - 1) as f32 * q).round() as usize]
}

/// Grid resolution of the exported shapes (the canonical box spans it; ~1.6 % of the
/// diagonal a cell).
pub const SHAPE_EXPORT_RESOLUTION: usize = 64;

/// The folder beside the prediction file `out` that holds its shapes: `<stem>_shapes`.
pub fn shapes_dir(out: &Path) -> PathBuf {
    let stem = out.file_stem().map_or_else(
        || "predictions".into(),
        |s| s.to_string_lossy().into_owned(),
    );
    out.with_file_name(format!("{stem}_shapes"))
}

/// Write `tracker`'s shape ([`Tracker::shape_mesh_m`]: object frame, metres) as
/// `<shapes_dir>/<scene>_<track>.ply`, and name it, with the latent, in the sequence's last
/// prediction in `preds`. `false` (nothing written) when the sequence has no prediction or
/// the tracker has no shape: no accepted refinement, or its latent decodes to no surface.
fn export_shape(
    tracker: &mut Tracker,
    out: &Path,
    scene: &str,
    track_id: u32,
    preds: &mut [Prediction],
) -> crate::Result<bool> {
    let Some(last) = preds
        .iter_mut()
        .rev()
        .find(|p| p.sequence == scene && p.track_id == track_id)
    else {
        return Ok(false);
    };
    let Some(mesh) = tracker.shape_mesh_m(SHAPE_EXPORT_RESOLUTION) else {
        return Ok(false);
    };
    let dir = shapes_dir(out);
    std::fs::create_dir_all(&dir).map_err(|source| crate::Error::Io {
        path: dir.clone(),
        source,
    })?;
    let name = format!("{scene}_{track_id}.ply");
    mesh.write_ply(dir.join(&name))?;
    let folder = dir.file_name().map(|f| f.to_string_lossy().into_owned());
    last.shape_ply = folder.map(|f| format!("{f}/{name}"));
    last.latent = tracker.latent().map(<[f32]>::to_vec);
    Ok(true)
}

/// The per-object times of a run, split as [`TrackSummary`] reports them.
#[derive(Debug, Default)]
struct TimeLog {
    frames: Vec<f32>,
    inits: Vec<f32>,
    stages: Vec<StageTimings>,
    /// Refinement milliseconds on keyframes, and on the frames between them.
    keyframe_refine: Vec<f32>,
    frame_refine: Vec<f32>,
    reinitialisations: usize,
}

/// The dataset run's sink: every report of a scene becomes prediction lines (the same lines
/// [`crate::sink::JsonlSink`] writes, without the per-frame latent) and timing samples, and
/// advances the progress bar.
struct DatasetSink<'a> {
    scene: &'a str,
    mode: Mode,
    preds: &'a mut Vec<Prediction>,
    log: &'a mut TimeLog,
    bar: &'a indicatif::ProgressBar,
}

impl PoseSink for DatasetSink<'_> {
    fn publish(&mut self, report: &PoseReport) -> Result<(), SinkError> {
        self.bar.inc(1);
        let frame = u32::try_from(report.frame_index).map_err(|_| SinkError::Unrepresentable {
            path: PathBuf::from(self.scene),
            frame: report.frame_index,
            what: "the prediction format numbers frames with 32 bits",
        })?;
        for o in &report.objects {
            // The latent goes only into the sequence's last line (`export_shape`).
            self.preds.push(Prediction::of_object(self.scene, frame, o));
            let ms = o.timings.total_ms;
            match (self.mode, o.initialised) {
                (Mode::SingleFrame, _) => self.log.inits.push(ms),
                (Mode::Track, true) if o.starts > 1 => self.log.reinitialisations += 1,
                (Mode::Track, true) => self.log.inits.push(ms),
                (Mode::Track, false) => {
                    self.log.frames.push(ms);
                    self.log.stages.push(o.timings);
                    let refine_ms = o.timings.refine_ms;
                    if o.refined || o.keyframe.is_some() {
                        self.log.keyframe_refine.push(refine_ms);
                    } else if refine_ms > 0.0 {
                        self.log.frame_refine.push(refine_ms);
                    }
                }
            }
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
}

/// A scene to track: its name, its frames (cut to `max_frames`) and its targets.
type SceneRun = (String, u32, Vec<(u32, Category)>);

/// One scene's target objects (of the asked categories): `(instance id, category)`.
pub fn targets(scene: &crate::dataset::SceneInfo, opts: &TrackOptions) -> Vec<(u32, Category)> {
    scene
        .objects
        .iter()
        .filter(|o| o.target)
        .filter(|o| {
            opts.categories
                .as_ref()
                .is_none_or(|cs| cs.contains(&o.category))
        })
        .map(|o| (o.instance_id as u32, o.category))
        .collect()
}

/// The tracks of one scene's targets, each started on its own detector track hint (the
/// user's "track this one"), and each track's tracker parameters.
///
/// # Errors
/// A category's models or codebook cannot be loaded, or a tracker not made.
pub fn scene_tracks(
    targets: &[(u32, Category)],
    k: crate::geometry::Intrinsics,
    config: &Config,
    opts: &TrackOptions,
    kits: &mut HashMap<Category, CategoryKit>,
) -> crate::Result<Vec<Track>> {
    let mut tracks = Vec::with_capacity(targets.len());
    for &(instance, category) in targets {
        let kit = match kits.entry(category) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => e.insert(load_kit(category, opts)?),
        };
        let params: TrackerParams = opts.tracker_params(config, category);
        tracks.push(Track {
            tracker: kit.tracker(k, params, opts.threads)?,
            track_id: instance,
            start: StartOn::Hint(instance),
            default_extents: kit.canonical_extents,
        });
    }
    Ok(tracks)
}

/// Track every target sequence of `dataset` and write the predictions to `out`.
///
/// Each scene goes through the pipeline robots run ([`pipeline::run`] with the one frame
/// processor, [`StreamTracker`]): a replay that never drops a frame, every target of the
/// scene a track started on its first detection.
///
/// # Errors
/// The dataset, the models or the output cannot be read or written.
pub fn run(dataset: &Path, out: &Path, opts: &TrackOptions) -> crate::Result<TrackSummary> {
    let ds = Dataset::open(dataset)?;
    let k = ds.info().intrinsics;
    let config = opts.load_config()?;
    let pipeline_config = PipelineConfig {
        drop_policy: DropPolicy::Block,
        frame_budget_ms: 0.0,
        ..config.pipeline
    };
    // Each scene with its frames to track and its targets.
    let scenes: Vec<SceneRun> = ds
        .info()
        .scenes
        .iter()
        .map(|s| {
            let frames = opts.max_frames.map_or(s.frames, |m| s.frames.min(m));
            (s.name.clone(), frames, targets(s, opts))
        })
        .filter(|(_, _, t)| !t.is_empty())
        .collect();
    let total: u64 = scenes.iter().map(|s| s.1 as u64).sum();
    let bar = progress::bar(total, "tracking");
    if !opts.show_progress {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let mut kits: HashMap<Category, CategoryKit> = HashMap::new();
    let mut preds = Vec::new();
    let mut log = TimeLog::default();
    let mut summary = TrackSummary::default();
    for (scene, frames, targets) in &scenes {
        let tracks = scene_tracks(targets, k, &config, opts, &mut kits)?;
        let mut processor = StreamTracker::new(tracks, opts.mode())
            .map_err(|e| crate::Error::Usage(format!("{scene}: {e}")))?;
        bar.set_message(scene.clone());
        let mut source = ReplaySource::new(ds.clone(), scene, Pacing::AsFastAsPossible)?
            .limit_frames(Some(*frames));
        let mut sink = DatasetSink {
            scene,
            mode: opts.mode(),
            preds: &mut preds,
            log: &mut log,
            bar: &bar,
        };
        // A scene whose recording fails part-way keeps the frames tracked before the failure;
        // the other scenes go on, and the run ends with the failures named.
        let run = match pipeline::run(
            &mut source,
            &mut processor,
            &mut [&mut sink],
            &pipeline_config,
        ) {
            Ok(run) => run,
            Err(e) => {
                let why = format!("{scene}: {e}");
                bar.suspend(|| eprintln!("{why}"));
                summary.failed_scenes.push(why);
                continue;
            }
        };
        summary.sequences += targets.len();
        summary.frames += targets.len() * run.frames_processed as usize;
        summary.frames_skipped += run.frames_skipped;
        summary.detections_dropped += run.telemetry.faults.detections_dropped;
        summary.step_errors += run.telemetry.faults.step_errors;
        summary.stalls += run.stalls.capture + run.stalls.tracker;
        summary.interrupted |= run.interrupted;
        if let Some(why) = &run.first_skip {
            bar.suspend(|| {
                eprintln!(
                    "{scene}: {} frames skipped, the first: {why}",
                    run.frames_skipped
                )
            });
        }
        for track in processor.tracks_mut() {
            if opts.shapes {
                if export_shape(&mut track.tracker, out, scene, track.track_id, &mut preds)? {
                    summary.shapes += 1;
                } else {
                    let c = track.tracker.category().name();
                    bar.suspend(|| eprintln!("{scene}/{c}: no shape to export"));
                }
            }
            let (a, r) = track.tracker.refinement_counts();
            summary.refinements_accepted += a;
            summary.refinements_rejected += r;
            summary.frame_refinements += track.tracker.frame_refinements();
        }
        if summary.interrupted {
            break;
        }
    }
    bar.finish_and_clear();
    write_predictions(out, &preds)?;
    summary.predictions = preds.len();
    summary.reinitialisations = log.reinitialisations;
    summary.median_ms = percentile(&mut log.frames, 0.5);
    summary.p99_ms = percentile(&mut log.frames, 0.99);
    summary.median_init_ms = percentile(&mut log.inits, 0.5);
    let median = |f: fn(&StageTimings) -> f32| {
        let mut v: Vec<f32> = log.stages.iter().map(f).collect();
        percentile(&mut v, 0.5)
    };
    summary.median_refine_ms = percentile(&mut log.keyframe_refine, 0.5);
    summary.median_frame_refine_ms = percentile(&mut log.frame_refine, 0.5);
    summary.stage_median_ms = StageTimings {
        crop_ms: median(|t| t.crop_ms),
        encode_ms: median(|t| t.encode_ms),
        similarity_ms: median(|t| t.similarity_ms),
        filter_ms: median(|t| t.filter_ms),
        refine_ms: median(|t| t.refine_ms),
        total_ms: median(|t| t.total_ms),
    };
    Ok(summary)
}
