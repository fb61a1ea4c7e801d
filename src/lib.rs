//! # icaps: category-level 6D pose, size and shape tracking from depth
//!
//! A Rust rebuild of iCaps (Deng et al., "iCaps: Iterative Category-level Object Pose and Shape
//! Estimation") for robot onboard computers: depth only, no GPU, fixed memory, a hard per-frame
//! time budget.
//!
//! The crate is in layers, each using only itself and the ones below (`docs/ARCHITECTURE.md`;
//! the `layers` test below checks it):
//!
//! - **core**: [`geometry`] (intrinsics, projection, poses, SO(3), the rotation grid),
//!   [`frame`] (the preallocated [`frame::DepthFrame`] and its detections), [`report`] (what
//!   the tracker says each frame: [`report::PoseReport`], [`report::TrackState`],
//!   [`report::StageTimings`], [`report::FrameProcessor`]), [`mesh`] (meshes, their I/O, the
//!   depth rasteriser), [`category`], [`rng`], [`npy`], [`settings`] (TOML checks), [`ros2`]
//!   (ROS 2 messages as CDR bytes: what bags hold and ROS 2 topics carry).
//! - **track**: [`filter`] (the Rao-Blackwellised particle filter, paper §III-B), [`codebook`],
//!   [`nn`] (tract models checked against their manifests), [`shape`] (LatentNet points, SDF
//!   refinement, surfaces; paper §III-C) and [`tracker`]: one object's tracker, the frame
//!   processor every command runs ([`tracker::processor::StreamTracker`]) and the kit that
//!   assembles trackers ([`tracker::kit`]).
//! - **io**: [`source`] (depth sources: cameras, recordings, ROS 2 bags, dataset replay),
//!   [`pipeline`] (capture thread → lock-free exchange → tracker thread, telemetry),
//!   [`sink`] (where poses go), [`dataset`] (our NOCS-layout sequences and the prediction
//!   file), [`detect`] (the tabletop detector and its labelling by shape, detections from a
//!   file, UDP or a ROS 2 detector), [`viz`] (pictures), [`config`] (`firmware_config/`).
//! - **world** (feature `world`, on by default; a robot's build leaves it out): the synthetic
//!   world (procedural shapes, sensor noise, scenes, simulated detector, suites) and [`eval`]
//!   (the paper's yardstick: 5°5cm, IoU25, rotation and translation error, Chamfer).
//! - **cli**: [`app`] (the commands), `datagen` (training data), [`error`].
//!
//! Conventions used everywhere: camera frame OpenCV (x right, y down, z forward); depth files
//! u16 millimetres with 0 = no data, f32 metres in memory; object frame NOCS canonical (box
//! centred, y up, box diagonal 1); a pose is `camera_from_object` with the size `s` (box diagonal
//! in metres) kept apart: `p_camera = R · (s · p_object) + t`.

pub mod app;
pub mod category;
pub mod codebook;
pub mod config;
#[cfg(feature = "world")]
pub mod datagen;
pub mod dataset;
pub mod detect;
pub mod error;
#[cfg(feature = "world")]
pub mod eval;
pub mod filter;
pub mod frame;
pub mod fuzz;
pub mod geometry;
pub mod mesh;
pub mod nn;
pub mod npy;
pub mod pipeline;
pub mod report;
pub mod rng;
pub mod ros2;
pub mod settings;
pub mod shape;
pub mod sink;
pub mod source;
pub mod tracker;
pub mod viz;
#[cfg(feature = "world")]
pub mod world;

pub use category::Category;
pub use error::{Error, Result};

/// The layers of `docs/ARCHITECTURE.md`, checked on the source: every module uses only modules
/// of its own layer or below, and no two modules use each other, directly or round a longer
/// loop. Test code (from a file's first `#[cfg(test)]` on) is not counted.
#[cfg(test)]
mod layers {
    use std::collections::{BTreeMap, BTreeSet};
    use std::path::Path;

    /// Bottom up.
    const LAYERS: [(&str, &[&str]); 5] = [
        (
            "core",
            &[
                "category", "geometry", "frame", "report", "mesh", "rng", "npy", "settings", "ros2",
            ],
        ),
        ("track", &["filter", "codebook", "nn", "shape", "tracker"]),
        (
            "io",
            &[
                "dataset", "source", "pipeline", "sink", "detect", "viz", "config",
            ],
        ),
        ("world", &["world", "eval"]),
        ("cli", &["app", "datagen", "error", "fuzz"]),
    ];

    /// Uses of a higher layer that only the default (`world`) build compiles, each behind
    /// `#[cfg(feature = "world")]`: the kit takes the canonical instance from the generator,
    /// and the live synthetic world is a source.
    const GATED: [(&str, &str); 2] = [
        ("tracker/kit.rs", "world"),
        ("source/synthetic.rs", "world"),
    ];

    /// Files that are test code as a whole (declared under `#[cfg(test)]`).
    const TEST_ONLY: [&str; 1] = ["source/test_data.rs"];

    fn layer_of(module: &str) -> usize {
        LAYERS
            .iter()
            .position(|(_, ms)| ms.contains(&module))
            .unwrap_or_else(|| panic!("module {module} is in no layer of docs/ARCHITECTURE.md"))
    }

    /// `(from, to) -> files` over every `.rs` file under `src/`.
    fn uses() -> BTreeMap<(String, String), BTreeSet<String>> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let modules: BTreeSet<String> = LAYERS
            .iter()
            .flat_map(|(_, ms)| ms.iter().map(|m| m.to_string()))
            .collect();
        let mut edges: BTreeMap<(String, String), BTreeSet<String>> = BTreeMap::new();
        let mut stack = vec![root.clone()];
        while let Some(dir) = stack.pop() {
            for entry in std::fs::read_dir(&dir).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    stack.push(path);
                    continue;
                }
                let rel = path
                    .strip_prefix(&root)
                    .unwrap()
                    .to_string_lossy()
                    .to_string();
                let top = rel.split(['/', '.']).next().unwrap().to_string();
                if top == "lib"
                    || top == "main"
                    || TEST_ONLY.contains(&rel.as_str())
                    || path.extension().is_none_or(|e| e != "rs")
                {
                    continue;
                }
                let text = std::fs::read_to_string(&path).unwrap();
                let code = text.split("#[cfg(test)]").next().unwrap();
                for line in code.lines().filter(|l| !l.trim_start().starts_with("//")) {
                    let mut rest = line;
                    while let Some(i) = rest.find("crate::") {
                        rest = &rest[i + 7..];
                        let name: String = rest
                            .chars()
                            .take_while(|c| c.is_alphanumeric() || *c == '_')
                            .collect();
                        let target = match name.as_str() {
                            "Error" | "Result" => "error".to_string(),
                            "Category" => "category".to_string(),
                            other => other.to_string(),
                        };
                        if target != top && modules.contains(&target) {
                            edges
                                .entry((top.clone(), target))
                                .or_default()
                                .insert(rel.clone());
                        }
                    }
                    // `use crate::{a, b}` lists.
                    if let Some(list) = line.trim().strip_prefix("use crate::{") {
                        for name in list
                            .split([',', '}', ':', ' '])
                            .filter(|n| modules.contains(*n))
                        {
                            if name != top {
                                edges
                                    .entry((top.clone(), name.to_string()))
                                    .or_default()
                                    .insert(rel.clone());
                            }
                        }
                    }
                }
            }
        }
        edges
    }

    #[test]
    fn every_module_uses_only_its_layer_and_those_below() {
        let mut wrong = Vec::new();
        for ((from, to), files) in uses() {
            if layer_of(&to) <= layer_of(&from) {
                continue;
            }
            let gated = |f: &String| GATED.iter().any(|(file, m)| f == file && *m == to);
            let ungated: Vec<&String> = files.iter().filter(|f| !gated(f)).collect();
            if !ungated.is_empty() {
                wrong.push(format!(
                    "{from} ({}) uses {to} ({}): {ungated:?}",
                    LAYERS[layer_of(&from)].0,
                    LAYERS[layer_of(&to)].0
                ));
            }
        }
        assert!(wrong.is_empty(), "{wrong:#?}");
    }

    #[test]
    fn every_module_is_in_a_layer() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        for entry in std::fs::read_dir(&root).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_stem().unwrap().to_string_lossy().to_string();
            let module = path.is_dir() || path.extension().is_some_and(|e| e == "rs");
            if module && name != "lib" && name != "main" {
                layer_of(&name);
            }
        }
    }

    #[test]
    fn no_two_modules_use_each_other_round_any_loop() {
        let edges = uses();
        let mut next: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
        for (from, to) in edges.keys() {
            next.entry(from.as_str()).or_default().push(to.as_str());
        }
        // Depth-first search for a back edge; reports the loop it closes.
        fn visit<'a>(
            m: &'a str,
            next: &BTreeMap<&'a str, Vec<&'a str>>,
            path: &mut Vec<&'a str>,
            done: &mut BTreeSet<&'a str>,
        ) -> Option<Vec<&'a str>> {
            if let Some(i) = path.iter().position(|p| *p == m) {
                let mut cycle = path[i..].to_vec();
                cycle.push(m);
                return Some(cycle);
            }
            if !done.insert(m) {
                return None;
            }
            path.push(m);
            for &n in next.get(m).map_or(&[][..], Vec::as_slice) {
                if let Some(c) = visit(n, next, path, done) {
                    return Some(c);
                }
            }
            path.pop();
            None
        }
        let mut done = BTreeSet::new();
        for &m in next.keys() {
            let cycle = visit(m, &next, &mut Vec::new(), &mut done);
            assert!(cycle.is_none(), "module loop {:?}", cycle.unwrap());
        }
    }
}
