//! Recorded streams end to end: a synthetic dataset exported as TUM, BOP and raw with
//! `icaps export`'s code, replayed through `SourceSpec` exactly as the CLI opens it (depth bit
//! for bit, timestamps, BOP ground truth), and `icaps record` run as a binary on a live source
//! and on a replayed recording.

use icaps::app::export::{self, ExportFormat};
use icaps::app::source_spec::{SourceOptions, SourceSpec};
use icaps::app::synth::{self, SynthOptions};
use icaps::dataset::Dataset;
use icaps::frame::DepthFrame;
use icaps::source::SourceStatus;
use icaps::source::bop::read_ground_truth;
use std::path::{Path, PathBuf};
use std::process::Command;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("icaps-recordings-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The smoke suite at 3 frames a scene.
fn smoke(root: &Path) -> Dataset {
    synth::run(
        &SynthOptions {
            suite: "smoke".into(),
            seed: None,
            frames: Some(3),
            show_progress: false,
            meshes: None,
        },
        &root.join("smoke"),
    )
    .unwrap();
    Dataset::open(root.join("smoke")).unwrap()
}

/// The options an export summary says to give, as `SourceOptions`.
fn options(text: &str) -> SourceOptions {
    let mut o = SourceOptions::default();
    let words: Vec<&str> = text.split_whitespace().collect();
    for w in words.chunks(2) {
        match w {
            ["--rate-hz", r] => o.rate_hz = Some(r.parse().unwrap()),
            ["--bop-categories", m] => o.bop_categories = Some(m.parse().unwrap()),
            other => panic!("unexpected option {other:?}"),
        }
    }
    o
}

#[test]
fn every_export_replays_bit_for_bit_through_its_source_spec() {
    let root = temp_dir("replay");
    let ds = smoke(&root);
    let scene = "scene_4";
    let truth = ds.annotations(scene).unwrap();
    for format in [ExportFormat::Tum, ExportFormat::Bop, ExportFormat::Raw] {
        let out = root.join(format!("{format:?}"));
        let summary = export::run(ds.root(), scene, format, &out).unwrap();
        assert_eq!((summary.frames, summary.clipped_px), (3, 0));
        let spec: SourceSpec = summary.source.parse().unwrap();
        let mut src = spec.open(&options(&summary.options)).unwrap();
        assert_eq!(src.intrinsics(), ds.intrinsics(), "{format:?}");
        let (w, h) = src.size();
        let mut frame = DepthFrame::new(w, h);
        for (i, a) in truth.iter().enumerate() {
            assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
            let f = ds.read_frame(scene, i as u32).unwrap();
            assert_eq!(frame.depth_mm(), &f.depth_mm[..], "{format:?} frame {i}");
            match format {
                // Raw dumps record no time: frame i is at i / rate.
                ExportFormat::Raw => assert_eq!(frame.timestamp_s, i as f64 * (1.0 / 30.0)),
                _ => assert_eq!(frame.timestamp_s, a.timestamp_s, "{format:?} frame {i}"),
            }
            if format == ExportFormat::Bop {
                let target = &a.objects[0];
                let visible = f.instance_mask.contains(&target.instance_id);
                assert_eq!(frame.detections.len(), usize::from(visible));
                if let Some(d) = frame.detections.first() {
                    assert_eq!(d.category, target.category);
                }
            }
        }
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::EndOfStream);
    }
    // BOP ground truth, read apart from the source, is the dataset's pose.
    let gt = read_ground_truth(&root.join("Bop").join("000004")).unwrap();
    for (a, objects) in truth.iter().zip(gt.values()) {
        let (q, t) = objects[0].camera_from_model();
        assert!(q.angle_to(&a.objects[0].pose.rotation) < 1e-5);
        assert!((t - a.objects[0].pose.translation_m).norm() < 1e-6);
    }
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn the_record_command_writes_a_replayable_dataset_without_ground_truth() {
    let root = temp_dir("record");
    let bin = env!("CARGO_BIN_EXE_icaps");
    let live = root.join("live");
    let status = Command::new(bin)
        .args([
            "record",
            "--source",
            "synthetic:3",
            "--synthetic-frames",
            "4",
        ])
        .arg("--out")
        .arg(&live)
        .args(["--frames", "3"])
        .status()
        .unwrap();
    assert!(status.success());
    let ds = Dataset::open(&live).unwrap();
    assert_eq!(ds.annotations("scene_1").unwrap().len(), 3);
    assert!(ds.scenes()[0].objects.is_empty());
    assert!(
        ds.annotations("scene_1")
            .unwrap()
            .iter()
            .any(|a| !a.detections.is_empty())
    );

    // A recording of a recording: TUM export of the live one, recorded back into our layout.
    let tum = root.join("tum");
    let s = export::run(&live, "scene_1", ExportFormat::Tum, &tum).unwrap();
    let again = root.join("again");
    let out = Command::new(bin)
        .args(["record", "--source", &s.source, "--out"])
        .arg(&again)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let back = Dataset::open(&again).unwrap();
    for i in 0..3 {
        let a = ds.read_frame("scene_1", i).unwrap();
        let b = back.read_frame("scene_1", i).unwrap();
        assert_eq!(a.depth_mm, b.depth_mm);
        assert_eq!(a.annotation.timestamp_s, b.annotation.timestamp_s);
        assert!(
            b.annotation.detections.is_empty(),
            "TUM carries no detections"
        );
    }

    // A bad spec fails with the accepted forms.
    let out = Command::new(bin)
        .args(["record", "--source", "kinect:0", "--out"])
        .arg(root.join("x"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown kind `kinect`") && err.contains("tum:DIR"),
        "{err}"
    );
    std::fs::remove_dir_all(&root).ok();
}
