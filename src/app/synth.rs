//! `icaps synth`: write a named benchmark suite to disk.

use crate::Error;
use crate::app::progress;
use crate::dataset::DatasetWriter;
use crate::dataset::annotation::{DatasetInfo, ModelInfo};
use crate::mesh::PlyFormat;
use crate::world::shapes::Shape;
use crate::world::suite::{self, SUITE_NAMES, SuiteSpec};
use crate::world::user_meshes;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Mutex;

/// Options of `icaps synth`.
#[derive(Debug, Clone)]
pub struct SynthOptions {
    pub suite: String,
    /// Overrides the suite's default seed.
    pub seed: Option<u64>,
    /// Overrides the suite's frames per scene (for quick looks).
    pub frames: Option<u32>,
    pub show_progress: bool,
    /// The targets from a folder of the user's meshes instead of the generated test instances.
    pub meshes: Option<MeshFolder>,
}

/// A folder of a user's meshes, `DIR/<category>/<name>.{obj,stl,ply}`
/// ([`crate::world::user_meshes`]).
#[derive(Debug, Clone)]
pub struct MeshFolder {
    pub dir: std::path::PathBuf,
    /// Metres per mesh unit (1 for metres, 0.001 for millimetres).
    pub unit_m: f32,
    /// The meshes' up axis.
    pub up: crate::mesh::UpAxis,
}

/// Write the suite into `out`; returns the dataset record that was written.
///
/// Scenes are rendered in parallel (rayon); each scene's frames are written as they come.
///
/// # Errors
/// An unknown suite name, or any file that cannot be written (the error names it).
pub fn run(opts: &SynthOptions, out: &Path) -> crate::Result<DatasetInfo> {
    let mut spec = SuiteSpec::named(&opts.suite).ok_or_else(|| {
        Error::Usage(format!(
            "unknown suite `{}` (known: {})",
            opts.suite,
            SUITE_NAMES.join(", ")
        ))
    })?;
    if let Some(seed) = opts.seed {
        spec.seed = seed;
    }
    if let Some(frames) = opts.frames {
        spec.frames_per_scene = frames.max(1);
    }
    if let Some(folder) = &opts.meshes {
        if spec.name == "recovery" {
            return Err(Error::Usage(
                "--meshes builds the smoke or synth275 suites; the recovery suite is its own cans"
                    .into(),
            ));
        }
        spec.user_targets = user_meshes::load(&folder.dir, folder.unit_m, folder.up)
            .map_err(crate::world::WorldError::from)?;
    }
    let scenes = spec.scene_specs();
    let mut info = spec.dataset_info();

    // Every target model once (distractors are unannotated clutter).
    let mut models: BTreeMap<String, (ModelInfo, &Shape)> = BTreeMap::new();
    for s in &scenes {
        for t in &s.targets {
            models
                .entry(t.name.clone())
                .or_insert_with(|| (suite::model_info(t, "test"), t));
        }
    }
    info.models = models.values().map(|(m, _)| m.clone()).collect();
    let mut writer = DatasetWriter::create(out, info)?;
    for (m, shape) in models.values() {
        writer.write_model(&m.name, |w| {
            shape.mesh.write_ply_to(w, PlyFormat::BinaryLittleEndian)
        })?;
    }
    let writer = Mutex::new(writer);

    let bar = progress::bar(spec.total_frames(), "frames");
    if !opts.show_progress {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let results: Vec<crate::Result<_>> = scenes
        .into_par_iter()
        .enumerate()
        .map(|(j, scene)| {
            let name = format!("scene_{}", j + 1);
            let record = suite::render_scene(&name, scene, |frame| -> crate::Result<()> {
                lock(&writer)?.write_frame(&name, frame)?;
                bar.inc(1);
                Ok(())
            })?;
            Ok(record)
        })
        .collect();
    bar.finish_and_clear();
    let mut writer = writer
        .into_inner()
        .map_err(|_| Error::Usage("a scene thread panicked".into()))?;
    for r in results {
        writer.finish_scene(r?)?;
    }
    Ok(writer.finish()?)
}

fn lock(w: &Mutex<DatasetWriter>) -> crate::Result<std::sync::MutexGuard<'_, DatasetWriter>> {
    w.lock()
        .map_err(|_| Error::Usage("a scene thread panicked".into()))
}
