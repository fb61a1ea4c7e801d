//! The `icaps` command line: argument parsing and error printing only; the commands live in
//! `icaps::app`.

use clap::{Args, Parser, Subcommand, ValueEnum};
use icaps::app;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "icaps",
    version,
    about = "Category-level 6D object pose, size and shape tracking from depth (iCaps)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once per run: the size of the largest variant (`track` with its source options) costs
// nothing, and boxing it would only obscure the clap definitions.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Command {
    /// Run the built-in demo: no dataset, no device needed.
    #[cfg(feature = "world")]
    Demo {
        /// Output folder.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
    },
    /// Write a named synthetic benchmark suite (smoke, synth275) in the NOCS-REAL275 layout.
    #[cfg(feature = "world")]
    Synth {
        /// Suite name: smoke or synth275.
        #[arg(long)]
        suite: String,
        /// Output folder (created; must be empty or absent).
        #[arg(long)]
        out: PathBuf,
        /// Seed (default: the suite's own, so the same name gives the same data).
        #[arg(long)]
        seed: Option<u64>,
        /// Frames per scene (default: the suite's own).
        #[arg(long)]
        frames: Option<u32>,
        /// Track your own objects: the targets from a folder of meshes, DIR/<category>/NAME.obj
        /// (.stl, .ply), in the category's canonical orientation (see the README), instead of the
        /// generated test instances.
        #[arg(long, value_name = "DIR")]
        meshes: Option<PathBuf>,
        /// Metres per unit of the --meshes files (0.001 for millimetres).
        #[arg(long, default_value_t = 1.0, requires = "meshes")]
        mesh_unit_m: f32,
        /// Up axis of the --meshes files: +x, -x, +y, -y, +z, -z.
        #[arg(long, default_value = "+y", requires = "meshes")]
        up: icaps::mesh::UpAxis,
    },
    /// Write a category's training data (auto-encoder pairs, SDF samples, partial clouds).
    #[cfg(feature = "world")]
    Datagen {
        /// Category: bottle, bowl, camera, can, laptop, mug.
        #[arg(long)]
        category: icaps::Category,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Train on the meshes in this folder (OBJ/PLY/STL) instead of the procedural ones.
        #[arg(long)]
        meshes: Option<PathBuf>,
        /// Up axis of the user's meshes: +x, -x, +y, -y, +z, -z.
        #[arg(long, default_value = "+y")]
        up: icaps::mesh::UpAxis,
        /// A tiny data set for smoke tests (seconds).
        #[arg(long)]
        tiny: bool,
        /// Auto-encoder pairs (default: 40000, tiny: 64).
        #[arg(long)]
        pairs: Option<usize>,
        #[arg(long)]
        seed: Option<u64>,
    },
    /// Score a prediction file against a dataset's ground truth (the paper's Tables I and II).
    #[cfg(feature = "world")]
    Eval {
        /// Dataset root (ours or NOCS-REAL275 converted).
        #[arg(long)]
        dataset: PathBuf,
        /// Prediction file (JSON lines, see the README).
        #[arg(long)]
        pred: PathBuf,
        /// Where to write the JSON report (default: next to the predictions, `.eval.json`).
        #[arg(long)]
        json: Option<PathBuf>,
        /// Only the first this many frames of every sequence (for runs that tracked fewer).
        #[arg(long, value_parser = ranged(1u32, u32::MAX))]
        max_frames: Option<u32>,
        /// Also write the failure report: every frame failing IoU25 or 5°5cm, classified, per
        /// category and per track (Markdown here, JSON beside it as `.json`).
        #[arg(long, value_name = "OUT.md")]
        failures: Option<PathBuf>,
    },
    /// Write the ground truth as a prediction file, optionally perturbed by known offsets (to
    /// check the yardstick; never part of tracking).
    Oracle {
        #[arg(long)]
        dataset: PathBuf,
        /// Output prediction file (JSON lines).
        #[arg(long)]
        out: PathBuf,
        /// Translation offset x,y,z in centimetres (camera frame).
        #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
        translate_cm: Option<Vec<f32>>,
        /// Rotation offset as a rotation vector x,y,z in degrees (object frame).
        #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
        rotate_deg: Option<Vec<f32>>,
        /// Size factor.
        #[arg(long, default_value_t = 1.0)]
        scale: f32,
    },
    /// Track objects: every target sequence of a dataset (--dataset, for `icaps eval`), or every
    /// detection of --categories in a depth stream (--source: a recording, a camera).
    #[command(group(clap::ArgGroup::new("input").required(true).args(["dataset", "source"])))]
    Track {
        /// Dataset root (ours or NOCS-REAL275 converted): every target sequence is tracked from
        /// its first detection and the prediction file written, for `icaps eval`.
        #[arg(long)]
        dataset: Option<PathBuf>,
        /// Or any depth source (a recording, a camera; see --source below): every detection of
        /// --categories is tracked through the real-time pipeline.
        #[command(flatten)]
        input: SourceArgs,
        /// With --source: the detections from this file (JSON lines of boxes and masks per
        /// frame, from your own detector; see "Detections from your detector" in the README)
        /// instead of the recording's own; `udp:HOST:PORT`: the same lines live, one datagram
        /// per image, received on that address; `ros2:TOPIC[@ENDPOINT]`: a ROS 2 detector's
        /// vision_msgs/Detection2DArray on TOPIC and its mono8 masks on TOPIC/mask, over Zenoh
        /// (feature zenoh; TOPIC under --ros-namespace unless it starts with /).
        #[arg(long)]
        detections: Option<PathBuf>,
        /// With --source: at most this many objects of each category at once.
        #[arg(long, default_value_t = 1)]
        objects: usize,
        /// With --source: where the detections come from: `source` (the recording's own, e.g.
        /// BOP masks) or `tabletop` (support plane + clusters standing on it, all labelled with
        /// the one category of --categories).
        #[arg(long, value_enum, default_value_t = DetectorArg::Source)]
        detector: DetectorArg,
        /// With --detector tabletop: track only this cluster (0-based, left to right along
        /// the table in the first frame).
        #[arg(long)]
        cluster: Option<usize>,
        /// With --source: write overlay pictures and the reconstructed shapes (PLY) here.
        #[arg(long)]
        viz: Option<PathBuf>,
        /// With --source: also publish the poses here (repeatable): udp:HOST:PORT (one JSON
        /// datagram per frame), zenoh[:ENDPOINT] (ROS 2 topics: Detection3DArray, TF and a
        /// PoseStamped per track; feature zenoh), mcap:FILE (the same as a ROS 2 bag),
        /// jsonl:FILE, tum:DIR.
        #[arg(long = "sink")]
        sinks: Vec<icaps::sink::SinkSpec>,
        #[command(flatten)]
        ros2: Ros2Args,
        /// One overlay picture every this many frames.
        #[arg(long, default_value_t = 1, value_parser = ranged(1u64, 1_000_000))]
        viz_every: u64,
        /// Output prediction file (JSON lines); with --source, all outputs go to its folder.
        #[arg(long, default_value = "out/track/predictions.jsonl")]
        out: PathBuf,
        /// Model root (default: the shipped models/).
        #[arg(long)]
        models: Option<PathBuf>,
        /// Encoder precision.
        #[arg(long, value_enum, default_value_t = PrecisionArg::F32)]
        precision: PrecisionArg,
        /// Particles (1 to 10000, as `filter.particles`).
        #[arg(long, value_parser = particle_count)]
        particles: Option<usize>,
        /// Rotation grid level of the codebook (default: the config's).
        #[arg(long, value_parser = ranged(0u32, 6))]
        grid_level: Option<u32>,
        /// Tracker configuration (default: the shipped firmware_config/tracker.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Encoder threads (1 or 2).
        #[arg(long, default_value_t = 2, value_parser = ranged(1usize, 2))]
        threads: usize,
        /// Start every frame afresh from its detection (the paper's single-frame mode).
        #[arg(long)]
        single_frame: bool,
        /// Only these categories (comma-separated).
        #[arg(long, value_delimiter = ',')]
        categories: Option<Vec<icaps::Category>>,
        /// At most this many frames per sequence.
        #[arg(long, value_parser = ranged(1u32, u32::MAX))]
        max_frames: Option<u32>,
        /// Refine shape and pose every this many frames (0: never; default 10).
        #[arg(long, value_parser = ranged(0u32, 10_000))]
        refine_every: Option<u32>,
        /// Refine against the SDF decoder's prior-mean shape instead of LatentNet's (the
        /// paper's "w/o LatentNet" ablation).
        #[arg(long)]
        no_latentnet: bool,
        /// With --dataset: write each sequence's final shape (PLY) into `<out stem>_shapes/`
        /// and name it in the predictions, so `icaps eval` reports the Chamfer distance.
        #[arg(long)]
        shapes: bool,
    },
    /// One scene through the real-time pipeline (capture thread → tracker thread → sinks):
    /// writes predictions and TUM trajectories, prints per-stage telemetry and dropped frames.
    Stream {
        #[arg(long)]
        dataset: PathBuf,
        #[arg(long)]
        scene: String,
        #[arg(long, default_value = "out/stream")]
        out: PathBuf,
        /// Replay at the recorded rate, latest frame wins (as a live sensor would).
        #[arg(long)]
        realtime: bool,
        /// Particles (1 to 10000, as `filter.particles`).
        #[arg(long, value_parser = particle_count)]
        particles: Option<usize>,
        #[arg(long, default_value_t = 2, value_parser = ranged(1usize, 2))]
        threads: usize,
        /// Tracker configuration (default: the shipped firmware_config/tracker.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Write overlay pictures and the reconstructed shapes (PLY) here.
        #[arg(long)]
        viz: Option<PathBuf>,
        /// One overlay picture every this many frames.
        #[arg(long, default_value_t = 1, value_parser = ranged(1u64, 1_000_000))]
        viz_every: u64,
    },
    /// The live path for a given time under injected faults (dropped, corrupt and stalled
    /// frames, a camera that disconnects and comes back, a UDP peer that goes away, the object
    /// leaving the view): prints the resident memory over time, what was injected, what was
    /// seen and recovered. Exits 1 when memory grew or a fault was not recovered.
    #[cfg(feature = "world")]
    Soak {
        /// How long, minutes.
        #[arg(long, default_value_t = 60.0)]
        minutes: f64,
        /// One memory sample every this many seconds.
        #[arg(long, default_value_t = 30.0)]
        sample_s: f64,
        /// Tracker configuration (default: the shipped firmware_config/tracker.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Outputs (predictions, trajectories).
        #[arg(long, default_value = "out/soak")]
        out: PathBuf,
    },
    /// The timing-budget benchmark: every target of a dataset through the pipeline at each
    /// particle count; prints per-stage p50/p99, FPS, accuracy and peak memory.
    #[cfg(feature = "world")]
    Bench {
        /// Dataset root (default: data/synth275, made by `icaps synth --suite synth275`).
        #[arg(long, default_value = "data/synth275")]
        dataset: PathBuf,
        /// Particle counts (comma-separated).
        #[arg(long, value_delimiter = ',', default_value = "100", value_parser = particle_count)]
        particles: Vec<usize>,
        /// Only the first N scenes.
        #[arg(long)]
        scenes: Option<usize>,
        /// Refine every this many frames (comma-separated, e.g. 1,10; 0: never; default: the
        /// config's).
        #[arg(long, value_delimiter = ',', value_parser = ranged(0u32, 10_000))]
        refine_every: Vec<u32>,
        /// Tracker configuration (default: the shipped firmware_config/tracker.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Encoder threads (1 or 2).
        #[arg(long, default_value_t = 2, value_parser = ranged(1usize, 2))]
        threads: usize,
        /// Outputs (per-run predictions, bench.json, bench.md).
        #[arg(long, default_value = "out/bench")]
        out: PathBuf,
        /// A previous release's `icaps` binary: it repeats each run right after, with the same
        /// flags, and the table gives the speed ratio.
        #[arg(long)]
        baseline: Option<PathBuf>,
    },
    /// Record a source (e.g. `synthetic`, a device, any recording) into our dataset layout:
    /// depth, detections and masks, no ground truth.
    Record {
        #[command(flatten)]
        source: SourceArgs,
        /// Output dataset folder (must not hold a finished dataset).
        #[arg(long)]
        out: PathBuf,
        /// Stop after this many frames.
        #[arg(long)]
        frames: Option<u64>,
    },
    /// Write one scene of a dataset as a TUM RGB-D folder, a BOP scene, a raw u16 dump or a
    /// ROS 2 bag (MCAP).
    Export {
        #[arg(long)]
        dataset: PathBuf,
        #[arg(long)]
        scene: String,
        /// tum, bop, raw, mcap (OUT is the bag file) or detections (OUT is a `--detections`
        /// file of the scene's boxes and masks).
        #[arg(long)]
        format: app::export::ExportFormat,
        #[arg(long)]
        out: PathBuf,
    },
    /// The shape classifier that labels tabletop clusters with their category (what
    /// --detector tabletop uses with several --categories).
    Labels {
        #[command(subcommand)]
        command: LabelsCommand,
    },
    /// Build (or check the cache of) a category's codebook.
    Codebook {
        #[arg(long)]
        category: icaps::Category,
        /// Model root (default: the shipped models/).
        #[arg(long)]
        models: Option<PathBuf>,
        #[arg(long, default_value_t = 2, value_parser = ranged(0u32, 6))]
        grid_level: u32,
    },
    /// Measure the auto-encoder gate: rotation retrieval of held-out instances against the
    /// codebook, at the true translation and size.
    #[cfg(feature = "world")]
    Gates {
        /// Categories (comma-separated; default all six).
        #[arg(long, value_delimiter = ',')]
        categories: Option<Vec<icaps::Category>>,
        #[arg(long, default_value_t = 400)]
        views: usize,
        /// Encoder precision.
        #[arg(long, value_enum, default_value_t = PrecisionArg::F32)]
        precision: PrecisionArg,
        #[arg(long, default_value_t = 2, value_parser = ranged(0u32, 6))]
        grid_level: u32,
        /// Model root (default: the shipped models/), e.g. a training run's output to gate
        /// before it replaces the shipped one.
        #[arg(long)]
        models: Option<PathBuf>,
        /// Also write the results as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// List the depth cameras this build can open (V4L2, OpenNI2) with their depth modes.
    Devices,
    /// Propose objects with the tabletop detector (no external detector): plane, masks, boxes.
    Detect {
        /// Dataset root (the folder with dataset.json).
        #[arg(long)]
        dataset: PathBuf,
        /// Scene folder name, e.g. scene_1.
        #[arg(long)]
        scene: String,
        #[arg(long, default_value_t = 0)]
        frame: u32,
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
    },
    /// Check configuration files.
    Config {
        #[command(subcommand)]
        command: ConfigCommand,
    },
    /// Check model folders.
    Models {
        #[command(subcommand)]
        command: ModelsCommand,
    },
    /// Write a PNG of one frame: depth, masks, detections, ground-truth and predicted boxes.
    View {
        #[arg(long)]
        dataset: PathBuf,
        /// Scene folder name, e.g. scene_1.
        #[arg(long)]
        scene: String,
        #[arg(long, default_value_t = 0)]
        frame: u32,
        /// Prediction file whose boxes are drawn as well.
        #[arg(long)]
        pred: Option<PathBuf>,
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
    },
}

/// The ROS 2 names of the zenoh and mcap sinks (see `icaps::sink::ros2`).
#[derive(Args)]
struct Ros2Args {
    /// ROS 2 domain of the zenoh and mcap sinks, 0 to 232 (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    ros_domain_id: Option<u32>,
    /// The receiving system's ROS 2 distribution: humble (no type hashes), or iron, jazzy,
    /// kilted, rolling.
    #[arg(long, default_value = "jazzy")]
    ros_distro: icaps::sink::ros2::Distro,
    /// Namespace of the topics, e.g. /robot1.
    #[arg(long, default_value = "/")]
    ros_namespace: String,
    /// header.frame_id of every message: the camera's optical frame in your TF tree.
    #[arg(long, default_value = "camera_depth_optical_frame")]
    ros_frame_id: String,
}

impl Ros2Args {
    /// The names, checked against the ROS 2 rules.
    fn names(&self) -> icaps::Result<icaps::sink::ros2::Ros2Names> {
        use icaps::sink::ros2::{Ros2Names, domain_id_from_env};
        let env = std::env::var("ROS_DOMAIN_ID").ok();
        let domain_id = match self.ros_domain_id {
            Some(d) => d,
            None => domain_id_from_env(env.as_deref()).map_err(icaps::Error::Usage)?,
        };
        let names = Ros2Names {
            domain_id,
            distro: self.ros_distro,
            namespace: self.ros_namespace.clone(),
            frame_id: self.ros_frame_id.clone(),
            ..Ros2Names::default()
        };
        names
            .validate()
            .map_err(|e| icaps::Error::Usage(e.to_string()))?;
        Ok(names)
    }
}

/// A depth source and the options beside it (see `icaps::app::source_spec`).
#[derive(Args)]
struct SourceArgs {
    /// synthetic[:SEED], dataset:DIR[#SCENE], tum:DIR, bop:DIR[#SCENE], raw:FILE, or a camera:
    /// v4l:/dev/videoN, v4l:NAME, openni:, openni:URI, openni:FILE.oni (with --camera).
    #[arg(long, value_parser = SourceSpecParser)]
    source: Option<icaps::app::source_spec::SourceSpec>,
    /// Camera file for tum:, raw: (default: camera.toml in the recording's folder) and cameras.
    #[arg(long)]
    camera: Option<PathBuf>,
    /// Millimetres per raw depth unit (default: TUM's 0.2 for tum:, the camera's for raw:).
    #[arg(long, value_parser = ranged(0.001f64, 1000.0))]
    depth_unit_mm: Option<f64>,
    /// Frame rate of bop: and raw: streams, which record none (default 30).
    #[arg(long, value_parser = ranged(0.1f32, 1000.0))]
    rate_hz: Option<f32>,
    /// bop: detections from the visible masks of these objects, e.g. 1=mug,5=bowl.
    #[arg(long)]
    bop_categories: Option<icaps::source::bop::BopCategoryMap>,
    /// Frames of the synthetic scene (default 300).
    #[arg(long, value_parser = ranged(1u32, 10_000_000))]
    synthetic_frames: Option<u32>,
    /// Play at the recorded rate instead of as fast as possible.
    #[arg(long)]
    realtime: bool,
}

/// `--source` as the OS gives it, so a recording's path need not be UTF-8 (as `--dataset`'s
/// need not).
#[derive(Clone)]
struct SourceSpecParser;

impl clap::builder::TypedValueParser for SourceSpecParser {
    type Value = icaps::app::source_spec::SourceSpec;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        _arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<Self::Value, clap::Error> {
        icaps::app::source_spec::SourceSpec::from_os_str(value).map_err(|e| {
            clap::Error::raw(clap::error::ErrorKind::ValueValidation, format!("{e}\n"))
                .with_cmd(cmd)
        })
    }
}

/// `source` with the detections `--detections` names: `ros2:TOPIC[@ENDPOINT]` (a ROS 2
/// detector over Zenoh), `udp:HOST:PORT` (lines as datagrams) or a file of lines.
fn open_detections(
    source: Box<dyn icaps::source::DepthSource>,
    file: &Path,
    spec: Option<&icaps::app::source_spec::SourceSpec>,
    ros2: &Ros2Args,
) -> icaps::Result<Box<dyn icaps::source::DepthSource>> {
    use icaps::detect;
    let text = file.to_str().unwrap_or_default();
    if let Some(topic) = text.strip_prefix("ros2:") {
        // A bag's frames keep their ROS 2 stamps; a live stream's are anchored to the wall
        // clock, as the Zenoh sink stamps them.
        let stamp = match spec {
            Some(icaps::app::source_spec::SourceSpec::Mcap { .. }) => {
                icaps::sink::ros2::Stamp::Stream
            }
            _ => icaps::sink::ros2::Stamp::Anchored,
        };
        let usage = |e: detect::ros2::Ros2InputError| icaps::Error::Usage(e.to_string());
        let options =
            detect::ros2::Ros2InputOptions::parse(topic, &ros2.names()?, stamp).map_err(usage)?;
        let ros = detect::ros2::open(source, &options).map_err(usage)?;
        println!(
            "subscribed to detections on {} and their masks on {}",
            options.topic(),
            options.mask_topic()
        );
        return Ok(Box::new(ros));
    }
    if let Some(bind) = text.strip_prefix("udp:") {
        let udp = detect::udp::UdpDetections::bind(source, bind).map_err(|e| {
            icaps::Error::Usage(format!(
                "--detections udp:{bind}: {e} (give HOST:PORT to listen on, e.g. \
                 udp:0.0.0.0:9871)"
            ))
        })?;
        println!("listening for detections on udp:{}", udp.local_addr());
        return Ok(Box::new(udp));
    }
    let file = detect::file::DetectionFile::read(file)?;
    Ok(Box::new(detect::file::FileDetections::new(source, file)))
}

impl SourceArgs {
    /// The source named by `--source`, with its name for the outputs; a camera's rate and
    /// reconnect policy are `device`'s.
    fn open(
        &self,
        device: icaps::config::DeviceConfig,
    ) -> icaps::Result<(Box<dyn icaps::source::DepthSource>, String)> {
        let spec = self
            .source
            .as_ref()
            .ok_or_else(|| icaps::Error::Usage("--source SPEC is required".into()))?;
        let source = spec.open(&icaps::app::source_spec::SourceOptions {
            camera: self.camera.clone(),
            depth_unit_mm: self.depth_unit_mm,
            rate_hz: self.rate_hz,
            bop_categories: self.bop_categories.clone(),
            synthetic_frames: self.synthetic_frames,
            device,
            playback: if self.realtime {
                icaps::app::source_spec::Playback::Recorded { speed: 1.0 }
            } else {
                icaps::app::source_spec::Playback::AsFastAsPossible
            },
        })?;
        // A recording with ground truth names its sequence as that does (so its predictions
        // evaluate as they are); any other stream by its spec.
        let name = source
            .sequence()
            .map_or_else(|| spec.to_string(), str::to_string);
        Ok((source, name))
    }
}

#[derive(Subcommand)]
enum ConfigCommand {
    /// Load and validate a tracker or camera file and print the resolved values (SI units).
    Check {
        /// The file, e.g. firmware_config/tracker.toml or firmware_config/cameras/*.toml.
        file: PathBuf,
    },
}

#[derive(Subcommand)]
enum LabelsCommand {
    /// Fit the classifier on the clusters of a generated suite (every cluster the ground truth
    /// names) and write it.
    Fit {
        #[arg(long)]
        dataset: PathBuf,
        /// Every this many frames of each scene.
        #[arg(long, default_value_t = 10, value_parser = ranged(1u32, 100_000))]
        every: u32,
        #[arg(long, default_value = "models/tabletop_labels.json")]
        out: PathBuf,
    },
    /// Label the clusters of a suite with all six categories allowed and print the confusion
    /// matrix and the accuracy.
    Eval {
        #[arg(long)]
        dataset: PathBuf,
        #[arg(long, default_value_t = 10, value_parser = ranged(1u32, 100_000))]
        every: u32,
        /// Model root holding tabletop_labels.json (default: the shipped models/).
        #[arg(long)]
        models: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum ModelsCommand {
    /// Load a category's models in tract against their manifest and compare the golden pairs
    /// (what the training smoke test runs on its export).
    Check {
        /// The model folder, e.g. models/mug.
        dir: PathBuf,
        /// Its category (default: the folder's name).
        #[arg(long)]
        category: Option<icaps::Category>,
    },
    /// Write each category's canonical instance (the shape its codebook renders) into the
    /// model folders as canonical.ply, for builds without the synthetic world.
    #[cfg(feature = "world")]
    Canonical {
        /// Model root.
        #[arg(long, default_value = "models")]
        models: PathBuf,
    },
}

/// A flag's value: a number in `[lo, hi]`, the range the config file (or the code behind the
/// flag) allows for it; NaN is none.
fn ranged<T>(lo: T, hi: T) -> impl Fn(&str) -> Result<T, String> + Clone + Send + Sync + 'static
where
    T: std::str::FromStr + PartialOrd + std::fmt::Display + Copy + Send + Sync + 'static,
{
    move |s| match s.parse::<T>() {
        Ok(v) if v >= lo && v <= hi => Ok(v),
        _ => Err(format!("a number from {lo} to {hi}, got `{s}`")),
    }
}

/// `--particles`: a count in the range the config file allows for `filter.particles`.
fn particle_count(s: &str) -> Result<usize, String> {
    let max = icaps::config::MAX_PARTICLES;
    match s.parse::<usize>() {
        Ok(n) if (1..=max).contains(&n) => Ok(n),
        _ => Err(format!("a particle count from 1 to {max}, got `{s}`")),
    }
}

/// A run that processed frames but reported no object ends with an error (a non-zero exit), the
/// counts that say why in it, and so does one whose every frame was unreadable: a robot's
/// supervisor must not read "done" from a run that tracked nothing. An interrupted run, or an
/// empty stream, is not an error.
fn nothing_tracked(s: &icaps::pipeline::PipelineSummary) -> icaps::Result<()> {
    let empty = s.frames_processed == 0 && s.frames_skipped == 0;
    if s.telemetry.estimates > 0 || empty || s.interrupted {
        return Ok(());
    }
    let f = &s.telemetry.faults;
    Err(icaps::Error::Usage(format!(
        "nothing tracked: {} frames processed, no object reported ({} frames skipped, {} \
         detections dropped by the source, {} failed track steps); check that the detections \
         carry the categories asked for",
        s.frames_processed, s.frames_skipped, f.detections_dropped, f.step_errors
    )))
}

/// Print what a soak did: the stream's report, the faults injected against those seen and
/// recovered, and the memory verdict.
#[cfg(feature = "world")]
fn print_soak_report(r: &app::soak::SoakReport, out: &std::path::Path) {
    print_stream_report(&r.stream, out);
    let i = r.injected;
    let s = r.seen;
    println!(
        "injected: {} dropped frames, {} corrupt frames, {} stalls, {} disconnections, {} times \
         the object out of view, {} UDP peer outages",
        i.dropped_frames, i.corrupt_frames, i.stalls, i.disconnections, i.removals, i.peer_outages
    );
    println!(
        "seen by the source: {} timeouts, {} bad buffers, {} reconnections, {} other errors",
        s.timeouts, s.bad_buffers, s.reconnections, s.other
    );
    let mut frames: Vec<u64> = r.reacquired.iter().flatten().copied().collect();
    frames.sort_unstable();
    println!(
        "object back in view {} times: tracked again after a median of {} frames, at most {} \
         ({} never)",
        r.reacquired.len(),
        frames
            .get(frames.len() / 2)
            .map_or("-".into(), u64::to_string),
        frames.last().map_or("-".into(), u64::to_string),
        r.reacquired.iter().filter(|f| f.is_none()).count()
    );
    println!(
        "while out of view (past lost.frames_to_lose): reported on {} of {} frames",
        r.tracked_while_away, r.away_frames
    );
    println!(
        "UDP peer: datagrams received in each window it was there: {:?}",
        r.peer_windows
    );
    match (r.warm(), r.samples.last(), r.rss_growth_mib()) {
        (Some(w), Some(last), Some(g)) => println!(
            "resident memory: {:.2} MiB after the warm-up ({:.0} s), {:.2} MiB at the end, \
             at most {:.2} MiB above the warm-up",
            w.rss_mib, w.t_s, last.rss_mib, g
        ),
        _ => println!("resident memory: too few samples"),
    }
    if let Some(t) = r.rss_trend_mib_per_hour() {
        println!("resident memory trend after the warm-up: {t:+.2} MiB an hour (least squares)");
    }
    println!("{:.0} s in all", r.wall_s);
}

/// Print what a streaming run did: telemetry, frame counts, outputs.
fn print_stream_report(r: &app::stream::StreamReport, out: &std::path::Path) {
    let s = &r.pipeline;
    println!("{}", s.telemetry);
    println!(
        "{} frames captured, {} processed, {} dropped, {} skipped in {:.1} s; outputs in {}",
        s.frames_captured,
        s.frames_processed,
        s.frames_dropped,
        s.frames_skipped,
        s.wall_s,
        out.display()
    );
    if let Some(first) = &s.first_skip {
        println!("first skipped frame: {first}");
    }
    let p = s.pacing;
    if p.bad_timestamps > 0 || p.clock_jumps > 0 {
        println!(
            "pacing: {} timestamps that were no numbers (released at once), {} clock jumps \
             (the pacing restarted)",
            p.bad_timestamps, p.clock_jumps
        );
    }
    let w = s.stalls;
    if w.capture > 0 || w.tracker > 0 {
        println!(
            "watchdog: {} source reads and {} frames took longer than pipeline.stall_after_ms \
             (the longest {:.1} s)",
            w.capture, w.tracker, w.longest_s
        );
    }
    for note in r.source_notes.iter().chain(&r.sink_notes) {
        println!("{note}");
    }
    if r.pictures > 0 || !r.shapes.is_empty() {
        println!(
            "{} overlay pictures; shapes: {}",
            r.pictures,
            r.shapes
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
}

fn run(cli: Cli) -> icaps::Result<()> {
    match cli.command {
        #[cfg(feature = "world")]
        Command::Demo { out } => app::demo::run(&out),
        #[cfg(feature = "world")]
        Command::Synth {
            suite,
            out,
            seed,
            frames,
            meshes,
            mesh_unit_m,
            up,
        } => {
            let opts = app::synth::SynthOptions {
                suite,
                seed,
                frames,
                show_progress: true,
                meshes: meshes.map(|dir| app::synth::MeshFolder {
                    dir,
                    unit_m: mesh_unit_m,
                    up,
                }),
            };
            let t0 = std::time::Instant::now();
            let info = app::synth::run(&opts, &out)?;
            let frames: u32 = info.scenes.iter().map(|s| s.frames).sum();
            println!(
                "wrote suite `{}` (seed {}) to {}: {} scenes, {} frames, {} models in {:.1} s",
                info.suite,
                info.seed,
                out.display(),
                info.scenes.len(),
                frames,
                info.models.len(),
                t0.elapsed().as_secs_f64()
            );
            Ok(())
        }
        #[cfg(feature = "world")]
        Command::Datagen {
            category,
            out,
            meshes,
            up,
            tiny,
            pairs,
            seed,
        } => {
            let mut spec = if tiny {
                icaps::datagen::DatagenSpec::tiny(category)
            } else {
                icaps::datagen::DatagenSpec::full(category)
            };
            if let Some(p) = pairs {
                spec.ae_pairs = p;
                spec.val_ae_pairs = (p / 20).max(8);
            }
            if let Some(s) = seed {
                spec.seed = s;
            }
            let opts = app::datagen::DatagenOptions {
                meshes,
                up,
                show_progress: true,
            };
            let t0 = std::time::Instant::now();
            app::datagen::run(&spec, &opts, &out)?;
            println!(
                "wrote {} training data to {} in {:.1} s",
                category,
                out.display(),
                t0.elapsed().as_secs_f64()
            );
            Ok(())
        }
        #[cfg(feature = "world")]
        Command::Eval {
            dataset,
            pred,
            json,
            max_frames,
            failures,
        } => {
            let json = json.unwrap_or_else(|| pred.with_extension("eval.json"));
            let report = app::eval::run(&dataset, &pred, &json, max_frames)?;
            println!("{report}");
            println!("JSON report: {}", json.display());
            if let Some(out) = failures {
                println!(
                    "{}",
                    app::eval::failures(&dataset, &pred, &out, max_frames)?
                );
                println!("Failure report: {}", out.display());
            }
            Ok(())
        }
        Command::Oracle {
            dataset,
            out,
            translate_cm,
            rotate_deg,
            scale,
        } => {
            let v3 = |v: Option<Vec<f32>>, k: f32, flag: &str| match v.as_deref() {
                None => Ok([0.0; 3]),
                Some([x, y, z]) => Ok([x * k, y * k, z * k]),
                Some(other) => Err(icaps::Error::Usage(format!(
                    "--{flag} takes three comma-separated numbers x,y,z, got {}",
                    other.len()
                ))),
            };
            let p = app::oracle::Perturbation {
                translate_m: v3(translate_cm, 0.01, "translate-cm")?,
                rotate_deg: v3(rotate_deg, 1.0, "rotate-deg")?,
                scale,
            };
            let n = app::oracle::run(&dataset, &p, &out)?;
            println!("wrote {n} ground-truth predictions to {}", out.display());
            Ok(())
        }
        Command::Track {
            dataset,
            input,
            detections,
            objects,
            detector,
            cluster,
            sinks,
            ros2,
            viz,
            viz_every,
            out,
            models,
            precision,
            particles,
            grid_level,
            config,
            threads,
            single_frame,
            categories,
            max_frames,
            refine_every,
            no_latentnet,
            shapes,
        } => {
            let mut opts = app::track::TrackOptions::with_config(config)?;
            opts.refine_every = refine_every;
            opts.no_latentnet = no_latentnet;
            opts.shapes = shapes;
            if let Some(level) = grid_level {
                opts.grid_level = level;
            }
            if let Some(m) = models {
                opts.models = m;
            }
            opts.precision = precision.into();
            opts.particles = particles;
            opts.threads = threads;
            opts.single_frame = single_frame;
            opts.categories = categories;
            opts.max_frames = max_frames;
            let Some(dataset) = dataset else {
                // A source through the pipeline.
                let (source, name) = input.open(opts.load_config()?.device)?;
                let mut source: Box<dyn icaps::source::DepthSource> = match (detector, detections) {
                    (DetectorArg::Source, None) => source,
                    (DetectorArg::Source, Some(file)) => {
                        open_detections(source, &file, input.source.as_ref(), &ros2)?
                    }
                    (DetectorArg::Tabletop, Some(_)) => {
                        return Err(icaps::Error::Usage(
                            "--detections and --detector tabletop both give the detections: \
                             choose one"
                                .into(),
                        ));
                    }
                    (DetectorArg::Tabletop, None) => {
                        let categories = opts.categories.clone().unwrap_or_default();
                        let (selection, labels) = match (categories.as_slice(), cluster) {
                            ([], _) => {
                                return Err(icaps::Error::Usage(
                                    "--detector tabletop needs --categories: one (every \
                                     cluster is labelled with it) or several (each cluster is \
                                     labelled by its shape)"
                                        .into(),
                                ));
                            }
                            ([category], Some(index)) => (
                                icaps::detect::Selection::Cluster {
                                    index,
                                    category: *category,
                                },
                                None,
                            ),
                            ([category], None) => {
                                (icaps::detect::Selection::Category(*category), None)
                            }
                            (_, Some(_)) => {
                                return Err(icaps::Error::Usage(
                                    "--cluster picks one cluster of one category: give one \
                                     category in --categories"
                                        .into(),
                                ));
                            }
                            (several, None) => {
                                let path = opts.models.join(icaps::detect::labels::MODEL_FILE);
                                let model = icaps::detect::labels::LabelModel::load(&path)
                                    .map_err(|e| icaps::Error::Usage(e.to_string()))?;
                                let set = icaps::detect::CategorySet::of(several);
                                (icaps::detect::Selection::Categories(set), Some(model))
                            }
                        };
                        let params = icaps::detect::TabletopParams::default();
                        let mut detecting =
                            icaps::detect::DetectingSource::new(source, params, selection)
                                .map_err(|e| icaps::Error::Usage(e.to_string()))?;
                        if let Some(model) = labels {
                            detecting.set_labels(model);
                        }
                        Box::new(detecting)
                    }
                };
                opts.frame_budget = input.realtime;
                let out_dir = out.parent().unwrap_or(Path::new(".")).to_path_buf();
                let run = app::stream::SourceRunOptions {
                    categories: opts.categories.clone().unwrap_or_default(),
                    objects_per_category: objects,
                    realtime: input.realtime,
                    track: opts,
                    output: app::stream::OutputOptions {
                        out: out_dir.clone(),
                        viz,
                        viz_every,
                        sinks,
                        ros2: ros2.names()?,
                    },
                };
                let r = app::stream::run_source(source.as_mut(), &name, &run)?;
                print_stream_report(&r, &out_dir);
                return nothing_tracked(&r.pipeline);
            };
            if let Some(dir) = out.parent() {
                std::fs::create_dir_all(dir).map_err(|source| icaps::Error::Io {
                    path: dir.to_path_buf(),
                    source,
                })?;
            }
            let s = app::track::run(&dataset, &out, &opts)?;
            println!(
                "tracked {} sequences, {} frames: {} predictions in {}; per frame median {:.1} ms, \
                 p99 {:.1} ms; first-frame initialisation median {:.0} ms; {} re-initialisations",
                s.sequences,
                s.frames,
                s.predictions,
                out.display(),
                s.median_ms,
                s.p99_ms,
                s.median_init_ms,
                s.reinitialisations
            );
            println!(
                "keyframe refinements: {} accepted, {} rejected by the sanity limits; median {:.1} ms",
                s.refinements_accepted, s.refinements_rejected, s.median_refine_ms
            );
            println!(
                "per-frame refinements between keyframes: {} frames moved; median {:.1} ms",
                s.frame_refinements, s.median_frame_refine_ms
            );
            if s.step_errors > 0 || s.frames_skipped > 0 || s.detections_dropped > 0 || s.stalls > 0
            {
                println!(
                    "faults: {} failed track steps, {} unreadable frames skipped, {} detections \
                     dropped by the source, {} stalls seen by the watchdog",
                    s.step_errors, s.frames_skipped, s.detections_dropped, s.stalls
                );
            }
            if opts.shapes {
                println!(
                    "shapes: {} of {} sequences written to {}",
                    s.shapes,
                    s.sequences,
                    app::track::shapes_dir(&out).display()
                );
            }
            let t = s.stage_median_ms;
            println!(
                "stage medians (ms): crop {:.2}, encode {:.2}, similarity {:.2}, filter {:.2}, total {:.2}",
                t.crop_ms, t.encode_ms, t.similarity_ms, t.filter_ms, t.total_ms
            );
            if let Some(first) = s.failed_scenes.first() {
                return Err(icaps::Error::Usage(format!(
                    "{} scenes failed part-way (their frames before the failure are in {}); \
                     the first: {first}",
                    s.failed_scenes.len(),
                    out.display()
                )));
            }
            if s.predictions == 0 && !s.interrupted {
                return Err(icaps::Error::Usage(format!(
                    "nothing tracked: {} frames of {} sequences gave no pose ({} frames \
                     unreadable, {} detections dropped, {} failed steps); {} is empty",
                    s.frames,
                    s.sequences,
                    s.frames_skipped,
                    s.detections_dropped,
                    s.step_errors,
                    out.display()
                )));
            }
            Ok(())
        }
        Command::Stream {
            dataset,
            scene,
            out,
            realtime,
            particles,
            threads,
            config,
            viz,
            viz_every,
        } => {
            let mut track = app::track::TrackOptions::with_config(config)?;
            track.particles = particles;
            track.threads = threads;
            track.frame_budget = realtime;
            let opts = app::stream::StreamOptions {
                scene,
                realtime,
                track,
                output: app::stream::OutputOptions {
                    out: out.clone(),
                    viz,
                    viz_every,
                    sinks: Vec::new(),
                    ros2: Default::default(),
                },
            };
            let r = app::stream::run(&dataset, &opts)?;
            print_stream_report(&r, &out);
            nothing_tracked(&r.pipeline)
        }
        #[cfg(feature = "world")]
        Command::Soak {
            minutes,
            sample_s,
            config,
            out,
        } => {
            let seconds = |s: f64, what: &str| {
                std::time::Duration::try_from_secs_f64(s)
                    .ok()
                    .filter(|d| !d.is_zero())
                    .ok_or_else(|| icaps::Error::Usage(format!("{what} must be positive, got {s}")))
            };
            let mut track = app::track::TrackOptions::with_config(config)?;
            track.show_progress = false;
            track.frame_budget = true;
            let opts = app::soak::SoakOptions {
                duration: seconds(minutes * 60.0, "--minutes")?,
                sample_every: seconds(sample_s, "--sample-s")?,
                out: out.clone(),
                track,
            };
            println!(
                "soak: {minutes} min of the live path under faults; outputs in {}",
                out.display()
            );
            println!("{:>8}  {:>9}  {:>8}", "time s", "RSS MiB", "frames");
            let r = app::soak::run(&opts, |s| {
                println!("{:>8.0}  {:>9.2}  {:>8}", s.t_s, s.rss_mib, s.frames);
            })?;
            print_soak_report(&r, &out);
            let problems = r.problems();
            for p in &problems {
                eprintln!("soak: {p}");
            }
            if problems.is_empty() {
                Ok(())
            } else {
                Err(icaps::Error::Usage(format!(
                    "soak: {} checks failed",
                    problems.len()
                )))
            }
        }
        #[cfg(feature = "world")]
        Command::Bench {
            dataset,
            particles,
            scenes,
            refine_every,
            config,
            threads,
            out,
            baseline,
        } => {
            let mut track = app::track::TrackOptions::with_config(config)?;
            track.threads = threads;
            track.show_progress = false;
            let opts = app::bench::BenchOptions {
                particles,
                refine_every,
                scenes,
                track,
                out: out.clone(),
                baseline,
            };
            let (rows, text) = app::bench::run(&dataset, &opts)?;
            let write = |name: &str, body: String| {
                let path = out.join(name);
                std::fs::write(&path, body).map_err(|source| icaps::Error::Io { path, source })
            };
            write(
                "bench.json",
                serde_json::to_string_pretty(&rows)
                    .map_err(|e| icaps::Error::Usage(e.to_string()))?,
            )?;
            write("bench.md", text.clone())?;
            print!("{text}");
            Ok(())
        }
        Command::Record {
            source,
            out,
            frames,
        } => {
            let (mut src, name) = source.open(icaps::config::Config::shipped()?.device)?;
            let opts = app::record::RecordOptions {
                frames,
                show_progress: true,
            };
            let s = app::record::run(src.as_mut(), &out, &opts)?;
            println!(
                "recorded {} frames of {} ({} bad frames skipped) at {} Hz into {}",
                s.frames,
                name,
                s.bad_frames,
                s.rate_hz,
                out.display()
            );
            Ok(())
        }
        Command::Export {
            dataset,
            scene,
            format,
            out,
        } => {
            let s = app::export::run(&dataset, &scene, format, &out)?;
            if format == app::export::ExportFormat::Detections {
                println!(
                    "exported the detections of {} frames; give them to a depth-only replay \
                     with {}",
                    s.frames, s.source
                );
            } else {
                println!(
                    "exported {} frames ({} pixels too far for the format, stored as no data); \
                     replay with --source {} {}",
                    s.frames, s.clipped_px, s.source, s.options
                );
            }
            Ok(())
        }
        Command::Labels {
            command:
                LabelsCommand::Fit {
                    dataset,
                    every,
                    out,
                },
        } => {
            let ds = icaps::dataset::Dataset::open(&dataset)?;
            let clusters = app::labels::clusters(&ds, every, true)?;
            let targets: Vec<_> = clusters
                .iter()
                .filter_map(|(c, f)| c.map(|c| (c, *f)))
                .collect();
            let fitted_on = format!(
                "{} target and {} clutter clusters of one frame in {every} of {} (suite {}, \
                 seed {})",
                targets.len(),
                clusters.len() - targets.len(),
                dataset.display(),
                ds.info().suite,
                ds.info().seed
            );
            let clutter: Vec<_> = clusters
                .iter()
                .filter(|(c, _)| c.is_none())
                .map(|(_, f)| *f)
                .collect();
            let model = icaps::detect::labels::LabelModel::fit(&targets, &clutter, &fitted_on)
                .map_err(icaps::Error::Usage)?;
            let text = serde_json::to_string_pretty(&model)
                .map_err(|e| icaps::Error::Usage(e.to_string()))?;
            std::fs::write(&out, text + "\n").map_err(|source| icaps::Error::Io {
                path: out.clone(),
                source,
            })?;
            let confusion = app::labels::Confusion::of(&model, &clusters);
            println!("{}", confusion.markdown());
            println!("fitted on {fitted_on}; written to {}", out.display());
            Ok(())
        }
        Command::Labels {
            command:
                LabelsCommand::Eval {
                    dataset,
                    every,
                    models,
                },
        } => {
            let root = models.unwrap_or_else(|| app::track::TrackOptions::new().models);
            let path = root.join(icaps::detect::labels::MODEL_FILE);
            let model = icaps::detect::labels::LabelModel::load(&path)
                .map_err(|e| icaps::Error::Usage(e.to_string()))?;
            let ds = icaps::dataset::Dataset::open(&dataset)?;
            let clusters = app::labels::clusters(&ds, every, true)?;
            println!(
                "{}",
                app::labels::Confusion::of(&model, &clusters).markdown()
            );
            println!("model {} ({})", path.display(), model.fitted_on);
            Ok(())
        }
        Command::Codebook {
            category,
            models,
            grid_level,
        } => {
            let mut opts = app::track::TrackOptions::new();
            if let Some(m) = models {
                opts.models = m;
            }
            opts.grid_level = grid_level;
            let kit = app::track::load_kit(category, &opts)?;
            let grid = kit.codebook.grid();
            println!(
                "{} codebook: {} rotations (median spacing {:.1}°), {} codes of {}; {}",
                category,
                grid.len(),
                grid.median_spacing_deg(),
                kit.codebook.len(),
                kit.codebook.code_dim(),
                if kit.codebook_build_s > 0.0 {
                    format!(
                        "built in {:.1} s and cached in {}",
                        kit.codebook_build_s,
                        opts.cache.display()
                    )
                } else {
                    format!("loaded from the cache in {}", opts.cache.display())
                }
            );
            Ok(())
        }
        #[cfg(feature = "world")]
        Command::Gates {
            categories,
            views,
            precision,
            grid_level,
            models,
            json,
        } => {
            let mut opts = app::track::TrackOptions::new();
            opts.precision = precision.into();
            opts.grid_level = grid_level;
            if let Some(root) = models {
                opts.models = root;
            }
            let cats = categories.unwrap_or_else(|| icaps::Category::ALL.to_vec());
            println!(
                "| category | precision | views | codebook | within 15° (%) | median (°) | mean (°) \
                 | within 30° (%) | beyond 150° (%) | top-{} within 15° (%) |",
                app::gates::TOP_K
            );
            println!("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|");
            let mut all = Vec::new();
            for c in cats {
                let g = app::gates::rotation_gate(c, &opts, views, 11)?;
                println!(
                    "| {} | {:?} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
                    c,
                    g.precision,
                    g.views,
                    g.codebook_rotations,
                    g.pct_within_15deg,
                    g.median_deg,
                    g.mean_deg,
                    g.pct_within_30deg,
                    g.pct_beyond_150deg,
                    g.pct_top_k_within_15deg
                );
                all.push(g);
            }
            if let Some(path) = json {
                let text = serde_json::to_string_pretty(&all)
                    .map_err(|e| icaps::Error::Usage(e.to_string()))?;
                std::fs::write(&path, text).map_err(|source| icaps::Error::Io { path, source })?;
            }
            Ok(())
        }
        Command::Devices => {
            print!("{}", app::devices::run());
            Ok(())
        }
        Command::Config {
            command: ConfigCommand::Check { file },
        } => {
            print!("{}", app::config::check(&file)?);
            println!("# {}: OK", file.display());
            Ok(())
        }
        Command::Models {
            command: ModelsCommand::Check { dir, category },
        } => {
            let category = match category {
                Some(c) => c,
                None => dir
                    .file_name()
                    .and_then(|n| n.to_str())
                    .and_then(|n| n.parse().ok())
                    .ok_or_else(|| {
                        icaps::Error::Usage(format!(
                            "{}: the folder is not named after a category; pass --category",
                            dir.display()
                        ))
                    })?,
            };
            print!("{}", app::models::check(&dir, category)?);
            Ok(())
        }
        #[cfg(feature = "world")]
        Command::Models {
            command: ModelsCommand::Canonical { models },
        } => {
            for path in app::models::write_canonical(&models)? {
                println!("wrote {}", path.display());
            }
            Ok(())
        }
        Command::Detect {
            dataset,
            scene,
            frame,
            out,
        } => {
            let opts = app::detect::DetectOptions {
                scene,
                frame,
                params: icaps::detect::TabletopParams::default(),
            };
            print!("{}", app::detect::run(&dataset, &opts, &out)?);
            println!("wrote {}", out.display());
            Ok(())
        }
        Command::View {
            dataset,
            scene,
            frame,
            pred,
            out,
        } => {
            let opts = app::view::ViewOptions {
                scene,
                frame,
                predictions: pred,
            };
            app::view::run(&dataset, &opts, &out)?;
            println!("wrote {}", out.display());
            Ok(())
        }
    }
}

/// `--precision`: which encoder file runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum PrecisionArg {
    /// The float32 encoder.
    F32,
    /// The int8 encoder (QLinearConv/QLinearMatMul kernels in tract).
    Int8,
}

impl From<PrecisionArg> for icaps::nn::Precision {
    fn from(p: PrecisionArg) -> Self {
        match p {
            PrecisionArg::F32 => icaps::nn::Precision::F32,
            PrecisionArg::Int8 => icaps::nn::Precision::Int8,
        }
    }
}

/// `--detector`: where a source's detections come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum DetectorArg {
    /// The source's own detections (e.g. a recording's masks).
    Source,
    /// The tabletop detector: support plane and the clusters standing on it.
    Tabletop,
}

/// Exit status after a stop request (128 + SIGINT, what shells report for Ctrl-C).
const EXIT_INTERRUPTED: u8 = 130;

/// The first SIGINT, SIGTERM or SIGHUP asks every pipeline to stop after the frame it is
/// capturing (what was captured is still tracked and every output file is finished); a second
/// one ends the process at once.
fn install_stop_handler() {
    let installed = ctrlc::set_handler(|| {
        if icaps::pipeline::stop_requested() {
            eprintln!("\nstopping now");
            std::process::exit(i32::from(EXIT_INTERRUPTED));
        }
        icaps::pipeline::request_stop();
        eprintln!("\nstopping: finishing the frames already captured (again to quit at once)");
    });
    if let Err(e) = installed {
        eprintln!("warning: no clean stop on Ctrl-C ({e}); an interrupted run may cut its outputs");
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    install_stop_handler();
    let result = run(cli);
    let interrupted = icaps::pipeline::stop_requested();
    match result {
        Ok(()) if interrupted => {
            eprintln!("interrupted: the outputs hold every frame tracked before the stop");
            ExitCode::from(EXIT_INTERRUPTED)
        }
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            if interrupted {
                ExitCode::from(EXIT_INTERRUPTED)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
