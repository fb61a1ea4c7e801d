//! Named benchmark suites: deterministic datasets written to disk by `icaps synth`.
//!
//! - `smoke`: one short sequence per category (6 scenes × 1 target × 30 frames), for tests and CI.
//! - `synth275`: shaped like the REAL275 tracking split the paper uses: the 6 categories × 3
//!   unseen test instances, 12 scenes of 300 frames with 3 targets each (36 sequences; every
//!   test instance is tracked in two scenes), with distractors, occlusion and sensor noise.
//!
//! Everything follows from the suite's seed: the same name and seed write the same bytes.

use crate::Category;
use crate::dataset::annotation::{DatasetInfo, FORMAT_VERSION, FrameData, ModelInfo, SceneInfo};
use crate::geometry::Intrinsics;
use crate::rng::Rng;
use crate::world::detector::DetectorFaults;
use crate::world::noise::NoiseModel;
use crate::world::scene::{SceneGenerator, SceneSpec, SweepSpec, TargetMotion};
use crate::world::shapes::{self, Shape, Split};

/// A suite's recipe.
#[derive(Debug, Clone, PartialEq)]
pub struct SuiteSpec {
    pub name: String,
    pub seed: u64,
    pub scenes: u32,
    pub frames_per_scene: u32,
    pub targets_per_scene: u32,
    /// Distractors per scene, drawn in `[lo, hi]`.
    pub distractors: (u32, u32),
    pub rate_hz: f32,
    pub intrinsics: Intrinsics,
    /// The targets to draw from instead of the generated test instances (a user's meshes,
    /// [`crate::world::user_meshes`]); empty for the generated ones.
    pub user_targets: Vec<Shape>,
}

/// The names `SuiteSpec::named` knows.
pub const SUITE_NAMES: [&str; 3] = ["smoke", "synth275", "recovery"];

/// Frame of the `recovery` suite at which the hand acts.
pub const RECOVERY_EVENT_FRAME: u32 = 25;

impl SuiteSpec {
    /// A named suite with its default seed, or `None` for an unknown name.
    pub fn named(name: &str) -> Option<SuiteSpec> {
        let base = SuiteSpec {
            name: name.to_string(),
            seed: 275,
            scenes: 12,
            frames_per_scene: 300,
            targets_per_scene: 3,
            distractors: (1, 3),
            rate_hz: 30.0,
            intrinsics: Intrinsics::NOCS_REAL,
            user_targets: Vec::new(),
        };
        match name {
            "synth275" => Some(base),
            "smoke" => Some(SuiteSpec {
                seed: 7,
                scenes: 6,
                frames_per_scene: 30,
                targets_per_scene: 1,
                distractors: (1, 2),
                ..base
            }),
            // The sequences of loss and recovery (see `recovery_motions`).
            "recovery" => Some(SuiteSpec {
                seed: 12,
                scenes: 3,
                frames_per_scene: 75,
                targets_per_scene: 2,
                distractors: (1, 1),
                ..base
            }),
            _ => None,
        }
    }

    /// Total number of frames the suite writes.
    pub fn total_frames(&self) -> u64 {
        self.scenes as u64 * self.frames_per_scene as u64
    }

    /// The scene specs: target categories rotate so each category appears equally often and each
    /// of its 3 test instances appears equally often (with [`SuiteSpec::user_targets`], the
    /// categories and instances the user gave, the same way). The `recovery` suite instead has three
    /// scenes of two cans each, with a hand acting at [`RECOVERY_EVENT_FRAME`]:
    /// 1. the first can is moved 25 cm to the camera's right in one frame;
    /// 2. the first can is taken out of view for 15 frames and put back 20 cm from where it
    ///    stood;
    /// 3. the two cans swap places over 30 frames, passing side by side.
    pub fn scene_specs(&self) -> Vec<SceneSpec> {
        if self.name == "recovery" {
            return self.recovery_specs();
        }
        let per = self.targets_per_scene.clamp(1, 4) as usize;
        let categories: Vec<Category> = if self.user_targets.is_empty() {
            Category::ALL.to_vec()
        } else {
            Category::ALL
                .into_iter()
                .filter(|c| self.user_targets.iter().any(|s| s.category == *c))
                .collect()
        };
        let instance = |c: Category, k: usize| -> Shape {
            if self.user_targets.is_empty() {
                shapes::instance(c, Split::Test, k % 3)
            } else {
                let mine: Vec<&Shape> = self
                    .user_targets
                    .iter()
                    .filter(|s| s.category == c)
                    .collect();
                mine[k % mine.len()].clone()
            }
        };
        let mut uses = [0usize; 6];
        (0..self.scenes)
            .map(|j| {
                let targets: Vec<Shape> = (0..per)
                    .map(|m| {
                        let c = categories[(j as usize + 2 * m) % categories.len()];
                        let k = uses[c.index()];
                        uses[c.index()] += 1;
                        instance(c, k)
                    })
                    .collect();
                let mut rng = Rng::derive(self.seed, &[0xD157, j as u64]);
                let n = self.distractors.0
                    + rng.below((self.distractors.1 - self.distractors.0 + 1) as usize) as u32;
                let distractors = (0..n).map(|_| shapes::distractor(&mut rng)).collect();
                SceneSpec {
                    targets,
                    distractors,
                    frames: self.frames_per_scene,
                    rate_hz: self.rate_hz,
                    intrinsics: self.intrinsics,
                    noise: if j % 2 == 0 {
                        NoiseModel::structured_light()
                    } else {
                        NoiseModel::active_stereo()
                    },
                    faults: DetectorFaults::default(),
                    sweep: SweepSpec::default(),
                    motions: Vec::new(),
                    seed: Rng::derive(self.seed, &[0x5EED, j as u64]).next_u64(),
                }
            })
            .collect()
    }

    fn recovery_specs(&self) -> Vec<SceneSpec> {
        let at = RECOVERY_EVENT_FRAME;
        let motions = [
            vec![TargetMotion::Jump {
                target: 0,
                frame: at,
                right_m: 0.25,
            }],
            vec![
                TargetMotion::Remove {
                    target: 0,
                    start: at,
                    end: at + 15,
                },
                TargetMotion::Slide {
                    target: 0,
                    start: at + 15,
                    end: at + 15,
                    by_m: [-0.12, 0.16],
                },
            ],
            vec![TargetMotion::Swap {
                a: 0,
                b: 1,
                start: at,
                end: at + 30,
                swerve_m: 0.06,
            }],
        ];
        motions
            .into_iter()
            .enumerate()
            .map(|(j, motions)| {
                let mut rng = Rng::derive(self.seed, &[0xD157, j as u64]);
                SceneSpec {
                    targets: (0..2)
                        .map(|k| shapes::instance(Category::Can, Split::Test, (j + k) % 3))
                        .collect(),
                    distractors: vec![shapes::distractor(&mut rng)],
                    frames: self.frames_per_scene,
                    rate_hz: self.rate_hz,
                    intrinsics: self.intrinsics,
                    noise: NoiseModel::structured_light(),
                    faults: DetectorFaults::default(),
                    // A slow, steady camera: what moves is the object.
                    sweep: SweepSpec {
                        sweep_deg: (40.0, 60.0),
                        jumps_per_100: 0.0,
                        drop_probability: 0.0,
                        ..SweepSpec::default()
                    },
                    motions,
                    seed: Rng::derive(self.seed, &[0x5EED, j as u64]).next_u64(),
                }
            })
            .collect()
    }

    /// The `dataset.json` record before any scene is written.
    pub fn dataset_info(&self) -> DatasetInfo {
        DatasetInfo {
            format_version: FORMAT_VERSION,
            suite: self.name.clone(),
            seed: self.seed,
            rate_hz: self.rate_hz,
            intrinsics: self.intrinsics,
            scenes: Vec::new(),
            models: Vec::new(),
        }
    }
}

/// The `ModelInfo` of a placed shape.
pub fn model_info(shape: &Shape, split: &str) -> ModelInfo {
    let e = shape.extents();
    ModelInfo {
        name: shape.name.clone(),
        category: shape.category,
        split: split.to_string(),
        size_m: shape.size_m,
        canonical_extents: [e.x, e.y, e.z],
        mesh: format!("models/{}.ply", shape.name),
    }
}

/// Render one scene, handing every frame to `sink`; returns the scene's record.
///
/// # Errors
/// Whatever `sink` returns, or an invalid noise/detector configuration.
pub fn render_scene<E: From<super::WorldError>>(
    name: &str,
    spec: SceneSpec,
    mut sink: impl FnMut(&FrameData) -> Result<(), E>,
) -> Result<SceneInfo, E> {
    let mut generator = SceneGenerator::new(spec)?;
    let mut frame = FrameData::empty();
    while generator.next_frame(&mut frame)? {
        sink(&frame)?;
    }
    Ok(SceneInfo {
        name: name.to_string(),
        frames: generator.frame_count(),
        objects: generator.objects(),
    })
}
