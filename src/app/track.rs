//! `icaps track --dataset DIR`: track every target sequence of a dataset (ours, or NOCS-REAL275
//! converted) and write the prediction file the evaluation reads.
//!
//! A sequence is one target object of one scene. The tracker starts on the first frame that
//! has a detection of that object (the user's "track this one"); from then on it picks its
//! own detection each frame by box overlap, never by the ground-truth id.

use crate::Category;
use crate::app::progress;
use crate::codebook::{self, Codebook, CodebookError, CodebookHeader};
use crate::config::{Config, ConfigError};
use crate::dataset::Dataset;
use crate::eval::prediction::{Prediction, write_predictions};
use crate::filter::crop::DepthView;
use crate::geometry::Intrinsics;
use crate::geometry::rotation_grid::{GridSpec, RotationGrid};
use crate::nn::{CategoryModels, Precision};
use crate::tracker::{ObjectMask, TrackState, Tracker, TrackerParams};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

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
}

impl Default for TrackOptions {
    fn default() -> Self {
        TrackOptions::new()
    }
}

/// `$ICAPS_CACHE`, else `$XDG_CACHE_HOME/icaps`, else `~/.cache/icaps`, else `./.icaps-cache`.
pub fn default_cache_dir() -> PathBuf {
    if let Some(p) = std::env::var_os("ICAPS_CACHE") {
        return PathBuf::from(p);
    }
    if let Some(p) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(p).join("icaps");
    }
    if let Some(h) = std::env::var_os("HOME") {
        return PathBuf::from(h).join(".cache").join("icaps");
    }
    PathBuf::from(".icaps-cache")
}

/// A category's loaded networks and codebook, ready to make trackers.
#[derive(Debug)]
pub struct CategoryKit {
    pub models: CategoryModels,
    pub codebook: Codebook,
    /// Seconds spent building the codebook (0 when it came from the cache).
    pub codebook_build_s: f32,
    /// Box side lengths of the canonical instance (diagonal 1): the 3D box until a shape is
    /// decoded.
    pub canonical_extents: [f32; 3],
}

impl CategoryKit {
    /// The 3D box extents (metres) of an object of box diagonal `size_m` shaped like the
    /// category's canonical instance.
    pub fn extents_m(&self, size_m: f32) -> [f32; 3] {
        self.canonical_extents.map(|e| e * size_m)
    }
}

/// Load a category's models and its codebook: from the cache when it matches the encoder and
/// grid, else built (with a progress bar) and cached.
///
/// # Errors
/// Model loading fails, or a codebook cannot be built or written.
pub fn load_kit(category: Category, opts: &TrackOptions) -> crate::Result<CategoryKit> {
    let dir = CategoryModels::dir_of(&opts.models, category);
    let mut models = CategoryModels::load(&dir, category, opts.precision)?;
    let m = &models.manifest;
    let header = CodebookHeader {
        category,
        encoder_sha256: models.encoder_sha256.clone(),
        grid: GridSpec::level(opts.grid_level),
        count: 0,
        code_dim: m.code_dim,
        crop_px: m.crop_px,
        z0: m.normalisation.z0,
        side_per_size: m.normalisation.side_per_size,
    };
    let path = opts.cache.join(format!(
        "{}-{}-l{}.codebook",
        category.name(),
        &header.encoder_sha256[..12.min(header.encoder_sha256.len())],
        opts.grid_level
    ));
    let canonical = crate::world::shapes::canonical(category);
    let e = canonical.extents();
    let canonical_extents = [e.x, e.y, e.z].map(|v| v / e.norm().max(1e-9));
    match Codebook::load(&path, &header) {
        Ok(codebook) => {
            return Ok(CategoryKit {
                models,
                codebook,
                codebook_build_s: 0.0,
                canonical_extents,
            });
        }
        Err(CodebookError::Io { .. }) | Err(CodebookError::Stale { .. }) => {}
        Err(e) => eprintln!("{e}; rebuilding it"),
    }
    let start = Instant::now();
    let grid = RotationGrid::new(header.grid);
    let mut header = header;
    header.count = grid.len();
    let bar = progress::bar(grid.len() as u64, "codebook");
    if !opts.show_progress {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar.set_message(format!("{} codebook", category.name()));
    let codebook = codebook::build(header, grid, &canonical.mesh, &mut models.encoder, |done| {
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();
    codebook.save(&path)?;
    // Track with the codes as stored (int8), so a fresh build and a cached codebook give the
    // same poses bit for bit.
    let codebook = Codebook::load(&path, &codebook.header)?;
    Ok(CategoryKit {
        models,
        codebook,
        codebook_build_s: start.elapsed().as_secs_f32(),
        canonical_extents,
    })
}

/// Make a tracker from a kit.
///
/// # Errors
/// An encoder cannot be forked.
pub fn make_tracker(
    kit: &CategoryKit,
    k: Intrinsics,
    params: TrackerParams,
    threads: usize,
) -> crate::Result<Tracker> {
    let mut encoders = Vec::with_capacity(threads.max(1));
    for _ in 0..threads.clamp(1, 2) {
        encoders.push(kit.models.encoder.fork()?);
    }
    let shape = if params.shape.refine_every_frames > 0 {
        let mlp = crate::shape::sdf_mlp::SdfMlp::load(&kit.models.sdf_weights).map_err(|e| {
            crate::nn::ModelError::Manifest {
                path: kit.models.sdf_weights.clone(),
                message: e.to_string(),
            }
        })?;
        Some(crate::tracker::refine::ShapeStage::new(
            params.shape,
            &k,
            kit.models.latentnet.fork()?,
            mlp,
            kit.models.manifest.category.is_y_symmetric(),
        )?)
    } else {
        None
    };
    Ok(Tracker::new(
        kit.models.manifest.category,
        k,
        params,
        kit.codebook.clone(),
        encoders,
        shape,
    ))
}

/// What `icaps track` measured.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct TrackSummary {
    pub sequences: usize,
    pub frames: usize,
    pub predictions: usize,
    /// Per-frame tracker time, milliseconds.
    pub median_ms: f32,
    pub p99_ms: f32,
    /// First-frame initialisation time, milliseconds (median over sequences).
    pub median_init_ms: f32,
    pub reinitialisations: usize,
    /// Sequences whose final shape was written (with `shapes`).
    pub shapes: usize,
    /// Keyframe refinements accepted and rejected (by the sanity limits).
    pub refinements_accepted: u32,
    pub refinements_rejected: u32,
    /// Median milliseconds of a keyframe's refinement.
    pub median_refine_ms: f32,
    /// Median milliseconds per stage over the tracking frames.
    pub stage_median_ms: crate::tracker::StageTimes,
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
/// `<shapes_dir>/<scene>_<instance>.ply`, and name it, with the latent, in the sequence's last
/// prediction (the last of `preds`, if it is this sequence's). `false` (nothing written) when
/// the tracker has no shape: no accepted refinement, or its latent decodes to no surface.
fn export_shape(
    tracker: &mut Tracker,
    out: &Path,
    scene: &str,
    instance: u8,
    preds: &mut [Prediction],
) -> crate::Result<bool> {
    let Some(last) = preds
        .last_mut()
        .filter(|p| p.sequence == scene && p.track_id == instance as u32)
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
    let name = format!("{scene}_{instance}.ply");
    mesh.write_ply(dir.join(&name))?;
    let folder = dir.file_name().map(|f| f.to_string_lossy().into_owned());
    last.shape_ply = folder.map(|f| format!("{f}/{name}"));
    last.latent = tracker.latent().map(<[f32]>::to_vec);
    Ok(true)
}

/// Track every target sequence of `dataset` and write the predictions to `out`.
///
/// # Errors
/// The dataset, the models or the output cannot be read or written.
pub fn run(dataset: &Path, out: &Path, opts: &TrackOptions) -> crate::Result<TrackSummary> {
    let ds = Dataset::open(dataset)?;
    let k = ds.info().intrinsics;
    let config = opts.load_config()?;
    let mut kits: HashMap<Category, CategoryKit> = HashMap::new();
    let mut preds = Vec::new();
    let mut times = Vec::new();
    let mut inits = Vec::new();
    let mut stages: Vec<crate::tracker::StageTimes> = Vec::new();
    let mut summary = TrackSummary::default();
    let sequences: Vec<(String, u8, Category, u32)> = ds
        .info()
        .scenes
        .iter()
        .flat_map(|s| {
            s.objects
                .iter()
                .filter(|o| o.target)
                .map(|o| (s.name.clone(), o.instance_id, o.category, s.frames))
        })
        .filter(|(_, _, c, _)| opts.categories.as_ref().is_none_or(|cs| cs.contains(c)))
        .collect();
    let total: u64 = sequences
        .iter()
        .map(|s| opts.max_frames.map_or(s.3, |m| s.3.min(m)) as u64)
        .sum();
    let bar = progress::bar(total, "tracking");
    if !opts.show_progress {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    for (scene, instance, category, frames) in &sequences {
        if !kits.contains_key(category) {
            kits.insert(*category, load_kit(*category, opts)?);
        }
        let kit = &kits[category];
        let params = opts.tracker_params(&config, *category);
        let mut tracker = make_tracker(kit, k, params, opts.threads)?;
        bar.set_message(format!("{scene}/{}", category.name()));
        summary.sequences += 1;
        let frames = opts.max_frames.map_or(*frames, |m| (*frames).min(m));
        for frame in 0..frames {
            let data = ds.read_frame(scene, frame)?;
            bar.inc(1);
            summary.frames += 1;
            let depth = DepthView {
                width: data.width,
                height: data.height,
                depth_mm: &data.depth_mm,
            };
            // This frame's detections of the category; before the track starts, only the
            // object the user asked for (its first detection).
            let started = tracker.state() != TrackState::Waiting;
            let masks: Vec<ObjectMask<'_>> = data
                .annotation
                .detections
                .iter()
                .filter(|d| d.category == *category)
                .filter(|d| started || d.track_id == *instance)
                .map(|d| ObjectMask {
                    bbox_px: d.bbox_px,
                    mask: &data.detection_mask,
                    id: d.det_id,
                })
                .collect();
            let t0 = Instant::now();
            let mut single_ok = false;
            if opts.single_frame {
                // Every frame afresh from the detection of this object (the detector's track
                // id names it, as the first frame does in tracking).
                if let Some(d) = data
                    .annotation
                    .detections
                    .iter()
                    .find(|d| d.category == *category && d.track_id == *instance)
                {
                    let m = ObjectMask {
                        bbox_px: d.bbox_px,
                        mask: &data.detection_mask,
                        id: d.det_id,
                    };
                    single_ok = tracker.initialise(depth, &m)?;
                }
            }
            let outcome = if opts.single_frame {
                None
            } else {
                Some(tracker.step(depth, &masks)?)
            };
            let ms = t0.elapsed().as_secs_f32() * 1e3;
            if opts.single_frame {
                if single_ok {
                    inits.push(ms);
                }
            } else if outcome.is_some_and(|o| o.initialised) {
                if started {
                    summary.reinitialisations += 1;
                } else {
                    inits.push(ms);
                }
            } else {
                times.push(ms);
                if let Some(o) = outcome {
                    stages.push(o.times);
                }
            }
            let pose = match outcome {
                Some(o) => o.pose,
                None if !single_ok => None,
                None => tracker.pose(),
            };
            if let Some(pose) = pose {
                let extents = match outcome.and_then(|o| o.extents) {
                    Some(e) => e.map(|v| v * pose.size_m),
                    None => kit.extents_m(pose.size_m),
                };
                let mut p =
                    Prediction::new(scene, frame, *instance as u32, *category, &pose, extents);
                p.time_ms = Some(ms);
                preds.push(p);
            }
        }
        if opts.shapes {
            if export_shape(&mut tracker, out, scene, *instance, &mut preds)? {
                summary.shapes += 1;
            } else {
                eprintln!("{scene}/{}: no shape to export", category.name());
            }
        }
        let (a, r) = tracker.refinement_counts();
        summary.refinements_accepted += a;
        summary.refinements_rejected += r;
    }
    bar.finish_and_clear();
    let mut refine_ms: Vec<f32> = stages
        .iter()
        .map(|t| t.refine_ms)
        .filter(|&t| t > 0.0)
        .collect();
    summary.median_refine_ms = percentile(&mut refine_ms, 0.5);
    write_predictions(out, &preds)?;
    summary.predictions = preds.len();
    summary.median_ms = percentile(&mut times, 0.5);
    summary.p99_ms = percentile(&mut times, 0.99);
    summary.median_init_ms = percentile(&mut inits, 0.5);
    let median = |f: fn(&crate::tracker::StageTimes) -> f32| {
        let mut v: Vec<f32> = stages.iter().map(f).collect();
        percentile(&mut v, 0.5)
    };
    summary.stage_median_ms = crate::tracker::StageTimes {
        crop_ms: median(|t| t.crop_ms),
        encode_ms: median(|t| t.encode_ms),
        similarity_ms: median(|t| t.similarity_ms),
        filter_ms: median(|t| t.filter_ms),
        refine_ms: median(|t| t.refine_ms),
        total_ms: median(|t| t.total_ms),
    };
    Ok(summary)
}
