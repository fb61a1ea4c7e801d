//! `icaps track --source` end to end on a replayed BOP-style recording: a generated can sequence
//! is exported in the BOP layout, replayed through the real pipeline with detections from its
//! visible masks (BOP ships no detector output), tracked with the shipped models from the
//! detections alone, and scored against the recording's own `scene_gt.json`. A pipeline that
//! loses frames, a source with the wrong intrinsics or depth scale, or a tracker that never
//! starts fails the bounds. And a TUM recording and a ROS 2 bag (MCAP), which carry depth only,
//! tracked from a file of the detector's boxes and masks (`--detections`) give the poses the
//! recording's own detections give.

use icaps::Category;
use icaps::app::{export, stream, synth, track};
use icaps::dataset::Dataset;
use icaps::dataset::prediction::read_predictions;
use icaps::geometry::rotation::symmetric_rotation_error_deg;
use icaps::source::Pacing;
use icaps::source::bop::{BopCategoryMap, BopDetections, BopSource, read_ground_truth};
use std::path::{Path, PathBuf};

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("icaps-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A smoke suite of `frames` frames a scene written to `data`, and its scene with a can target.
fn smoke_can_scene(data: &Path, frames: u32) -> (Dataset, String) {
    synth::run(
        &synth::SynthOptions {
            suite: "smoke".into(),
            seed: None,
            frames: Some(frames),
            show_progress: false,
            meshes: None,
        },
        data,
    )
    .expect("synth smoke");
    let ds = Dataset::open(data).unwrap();
    let scene = ds
        .info()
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
    (ds, scene)
}

#[test]
fn a_bop_recording_is_tracked_from_its_masks() {
    let dir = temp_dir("bop-track");
    let data = dir.join("data");
    let (ds, scene) = smoke_can_scene(&data, 20);
    let bop = dir.join("bop");
    let exported = export::bop(&ds, &scene, &bop).expect("export");
    assert_eq!(exported.frames, 20);
    let scene_dir = std::fs::read_dir(&bop)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.join("scene_gt.json").is_file())
        .expect("a BOP scene folder");
    let mut map = BopCategoryMap::default();
    for (i, m) in ds.info().models.iter().enumerate() {
        map.0.insert(i as u32 + 1, m.category);
    }
    let mut source = BopSource::open(
        &scene_dir,
        &BopDetections::FromMasks(map.clone()),
        30.0,
        Pacing::AsFastAsPossible,
    )
    .expect("open the recording");

    let mut opts = track::TrackOptions::new();
    opts.cache = dir.join("cache");
    opts.show_progress = false;
    let out = dir.join("out");
    let report = stream::run_source(
        &mut source,
        "bop_can",
        &stream::SourceRunOptions {
            categories: vec![Category::Can],
            objects_per_category: 1,
            realtime: false,
            track: opts,
            output: stream::OutputOptions {
                out: out.clone(),
                viz: Some(out.join("viz")),
                viz_every: 10,
                sinks: Vec::new(),
                ros2: Default::default(),
            },
        },
    )
    .expect("track the recording");
    assert_eq!(
        report.pipeline.frames_processed, 20,
        "every frame, in order"
    );
    assert_eq!(report.pipeline.frames_dropped, 0);
    assert_eq!(report.pictures, 2);
    assert_eq!(
        report.shapes.len(),
        1,
        "the can's reconstructed shape as PLY"
    );

    // Score against the recording's ground truth: the can's pose in each image.
    let gt = read_ground_truth(&scene_dir).unwrap();
    let predictions = read_predictions(&out.join("predictions.jsonl")).unwrap();
    assert!(predictions.len() >= 19, "{} poses", predictions.len());
    let (mut t_err_cm, mut r_err_deg) = (Vec::new(), Vec::new());
    for p in &predictions {
        let Some(truth) = gt.get(&p.frame).and_then(|objects| {
            objects
                .iter()
                .find(|o| map.0.get(&o.obj_id) == Some(&Category::Can))
        }) else {
            continue;
        };
        let (r, t) = truth.camera_from_model();
        let t_pred = nalgebra::Vector3::from(p.translation_m);
        t_err_cm.push((t_pred - t).norm() * 100.0);
        let [w, x, y, z] = p.rotation_wxyz;
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        r_err_deg.push(symmetric_rotation_error_deg(&q, &r, true) as f32);
    }
    assert!(t_err_cm.len() >= 19);
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    let (t, r) = (mean(&t_err_cm), mean(&r_err_deg));
    println!("BOP replay, can: mean translation error {t:.2} cm, rotation error {r:.1}°");
    // Measured: 6.3 cm and 3.3° (the same sequence from our own layout: 4.3 cm, 4.2°; the
    // tracker's depth is its weakest axis). A wrong depth scale or intrinsics puts the can tens
    // of centimetres off, a tracker that never starts gives no poses.
    assert!(t < 9.0, "mean translation error {t} cm");
    assert!(r < 20.0, "mean rotation error {r}°");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn depth_only_recordings_are_tracked_from_a_detection_file() {
    let dir = temp_dir("detections-file");
    let data = dir.join("data");
    let (ds, scene) = smoke_can_scene(&data, 12);
    // A TUM folder and a ROS 2 bag carry depth only; the detector's boxes and masks go to a
    // file, as a robot's own 2D detector would write them (masks as COCO RLE).
    let tum = dir.join("tum");
    export::tum(&ds, &scene, &tum).expect("export TUM");
    let bag = dir.join("scene.mcap");
    export::mcap(&ds, &scene, &bag).expect("export the bag");
    let file = dir.join("detections.jsonl");
    assert_eq!(export::detections(&ds, &scene, &file).unwrap().frames, 12);

    let icaps = |args: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_icaps"))
            .args(args)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    // The poses of the recording tracked from its own detections.
    let reference = dir.join("reference");
    icaps(&[
        "track",
        "--source",
        &format!("dataset:{}#{scene}", data.display()),
        "--categories",
        "can",
        "--out",
        reference.join("predictions.jsonl").to_str().unwrap(),
    ]);
    let own = read_predictions(&reference.join("predictions.jsonl")).unwrap();
    assert_eq!(own.len(), 12);
    for (kind, source) in [
        ("tum", format!("tum:{}", tum.display())),
        ("mcap", format!("mcap:{}", bag.display())),
    ] {
        let out = dir.join(kind);
        let stdout = icaps(&[
            "track",
            "--source",
            &source,
            "--detections",
            file.to_str().unwrap(),
            "--categories",
            "can",
            "--out",
            out.join("predictions.jsonl").to_str().unwrap(),
        ]);
        assert!(
            stdout.contains(
                "12 frames matched, 0 frames without a line, 0 lines never used, 0 detections \
                 dropped"
            ),
            "{kind}: {stdout}"
        );
        if kind == "mcap" {
            assert!(
                stdout.contains("12 frames released, 0 put back in stamp order"),
                "{stdout}"
            );
        }
        let from_file = read_predictions(&out.join("predictions.jsonl")).unwrap();
        assert_eq!(from_file.len(), 12, "{kind}: a pose on every frame");
        for (a, b) in from_file.iter().zip(&own) {
            let d = (a.translation() - b.translation()).norm();
            assert!(d < 0.01, "{kind} frame {}: {d} m apart", a.frame);
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}
