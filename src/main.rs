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
        } => {
            let json = json.unwrap_or_else(|| pred.with_extension("eval.json"));
            let report = app::eval::run(&dataset, &pred, &json)?;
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
        Command::Config {
            command: ConfigCommand::Check { file },
        } => {
            print!("{}", app::config::check(&file)?);
            println!("# {}: OK", file.display());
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

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
