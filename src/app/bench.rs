//! `icaps bench`: the timing-budget benchmark. Every target of a dataset's scenes (by default
//! `data/synth275`) goes through the real pipeline (capture thread → exchange → tracker
//! thread → sinks) at each refinement interval and particle count asked for; per run it prints
//! the per-stage p50/p99/max over all frames, the end-to-end throughput (frames per second of
//! wall time, every frame processed), the frame latency's p50/p99/max, the share of frames over
//! the config's frame budget, the accuracy against the ground truth (5°5cm, IoU25, mean errors)
//! and the process's peak memory. The rows make the accuracy/speed curve the default particle
//! count is chosen from (the paper's ablation figure). With a baseline binary (a previous
//! release), each run is repeated by it right after, on the same machine, and the speed ratio
//! printed.

use crate::app::stream::{self, OutputOptions, StreamOptions};
use crate::app::track::TrackOptions;
use crate::pipeline::telemetry::{Stage, Telemetry, TelemetryReport, peak_rss_mib};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Options of `icaps bench`.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Particle counts to run, in order.
    pub particles: Vec<usize>,
    /// Refinement intervals to run, in order (empty: the configuration's only).
    pub refine_every: Vec<u32>,
    /// Only the first this many scenes (all when `None`).
    pub scenes: Option<usize>,
    /// Tracking options shared by every run (its `particles` and `refine_every` are replaced
    /// per row).
    pub track: TrackOptions,
    /// Per-run outputs (predictions, trajectories) go under here.
    pub out: PathBuf,
    /// Another `icaps` binary (a previous release) that repeats every run with the same flags.
    pub baseline: Option<PathBuf>,
}

/// One run's results: one refinement interval and particle count.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    pub particles: usize,
    /// Refinement every this many frames (`None`: the configuration's).
    pub refine_every: Option<u32>,
    pub frames: u64,
    /// Frames processed per second of wall time (every frame processed, none dropped).
    pub fps: f64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    /// The configuration's frame budget, milliseconds.
    pub budget_ms: f64,
    /// % of frames whose tracker time was over the budget.
    pub pct_over_budget: f64,
    pub pct_5deg_5cm: f64,
    pub pct_iou25: f64,
    pub rot_err_deg: Option<f64>,
    pub trans_err_cm: Option<f64>,
    /// Peak resident memory of the process so far (all categories' models loaded), MiB.
    pub peak_rss_mib: Option<f64>,
    pub telemetry: TelemetryReport,
    /// The baseline binary's run with the same flags, right after this one.
    pub baseline: Option<BaselineRow>,
}

/// What the baseline binary measured for a run (the fields of its `bench.json` row that every
/// release writes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaselineRow {
    pub fps: f64,
    pub p50_ms: f64,
    pub p99_ms: f64,
}

impl BenchRow {
    /// This run's FPS over the baseline's (above 1: faster than the baseline).
    pub fn speedup(&self) -> Option<f64> {
        self.baseline
            .as_ref()
            .filter(|b| b.fps > 0.0)
            .map(|b| self.fps / b.fps)
    }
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
    let intervals: Vec<Option<u32>> = if opts.refine_every.is_empty() {
        vec![opts.track.refine_every]
    } else {
        opts.refine_every.iter().map(|&k| Some(k)).collect()
    };
    let budget_ms = f64::from(opts.track.load_config()?.budget.frame_s) * 1e3;
    let mut rows = Vec::new();
    for &refine_every in &intervals {
        for &particles in &opts.particles {
            let mut row = run_one(dataset, opts, &scenes, refine_every, particles, budget_ms)?;
            if let Some(bin) = &opts.baseline {
                row.baseline = Some(run_baseline(bin, dataset, opts, refine_every, particles)?);
            }
            eprintln!(
                "refine every {}, particles {particles}: {:.1} FPS, 5°5cm {:.1} %{}",
                interval_name(refine_every),
                row.fps,
                row.pct_5deg_5cm,
                row.speedup()
                    .map_or(String::new(), |x| format!(", {x:.2}× the baseline"))
            );
            rows.push(row);
        }
    }
    let text = format_report(dataset, scenes.len(), &rows);
    Ok((rows, text))
}

fn interval_name(refine_every: Option<u32>) -> String {
    refine_every.map_or_else(|| "(config)".to_string(), |k| k.to_string())
}

/// The folder name of one run's outputs.
fn run_name(refine_every: Option<u32>, particles: usize) -> String {
    match refine_every {
        Some(k) => format!("refine_{k}_particles_{particles}"),
        None => format!("particles_{particles}"),
    }
}

/// One run of every scene through the pipeline.
fn run_one(
    dataset: &Path,
    opts: &BenchOptions,
    scenes: &[String],
    refine_every: Option<u32>,
    particles: usize,
    budget_ms: f64,
) -> crate::Result<BenchRow> {
    let mut track = opts.track.clone();
    track.particles = Some(particles);
    track.refine_every = refine_every;
    let run_dir = opts.out.join(run_name(refine_every, particles));
    let mut all = Telemetry::new();
    let (mut frames, mut wall_s) = (0u64, 0.0f64);
    let mut predictions = String::new();
    for scene in scenes {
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
    let accuracy = crate::app::eval::evaluate_scenes(dataset, &merged, None, Some(scenes))?.overall;
    let ms = |q| all.quantile(Stage::Total, q).as_secs_f64() * 1e3;
    let timed = all.count(Stage::Total);
    Ok(BenchRow {
        particles,
        refine_every,
        frames,
        fps: if wall_s > 0.0 {
            frames as f64 / wall_s
        } else {
            0.0
        },
        p50_ms: ms(0.5),
        p99_ms: ms(0.99),
        max_ms: all.max(Stage::Total).as_secs_f64() * 1e3,
        budget_ms,
        pct_over_budget: if timed > 0 {
            100.0 * all.overruns(Stage::Total) as f64 / timed as f64
        } else {
            0.0
        },
        pct_5deg_5cm: accuracy.pct_5deg_5cm,
        pct_iou25: accuracy.pct_iou25_legacy,
        rot_err_deg: accuracy.rot_err_deg,
        trans_err_cm: accuracy.trans_err_m.map(|m| m * 100.0),
        peak_rss_mib: peak_rss_mib(),
        telemetry: all.report(),
        baseline: None,
    })
}

/// The same run by the baseline binary: `BIN bench` with this run's flags, its `bench.json`
/// read back.
fn run_baseline(
    bin: &Path,
    dataset: &Path,
    opts: &BenchOptions,
    refine_every: Option<u32>,
    particles: usize,
) -> crate::Result<BaselineRow> {
    let out = opts
        .out
        .join("baseline")
        .join(run_name(refine_every, particles));
    std::fs::create_dir_all(&out).map_err(|source| crate::Error::Io {
        path: out.clone(),
        source,
    })?;
    let mut cmd = std::process::Command::new(bin);
    cmd.arg("bench")
        .arg("--dataset")
        .arg(dataset)
        .arg("--particles")
        .arg(particles.to_string())
        .arg("--threads")
        .arg(opts.track.threads.to_string())
        .arg("--out")
        .arg(&out);
    if let Some(n) = opts.scenes {
        cmd.arg("--scenes").arg(n.to_string());
    }
    if let Some(k) = refine_every {
        cmd.arg("--refine-every").arg(k.to_string());
    }
    if let Some(c) = &opts.track.config {
        cmd.arg("--config").arg(c);
    }
    let run = cmd.output().map_err(|source| crate::Error::Io {
        path: bin.to_path_buf(),
        source,
    })?;
    let usage = |what: String| crate::Error::Usage(format!("baseline {}: {what}", bin.display()));
    if !run.status.success() {
        let stderr = String::from_utf8_lossy(&run.stderr);
        let tail: Vec<&str> = stderr.lines().rev().take(5).collect();
        return Err(usage(format!(
            "exited with {}: {}",
            run.status,
            tail.into_iter().rev().collect::<Vec<_>>().join(" / ")
        )));
    }
    let json = out.join("bench.json");
    let text = std::fs::read_to_string(&json).map_err(|source| crate::Error::Io {
        path: json.clone(),
        source,
    })?;
    let rows: Vec<BaselineRow> =
        serde_json::from_str(&text).map_err(|e| usage(format!("{}: {e}", json.display())))?;
    rows.into_iter()
        .next()
        .ok_or_else(|| usage(format!("{}: no rows", json.display())))
}

/// The printed report: the curve, then each row's per-stage table.
fn format_report(dataset: &Path, scenes: usize, rows: &[BenchRow]) -> String {
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
    let budget = rows.first().map_or(0.0, |r| r.budget_ms);
    let mut s = format!(
        "icaps bench on {} ({scenes} scenes), every frame through the pipeline; frame budget \
         {budget:.1} ms\n\n\
         | refine every | particles | frames | FPS | p50 ms | p99 ms | max ms | over budget % | 5°5cm % | IoU25 % | R err ° | T err cm | peak RSS MiB | baseline FPS | × baseline |\n\
         |---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
        dataset.display()
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} | {} | {} | {} |",
            interval_name(r.refine_every),
            r.particles,
            r.frames,
            r.fps,
            r.p50_ms,
            r.p99_ms,
            r.max_ms,
            r.pct_over_budget,
            r.pct_5deg_5cm,
            r.pct_iou25,
            opt(r.rot_err_deg),
            opt(r.trans_err_cm),
            r.peak_rss_mib.map_or("-".into(), |m| format!("{m:.0}")),
            r.baseline
                .as_ref()
                .map_or("-".into(), |b| format!("{:.1}", b.fps)),
            r.speedup().map_or("-".into(), |x| format!("{x:.2}")),
        );
    }
    for r in rows {
        let _ = write!(
            s,
            "\nrefine every {}, particles {}:\n{}",
            interval_name(r.refine_every),
            r.particles,
            r.telemetry
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The baseline binary is run with this run's flags and its `bench.json` row read back; a
    /// failing one is an error that says why.
    #[cfg(unix)]
    #[test]
    fn the_baseline_repeats_the_run_with_the_same_flags() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("icaps-bench-baseline-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        // A stand-in for an older release: it records its arguments and writes the row an older
        // bench.json has (with fields this one ignores).
        let bin = dir.join("icaps-old");
        std::fs::write(
            &bin,
            "#!/bin/sh\necho \"$@\" > \"$(dirname \"$0\")/args\"\n\
             while [ $# -gt 0 ]; do [ \"$1\" = --out ] && out=$2; shift; done\n\
             echo '[{\"particles\": 50, \"fps\": 20.0, \"p50_ms\": 40.0, \"p99_ms\": 80.0}]' > \"$out/bench.json\"\n",
        )
        .unwrap();
        std::fs::set_permissions(&bin, std::fs::Permissions::from_mode(0o755)).unwrap();
        let mut track = TrackOptions::new();
        track.threads = 1;
        track.config = Some(dir.join("my.toml"));
        let opts = BenchOptions {
            particles: vec![50],
            refine_every: vec![1],
            scenes: Some(2),
            track,
            out: dir.join("out"),
            baseline: Some(bin.clone()),
        };
        let row = run_baseline(&bin, Path::new("data/x"), &opts, Some(1), 50).unwrap();
        assert_eq!(
            row,
            BaselineRow {
                fps: 20.0,
                p50_ms: 40.0,
                p99_ms: 80.0
            }
        );
        let args = std::fs::read_to_string(dir.join("args")).unwrap();
        for flag in [
            "bench --dataset data/x --particles 50 --threads 1",
            "--scenes 2",
            "--refine-every 1",
            "my.toml",
        ] {
            assert!(args.contains(flag), "{flag} not in {args}");
        }
        std::fs::write(&bin, "#!/bin/sh\necho 'unknown flag --x' >&2\nexit 2\n").unwrap();
        let e = run_baseline(&bin, Path::new("data/x"), &opts, Some(1), 50)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("icaps-old") && e.contains("unknown flag --x"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
