//! Per-frame scores of a prediction against the ground truth of its target, and the thresholds
//! of the paper's table (the NOCS-REAL275 tracking evaluation of the iCaps code).
//!
//! Symmetry follows the iCaps evaluation: bottle, bowl and can are scored by the angle between
//! their y axes (rotation about y is free) and by the best of 20 turns about y for the IoU;
//! camera, laptop and mug are asymmetric (mugs always, as if the handle were visible).
//!
//! Two IoU values are kept. `iou_legacy` is the NOCS code's quantity as iCaps computes it (the
//! axis-0 bug, the ground-truth extents for both poses, so size is not evaluated): **the paper's
//! tables use this one**, and it is the one the IoU25 gate of the error means uses. `iou_true`
//! is the exact oriented-box IoU with the prediction's own extents.

use super::box3d::{OrientedBox, legacy_iou, true_iou};
use super::prediction::Prediction;
use crate::dataset::ObjectAnnotation;
use crate::geometry::{symmetric_rotation_error_deg, translation_error_m};
use serde::{Deserialize, Serialize};

/// Rotation bound of 5°5cm, degrees (strict: `err < 5`).
pub const DEG_5: f64 = 5.0;
/// Rotation bound of 10°5cm, degrees (strict).
pub const DEG_10: f64 = 10.0;
/// Translation bound of both pose metrics, metres (strict: `err < 0.05`).
pub const CM_5_M: f64 = 0.05;
/// IoU25 threshold (strict: `IoU > 0.25`).
pub const IOU_25: f64 = 0.25;
/// IoU50 threshold (strict).
pub const IOU_50: f64 = 0.5;

/// The scores of one prediction in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrameScore {
    /// Rotation error, degrees, `[0, 180]` (y-axis angle for y-symmetric categories).
    pub rot_err_deg: f64,
    /// Translation error, metres.
    pub trans_err_m: f64,
    /// Legacy NOCS IoU (the paper's), ground-truth extents for both poses.
    pub iou_legacy: f64,
    /// Exact oriented-box IoU, predicted extents for the prediction.
    pub iou_true: f64,
    /// `|s_pred − s_gt|`, box diagonals, metres.
    pub size_err_m: f64,
}

impl FrameScore {
    /// 5°5cm: rotation error < 5° and translation error < 5 cm.
    pub fn pass_5deg_5cm(&self) -> bool {
        self.rot_err_deg < DEG_5 && self.trans_err_m < CM_5_M
    }

    /// 10°5cm: rotation error < 10° and translation error < 5 cm.
    pub fn pass_10deg_5cm(&self) -> bool {
        self.rot_err_deg < DEG_10 && self.trans_err_m < CM_5_M
    }

    /// Legacy IoU above `threshold` ([`IOU_25`] is the paper's IoU25).
    pub fn pass_iou_legacy(&self, threshold: f64) -> bool {
        self.iou_legacy > threshold
    }

    /// True IoU above `threshold`.
    pub fn pass_iou_true(&self, threshold: f64) -> bool {
        self.iou_true > threshold
    }
}

/// Score `prediction` against the ground truth `gt` of its target in the same frame. The
/// symmetry rule comes from the ground truth's category.
pub fn score_frame(prediction: &Prediction, gt: &ObjectAnnotation) -> FrameScore {
    let symmetric = gt.category.is_y_symmetric();
    let rot = prediction.rotation();
    let t = prediction.translation();
    let gt_box = OrientedBox::new(&gt.pose.rotation, &gt.pose.translation_m, &gt.extents_m);
    // iCaps: compute_3d_iou_new(T_gt, T_est, bbox_gt, bbox_gt, …).
    let legacy_est = OrientedBox::new(&rot, &t, &gt.extents_m);
    let true_est = OrientedBox::new(&rot, &t, &prediction.extents_m);
    FrameScore {
        rot_err_deg: symmetric_rotation_error_deg(&rot, &gt.pose.rotation, symmetric),
        trans_err_m: translation_error_m(&t, &gt.pose.translation_m),
        iou_legacy: legacy_iou(&gt_box, &legacy_est, symmetric),
        iou_true: true_iou(&gt_box, &true_est, symmetric),
        size_err_m: (prediction.size_m as f64 - gt.pose.size_m as f64).abs(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Category;
    use crate::geometry::{ObjectPose, so3_exp};
    use nalgebra::{UnitQuaternion, Vector3};

    fn target(category: Category) -> ObjectAnnotation {
        ObjectAnnotation {
            instance_id: 3,
            category,
            model: "m".into(),
            pose: ObjectPose::new(
                UnitQuaternion::from_euler_angles(0.2, -0.4, 0.1),
                Vector3::new(0.05, -0.02, 0.9),
                0.2,
            ),
            extents_m: [0.1, 0.15, 0.08],
            visible_px: 900,
            visible_fraction: 1.0,
        }
    }

    fn predict(gt: &ObjectAnnotation, pose: ObjectPose, extents: [f32; 3]) -> Prediction {
        Prediction::new(
            "scene_1",
            0,
            gt.instance_id as u32,
            gt.category,
            &pose,
            extents,
        )
    }

    #[test]
    fn ground_truth_scores_perfectly() {
        for c in Category::ALL {
            let gt = target(c);
            let s = score_frame(&predict(&gt, gt.pose, gt.extents_m), &gt);
            assert!(s.rot_err_deg < 1e-4 && s.trans_err_m == 0.0 && s.size_err_m == 0.0);
            assert!((s.iou_legacy - 1.0).abs() < 1e-9 && (s.iou_true - 1.0).abs() < 1e-9);
            assert!(s.pass_5deg_5cm() && s.pass_10deg_5cm());
            assert!(s.pass_iou_legacy(IOU_50) && s.pass_iou_true(IOU_50));
        }
    }

    #[test]
    fn legacy_iou_ignores_the_predicted_extents() {
        let gt = target(Category::Laptop);
        let s = score_frame(&predict(&gt, gt.pose, [0.05, 0.075, 0.04]), &gt);
        assert!((s.iou_legacy - 1.0).abs() < 1e-9);
        // Half the sides, nested at the same pose: 1/8 of the volume.
        assert!((s.iou_true - 0.125).abs() < 1e-6);
    }

    #[test]
    fn thresholds_are_strict() {
        let s = FrameScore {
            rot_err_deg: 5.0,
            trans_err_m: 0.01,
            iou_legacy: 0.25,
            iou_true: 0.5,
            size_err_m: 0.0,
        };
        assert!(!s.pass_5deg_5cm() && s.pass_10deg_5cm());
        assert!(!s.pass_iou_legacy(IOU_25) && !s.pass_iou_true(IOU_50));
        let far = FrameScore {
            trans_err_m: 0.05,
            rot_err_deg: 0.0,
            ..s
        };
        assert!(!far.pass_5deg_5cm() && !far.pass_10deg_5cm());
    }

    #[test]
    fn symmetry_follows_the_category() {
        let turn = so3_exp(&(Vector3::y() * 1.0));
        for c in Category::ALL {
            let gt = target(c);
            let pose = ObjectPose::new(gt.pose.rotation * turn, gt.pose.translation_m, 0.2);
            let s = score_frame(&predict(&gt, pose, gt.extents_m), &gt);
            if c.is_y_symmetric() {
                assert!(s.rot_err_deg < 1e-4, "{c}: {}", s.rot_err_deg);
            } else {
                assert!((s.rot_err_deg - 1f64.to_degrees()).abs() < 1e-3, "{c}");
            }
        }
    }
}
