//! `icaps demo`: the built-in default, runnable on a fresh machine with no dataset and no device.
//!
//! It writes the `smoke` suite (one short sequence per category, with distractors, occlusion
//! and sensor noise), tracks every target with the shipped models from its first detection
//! only, draws a picture of a frame of each sequence with the ground-truth and tracked boxes,
//! and prints the paper's table against the ground truth.

use crate::Error;
use crate::app::{eval, synth, track, view};
use std::fmt::Write as _;
use std::path::Path;

/// Run the demo into `out` (`out/dataset`, `out/predictions.jsonl`, `out/frames/*.png`,
/// `out/results.md`).
///
/// # Errors
/// Any file that cannot be written or read back, or a shipped model that does not load.
pub fn run(out: &Path) -> crate::Result<()> {
    let dataset_dir = out.join("dataset");
    if dataset_dir.exists() {
        std::fs::remove_dir_all(&dataset_dir).map_err(|source| Error::Io {
            path: dataset_dir.clone(),
            source,
        })?;
    }
    println!(
        "icaps demo: writing the `smoke` suite (6 sequences × 30 frames) to {}",
        dataset_dir.display()
    );
    let info = synth::run(
        &synth::SynthOptions {
            suite: "smoke".into(),
            seed: None,
            frames: None,
            show_progress: true,
            meshes: None,
        },
        &dataset_dir,
    )?;
    println!("tracking each target with the shipped models (codebooks are built on first use)");
    let pred = out.join("predictions.jsonl");
    let summary = track::run(&dataset_dir, &pred, &track::TrackOptions::new())?;
    let report = eval::evaluate_files(&dataset_dir, &pred)?;
    for scene in &info.scenes {
        let picture = out.join("frames").join(format!("{}.png", scene.name));
        view::run(
            &dataset_dir,
            &view::ViewOptions {
                scene: scene.name.clone(),
                frame: scene.frames.saturating_sub(1),
                predictions: Some(pred.clone()),
            },
            &picture,
        )?;
    }
    let mut text = String::new();
    let _ = writeln!(
        text,
        "# icaps demo: the `smoke` suite tracked with the shipped models\n\n{} sequences, {} \
         frames; per frame median {:.1} ms (p99 {:.1} ms), first-frame initialisation median \
         {:.0} ms.\n",
        summary.sequences,
        summary.frames,
        summary.median_ms,
        summary.p99_ms,
        summary.median_init_ms
    );
    text.push_str(&report.to_markdown());
    let results = out.join("results.md");
    std::fs::write(&results, &text).map_err(|source| Error::Io {
        path: results.clone(),
        source,
    })?;
    // The pose table is what a person wants to see first; the rest is in results.md.
    let pose_table: String = text
        .lines()
        .take_while(|l| !l.starts_with("### Shape"))
        .map(|l| format!("{l}\n"))
        .collect();
    println!("\n{pose_table}");
    println!(
        "pictures (last frame of each sequence, ground truth and tracked boxes): {}/frames/*.png\n\
         predictions: {}   full results: {}",
        out.display(),
        pred.display(),
        results.display()
    );
    Ok(())
}
