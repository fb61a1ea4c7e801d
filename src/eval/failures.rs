//! The failure report: every frame that fails IoU25 or 5°5cm, with the reason it most likely
//! failed, and the frame where each track first failed.
//!
//! A failing frame gets the first class that applies, in this order:
//! 1. [`FailureClass::NoPrediction`]: the target is visible and nothing was predicted;
//! 2. [`FailureClass::OutsideDetection`]: the predicted centre projects outside the target's
//!    2D detection box (the track has left its object);
//! 3. [`FailureClass::SizeOff`]: the size (box diagonal) is off by more than 20 %;
//! 4. [`FailureClass::TurnedRound`]: rotation error above 150°;
//! 5. [`FailureClass::Articulation`]: a laptop whose rotation error is 15–150° (the lid's angle
//!    differs from the codebook's one instance);
//! 6. [`FailureClass::RotationOff`]: rotation error 15–150°;
//! 7. [`FailureClass::Translation`]: translation error of 5 cm or more;
//! 8. [`FailureClass::RotationSmall`]: rotation error 5–15° (fails 5°5cm only).
//!
//! Evaluation only: the detection box and the ground truth come from the dataset's annotations.

use super::metrics::{CM_5_M, DEG_5, IOU_25, score_frame};
use super::prediction::Prediction;
use crate::Category;
use crate::dataset::ObjectAnnotation;
use crate::geometry::{Intrinsics, ObjectPose, symmetric_rotation_error_deg, translation_error_m};
use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::fmt::Write;

/// Size error (relative) above which a frame counts as [`FailureClass::SizeOff`].
pub const SIZE_OFF: f64 = 0.2;
/// Rotation error above which a frame counts as [`FailureClass::TurnedRound`], degrees.
pub const TURNED_ROUND_DEG: f64 = 150.0;
/// Rotation error above which a frame counts as [`FailureClass::RotationOff`], degrees.
pub const ROTATION_OFF_DEG: f64 = 15.0;

/// Why a frame failed (see the module docs for the order of the tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureClass {
    NoPrediction,
    OutsideDetection,
    SizeOff,
    TurnedRound,
    Articulation,
    RotationOff,
    Translation,
    RotationSmall,
}

impl FailureClass {
    pub const ALL: [FailureClass; 8] = [
        FailureClass::NoPrediction,
        FailureClass::OutsideDetection,
        FailureClass::SizeOff,
        FailureClass::TurnedRound,
        FailureClass::Articulation,
        FailureClass::RotationOff,
        FailureClass::Translation,
        FailureClass::RotationSmall,
    ];

    /// The column heading of the class.
    pub fn label(self) -> &'static str {
        match self {
            FailureClass::NoPrediction => "no prediction",
            FailureClass::OutsideDetection => "outside detection",
            FailureClass::SizeOff => "size >20 %",
            FailureClass::TurnedRound => "turned round >150°",
            FailureClass::Articulation => "articulation",
            FailureClass::RotationOff => "rotation 15–150°",
            FailureClass::Translation => "translation ≥5 cm",
            FailureClass::RotationSmall => "rotation 5–15°",
        }
    }
}

/// One target in one frame, with what the failure classes need besides the ground truth.
#[derive(Debug, Clone, Copy)]
pub struct FailureInput<'a> {
    /// Scene folder name (the predictions' `sequence`).
    pub sequence: &'a str,
    pub frame: u32,
    pub object: &'a ObjectAnnotation,
    /// The target's 2D detection box in this frame, if the detector found it.
    pub detection_box_px: Option<[f32; 4]>,
    pub intrinsics: &'a Intrinsics,
}

/// One failing frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailedFrame {
    pub frame: u32,
    pub class: FailureClass,
    /// Whether the frame fails IoU25 (else it fails only 5°5cm).
    pub fails_iou25: bool,
    /// Errors of the prediction (absent without one).
    pub rot_err_deg: Option<f64>,
    pub trans_err_m: Option<f64>,
}

/// One track's failures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceFailures {
    pub scene: String,
    pub instance_id: u8,
    pub category: Category,
    /// Visible frames evaluated.
    pub frames: usize,
    /// The first frame that fails IoU25 and the first that fails 5°5cm.
    pub first_iou25_failure: Option<u32>,
    pub first_5deg_5cm_failure: Option<u32>,
    /// Failing frames per class.
    pub counts: BTreeMap<FailureClass, usize>,
    /// Every failing frame, in frame order.
    pub failed: Vec<FailedFrame>,
}

/// The keyframe refinements of one category, by verdict and by whether the refined pose was
/// nearer the truth than the pose reported without it (error = rotation / 5° + translation /
/// 5 cm, the 5°5cm scale); a refinement that changed the error by less than
/// [`UNCHANGED_ERROR`] either way counts as `unchanged`, whatever its verdict.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RefinementVerdicts {
    pub accepted_helped: usize,
    pub accepted_hurt: usize,
    pub rejected_would_have_helped: usize,
    pub rejected_rightly: usize,
    #[serde(default)]
    pub unchanged: usize,
}

/// A change of the scaled error (rotation / 5° + translation / 5 cm) below which a refinement
/// neither helped nor hurt: 0.05° or 0.5 mm.
pub const UNCHANGED_ERROR: f64 = 0.01;

impl RefinementVerdicts {
    fn add(&mut self, other: &RefinementVerdicts) {
        self.accepted_helped += other.accepted_helped;
        self.accepted_hurt += other.accepted_hurt;
        self.rejected_would_have_helped += other.rejected_would_have_helped;
        self.rejected_rightly += other.rejected_rightly;
        self.unchanged += other.unchanged;
    }
}

/// The failures of a whole prediction file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailureReport {
    /// Sorted by scene, then instance id.
    pub sequences: Vec<SequenceFailures>,
    /// Keyframe refinements per category present, in [`Category::ALL`] order.
    pub refinements: Vec<(Category, RefinementVerdicts)>,
}

/// The 5°5cm-scaled error of `pose` against the target: rotation / 5° + translation / 5 cm.
fn scaled_error(pose: &ObjectPose, object: &ObjectAnnotation) -> f64 {
    let symmetric = object.category.is_y_symmetric();
    symmetric_rotation_error_deg(&pose.rotation, &object.pose.rotation, symmetric) / DEG_5
        + translation_error_m(&pose.translation_m, &object.pose.translation_m) / CM_5_M
}

/// Classify one target frame; `None` when it passes both IoU25 and 5°5cm.
pub fn classify(input: &FailureInput<'_>, prediction: Option<&Prediction>) -> Option<FailedFrame> {
    let Some(p) = prediction else {
        return Some(FailedFrame {
            frame: input.frame,
            class: FailureClass::NoPrediction,
            fails_iou25: true,
            rot_err_deg: None,
            trans_err_m: None,
        });
    };
    let s = score_frame(p, input.object);
    let fails_iou25 = !s.pass_iou_legacy(IOU_25);
    if !fails_iou25 && s.pass_5deg_5cm() {
        return None;
    }
    let outside = input.detection_box_px.is_some_and(|[x0, y0, x1, y1]| {
        let t = p.translation_m;
        match input.intrinsics.project(&Point3::new(t[0], t[1], t[2])) {
            Some(uv) => !(uv.x >= x0 && uv.x < x1 && uv.y >= y0 && uv.y < y1),
            None => true,
        }
    });
    let gt_size = f64::from(input.object.pose.size_m).max(1e-6);
    let size_ratio = f64::from(p.size_m) / gt_size;
    let class = if outside {
        FailureClass::OutsideDetection
    } else if (size_ratio - 1.0).abs() > SIZE_OFF {
        FailureClass::SizeOff
    } else if s.rot_err_deg > TURNED_ROUND_DEG {
        FailureClass::TurnedRound
    } else if s.rot_err_deg > ROTATION_OFF_DEG && input.object.category == Category::Laptop {
        FailureClass::Articulation
    } else if s.rot_err_deg > ROTATION_OFF_DEG {
        FailureClass::RotationOff
    } else if s.trans_err_m >= CM_5_M {
        FailureClass::Translation
    } else {
        debug_assert!(s.rot_err_deg >= DEG_5 || fails_iou25);
        FailureClass::RotationSmall
    };
    Some(FailedFrame {
        frame: input.frame,
        class,
        fails_iou25,
        rot_err_deg: Some(s.rot_err_deg),
        trans_err_m: Some(s.trans_err_m),
    })
}

/// The failure report of `predictions` over the visible target frames `inputs` (matched by
/// `(sequence, frame, track_id)` as in [`super::report::evaluate`]).
pub fn failure_report(inputs: &[FailureInput<'_>], predictions: &[Prediction]) -> FailureReport {
    let by_key: HashMap<(&str, u32, u32), &Prediction> =
        predictions.iter().map(|p| (p.key(), p)).collect();
    let mut tracks: BTreeMap<(&str, u8), SequenceFailures> = BTreeMap::new();
    let mut verdicts = [RefinementVerdicts::default(); 6];
    let mut ordered: Vec<&FailureInput<'_>> =
        inputs.iter().filter(|i| i.object.visible_px > 0).collect();
    ordered.sort_by_key(|i| (i.sequence, i.object.instance_id, i.frame));
    for input in ordered {
        let id = input.object.instance_id;
        let track = tracks
            .entry((input.sequence, id))
            .or_insert_with(|| SequenceFailures {
                scene: input.sequence.to_string(),
                instance_id: id,
                category: input.object.category,
                frames: 0,
                first_iou25_failure: None,
                first_5deg_5cm_failure: None,
                counts: BTreeMap::new(),
                failed: Vec::new(),
            });
        track.frames += 1;
        let prediction = by_key.get(&(input.sequence, input.frame, u32::from(id)));
        if let Some(k) = prediction.and_then(|p| p.keyframe.as_ref()) {
            let change =
                scaled_error(&k.refined, input.object) - scaled_error(&k.fallback, input.object);
            let v = &mut verdicts[input.object.category.index()];
            match (k.accepted, change) {
                (_, c) if c.abs() < UNCHANGED_ERROR => v.unchanged += 1,
                (true, c) if c < 0.0 => v.accepted_helped += 1,
                (true, _) => v.accepted_hurt += 1,
                (false, c) if c < 0.0 => v.rejected_would_have_helped += 1,
                (false, _) => v.rejected_rightly += 1,
            }
        }
        let Some(failed) = classify(input, prediction.copied()) else {
            continue;
        };
        if failed.fails_iou25 {
            track.first_iou25_failure.get_or_insert(failed.frame);
        }
        let fails_5_5 = failed.class == FailureClass::NoPrediction
            || failed.rot_err_deg.is_some_and(|r| r >= DEG_5)
            || failed.trans_err_m.is_some_and(|t| t >= CM_5_M);
        if fails_5_5 {
            track.first_5deg_5cm_failure.get_or_insert(failed.frame);
        }
        *track.counts.entry(failed.class).or_default() += 1;
        track.failed.push(failed);
    }
    let sequences: Vec<SequenceFailures> = tracks.into_values().collect();
    let refinements = Category::ALL
        .into_iter()
        .filter(|c| sequences.iter().any(|s| s.category == *c))
        .map(|c| (c, verdicts[c.index()]))
        .collect();
    FailureReport {
        sequences,
        refinements,
    }
}

impl FailureReport {
    /// Failing frames per category (rows, [`Category::ALL`] order, those present) and class
    /// (columns), with each category's evaluated frames.
    pub fn by_category(&self) -> Vec<(Category, usize, [usize; 8])> {
        Category::ALL
            .into_iter()
            .filter_map(|c| {
                let rows: Vec<&SequenceFailures> =
                    self.sequences.iter().filter(|s| s.category == c).collect();
                if rows.is_empty() {
                    return None;
                }
                let mut counts = [0usize; 8];
                for s in &rows {
                    for (i, class) in FailureClass::ALL.into_iter().enumerate() {
                        counts[i] += s.counts.get(&class).copied().unwrap_or(0);
                    }
                }
                Some((c, rows.iter().map(|s| s.frames).sum(), counts))
            })
            .collect()
    }

    /// The report as Markdown: failing frames per category and class (share of the category's
    /// frames in brackets), then one row per track with its first failures.
    pub fn to_markdown(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "Frames failing IoU25 or 5°5cm, by the first class that applies \
             (`src/eval/failures.rs`).\n"
        );
        let mut head = "| category | frames |".to_string();
        let mut rule = "|---|---:|".to_string();
        for c in FailureClass::ALL {
            let _ = write!(head, " {} |", c.label());
            rule.push_str("---:|");
        }
        let _ = writeln!(out, "{head}\n{rule}");
        let mut total = (0usize, [0usize; 8]);
        for (category, frames, counts) in self.by_category() {
            let _ = write!(out, "| {category} | {frames} |");
            for (i, n) in counts.iter().enumerate() {
                let _ = write!(out, " {} |", count_cell(*n, frames));
                total.1[i] += n;
            }
            total.0 += frames;
            out.push('\n');
        }
        let _ = write!(out, "| **all** | {} |", total.0);
        for n in total.1 {
            let _ = write!(out, " {} |", count_cell(n, total.0));
        }
        let _ = writeln!(out, "\n");
        let _ = writeln!(
            out,
            "Keyframe refinements that reached the sanity limits: whether the refined pose was \
             nearer the truth than the pose reported without it (rotation / 5° + translation / \
             5 cm; unchanged: by less than 0.05° or 0.5 mm).\n\n| category | accepted, helped | \
             accepted, hurt | rejected, would have helped | rejected rightly | unchanged |\n\
             |---|---:|---:|---:|---:|---:|"
        );
        let mut all = RefinementVerdicts::default();
        for (category, v) in &self.refinements {
            let _ = writeln!(
                out,
                "| {category} | {} | {} | {} | {} | {} |",
                v.accepted_helped,
                v.accepted_hurt,
                v.rejected_would_have_helped,
                v.rejected_rightly,
                v.unchanged
            );
            all.add(v);
        }
        let _ = writeln!(
            out,
            "| **all** | {} | {} | {} | {} | {} |\n",
            all.accepted_helped,
            all.accepted_hurt,
            all.rejected_would_have_helped,
            all.rejected_rightly,
            all.unchanged
        );
        let _ = writeln!(
            out,
            "| track | category | frames | failing | first IoU25 failure | \
             first 5°5cm failure | most frequent class |\n|---|---|---:|---:|---:|---:|---|"
        );
        for s in &self.sequences {
            let top = s
                .counts
                .iter()
                .max_by_key(|(class, n)| (**n, std::cmp::Reverse(**class)))
                .map_or("–".to_string(), |(c, n)| format!("{} ({n})", c.label()));
            let first = |f: Option<u32>| f.map_or("–".to_string(), |f| f.to_string());
            let _ = writeln!(
                out,
                "| {}/{} | {} | {} | {} | {} | {} | {} |",
                s.scene,
                s.instance_id,
                s.category,
                s.frames,
                s.failed.len(),
                first(s.first_iou25_failure),
                first(s.first_5deg_5cm_failure),
                top
            );
        }
        out
    }
}

fn count_cell(n: usize, frames: usize) -> String {
    if frames == 0 {
        return n.to_string();
    }
    format!("{n} ({:.1} %)", 100.0 * n as f64 / frames as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::KeyframeRecord;
    use nalgebra::{UnitQuaternion, Vector3};

    fn object(category: Category) -> ObjectAnnotation {
        ObjectAnnotation {
            instance_id: 1,
            category,
            model: "m".into(),
            pose: ObjectPose::new(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, 0.8), 0.2),
            extents_m: [0.1, 0.12, 0.11],
            visible_px: 500,
            visible_fraction: 1.0,
        }
    }

    fn prediction(frame: u32, rotation: UnitQuaternion<f32>, t: [f32; 3], size: f32) -> Prediction {
        let pose = ObjectPose::new(rotation, Vector3::from(t), size);
        Prediction::new("scene_1", frame, 1, Category::Mug, &pose, [0.1, 0.12, 0.11])
    }

    #[test]
    fn each_failure_gets_the_first_class_that_applies() {
        let k = Intrinsics::NOCS_REAL;
        let mug = object(Category::Mug);
        let laptop = object(Category::Laptop);
        // The target projects to the image centre; its detection box is around it.
        let centre = k.project(&Point3::new(0.0, 0.0, 0.8)).unwrap();
        let b = [
            centre.x - 40.0,
            centre.y - 40.0,
            centre.x + 40.0,
            centre.y + 40.0,
        ];
        let input = |object, frame| FailureInput {
            sequence: "scene_1",
            frame,
            object,
            detection_box_px: Some(b),
            intrinsics: &k,
        };
        let id = UnitQuaternion::identity();
        let turn = |deg: f32| UnitQuaternion::from_euler_angles(0.0, 0.0, deg.to_radians());
        let here = [0.0, 0.0, 0.8];
        let class = |object, p: Option<Prediction>| {
            classify(&input(object, 0), p.as_ref()).map(|f| f.class)
        };
        assert_eq!(class(&mug, Some(prediction(0, id, here, 0.2))), None);
        assert_eq!(class(&mug, None), Some(FailureClass::NoPrediction));
        assert_eq!(
            class(&mug, Some(prediction(0, id, [0.3, 0.0, 0.8], 0.2))),
            Some(FailureClass::OutsideDetection)
        );
        assert_eq!(
            class(&mug, Some(prediction(0, id, [0.0, 0.0, 0.86], 0.3))),
            Some(FailureClass::SizeOff)
        );
        assert_eq!(
            class(&mug, Some(prediction(0, turn(170.0), here, 0.2))),
            Some(FailureClass::TurnedRound)
        );
        assert_eq!(
            class(&mug, Some(prediction(0, turn(60.0), here, 0.2))),
            Some(FailureClass::RotationOff)
        );
        let mut lid = prediction(0, turn(60.0), here, 0.2);
        lid.category = Category::Laptop;
        assert_eq!(class(&laptop, Some(lid)), Some(FailureClass::Articulation));
        assert_eq!(
            class(&mug, Some(prediction(0, id, [0.0, 0.0, 0.86], 0.2))),
            Some(FailureClass::Translation)
        );
        assert_eq!(
            class(&mug, Some(prediction(0, turn(8.0), here, 0.2))),
            Some(FailureClass::RotationSmall)
        );
    }

    #[test]
    fn the_report_counts_classes_and_finds_the_first_failure() {
        let k = Intrinsics::NOCS_REAL;
        let mug = object(Category::Mug);
        let inputs: Vec<FailureInput<'_>> = (0..6)
            .map(|frame| FailureInput {
                sequence: "scene_1",
                frame,
                object: &mug,
                detection_box_px: None,
                intrinsics: &k,
            })
            .collect();
        let id = UnitQuaternion::identity();
        let far = UnitQuaternion::from_euler_angles(0.0, 0.0, 170f32.to_radians());
        // Frames 0–1 right, 2 turned round, 3 missing, 4 off by 8 cm, 5 right.
        let predictions = vec![
            prediction(0, id, [0.0, 0.0, 0.8], 0.2),
            prediction(1, id, [0.0, 0.0, 0.8], 0.2),
            prediction(2, far, [0.0, 0.0, 0.8], 0.2),
            prediction(4, id, [0.0, 0.0, 0.88], 0.2),
            prediction(5, id, [0.0, 0.0, 0.8], 0.2),
        ];
        let mut predictions = predictions;
        // Frame 4 was a keyframe whose refinement (on the truth) was turned down; frame 5 one
        // whose accepted refinement moved 8 cm away.
        let truth = mug.pose;
        let off = ObjectPose::new(id, Vector3::new(0.0, 0.0, 0.88), 0.2);
        predictions[3].keyframe = Some(KeyframeRecord {
            refined: truth,
            fallback: off,
            accepted: false,
            checks: Default::default(),
        });
        predictions[4].keyframe = Some(KeyframeRecord {
            refined: off,
            fallback: truth,
            accepted: true,
            checks: Default::default(),
        });
        // Frame 1 one that moved the pose by 0.2 mm: neither helped nor hurt.
        let nudged = ObjectPose::new(id, Vector3::new(0.0002, 0.0, 0.8), 0.2);
        predictions[1].keyframe = Some(KeyframeRecord {
            refined: nudged,
            fallback: truth,
            accepted: true,
            checks: Default::default(),
        });
        let report = failure_report(&inputs, &predictions);
        assert_eq!(
            report.refinements,
            vec![(
                Category::Mug,
                RefinementVerdicts {
                    accepted_helped: 0,
                    accepted_hurt: 1,
                    rejected_would_have_helped: 1,
                    rejected_rightly: 0,
                    unchanged: 1,
                }
            )]
        );
        assert_eq!(report.sequences.len(), 1);
        let s = &report.sequences[0];
        assert_eq!(s.frames, 6);
        assert_eq!(s.failed.len(), 3);
        assert_eq!(s.first_5deg_5cm_failure, Some(2));
        assert_eq!(s.first_iou25_failure, Some(3));
        assert_eq!(s.counts[&FailureClass::TurnedRound], 1);
        assert_eq!(s.counts[&FailureClass::NoPrediction], 1);
        assert_eq!(s.counts[&FailureClass::Translation], 1);
        let rows = report.by_category();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].1, 6);
        assert_eq!(rows[0].2.iter().sum::<usize>(), 3);
        let md = report.to_markdown();
        assert!(md.contains("| mug | 6 |"), "{md}");
        assert!(md.contains("| scene_1/1 | mug | 6 | 3 | 3 | 2 |"), "{md}");
    }
}
