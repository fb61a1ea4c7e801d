//! The in-memory records of a dataset: what a frame holds and what the JSON files say.
//!
//! A *scene* is one camera sweep over one table (one folder `scene_N/`); a *sequence*, as the
//! evaluation counts them, is one target object tracked through one scene, named
//! `scene_N/<instance_id>`, as in the REAL275 tracking split.

use crate::Category;
use crate::frame::FrameDetection;
use crate::geometry::{Intrinsics, ObjectPose};
use serde::{Deserialize, Serialize};

/// The version of the on-disk format written by this crate (in `dataset.json`).
pub const FORMAT_VERSION: u32 = 1;

/// The `visible_fraction` of an object whose unoccluded extent is not known.
pub const VISIBLE_FRACTION_UNKNOWN: f32 = -1.0;

/// Value of "no instance" / "no detection" in the mask PNGs (the NOCS convention).
pub const MASK_BACKGROUND: u8 = 255;

/// Ground truth of one object in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectAnnotation {
    /// The object's value in `XXXX_mask.png` (1..=254).
    pub instance_id: u8,
    pub category: Category,
    /// The instance's model name (a key of [`DatasetInfo::models`]).
    pub model: String,
    /// `camera_from_object`, size = box diagonal in metres.
    pub pose: ObjectPose,
    /// Side lengths of the tight box in the object frame (x, y, z), metres.
    pub extents_m: [f32; 3],
    /// Number of pixels of the object that are visible in this frame.
    pub visible_px: u32,
    /// Visible pixels over the pixels the object would cover unoccluded (1 = not occluded),
    /// or [`VISIBLE_FRACTION_UNKNOWN`] where the data cannot say (recorded data such as
    /// NOCS-REAL275 has no unoccluded render).
    pub visible_fraction: f32,
}

/// Everything annotated for one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameAnnotation {
    /// Frame index in the scene (file `XXXX_*` with `XXXX` = this, zero-padded to 4).
    pub frame: u32,
    /// Capture time in seconds from the start of the scene (gaps mark dropped frames).
    pub timestamp_s: f64,
    /// `camera_from_world`, for the record (the tracker never reads it).
    pub camera_from_world: ObjectPose,
    pub objects: Vec<ObjectAnnotation>,
    pub detections: Vec<FrameDetection>,
}

impl FrameAnnotation {
    /// Frame 0 at time 0 with nothing annotated and the camera at the world origin, for
    /// readers and generators to fill.
    pub fn empty() -> FrameAnnotation {
        FrameAnnotation {
            frame: 0,
            timestamp_s: 0.0,
            camera_from_world: ObjectPose::at(nalgebra::Vector3::zeros()),
            objects: Vec::new(),
            detections: Vec::new(),
        }
    }
}

/// One frame in memory: the images and the annotation.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameData {
    pub width: u32,
    pub height: u32,
    /// Row-major depth in millimetres, 0 = no data.
    pub depth_mm: Vec<u16>,
    /// Row-major true instance ids, [`MASK_BACKGROUND`] where none.
    pub instance_mask: Vec<u8>,
    /// Row-major detection ids, [`MASK_BACKGROUND`] where none.
    pub detection_mask: Vec<u8>,
    pub annotation: FrameAnnotation,
}

impl FrameData {
    /// A frame with no pixels and no annotation, for generators to fill (they size the buffers).
    pub fn empty() -> FrameData {
        FrameData {
            width: 0,
            height: 0,
            depth_mm: Vec::new(),
            instance_mask: Vec::new(),
            detection_mask: Vec::new(),
            annotation: FrameAnnotation::empty(),
        }
    }
}

/// One object placed in a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneObject {
    pub instance_id: u8,
    pub category: Category,
    pub model: String,
    /// A target is tracked and evaluated; other objects are clutter.
    pub target: bool,
}

/// One scene folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneInfo {
    /// Folder name, `scene_N`.
    pub name: String,
    pub frames: u32,
    pub objects: Vec<SceneObject>,
}

impl SceneInfo {
    /// The instance ids of the scene's targets (the objects tracked and evaluated).
    pub fn target_ids(&self) -> Vec<u8> {
        self.objects
            .iter()
            .filter(|o| o.target)
            .map(|o| o.instance_id)
            .collect()
    }
}

/// One object model (instance) of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelInfo {
    pub name: String,
    pub category: Category,
    /// `train`, `val`, `test` or `distractor`.
    pub split: String,
    /// Box diagonal in metres of the placed instance.
    pub size_m: f32,
    /// Side lengths of the tight box in the canonical (unit-diagonal) frame.
    pub canonical_extents: [f32; 3],
    /// Path of the canonical mesh (PLY, OBJ or STL), relative to the dataset root.
    pub mesh: String,
}

/// `dataset.json`: what the dataset is and how it was made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetInfo {
    pub format_version: u32,
    /// Suite name (`smoke`, `synth275`, ...) or `nocs-real275`.
    pub suite: String,
    pub seed: u64,
    /// Nominal frame rate of the sweeps, Hz.
    pub rate_hz: f32,
    pub intrinsics: Intrinsics,
    pub scenes: Vec<SceneInfo>,
    pub models: Vec<ModelInfo>,
}
