//! End to end through the synthetic world: `synth` writes a suite, the reader reads it back,
//! `oracle` turns its ground truth into predictions with known offsets, and `eval` gives the
//! numbers computed by hand. Also: the same seed writes the same bytes.

use icaps::Category;
use icaps::app::{eval, oracle, synth, view};
use icaps::dataset::Dataset;
use std::path::{Path, PathBuf};

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("icaps-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn smoke(out: &Path, frames: u32, seed: Option<u64>) {
    let opts = synth::SynthOptions {
        suite: "smoke".into(),
        seed,
        frames: Some(frames),
        show_progress: false,
        meshes: None,
    };
    synth::run(&opts, out).expect("synth smoke");
}

#[test]
fn smoke_suite_reads_back_with_one_target_per_category() {
    let dir = temp_dir("readback");
    smoke(&dir, 6, None);
    let ds = Dataset::open(&dir).expect("open");
    assert_eq!(ds.scenes().len(), 6);
    let mut cats: Vec<Category> = Vec::new();
    for scene in ds.scenes() {
        assert_eq!(scene.frames, 6);
        let targets: Vec<_> = scene.objects.iter().filter(|o| o.target).collect();
        assert_eq!(targets.len(), 1, "{}", scene.name);
        cats.push(targets[0].category);
        let mut visible = 0;
        for f in 0..scene.frames {
            let frame = ds.read_frame(&scene.name, f).expect("frame");
            assert_eq!(frame.depth_mm.len(), 640 * 480);
            let gt = &frame.annotation.objects[0];
            let in_mask = frame
                .instance_mask
                .iter()
                .filter(|&&m| m == gt.instance_id)
                .count() as u32;
            assert_eq!(in_mask, gt.visible_px, "mask and annotation agree");
            if gt.visible_px > 200 {
                visible += 1;
                // The object's depth pixels lie near the annotated pose.
                let t = gt.pose.translation_m;
                assert!(t.z > 0.3 && t.z < 1.8, "object at z = {}", t.z);
            }
        }
        assert!(
            visible >= 4,
            "{}: target visible in {visible} of 6 frames",
            scene.name
        );
    }
    cats.sort();
    assert_eq!(cats, Category::ALL.to_vec());
    let picture = dir.join("view.png");
    view::run(
        &dir,
        &view::ViewOptions {
            scene: "scene_1".into(),
            frame: 2,
            predictions: None,
        },
        &picture,
    )
    .expect("view");
    let img = image::open(&picture).expect("png");
    assert_eq!((img.width(), img.height()), (1280, 528));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_same_seed_writes_the_same_bytes_and_another_seed_does_not() {
    let (a, b, c) = (temp_dir("det-a"), temp_dir("det-b"), temp_dir("det-c"));
    smoke(&a, 2, Some(11));
    smoke(&b, 2, Some(11));
    smoke(&c, 2, Some(12));
    for rel in [
        "scene_3/0001_depth.png",
        "scene_3/annotations.json",
        "dataset.json",
    ] {
        let x = std::fs::read(a.join(rel)).expect("a");
        let y = std::fs::read(b.join(rel)).expect("b");
        assert!(x == y, "{rel} differs between two runs with the same seed");
    }
    let x = std::fs::read(a.join("scene_3/0001_depth.png")).expect("a");
    let z = std::fs::read(c.join("scene_3/0001_depth.png")).expect("c");
    assert!(x != z, "another seed gave the same depth");
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

fn evaluate(dir: &Path, p: &oracle::Perturbation, tag: &str) -> icaps::eval::report::Report {
    let pred = dir.join(format!("{tag}.jsonl"));
    oracle::run(dir, p, &pred).expect("oracle");
    eval::evaluate_files(dir, &pred).expect("eval")
}

#[test]
fn eval_of_ground_truth_and_of_known_offsets() {
    let dir = temp_dir("eval");
    smoke(&dir, 5, None);
    let exact = evaluate(&dir, &oracle::Perturbation::default(), "gt");
    assert_eq!(exact.overall.pct_5deg_5cm, 100.0);
    assert_eq!(exact.overall.pct_iou25_legacy, 100.0);
    assert_eq!(exact.overall.pct_iou25_true, 100.0);
    assert!(exact.overall.rot_err_deg.unwrap() < 0.05);
    assert!(exact.overall.trans_err_m.unwrap() < 1e-6);

    // +3 cm along x: 3.00 cm everywhere, still within 5°5cm.
    let shifted = evaluate(
        &dir,
        &oracle::Perturbation {
            translate_m: [0.03, 0.0, 0.0],
            ..Default::default()
        },
        "x3",
    );
    let t = shifted.overall.trans_err_m_all.unwrap();
    assert!((t - 0.03).abs() < 1e-5, "{t}");
    assert_eq!(shifted.overall.pct_5deg_5cm, 100.0);

    // +6 cm along z fails 5 cm for every frame.
    let far = evaluate(
        &dir,
        &oracle::Perturbation {
            translate_m: [0.0, 0.0, 0.06],
            ..Default::default()
        },
        "z6",
    );
    assert_eq!(far.overall.pct_5deg_5cm, 0.0);

    // 7° about the object's x axis: 7° for every category (it tilts the y axis too), so
    // 5°5cm fails and 10°5cm holds.
    let tilted = evaluate(
        &dir,
        &oracle::Perturbation {
            rotate_deg: [7.0, 0.0, 0.0],
            ..Default::default()
        },
        "rx7",
    );
    for c in &tilted.categories {
        let r = c.summary.rot_err_deg_all.unwrap();
        assert!((r - 7.0).abs() < 0.05, "{:?}: {r}", c.category);
        assert_eq!(c.summary.pct_5deg_5cm, 0.0);
        assert_eq!(c.summary.pct_10deg_5cm, 100.0);
    }

    // 30° about y: free for bottle, bowl and can; 30° for the others.
    let spun = evaluate(
        &dir,
        &oracle::Perturbation {
            rotate_deg: [0.0, 30.0, 0.0],
            ..Default::default()
        },
        "ry30",
    );
    for c in &spun.categories {
        let r = c.summary.rot_err_deg_all.unwrap();
        let want = if c.category.is_y_symmetric() {
            0.0
        } else {
            30.0
        };
        assert!((r - want).abs() < 0.05, "{:?}: {r} vs {want}", c.category);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
