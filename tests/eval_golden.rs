//! Golden values of the yardstick: predictions made from the ground truth with known offsets
//! give hand-computed scores, and the aggregation is per sequence, then per category, then
//! over categories, as in the iCaps evaluation code, with missing frames counted as failures.

use icaps::Category;
use icaps::dataset::ObjectAnnotation;
use icaps::eval::{
    EvalError, GroundTruthFrame, Prediction, Report, ShapeLookup, evaluate, score_frame,
};
use icaps::geometry::{ObjectPose, so3_exp};
use nalgebra::{Point3, UnitQuaternion, Vector3};

/// Ground-truth box sides used by every target here (x, y, z), metres.
const EXTENTS: [f32; 3] = [0.12, 0.18, 0.1];

/// A visible target with the identity rotation at `(0, 0, 0.8)`: its box axes are the camera
/// axes, so offsets along camera x are offsets along the box's x and the IoUs can be worked
/// out by hand.
fn target(id: u8, category: Category) -> ObjectAnnotation {
    ObjectAnnotation {
        instance_id: id,
        category,
        model: format!("{category}_model"),
        pose: ObjectPose::new(
            UnitQuaternion::identity(),
            Vector3::new(0.0, 0.0, 0.8),
            0.23,
        ),
        extents_m: EXTENTS,
        visible_px: 1200,
        visible_fraction: 0.9,
    }
}

fn predict(scene: &str, frame: u32, gt: &ObjectAnnotation, pose: ObjectPose) -> Prediction {
    Prediction::new(
        scene,
        frame,
        gt.instance_id as u32,
        gt.category,
        &pose,
        gt.extents_m,
    )
}

fn shifted(gt: &ObjectAnnotation, dx: f32) -> ObjectPose {
    ObjectPose::new(
        gt.pose.rotation,
        gt.pose.translation_m + Vector3::new(dx, 0.0, 0.0),
        gt.pose.size_m,
    )
}

fn turned(gt: &ObjectAnnotation, axis: Vector3<f32>, deg: f32) -> ObjectPose {
    ObjectPose::new(
        gt.pose.rotation * so3_exp(&(axis * deg.to_radians())),
        gt.pose.translation_m,
        gt.pose.size_m,
    )
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn ground_truth_as_prediction_is_perfect() {
    let objects: Vec<_> = Category::ALL
        .into_iter()
        .enumerate()
        .map(|(i, c)| target(i as u8 + 1, c))
        .collect();
    let gt: Vec<_> = (0..3)
        .flat_map(|frame| {
            objects.iter().map(move |o| GroundTruthFrame {
                sequence: "scene_1",
                frame,
                object: o,
            })
        })
        .collect();
    let preds: Vec<_> = gt
        .iter()
        .map(|g| predict(g.sequence, g.frame, g.object, g.object.pose))
        .collect();
    let r = evaluate(&gt, &preds, None).unwrap();
    assert_eq!(r.sequences.len(), 6);
    assert_eq!(r.categories.len(), 6);
    for s in r.categories.iter().map(|c| &c.summary).chain([&r.overall]) {
        assert_eq!(s.pct_5deg_5cm, 100.0);
        assert_eq!(s.pct_10deg_5cm, 100.0);
        assert_eq!(s.pct_iou25_legacy, 100.0);
        assert_eq!(s.pct_iou50_legacy, 100.0);
        assert_eq!(s.pct_iou25_true, 100.0);
        assert_eq!(s.pct_iou50_true, 100.0);
        assert_eq!(s.rot_err_deg, Some(0.0));
        assert_eq!(s.trans_err_m, Some(0.0));
        assert_eq!(s.size_err_m_all, Some(0.0));
        assert_eq!(s.missing_frames, 0);
    }
    assert_eq!(r.overall.frames, 18);
    assert_eq!(r.unmatched_predictions, 0);
}

#[test]
fn three_centimetres_along_x() {
    let gt = target(1, Category::Mug);
    let s = score_frame(&predict("scene_1", 0, &gt, shifted(&gt, 0.03)), &gt);
    assert!(close(s.trans_err_m * 100.0, 3.0, 1e-5), "{}", s.trans_err_m);
    assert_eq!(s.rot_err_deg, 0.0);
    assert!(s.pass_5deg_5cm() && s.pass_10deg_5cm());
    // True IoU of a box shifted along its 0.12 m side by 0.03: (0.12−0.03)/(0.12+0.03) = 0.6.
    assert!(close(s.iou_true, 0.6, 1e-5), "{}", s.iou_true);
    // Legacy: every corner's max coordinate is its z (0.85 or 0.75), its min is min(x, y) with
    // x = ±0.06, y = ±0.09. The shift moves the two minima that are x (+0.06 → +0.09 and
    // −0.06 → −0.03) and nothing else, so each per-corner interval of the estimate lies in the
    // ground truth's and legacy = Π w_est / Π w_gt over the corners that changed:
    // (0.76/0.79)·(0.88/0.91)·(0.66/0.69)·(0.78/0.81).
    let legacy = (0.76 / 0.79) * (0.88 / 0.91) * (0.66 / 0.69) * (0.78 / 0.81);
    assert!(
        close(s.iou_legacy, legacy, 1e-5),
        "{} vs {legacy}",
        s.iou_legacy
    );
}

#[test]
fn six_centimetres_along_x_fails_both_pose_thresholds() {
    let gt = target(1, Category::Mug);
    let s = score_frame(&predict("scene_1", 0, &gt, shifted(&gt, 0.06)), &gt);
    assert!(close(s.trans_err_m * 100.0, 6.0, 1e-5));
    assert!(!s.pass_5deg_5cm() && !s.pass_10deg_5cm());
    // True IoU: 0.06/0.18 = 1/3 (passes IoU25, fails IoU50).
    assert!(close(s.iou_true, 1.0 / 3.0, 1e-5), "{}", s.iou_true);
    // Legacy: x minima +0.06 → +0.12 (so y = +0.09 becomes that corner's min) and
    // −0.06 → 0.0: (0.76/0.79)·(0.85/0.91)·(0.66/0.69)·(0.75/0.81).
    let legacy = (0.76 / 0.79) * (0.85 / 0.91) * (0.66 / 0.69) * (0.75 / 0.81);
    assert!(
        close(s.iou_legacy, legacy, 1e-5),
        "{} vs {legacy}",
        s.iou_legacy
    );
}

#[test]
fn mug_turned_seven_degrees_about_x() {
    let gt = target(1, Category::Mug);
    let s = score_frame(
        &predict("scene_1", 0, &gt, turned(&gt, Vector3::x(), 7.0)),
        &gt,
    );
    assert!(close(s.rot_err_deg, 7.0, 1e-4), "{}", s.rot_err_deg);
    assert_eq!(s.trans_err_m, 0.0);
    assert!(!s.pass_5deg_5cm());
    assert!(s.pass_10deg_5cm());
    assert!(s.iou_legacy > 0.25 && s.iou_true > 0.5);
    // The same turn is a 7° tilt of the y axis, so it counts for a can too.
    let can = target(1, Category::Can);
    let s = score_frame(
        &predict("scene_1", 0, &can, turned(&can, Vector3::x(), 7.0)),
        &can,
    );
    assert!(close(s.rot_err_deg, 7.0, 1e-4), "{}", s.rot_err_deg);
}

#[test]
fn can_turned_thirty_degrees_about_y_has_no_error() {
    let gt = target(1, Category::Can);
    let s = score_frame(
        &predict("scene_1", 0, &gt, turned(&gt, Vector3::y(), 30.0)),
        &gt,
    );
    assert!(s.rot_err_deg < 1e-4, "{}", s.rot_err_deg);
    assert!(s.pass_5deg_5cm());
    assert!(s.iou_legacy > 0.25 && s.iou_true > 0.25);
    // A mug is not symmetric: the same turn is a 30° error.
    let mug = target(1, Category::Mug);
    let s = score_frame(
        &predict("scene_1", 0, &mug, turned(&mug, Vector3::y(), 30.0)),
        &mug,
    );
    assert!(close(s.rot_err_deg, 30.0, 1e-4));
}

#[test]
fn averaging_is_per_sequence_then_per_category_then_overall() {
    // Mug sequence A (scene_1, id 1): 2 perfect frames. Mug sequence B (scene_2, id 1): 4
    // frames, 1 perfect and 3 off by 6 cm. Can sequence (scene_2, id 2): 1 perfect frame.
    let mug = target(1, Category::Mug);
    let can = target(2, Category::Can);
    let mut gt = Vec::new();
    let mut preds = Vec::new();
    for frame in 0..2 {
        gt.push(GroundTruthFrame {
            sequence: "scene_1",
            frame,
            object: &mug,
        });
        preds.push(predict("scene_1", frame, &mug, mug.pose));
    }
    for frame in 0..4 {
        gt.push(GroundTruthFrame {
            sequence: "scene_2",
            frame,
            object: &mug,
        });
        let pose = if frame == 0 {
            mug.pose
        } else {
            shifted(&mug, 0.06)
        };
        preds.push(predict("scene_2", frame, &mug, pose));
    }
    gt.push(GroundTruthFrame {
        sequence: "scene_2",
        frame: 0,
        object: &can,
    });
    preds.push(predict("scene_2", 0, &can, can.pose));
    let r = evaluate(&gt, &preds, None).unwrap();

    let seq = |scene: &str, id: u8| {
        r.sequences
            .iter()
            .find(|s| s.scene == scene && s.instance_id == id)
            .unwrap()
            .summary
            .clone()
    };
    assert_eq!(seq("scene_1", 1).pct_5deg_5cm, 100.0);
    assert_eq!(seq("scene_2", 1).pct_5deg_5cm, 25.0);
    let mug_row = &r
        .categories
        .iter()
        .find(|c| c.category == Category::Mug)
        .unwrap()
        .summary;
    // (100 + 25)/2, not the frame-weighted 3/6 = 50 %.
    assert_eq!(mug_row.pct_5deg_5cm, 62.5);
    assert_eq!(mug_row.sequences, 2);
    assert_eq!(mug_row.frames, 6);
    // T_err: sequence B averages (0 + 3·6)/4 = 4.5 cm over its IoU25 frames (all pass),
    // sequence A 0 cm; the category gets (0 + 4.5)/2 = 2.25 cm.
    assert!(close(
        seq("scene_2", 1).trans_err_m.unwrap() * 100.0,
        4.5,
        1e-5
    ));
    assert!(close(mug_row.trans_err_m.unwrap() * 100.0, 2.25, 1e-5));
    assert!(close(mug_row.trans_err_m_all.unwrap() * 100.0, 2.25, 1e-5));
    // IoU50 (true) fails at 6 cm (IoU 1/3): B has 25 %, so the mug row has 62.5 %.
    assert_eq!(mug_row.pct_iou50_true, 62.5);
    assert_eq!(mug_row.pct_iou25_true, 100.0);
    // Overall: the mean of the mug and can rows.
    assert_eq!(r.overall.pct_5deg_5cm, (62.5 + 100.0) / 2.0);
    assert!(close(
        r.overall.trans_err_m.unwrap() * 100.0,
        (2.25 + 0.0) / 2.0,
        1e-5
    ));
    assert_eq!(r.overall.sequences, 3);
    assert_eq!(r.overall.frames, 7);

    let md = r.to_markdown();
    assert!(md.contains("| mug | 62.50 | 62.50 | 100.00 |"), "{md}");
    assert!(md.contains("| overall | 81.25 |"), "{md}");
}

#[test]
fn missing_frames_are_failures_and_counted() {
    let mug = target(1, Category::Mug);
    let gt: Vec<_> = (0..4)
        .map(|frame| GroundTruthFrame {
            sequence: "scene_1",
            frame,
            object: &mug,
        })
        .collect();
    // Frame 2 has no prediction; the others are perfect.
    let preds: Vec<_> = [0, 1, 3]
        .into_iter()
        .map(|frame| predict("scene_1", frame, &mug, mug.pose))
        .collect();
    let r = evaluate(&gt, &preds, None).unwrap();
    let s = &r.overall;
    assert_eq!(s.missing_frames, 1);
    assert_eq!(s.frames, 4);
    assert_eq!(s.pct_5deg_5cm, 75.0);
    assert_eq!(s.pct_iou25_legacy, 75.0);
    assert_eq!(s.pct_iou25_true, 75.0);
    // The missing frame is not an error of 0 nor of anything: the means cover 3 frames.
    assert_eq!(s.rot_err_deg, Some(0.0));
    assert_eq!(s.trans_err_m_all, Some(0.0));
    assert!(r.to_markdown().contains("1 of them without a prediction"));
    // No prediction at all: every percentage 0, no means.
    let r = evaluate(&gt, &[], None).unwrap();
    assert_eq!(r.overall.pct_5deg_5cm, 0.0);
    assert_eq!(r.overall.missing_frames, 4);
    assert_eq!(r.overall.rot_err_deg, None);
}

/// Canonical model points on a 0.25 grid (exact in binary); predicted shapes are the same grid
/// at the target's size, shifted by `shift_m` along x when the file name says `shifted`.
struct GridShapes {
    shift_m: f32,
}

fn grid() -> Vec<Point3<f32>> {
    let mut pts = Vec::new();
    for i in 0..5 {
        for j in 0..5 {
            for k in 0..5 {
                pts.push(Point3::new(i as f32, j as f32, k as f32) * 0.25);
            }
        }
    }
    pts
}

impl ShapeLookup for GridShapes {
    fn predicted_points(&self, p: &Prediction) -> Result<Vec<Point3<f32>>, EvalError> {
        let shift = match p.shape_ply.as_deref() {
            Some("shifted.ply") => self.shift_m,
            Some("exact.ply") => 0.0,
            other => {
                return Err(EvalError::InvalidInput {
                    what: format!("no shape {other:?}"),
                });
            }
        };
        Ok(grid()
            .into_iter()
            .map(|q| Point3::new(q.x * p.size_m + shift, q.y * p.size_m, q.z * p.size_m))
            .collect())
    }

    fn model_points(&self, _model: &str) -> Result<Vec<Point3<f32>>, EvalError> {
        Ok(grid())
    }
}

#[test]
fn chamfer_distance_per_sequence_from_shapes() {
    let mut mug = target(1, Category::Mug);
    mug.pose.size_m = 0.5; // grid spacing 0.125 m, far more than twice the shift
    let gt: Vec<_> = (0..3)
        .map(|frame| GroundTruthFrame {
            sequence: "scene_1",
            frame,
            object: &mug,
        })
        .collect();
    let mut preds: Vec<_> = (0..3)
        .map(|f| predict("scene_1", f, &mug, mug.pose))
        .collect();
    preds[0].shape_ply = Some("shifted.ply".into());
    preds[1].shape_ply = Some("exact.ply".into());
    // preds[2] has no shape and does not enter the Chamfer mean.
    let lookup = GridShapes { shift_m: 0.03125 };
    let r: Report = evaluate(&gt, &preds, Some(&lookup)).unwrap();
    // Every point's nearest neighbour is its own copy: CD = shift² for frame 0, 0 for frame 1.
    let expected = 0.03125f64 * 0.03125 / 2.0;
    assert_eq!(r.sequences[0].summary.chamfer_m2, Some(expected));
    assert_eq!(r.overall.chamfer_m2, Some(expected));
    // Table II prints ×10³: 0.48828125 → 0.488.
    assert!(
        r.to_markdown().contains("| mug | 0.488 |"),
        "{}",
        r.to_markdown()
    );
    // Without a lookup there is no Chamfer column value; a failing lookup stops the evaluation.
    assert_eq!(
        evaluate(&gt, &preds, None).unwrap().overall.chamfer_m2,
        None
    );
    preds[2].shape_ply = Some("unknown.ply".into());
    let err = evaluate(&gt, &preds, Some(&lookup)).unwrap_err();
    assert!(err.to_string().contains("unknown.ply"), "{err}");
}
