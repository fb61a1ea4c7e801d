//! `icaps stream`: one scene of a recording through the real-time pipeline: a capture thread
//! replays it (at the recorded rate, or as fast as possible), the tracker thread follows every
//! target the user names (by the detector's track hint), and the poses go to a prediction file
//! and one TUM trajectory per object. Prints the per-stage telemetry and the dropped frames.

use crate::app::track::{TrackOptions, load_kit, make_tracker};
use crate::pipeline::{self, DropPolicy, PipelineConfig, PipelineSummary};
use crate::sink::PoseSink;
use crate::sink::jsonl::JsonlSink;
use crate::sink::tum::TumSink;
use crate::source::Pacing;
use crate::source::replay::ReplaySource;
use crate::tracker::processor::{StartOn, StreamTracker, Track};
use std::path::Path;

/// Options of `icaps stream`.
#[derive(Debug, Clone)]
pub struct StreamOptions {
    pub scene: String,
    /// Replay at the recorded rate with latest-frame-wins (a live sensor); otherwise as fast as
    /// possible, every frame processed.
    pub realtime: bool,
    pub track: TrackOptions,
}

/// Run the scene through the pipeline; writes `out/predictions.jsonl` and `out/<scene>_track<id>.txt`.
///
/// # Errors
/// The recording, the models or the outputs cannot be read or written.
pub fn run(dataset: &Path, out: &Path, opts: &StreamOptions) -> crate::Result<PipelineSummary> {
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
    let mut tracks = Vec::new();
    for o in scene.objects.iter().filter(|o| o.target) {
        let kit = load_kit(o.category, &opts.track)?;
        let params = opts.track.tracker_params(&tracker_config, o.category);
        tracks.push(Track {
            tracker: make_tracker(&kit, k, params, opts.track.threads)?,
            track_id: o.instance_id as u32,
            start: StartOn::Hint(o.instance_id as u32),
            default_extents: kit.canonical_extents,
        });
    }
    let pacing = if opts.realtime {
        Pacing::Recorded { fps: rate }
    } else {
        Pacing::AsFastAsPossible
    };
    let mut source = ReplaySource::new(ds, &scene.name, pacing)?;
    std::fs::create_dir_all(out).map_err(|source| crate::Error::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let mut jsonl = JsonlSink::create(out.join("predictions.jsonl"), &scene.name)?;
    let mut tum = TumSink::new(out, &scene.name)?;
    let mut sinks: [&mut dyn PoseSink; 2] = [&mut jsonl, &mut tum];
    // The config's queue; the drop policy follows the replay mode (a realtime replay behaves as
    // a live sensor, an offline one processes every frame).
    let config = PipelineConfig {
        drop_policy: if opts.realtime {
            DropPolicy::LatestWins
        } else {
            DropPolicy::Block
        },
        frame_budget_ms: if opts.realtime {
            tracker_config.budget.frame_s * 1000.0
        } else {
            0.0
        },
        ..tracker_config.pipeline
    };
    let mut processor = StreamTracker::new(tracks);
    pipeline::run(&mut source, &mut processor, &mut sinks, &config)
}
