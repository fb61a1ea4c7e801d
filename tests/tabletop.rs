//! The tabletop detector on generated scenes (the synth275 recipe: 3 targets of rotating
//! categories, 1–3 distractors, both noise models, the NOCS camera at 640×480).
//!
//! "Unoccluded" is taken from the ground truth: a target whose visible pixels are at least 95 %
//! of its unoccluded render (`visible_fraction ≥ 0.95`, the renderer's own count) and at least
//! 1,000 pixels (so the object is in view, not clipped to a sliver by the image border).

use icaps::Category;
use icaps::dataset::annotation::FrameData;
use icaps::detect::{Outcome, Plane, Selection, TabletopDetector, TabletopParams};
use icaps::frame::{DepthFrame, NO_DETECTION};
use icaps::world::scene::SceneGenerator;
use icaps::world::suite::SuiteSpec;
use nalgebra::Vector3;

/// IoU of the pixels where `a == ia` and where `b == ib`.
fn iou(a: &[u8], ia: u8, b: &[u8], ib: u8) -> f32 {
    let (mut inter, mut union) = (0u32, 0u32);
    for (&x, &y) in a.iter().zip(b) {
        let (p, q) = (x == ia, y == ib);
        inter += (p && q) as u32;
        union += (p || q) as u32;
    }
    if union == 0 { 0.0 } else { inter as f32 / union as f32 }
}

/// The table plane z = 0 of the world, in the camera frame of `data`.
fn true_plane(data: &FrameData) -> Plane {
    let cw = &data.annotation.camera_from_world;
    let n = cw.rotation * Vector3::z();
    Plane::from_point_normal(&cw.translation_m, &n).expect("camera above the table")
}

fn frame_of(data: &FrameData, k: icaps::geometry::Intrinsics) -> DepthFrame {
    let mut f = DepthFrame::new(data.width, data.height);
    f.set_intrinsics(k).unwrap();
    f.copy_depth(&data.depth_mm).unwrap();
    f.index = data.annotation.frame as u64;
    f
}

fn median(v: &mut [f32]) -> f32 {
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

#[test]
fn unoccluded_targets_are_proposed_with_iou_at_least_0_7() {
    let mut suite = SuiteSpec::named("synth275").unwrap();
    suite.frames_per_scene = 21;
    let specs = suite.scene_specs();
    let mut ious: [Vec<f32>; 6] = Default::default();
    let mut worst_normal_deg = 0.0f32;
    let mut worst_offset_m = 0.0f32;
    let mut failures = Vec::new();
    for (j, spec) in specs.into_iter().enumerate() {
        let k = spec.intrinsics;
        let mut generator = SceneGenerator::new(spec).unwrap();
        let mut detector = TabletopDetector::new(TabletopParams::default(), k.width, k.height).unwrap();
        let mut data = FrameData::empty();
        while generator.next_frame(&mut data).unwrap() {
            let mut frame = frame_of(&data, k);
            let outcome = detector
                .detect(&mut frame, Selection::Category(Category::Mug))
                .unwrap();
            assert!(matches!(outcome, Outcome::Detected { .. }), "scene {j} frame {}: {outcome}", data.annotation.frame);
            let plane = detector.plane().unwrap();
            let truth = true_plane(&data);
            if plane.angle_deg(&truth) > 1.5 || (plane.offset_m - truth.offset_m).abs() > 0.008 {
                eprintln!("PLANE scene {j} frame {}: {:.2}° {:.1} mm {outcome}", data.annotation.frame, plane.angle_deg(&truth), (plane.offset_m - truth.offset_m) * 1e3);
            }
            worst_normal_deg = worst_normal_deg.max(plane.angle_deg(&truth));
            worst_offset_m = worst_offset_m.max((plane.offset_m - truth.offset_m).abs());
            if data.annotation.frame % 5 != 0 {
                continue;
            }
            for o in &data.annotation.objects {
                if o.visible_fraction < 0.95 || o.visible_px < 1000 {
                    continue;
                }
                let best = frame
                    .detections
                    .iter()
                    .map(|d| iou(&data.instance_mask, o.instance_id, frame.detection_mask(), d.mask_id))
                    .fold(0.0f32, f32::max);
                ious[o.category.index()].push(best);
                if best < 0.7 {
                    if let Ok(dir) = std::env::var("DBG") {
                        let mut hist = std::collections::BTreeMap::new();
                        let mut ids = std::collections::BTreeMap::new();
                        for (i, &m) in data.instance_mask.iter().enumerate() {
                            if m == o.instance_id {
                                *hist.entry(format!("{:?}", detector.pixel_classes()[i])).or_insert(0) += 1;
                                *ids.entry(detector.proposal_mask()[i]).or_insert(0) += 1;
                            }
                        }
                        eprintln!("{} f{} {}: {hist:?} {ids:?} z={:.2}", j, data.annotation.frame, o.category, o.pose.translation_m.z);
                        let c = icaps::app::detect::picture(&data.depth_mm, &k, &detector, "dbg");
                        let mut g = icaps::viz::overlay::depth_canvas(k.width, k.height, &data.depth_mm);
                        icaps::viz::overlay::draw_mask(&mut g, &data.instance_mask, 0.4);
                        g.save_png(std::path::Path::new(&format!("{dir}/s{j}_f{}_{}_gt.png", data.annotation.frame, o.category))).unwrap();
                        c.save_png(std::path::Path::new(&format!("{dir}/s{j}_f{}_{}.png", data.annotation.frame, o.category))).unwrap();
                    }
                    failures.push(format!(
                        "scene {j} frame {} {} ({} px): IoU {best:.3}",
                        data.annotation.frame, o.category, o.visible_px
                    ));
                }
            }
        }
    }
    for c in Category::ALL {
        let v = &mut ious[c.index()];
        assert!(v.len() >= 3, "{c}: only {} unoccluded views", v.len());
        let min = v.iter().copied().fold(1.0f32, f32::min);
        eprintln!("{c:7} n={:3} median IoU {:.3} min {:.3}", v.len(), median(v), min);
    }
    eprintln!("plane: worst normal error {worst_normal_deg:.2}°, offset {:.1} mm", worst_offset_m * 1e3);
    assert!(failures.is_empty(), "{} below 0.7:\n{}", failures.len(), failures.join("\n"));
    assert!(worst_normal_deg < 3.0, "normal error {worst_normal_deg}°");
    assert!(worst_offset_m < 0.01, "offset error {worst_offset_m} m");
    let _ = NO_DETECTION;
}
