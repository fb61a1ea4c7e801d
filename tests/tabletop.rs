//! The tabletop detector on generated scenes (the synth275 recipe: 3 targets of rotating
//! categories, 1–3 distractors, both noise models, the NOCS camera at 640×480).
//!
//! "Unoccluded" is taken from the ground truth: a target whose visible pixels are at least 95 %
//! of its unoccluded render (`visible_fraction ≥ 0.95`, the renderer's own count) and at least
//! 1,000 pixels (so the object is in view, not clipped to a sliver by the image border).

use icaps::Category;
use icaps::dataset::annotation::FrameData;
use icaps::detect::{Outcome, Plane, Selection, TabletopDetector, TabletopParams};
use icaps::frame::DepthFrame;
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
    if union == 0 {
        0.0
    } else {
        inter as f32 / union as f32
    }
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
        let mut detector =
            TabletopDetector::new(TabletopParams::default(), k.width, k.height).unwrap();
        let mut data = FrameData::empty();
        while generator.next_frame(&mut data).unwrap() {
            let mut frame = frame_of(&data, k);
            let outcome = detector
                .detect(&mut frame, Selection::Category(Category::Mug))
                .unwrap();
            assert!(
                matches!(outcome, Outcome::Detected { .. }),
                "scene {j} frame {}: {outcome}",
                data.annotation.frame
            );
            let plane = detector.plane().unwrap();
            let truth = true_plane(&data);
            worst_normal_deg = worst_normal_deg.max(plane.angle_deg(&truth));
            worst_offset_m = worst_offset_m.max((plane.offset_m - truth.offset_m).abs());
            if !data.annotation.frame.is_multiple_of(5) {
                continue;
            }
            for o in &data.annotation.objects {
                if o.visible_fraction < 0.95 || o.visible_px < 1000 {
                    continue;
                }
                let best = frame
                    .detections
                    .iter()
                    .map(|d| {
                        iou(
                            &data.instance_mask,
                            o.instance_id,
                            frame.detection_mask(),
                            d.mask_id,
                        )
                    })
                    .fold(0.0f32, f32::max);
                ious[o.category.index()].push(best);
                if best < 0.7 {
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
        eprintln!(
            "{c:7} n={:3} median IoU {:.3} min {:.3}",
            v.len(),
            median(v),
            min
        );
    }
    eprintln!(
        "plane: worst normal error {worst_normal_deg:.2}°, offset {:.1} mm",
        worst_offset_m * 1e3
    );
    let total: usize = ious.iter().map(Vec::len).sum();
    eprintln!(
        "{} of {total} unoccluded views below IoU 0.7:\n{}",
        failures.len(),
        failures.join("\n")
    );
    // The detector's target is IoU ≥ 0.7 on every unoccluded target: measured 159 of 159, the
    // lowest a laptop at 0.721 (its keyboard partly in dropouts), the lowest median 0.913
    // (bottle).
    assert!(
        failures.is_empty(),
        "{} of {total} below 0.7",
        failures.len()
    );
    for c in Category::ALL {
        let m = median(&mut ious[c.index()]);
        assert!(m >= 0.9, "{c}: median IoU {m}");
    }
    assert!(worst_normal_deg < 3.0, "normal error {worst_normal_deg}°");
    // The camera height above the plane: measured worst 16 mm (after a camera jump, the
    // tracked plane tilts by 1–2° over the far table).
    assert!(worst_offset_m < 0.02, "offset error {worst_offset_m} m");
}

/// Several categories on one table: each cluster labelled by its shape with the shipped
/// classifier (`models/tabletop_labels.json`, fitted on another seed of the suite), all six
/// allowed; a target left unlabelled counts as wrong. Measured on this seed: 119 of 127
/// unoccluded targets labelled right (93.7 %).
#[test]
fn clusters_are_labelled_with_their_category_by_shape() {
    let model_path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(icaps::detect::labels::MODEL_FILE);
    let model = icaps::detect::labels::LabelModel::load(&model_path).unwrap();
    let mut suite = SuiteSpec::named("synth275").unwrap();
    suite.seed = 31_337;
    suite.frames_per_scene = 16;
    let all = icaps::detect::CategorySet::of(&Category::ALL);
    let (mut right, mut total) = (0u32, 0u32);
    let mut wrong = Vec::new();
    for (j, spec) in suite.scene_specs().into_iter().enumerate() {
        let k = spec.intrinsics;
        let mut generator = SceneGenerator::new(spec).unwrap();
        let mut detector =
            TabletopDetector::new(TabletopParams::default(), k.width, k.height).unwrap();
        detector.set_labels(model.clone());
        let mut data = FrameData::empty();
        while generator.next_frame(&mut data).unwrap() {
            let mut frame = frame_of(&data, k);
            detector
                .detect(&mut frame, Selection::Categories(all))
                .unwrap();
            if !data.annotation.frame.is_multiple_of(5) {
                continue;
            }
            for o in &data.annotation.objects {
                if o.visible_fraction < 0.95 || o.visible_px < 1000 {
                    continue;
                }
                let best = frame
                    .detections
                    .iter()
                    .map(|d| {
                        let overlap = iou(
                            &data.instance_mask,
                            o.instance_id,
                            frame.detection_mask(),
                            d.mask_id,
                        );
                        (overlap, d.category)
                    })
                    .max_by(|a, b| a.0.total_cmp(&b.0));
                total += 1;
                let Some((overlap, label)) = best.filter(|(iou, _)| *iou >= 0.5) else {
                    wrong.push(format!(
                        "scene {j} frame {}: a {} not detected (labelled none of them)",
                        data.annotation.frame, o.category
                    ));
                    continue;
                };
                if label == o.category {
                    right += 1;
                } else {
                    wrong.push(format!(
                        "scene {j} frame {}: a {} labelled {label} (IoU {overlap:.2})",
                        data.annotation.frame, o.category
                    ));
                }
            }
        }
    }
    let pct = 100.0 * right as f32 / total.max(1) as f32;
    println!("{right} of {total} targets labelled right ({pct:.1} %); wrong: {wrong:#?}");
    assert!(total >= 100, "{total} targets measured");
    assert!(pct >= 85.0, "{pct:.1} % labelled right: {wrong:#?}");
}
