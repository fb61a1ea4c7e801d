//! The real-time path: a source through the pipeline (capture thread → lock-free exchange →
//! tracker thread → sinks). `icaps stream` replays one scene of our dataset layout and follows
//! the targets the user names (by the detector's track hint); `icaps track --source SPEC`
//! ([`run_source`]) follows every detection of the named categories that any source gives (a
//! recording, a camera), a track per object from a fixed pool. The poses go to a prediction
//! file and one TUM trajectory per object, optionally to overlay pictures and the reconstructed
//! shapes as PLY (`--viz`). Prints the per-stage telemetry and the dropped frames.

use crate::Category;
use crate::app::track::{self as dataset_track, TrackOptions, load_kit};
use crate::config::Config;
use crate::frame::DepthFrame;
use crate::pipeline::{self, DropPolicy, PipelineConfig, PipelineSummary};
use crate::report::{FrameProcessor, PoseReport};
use crate::sink::jsonl::JsonlSink;
use crate::sink::ros2::Ros2Names;
use crate::sink::tum::TumSink;
use crate::sink::{PoseSink, SinkContext, SinkSpec};
use crate::source::replay::ReplaySource;
use crate::source::{DepthSource, Pacing};
use crate::tracker::processor::{MAX_TRACKS, Mode, StartOn, StreamTracker, Track};
use crate::viz::stream::StreamViz;
use std::path::{Path, PathBuf};

/// Grid resolution of the reconstructed shapes written as PLY.
const PLY_RESOLUTION: usize = 48;

/// What every streaming run shares.
#[derive(Debug, Clone)]
pub struct OutputOptions {
    /// Predictions (`predictions.jsonl`) and TUM trajectories go here.
    pub out: PathBuf,
    /// Overlay pictures and the reconstructed shapes (PLY) go here.
    pub viz: Option<PathBuf>,
    /// One picture every this many frames.
    pub viz_every: u64,
    /// More sinks beside the prediction file and the trajectories (UDP, ROS 2 over Zenoh, …).
    pub sinks: Vec<SinkSpec>,
    /// The ROS 2 names of the Zenoh and bag sinks.
    pub ros2: Ros2Names,
}

/// What a streaming run did.
#[derive(Debug)]
pub struct StreamReport {
    pub pipeline: PipelineSummary,
    /// Overlay pictures written.
    pub pictures: u64,
    /// Reconstructed shapes written as PLY.
    pub shapes: Vec<PathBuf>,
    /// What the extra sinks (UDP, Zenoh) reported: sends made, dropped, failed.
    pub sink_notes: Vec<String>,
    /// What the source reported (e.g. detections from a file it could not match).
    pub source_notes: Vec<String>,
}

/// Options of `icaps stream`.
#[derive(Debug, Clone)]
pub struct StreamOptions {
    pub scene: String,
    /// Replay at the recorded rate with latest-frame-wins (a live sensor); otherwise as fast as
    /// possible, every frame processed.
    pub realtime: bool,
    pub track: TrackOptions,
    pub output: OutputOptions,
}

/// Run the scene through the pipeline; writes `out/predictions.jsonl` and `out/<scene>_track<id>.txt`.
///
/// # Errors
/// The recording, the models or the outputs cannot be read or written.
pub fn run(dataset: &Path, opts: &StreamOptions) -> crate::Result<StreamReport> {
    let ds = crate::dataset::Dataset::open(dataset)?;
    let k = ds.info().intrinsics;
    let scene = ds
        .info()
        .scenes
        .iter()
        .find(|s| s.name == opts.scene)
        .ok_or_else(|| {
            crate::Error::Usage(format!(
                "no scene {:?} in {}",
                opts.scene,
                dataset.display()
            ))
        })?
        .clone();
    let rate = ds.info().rate_hz;
    let tracker_config = opts.track.load_config()?;
    let targets = dataset_track::targets(&scene, &opts.track);
    let tracks = dataset_track::scene_tracks(
        &targets,
        k,
        &tracker_config,
        &opts.track,
        &mut Default::default(),
    )?;
    let pacing = if opts.realtime {
        Pacing::Recorded { fps: rate }
    } else {
        Pacing::AsFastAsPossible
    };
    let mut source = ReplaySource::new(ds, &scene.name, pacing)?;
    stream(
        &mut source,
        tracks,
        &scene.name,
        &tracker_config,
        opts.realtime,
        &opts.output,
    )
}

/// Options of `icaps track --source`.
#[derive(Debug, Clone)]
pub struct SourceRunOptions {
    /// Track every detection of these categories.
    pub categories: Vec<Category>,
    /// At most this many objects of each category at once.
    pub objects_per_category: usize,
    /// A live source: latest frame wins, the config's frame budget applies.
    pub realtime: bool,
    pub track: TrackOptions,
    pub output: OutputOptions,
}

/// Track every object of the named categories that `source`'s detections show; `name` names
/// the stream in the outputs.
///
/// # Errors
/// No category named, too many tracks, the models or the outputs fail, or the source fails for
/// good.
pub fn run_source(
    source: &mut dyn DepthSource,
    name: &str,
    opts: &SourceRunOptions,
) -> crate::Result<StreamReport> {
    if opts.categories.is_empty() {
        return Err(crate::Error::Usage(
            "name the categories to track (--categories mug,bowl)".into(),
        ));
    }
    let count = opts.categories.len() * opts.objects_per_category;
    if count == 0 || count > MAX_TRACKS {
        return Err(crate::Error::Usage(format!(
            "{} categories × {} objects = {count} tracks; 1 to {MAX_TRACKS} are supported",
            opts.categories.len(),
            opts.objects_per_category
        )));
    }
    let tracker_config = opts.track.load_config()?;
    let k = source.intrinsics();
    let mut tracks = Vec::with_capacity(count);
    for &category in &opts.categories {
        let kit = load_kit(category, &opts.track)?;
        let params = opts.track.tracker_params(&tracker_config, category);
        for _ in 0..opts.objects_per_category {
            tracks.push(Track {
                tracker: kit.tracker(k, params, opts.track.threads)?,
                track_id: tracks.len() as u32,
                start: StartOn::Unclaimed,
                default_extents: kit.canonical_extents,
            });
        }
    }
    stream(
        source,
        tracks,
        name,
        &tracker_config,
        opts.realtime,
        &opts.output,
    )
}

/// Run `tracks` over `source` through the pipeline into the prediction file, the TUM
/// trajectories and the overlays; then write the reconstructed shapes.
fn stream(
    source: &mut dyn DepthSource,
    tracks: Vec<Track>,
    name: &str,
    tracker_config: &Config,
    realtime: bool,
    output: &OutputOptions,
) -> crate::Result<StreamReport> {
    let out = &output.out;
    std::fs::create_dir_all(out).map_err(|source| crate::Error::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let mut jsonl = JsonlSink::create(out.join("predictions.jsonl"), name)?;
    let stem = name.replace(['/', '\\'], "_");
    let mut tum = TumSink::new(out, &stem)?;
    let mut extra = SinkSpec::open_all(
        &output.sinks,
        &SinkContext {
            sequence: name.to_string(),
            ros2: output.ros2.clone(),
        },
    )?;
    let mut sinks: [&mut dyn PoseSink; 3] = [&mut jsonl, &mut tum, &mut extra];
    // The config's queue; the drop policy follows the mode (a realtime run behaves as a live
    // sensor, an offline one processes every frame).
    let config = PipelineConfig {
        drop_policy: if realtime {
            DropPolicy::LatestWins
        } else {
            DropPolicy::Block
        },
        // The telemetry counts the frames over the budget either way (the tracker keeps to it
        // only where its own `frame_budget` says so).
        frame_budget_ms: tracker_config.budget.frame_s * 1000.0,
        ..tracker_config.pipeline
    };
    let mut processor =
        StreamTracker::new(tracks, Mode::Track).map_err(|e| crate::Error::Usage(e.to_string()))?;
    let mut viz = match &output.viz {
        Some(dir) => {
            let (w, h) = source.size();
            Some(StreamViz::new(dir, output.viz_every, w, h)?)
        }
        None => None,
    };
    let pipeline = match &mut viz {
        Some(viz) => {
            let mut drawn = Drawn {
                tracker: &mut processor,
                viz,
            };
            pipeline::run(source, &mut drawn, &mut sinks, &config)?
        }
        None => pipeline::run(source, &mut processor, &mut sinks, &config)?,
    };
    let mut report = StreamReport {
        pipeline,
        pictures: 0,
        shapes: Vec::new(),
        sink_notes: Vec::new(),
        source_notes: Vec::new(),
    };
    extra.notes(&mut report.sink_notes);
    source.notes(&mut report.source_notes);
    if let Some(viz) = &mut viz {
        report.pictures = viz.finish()?;
        let dir = viz.dir().to_path_buf();
        for track in processor.tracks_mut() {
            let Some(mesh) = track.tracker.shape_mesh_m(PLY_RESOLUTION) else {
                continue;
            };
            let path = dir.join(format!(
                "shape_track{}_{}.ply",
                track.track_id,
                track.tracker.category().name()
            ));
            mesh.write_ply(&path)?;
            report.shapes.push(path);
        }
    }
    Ok(report)
}

/// Grid resolution of the shapes drawn in the overlay pictures.
const VIZ_SHAPE_RESOLUTION: usize = 24;

/// The frame processor with overlay pictures (`--viz`): each frame is tracked, then drawn with
/// its report; a track's shape is decoded for the pictures when a keyframe refined it.
struct Drawn<'a> {
    tracker: &'a mut StreamTracker,
    viz: &'a mut StreamViz,
}

impl FrameProcessor for Drawn<'_> {
    fn process(&mut self, frame: &DepthFrame, report: &mut PoseReport) {
        self.tracker.process(frame, report);
        for o in report.objects.iter().filter(|o| o.refined) {
            let track = self
                .tracker
                .tracks_mut()
                .iter_mut()
                .find(|t| t.track_id == o.track_id);
            if let Some(mesh) = track.and_then(|t| t.tracker.surface(VIZ_SHAPE_RESOLUTION)) {
                self.viz.set_shape(o.track_id, mesh);
            }
        }
        self.viz.record(frame, report);
    }
}
