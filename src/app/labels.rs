//! `icaps labels fit|eval`: the shape classifier that labels tabletop clusters by category
//! ([`crate::detect::labels`]), fitted on and measured against the clusters of a generated
//! suite. Every few frames of every scene, the tabletop detector proposes its clusters; a
//! cluster whose mask covers one object's true instance mask (intersection over union at least
//! [`MIN_IOU`]) is that object's category, and its features are measured; a cluster that
//! overlaps no target ([`CLUTTER_OVERLAP`]) is clutter (the suites' distractors, which have no
//! category). `fit` writes the model from the targets' clusters; `eval` counts, per true
//! category and for clutter, what the model says (all six allowed, or none of them).
//!
//! Ground truth is read here to name the clusters the model is fitted and scored on, never by
//! the tracker or the detector.

use crate::Category;
use crate::dataset::Dataset;
use crate::dataset::annotation::MASK_BACKGROUND;
use crate::detect::labels::{ClusterFeatures, LabelModel, measure};
use crate::detect::{TabletopDetector, TabletopParams};
use std::fmt::Write as _;

/// A cluster names an object when their masks overlap by at least this IoU.
pub const MIN_IOU: f32 = 0.5;

/// A cluster of which at most this share lies on targets is clutter.
pub const CLUTTER_OVERLAP: f32 = 0.05;

/// The clusters of every `every`-th frame of every scene of `ds` that name an object, with
/// that object's category, and the clutter clusters (`None`).
///
/// # Errors
/// A frame that cannot be read.
pub fn clusters(
    ds: &Dataset,
    every: u32,
    show_progress: bool,
) -> crate::Result<Vec<(Option<Category>, ClusterFeatures)>> {
    let k = ds.intrinsics();
    let every = every.max(1);
    let total: u64 = ds
        .scenes()
        .iter()
        .map(|s| u64::from(s.frames.div_ceil(every)))
        .sum();
    let bar = crate::app::progress::bar(total, "clusters");
    if !show_progress {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let mut out = Vec::new();
    let mut detector = TabletopDetector::new(TabletopParams::default(), k.width, k.height)
        .map_err(|e| crate::Error::Usage(e.to_string()))?;
    let mut frame = ds.empty_frame();
    for scene in ds.scenes() {
        detector.reset();
        let category_of = |id: u8| {
            scene
                .objects
                .iter()
                .find(|o| o.instance_id == id)
                .map(|o| o.category)
        };
        for f in (0..scene.frames).step_by(every as usize) {
            bar.inc(1);
            ds.read_frame_into(&scene.name, f, &mut frame)?;
            let Ok(_) = detector.propose(&frame.depth_mm, &k, u64::from(f)) else {
                continue;
            };
            let Some(plane) = detector.plane() else {
                continue;
            };
            let mut instance_px = [0u32; 256];
            for &id in &frame.instance_mask {
                instance_px[id as usize] += 1;
            }
            let mask = detector.proposal_mask();
            for p in detector.proposals() {
                let mut overlap = [0u32; 256];
                for (&m, &id) in mask.iter().zip(&frame.instance_mask) {
                    if m == p.mask_id && id != MASK_BACKGROUND {
                        overlap[id as usize] += 1;
                    }
                }
                let Some((id, inter)) = overlap
                    .iter()
                    .enumerate()
                    .max_by_key(|(_, n)| **n)
                    .map(|(id, n)| (id as u8, *n))
                else {
                    continue;
                };
                let union = p.pixels + instance_px[id as usize] - inter;
                let iou = inter as f32 / union.max(1) as f32;
                let on_targets: u32 = overlap.iter().sum();
                let label = match category_of(id) {
                    Some(c) if iou >= MIN_IOU => Some(c),
                    _ if (on_targets as f32) <= CLUTTER_OVERLAP * p.pixels as f32 => None,
                    _ => continue,
                };
                if let Some(features) =
                    measure(&frame.depth_mm, mask, p.mask_id, p.box_px, &k, &plane)
                {
                    out.push((label, features));
                }
            }
        }
    }
    bar.finish_and_clear();
    Ok(out)
}

/// Rows and columns of a [`Confusion`]: the six categories in [`Category::ALL`] order, then
/// clutter (a row) or none of them (a column).
const NONE: usize = 6;

/// What the model said for each true category and for clutter: `counts[true][said]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Confusion {
    pub counts: [[u32; 7]; 7],
}

impl Confusion {
    /// Label every cluster with `model`, all six categories allowed.
    pub fn of(model: &LabelModel, clusters: &[(Option<Category>, ClusterFeatures)]) -> Confusion {
        let mut c = Confusion::default();
        for (truth, f) in clusters {
            let said = model
                .classify(f, &Category::ALL)
                .map_or(NONE, |(k, _)| k.index());
            c.counts[truth.map_or(NONE, Category::index)][said] += 1;
        }
        c
    }

    /// The share of the targets' clusters labelled with their category, percent.
    pub fn accuracy_pct(&self) -> f64 {
        let total: u32 = self.counts[..NONE].iter().flatten().sum();
        let right: u32 = (0..NONE).map(|i| self.counts[i][i]).sum();
        100.0 * f64::from(right) / f64::from(total.max(1))
    }

    /// The share of the clutter clusters labelled none of the categories, percent.
    pub fn clutter_rejected_pct(&self) -> f64 {
        let total: u32 = self.counts[NONE].iter().sum();
        100.0 * f64::from(self.counts[NONE][NONE]) / f64::from(total.max(1))
    }

    /// The matrix as Markdown: a row per true category and one for clutter, a column per
    /// label and one for none, and each row's share labelled right.
    pub fn markdown(&self) -> String {
        let name = |i: usize, other: &str| {
            Category::ALL
                .get(i)
                .map_or(other.to_string(), |c| c.name().to_string())
        };
        let mut s = String::from("| true \\ labelled |");
        for j in 0..=NONE {
            let _ = write!(s, " {} |", name(j, "none"));
        }
        s.push_str(" clusters | right |\n|---|");
        s.push_str(&"---:|".repeat(NONE + 3));
        s.push('\n');
        for (i, row) in self.counts.iter().enumerate() {
            let n: u32 = row.iter().sum();
            let _ = write!(s, "| {} |", name(i, "clutter"));
            for v in row {
                let _ = write!(s, " {v} |");
            }
            let right = 100.0 * f64::from(row[i]) / f64::from(n.max(1));
            let _ = writeln!(s, " {n} | {right:.1} % |");
        }
        let targets: u32 = self.counts[..NONE].iter().flatten().sum();
        let clutter: u32 = self.counts[NONE].iter().sum();
        let _ = writeln!(
            s,
            "\n{targets} target clusters, {:.2} % labelled with their category; {clutter} \
             clutter clusters, {:.2} % labelled none",
            self.accuracy_pct(),
            self.clutter_rejected_pct()
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_confusion_matrix_counts_and_scores() {
        let mut c = Confusion::default();
        c.counts[0][0] = 9;
        c.counts[0][1] = 1;
        c.counts[5][5] = 10;
        c.counts[6][6] = 3;
        c.counts[6][2] = 1;
        assert!((c.accuracy_pct() - 95.0).abs() < 1e-9);
        assert!((c.clutter_rejected_pct() - 75.0).abs() < 1e-9);
        let md = c.markdown();
        for row in [
            "| bottle | 9 | 1 | 0 | 0 | 0 | 0 | 0 | 10 | 90.0 % |",
            "| clutter | 0 | 0 | 1 | 0 | 0 | 0 | 3 | 4 | 75.0 % |",
            "20 target clusters, 95.00 % labelled with their category; 4 clutter clusters, \
             75.00 % labelled none",
        ] {
            assert!(md.contains(row), "{row} in {md}");
        }
    }
}
