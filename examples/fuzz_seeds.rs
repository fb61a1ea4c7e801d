//! Write the seed corpus of every fuzz target into `fuzz/corpus/<target>/` (or the folder given):
//! valid inputs made by the project's own writers, and the dataset target's from a generated
//! two-frame smoke dataset.
//!
//! ```text
//! cargo run --release --example fuzz_seeds [-- OUT]
//! ```

use icaps::fuzz::{PART_SEPARATOR, Target};
use std::path::PathBuf;

fn main() -> icaps::Result<()> {
    let out = std::env::args()
        .nth(1)
        .map_or_else(|| PathBuf::from("fuzz/corpus"), PathBuf::from);
    for target in Target::ALL {
        let seeds = match target {
            Target::DatasetJson => dataset_seeds()?,
            t => icaps::fuzz::seeds(t),
        };
        let dir = out.join(target.name());
        std::fs::create_dir_all(&dir).map_err(|source| icaps::Error::Io {
            path: dir.clone(),
            source,
        })?;
        for (i, seed) in seeds.iter().enumerate() {
            let path = dir.join(format!("seed_{i}"));
            std::fs::write(&path, seed).map_err(|source| icaps::Error::Io { path, source })?;
        }
        let accepted = seeds.iter().filter(|s| icaps::fuzz::run(target, s)).count();
        println!(
            "{:<16} {} seeds, {accepted} accepted by the parser",
            target.name(),
            seeds.len()
        );
    }
    Ok(())
}

/// `dataset.json` (cut to its first scene) and that scene's
/// `annotations.json` of a two-frame smoke dataset, joined by the part separator.
fn dataset_seeds() -> icaps::Result<Vec<Vec<u8>>> {
    let root = std::env::temp_dir().join(format!("icaps-fuzz-seeds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let info = icaps::app::synth::run(
        &icaps::app::synth::SynthOptions {
            suite: "smoke".into(),
            seed: None,
            frames: Some(2),
            show_progress: false,
            meshes: None,
        },
        &root,
    )?;
    let first = &info.scenes[0].name;
    let read =
        |p: PathBuf| std::fs::read(&p).map_err(|source| icaps::Error::Io { path: p, source });
    let mut json: serde_json::Value = serde_json::from_slice(&read(root.join("dataset.json"))?)
        .map_err(|e| icaps::Error::Usage(e.to_string()))?;
    json["scenes"] = serde_json::Value::Array(vec![json["scenes"][0].clone()]);
    json["scenes"][0]["name"] = "scene_1".into();
    let mut seed =
        serde_json::to_vec_pretty(&json).map_err(|e| icaps::Error::Usage(e.to_string()))?;
    seed.push(PART_SEPARATOR);
    seed.extend(read(root.join(first).join("annotations.json"))?);
    let _ = std::fs::remove_dir_all(&root);
    Ok(vec![seed])
}
