//! Reading and validating a dataset in our layout (see the module docs of [`crate::dataset`]).

use super::annotation::{
    DatasetInfo, FORMAT_VERSION, FrameAnnotation, FrameData, SceneInfo, VISIBLE_FRACTION_UNKNOWN,
};
use super::{DatasetError, frame_file, is_valid_name, meta, png, read_json, read_text};
use crate::frame::MAX_IMAGE_SIDE_PX;
use crate::geometry::Intrinsics;
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// Check intrinsics for sanity: positive finite focal lengths, the principal point inside the
/// image, a size of 1..=[`MAX_IMAGE_SIDE_PX`] px a side.
pub(crate) fn check_intrinsics(path: &Path, k: &Intrinsics) -> Result<(), DatasetError> {
    let ok_side = |s: u32| (1..=MAX_IMAGE_SIDE_PX).contains(&s);
    let ok_f = |f: f32| f.is_finite() && f > 0.0;
    let inside = |c: f32, side: u32| c.is_finite() && c >= -0.5 && c <= side as f32 - 0.5;
    if !(ok_side(k.width) && ok_side(k.height)) {
        return Err(DatasetError::invalid(
            path,
            format!(
                "intrinsics: image size {}×{} out of 1..={MAX_IMAGE_SIDE_PX}",
                k.width, k.height
            ),
        ));
    }
    if !(ok_f(k.fx) && ok_f(k.fy)) {
        return Err(DatasetError::invalid(
            path,
            format!(
                "intrinsics: focal lengths fx {} fy {} must be positive",
                k.fx, k.fy
            ),
        ));
    }
    if !(inside(k.cx, k.width) && inside(k.cy, k.height)) {
        return Err(DatasetError::invalid(
            path,
            format!(
                "intrinsics: principal point ({}, {}) outside the {}×{} image",
                k.cx, k.cy, k.width, k.height
            ),
        ));
    }
    Ok(())
}

/// Check a [`DatasetInfo`]: version, rate, intrinsics, unique and well-named models and scenes,
/// scene objects with unique ids in 1..=254 naming known models of their category.
pub(crate) fn check_info(path: &Path, info: &DatasetInfo) -> Result<(), DatasetError> {
    let bad = |what: String| Err(DatasetError::invalid(path, what));
    if info.format_version != FORMAT_VERSION {
        return bad(format!(
            "format_version {} is not supported (this build reads {FORMAT_VERSION})",
            info.format_version
        ));
    }
    if !(info.rate_hz.is_finite() && info.rate_hz > 0.0) {
        return bad(format!("rate_hz {} must be positive", info.rate_hz));
    }
    check_intrinsics(path, &info.intrinsics)?;
    let mut names = HashSet::new();
    for m in &info.models {
        if !is_valid_name(&m.name) {
            return bad(format!(
                "model name `{}` must be letters, digits, `_` or `-`",
                m.name
            ));
        }
        if !names.insert(m.name.as_str()) {
            return bad(format!("model `{}` listed twice", m.name));
        }
        if Path::new(&m.mesh).is_absolute() || m.mesh.split(['/', '\\']).any(|p| p == "..") {
            return bad(format!(
                "model `{}`: mesh path `{}` must be relative to the dataset root",
                m.name, m.mesh
            ));
        }
    }
    let mut scenes = HashSet::new();
    for s in &info.scenes {
        if !is_valid_name(&s.name) {
            return bad(format!(
                "scene name `{}` must be letters, digits, `_` or `-`",
                s.name
            ));
        }
        if !scenes.insert(s.name.as_str()) {
            return bad(format!("scene `{}` listed twice", s.name));
        }
        let mut ids = HashSet::new();
        for o in &s.objects {
            if !(1..=254).contains(&o.instance_id) || !ids.insert(o.instance_id) {
                return bad(format!(
                    "scene `{}`: instance id {} repeated or outside 1..=254",
                    s.name, o.instance_id
                ));
            }
            match info.models.iter().find(|m| m.name == o.model) {
                None => {
                    return bad(format!(
                        "scene `{}`: instance {} names unknown model `{}`",
                        s.name, o.instance_id, o.model
                    ));
                }
                Some(m) if m.category != o.category => {
                    return bad(format!(
                        "scene `{}`: instance {} is a {} but model `{}` is a {}",
                        s.name, o.instance_id, o.category, m.name, m.category
                    ));
                }
                Some(_) => {}
            }
        }
    }
    Ok(())
}

/// Check a scene's annotations against its [`SceneInfo`]: frames 0..n in order, objects that
/// the scene has (same category and model) with positive extents and a visible fraction in
/// [0, 1], finite timestamps, unique detection ids in 1..=254 with ordered finite boxes and
/// scores in [0, 1].
pub(crate) fn check_scene_annotations(
    path: &Path,
    scene: &SceneInfo,
    annotations: &[FrameAnnotation],
) -> Result<(), DatasetError> {
    for (i, a) in annotations.iter().enumerate() {
        let bad = |what: String| {
            Err(DatasetError::invalid(
                path,
                format!("frame {}: {what}", a.frame),
            ))
        };
        if a.frame as usize != i {
            return Err(DatasetError::invalid(
                path,
                format!(
                    "entry {i} is frame {}; frames must be 0, 1, 2, … in order",
                    a.frame
                ),
            ));
        }
        for o in &a.objects {
            let Some(so) = scene
                .objects
                .iter()
                .find(|s| s.instance_id == o.instance_id)
            else {
                return bad(format!(
                    "instance {} is not an object of the scene",
                    o.instance_id
                ));
            };
            if so.category != o.category || so.model != o.model {
                return bad(format!(
                    "instance {} is {} `{}` here but {} `{}` in the scene",
                    o.instance_id, o.category, o.model, so.category, so.model
                ));
            }
            // The pose itself was checked when read (a unit quaternion, a finite place).
            if !o.extents_m.iter().all(|&e| e > 0.0 && e <= 1000.0) {
                return bad(format!(
                    "instance {} has extents_m {:?}: each must be in (0, 1000] m",
                    o.instance_id, o.extents_m
                ));
            }
            if !((0.0..=1.0).contains(&o.visible_fraction)
                || o.visible_fraction == VISIBLE_FRACTION_UNKNOWN)
            {
                return bad(format!(
                    "instance {} has visible_fraction {}: it must be in [0, 1], or -1 where unknown",
                    o.instance_id, o.visible_fraction
                ));
            }
        }
        if !a.timestamp_s.is_finite() {
            return bad(format!("timestamp_s {} is not finite", a.timestamp_s));
        }
        let mut ids = HashSet::new();
        for d in &a.detections {
            if !(1..=254).contains(&d.mask_id) || !ids.insert(d.mask_id) {
                return bad(format!(
                    "detection id {} repeated or outside 1..=254",
                    d.mask_id
                ));
            }
            let [x0, y0, x1, y1] = d.box_px;
            if !(d.box_px.iter().all(|v| v.is_finite()) && x0 < x1 && y0 < y1) {
                return bad(format!(
                    "detection {} has bbox_px {:?}: it must be finite with x0 < x1 and y0 < y1",
                    d.mask_id, d.box_px
                ));
            }
            if !(0.0..=1.0).contains(&d.score) {
                return bad(format!(
                    "detection {} has score {}: it must be in [0, 1]",
                    d.mask_id, d.score
                ));
            }
        }
    }
    Ok(())
}

/// A dataset in our layout, opened and validated.
#[derive(Debug, Clone)]
pub struct Dataset {
    root: PathBuf,
    info: DatasetInfo,
    /// Per scene (in `info.scenes` order), its annotations.
    annotations: Vec<Vec<FrameAnnotation>>,
}

impl Dataset {
    /// Open the dataset at `root`: read and validate `dataset.json` and every scene's
    /// `annotations.json`, and check that the scene folders and model meshes exist. Images are
    /// read per frame.
    ///
    /// # Errors
    /// `Missing` for a missing `dataset.json` (an unfinished dataset), scene folder, annotation
    /// file or mesh; `Invalid` for bad JSON (with serde's line and column), unknown fields, an
    /// unsupported version, bad intrinsics, inconsistent scenes or a frame count mismatch.
    pub fn open(root: impl Into<PathBuf>) -> Result<Self, DatasetError> {
        let root = root.into();
        let json = root.join("dataset.json");
        let info: DatasetInfo = read_json(
            &json,
            "dataset.json; the writer writes it last, so the dataset may be unfinished",
        )?;
        check_info(&json, &info)?;
        for m in &info.models {
            let mesh = root.join(&m.mesh);
            if !mesh.is_file() {
                return Err(DatasetError::Missing {
                    path: mesh,
                    what: format!("mesh of model `{}`", m.name),
                });
            }
        }
        let mut annotations = Vec::with_capacity(info.scenes.len());
        for s in &info.scenes {
            let dir = root.join(&s.name);
            if !dir.is_dir() {
                return Err(DatasetError::Missing {
                    path: dir,
                    what: format!("folder of scene `{}` listed in dataset.json", s.name),
                });
            }
            let path = dir.join("annotations.json");
            let a: Vec<FrameAnnotation> = read_json(&path, "scene annotations")?;
            if a.len() != s.frames as usize {
                return Err(DatasetError::invalid(
                    &path,
                    format!(
                        "frame count mismatch: {} frames here, dataset.json says {}",
                        a.len(),
                        s.frames
                    ),
                ));
            }
            check_scene_annotations(&path, s, &a)?;
            annotations.push(a);
        }
        Ok(Dataset {
            root,
            info,
            annotations,
        })
    }

    /// The root folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `dataset.json`.
    pub fn info(&self) -> &DatasetInfo {
        &self.info
    }

    /// The camera of every frame.
    pub fn intrinsics(&self) -> Intrinsics {
        self.info.intrinsics
    }

    /// The scenes, in `dataset.json` order.
    pub fn scenes(&self) -> &[SceneInfo] {
        &self.info.scenes
    }

    fn scene_index(&self, scene: &str) -> Result<usize, DatasetError> {
        self.info
            .scenes
            .iter()
            .position(|s| s.name == scene)
            .ok_or_else(|| DatasetError::Missing {
                path: self.root.join(scene),
                what: format!("scene `{scene}` is not in dataset.json"),
            })
    }

    /// The annotations of every frame of `scene`.
    ///
    /// # Errors
    /// `Missing` if the dataset has no such scene.
    pub fn annotations(&self, scene: &str) -> Result<&[FrameAnnotation], DatasetError> {
        Ok(&self.annotations[self.scene_index(scene)?])
    }

    /// A frame with buffers sized for this dataset (to pass to [`Dataset::read_frame_into`]).
    pub fn empty_frame(&self) -> FrameData {
        let k = self.info.intrinsics;
        let n = k.pixel_count();
        FrameData {
            width: k.width,
            height: k.height,
            depth_mm: vec![0; n],
            instance_mask: vec![0; n],
            detection_mask: vec![0; n],
            annotation: FrameAnnotation::empty(),
        }
    }

    /// Read one frame.
    ///
    /// # Errors
    /// As [`Dataset::read_frame_into`].
    pub fn read_frame(&self, scene: &str, frame: u32) -> Result<FrameData, DatasetError> {
        let mut out = self.empty_frame();
        self.read_frame_into(scene, frame, &mut out)?;
        Ok(out)
    }

    /// Read one frame into `out`, reusing its buffers (the PNG decoder allocates its own
    /// temporaries). The meta file is checked against the frame's annotation.
    ///
    /// # Errors
    /// `Missing` for an unknown scene or frame or a missing file; `Invalid` for a corrupt or
    /// truncated PNG, a wrong bit depth (depth must be 16-bit grey, masks 8-bit grey), a size
    /// other than the intrinsics', or a malformed or inconsistent meta line (with its number).
    pub fn read_frame_into(
        &self,
        scene: &str,
        frame: u32,
        out: &mut FrameData,
    ) -> Result<(), DatasetError> {
        let s = self.scene_index(scene)?;
        let dir = self.root.join(scene);
        let Some(annotation) = self.annotations[s].get(frame as usize) else {
            return Err(DatasetError::Missing {
                path: frame_file(&dir, frame, "depth.png"),
                what: format!(
                    "frame {frame}: scene `{scene}` has {} frames",
                    self.annotations[s].len()
                ),
            });
        };
        let k = self.info.intrinsics;
        let mut bytes = Vec::new();
        png::read_l16(
            &frame_file(&dir, frame, "depth.png"),
            "depth image",
            k.width,
            k.height,
            &mut out.depth_mm,
            &mut bytes,
        )?;
        png::read_l8(
            &frame_file(&dir, frame, "mask.png"),
            "instance mask",
            k.width,
            k.height,
            &mut out.instance_mask,
        )?;
        png::read_l8(
            &frame_file(&dir, frame, "det_mask.png"),
            "detection mask",
            k.width,
            k.height,
            &mut out.detection_mask,
        )?;
        let meta_path = frame_file(&dir, frame, "meta.txt");
        let text = read_text(&meta_path, "meta file")?;
        let lines = meta::parse(&meta_path, &text)?;
        check_meta(&meta_path, &lines, annotation)?;
        out.width = k.width;
        out.height = k.height;
        out.annotation.clone_from(annotation);
        Ok(())
    }
}

/// The meta file must list the same objects as the annotation, with their class and model.
fn check_meta(
    path: &Path,
    lines: &[(usize, meta::MetaLine)],
    annotation: &FrameAnnotation,
) -> Result<(), DatasetError> {
    if lines.len() != annotation.objects.len() {
        return Err(DatasetError::invalid(
            path,
            format!(
                "{} lines, annotations.json lists {} objects for frame {}",
                lines.len(),
                annotation.objects.len(),
                annotation.frame
            ),
        ));
    }
    for ((line_no, l), o) in lines.iter().zip(&annotation.objects) {
        if l.instance_id != o.instance_id
            || l.class_id != o.category.nocs_id()
            || l.model != o.model
        {
            return Err(DatasetError::invalid(
                path,
                format!(
                    "line {line_no}: `{} {} {}` disagrees with annotations.json (`{} {} {}`)",
                    l.instance_id,
                    l.class_id,
                    l.model,
                    o.instance_id,
                    o.category.nocs_id(),
                    o.model
                ),
            ));
        }
    }
    Ok(())
}
