//! Aggregation exactly as the paper's evaluation code, and the tables.
//!
//! 1. A *sequence* is one target: (scene, instance id). Every number is first computed per
//!    sequence over the frames in which the target is visible (`visible_px > 0`).
//! 2. A category's number is the unweighted mean over its sequences (a short sequence counts as
//!    much as a long one).
//! 3. "Overall" is the unweighted mean over the categories present.
//!
//! A visible ground-truth frame without a prediction is a failure for every percentage and is
//! left out of the error means; the report counts such missing frames. Rotation and translation
//! error are averaged, as in the paper, over the frames that pass the legacy IoU25; plain means
//! over all predicted frames are reported too. A mean over no frames is `None` and is skipped
//! when sequences or categories are averaged. The Chamfer distance (m², shown ×10³) comes from
//! predictions that carry `shape_ply`, through a [`ShapeLookup`] that the caller provides, so
//! this module does no mesh I/O.

use super::EvalError;
use super::chamfer::chamfer_distance;
use super::metrics::{IOU_25, IOU_50, score_frame};
use super::prediction::Prediction;
use crate::Category;
use crate::dataset::ObjectAnnotation;
use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::fmt::Write;

/// The ground truth of one target in one frame.
#[derive(Debug, Clone, Copy)]
pub struct GroundTruthFrame<'a> {
    /// Scene folder name (the prediction file's `sequence`).
    pub sequence: &'a str,
    /// Frame index in the scene.
    pub frame: u32,
    /// The target; its `instance_id` is matched against the predictions' `track_id`.
    pub object: &'a ObjectAnnotation,
}

/// Where the evaluation gets surface points for the Chamfer distance.
pub trait ShapeLookup {
    /// The reconstructed surface of `prediction` (the shape its `shape_ply` names) as points in
    /// the object frame, metres. Called only for predictions that have `shape_ply`.
    ///
    /// # Errors
    /// Whatever prevents loading the shape; the evaluation stops with it.
    fn predicted_points(&self, prediction: &Prediction) -> Result<Vec<Point3<f32>>, EvalError>;

    /// Surface samples of the ground-truth model `model` in its canonical frame (box diagonal
    /// 1); the evaluation scales them by the target's size. Called once per model.
    ///
    /// # Errors
    /// Whatever prevents loading the model; the evaluation stops with it.
    fn model_points(&self, model: &str) -> Result<Vec<Point3<f32>>, EvalError>;
}

/// The numbers of one table row: one sequence, the mean of a category's sequences, or the mean
/// of the categories. Percentages are in `[0, 100]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Sequences behind this row (1 for a sequence row).
    pub sequences: usize,
    /// Visible ground-truth frames.
    pub frames: usize,
    /// Visible ground-truth frames without a prediction.
    pub missing_frames: usize,
    /// % of frames with rotation error < 5° and translation error < 5 cm.
    pub pct_5deg_5cm: f64,
    /// % of frames with rotation error < 10° and translation error < 5 cm.
    pub pct_10deg_5cm: f64,
    /// % of frames with legacy IoU > 0.25 (the paper's IoU25).
    pub pct_iou25_legacy: f64,
    /// % of frames with legacy IoU > 0.5.
    pub pct_iou50_legacy: f64,
    /// % of frames with true IoU > 0.25.
    pub pct_iou25_true: f64,
    /// % of frames with true IoU > 0.5.
    pub pct_iou50_true: f64,
    /// Mean rotation error over frames passing legacy IoU25 (the paper's R_err), degrees.
    pub rot_err_deg: Option<f64>,
    /// Mean translation error over frames passing legacy IoU25 (the paper's T_err), metres.
    pub trans_err_m: Option<f64>,
    /// Mean rotation error over all predicted frames, degrees.
    pub rot_err_deg_all: Option<f64>,
    /// Mean translation error over all predicted frames, metres.
    pub trans_err_m_all: Option<f64>,
    /// Mean `|s_pred − s_gt|` over all predicted frames, metres.
    pub size_err_m_all: Option<f64>,
    /// Mean Chamfer distance over predicted frames with a shape, m².
    pub chamfer_m2: Option<f64>,
    /// Mean tracker time over predicted frames that report it, milliseconds.
    pub time_ms: Option<f64>,
}

/// One target's results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceReport {
    /// Scene folder name.
    pub scene: String,
    /// The target's instance id in the scene.
    pub instance_id: u8,
    pub category: Category,
    /// The target's model name.
    pub model: String,
    pub summary: Summary,
}

/// One category's results (means over its sequences).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CategoryReport {
    pub category: Category,
    pub summary: Summary,
}

/// The result of an evaluation: per sequence, per category, overall.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Sorted by scene name, then instance id.
    pub sequences: Vec<SequenceReport>,
    /// The categories that have sequences, in [`Category::ALL`] order.
    pub categories: Vec<CategoryReport>,
    /// Means over `categories`; `frames` and `missing_frames` are totals.
    pub overall: Summary,
    /// Ground-truth frames left out because the target was not visible.
    pub invisible_frames: usize,
    /// Predictions that match no evaluated ground-truth frame (e.g. frames where the target is
    /// not visible, or unknown sequences).
    pub unmatched_predictions: usize,
}

impl Summary {
    /// The row of an evaluation with nothing to evaluate: no sequences, no frames, every
    /// percentage 0 and every mean `None`.
    pub fn empty() -> Summary {
        Summary {
            sequences: 0,
            frames: 0,
            missing_frames: 0,
            pct_5deg_5cm: 0.0,
            pct_10deg_5cm: 0.0,
            pct_iou25_legacy: 0.0,
            pct_iou50_legacy: 0.0,
            pct_iou25_true: 0.0,
            pct_iou50_true: 0.0,
            rot_err_deg: None,
            trans_err_m: None,
            rot_err_deg_all: None,
            trans_err_m_all: None,
            size_err_m_all: None,
            chamfer_m2: None,
            time_ms: None,
        }
    }
}

/// A running mean.
#[derive(Debug, Default, Clone, Copy)]
struct Mean {
    sum: f64,
    n: usize,
}

impl Mean {
    fn add(&mut self, x: f64) {
        self.sum += x;
        self.n += 1;
    }

    fn get(&self) -> Option<f64> {
        (self.n > 0).then(|| self.sum / self.n as f64)
    }
}

/// Counts and sums of one sequence.
#[derive(Debug)]
struct SequenceTally {
    category: Category,
    model: String,
    frames: usize,
    missing: usize,
    n_5_5: usize,
    n_10_5: usize,
    n_iou25_legacy: usize,
    n_iou50_legacy: usize,
    n_iou25_true: usize,
    n_iou50_true: usize,
    rot_iou25: Mean,
    trans_iou25: Mean,
    rot_all: Mean,
    trans_all: Mean,
    size_all: Mean,
    chamfer: Mean,
    time: Mean,
}

impl SequenceTally {
    fn new(object: &ObjectAnnotation) -> Self {
        SequenceTally {
            category: object.category,
            model: object.model.clone(),
            frames: 0,
            missing: 0,
            n_5_5: 0,
            n_10_5: 0,
            n_iou25_legacy: 0,
            n_iou50_legacy: 0,
            n_iou25_true: 0,
            n_iou50_true: 0,
            rot_iou25: Mean::default(),
            trans_iou25: Mean::default(),
            rot_all: Mean::default(),
            trans_all: Mean::default(),
            size_all: Mean::default(),
            chamfer: Mean::default(),
            time: Mean::default(),
        }
    }

    fn summary(&self) -> Summary {
        let pct = |n: usize| 100.0 * n as f64 / self.frames as f64;
        Summary {
            sequences: 1,
            frames: self.frames,
            missing_frames: self.missing,
            pct_5deg_5cm: pct(self.n_5_5),
            pct_10deg_5cm: pct(self.n_10_5),
            pct_iou25_legacy: pct(self.n_iou25_legacy),
            pct_iou50_legacy: pct(self.n_iou50_legacy),
            pct_iou25_true: pct(self.n_iou25_true),
            pct_iou50_true: pct(self.n_iou50_true),
            rot_err_deg: self.rot_iou25.get(),
            trans_err_m: self.trans_iou25.get(),
            rot_err_deg_all: self.rot_all.get(),
            trans_err_m_all: self.trans_all.get(),
            size_err_m_all: self.size_all.get(),
            chamfer_m2: self.chamfer.get(),
            time_ms: self.time.get(),
        }
    }
}

/// The unweighted mean of rows (percentages and present means); `frames` and `missing_frames`
/// are summed and `sequences` too. `rows` must not be empty.
fn mean_of(rows: &[&Summary]) -> Summary {
    let n = rows.len() as f64;
    let avg = |f: fn(&Summary) -> f64| rows.iter().map(|r| f(r)).sum::<f64>() / n;
    let avg_opt = |f: fn(&Summary) -> Option<f64>| {
        let mut m = Mean::default();
        rows.iter().filter_map(|r| f(r)).for_each(|x| m.add(x));
        m.get()
    };
    Summary {
        sequences: rows.iter().map(|r| r.sequences).sum(),
        frames: rows.iter().map(|r| r.frames).sum(),
        missing_frames: rows.iter().map(|r| r.missing_frames).sum(),
        pct_5deg_5cm: avg(|r| r.pct_5deg_5cm),
        pct_10deg_5cm: avg(|r| r.pct_10deg_5cm),
        pct_iou25_legacy: avg(|r| r.pct_iou25_legacy),
        pct_iou50_legacy: avg(|r| r.pct_iou50_legacy),
        pct_iou25_true: avg(|r| r.pct_iou25_true),
        pct_iou50_true: avg(|r| r.pct_iou50_true),
        rot_err_deg: avg_opt(|r| r.rot_err_deg),
        trans_err_m: avg_opt(|r| r.trans_err_m),
        rot_err_deg_all: avg_opt(|r| r.rot_err_deg_all),
        trans_err_m_all: avg_opt(|r| r.trans_err_m_all),
        size_err_m_all: avg_opt(|r| r.size_err_m_all),
        chamfer_m2: avg_opt(|r| r.chamfer_m2),
        time_ms: avg_opt(|r| r.time_ms),
    }
}

/// Score `predictions` against the ground truth `gt` and aggregate as the paper does (see the
/// module docs). Predictions are matched by `(sequence, frame, track_id)` to
/// `(sequence, frame, object.instance_id)`. With `shapes`, predictions that carry `shape_ply`
/// also get a Chamfer distance against the target model's surface samples scaled by the
/// target's size.
///
/// # Errors
/// [`EvalError::InvalidInput`] for two ground-truth entries or two predictions with the same
/// key, or a prediction whose category is not its target's; any error of `shapes`.
pub fn evaluate(
    gt: &[GroundTruthFrame<'_>],
    predictions: &[Prediction],
    shapes: Option<&dyn ShapeLookup>,
) -> Result<Report, EvalError> {
    let invalid = |what: String| EvalError::InvalidInput { what };
    let mut by_key: HashMap<(&str, u32, u32), &Prediction> = HashMap::new();
    for p in predictions {
        if by_key.insert(p.key(), p).is_some() {
            return Err(invalid(format!(
                "two predictions for sequence `{}`, frame {}, track {}",
                p.sequence, p.frame, p.track_id
            )));
        }
    }

    let mut tallies: BTreeMap<(&str, u8), SequenceTally> = BTreeMap::new();
    let mut seen_gt: HashSet<(&str, u32, u8)> = HashSet::new();
    let mut models: HashMap<String, Vec<Point3<f32>>> = HashMap::new();
    let mut matched = 0usize;
    let mut invisible = 0usize;
    for g in gt {
        let id = g.object.instance_id;
        if !seen_gt.insert((g.sequence, g.frame, id)) {
            return Err(invalid(format!(
                "two ground-truth entries for sequence `{}`, frame {}, instance {id}",
                g.sequence, g.frame
            )));
        }
        if g.object.visible_px == 0 {
            invisible += 1;
            continue;
        }
        let tally = tallies
            .entry((g.sequence, id))
            .or_insert_with(|| SequenceTally::new(g.object));
        tally.frames += 1;
        let Some(p) = by_key.get(&(g.sequence, g.frame, id as u32)) else {
            tally.missing += 1;
            continue;
        };
        matched += 1;
        if p.category != g.object.category {
            return Err(invalid(format!(
                "sequence `{}`, frame {}, track {}: predicted category {} but the target is a {}",
                p.sequence, p.frame, p.track_id, p.category, g.object.category
            )));
        }
        let s = score_frame(p, g.object);
        tally.n_5_5 += s.pass_5deg_5cm() as usize;
        tally.n_10_5 += s.pass_10deg_5cm() as usize;
        tally.n_iou25_legacy += s.pass_iou_legacy(IOU_25) as usize;
        tally.n_iou50_legacy += s.pass_iou_legacy(IOU_50) as usize;
        tally.n_iou25_true += s.pass_iou_true(IOU_25) as usize;
        tally.n_iou50_true += s.pass_iou_true(IOU_50) as usize;
        if s.pass_iou_legacy(IOU_25) {
            tally.rot_iou25.add(s.rot_err_deg);
            tally.trans_iou25.add(s.trans_err_m);
        }
        tally.rot_all.add(s.rot_err_deg);
        tally.trans_all.add(s.trans_err_m);
        tally.size_all.add(s.size_err_m);
        if let Some(t) = p.time_ms {
            tally.time.add(t as f64);
        }
        if let (Some(lookup), Some(_)) = (shapes, &p.shape_ply) {
            let predicted = lookup.predicted_points(p)?;
            if !models.contains_key(&g.object.model) {
                let pts = lookup.model_points(&g.object.model)?;
                models.insert(g.object.model.clone(), pts);
            }
            let size = g.object.pose.size_m;
            let reference: Vec<Point3<f32>> = models
                .get(&g.object.model)
                .map(|pts| pts.iter().map(|q| q * size).collect())
                .unwrap_or_default();
            tally.chamfer.add(chamfer_distance(&predicted, &reference));
        }
    }

    let sequences: Vec<SequenceReport> = tallies
        .iter()
        .map(|(&(scene, instance_id), t)| SequenceReport {
            scene: scene.to_string(),
            instance_id,
            category: t.category,
            model: t.model.clone(),
            summary: t.summary(),
        })
        .collect();
    let categories: Vec<CategoryReport> = Category::ALL
        .into_iter()
        .filter_map(|c| {
            let rows: Vec<&Summary> = sequences
                .iter()
                .filter(|s| s.category == c)
                .map(|s| &s.summary)
                .collect();
            (!rows.is_empty()).then(|| CategoryReport {
                category: c,
                summary: mean_of(&rows),
            })
        })
        .collect();
    let overall = if categories.is_empty() {
        Summary::empty()
    } else {
        mean_of(&categories.iter().map(|c| &c.summary).collect::<Vec<_>>())
    };
    Ok(Report {
        sequences,
        categories,
        overall,
        invisible_frames: invisible,
        unmatched_predictions: predictions.len() - matched,
    })
}

/// A number with `decimals` decimals, or `–` when absent.
fn cell(x: Option<f64>, decimals: usize) -> String {
    match x {
        Some(v) => format!("{v:.decimals$}"),
        None => "–".to_string(),
    }
}

impl Report {
    /// The report as Markdown: the paper's Table I (rows = categories and overall; 5°5cm,
    /// 10°5cm, IoU25, IoU50, R_err in degrees, T_err in cm, plus the true-IoU25 column), its
    /// Table II (Chamfer distance ×10⁻³ per category), then one row per sequence.
    pub fn to_markdown(&self) -> String {
        let mut out = String::new();
        let rows: Vec<(String, &Summary)> = self
            .categories
            .iter()
            .map(|c| (c.category.name().to_string(), &c.summary))
            .chain(std::iter::once(("overall".to_string(), &self.overall)))
            .collect();
        let pose_row = |s: &Summary| {
            format!(
                "| {} | {} | {} | {} | {} | {} | {} |",
                cell(Some(s.pct_5deg_5cm), 2),
                cell(Some(s.pct_10deg_5cm), 2),
                cell(Some(s.pct_iou25_legacy), 2),
                cell(Some(s.pct_iou50_legacy), 2),
                cell(s.rot_err_deg, 2),
                cell(s.trans_err_m.map(|t| t * 100.0), 2),
                cell(Some(s.pct_iou25_true), 2),
            )
        };
        // `writeln!` into a String cannot fail.
        let _ = writeln!(out, "### Pose (Table I)\n");
        let _ = writeln!(
            out,
            "| category | 5°5cm | 10°5cm | IoU25 | IoU50 | R_err (°) | T_err (cm) | IoU25 (true) |"
        );
        let _ = writeln!(out, "|---|---|---|---|---|---|---|---|");
        for (name, s) in &rows {
            let _ = writeln!(out, "| {name} {}", pose_row(s));
        }
        let _ = writeln!(
            out,
            "\nIoU25/IoU50: the legacy NOCS IoU with the ground-truth box for both poses, as in \
             the paper's tables; IoU25 (true): the exact oriented-box IoU with the predicted \
             extents. R_err and T_err: means over frames that pass the legacy IoU25. Per \
             sequence, then the mean over sequences per category, then over categories. \
             {} sequences, {} visible frames, {} of them without a prediction (counted as \
             failures), {} invisible frames skipped, {} predictions unmatched.",
            self.overall.sequences,
            self.overall.frames,
            self.overall.missing_frames,
            self.invisible_frames,
            self.unmatched_predictions
        );
        let _ = writeln!(out, "\n### Shape (Table II)\n");
        let _ = writeln!(out, "| category | CD (×10⁻³) |");
        let _ = writeln!(out, "|---|---|");
        for (name, s) in &rows {
            let _ = writeln!(
                out,
                "| {name} | {} |",
                cell(s.chamfer_m2.map(|c| c * 1e3), 3)
            );
        }
        let _ = writeln!(out, "\n### Sequences\n");
        let _ = writeln!(
            out,
            "| sequence | category | model | frames | missing | 5°5cm | 10°5cm | IoU25 | IoU50 | R_err (°) | T_err (cm) | IoU25 (true) | CD (×10⁻³) |"
        );
        let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        for seq in &self.sequences {
            let s = &seq.summary;
            let _ = writeln!(
                out,
                "| {}/{} | {} | {} | {} | {} {} {} |",
                seq.scene,
                seq.instance_id,
                seq.category,
                seq.model,
                s.frames,
                s.missing_frames,
                pose_row(s),
                cell(s.chamfer_m2.map(|c| c * 1e3), 3)
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::ObjectPose;
    use nalgebra::{UnitQuaternion, Vector3};

    fn object(id: u8, category: Category, visible_px: u32) -> ObjectAnnotation {
        ObjectAnnotation {
            instance_id: id,
            category,
            model: format!("{category}_{id}"),
            pose: ObjectPose::new(
                UnitQuaternion::from_euler_angles(0.1, 0.3, -0.2),
                Vector3::new(0.0, 0.05, 0.8),
                0.25,
            ),
            extents_m: [0.12, 0.18, 0.1],
            visible_px,
            visible_fraction: 1.0,
        }
    }

    fn exact(scene: &str, frame: u32, o: &ObjectAnnotation) -> Prediction {
        Prediction::new(
            scene,
            frame,
            o.instance_id as u32,
            o.category,
            &o.pose,
            o.extents_m,
        )
    }

    #[test]
    fn invisible_frames_are_skipped_and_unmatched_predictions_counted() {
        let seen = object(1, Category::Mug, 500);
        let hidden = object(1, Category::Mug, 0);
        let gt = [
            GroundTruthFrame {
                sequence: "scene_1",
                frame: 0,
                object: &seen,
            },
            GroundTruthFrame {
                sequence: "scene_1",
                frame: 1,
                object: &hidden,
            },
        ];
        let preds = [
            exact("scene_1", 0, &seen),
            exact("scene_1", 1, &seen),
            exact("scene_9", 0, &seen),
        ];
        let r = evaluate(&gt, &preds, None).unwrap();
        assert_eq!(r.invisible_frames, 1);
        assert_eq!(r.unmatched_predictions, 2);
        assert_eq!(r.overall.frames, 1);
        assert_eq!(r.overall.pct_5deg_5cm, 100.0);
        assert_eq!(r.overall.chamfer_m2, None);
    }

    #[test]
    fn inconsistent_input_is_rejected() {
        let o = object(2, Category::Can, 10);
        let gt = [GroundTruthFrame {
            sequence: "scene_1",
            frame: 0,
            object: &o,
        }];
        let p = exact("scene_1", 0, &o);
        let err = evaluate(&gt, &[p.clone(), p.clone()], None).unwrap_err();
        assert!(err.to_string().contains("two predictions"), "{err}");
        let err = evaluate(&[gt[0], gt[0]], std::slice::from_ref(&p), None).unwrap_err();
        assert!(err.to_string().contains("two ground-truth"), "{err}");
        let mut wrong = p;
        wrong.category = Category::Bottle;
        let err = evaluate(&gt, &[wrong], None).unwrap_err();
        assert!(
            err.to_string().contains("predicted category bottle"),
            "{err}"
        );
    }

    #[test]
    fn empty_evaluation_has_an_empty_overall_row() {
        let r = evaluate(&[], &[], None).unwrap();
        assert_eq!(r.overall, Summary::empty());
        assert!(r.to_markdown().contains("| overall | 0.00 |"));
    }

    #[test]
    fn report_round_trips_through_json_and_prints_the_tables() {
        let o = object(3, Category::Laptop, 100);
        let gt = [GroundTruthFrame {
            sequence: "scene_2",
            frame: 4,
            object: &o,
        }];
        let mut p = exact("scene_2", 4, &o);
        p.time_ms = Some(8.0);
        let r = evaluate(&gt, &[p], None).unwrap();
        let json = serde_json::to_string(&r).unwrap();
        let back: Report = serde_json::from_str(&json).unwrap();
        assert_eq!(back, r);
        assert_eq!(r.overall.time_ms, Some(8.0));
        let md = r.to_markdown();
        assert!(
            md.contains("| laptop | 100.00 | 100.00 | 100.00 | 100.00 | 0.00 | 0.00 | 100.00 |"),
            "{md}"
        );
        assert!(md.contains("| laptop | – |"), "{md}");
        assert!(
            md.contains("| scene_2/3 | laptop | laptop_3 | 1 | 0 |"),
            "{md}"
        );
    }
}
