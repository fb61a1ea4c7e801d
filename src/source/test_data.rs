//! Small datasets for the source and pipeline tests: one scene with one mug, written with the
//! crate's own generator and writer into a temporary folder.

use crate::Category;
use crate::dataset::DatasetWriter;
use crate::geometry::Intrinsics;
use crate::mesh::PlyFormat;
use crate::world::detector::DetectorFaults;
use crate::world::noise::NoiseModel;
use crate::world::scene::{SceneSpec, SweepSpec};
use crate::world::shapes::{self, Split};
use crate::world::suite;
use std::path::PathBuf;

/// Image size of the test scenes (the NOCS camera at half resolution).
pub(crate) const WIDTH: u32 = 320;
pub(crate) const HEIGHT: u32 = 240;

/// The camera of the test scenes.
pub(crate) fn intrinsics() -> Intrinsics {
    Intrinsics::NOCS_REAL.crop(0.0, 0.0, 2.0, WIDTH, HEIGHT)
}

/// The spec of the test scene: one mug, no clutter, realistic noise and detector faults.
pub(crate) fn scene_spec(frames: u32) -> SceneSpec {
    SceneSpec {
        targets: vec![shapes::instance(Category::Mug, Split::Test, 0)],
        distractors: Vec::new(),
        frames,
        rate_hz: 30.0,
        intrinsics: intrinsics(),
        noise: NoiseModel::structured_light(),
        faults: DetectorFaults::default(),
        sweep: SweepSpec::default(),
        motions: Vec::new(),
        seed: 11,
    }
}

/// A fresh temporary folder for `tag` (removed first if a previous run left it).
pub(crate) fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("icaps-source-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Write a dataset with one scene `scene_1` of `frames` frames; returns its root.
pub(crate) fn dataset(tag: &str, frames: u32) -> PathBuf {
    let root = temp_dir(tag);
    let spec = scene_spec(frames);
    let mut info = suite::SuiteSpec::named("smoke").unwrap().dataset_info();
    info.intrinsics = spec.intrinsics;
    info.rate_hz = spec.rate_hz;
    let target = spec.targets[0].clone();
    info.models = vec![suite::model_info(&target, "test")];
    let mut writer = DatasetWriter::create(&root, info).unwrap();
    writer
        .write_model(&target.name, |w| {
            target.mesh.write_ply_to(w, PlyFormat::BinaryLittleEndian)
        })
        .unwrap();
    let scene = suite::render_scene("scene_1", spec, |frame| -> crate::Result<()> {
        writer.write_frame("scene_1", frame)?;
        Ok(())
    })
    .unwrap();
    writer.finish_scene(scene).unwrap();
    writer.finish().unwrap();
    root
}
