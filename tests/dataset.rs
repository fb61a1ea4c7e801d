//! Datasets on disk: a tiny dataset written and read back bit for bit, each kind of damage
//! reported with the file it concerns, and a converted NOCS-REAL275 tree read as a dataset.

use icaps::Category;
use icaps::dataset::annotation::{
    FORMAT_VERSION, MASK_BACKGROUND, SceneObject, VISIBLE_FRACTION_UNKNOWN,
};
use icaps::dataset::{
    Dataset, DatasetInfo, DatasetWriter, FrameAnnotation, FrameData, ModelInfo, ObjectAnnotation,
    SceneInfo,
};
use icaps::frame::FrameDetection;
use icaps::geometry::{Intrinsics, ObjectPose};
use image::{ImageBuffer, Luma};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// A fresh, unique folder under the system temp dir.
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("icaps-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

const K: Intrinsics = Intrinsics {
    fx: 30.0,
    fy: 31.0,
    cx: 15.5,
    cy: 11.5,
    width: 32,
    height: 24,
};

/// Quaternions with exactly unit norm in f32, so the JSON round trip (which renormalises) is
/// bit-exact.
fn rotation(i: u32) -> UnitQuaternion<f32> {
    let q = match i % 3 {
        0 => Quaternion::new(1.0, 0.0, 0.0, 0.0),
        1 => Quaternion::new(0.0, 1.0, 0.0, 0.0),
        _ => Quaternion::new(0.5, 0.5, 0.5, 0.5),
    };
    UnitQuaternion::new_unchecked(q)
}

fn info() -> DatasetInfo {
    DatasetInfo {
        format_version: FORMAT_VERSION,
        suite: "tiny".into(),
        seed: 7,
        rate_hz: 30.0,
        intrinsics: K,
        scenes: vec![],
        models: vec![
            ModelInfo {
                name: "mug_a".into(),
                category: Category::Mug,
                split: "test".into(),
                size_m: 0.15,
                canonical_extents: [0.6, 0.5, 0.62],
                mesh: DatasetWriter::model_mesh_path("mug_a"),
            },
            ModelInfo {
                name: "can_b".into(),
                category: Category::Can,
                split: "test".into(),
                size_m: 0.2,
                canonical_extents: [0.4, 0.8, 0.4],
                mesh: DatasetWriter::model_mesh_path("can_b"),
            },
        ],
    }
}

fn scene_objects() -> Vec<SceneObject> {
    vec![
        SceneObject {
            instance_id: 1,
            category: Category::Mug,
            model: "mug_a".into(),
            target: true,
        },
        SceneObject {
            instance_id: 2,
            category: Category::Can,
            model: "can_b".into(),
            target: false,
        },
    ]
}

/// A synthetic frame: every depth value from 0 to 65535 shows up somewhere across frames, masks
/// with both objects and background.
fn frame(scene: u32, f: u32) -> FrameData {
    let n = K.pixel_count();
    let depth_mm: Vec<u16> = (0..n as u32)
        .map(|i| match i % 7 {
            0 => 0,
            1 => u16::MAX,
            _ => ((i * 2654 + f * 977 + scene * 31) % 65536) as u16,
        })
        .collect();
    let instance_mask: Vec<u8> = (0..n)
        .map(|i| match (i % 32, i / 32) {
            (u, _) if u < 8 => MASK_BACKGROUND,
            (u, v) if u < 20 && v > 3 => 1,
            _ => 2,
        })
        .collect();
    let detection_mask: Vec<u8> = instance_mask
        .iter()
        .enumerate()
        .map(|(i, &m)| if i % 5 == 0 { MASK_BACKGROUND } else { m })
        .collect();
    let objects = (1..=2u8)
        .map(|id| ObjectAnnotation {
            instance_id: id,
            category: if id == 1 {
                Category::Mug
            } else {
                Category::Can
            },
            model: if id == 1 { "mug_a" } else { "can_b" }.into(),
            pose: ObjectPose::new(
                rotation(f + u32::from(id)),
                Vector3::new(0.1 * f32::from(id), -0.05, 0.7 + 0.01 * f as f32),
                0.15 + 0.05 * f32::from(id),
            ),
            extents_m: [0.09, 0.075, 0.093],
            visible_px: instance_mask.iter().filter(|&&m| m == id).count() as u32,
            visible_fraction: 0.25 * f32::from(id) + 0.1,
        })
        .collect();
    let detections = vec![FrameDetection {
        mask_id: 1,
        track_hint: Some(1),
        category: Category::Mug,
        box_px: [8.0, 4.0, 20.25, 24.0],
        score: 0.937,
    }];
    FrameData {
        width: K.width,
        height: K.height,
        depth_mm,
        instance_mask,
        detection_mask,
        annotation: FrameAnnotation {
            frame: f,
            timestamp_s: f64::from(f) / 30.0 + f64::from(scene) * 1e-3,
            camera_from_world: ObjectPose::new(rotation(f), Vector3::new(0.0, 0.5, 1.0), 1.0),
            objects,
            detections,
        },
    }
}

/// Write the tiny dataset (2 scenes × 3 frames) to `root`.
fn write_tiny(root: &Path) -> DatasetInfo {
    let mut w = DatasetWriter::create(root, info()).unwrap();
    for m in ["mug_a", "can_b"] {
        let rel = w
            .write_model(m, |out| {
                out.write_all(b"ply\nformat ascii 1.0\nend_header\n")
            })
            .unwrap();
        assert_eq!(rel, format!("models/{m}.ply"));
    }
    for s in 1..=2 {
        let name = format!("scene_{s}");
        for f in 0..3 {
            w.write_frame(&name, &frame(s, f)).unwrap();
        }
        w.finish_scene(SceneInfo {
            name,
            frames: 3,
            objects: scene_objects(),
        })
        .unwrap();
    }
    w.finish().unwrap()
}

#[test]
fn a_written_dataset_reads_back_bit_for_bit() {
    let root = temp_dir("roundtrip");
    let written = write_tiny(&root);
    assert_eq!(written.scenes.len(), 2);
    let ds = Dataset::open(&root).unwrap();
    assert_eq!(ds.info(), &written);
    assert_eq!(ds.intrinsics(), K);
    assert_eq!(
        ds.scenes()
            .iter()
            .map(|s| s.name.as_str())
            .collect::<Vec<_>>(),
        ["scene_1", "scene_2"]
    );
    let mut reused = ds.empty_frame();
    for s in 1..=2 {
        let name = format!("scene_{s}");
        let annotations = ds.annotations(&name).unwrap();
        assert_eq!(annotations.len(), 3);
        for f in 0..3 {
            let want = frame(s, f);
            assert_eq!(annotations[f as usize], want.annotation);
            assert_eq!(ds.read_frame(&name, f).unwrap(), want);
            ds.read_frame_into(&name, f, &mut reused).unwrap();
            assert_eq!(reused, want);
        }
    }
    // The meta file is the NOCS layout.
    let meta = std::fs::read_to_string(root.join("scene_2/0001_meta.txt")).unwrap();
    assert_eq!(meta, "1 6 mug_a\n2 4 can_b\n");
    let missing = ds.read_frame("scene_1", 3).unwrap_err().to_string();
    assert!(missing.contains("scene_1/0003_depth.png"), "{missing}");
    assert!(ds.annotations("scene_9").is_err());
    std::fs::remove_dir_all(&root).unwrap();
}

/// Apply `damage` to a copy of the tiny dataset and return the error of opening it and reading
/// frame 1 of scene 1 (whichever fails first).
fn damaged(name: &str, damage: impl FnOnce(&Path)) -> String {
    let clean = temp_dir(&format!("clean-{name}"));
    write_tiny(&clean);
    let root = temp_dir(&format!("damaged-{name}"));
    copy_dir(&clean, &root);
    damage(&root);
    let result = Dataset::open(&root).and_then(|ds| {
        for f in 0..3 {
            ds.read_frame("scene_1", f)?;
        }
        Ok(())
    });
    std::fs::remove_dir_all(&clean).unwrap();
    std::fs::remove_dir_all(&root).unwrap();
    match result {
        Ok(()) => panic!("{name}: the damage went unnoticed"),
        Err(e) => e.to_string(),
    }
}

fn assert_names(message: &str, parts: &[&str]) {
    for p in parts {
        assert!(message.contains(p), "`{message}` should mention `{p}`");
    }
}

#[test]
fn each_kind_of_damage_names_the_file() {
    let m = damaged("no-depth", |r| {
        std::fs::remove_file(r.join("scene_1/0001_depth.png")).unwrap()
    });
    assert_names(&m, &["scene_1/0001_depth.png", "missing", "depth image"]);

    let m = damaged("truncated-mask", |r| {
        let p = r.join("scene_1/0002_mask.png");
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    });
    assert_names(&m, &["scene_1/0002_mask.png", "corrupt or truncated PNG"]);

    let m = damaged("8-bit-depth", |r| {
        ImageBuffer::<Luma<u8>, _>::from_raw(32, 24, vec![9u8; 32 * 24])
            .unwrap()
            .save(r.join("scene_1/0000_depth.png"))
            .unwrap();
    });
    assert_names(
        &m,
        &[
            "scene_1/0000_depth.png",
            "16-bit grey PNG",
            "found 8-bit grey",
        ],
    );

    let m = damaged("16-bit-mask", |r| {
        ImageBuffer::<Luma<u16>, _>::from_raw(32, 24, vec![9u16; 32 * 24])
            .unwrap()
            .save(r.join("scene_1/0001_det_mask.png"))
            .unwrap();
    });
    assert_names(&m, &["scene_1/0001_det_mask.png", "8-bit grey PNG"]);

    let m = damaged("wrong-size", |r| {
        ImageBuffer::<Luma<u8>, _>::from_raw(16, 12, vec![255u8; 16 * 12])
            .unwrap()
            .save(r.join("scene_1/0001_mask.png"))
            .unwrap();
    });
    assert_names(
        &m,
        &[
            "scene_1/0001_mask.png",
            "image is 16×12",
            "intrinsics say 32×24",
        ],
    );

    let m = damaged("bad-meta", |r| {
        std::fs::write(r.join("scene_1/0000_meta.txt"), "1 6 mug_a\n2 four can_b\n").unwrap()
    });
    assert_names(&m, &["scene_1/0000_meta.txt", "line 2", "class id"]);

    let m = damaged("meta-disagrees", |r| {
        std::fs::write(r.join("scene_1/0001_meta.txt"), "1 6 mug_a\n2 4 mug_a\n").unwrap()
    });
    assert_names(&m, &["scene_1/0001_meta.txt", "line 2", "disagrees"]);

    let m = damaged("bad-json", |r| {
        let p = r.join("dataset.json");
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::write(&p, &text[..text.len() - 20]).unwrap();
    });
    assert_names(&m, &["dataset.json", "bad JSON", "line"]);

    let m = damaged("unknown-field", |r| {
        let p = r.join("scene_2/annotations.json");
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::write(
            &p,
            text.replacen("\"frame\":", "\"frmae\": 0, \"frame\":", 1),
        )
        .unwrap();
    });
    assert_names(
        &m,
        &[
            "scene_2/annotations.json",
            "unknown field `frmae`",
            "line 3",
        ],
    );

    let m = damaged("frame-count", |r| {
        let p = r.join("dataset.json");
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::write(&p, text.replacen("\"frames\": 3", "\"frames\": 4", 1)).unwrap();
    });
    assert_names(
        &m,
        &["scene_1/annotations.json", "frame count mismatch", "says 4"],
    );

    let m = damaged("version", |r| {
        let p = r.join("dataset.json");
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::write(
            &p,
            text.replacen("\"format_version\": 1", "\"format_version\": 2", 1),
        )
        .unwrap();
    });
    assert_names(&m, &["dataset.json", "format_version 2 is not supported"]);

    let m = damaged("intrinsics", |r| {
        let p = r.join("dataset.json");
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::write(&p, text.replacen("\"fx\": 30.0", "\"fx\": -30.0", 1)).unwrap();
    });
    assert_names(&m, &["dataset.json", "focal lengths"]);

    let m = damaged("unfinished", |r| {
        std::fs::remove_file(r.join("dataset.json")).unwrap()
    });
    assert_names(&m, &["dataset.json", "missing", "unfinished"]);

    let m = damaged("no-scene-annotations", |r| {
        std::fs::remove_file(r.join("scene_2/annotations.json")).unwrap()
    });
    assert_names(&m, &["scene_2/annotations.json", "missing"]);

    let m = damaged("no-mesh", |r| {
        std::fs::remove_file(r.join("models/can_b.ply")).unwrap()
    });
    assert_names(&m, &["models/can_b.ply", "missing", "can_b"]);
}

#[test]
fn the_writer_refuses_inconsistent_input() {
    let root = temp_dir("writer-errors");
    let mut w = DatasetWriter::create(&root, info()).unwrap();
    // Out of order.
    let e = w.write_frame("scene_1", &frame(1, 1)).unwrap_err();
    assert_names(
        &e.to_string(),
        &["scene_1/0001_depth.png", "expects frame 0"],
    );
    // Wrong buffer size.
    let mut bad = frame(1, 0);
    bad.depth_mm.pop();
    let e = w.write_frame("scene_1", &bad).unwrap_err().to_string();
    assert_names(&e, &["depth_mm holds 767 pixels"]);
    // Bad scene name.
    assert!(w.write_frame("../x", &frame(1, 0)).is_err());
    w.write_frame("scene_1", &frame(1, 0)).unwrap();
    // Frame count mismatch at the end of the scene.
    let e = w
        .finish_scene(SceneInfo {
            name: "scene_1".into(),
            frames: 2,
            objects: scene_objects(),
        })
        .unwrap_err()
        .to_string();
    assert_names(&e, &["scene_1/annotations.json", "frame count mismatch"]);
    // A scene with frames left open blocks `finish`.
    w.write_frame("scene_2", &frame(2, 0)).unwrap();
    let e = w.finish().unwrap_err().to_string();
    assert_names(&e, &["scene_2", "finish_scene was never called"]);
    assert!(!root.join("dataset.json").exists());
    // An object the scene does not have.
    let mut w = DatasetWriter::create(temp_dir("writer-errors-2"), info()).unwrap();
    w.write_frame("scene_1", &frame(1, 0)).unwrap();
    let e = w
        .finish_scene(SceneInfo {
            name: "scene_1".into(),
            frames: 1,
            objects: scene_objects()[..1].to_vec(),
        })
        .unwrap_err()
        .to_string();
    assert_names(
        &e,
        &[
            "annotations.json",
            "instance 2 is not an object of the scene",
        ],
    );
    // Never over a finished dataset.
    let done = temp_dir("writer-errors-3");
    write_tiny(&done);
    let e = DatasetWriter::create(&done, info())
        .unwrap_err()
        .to_string();
    assert_names(&e, &["dataset.json", "already there"]);
    for d in [root, temp_dir("writer-errors-2"), done] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

/// CPU seconds of this thread (user + system), from `/proc/thread-self/stat` (Linux).
fn thread_cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap();
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    (f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap()) / 100.0
}

/// Time to write one 640×480 frame (three PNGs and the meta file) of a table-top-like scene.
/// Run with `cargo test --release --test dataset -- --ignored --nocapture`.
#[test]
#[ignore]
fn time_writing_a_vga_frame() {
    let k = Intrinsics::NOCS_REAL;
    let root = temp_dir("png-timing");
    let mut i = info();
    i.intrinsics = k;
    let mut w = DatasetWriter::create(&root, i).unwrap();
    let n = k.pixel_count();
    let mut f = frame(1, 0);
    f.width = k.width;
    f.height = k.height;
    // A slanted table with noise-like jitter in mm, two objects in front, holes.
    f.depth_mm = (0..n)
        .map(|p| {
            let (u, v) = (p % 640, p / 640);
            let base = 700 + v as u32 / 2;
            let jitter = (p as u32).wrapping_mul(2_654_435_761) >> 29;
            let near = if (200..300).contains(&u) && (150..330).contains(&v) {
                150
            } else {
                0
            };
            if jitter == 0 && u % 3 == 0 {
                0
            } else {
                (base - near + jitter) as u16
            }
        })
        .collect();
    f.instance_mask = (0..n)
        .map(|p| {
            let (u, v) = (p % 640, p / 640);
            if (200..300).contains(&u) && (150..330).contains(&v) {
                1
            } else {
                MASK_BACKGROUND
            }
        })
        .collect();
    f.detection_mask = f.instance_mask.clone();
    let frames = 60;
    let t0 = thread_cpu_s();
    let wall = std::time::Instant::now();
    for index in 0..frames {
        f.annotation.frame = index;
        w.write_frame("scene_1", &f).unwrap();
    }
    let cpu_ms = (thread_cpu_s() - t0) * 1e3 / f64::from(frames);
    let wall_ms = wall.elapsed().as_secs_f64() * 1e3 / f64::from(frames);
    let bytes: u64 = ["depth", "mask", "det_mask"]
        .iter()
        .map(|kind| {
            std::fs::metadata(root.join(format!("scene_1/0000_{kind}.png")))
                .unwrap()
                .len()
        })
        .sum();
    println!("write_frame 640x480: {cpu_ms:.2} ms CPU, {wall_ms:.2} ms wall, {bytes} bytes of PNG");
    std::fs::remove_dir_all(&root).unwrap();
    assert!(cpu_ms < 15.0, "{cpu_ms} ms");
}

/// The conversion of a NOCS-REAL275 tree by `scripts/nocs_to_icaps.py` (its test builds the
/// tree to NOCS's published layout and keeps this fixture byte for byte) opens as one of our
/// datasets: the ground truth in NOCS's order, the unknown visible fraction, the gap that a
/// missing NOCS frame leaves in the time stamps, the Mask R-CNN detections and their masks.
#[test]
fn a_converted_real275_tree_is_one_of_our_datasets() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/nocs_converted");
    let ds = Dataset::open(&root).unwrap();
    assert_eq!(ds.info().suite, "nocs-real275");
    assert_eq!(ds.intrinsics(), Intrinsics::NOCS_REAL);
    let scene = &ds.scenes()[0];
    assert_eq!((scene.name.as_str(), scene.frames), ("scene_1", 3));
    assert_eq!(scene.target_ids(), [1, 3, 5]);
    assert!(ds.info().models.iter().all(|m| m.mesh.ends_with(".obj")));

    let f0 = ds.read_frame("scene_1", 0).unwrap();
    let ids: Vec<_> = f0
        .annotation
        .objects
        .iter()
        .map(|o| o.instance_id)
        .collect();
    assert_eq!(ids, [1, 3, 5]);
    let bottle = &f0.annotation.objects[0];
    assert_eq!(bottle.category, Category::Bottle);
    assert!((bottle.pose.size_m - 0.21).abs() < 1e-6);
    let diagonal = bottle.extents_m.iter().map(|e| e * e).sum::<f32>().sqrt();
    assert!((diagonal - bottle.pose.size_m).abs() < 1e-6);
    assert_eq!(bottle.visible_px, 100 * 70);
    assert_eq!(bottle.visible_fraction, VISIBLE_FRACTION_UNKNOWN);
    assert_eq!(
        f0.instance_mask.iter().filter(|&&m| m == 1).count(),
        100 * 70
    );
    let tracks: Vec<_> = f0
        .annotation
        .detections
        .iter()
        .map(|d| d.track_hint)
        .collect();
    assert_eq!(tracks, [Some(3), Some(1)]);
    assert_eq!(
        f0.detection_mask.iter().filter(|&&m| m == 1).count(),
        100 * 120
    );
    assert!(f0.depth_mm.iter().all(|&d| d == 800 || d == 900));

    let f2 = ds.read_frame("scene_1", 2).unwrap();
    assert!((f2.annotation.timestamp_s - 3.0 / 30.0).abs() < 1e-9);
    assert!(f2.annotation.objects.is_empty());
    assert!(f2.annotation.detections.is_empty());
}
