//! Fuzz entry points: every parser of untrusted bytes, each behind one [`Target`], fed arbitrary
//! bytes. A panic, a hang or an allocation out of proportion to the input is a bug; an error is
//! the right answer to garbage.
//!
//! Two drivers call [`run`]: the coverage-guided cargo-fuzz targets in `fuzz/` (one file per
//! target, run by `scripts/fuzz.sh` for as long as one has; libFuzzer's `-rss_limit_mb` and
//! `-malloc_limit_mb` catch the large allocations), and the short mutation pass in this module's
//! tests (stable Rust, no coverage: the corpus in `fuzz/corpus/<target>/` and random mutations
//! of it for `ICAPS_FUZZ_SECONDS` per target, 1 by default), which `cargo test` and CI run. The
//! repository keeps each corpus's seeds (`seed_*`); what the coverage-guided runs add stays in
//! the local folder.
//!
//! The readers that take a path get the bytes as a file in a scratch folder of this process, so
//! the code under test is the code `icaps` runs, files and all.

use crate::Category;
use crate::codebook::{Codebook, CodebookHeader};
use crate::frame::DepthFrame;
use crate::geometry::Intrinsics;
use crate::geometry::rotation_grid::{GridSpec, RotationGrid};
use crate::source::bop::{BopCategoryMap, BopDetections};
use crate::source::depth_format::{RawLayout, convert_to_mm};
use crate::source::raw::{RawFormat, RawSource};
use crate::source::recorded::DepthScale;
use crate::source::{BopSource, DepthSource, Pacing, SourceStatus};
use std::path::{Path, PathBuf};

/// Where one input of a multi-file target ends and the next begins (a byte no text file of
/// these formats contains).
pub const PART_SEPARATOR: u8 = 0xFF;

/// Frames a source target reads at most from one input.
const MAX_FRAMES: usize = 8;

/// The image size of the source targets' frames (a small camera, so a frame is cheap).
const WIDTH: u32 = 16;
const HEIGHT: u32 = 12;

/// One parser of untrusted bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Target {
    /// A depth or mask PNG (`dataset::png`): 16-bit and 8-bit grey.
    Png,
    /// A PLY mesh, ASCII or binary.
    MeshPly,
    /// A Wavefront OBJ mesh.
    MeshObj,
    /// An STL mesh, ASCII or binary.
    MeshStl,
    /// A dataset's `dataset.json` and one scene's `annotations.json` (two parts).
    DatasetJson,
    /// A NOCS `meta.txt`.
    NocsMeta,
    /// A prediction file (JSON lines).
    Predictions,
    /// A TUM `depth.txt`.
    TumDepthList,
    /// A BOP scene: `scene_camera.json`, `scene_gt.json`, `scene_gt_info.json` (three parts),
    /// beside one valid depth image, opened and read as `bop:` does.
    BopScene,
    /// A raw depth dump, opened and read as `raw:` does.
    RawFrames,
    /// A camera's raw buffer (V4L2, OpenNI2): a 6-byte layout (width, height, pitch as
    /// little-endian u16), then the pixels, converted to millimetres.
    DepthBuffer,
    /// `firmware_config/tracker.toml`.
    TrackerToml,
    /// A camera file (`firmware_config/cameras/*.toml`).
    CameraToml,
    /// A model folder's `manifest.toml`.
    ModelManifest,
    /// A codebook cache file.
    CodebookCache,
    /// `--source`, `--sink` and `--detections ros2:` specs, one per line.
    Specs,
    /// A `--detections` file (JSON lines of boxes and RLE masks).
    DetectionFile,
    /// A ROS 2 `PoseStamped` CDR message (what the Zenoh sink's peers decode).
    CdrPose,
    /// A ROS 2 `sensor_msgs/Image` or `sensor_msgs/CameraInfo` CDR message (a bag's depth and
    /// camera), decoded as both.
    CdrImage,
    /// A ROS 2 `vision_msgs/Detection2DArray` CDR message (what `--detections ros2:` takes).
    CdrDetections,
    /// A ROS 2 bag (MCAP), opened and read as `mcap:` does.
    RosBag,
    /// The tabletop labeller's model (`models/tabletop_labels.json`).
    LabelModel,
}

impl Target {
    pub const ALL: [Target; 22] = [
        Target::Png,
        Target::MeshPly,
        Target::MeshObj,
        Target::MeshStl,
        Target::DatasetJson,
        Target::NocsMeta,
        Target::Predictions,
        Target::TumDepthList,
        Target::BopScene,
        Target::RawFrames,
        Target::DepthBuffer,
        Target::TrackerToml,
        Target::CameraToml,
        Target::ModelManifest,
        Target::CodebookCache,
        Target::Specs,
        Target::DetectionFile,
        Target::CdrPose,
        Target::CdrImage,
        Target::CdrDetections,
        Target::RosBag,
        Target::LabelModel,
    ];

    /// The target's name: its cargo-fuzz binary and its corpus folder.
    pub fn name(self) -> &'static str {
        match self {
            Target::Png => "png",
            Target::MeshPly => "mesh_ply",
            Target::MeshObj => "mesh_obj",
            Target::MeshStl => "mesh_stl",
            Target::DatasetJson => "dataset_json",
            Target::NocsMeta => "nocs_meta",
            Target::Predictions => "predictions",
            Target::TumDepthList => "tum_depth_list",
            Target::BopScene => "bop_scene",
            Target::RawFrames => "raw_frames",
            Target::DepthBuffer => "depth_buffer",
            Target::TrackerToml => "tracker_toml",
            Target::CameraToml => "camera_toml",
            Target::ModelManifest => "model_manifest",
            Target::CodebookCache => "codebook_cache",
            Target::Specs => "specs",
            Target::DetectionFile => "detection_file",
            Target::CdrPose => "cdr_pose",
            Target::CdrImage => "cdr_image",
            Target::CdrDetections => "cdr_detections",
            Target::RosBag => "ros_bag",
            Target::LabelModel => "label_model",
        }
    }

    /// The target named `name`.
    pub fn named(name: &str) -> Option<Target> {
        Target::ALL.into_iter().find(|t| t.name() == name)
    }
}

/// Feed `data` to `target`'s parser. Returns whether the parser accepted it (for corpus
/// statistics); panics only where the parser has a bug.
pub fn run(target: Target, data: &[u8]) -> bool {
    let text = || String::from_utf8_lossy(data);
    match target {
        Target::Png => {
            let path = scratch_file(target, "image.png", data);
            let (mut pixels, mut bytes, mut mask) = (Vec::new(), Vec::new(), Vec::new());
            let deep = crate::dataset::png::read_l16(
                &path,
                "depth",
                WIDTH,
                HEIGHT,
                &mut pixels,
                &mut bytes,
            );
            let grey = crate::dataset::png::read_l8(&path, "mask", WIDTH, HEIGHT, &mut mask);
            deep.is_ok() || grey.is_ok()
        }
        Target::MeshPly => crate::mesh::Mesh::read_ply(data, "fuzz.ply").is_ok(),
        Target::MeshObj => crate::mesh::Mesh::read_obj(data, "fuzz.obj").is_ok(),
        Target::MeshStl => crate::mesh::Mesh::read_stl(data, "fuzz.stl").is_ok(),
        Target::DatasetJson => {
            let dir = scratch_dir(target);
            let parts = parts::<2>(data);
            write(&dir.join("dataset.json"), parts[0]);
            let scene = dir.join("scene_1");
            let _ = std::fs::create_dir_all(&scene);
            write(&scene.join("annotations.json"), parts[1]);
            touch_meshes(&dir, parts[0]);
            crate::dataset::Dataset::open(&dir).is_ok()
        }
        Target::NocsMeta => crate::dataset::meta::parse(Path::new("meta.txt"), &text()).is_ok(),
        Target::Predictions => {
            let path = scratch_file(target, "predictions.jsonl", data);
            crate::dataset::prediction::read_predictions(&path).is_ok()
        }
        Target::TumDepthList => {
            crate::source::tum::parse_depth_list(Path::new("depth.txt"), &text()).is_ok()
        }
        Target::BopScene => bop_scene(data),
        Target::RawFrames => {
            let path = scratch_file(target, "frames.raw", data);
            let format = RawFormat {
                intrinsics: camera(),
                scale: DepthScale { mm_per_unit: 1.0 },
                rate_hz: 30.0,
            };
            match RawSource::open(&path, format, Pacing::AsFastAsPossible) {
                Ok(mut source) => read_frames(&mut source),
                Err(_) => false,
            }
        }
        Target::DepthBuffer => depth_buffer(data),
        Target::TrackerToml => {
            crate::config::Config::from_toml(&text(), Path::new("tracker.toml")).is_ok()
        }
        Target::CameraToml => {
            crate::source::camera::CameraConfig::from_toml(&text(), Path::new("camera.toml"))
                .is_ok()
        }
        Target::ModelManifest => {
            let dir = scratch_dir(target);
            write(&dir.join("manifest.toml"), data);
            crate::nn::manifest::Manifest::load(&dir, Category::Mug).is_ok()
        }
        Target::CodebookCache => {
            let path = scratch_file(target, "codebook.bin", data);
            Codebook::load(&path, &codebook_header()).is_ok()
        }
        Target::Specs => {
            let mut any = false;
            for line in text().lines() {
                any |= line
                    .parse::<crate::app::source_spec::SourceSpec>()
                    .is_ok_and(|s| {
                        s.to_string()
                            .parse::<crate::app::source_spec::SourceSpec>()
                            .is_ok()
                    });
                any |= line.parse::<crate::sink::SinkSpec>().is_ok();
                if let Some(rest) = line.strip_prefix("ros2:") {
                    any |= crate::detect::ros2::Ros2InputOptions::parse(
                        rest,
                        &crate::sink::ros2::Ros2Names::default(),
                        crate::sink::ros2::Stamp::Anchored,
                    )
                    .is_ok();
                }
            }
            any
        }
        Target::DetectionFile => {
            let path = scratch_file(target, "detections.jsonl", data);
            crate::detect::file::DetectionFile::read(&path).is_ok()
        }
        Target::CdrPose => crate::ros2::msg::decode_pose_stamped(data).is_ok(),
        Target::CdrImage => {
            let image = crate::ros2::msg::decode_image(data).is_ok();
            crate::ros2::msg::decode_camera_info(data).is_ok() || image
        }
        Target::CdrDetections => crate::ros2::msg::decode_detection2d_array(data)
            .is_ok_and(|a| a.detections.iter().all(|d| d.best().is_some())),
        Target::LabelModel => {
            let path = scratch_file(target, "tabletop_labels.json", data);
            crate::detect::labels::LabelModel::load(&path).is_ok_and(|m| {
                let f =
                    crate::detect::labels::ClusterFeatures([0.0; crate::detect::labels::FEATURES]);
                let _ = m.classify(&f, &Category::ALL);
                true
            })
        }
        Target::RosBag => {
            let path = scratch_file(target, "bag.mcap", data);
            match crate::source::RosbagSource::open(
                &path,
                None,
                None,
                DepthScale::MILLIMETRES,
                Pacing::AsFastAsPossible,
            ) {
                Ok(mut source) => read_frames(&mut source),
                Err(_) => false,
            }
        }
    }
}

/// The camera of the source targets.
fn camera() -> Intrinsics {
    Intrinsics::NOCS_REAL.crop(0.0, 0.0, 40.0, WIDTH, HEIGHT)
}

/// The header the codebook target expects (and its seed was saved with).
pub fn codebook_header() -> CodebookHeader {
    let grid = GridSpec::level(0);
    CodebookHeader {
        category: Category::Can,
        encoder_sha256: "fuzz".into(),
        grid,
        count: RotationGrid::new(grid).len(),
        code_dim: 4,
        crop_px: 16,
        z0: 0.7,
        side_per_size: 0.9,
    }
}

/// A valid codebook cache for [`codebook_header`]: the seed of its target.
pub fn codebook_seed() -> Vec<u8> {
    let header = codebook_header();
    let grid = RotationGrid::new(header.grid);
    let codes = (0..grid.len() * header.code_dim)
        .map(|i| (i % 7) as f32 + 1.0)
        .collect();
    let path = scratch_dir(Target::CodebookCache).join("seed.bin");
    let saved = Codebook::from_codes(header, grid, codes).and_then(|b| b.save(&path));
    match saved {
        Ok(()) => std::fs::read(&path).unwrap_or_default(),
        Err(_) => Vec::new(),
    }
}

/// Valid inputs of `target`, made by the project's own writers where it has them: the seeds of
/// its corpus (`cargo run --example fuzz_seeds` writes them to `fuzz/corpus/`). The dataset
/// target's seed comes from a generated dataset (`fuzz_seeds` makes one), so it is not here.
pub fn seeds(target: Target) -> Vec<Vec<u8>> {
    let p = nalgebra::Point3::new;
    let tetra = crate::mesh::Mesh::new(
        vec![
            p(0.0, 0.0, 0.0),
            p(1.0, 0.0, 0.0),
            p(0.0, 1.0, 0.0),
            p(0.0, 0.0, 1.0),
        ],
        vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    );
    let mesh = |format: &str| -> Vec<u8> {
        let mut out = Vec::new();
        let r = match format {
            "ply_ascii" => tetra.write_ply_to(&mut out, crate::mesh::PlyFormat::Ascii),
            "ply_binary" => {
                tetra.write_ply_to(&mut out, crate::mesh::PlyFormat::BinaryLittleEndian)
            }
            _ => tetra.write_obj_to(&mut out),
        };
        if r.is_err() {
            out.clear();
        }
        out
    };
    let text = |s: &str| s.as_bytes().to_vec();
    match target {
        Target::Png => {
            let dir = scratch_dir(target);
            let (depth, mask) = (dir.join("seed_depth.png"), dir.join("seed_mask.png"));
            let pixels: Vec<u16> = (0..WIDTH * HEIGHT).map(|i| 500 + i as u16).collect();
            let ids: Vec<u8> = (0..WIDTH * HEIGHT).map(|i| (i % 3) as u8).collect();
            let (mut a, mut b) = (Vec::new(), Vec::new());
            let _ = crate::dataset::png::write_l16(&depth, WIDTH, HEIGHT, &pixels, &mut a, &mut b);
            let _ = crate::dataset::png::write_grey(
                &mask,
                WIDTH,
                HEIGHT,
                &ids,
                image::ExtendedColorType::L8,
                &mut b,
            );
            [depth, mask]
                .iter()
                .filter_map(|p| std::fs::read(p).ok())
                .collect()
        }
        Target::MeshPly => vec![mesh("ply_ascii"), mesh("ply_binary")],
        Target::MeshObj => vec![mesh("obj")],
        Target::MeshStl => vec![
            text(
                "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0 1 0\nvertex 0 0 1\nendloop\nendfacet\nendsolid t\n",
            ),
            {
                let tris: [[f32; 9]; 2] = [
                    [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
                    [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                ];
                let mut b = vec![0u8; 80];
                b.extend(2u32.to_le_bytes());
                for t in tris {
                    b.extend([0u8; 12]);
                    for v in t {
                        b.extend(v.to_le_bytes());
                    }
                    b.extend([0u8; 2]);
                }
                b
            },
        ],
        Target::DatasetJson => Vec::new(),
        Target::NocsMeta => vec![text(
            "1 6 mug_brown_starbucks_norm\n2 1 bottle_red_stanford_norm\n\n3 0 table\n",
        )],
        Target::Predictions => vec![text(concat!(
            r#"{"sequence":"scene_3","frame":17,"track_id":2,"category":"mug","rotation_wxyz":[1,0,0,0],"translation_m":[0.1,0.2,0.9],"extents_m":[0.1,0.12,0.09],"size_m":0.19,"latent":[0.5,-0.25],"shape_ply":"shapes/a.ply","time_ms":12.5}"#,
            "\n",
            r#"{"sequence":"scene_3","frame":18,"track_id":2,"category":"mug","rotation_wxyz":[0.9238795,0,0.3826834,0],"translation_m":[0.1,0.2,0.9],"extents_m":[0.1,0.12,0.09],"size_m":0.19}"#,
            "\n"
        ))],
        Target::TumDepthList => vec![text(
            "# depth maps\n# file: 'x.bag'\n# timestamp filename\n1305031102.160407 depth/1305031102.160407.png\n1305031102.194330 depth/1305031102.194330.png\n",
        )],
        Target::BopScene => {
            let mut b = text(
                r#"{"0": {"cam_K": [20.0, 0.0, 7.5, 0.0, 20.0, 5.5, 0.0, 0.0, 1.0], "depth_scale": 1.0}}"#,
            );
            b.push(PART_SEPARATOR);
            b.extend(text(r#"{"0": [{"cam_R_m2c": [1,0,0,0,1,0,0,0,1], "cam_t_m2c": [0,0,800], "obj_id": 1}]}"#));
            b.push(PART_SEPARATOR);
            b.extend(text(r#"{"0": [{"bbox_visib": [4, 3, 6, 5], "px_count_visib": 30, "visib_fract": 1.0}]}"#));
            vec![b]
        }
        Target::RawFrames => {
            let frame: Vec<u8> = (0..WIDTH * HEIGHT)
                .flat_map(|i| (700 + i as u16).to_le_bytes())
                .collect();
            vec![[frame.clone(), frame].concat()]
        }
        Target::DepthBuffer => {
            let mut b = Vec::new();
            for v in [8u16, 4, 20] {
                b.extend(v.to_le_bytes());
            }
            b.extend((0..40u16).flat_map(|i| (900 + i).to_le_bytes()));
            vec![b]
        }
        Target::TrackerToml => vec![text(include_str!("../firmware_config/tracker.toml"))],
        Target::CameraToml => vec![
            text(include_str!(
                "../firmware_config/cameras/primesense_640x480.toml"
            )),
            text(include_str!(
                "../firmware_config/cameras/tum_freiburg1.toml"
            )),
        ],
        Target::ModelManifest => vec![text(include_str!("../models/mug/manifest.toml"))],
        Target::CodebookCache => vec![codebook_seed()],
        Target::Specs => vec![text(
            "synthetic:7\ndataset:out/smoke#scene_2\ntum:rec\nbop:b#000001\nraw:f.raw\nv4l:/dev/video0\nopenni:\nudp:127.0.0.1:9870\njsonl:p.jsonl\ntum:dir\nzenoh:tcp/127.0.0.1:7447\nmcap:run.mcap#/camera/depth/image_rect_raw\nros2:/detector/detections@tcp/127.0.0.1:7447\n",
        )],
        Target::DetectionFile => vec![text(concat!(
            r#"{"frame":0,"timestamp_s":0.0,"detections":[{"category":"mug","score":0.9,"bbox_px":[1,0,3,2],"track_id":4,"mask_rle":{"size":[2,4],"counts":[2,2,4]}}]}"#,
            "\n",
            r#"{"frame":1,"detections":[{"category":"can","score":0.5,"bbox_px":[0,0,2,2],"mask_rle":{"size":[2,4],"counts":"224"}},{"category":"can","score":0.5,"bbox_px":[0,0,2,2],"mask_png":"m.png"}]}"#,
            "\n"
        ))],
        Target::CdrPose => {
            let pose = crate::ros2::msg::PoseStamped {
                stamp: crate::ros2::msg::RosTime {
                    sec: 12,
                    nanosec: 500_000_000,
                },
                frame_id: "camera",
                position: [0.1, 0.2, 0.9],
                orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            };
            let mut out = Vec::new();
            crate::ros2::msg::encode_pose_stamped(&pose, &mut out);
            vec![out]
        }
        Target::CdrImage => {
            let stamp = crate::ros2::msg::RosTime { sec: 3, nanosec: 7 };
            let mut image = Vec::new();
            crate::ros2::msg::encode_image(
                &crate::ros2::msg::Image {
                    stamp,
                    frame_id: "camera",
                    height: 2,
                    width: 2,
                    encoding: "16UC1",
                    is_bigendian: false,
                    step: 4,
                    data: &[0x58, 0x02, 0x5b, 0x02, 0, 0, 0x60, 0x02],
                },
                &mut image,
            );
            let mut info = Vec::new();
            crate::ros2::msg::encode_pinhole_camera_info(
                stamp,
                "camera",
                2,
                2,
                [2.0, 2.0, 0.5, 0.5],
                &mut info,
            );
            vec![image, info]
        }
        Target::CdrDetections => {
            use crate::ros2::msg::{
                BoundingBox2D, Detection2D, Detection2DArray, Hypothesis, Pose,
            };
            let stamp = crate::ros2::msg::RosTime { sec: 3, nanosec: 7 };
            let hypothesis = |class_id, score| Hypothesis {
                class_id,
                score,
                pose: Pose {
                    position: [0.0; 3],
                    orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
                },
            };
            let detection = |results, id| Detection2D {
                stamp,
                frame_id: "camera",
                results,
                bbox: BoundingBox2D {
                    center: [8.0, 6.0],
                    theta: 0.1,
                    size: [4.0, 3.0],
                },
                id,
            };
            let array = Detection2DArray {
                stamp,
                frame_id: "camera",
                detections: vec![
                    detection(vec![hypothesis("mug", 0.9)], "4"),
                    detection(vec![hypothesis("bowl", 0.2), hypothesis("can", 0.6)], ""),
                ],
            };
            let mut out = Vec::new();
            crate::ros2::msg::encode_detection2d_array(&array, &mut out);
            vec![out]
        }
        // Bags of two independent writers (tests/fixtures/ros2, scripts/make_ros2_bags.py):
        // lz4 chunks, and zstd chunks with frames dropped, reordered and repeated.
        Target::LabelModel => vec![text(include_str!("../models/tabletop_labels.json"))],
        Target::RosBag => vec![
            include_bytes!("../tests/fixtures/ros2/mcap_lz4_16uc1.mcap").to_vec(),
            include_bytes!("../tests/fixtures/ros2/mcap_dropped_reordered.mcap").to_vec(),
        ],
    }
}

/// A BOP scene from three parts beside one valid depth image, read frame by frame.
fn bop_scene(data: &[u8]) -> bool {
    let dir = scratch_dir(Target::BopScene);
    let parts = parts::<3>(data);
    for (name, part) in ["scene_camera.json", "scene_gt.json", "scene_gt_info.json"]
        .iter()
        .zip(parts)
    {
        write(&dir.join(name), part);
    }
    let depth = dir.join("depth");
    let image = depth.join("000000.png");
    if !image.is_file() {
        let _ = std::fs::create_dir_all(&depth);
        let pixels = vec![800u16; (WIDTH * HEIGHT) as usize];
        let _ = crate::dataset::png::write_l16(
            &image,
            WIDTH,
            HEIGHT,
            &pixels,
            &mut Vec::new(),
            &mut Vec::new(),
        );
    }
    let mugs: BopCategoryMap = match "1=mug".parse() {
        Ok(m) => m,
        Err(_) => return false,
    };
    match BopSource::open(
        &dir,
        &BopDetections::FromMasks(mugs),
        30.0,
        Pacing::AsFastAsPossible,
    ) {
        Ok(mut source) => read_frames(&mut source),
        Err(_) => false,
    }
}

/// Read up to [`MAX_FRAMES`] frames of the source's own size; whether any was read.
fn read_frames(source: &mut dyn DepthSource) -> bool {
    let (w, h) = source.size();
    if w == 0 || h == 0 || w > 4096 || h > 4096 {
        return false;
    }
    let mut frame = DepthFrame::new(w, h);
    let mut read = false;
    for _ in 0..MAX_FRAMES {
        match source.fill(&mut frame) {
            Ok(SourceStatus::Frame) => read = true,
            Ok(SourceStatus::EndOfStream) => break,
            Err(e) if e.is_transient() => {}
            Err(_) => break,
        }
    }
    read
}

/// A camera buffer: a 6-byte layout, then the pixels.
fn depth_buffer(data: &[u8]) -> bool {
    let Some((head, raw)) = data.split_at_checked(6) else {
        return false;
    };
    let u16_at = |i: usize| u16::from_le_bytes([head[i], head[i + 1]]);
    // Small images only: the cost of a conversion is its output's size.
    let layout = RawLayout {
        width: u32::from(u16_at(0) % 64),
        height: u32::from(u16_at(2) % 64),
        bytes_per_line: usize::from(u16_at(4)),
    };
    let mut out = vec![0u16; layout.width as usize * layout.height as usize];
    let unit_m = [0.001, 0.000_125, 0.0002, 1.0, 0.0, -1.0, f32::NAN][usize::from(head[0]) % 7];
    convert_to_mm(raw, layout, unit_m, &mut out).is_ok()
}

/// Make an empty file for each mesh `dataset.json` names (`models[].mesh`, relative paths
/// inside the folder only), so the reader goes past its check that they exist.
fn touch_meshes(dir: &Path, dataset_json: &[u8]) {
    let Ok(json) = serde_json::from_slice::<serde_json::Value>(dataset_json) else {
        return;
    };
    let meshes = json["models"].as_array().into_iter().flatten();
    for mesh in meshes.filter_map(|m| m["mesh"].as_str()).take(8) {
        let rel = Path::new(mesh);
        let inside = rel
            .components()
            .all(|c| matches!(c, std::path::Component::Normal(_)));
        if inside && !mesh.is_empty() {
            let path = dir.join(rel);
            if let Some(parent) = path.parent() {
                let _ = std::fs::create_dir_all(parent);
            }
            if !path.exists() {
                write(&path, b"");
            }
        }
    }
}

/// `data` cut at [`PART_SEPARATOR`] into `N` parts (missing ones empty, the last keeps the
/// rest).
fn parts<const N: usize>(data: &[u8]) -> [&[u8]; N] {
    let mut out = [&data[..0]; N];
    let mut rest = data;
    for (i, slot) in out.iter_mut().enumerate() {
        if i + 1 == N {
            *slot = rest;
            break;
        }
        match rest.iter().position(|&b| b == PART_SEPARATOR) {
            Some(at) => {
                *slot = &rest[..at];
                rest = &rest[at + 1..];
            }
            None => {
                *slot = rest;
                rest = &rest[rest.len()..];
            }
        }
    }
    out
}

/// This process's scratch folder for `target` (made once, reused by every input).
fn scratch_dir(target: Target) -> PathBuf {
    let dir = std::env::temp_dir()
        .join(format!("icaps-fuzz-{}", std::process::id()))
        .join(target.name());
    if !dir.is_dir() {
        let _ = std::fs::create_dir_all(&dir);
    }
    dir
}

fn scratch_file(target: Target, name: &str, data: &[u8]) -> PathBuf {
    let path = scratch_dir(target).join(name);
    write(&path, data);
    path
}

/// Write a scratch file; a failure shows as the parser's missing-file error.
fn write(path: &Path, data: &[u8]) {
    let _ = std::fs::write(path, data);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use std::time::{Duration, Instant};

    /// The corpus of `target`: its seeds, and what local coverage-guided runs kept.
    fn corpus(target: Target) -> Vec<Vec<u8>> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("fuzz/corpus")
            .join(target.name());
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        files.iter().map(|p| std::fs::read(p).unwrap()).collect()
    }

    /// Bytes that break parsers: numbers at and past their types' limits, non-numbers.
    const TOKENS: [&[u8]; 14] = [
        b"0",
        b"-1",
        b"4294967295",
        b"18446744073709551616",
        b"1e300",
        b"-1e30",
        b"nan",
        b"inf",
        b"\"\"",
        b"[]",
        b"{}",
        b"\n",
        b"\xff",
        b"\0\0\0\0",
    ];

    /// One random mutation of `input` (byte flips, cut, duplicate, token, splice).
    fn mutate(rng: &mut Rng, input: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
        let mut b = input.to_vec();
        for _ in 0..1 + rng.below(4) {
            let at = rng.below(b.len() + 1);
            match rng.below(6) {
                0 if !b.is_empty() => {
                    let i = at.min(b.len() - 1);
                    b[i] ^= 1 << rng.below(8);
                }
                1 => b.truncate(at),
                2 => {
                    let end = (at + rng.below(64)).min(b.len());
                    let piece = b[at..end].to_vec();
                    b.splice(at..at, piece);
                }
                3 => {
                    let t = TOKENS[rng.below(TOKENS.len())];
                    let end = (at + rng.below(8)).min(b.len());
                    b.splice(at..end, t.iter().copied());
                }
                4 if !others.is_empty() => {
                    let o = &others[rng.below(others.len())];
                    let from = rng.below(o.len() + 1);
                    b.truncate(at);
                    b.extend_from_slice(&o[from..]);
                }
                _ => {
                    let end = (at + rng.below(16)).min(b.len());
                    b.drain(at..end);
                }
            }
        }
        b
    }

    #[test]
    fn every_target_takes_its_corpus_and_mutations_of_it_without_a_panic() {
        let per_target = Duration::from_secs_f64(
            std::env::var("ICAPS_FUZZ_SECONDS")
                .ok()
                .and_then(|s| s.parse().ok())
                .unwrap_or(1.0),
        );
        for target in Target::ALL {
            assert_eq!(Target::named(target.name()), Some(target));
            let seeds = corpus(target);
            assert!(!seeds.is_empty(), "{}: no corpus", target.name());
            // A corpus without one accepted input would fuzz only the first checks.
            let accepted = seeds.iter().filter(|s| run(target, s)).count();
            assert!(accepted > 0, "{}: no seed is accepted", target.name());
            let mut rng = Rng::new(target as u64 + 1);
            let start = Instant::now();
            let mut runs = 0u64;
            while start.elapsed() < per_target || runs < 50 {
                let seed = &seeds[rng.below(seeds.len())];
                run(target, &mutate(&mut rng, seed, &seeds));
                runs += 1;
            }
            eprintln!(
                "fuzz {}: {} seeds ({accepted} accepted), {runs} mutations",
                target.name(),
                seeds.len()
            );
        }
    }

    #[test]
    fn parts_split_at_the_separator() {
        let p = parts::<3>(b"a\xffbc\xffd\xffe");
        assert_eq!(p, [&b"a"[..], b"bc", b"d\xffe"]);
        let p = parts::<3>(b"only");
        assert_eq!(p, [&b"only"[..], b"", b""]);
    }
}
