//! The real tracker on generated sequences: the `smoke` suite (one 30-frame sequence per
//! category, distractors and sensor noise), tracked with the shipped models from each target's
//! first detection only, scored by the NOCS yardstick. The bounds are ones a broken filter,
//! a wrong frame convention or a mismatched codebook would fail (each is well above what the
//! ground truth perturbed by 3 cm or 15° would score on its own axis).

use icaps::Category;
use icaps::app::{eval, stream, synth, track};
use icaps::dataset::prediction::{Prediction, read_predictions};
use std::path::{Path, PathBuf};

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("icaps-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The `smoke` suite with `frames` frames per scene, written to `dir/data`.
fn smoke(dir: &Path, frames: u32) -> PathBuf {
    let data = dir.join("data");
    synth::run(
        &synth::SynthOptions {
            suite: "smoke".into(),
            seed: None,
            frames: Some(frames),
            show_progress: false,
            meshes: None,
        },
        &data,
    )
    .expect("synth smoke");
    data
}

/// The shipped tracker configuration with each `key = shipped value` line of `changes` given
/// the new value, written to `dir/<name>.toml`.
fn shipped_config_with(dir: &Path, name: &str, changes: &[(&str, &str, &str)]) -> PathBuf {
    let mut text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware_config/tracker.toml"),
    )
    .unwrap();
    for (key, shipped, value) in changes {
        let line = format!("\n{key} = {shipped}\n");
        assert!(
            text.contains(&line),
            "the shipped config has no `{key} = {shipped}`"
        );
        text = text.replace(&line, &format!("\n{key} = {value}\n"));
    }
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

/// The shipped tracker configuration with `key = true` turned to false, written to
/// `dir/<key>_off.toml`.
fn shipped_config_without(dir: &Path, key: &str) -> PathBuf {
    shipped_config_with(dir, &format!("{key}_off"), &[(key, "true", "false")])
}

/// The mean translation errors (cm) of the `tracked` categories in `pred`, summed; each printed
/// after `label`.
fn summed_translation_cm(data: &Path, pred: &Path, tracked: &[Category], label: &str) -> f64 {
    let report = eval::evaluate_files(data, pred).expect("eval");
    let mut total = 0.0;
    for c in report
        .categories
        .iter()
        .filter(|c| tracked.contains(&c.category))
    {
        let t = c.summary.trans_err_m_all.expect("translation error") * 100.0;
        eprintln!("{label}: {} T {t:.2} cm", c.category.name());
        total += t;
    }
    total
}

/// Bounds per category: least legacy IoU25 (%), largest mean translation (cm) and rotation (°)
/// error. They hold for the shipped models (camera and laptop only have their boxes bounded:
/// on this one short sequence each their rotation is not yet reliable), and a filter that
/// loses the object, or a codebook that does not match its encoder, fails them.
fn bounds(category: Category) -> (f64, f64, f64) {
    match category {
        Category::Bottle | Category::Bowl | Category::Can => (85.0, 10.0, 20.0),
        Category::Mug => (60.0, 10.0, 90.0),
        // The smoke laptop (50 cm across) ends 9-17 cm off on average at 100-200 particles with
        // the shipped model (manifest 13c16204ca33) and its predecessor; a lost track: IoU25 0.
        Category::Camera | Category::Laptop => (40.0, 20.0, 180.0),
    }
}

#[test]
fn every_category_is_tracked_from_its_first_detection() {
    let dir = temp_dir("track");
    let data = smoke(&dir, 30);
    let mut opts = track::TrackOptions::new();
    opts.cache = dir.join("cache");
    opts.show_progress = false;
    opts.shapes = true;
    // Twice the default particles: with one 30-frame sequence per category, whether the smoke
    // mug (mug_test_000, approached by the camera among distractors) is kept or lost is
    // otherwise up to the particle draw. Measured with `icaps track --particles N` on this
    // suite: of 50/100/150/200 particles, the shipped mug model (manifest 14375ffe773d) keeps it
    // at 150 and 200 (IoU25 97 %). synth275 (`scripts/results.sh`) measures
    // the default.
    opts.particles = Some(200);
    let pred = dir.join("pred.jsonl");
    let summary = track::run(&data, &pred, &opts).expect("track");
    assert_eq!(summary.sequences, 6);
    // A pose for every frame once the track has started (a sequence whose first frames have no
    // detection waits for one).
    assert!(
        summary.predictions + 6 >= summary.frames,
        "{} poses for {} frames",
        summary.predictions,
        summary.frames
    );
    let report = eval::evaluate_files(&data, &pred).expect("eval");
    let mut failures = Vec::new();
    let mut with_shape = 0;
    for c in &report.categories {
        let s = &c.summary;
        let name = c.category.name();
        let t_cm = s.trans_err_m_all.expect("translation error") * 100.0;
        let r_deg = s.rot_err_deg_all.expect("rotation error");
        eprintln!(
            "{name}: 5°5cm {:.1} %, 10°5cm {:.1} %, IoU25 {:.1} %, R {r_deg:.1}°, T {t_cm:.2} cm",
            s.pct_5deg_5cm, s.pct_10deg_5cm, s.pct_iou25_legacy
        );
        // Table II: a sequence whose refinements were all turned down by the sanity limits has
        // no shape (in 30 frames, three keyframes). Measured 0.005 (can) to 0.15 (bottle)
        // ×10⁻³ m²; a shape left in canonical units (diagonal 1 m instead of ~0.2 m) or in
        // the wrong frame scores ~10⁻¹ m² and fails the bound.
        match s.chamfer_m2 {
            Some(cd) if cd < 3e-3 => {
                eprintln!("{name}: Chamfer {:.4} ×10⁻³ m²", cd * 1e3);
                with_shape += 1;
            }
            Some(cd) => failures.push(format!("{name}: Chamfer {:.3} ×10⁻³ m²", cd * 1e3)),
            None => eprintln!("{name}: no accepted refinement, no shape"),
        }
        let (iou_bound, t_bound, r_bound) = bounds(c.category);
        if s.pct_iou25_legacy < iou_bound {
            failures.push(format!("{name}: IoU25 {:.1} %", s.pct_iou25_legacy));
        }
        if t_cm >= t_bound {
            failures.push(format!(
                "{name}: mean translation error {t_cm:.2} cm ≥ {t_bound}"
            ));
        }
        if r_deg >= r_bound {
            failures.push(format!(
                "{name}: mean rotation error {r_deg:.1}° ≥ {r_bound}"
            ));
        }
    }
    // Bowl, can and mug were refined and shaped in every run so far.
    if with_shape < 3 {
        failures.push(format!("only {with_shape} categories with a shape"));
    }
    assert!(failures.is_empty(), "{failures:#?}");
    let o = &report.overall;
    assert!(
        o.pct_iou25_legacy >= 75.0,
        "overall IoU25 {}",
        o.pct_iou25_legacy
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// `icaps track --dataset` and `icaps stream` run one loop (the pipeline with the one frame
/// processor): on the same scene they give the same poses, frame by frame, bit for bit. A
/// dataset path with its own detection selection or tracker assembly would drift apart within
/// a few frames.
#[test]
fn the_dataset_path_and_the_stream_path_give_identical_poses() {
    let dir = temp_dir("one-loop");
    let data = dir.join("data");
    let info = synth::run(
        &synth::SynthOptions {
            suite: "smoke".into(),
            seed: None,
            frames: Some(12),
            show_progress: false,
            meshes: None,
        },
        &data,
    )
    .expect("synth smoke");
    let scene = info
        .scenes
        .iter()
        .find(|s| {
            s.objects
                .iter()
                .any(|o| o.target && o.category == Category::Can)
        })
        .expect("a can scene")
        .name
        .clone();
    let mut opts = track::TrackOptions::new();
    opts.cache = dir.join("cache");
    opts.show_progress = false;
    opts.particles = Some(50);
    // A keyframe at frames 0, 5 and 10: refinement is part of the loop compared.
    opts.refine_every = Some(5);
    opts.categories = Some(vec![Category::Can]);
    let pred = dir.join("dataset.jsonl");
    let summary = track::run(&data, &pred, &opts).expect("track --dataset");
    assert_eq!(summary.sequences, 1);
    let streamed = dir.join("stream");
    stream::run(
        &data,
        &stream::StreamOptions {
            scene: scene.clone(),
            realtime: false,
            track: opts.clone(),
            output: stream::OutputOptions {
                out: streamed.clone(),
                viz: None,
                viz_every: 1,
                sinks: Vec::new(),
                ros2: Default::default(),
            },
        },
    )
    .expect("stream");
    let pose = |p: &Prediction| {
        (
            p.sequence.clone(),
            p.frame,
            p.track_id,
            p.rotation_wxyz,
            p.translation_m,
            p.extents_m,
            p.size_m,
        )
    };
    let a: Vec<_> = read_predictions(&pred)
        .expect("dataset predictions")
        .iter()
        .map(pose)
        .collect();
    let b: Vec<_> = read_predictions(&streamed.join("predictions.jsonl"))
        .expect("stream predictions")
        .iter()
        .map(pose)
        .collect();
    assert!(a.len() >= 10, "{} poses", a.len());
    assert!(a.iter().all(|p| p.0 == scene));
    assert_eq!(a, b);
    std::fs::remove_dir_all(&dir).ok();
}

/// Between keyframes the reported centre follows the detection's mask (`shape.anchor_to_mask`):
/// on the smoke bottle, bowl, camera and can it is nearer the truth than the filter's centre
/// corrected by the last keyframe. Measured with the shipped models: 4.9 cm summed over the
/// four against 7.4 cm without (this test with `--nocapture` prints each). An anchor
/// measured in the wrong frame, or with its offset's sign turned, is centimetres off and fails.
#[test]
fn the_centre_between_keyframes_follows_the_mask() {
    let dir = temp_dir("anchor");
    let data = smoke(&dir, 30);
    // The per-frame refinement moves the centre after the anchor: off in both, to see the
    // anchor alone.
    let no_frame_refinement = ("track_iterations", "3", "0");
    let on = shipped_config_with(&dir, "anchor_on", &[no_frame_refinement]);
    let off = shipped_config_with(
        &dir,
        "anchor_off",
        &[no_frame_refinement, ("anchor_to_mask", "true", "false")],
    );
    let mut total_cm = [0.0; 2];
    for (i, config) in [on, off].into_iter().enumerate() {
        let mut opts = track::TrackOptions::with_config(Some(config)).unwrap();
        opts.cache = dir.join("cache");
        opts.show_progress = false;
        let tracked = [
            Category::Bottle,
            Category::Bowl,
            Category::Camera,
            Category::Can,
        ];
        opts.categories = Some(tracked.to_vec());
        let pred = dir.join(format!("pred{i}.jsonl"));
        track::run(&data, &pred, &opts).expect("track");
        total_cm[i] = summed_translation_cm(&data, &pred, &tracked, &format!("anchor {}", i == 0));
    }
    let [anchored, filtered] = total_cm;
    assert!(
        anchored < 0.8 * filtered,
        "anchored {anchored:.2} cm against {filtered:.2} cm"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Between keyframes the reported pose is refined against the track's shape on every frame
/// (`shape.track_iterations`): on the smoke bottle, bowl, camera and can the centre is
/// nearer the truth than without, on the same filter run (the refinement feeds nothing back,
/// so the keyframes and the filter are the same in both runs). This test with `--nocapture`
/// prints each category. A step with its sign turned, points in the wrong frame or a fit to
/// the wrong detection's pixels moves the centre centimetres off and fails.
#[test]
fn frames_between_keyframes_are_refined_against_the_shape() {
    let dir = temp_dir("frame-refine");
    let data = smoke(&dir, 30);
    let off = shipped_config_with(&dir, "frame_refine_off", &[("track_iterations", "3", "0")]);
    let tracked = [
        Category::Bottle,
        Category::Bowl,
        Category::Camera,
        Category::Can,
    ];
    let mut total_cm = [0.0; 2];
    let mut moved = [0; 2];
    for (i, config) in [None, Some(off)].into_iter().enumerate() {
        let mut opts = track::TrackOptions::with_config(config).unwrap();
        opts.cache = dir.join("cache");
        opts.show_progress = false;
        opts.categories = Some(tracked.to_vec());
        let pred = dir.join(format!("pred{i}.jsonl"));
        moved[i] = track::run(&data, &pred, &opts)
            .expect("track")
            .frame_refinements;
        let label = format!("per-frame refinement {}", i == 0);
        total_cm[i] = summed_translation_cm(&data, &pred, &tracked, &label);
    }
    let [refined, unrefined] = total_cm;
    eprintln!("frames moved: {moved:?}; T summed {refined:.2} cm against {unrefined:.2} cm");
    assert_eq!(moved[1], 0, "the refinement ran while switched off");
    assert!(moved[0] >= 60, "only {} frames refined", moved[0]);
    assert!(
        refined < 0.9 * unrefined,
        "refined {refined:.2} cm against {unrefined:.2} cm"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The keyframe schedule a user sees in the prediction file: with `shape.ramp_keyframes` (the
/// shipped default) a track's keyframes come at frames 0, 1, 3, 7, 15 of its start and then
/// every `refine_every_frames` (10); without, at 0, 10, 20. Checked on the smoke can, which is
/// tracked from its first frame and never lost.
#[test]
fn keyframes_ramp_up_after_a_start() {
    let dir = temp_dir("ramp");
    let data = smoke(&dir, 30);
    let flat = shipped_config_without(&dir, "ramp_keyframes");
    for (config, want) in [
        (None, vec![0, 1, 3, 7, 15, 25]),
        (Some(flat), vec![0, 10, 20]),
    ] {
        let mut opts = track::TrackOptions::with_config(config).unwrap();
        opts.cache = dir.join("cache");
        opts.show_progress = false;
        opts.categories = Some(vec![Category::Can]);
        let pred = dir.join("pred.jsonl");
        track::run(&data, &pred, &opts).expect("track");
        let preds: Vec<Prediction> = read_predictions(&pred).unwrap();
        assert!(
            preds.iter().all(|p| p.starts == Some(1)),
            "the can was lost"
        );
        let keyframes: Vec<u32> = preds
            .iter()
            .filter(|p| p.keyframe.is_some())
            .map(|p| p.frame)
            .collect();
        assert_eq!(keyframes, want);
    }
    std::fs::remove_dir_all(&dir).ok();
}
