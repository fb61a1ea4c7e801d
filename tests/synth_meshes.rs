//! `icaps synth --meshes`: a suite from a folder of the user's meshes, tracked and scored. The
//! fixtures (`tests/fixtures/meshes`, written by `scripts/make_meshes.py` with numpy alone, not by
//! the procedural generators) are six everyday objects in OBJ, binary and ASCII STL: a flat tuna
//! can, a pump bottle, a deep thick-walled bowl, a mug with a large handle, a compact camera and a
//! laptop opened to 110°.

use icaps::Category;
use icaps::app::{eval, synth, track};
use icaps::dataset::Dataset;
use icaps::mesh::UpAxis;
use icaps::world::user_meshes::{self, UserMeshError};
use std::path::{Path, PathBuf};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/meshes")
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("icaps-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn the_fixture_folder_loads_one_instance_per_category_at_its_own_size() {
    let shapes = user_meshes::load(&fixtures(), 1.0, UpAxis::PosY).expect("fixtures");
    let names: Vec<&str> = shapes.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "bottle_soap_pump",
            "bowl_deep_thick",
            "camera_compact",
            "can_tuna",
            "laptop_open_110",
            "mug_big_handle"
        ]
    );
    for s in &shapes {
        assert_eq!(s.name.split('_').next(), Some(s.category.name()));
        // Normalised: the tight box centred and of diagonal 1; the size is the file's diagonal.
        let (lo, hi) = s.mesh.bounds().unwrap();
        assert!(
            (hi - lo).norm() > 0.999 && (hi - lo).norm() < 1.001,
            "{}",
            s.name
        );
        assert!((lo.coords + hi.coords).norm() < 1e-5, "{}", s.name);
        assert!((s.extents() - (hi - lo)).norm() < 1e-5);
        // Every fixture part is closed: the signed distance is defined and negative inside.
        assert!(
            s.sdf(&nalgebra::Point3::new(0.0, 2.0, 0.0)) > 0.5,
            "{}",
            s.name
        );
    }
    let can = &shapes[3];
    // The tuna can: 8.6 cm across, 3.5 cm tall (scripts/make_meshes.py).
    assert!((can.size_m - (0.086f32.powi(2) * 2.0 + 0.035f32.powi(2)).sqrt()).abs() < 1e-3);
    let e = can.extents();
    assert!(e.x / e.y > 2.4, "a flat can: {e:?}");
    // The bottle in millimetres and z up (as CAD tools write it), read as such, is the same.
    let dir = temp_dir("meshes-mm");
    std::fs::create_dir_all(dir.join("can")).unwrap();
    let mm: String = std::fs::read_to_string(fixtures().join("bottle/soap_pump.obj"))
        .unwrap()
        .lines()
        .map(|l| match l.strip_prefix("v ") {
            Some(v) => {
                let c: Vec<f32> = v.split(' ').map(|x| x.parse().unwrap()).collect();
                format!("v {} {} {}\n", c[0] * 1e3, -c[2] * 1e3, c[1] * 1e3)
            }
            None => format!("{l}\n"),
        })
        .collect();
    std::fs::create_dir_all(dir.join("bottle")).unwrap();
    std::fs::write(dir.join("bottle/pump_mm.obj"), mm).unwrap();
    std::fs::remove_dir(dir.join("can")).unwrap();
    let in_mm = user_meshes::load(&dir, 1e-3, UpAxis::PosZ).expect("millimetres, z up");
    assert!((in_mm[0].size_m - shapes[0].size_m).abs() < 1e-4);
    assert!((in_mm[0].extents().y - shapes[0].extents().y).abs() < 1e-4);
    // Read as metres, the bottle is 221 m tall: refused, and the message says why.
    let err = user_meshes::load(&dir, 1.0, UpAxis::PosY)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("pump_mm.obj") && err.contains("units"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_wrong_folder_is_refused_with_the_path_named() {
    let dir = temp_dir("meshes-bad");
    let copy = |to: &str| {
        std::fs::create_dir_all(dir.join(to).parent().unwrap()).unwrap();
        std::fs::copy(fixtures().join("mug/big_handle.obj"), dir.join(to)).unwrap();
    };
    // A typo in a category folder.
    copy("mugs/a.obj");
    let err = user_meshes::load(&dir, 1.0, UpAxis::PosY).unwrap_err();
    assert!(matches!(err, UserMeshError::UnknownCategory { ref name, .. } if name == "mugs"));
    std::fs::remove_dir_all(&dir).unwrap();
    // A mesh beside the category folders.
    copy("mug/a.obj");
    copy("b.obj");
    assert!(matches!(
        user_meshes::load(&dir, 1.0, UpAxis::PosY).unwrap_err(),
        UserMeshError::Loose(p) if p.ends_with("b.obj")
    ));
    std::fs::remove_file(dir.join("b.obj")).unwrap();
    // An empty category folder, a non-mesh file (ignored), two files of one name.
    std::fs::create_dir_all(dir.join("can")).unwrap();
    std::fs::write(dir.join("mug/notes.txt"), "not a mesh").unwrap();
    assert!(matches!(
        user_meshes::load(&dir, 1.0, UpAxis::PosY).unwrap_err(),
        UserMeshError::Empty(p) if p.ends_with("can")
    ));
    std::fs::remove_dir(dir.join("can")).unwrap();
    assert_eq!(user_meshes::load(&dir, 1.0, UpAxis::PosY).unwrap().len(), 1);
    std::fs::copy(fixtures().join("camera/compact.stl"), dir.join("mug/a.stl")).unwrap();
    assert!(matches!(
        user_meshes::load(&dir, 1.0, UpAxis::PosY).unwrap_err(),
        UserMeshError::Duplicate(_)
    ));
    // A truncated file, an unusable unit, a missing folder.
    std::fs::write(
        dir.join("mug/a.stl"),
        b"solid x\nfacet normal 0 0 1\n outer loop\n",
    )
    .unwrap();
    let err = user_meshes::load(&dir, 1.0, UpAxis::PosY)
        .unwrap_err()
        .to_string();
    assert!(err.contains("a.stl"), "{err}");
    std::fs::remove_file(dir.join("mug/a.stl")).unwrap();
    assert!(matches!(
        user_meshes::load(&dir, 0.0, UpAxis::PosY).unwrap_err(),
        UserMeshError::Unit { .. }
    ));
    assert!(matches!(
        user_meshes::load(&dir.join("absent"), 1.0, UpAxis::PosY).unwrap_err(),
        UserMeshError::Io { .. }
    ));
    std::fs::remove_dir_all(&dir).ok();
}

/// The smoke suite's scenes with the fixtures as targets, tracked from each first detection.
/// Measured with the shipped models on these 20 frames: IoU25 100 % for five categories, the mug
/// 96.7 % (30 frames, `icaps synth --suite smoke --meshes tests/fixtures/meshes`, `icaps track`,
/// `icaps eval`); a tracker that loses the object, or a suite whose annotations do not describe
/// the user's mesh (wrong size, centre or frame), scores far below the bounds.
#[test]
fn a_suite_of_the_users_meshes_is_tracked() {
    let dir = temp_dir("meshes-track");
    let data = dir.join("data");
    let opts = synth::SynthOptions {
        suite: "smoke".into(),
        seed: None,
        frames: Some(20),
        show_progress: false,
        meshes: Some(synth::MeshFolder {
            dir: fixtures(),
            unit_m: 1.0,
            up: UpAxis::PosY,
        }),
    };
    let info = synth::run(&opts, &data).expect("synth --meshes");
    let reader = Dataset::open(&data).expect("read back");
    assert_eq!(info.models.len(), 6);
    for m in &info.models {
        assert!(data.join(&m.mesh).is_file(), "{}", m.mesh);
    }
    // One target per scene, every category once, each the user's mesh.
    let mut seen: Vec<Category> = Vec::new();
    for scene in &reader.info().scenes {
        assert_eq!(scene.objects.len(), 1);
        let o = &scene.objects[0];
        assert!(
            info.models
                .iter()
                .any(|m| m.name == o.model && m.category == o.category)
        );
        seen.push(o.category);
    }
    seen.sort_by_key(|c| c.index());
    assert_eq!(seen, Category::ALL);
    // --meshes and the recovery suite's own cans do not mix.
    let recovery = synth::SynthOptions {
        suite: "recovery".into(),
        ..opts.clone()
    };
    assert!(synth::run(&recovery, &dir.join("recovery")).is_err());

    let mut t = track::TrackOptions::new();
    t.cache = dir.join("cache");
    t.show_progress = false;
    let pred = dir.join("pred.jsonl");
    track::run(&data, &pred, &t).expect("track");
    let report = eval::evaluate_files(&data, &pred).expect("eval");
    let mut failures = Vec::new();
    for c in &report.categories {
        let s = &c.summary;
        eprintln!(
            "{}: IoU25 {:.1} %, 5°5cm {:.1} %",
            c.category, s.pct_iou25_legacy, s.pct_5deg_5cm
        );
        if s.pct_iou25_legacy < 75.0 {
            failures.push(format!("{}: IoU25 {:.1} %", c.category, s.pct_iou25_legacy));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
    assert!(report.overall.pct_iou25_legacy >= 90.0);
    std::fs::remove_dir_all(&dir).ok();
}
