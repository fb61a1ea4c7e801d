//! The `icaps` command line: argument parsing and error printing only; the commands live in
//! `icaps::app`.

use clap::{Parser, Subcommand};
use icaps::app;
use std::path::PathBuf;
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

#[derive(Subcommand)]
enum Command {
    /// Run the built-in demo: no dataset, no device needed.
    Demo {
        /// Output folder.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
    },
    /// Write a named synthetic benchmark suite (smoke, synth275) in the NOCS-REAL275 layout.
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
    },
    /// Write a category's training data (auto-encoder pairs, SDF samples, partial clouds).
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
        up: icaps::world::mesh::UpAxis,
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
        #[arg(long)]
        max_frames: Option<u32>,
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
    /// Track every target sequence of a dataset and write the prediction file.
    Track {
        /// Dataset root (ours or NOCS-REAL275 converted).
        #[arg(long)]
        dataset: PathBuf,
        /// Output prediction file (JSON lines).
        #[arg(long, default_value = "out/track/predictions.jsonl")]
        out: PathBuf,
        /// Model root (default: the shipped models/).
        #[arg(long)]
        models: Option<PathBuf>,
        /// Encoder precision: f32 or int8.
        #[arg(long, default_value = "f32")]
        precision: String,
        /// Particles.
        #[arg(long)]
        particles: Option<usize>,
        /// Rotation grid level of the codebook.
        #[arg(long, default_value_t = 2)]
        grid_level: u32,
        /// Encoder threads (1 or 2).
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Start every frame afresh from its detection (the paper's single-frame mode).
        #[arg(long)]
        single_frame: bool,
        /// Only these categories (comma-separated).
        #[arg(long, value_delimiter = ',')]
        categories: Option<Vec<icaps::Category>>,
        /// At most this many frames per sequence.
        #[arg(long)]
        max_frames: Option<u32>,
        /// Refine shape and pose every this many frames (0: never; default 10).
        #[arg(long)]
        refine_every: Option<u32>,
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
        #[arg(long)]
        particles: Option<usize>,
        #[arg(long, default_value_t = 2)]
        threads: usize,
    },
    /// Build (or check the cache of) a category's codebook.
    Codebook {
        #[arg(long)]
        category: icaps::Category,
        /// Model root (default: the shipped models/).
        #[arg(long)]
        models: Option<PathBuf>,
        #[arg(long, default_value_t = 2)]
        grid_level: u32,
    },
    /// Measure the auto-encoder gate: rotation retrieval of held-out instances against the
    /// codebook, at the true translation and size.
    Gates {
        /// Categories (comma-separated; default all six).
        #[arg(long, value_delimiter = ',')]
        categories: Option<Vec<icaps::Category>>,
        #[arg(long, default_value_t = 400)]
        views: usize,
        /// Encoder precision: f32 or int8.
        #[arg(long, default_value = "f32")]
        precision: String,
        #[arg(long, default_value_t = 2)]
        grid_level: u32,
        /// Also write the results as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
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

#[derive(Subcommand)]
enum ConfigCommand {
    /// Load and validate a tracker or camera file and print the resolved values (SI units).
    Check {
        /// The file, e.g. firmware_config/tracker.toml or firmware_config/cameras/*.toml.
        file: PathBuf,
    },
}

fn run(cli: Cli) -> icaps::Result<()> {
    match cli.command {
        Command::Demo { out } => app::demo::run(&out),
        Command::Synth {
            suite,
            out,
            seed,
            frames,
        } => {
            let opts = app::synth::SynthOptions {
                suite,
                seed,
                frames,
                show_progress: true,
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
        Command::Eval {
            dataset,
            pred,
            json,
            max_frames,
        } => {
            let json = json.unwrap_or_else(|| pred.with_extension("eval.json"));
            let report = app::eval::run(&dataset, &pred, &json, max_frames)?;
            println!("{report}");
            println!("JSON report: {}", json.display());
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
            out,
            models,
            precision,
            particles,
            grid_level,
            threads,
            single_frame,
            categories,
            max_frames,
            refine_every,
        } => {
            let mut opts = app::track::TrackOptions::new();
            opts.refine_every = refine_every;
            if let Some(m) = models {
                opts.models = m;
            }
            opts.precision = parse_precision(&precision)?;
            opts.particles = particles;
            opts.grid_level = grid_level;
            opts.threads = threads;
            opts.single_frame = single_frame;
            opts.categories = categories;
            opts.max_frames = max_frames;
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
            let t = s.stage_median_ms;
            println!(
                "stage medians (ms): crop {:.2}, encode {:.2}, similarity {:.2}, filter {:.2}, total {:.2}",
                t.crop_ms, t.encode_ms, t.similarity_ms, t.filter_ms, t.total_ms
            );
            Ok(())
        }
        Command::Stream {
            dataset,
            scene,
            out,
            realtime,
            particles,
            threads,
        } => {
            let mut track = app::track::TrackOptions::new();
            track.particles = particles;
            track.threads = threads;
            let opts = app::stream::StreamOptions {
                scene,
                realtime,
                track,
            };
            let s = app::stream::run(&dataset, &out, &opts)?;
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
        Command::Gates {
            categories,
            views,
            precision,
            grid_level,
            json,
        } => {
            let mut opts = app::track::TrackOptions::new();
            opts.precision = parse_precision(&precision)?;
            opts.grid_level = grid_level;
            let cats = categories.unwrap_or_else(|| icaps::Category::ALL.to_vec());
            println!(
                "| category | precision | views | codebook | within 15° (%) | median (°) | mean (°) |"
            );
            println!("|---|---|---:|---:|---:|---:|---:|");
            let mut all = Vec::new();
            for c in cats {
                let g = app::gates::rotation_gate(c, &opts, views, 11)?;
                println!(
                    "| {} | {:?} | {} | {} | {:.1} | {:.1} | {:.1} |",
                    c,
                    g.precision,
                    g.views,
                    g.codebook_rotations,
                    g.pct_within_15deg,
                    g.median_deg,
                    g.mean_deg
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
        Command::Config {
            command: ConfigCommand::Check { file },
        } => {
            print!("{}", app::config::check(&file)?);
            println!("# {}: OK", file.display());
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

fn parse_precision(s: &str) -> icaps::Result<icaps::nn::Precision> {
    match s {
        "f32" => Ok(icaps::nn::Precision::F32),
        "int8" => Ok(icaps::nn::Precision::Int8),
        other => Err(icaps::Error::Usage(format!(
            "--precision is f32 or int8, not {other:?}"
        ))),
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
