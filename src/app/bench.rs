//! `icaps bench`: the timing-budget benchmark. Every target of a dataset's scenes (by default
//! `data/synth275`) goes through the real pipeline (capture thread → exchange → tracker
//! thread → sinks) at each particle count asked for; per count it prints the per-stage p50/p99
//! over all frames, the end-to-end throughput (frames per second of wall time, every frame
//! processed), the p99 frame latency, the accuracy against the ground truth (5°5cm, IoU25,
//! mean errors) and the process's peak memory. The rows make the accuracy/speed curve the
//! default particle count is chosen from (the paper's ablation figure).

use crate::app::stream::{self, OutputOptions, StreamOptions};
use crate::app::track::TrackOptions;
use crate::pipeline::telemetry::{Stage, Telemetry, TelemetryReport};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Options of `icaps bench`.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Particle counts to run, in order.
    pub particles: Vec<usize>,
    /// Only the first this many scenes (all when `None`).
    pub scenes: Option<usize>,
    /// Tracking options shared by every run (its `particles` is replaced per row).
    pub track: TrackOptions,
    /// Per-run outputs (predictions, trajectories) go under here.
    pub out: PathBuf,
}

/// One particle count's results.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    pub particles: usize,
    pub frames: u64,
    /// Frames processed per second of wall time (every frame processed, none dropped).
    pub fps: f64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub pct_5deg_5cm: f64,
    pub pct_iou25: f64,
    pub rot_err_deg: Option<f64>,
    pub trans_err_cm: Option<f64>,
    /// Peak resident memory of the process so far (all categories' models loaded), MiB.
    pub peak_rss_mib: Option<f64>,
    pub telemetry: TelemetryReport,
}

/// Run the benchmark on `dataset`; returns the rows and the printed report.
///
/// # Errors
/// The dataset, the models or the outputs cannot be read or written, or no particle count is
/// given.
pub fn run(dataset: &Path, opts: &BenchOptions) -> crate::Result<(Vec<BenchRow>, String)> {
    if opts.particles.is_empty() {
        return Err(crate::Error::Usage(
            "give at least one --particles count".into(),
        ));
    }
    let ds = crate::dataset::Dataset::open(dataset)?;
    let scenes: Vec<String> = ds
        .info()
        .scenes
        .iter()
        .take(opts.scenes.unwrap_or(usize::MAX))
        .map(|s| s.name.clone())
        .collect();
    drop(ds);
    let mut rows = Vec::new();
    for &particles in &opts.particles {
        let mut track = opts.track.clone();
        track.particles = Some(particles);
        let run_dir = opts.out.join(format!("particles_{particles}"));
        let mut all = Telemetry::new();
        let (mut frames, mut wall_s) = (0u64, 0.0f64);
        let mut predictions = String::new();
        for scene in &scenes {
            let out = run_dir.join(scene);
            let report = stream::run(
                dataset,
                &StreamOptions {
                    scene: scene.clone(),
                    realtime: false,
                    track: track.clone(),
                    output: OutputOptions {
                        out: out.clone(),
                        viz: None,
                        viz_every: 1,
                        sinks: Vec::new(),
                        ros2: Default::default(),
                    },
                },
            )?;
            all.merge(&report.pipeline.histograms);
            frames += report.pipeline.frames_processed;
            wall_s += report.pipeline.wall_s;
            let file = out.join("predictions.jsonl");
            predictions += &std::fs::read_to_string(&file).map_err(|source| crate::Error::Io {
                path: file.clone(),
                source,
            })?;
        }
        let merged = run_dir.join("predictions.jsonl");
        std::fs::write(&merged, predictions).map_err(|source| crate::Error::Io {
            path: merged.clone(),
            source,
        })?;
        let accuracy =
            crate::app::eval::evaluate_scenes(dataset, &merged, None, Some(&scenes))?.overall;
        let ms = |q| all.quantile(Stage::Total, q).as_secs_f64() * 1e3;
        let row = BenchRow {
            particles,
            frames,
            fps: if wall_s > 0.0 {
                frames as f64 / wall_s
            } else {
                0.0
            },
            p50_ms: ms(0.5),
            p99_ms: ms(0.99),
            pct_5deg_5cm: accuracy.pct_5deg_5cm,
            pct_iou25: accuracy.pct_iou25_legacy,
            rot_err_deg: accuracy.rot_err_deg,
            trans_err_cm: accuracy.trans_err_m.map(|m| m * 100.0),
            peak_rss_mib: peak_rss_mib(),
            telemetry: all.report(),
        };
        eprintln!(
            "particles {particles}: {:.1} FPS, 5°5cm {:.1} %",
            row.fps, row.pct_5deg_5cm
        );
        rows.push(row);
    }
    let text = format_report(dataset, scenes.len(), &rows);
    Ok((rows, text))
}

/// The printed report: the curve, then each row's per-stage table.
fn format_report(dataset: &Path, scenes: usize, rows: &[BenchRow]) -> String {
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
    let mut s = format!(
        "icaps bench on {} ({scenes} scenes), every frame through the pipeline\n\n\
         | particles | frames | FPS | p50 ms | p99 ms | 5°5cm % | IoU25 % | R err ° | T err cm | peak RSS MiB |\n\
         |---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
        dataset.display()
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} | {} |",
            r.particles,
            r.frames,
            r.fps,
            r.p50_ms,
            r.p99_ms,
            r.pct_5deg_5cm,
            r.pct_iou25,
            opt(r.rot_err_deg),
            opt(r.trans_err_cm),
            r.peak_rss_mib.map_or("-".into(), |m| format!("{m:.0}")),
        );
    }
    for r in rows {
        let _ = write!(s, "\nparticles {}:\n{}", r.particles, r.telemetry);
    }
    s
}

/// The process's peak resident memory (`VmHWM` of `/proc/self/status`), MiB; `None` where
/// the system does not say.
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_memory_is_read_on_linux() {
        let m = peak_rss_mib().expect("Linux has /proc/self/status");
        assert!(m > 1.0 && m < 65_536.0, "{m}");
    }
}
