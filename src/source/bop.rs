//! Replay of one BOP scene (the Benchmark for 6D Object Pose Estimation layout), its ground
//! truth for evaluation, and a writer of such a scene.
//!
//! # Layout (one scene folder)
//!
//! ```text
//! SCENE/scene_camera.json                 {"<im_id>": {"cam_K": [9, row-major], "depth_scale":
//!                                         mm per raw unit, ...}, ...}
//! SCENE/depth/<im_id:06>.png              16-bit grey depth, `raw · depth_scale` = mm
//! SCENE/scene_gt.json                     {"<im_id>": [{"cam_R_m2c": [9, row-major],
//!                                         "cam_t_m2c": [3, mm], "obj_id": n}, ...], ...}
//! SCENE/scene_gt_info.json                {"<im_id>": [{"bbox_visib": [x, y, w, h], ...}, ...]}
//! SCENE/mask_visib/<im_id:06>_<gt:06>.png 8-bit visible mask of the `gt`-th object, non-zero
//!                                         = the object
//! ```
//!
//! The frames are the image ids of `scene_camera.json` and `depth/`, in ascending order; a
//! frame's index is its image id and its timestamp `im_id / rate_hz` (BOP records no time, so
//! gaps in the ids are gaps in time).
//!
//! BOP ships no detections. As a stand-in detector, [`BopDetections::FromMasks`] turns each
//! object's visible mask and `bbox_visib` into a detection of the category a user map gives
//! its `obj_id` (objects not in the map are ignored); only `obj_id` is read from
//! `scene_gt.json`. The poses are ground truth: [`read_ground_truth`] reads them for
//! evaluation, and they never pass through the source.
//!
//! # Model frame of the scenes [`BopWriter`] writes
//!
//! BOP poses map a model in millimetres into the camera in millimetres:
//! `p_cam_mm = R · p_model_mm + t_mm`. For our datasets the model frame is our NOCS canonical
//! frame scaled to the object's size in millimetres, `p_model_mm = 1000 · size_m · p_canonical`,
//! so `R` is our rotation and `t_mm = 1000 · translation_m` ([`BopGt::from_pose`]).

use super::recorded::{DepthScale, png_size, read_depth_png};
use super::{DepthSource, Pacer, Pacing, SourceError, SourceStatus};
use crate::Category;
use crate::dataset::{DatasetError, png, read_json, write_atomically};
use crate::frame::{DepthFrame, FrameDetection, MAX_DETECTIONS, NO_DETECTION};
use crate::geometry::{Intrinsics, ObjectPose};
use image::ExtendedColorType;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Instant;

/// Which BOP object is which of our categories (`obj_id → category`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BopCategoryMap(pub BTreeMap<u32, Category>);

impl FromStr for BopCategoryMap {
    type Err = String;

    /// Parse `obj_id=category` pairs separated by commas, e.g. `1=mug,5=bowl`.
    fn from_str(s: &str) -> Result<Self, String> {
        let mut map = BTreeMap::new();
        for pair in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let bad = || format!("`{pair}` is not `obj_id=category` (e.g. `1=mug,5=bowl`)");
            let (id, cat) = pair.split_once('=').ok_or_else(bad)?;
            let id: u32 = id.trim().parse().map_err(|_| bad())?;
            let cat: Category = cat
                .parse()
                .map_err(|e: crate::category::UnknownCategory| format!("`{pair}`: {e}"))?;
            if map.insert(id, cat).is_some() {
                return Err(format!("obj_id {id} mapped twice"));
            }
        }
        if map.is_empty() {
            return Err("no `obj_id=category` pair (e.g. `1=mug,5=bowl`)".into());
        }
        Ok(BopCategoryMap(map))
    }
}

impl std::fmt::Display for BopCategoryMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (i, (id, c)) in self.0.iter().enumerate() {
            write!(f, "{}{id}={c}", if i == 0 { "" } else { "," })?;
        }
        Ok(())
    }
}

/// Where a BOP scene's detections come from.
#[derive(Debug, Clone, PartialEq)]
pub enum BopDetections {
    /// None: frames carry no detections (a detector adapter adds them).
    None,
    /// The visible masks and `bbox_visib` of the objects the map names, as a stand-in detector
    /// (score 1; track hint and mask id both the object's 1-based position in the image's
    /// ground-truth list: BOP lists a scene's objects in the same order in every image).
    FromMasks(BopCategoryMap),
}

/// One object's ground-truth pose in one image (`scene_gt.json`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BopGt {
    /// `model → camera` rotation, row-major.
    #[serde(rename = "cam_R_m2c")]
    pub cam_r_m2c: [f32; 9],
    /// `model → camera` translation, millimetres.
    #[serde(rename = "cam_t_m2c")]
    pub cam_t_m2c_mm: [f32; 3],
    pub obj_id: u32,
}

impl BopGt {
    /// The BOP pose of an object whose pose is `camera_from_object` in our convention, with the
    /// model frame our canonical frame scaled to the object's size in mm (see the module docs).
    pub fn from_pose(obj_id: u32, pose: &ObjectPose) -> BopGt {
        let m = pose.rotation.to_rotation_matrix().into_inner();
        let t = pose.translation_m * 1000.0;
        BopGt {
            cam_r_m2c: [
                m[(0, 0)],
                m[(0, 1)],
                m[(0, 2)],
                m[(1, 0)],
                m[(1, 1)],
                m[(1, 2)],
                m[(2, 0)],
                m[(2, 1)],
                m[(2, 2)],
            ],
            cam_t_m2c_mm: t.into(),
            obj_id,
        }
    }

    /// `camera_from_model` as a rotation and a translation in metres (the rotation matrix is
    /// re-orthonormalised: BOP files round it).
    pub fn camera_from_model(&self) -> (UnitQuaternion<f32>, Vector3<f32>) {
        let m = Matrix3::from_row_slice(&self.cam_r_m2c);
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m));
        (q, Vector3::from(self.cam_t_m2c_mm) / 1000.0)
    }
}

/// Read a scene's ground truth, `scene_gt.json`: per image id, its objects' poses. For
/// evaluation only; never passed to a tracker.
///
/// # Errors
/// `Missing` when the file is not there; `Invalid` for bad JSON or wrong types (with serde's
/// line and column).
pub fn read_ground_truth(scene_dir: &Path) -> Result<BTreeMap<u32, Vec<BopGt>>, DatasetError> {
    read_json(&scene_dir.join("scene_gt.json"), "BOP ground truth")
}

/// `scene_camera.json` entries: only what the source uses (other keys are ignored).
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct CameraJson {
    #[serde(rename = "cam_K")]
    cam_k: [f64; 9],
    depth_scale: f64,
}

/// Only the object id of a `scene_gt.json` entry: the source never reads the poses.
#[derive(Debug, Deserialize)]
struct GtObjId {
    obj_id: u32,
}

/// `scene_gt_info.json` entries (only what is used or written here; BOP also has `bbox_obj`,
/// `px_count_all` and `px_count_valid`).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct GtInfoJson {
    /// `[x, y, w, h]` of the visible part, pixels; `[-1, -1, -1, -1]` when invisible.
    bbox_visib: [i32; 4],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    px_count_visib: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    visib_fract: Option<f32>,
}

/// One detection a frame gets from the masks.
#[derive(Debug, Clone, Copy)]
struct MaskDetection {
    /// Index in the image's ground-truth list (the mask file's second number).
    gt_index: u32,
    category: Category,
    box_px: [f32; 4],
}

/// One frame of the scene.
#[derive(Debug, Clone)]
struct BopFrame {
    im_id: u32,
    intrinsics: Intrinsics,
    scale: DepthScale,
    detections: Vec<MaskDetection>,
}

/// A BOP scene, frame by frame.
pub struct BopSource {
    dir: PathBuf,
    name: String,
    frames: Vec<BopFrame>,
    next: usize,
    rate_hz: f32,
    size: (u32, u32),
    /// Decoder output and the detection mask being assembled, reused for every frame.
    bytes: Vec<u8>,
    mask: Vec<u8>,
    detection_mask: Vec<u8>,
    /// Which of the frame's first [`MAX_DETECTIONS`] objects had a readable mask.
    have_mask: [bool; MAX_DETECTIONS],
    pacer: Pacer,
}

fn depth_path(dir: &Path, im_id: u32) -> PathBuf {
    dir.join("depth").join(format!("{im_id:06}.png"))
}

fn mask_path(dir: &Path, im_id: u32, gt_index: u32) -> PathBuf {
    dir.join("mask_visib")
        .join(format!("{im_id:06}_{gt_index:06}.png"))
}

/// The image ids of the `depth/NNNNNN.png` files (other files are ignored).
fn depth_ids(dir: &Path) -> Result<BTreeSet<u32>, DatasetError> {
    let depth = dir.join("depth");
    let entries = std::fs::read_dir(&depth).map_err(|e| DatasetError::io(&depth, e, "depth"))?;
    let mut ids = BTreeSet::new();
    for e in entries {
        let e = e.map_err(|e| DatasetError::io(&depth, e, "depth"))?;
        let name = e.file_name();
        let name = name.to_string_lossy();
        if let Some(id) = name.strip_suffix(".png").and_then(|s| s.parse().ok()) {
            ids.insert(id);
        }
    }
    Ok(ids)
}

impl BopSource {
    /// Open the BOP scene in `dir`, played at `rate_hz` (BOP records no time).
    ///
    /// # Errors
    /// [`SourceError::Recording`] naming the file for a missing or malformed
    /// `scene_camera.json` (bad JSON, wrong types, a non-positive focal length or depth scale),
    /// a depth image without an entry there, no readable depth image, a non-positive rate;
    /// with [`BopDetections::FromMasks`], a missing or malformed `scene_gt.json` or
    /// `scene_gt_info.json`, an image without an entry there, or lists of different lengths.
    pub fn open(
        dir: impl Into<PathBuf>,
        detections: &BopDetections,
        rate_hz: f32,
        pacing: Pacing,
    ) -> Result<Self, SourceError> {
        let dir = dir.into();
        let fatal = SourceError::Recording;
        let camera_path = dir.join("scene_camera.json");
        let cameras: BTreeMap<u32, CameraJson> =
            read_json(&camera_path, "BOP scene cameras").map_err(fatal)?;
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(fatal(DatasetError::invalid(
                &camera_path,
                format!("rate {rate_hz} Hz must be positive"),
            )));
        }
        let on_disk = depth_ids(&dir).map_err(fatal)?;
        if let Some(id) = on_disk.iter().find(|id| !cameras.contains_key(id)) {
            return Err(fatal(DatasetError::invalid(
                &camera_path,
                format!(
                    "no entry for image {id} ({})",
                    depth_path(&dir, *id).display()
                ),
            )));
        }
        let Some(&first) = on_disk.first() else {
            return Err(fatal(DatasetError::Missing {
                path: dir.join("depth"),
                what: "no depth/NNNNNN.png image".into(),
            }));
        };
        let size = png_size(&depth_path(&dir, first)).map_err(fatal)?;
        let mut by_image = mask_detections(&dir, detections, &cameras)?;
        let mut frames = Vec::with_capacity(cameras.len());
        for (&im_id, c) in &cameras {
            let bad = |what: String| {
                fatal(DatasetError::invalid(
                    &camera_path,
                    format!("image {im_id}: {what}"),
                ))
            };
            let [fx, _, cx, _, fy, cy, ..] = c.cam_k.map(|v| v as f32);
            let intrinsics = Intrinsics {
                fx,
                fy,
                cx,
                cy,
                width: size.0,
                height: size.1,
            };
            // The checks a dataset's camera gets: a principal point far off the image (a typo,
            // a unit slip) would put every pose kilometres away.
            crate::dataset::check_intrinsics(&camera_path, &intrinsics)
                .map_err(|e| bad(format!("cam_K: {e}")))?;
            let scale = DepthScale {
                mm_per_unit: c.depth_scale,
            };
            if !scale.is_valid() {
                return Err(bad(format!(
                    "depth_scale {} must be positive",
                    c.depth_scale
                )));
            }
            frames.push(BopFrame {
                im_id,
                intrinsics,
                scale,
                detections: by_image.remove(&im_id).unwrap_or_default(),
            });
        }
        let name = dir
            .file_name()
            .map_or_else(|| "bop".to_string(), |n| n.to_string_lossy().into_owned());
        let n = size.0 as usize * size.1 as usize;
        Ok(BopSource {
            dir,
            name,
            frames,
            next: 0,
            rate_hz,
            size,
            bytes: Vec::new(),
            mask: Vec::with_capacity(n),
            detection_mask: vec![NO_DETECTION; n],
            have_mask: [false; MAX_DETECTIONS],
            pacer: Pacer::new(pacing, rate_hz),
        })
    }

    /// The image ids of the frames, in play order.
    pub fn image_ids(&self) -> impl Iterator<Item = u32> + '_ {
        self.frames.iter().map(|f| f.im_id)
    }

    /// The rate the scene plays at, Hz.
    pub fn rate_hz(&self) -> f32 {
        self.rate_hz
    }

    /// Assemble the detection mask of the `frame`-th frame (play order) in
    /// `self.detection_mask` from its objects' visible masks, and note in `self.have_mask`
    /// which could be read (a missing, corrupt or wrongly sized mask drops its object).
    fn read_masks(&mut self, frame: usize) {
        let f = &self.frames[frame];
        self.detection_mask.fill(NO_DETECTION);
        self.have_mask = [false; MAX_DETECTIONS];
        for (d, have) in f.detections.iter().zip(self.have_mask.iter_mut()) {
            let path = mask_path(&self.dir, f.im_id, d.gt_index);
            // A missing or unreadable mask loses its object on this frame, not the frame.
            if png::read_l8(
                &path,
                "visible mask",
                self.size.0,
                self.size.1,
                &mut self.mask,
            )
            .is_err()
            {
                continue;
            }
            *have = true;
            let id = mask_id(d.gt_index);
            for (out, &m) in self.detection_mask.iter_mut().zip(&self.mask) {
                if m != 0 {
                    *out = id;
                }
            }
        }
    }
}

/// The value of the `gt_index`-th object in the detection mask (1..=254; indices past 253 are
/// dropped when the detections are built).
fn mask_id(gt_index: u32) -> u8 {
    (gt_index + 1) as u8
}

/// Per image id, the detections the masks give (empty for [`BopDetections::None`]).
fn mask_detections(
    dir: &Path,
    detections: &BopDetections,
    cameras: &BTreeMap<u32, CameraJson>,
) -> Result<BTreeMap<u32, Vec<MaskDetection>>, SourceError> {
    let BopDetections::FromMasks(map) = detections else {
        return Ok(BTreeMap::new());
    };
    let fatal = SourceError::Recording;
    let gt_path = dir.join("scene_gt.json");
    let info_path = dir.join("scene_gt_info.json");
    let gt: BTreeMap<u32, Vec<GtObjId>> =
        read_json(&gt_path, "BOP object list (for the mask detections)").map_err(fatal)?;
    let info: BTreeMap<u32, Vec<GtInfoJson>> =
        read_json(&info_path, "BOP visible boxes (for the mask detections)").map_err(fatal)?;
    let mut out = BTreeMap::new();
    for &im_id in cameras.keys() {
        let missing = |path: &Path| {
            fatal(DatasetError::invalid(
                path,
                format!("no entry for image {im_id} (listed in scene_camera.json)"),
            ))
        };
        let objects = gt.get(&im_id).ok_or_else(|| missing(&gt_path))?;
        let boxes = info.get(&im_id).ok_or_else(|| missing(&info_path))?;
        if objects.len() != boxes.len() {
            return Err(fatal(DatasetError::invalid(
                &info_path,
                format!(
                    "image {im_id}: {} entries, scene_gt.json has {}",
                    boxes.len(),
                    objects.len()
                ),
            )));
        }
        let list: Vec<MaskDetection> = objects
            .iter()
            .zip(boxes)
            .enumerate()
            .filter_map(|(i, (o, b))| {
                let category = *map.0.get(&o.obj_id)?;
                let [x, y, w, h] = b.bbox_visib.map(|v| v as f32);
                (w > 0.0 && h > 0.0 && i < 254).then_some(MaskDetection {
                    gt_index: i as u32,
                    category,
                    box_px: [x, y, x + w, y + h],
                })
            })
            .collect();
        out.insert(im_id, list);
    }
    Ok(out)
}

impl DepthSource for BopSource {
    fn pacing_faults(&self) -> super::PacingFaults {
        self.pacer.faults()
    }

    /// The first frame's camera (BOP may give every image its own `cam_K`; each frame carries
    /// its own).
    fn intrinsics(&self) -> Intrinsics {
        self.frames[0].intrinsics
    }

    fn size(&self) -> (u32, u32) {
        self.size
    }

    fn nominal_rate_hz(&self) -> Option<f32> {
        Some(self.rate_hz)
    }

    fn frames_hint(&self) -> Option<u64> {
        Some(self.frames.len() as u64)
    }

    /// Read the next frame's masks, then its depth (the decoder allocates its temporaries),
    /// and copy them into `frame`; a failure leaves `frame` unchanged.
    fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
        let next = self.next;
        let Some(f) = self.frames.get(next) else {
            return Ok(SourceStatus::EndOfStream);
        };
        let (im_id, k, scale) = (f.im_id, f.intrinsics, f.scale);
        let index = im_id as u64;
        self.next += 1;
        let start = Instant::now();
        let does_not_fit = |source| SourceError::DoesNotFit {
            frame: index,
            source,
        };
        self.read_masks(next);
        frame.set_intrinsics(k).map_err(does_not_fit)?;
        read_depth_png(
            &depth_path(&self.dir, im_id),
            index,
            scale,
            &mut self.bytes,
            frame,
        )?;
        frame
            .copy_detection_mask(&self.detection_mask)
            .map_err(does_not_fit)?;
        // The first MAX_DETECTIONS objects with a mask; the others are counted as dropped.
        frame.reset_detections();
        let objects = &self.frames[next].detections;
        for (d, &have) in objects.iter().zip(&self.have_mask) {
            if have {
                frame.offer_detection(FrameDetection {
                    category: d.category,
                    box_px: d.box_px,
                    score: 1.0,
                    mask_id: mask_id(d.gt_index),
                    track_hint: Some(d.gt_index + 1),
                });
            } else {
                frame.detections_dropped += 1;
            }
        }
        frame.detections_dropped += objects.len().saturating_sub(MAX_DETECTIONS) as u32;
        frame.index = index;
        frame.timestamp_s = im_id as f64 * (1.0 / self.rate_hz as f64);
        frame.set_name(format_args!("{}/{im_id:06}", self.name));
        frame.capture_ms = (start.elapsed().as_secs_f64() * 1e3) as f32;
        self.pacer.wait_until_due(frame.timestamp_s);
        Ok(SourceStatus::Frame)
    }
}

/// One object of a frame for [`BopWriter::write_frame`].
#[derive(Debug, Clone, Copy)]
pub struct BopObject {
    /// The object's pixels in the frame's instance mask.
    pub instance_id: u8,
    pub gt: BopGt,
    /// Visible fraction, `[0, 1]`, or -1 where the dataset does not know it (written to
    /// `scene_gt_info.json` as is).
    pub visib_fract: f32,
}

/// Writes one BOP scene: `depth/`, `mask_visib/` per frame, then `scene_camera.json`,
/// `scene_gt.json` and `scene_gt_info.json` on [`BopWriter::finish`]. Depth is written in
/// millimetres (`depth_scale` 1).
#[derive(Debug)]
pub struct BopWriter {
    dir: PathBuf,
    cameras: BTreeMap<u32, CameraJson>,
    gt: BTreeMap<u32, Vec<BopGt>>,
    info: BTreeMap<u32, Vec<GtInfoJson>>,
    mask: Vec<u8>,
    bytes: Vec<u8>,
    png: Vec<u8>,
}

impl BopWriter {
    /// Start a scene in `dir` (created, with `depth/` and `mask_visib/`).
    ///
    /// # Errors
    /// `Invalid` when `dir` already holds a `scene_camera.json`; `Io` when the folders cannot
    /// be created.
    pub fn create(dir: impl Into<PathBuf>) -> Result<Self, DatasetError> {
        let dir = dir.into();
        let camera = dir.join("scene_camera.json");
        if camera.exists() {
            return Err(DatasetError::invalid(
                &camera,
                "a scene is already there; remove it or write elsewhere",
            ));
        }
        for sub in ["depth", "mask_visib"] {
            let d = dir.join(sub);
            std::fs::create_dir_all(&d).map_err(|e| DatasetError::io(&d, e, "scene folder"))?;
        }
        Ok(BopWriter {
            dir,
            cameras: BTreeMap::new(),
            gt: BTreeMap::new(),
            info: BTreeMap::new(),
            mask: Vec::new(),
            bytes: Vec::new(),
            png: Vec::new(),
        })
    }

    /// Write image `im_id`: its depth (mm), the visible mask of every object (the pixels of
    /// `instance_mask` equal to its `instance_id`) and their entries.
    ///
    /// # Errors
    /// `Invalid` for an image id written twice or buffers that are not `k`'s size; `Io` on
    /// write errors.
    pub fn write_frame(
        &mut self,
        im_id: u32,
        k: &Intrinsics,
        depth_mm: &[u16],
        instance_mask: &[u8],
        objects: &[BopObject],
    ) -> Result<(), DatasetError> {
        let depth = depth_path(&self.dir, im_id);
        let n = k.pixel_count();
        if self.cameras.contains_key(&im_id) {
            return Err(DatasetError::invalid(
                &depth,
                format!("image {im_id} written twice"),
            ));
        }
        if depth_mm.len() != n || instance_mask.len() != n {
            return Err(DatasetError::invalid(
                &depth,
                format!(
                    "{} depth and {} mask pixels, the camera is {}×{}",
                    depth_mm.len(),
                    instance_mask.len(),
                    k.width,
                    k.height
                ),
            ));
        }
        let mut infos = Vec::with_capacity(objects.len());
        for (i, o) in objects.iter().enumerate() {
            self.mask.clear();
            let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
            let mut count = 0u64;
            for (p, &m) in instance_mask.iter().enumerate() {
                let on = m == o.instance_id;
                self.mask.push(if on { 255 } else { 0 });
                if on {
                    let (x, y) = ((p % k.width as usize) as u32, (p / k.width as usize) as u32);
                    (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
                    count += 1;
                }
            }
            png::write_grey(
                &mask_path(&self.dir, im_id, i as u32),
                k.width,
                k.height,
                &self.mask,
                ExtendedColorType::L8,
                &mut self.png,
            )?;
            let bbox_visib = if count == 0 {
                [-1; 4]
            } else {
                [x0, y0, x1 - x0 + 1, y1 - y0 + 1].map(|v| v as i32)
            };
            infos.push(GtInfoJson {
                bbox_visib,
                px_count_visib: Some(count),
                visib_fract: Some(o.visib_fract),
            });
        }
        png::write_l16(
            &depth,
            k.width,
            k.height,
            depth_mm,
            &mut self.bytes,
            &mut self.png,
        )?;
        self.cameras.insert(
            im_id,
            CameraJson {
                cam_k: [
                    k.fx as f64,
                    0.0,
                    k.cx as f64,
                    0.0,
                    k.fy as f64,
                    k.cy as f64,
                    0.0,
                    0.0,
                    1.0,
                ],
                depth_scale: 1.0,
            },
        );
        self.gt
            .insert(im_id, objects.iter().map(|o| o.gt).collect());
        self.info.insert(im_id, infos);
        Ok(())
    }

    /// Finish: write the three JSON files (temp file + rename). Returns the images written.
    ///
    /// # Errors
    /// `Io` on write errors.
    pub fn finish(self) -> Result<usize, DatasetError> {
        fn write<T: Serialize>(path: &Path, value: &T) -> Result<(), DatasetError> {
            let json = serde_json::to_vec_pretty(value)
                .map_err(|e| DatasetError::invalid(path, format!("JSON encoding failed: {e}")))?;
            write_atomically(path, &json)
        }
        write(&self.dir.join("scene_gt.json"), &self.gt)?;
        write(&self.dir.join("scene_gt_info.json"), &self.info)?;
        // Last: a folder without it is an unfinished scene.
        write(&self.dir.join("scene_camera.json"), &self.cameras)?;
        Ok(self.cameras.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Dataset;
    use crate::source::test_data;

    fn mugs() -> BopCategoryMap {
        "1=mug".parse().unwrap()
    }

    /// Export scene_1 of a fresh test dataset as BOP; returns the dataset and the scene folder.
    fn export(tag: &str, frames: u32) -> (Dataset, PathBuf) {
        let root = test_data::dataset(tag, frames);
        let ds = Dataset::open(&root).unwrap();
        let s = crate::app::export::bop(&ds, "scene_1", &root.join("bop")).unwrap();
        assert_eq!(s.frames, frames);
        assert!(
            s.options.contains("--bop-categories 1=mug"),
            "{}",
            s.options
        );
        (ds, root.join("bop").join("000001"))
    }

    fn open(dir: &Path, detections: &BopDetections) -> Result<BopSource, SourceError> {
        BopSource::open(dir, detections, 30.0, Pacing::AsFastAsPossible)
    }

    /// The tight `[x0, y0, x1, y1)` box of the pixels equal to `id`.
    fn tight_box(mask: &[u8], width: u32, id: u8) -> Option<[f32; 4]> {
        let (mut b, mut any) = ([f32::MAX, f32::MAX, 0.0f32, 0.0f32], false);
        for (p, _) in mask.iter().enumerate().filter(|(_, m)| **m == id) {
            let (x, y) = ((p as u32 % width) as f32, (p as u32 / width) as f32);
            b = [
                b[0].min(x),
                b[1].min(y),
                b[2].max(x + 1.0),
                b[3].max(y + 1.0),
            ];
            any = true;
        }
        any.then_some(b)
    }

    #[test]
    fn replays_depth_timestamps_and_mask_detections_as_written() {
        let (ds, dir) = export("bop_roundtrip", 4);
        let mut src = open(&dir, &BopDetections::FromMasks(mugs())).unwrap();
        assert_eq!(src.frames_hint(), Some(4));
        assert_eq!(src.size(), (test_data::WIDTH, test_data::HEIGHT));
        assert_eq!(src.intrinsics(), ds.intrinsics());
        let mut frame = DepthFrame::new(test_data::WIDTH, test_data::HEIGHT);
        let mut with_detection = 0;
        for i in 0..4 {
            assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
            let f = ds.read_frame("scene_1", i).unwrap();
            assert_eq!(frame.depth_mm(), &f.depth_mm[..], "frame {i}");
            assert_eq!(frame.timestamp_s, f.annotation.timestamp_s, "frame {i}");
            assert_eq!(
                frame.index,
                (f.annotation.timestamp_s * 30.0).round() as u64
            );
            assert_eq!(*frame.intrinsics(), ds.intrinsics());
            let mug = f.annotation.objects[0].instance_id;
            match tight_box(&f.instance_mask, test_data::WIDTH, mug) {
                None => assert!(frame.detections.is_empty()),
                Some(b) => {
                    assert_eq!(frame.detections.len(), 1);
                    let d = frame.detections[0];
                    assert_eq!(d.box_px, b, "frame {i}");
                    assert_eq!(
                        (d.category, d.mask_id, d.track_hint),
                        (Category::Mug, 1, Some(1))
                    );
                    with_detection += 1;
                }
            }
            for (m, g) in frame.detection_mask().iter().zip(&f.instance_mask) {
                assert_eq!(*m == 1, *g == mug);
                assert!(*m == 1 || *m == NO_DETECTION);
            }
        }
        assert!(with_detection >= 3, "{with_detection} of 4 frames");
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::EndOfStream);
        // Without the option, or with a map that names no object of the scene: no detections.
        for d in [
            BopDetections::None,
            BopDetections::FromMasks("7=can".parse().unwrap()),
        ] {
            let mut src = open(&dir, &d).unwrap();
            src.fill(&mut frame).unwrap();
            assert!(frame.detections.is_empty());
            assert!(frame.detection_mask().iter().all(|&m| m == NO_DETECTION));
        }
        std::fs::remove_dir_all(ds.root()).ok();
    }

    #[test]
    fn ground_truth_reads_back_as_written_and_is_our_pose() {
        let (ds, dir) = export("bop_gt", 3);
        let gt = read_ground_truth(&dir).unwrap();
        assert_eq!(gt.len(), 3);
        for (a, (im_id, objects)) in ds.annotations("scene_1").unwrap().iter().zip(&gt) {
            assert_eq!(*im_id, (a.timestamp_s * 30.0).round() as u32);
            assert_eq!(objects.len(), 1);
            let pose = &a.objects[0].pose;
            assert_eq!(objects[0], BopGt::from_pose(1, pose), "bit for bit");
            let (q, t) = objects[0].camera_from_model();
            assert!(
                q.angle_to(&pose.rotation) < 1e-5,
                "{}",
                q.angle_to(&pose.rotation)
            );
            assert!((t - pose.translation_m).norm() < 1e-6);
        }
        // The model is our canonical mesh scaled to the size in mm: a model point maps to the
        // same camera point under the BOP pose as the canonical point under ours.
        let m = Mesh::read(dir.parent().unwrap().join("models/obj_000001.ply")).unwrap();
        let c = Mesh::read(ds.root().join(&ds.info().models[0].mesh)).unwrap();
        let pose = &ds.annotations("scene_1").unwrap()[0].objects[0].pose;
        let (q, t) = gt.values().next().unwrap()[0].camera_from_model();
        for (pm, pc) in m.vertices.iter().zip(&c.vertices).step_by(97) {
            let bop = q * (pm.coords / 1000.0) + t;
            let ours = pose.transform_point(pc).coords;
            assert!((bop - ours).norm() < 1e-5, "{bop} vs {ours}");
        }
        std::fs::remove_dir_all(ds.root()).ok();
    }

    use crate::mesh::Mesh;

    fn edit_json(path: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        edit(&mut v);
        std::fs::write(path, serde_json::to_string(&v).unwrap()).unwrap();
    }

    #[test]
    fn a_depth_image_without_a_camera_entry_and_wrong_types_are_fatal() {
        let (ds, dir) = export("bop_camera_errors", 2);
        let camera = dir.join("scene_camera.json");
        let backup = std::fs::read(&camera).unwrap();
        edit_json(&camera, |v| {
            v.as_object_mut().unwrap().remove("1");
        });
        let err = open(&dir, &BopDetections::None).err().unwrap();
        assert!(!err.is_transient());
        let msg = err.to_string();
        assert!(
            msg.contains(&camera.display().to_string())
                && msg.contains("no entry for image 1")
                && msg.contains("000001.png"),
            "{msg}"
        );
        std::fs::write(&camera, &backup).unwrap();
        edit_json(&camera, |v| v["0"]["depth_scale"] = "1.0".into());
        let msg = open(&dir, &BopDetections::None).err().unwrap().to_string();
        assert!(
            msg.contains(&camera.display().to_string()) && msg.contains("invalid type"),
            "{msg}"
        );
        std::fs::write(&camera, &backup).unwrap();
        edit_json(&camera, |v| v["0"]["depth_scale"] = 0.0.into());
        let msg = open(&dir, &BopDetections::None).err().unwrap().to_string();
        assert!(msg.contains("image 0: depth_scale 0"), "{msg}");
        std::fs::write(&camera, &backup).unwrap();
        // A principal point far off the image would put every pose kilometres away.
        edit_json(&camera, |v| v["0"]["cam_K"][2] = (-1e30).into());
        let msg = open(&dir, &BopDetections::None).err().unwrap().to_string();
        assert!(
            msg.contains("image 0: cam_K") && msg.contains("principal point"),
            "{msg}"
        );
        std::fs::write(&camera, &backup).unwrap();
        // The mask detections need scene_gt.json's entry for every image.
        let gt = dir.join("scene_gt.json");
        edit_json(&gt, |v| {
            v.as_object_mut().unwrap().remove("0");
        });
        assert!(
            open(&dir, &BopDetections::None).is_ok(),
            "not read without detections"
        );
        let msg = open(&dir, &BopDetections::FromMasks(mugs()))
            .err()
            .unwrap()
            .to_string();
        assert!(
            msg.contains(&gt.display().to_string()) && msg.contains("no entry for image 0"),
            "{msg}"
        );
        std::fs::remove_dir_all(ds.root()).ok();
    }

    #[test]
    fn missing_truncated_and_wrongly_sized_images() {
        let (ds, dir) = export("bop_image_errors", 4);
        let mut src = open(&dir, &BopDetections::FromMasks(mugs())).unwrap();
        let ids: Vec<u32> = src.image_ids().collect();
        let truncated = depth_path(&dir, ids[0]);
        let bytes = std::fs::read(&truncated).unwrap();
        std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
        let mask = mask_path(&dir, ids[1], 0);
        std::fs::remove_file(&mask).unwrap();
        let missing = depth_path(&dir, ids[2]);
        std::fs::remove_file(&missing).unwrap();
        let small = depth_path(&dir, ids[3]);
        png::write_l16(&small, 8, 8, &[0; 64], &mut Vec::new(), &mut Vec::new()).unwrap();
        let mut frame = DepthFrame::new(test_data::WIDTH, test_data::HEIGHT);
        // An unreadable depth image skips its frame (transient, named) and leaves `frame` alone.
        let skipped = |src: &mut BopSource, frame: &mut DepthFrame, path: &Path, id: u32| {
            let err = src.fill(frame).unwrap_err();
            assert!(err.is_transient(), "{err}");
            assert!(matches!(err, SourceError::BadFrame { frame, .. } if frame == id as u64));
            assert!(
                err.to_string().contains(&path.display().to_string()),
                "{err}"
            );
            assert!(frame.depth_mm().iter().all(|&d| d == 0), "frame left alone");
        };
        skipped(&mut src, &mut frame, &truncated, ids[0]);
        // A missing mask loses its object on that frame, not the frame: it is counted.
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
        assert_eq!(frame.index, ids[1] as u64);
        let lost = mask_id(0);
        assert!(
            frame.detections.iter().all(|d| d.mask_id != lost),
            "{:?}",
            frame.detections
        );
        assert_eq!(frame.detections_dropped, 1);
        assert!(frame.detection_mask().iter().all(|&m| m != lost));
        frame.depth_mm_mut().fill(0);
        skipped(&mut src, &mut frame, &missing, ids[2]);
        let err = src.fill(&mut frame).unwrap_err();
        assert!(!err.is_transient());
        assert!(err.to_string().contains("8×8"), "{err}");
        std::fs::remove_dir_all(ds.root()).ok();
    }

    #[test]
    fn category_maps_parse_and_print() {
        let m: BopCategoryMap = " 1=mug, 5=Bowl ".parse().unwrap();
        assert_eq!(m.0.len(), 2);
        assert_eq!(m.0[&5], Category::Bowl);
        assert_eq!(m.to_string(), "1=mug,5=bowl");
        for (bad, needle) in [
            ("1", "not `obj_id=category`"),
            ("x=mug", "not `obj_id=category`"),
            ("1=cup", "cup"),
            ("1=mug,1=can", "mapped twice"),
            ("", "no `obj_id=category`"),
        ] {
            let e = bad.parse::<BopCategoryMap>().unwrap_err();
            assert!(e.contains(needle), "{bad}: {e}");
        }
    }
}
