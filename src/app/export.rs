//! `icaps export`: one scene of a dataset in our layout written as a TUM RGB-D style folder, a
//! BOP scene, a raw 16-bit dump or a ROS 2 bag, so every recorded-stream source can be tested (and users
//! can hand our data to tools that read those layouts).
//!
//! - `tum`: `OUT/depth.txt`, `OUT/depth/<timestamp>.png` at TUM's 5000 units per metre,
//!   `OUT/camera.toml`. Replay: `tum:OUT`.
//! - `bop`: the scene in `OUT/<NNNNNN>/` (`NNNNNN` the number of `scene_N`), depth in mm, the
//!   visible masks from our instance masks, `scene_gt.json` in BOP conventions: the model frame
//!   is our canonical frame scaled to the object's size in millimetres, and the models are
//!   written so in `OUT/models/obj_NNNNNN.ply` (obj ids number the dataset's models from 1).
//!   Image ids are `round(timestamp · rate)`, so dropped frames stay gaps. Replay:
//!   `bop:OUT#N` with the category map printed (`1=mug,…`) and the dataset's rate.
//! - `raw`: `OUT/depth.raw` (mm) and `OUT/camera.toml`. Replay: `raw:OUT/depth.raw` at the
//!   dataset's rate.
//! - `mcap`: `OUT` a single-file ROS 2 bag (MCAP): `16UC1` depth on
//!   `/camera/depth/image_rect_raw` and its `CameraInfo` on `/camera/depth/camera_info`, each
//!   stamped with the frame's time. Replay: `mcap:OUT`.
//! - `detections`: `OUT` a file of the scene's detections in the `--detections` format
//!   ([`crate::detect::file`]): per frame its index, time, boxes and masks as COCO runs. With
//!   a depth-only export (`tum`, `raw`, `mcap`) it stands for a robot's own 2D detector.

use crate::Error;
use crate::dataset::Dataset;
use crate::detect::file::encode_runs;
use crate::mesh::Mesh;
use crate::source::bop::{BopCategoryMap, BopGt, BopObject, BopWriter};
use crate::source::raw::RawWriter;
use crate::source::recorded::{DepthScale, write_camera_file};
use crate::source::rosbag::{BagTopics, RosbagWriter};
use crate::source::tum::{TUM_UNITS_PER_M, TumWriter};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// The layouts `icaps export` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExportFormat {
    Tum,
    Bop,
    Raw,
    Mcap,
    Detections,
}

impl FromStr for ExportFormat {
    type Err = Error;

    fn from_str(s: &str) -> crate::Result<Self> {
        match s {
            "tum" => Ok(ExportFormat::Tum),
            "bop" => Ok(ExportFormat::Bop),
            "raw" => Ok(ExportFormat::Raw),
            "mcap" => Ok(ExportFormat::Mcap),
            "detections" => Ok(ExportFormat::Detections),
            other => Err(Error::Usage(format!(
                "export format is tum, bop, raw, mcap or detections, not `{other}`"
            ))),
        }
    }
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSummary {
    pub frames: u32,
    /// Pixels written as 0 (no data) because their depth did not fit the format's 16 bits.
    pub clipped_px: u64,
    /// The `--source` spec that replays it.
    pub source: String,
    /// Options to give beside it (`--rate-hz 30 --bop-categories 1=mug`), possibly empty.
    pub options: String,
}

/// Export `scene` of the dataset at `dataset` into `out` as `format`.
///
/// # Errors
/// The dataset or scene cannot be read, or a file cannot be written (the error names it).
pub fn run(
    dataset: &Path,
    scene: &str,
    format: ExportFormat,
    out: &Path,
) -> crate::Result<ExportSummary> {
    let ds = Dataset::open(dataset)?;
    match format {
        ExportFormat::Tum => tum(&ds, scene, out),
        ExportFormat::Bop => bop(&ds, scene, out),
        ExportFormat::Raw => raw(&ds, scene, out),
        ExportFormat::Mcap => mcap(&ds, scene, out),
        ExportFormat::Detections => detections(&ds, scene, out),
    }
}

/// The frames of `scene` (fails early for an unknown scene).
fn frame_count(ds: &Dataset, scene: &str) -> crate::Result<u32> {
    Ok(ds.annotations(scene)?.len() as u32)
}

/// Write `scene` as a TUM RGB-D style folder `out`.
///
/// # Errors
/// As [`run`].
pub fn tum(ds: &Dataset, scene: &str, out: &Path) -> crate::Result<ExportSummary> {
    let n = frame_count(ds, scene)?;
    let mut w = TumWriter::create(out, ds.intrinsics(), DepthScale::per_metre(TUM_UNITS_PER_M))?;
    let mut frame = ds.empty_frame();
    for i in 0..n {
        ds.read_frame_into(scene, i, &mut frame)?;
        w.write_frame(frame.annotation.timestamp_s, &frame.depth_mm)?;
    }
    let (frames, clipped_px) = w.finish()?;
    Ok(ExportSummary {
        frames,
        clipped_px,
        source: format!("tum:{}", out.display()),
        options: String::new(),
    })
}

/// Write `scene` as a raw dump `out/depth.raw` (mm) with `out/camera.toml`.
///
/// # Errors
/// As [`run`].
pub fn raw(ds: &Dataset, scene: &str, out: &Path) -> crate::Result<ExportSummary> {
    let n = frame_count(ds, scene)?;
    std::fs::create_dir_all(out).map_err(|source| Error::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let k = ds.intrinsics();
    let path = out.join("depth.raw");
    let mut w = RawWriter::create(&path, k.pixel_count(), DepthScale::MILLIMETRES)?;
    let mut frame = ds.empty_frame();
    for i in 0..n {
        ds.read_frame_into(scene, i, &mut frame)?;
        w.write_frame(&frame.depth_mm)?;
    }
    let (frames, clipped_px) = w.finish()?;
    write_camera_file(
        &out.join("camera.toml"),
        &k,
        1.0,
        "The camera of depth.raw (written by icaps export): little-endian u16, millimetres.",
    )?;
    Ok(ExportSummary {
        frames: frames as u32,
        clipped_px,
        source: format!("raw:{}", path.display()),
        options: format!("--rate-hz {}", ds.info().rate_hz),
    })
}

/// Write `scene` as a single-file ROS 2 bag `out`.
///
/// # Errors
/// As [`run`].
pub fn mcap(ds: &Dataset, scene: &str, out: &Path) -> crate::Result<ExportSummary> {
    let n = frame_count(ds, scene)?;
    super::create_parent_dir(out)?;
    let mut w = RosbagWriter::create(out, ds.intrinsics(), BagTopics::default())?;
    let mut frame = ds.empty_frame();
    for i in 0..n {
        ds.read_frame_into(scene, i, &mut frame)?;
        w.write_frame(frame.annotation.timestamp_s, &frame.depth_mm)?;
    }
    let frames = w.finish()?;
    Ok(ExportSummary {
        frames,
        clipped_px: 0,
        source: format!("mcap:{}", out.display()),
        options: String::new(),
    })
}

/// Write the detections of `scene` as a `--detections` file `out`.
///
/// # Errors
/// As [`run`].
pub fn detections(ds: &Dataset, scene: &str, out: &Path) -> crate::Result<ExportSummary> {
    let n = frame_count(ds, scene)?;
    let k = ds.intrinsics();
    let (w, h) = (k.width as usize, k.height as usize);
    let mut text = String::new();
    let mut frame = ds.empty_frame();
    for i in 0..n {
        ds.read_frame_into(scene, i, &mut frame)?;
        let a = &frame.annotation;
        let dets: Vec<serde_json::Value> = a
            .detections
            .iter()
            .map(|d| {
                let mut v = serde_json::json!({
                    "category": d.category.name(),
                    "score": d.score,
                    "bbox_px": d.box_px,
                    "mask_rle": {
                        "size": [h, w],
                        "counts": encode_runs(&frame.detection_mask, w, h, d.mask_id),
                    },
                });
                if let Some(t) = d.track_hint {
                    v["track_id"] = t.into();
                }
                v
            })
            .collect();
        let line =
            serde_json::json!({"frame": i, "timestamp_s": a.timestamp_s, "detections": dets});
        text.push_str(&line.to_string());
        text.push('\n');
    }
    super::create_parent_dir(out)?;
    crate::dataset::write_atomically(out, text.as_bytes())?;
    Ok(ExportSummary {
        frames: n,
        clipped_px: 0,
        source: format!("--detections {}", out.display()),
        options: String::new(),
    })
}

/// The BOP scene number of our scene `scene_N` (1 for other names).
fn bop_scene_id(scene: &str) -> u32 {
    scene
        .strip_prefix("scene_")
        .and_then(|n| n.parse().ok())
        .unwrap_or(1)
}

/// Write `scene` as BOP scene `out/<NNNNNN>/` with the models in `out/models/`.
///
/// # Errors
/// As [`run`]; also `Usage` when two frames fall on the same image id (timestamps closer
/// than one frame period).
pub fn bop(ds: &Dataset, scene: &str, out: &Path) -> crate::Result<ExportSummary> {
    let n = frame_count(ds, scene)?;
    let info = ds.info();
    // obj ids number the dataset's models from 1, in `dataset.json` order.
    let obj_ids: BTreeMap<&str, u32> = info
        .models
        .iter()
        .enumerate()
        .map(|(i, m)| (m.name.as_str(), i as u32 + 1))
        .collect();
    let models = out.join("models");
    std::fs::create_dir_all(&models).map_err(|source| Error::Io {
        path: models.clone(),
        source,
    })?;
    let mut categories = BopCategoryMap::default();
    for (i, m) in info.models.iter().enumerate() {
        let mut mesh = Mesh::read(ds.root().join(&m.mesh))?;
        let mm = 1000.0 * m.size_m;
        mesh.map_vertices(|p| p * mm);
        mesh.write_ply(models.join(format!("obj_{:06}.ply", i + 1)))?;
        categories.0.insert(i as u32 + 1, m.category);
    }
    let scene_id = bop_scene_id(scene);
    let dir: PathBuf = out.join(format!("{scene_id:06}"));
    let mut w = BopWriter::create(&dir)?;
    let k = ds.intrinsics();
    let rate = info.rate_hz as f64;
    let mut frame = ds.empty_frame();
    let mut last_id = None;
    let mut objects = Vec::new();
    for i in 0..n {
        ds.read_frame_into(scene, i, &mut frame)?;
        let a = &frame.annotation;
        let im_id = (a.timestamp_s * rate).round() as u32;
        if last_id.is_some_and(|last| im_id <= last) {
            return Err(Error::Usage(format!(
                "{scene} frame {i}: timestamp {} s falls on image id {im_id} at {rate} Hz, \
                 as the frame before",
                a.timestamp_s
            )));
        }
        last_id = Some(im_id);
        objects.clear();
        for o in &a.objects {
            let obj_id = obj_ids.get(o.model.as_str()).copied().ok_or_else(|| {
                Error::Usage(format!(
                    "{scene} frame {i}: model `{}` is not in dataset.json",
                    o.model
                ))
            })?;
            objects.push(BopObject {
                instance_id: o.instance_id,
                gt: BopGt::from_pose(obj_id, &o.pose),
                visib_fract: o.visible_fraction,
            });
        }
        w.write_frame(im_id, &k, &frame.depth_mm, &frame.instance_mask, &objects)?;
    }
    let frames = w.finish()? as u32;
    Ok(ExportSummary {
        frames,
        clipped_px: 0,
        source: format!("bop:{}#{scene_id}", out.display()),
        options: if categories.0.is_empty() {
            format!("--rate-hz {}", info.rate_hz)
        } else {
            format!("--rate-hz {} --bop-categories {categories}", info.rate_hz)
        },
    })
}
