//! Which category a tabletop cluster is, from its shape on the table: a small Gaussian
//! classifier over a cluster's geometric features, so the tabletop detector can label the
//! clusters of a table with several categories on it (`--categories mug,bowl --detector
//! tabletop`) without an external detector.
//!
//! The features ([`ClusterFeatures`]) are measured on the cluster's back-projected points in
//! the table's frame, so they do not depend on where the camera stands: the height of the
//! highest point, the two principal extents of the footprint on the table (4 σ of the points'
//! in-plane spread along each principal axis, the full side of a uniform square), their ratios,
//! the mean height over the highest, and the share of the points in each quarter of the
//! height. A bottle is tall and narrow, a bowl wide, low and hollow (its points near the rim),
//! a laptop wide with its points low (the base) and high (the lid), a mug and a can alike but
//! for the handle's wider footprint and the can's flat top.
//!
//! The model ([`LabelModel`], `models/tabletop_labels.json`) is each category's mean and
//! variance of every feature (in logarithms for the lengths and ratios), and the same of the
//! clutter (clusters that are none of them), fitted by `icaps labels fit` on the clusters of a
//! generated suite, named by its ground truth (`src/app/labels.rs`). A cluster is labelled
//! with the allowed category of highest likelihood, unless clutter is likelier still or the
//! cluster lies far from that category. `icaps labels eval` measures it on another suite.

use super::plane::Plane;
use crate::Category;
use crate::geometry::Intrinsics;
use nalgebra::{Matrix2, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The model's file in a model root (beside the categories' folders).
pub const MODEL_FILE: &str = "tabletop_labels.json";

/// Number of features of a cluster.
pub const FEATURES: usize = 10;

/// The features' names, in order (for the model file and messages).
pub const FEATURE_NAMES: [&str; FEATURES] = [
    "ln_height_m",
    "ln_major_m",
    "ln_minor_m",
    "ln_height_over_major",
    "ln_minor_over_major",
    "mean_height_over_max",
    "share_height_q1",
    "share_height_q2",
    "share_height_q3",
    "share_height_q4",
];

/// A cluster's features (see the module docs), in the order of [`FEATURE_NAMES`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClusterFeatures(pub [f32; FEATURES]);

/// Fewest points with depth a cluster needs to be measured.
const MIN_POINTS: u32 = 30;

/// Measure the cluster of the pixels of `mask` equal to `id` inside its box `box_px`
/// (`[x0, y0, x1, y1]`, inclusive-exclusive, as a [`super::Proposal`]'s), with depth
/// `depth_mm` from camera `k`, standing on `plane`. Allocation-free; reads only the box.
/// `None` for fewer than 30 points with depth or a cluster with no height.
pub fn measure(
    depth_mm: &[u16],
    mask: &[u8],
    id: u8,
    box_px: [f32; 4],
    k: &Intrinsics,
    plane: &Plane,
) -> Option<ClusterFeatures> {
    let w = k.width as usize;
    let n = mask.len().min(depth_mm.len());
    let side = |v: f32, len: u32| (v.max(0.0) as usize).min(len as usize);
    let (x0, x1) = (side(box_px[0], k.width), side(box_px[2], k.width));
    let (y0, y1) = (side(box_px[1], k.height), side(box_px[3], k.height));
    // The box's pixels, row by row, within the buffers.
    let pixels = move || {
        (y0..y1).flat_map(move |y| (x0..x1).map(move |x| y * w + x).take_while(move |&i| i < n))
    };
    // Two axes spanning the plane.
    let n = plane.normal;
    let a = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = (a - n * n.dot(&a)).normalize();
    let v = n.cross(&u);
    let (mut count, mut h_max, mut h_sum) = (0u32, 0.0f32, 0.0f64);
    let (mut su, mut sv, mut suu, mut svv, mut suv) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let point = |i: usize| -> Option<Vector3<f32>> {
        let d = depth_mm[i];
        (mask[i] == id && d != 0).then(|| {
            k.backproject((i % w) as f32, (i / w) as f32, f32::from(d) * 1e-3)
                .coords
        })
    };
    for i in pixels() {
        let Some(p) = point(i) else { continue };
        let h = plane.height_m(&p).max(0.0);
        let (x, y) = (f64::from(u.dot(&p)), f64::from(v.dot(&p)));
        count += 1;
        h_max = h_max.max(h);
        h_sum += f64::from(h);
        su += x;
        sv += y;
        suu += x * x;
        svv += y * y;
        suv += x * y;
    }
    if count < MIN_POINTS || h_max <= 1e-3 {
        return None;
    }
    let m = f64::from(count);
    let (mu, mv) = (su / m, sv / m);
    let cov = Matrix2::new(
        suu / m - mu * mu,
        suv / m - mu * mv,
        suv / m - mu * mv,
        svv / m - mv * mv,
    );
    let eig = cov.symmetric_eigen().eigenvalues;
    let (l1, l2) = (eig[0].max(eig[1]), eig[0].min(eig[1]));
    let major = (4.0 * l1.max(0.0).sqrt()).max(1e-3) as f32;
    let minor = (4.0 * l2.max(0.0).sqrt()).max(1e-3) as f32;
    let mut quarters = [0u32; 4];
    for i in pixels() {
        let Some(p) = point(i) else { continue };
        let q = (plane.height_m(&p).max(0.0) / h_max * 4.0) as usize;
        quarters[q.min(3)] += 1;
    }
    let share = |q: u32| q as f32 / count as f32;
    Some(ClusterFeatures([
        h_max.ln(),
        major.ln(),
        minor.ln(),
        (h_max / major).ln(),
        (minor / major).ln(),
        (h_sum / m) as f32 / h_max,
        share(quarters[0]),
        share(quarters[1]),
        share(quarters[2]),
        share(quarters[3]),
    ]))
}

/// The feature distribution of the clusters that are none of the categories (the suites'
/// distractors).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClutterStats {
    pub clusters: u32,
    pub mean: [f32; FEATURES],
    pub variance: [f32; FEATURES],
}

/// The mean and variance of every feature of `of`, the variances at least [`MIN_VARIANCE`].
fn moments(of: &[&ClusterFeatures]) -> ([f32; FEATURES], [f32; FEATURES]) {
    let n = of.len() as f64;
    let mut mean = [0.0f32; FEATURES];
    let mut variance = [0.0f32; FEATURES];
    for j in 0..FEATURES {
        let mu = of.iter().map(|f| f64::from(f.0[j])).sum::<f64>() / n;
        let var = of
            .iter()
            .map(|f| (f64::from(f.0[j]) - mu).powi(2))
            .sum::<f64>()
            / (n - 1.0).max(1.0);
        mean[j] = mu as f32;
        variance[j] = (var as f32).max(MIN_VARIANCE);
    }
    (mean, variance)
}

/// The log-likelihood of `f` under independent Gaussians.
fn log_likelihood(mean: &[f32; FEATURES], variance: &[f32; FEATURES], f: &ClusterFeatures) -> f32 {
    let mut ll = 0.0f32;
    for j in 0..FEATURES {
        let d = f.0[j] - mean[j];
        ll -= 0.5 * (d * d / variance[j] + variance[j].ln());
    }
    ll
}

/// One category's feature distribution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CategoryStats {
    pub category: Category,
    /// Clusters it was fitted on.
    pub clusters: u32,
    pub mean: [f32; FEATURES],
    pub variance: [f32; FEATURES],
}

/// The classifier: per category, independent Gaussians over the features.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelModel {
    /// What it was fitted on (the suite and its seed, the frames used), for the record.
    pub fitted_on: String,
    pub features: Vec<String>,
    pub categories: Vec<CategoryStats>,
    /// The clutter's distribution: a cluster whose clutter log-likelihood exceeds the
    /// likeliest allowed category's by more than `clutter_margin` is none of them.
    pub clutter: Option<ClutterStats>,
    /// Chosen by [`LabelModel::fit`]: the smallest margin (in steps of 0.5) at which the
    /// fitted targets lose at most [`CLUTTER_COST_PCT`] points of accuracy to the clutter.
    pub clutter_margin: f32,
    /// A cluster whose mean squared z-score under its likeliest category is above this is
    /// none of them (a box, a book, two objects as one): the 99th percentile of the fitted
    /// clusters' own.
    pub max_mean_z2: f32,
}

/// The accuracy on the fitted targets the clutter class may cost, percentage points.
pub const CLUTTER_COST_PCT: f64 = 1.0;

/// The smallest variance a feature keeps, so that one very regular category cannot make a
/// tiny deviation decisive.
const MIN_VARIANCE: f32 = 1e-4;

/// Why a label model cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum LabelModelError {
    #[error("{path}: {why}")]
    Invalid { path: String, why: String },
}

impl LabelModel {
    /// Fit the model on labelled clusters, and on clutter clusters (none of the categories)
    /// when there are at least 2.
    ///
    /// # Errors
    /// A category with fewer than 2 clusters: it cannot be modelled.
    pub fn fit(
        samples: &[(Category, ClusterFeatures)],
        clutter: &[ClusterFeatures],
        fitted_on: &str,
    ) -> Result<LabelModel, String> {
        let mut categories = Vec::new();
        for c in Category::ALL {
            let of: Vec<&ClusterFeatures> = samples
                .iter()
                .filter(|(k, _)| *k == c)
                .map(|(_, f)| f)
                .collect();
            if of.len() < 2 {
                return Err(format!(
                    "{} clusters of {}: at least 2 are needed",
                    of.len(),
                    c.name()
                ));
            }
            let (mean, variance) = moments(&of);
            categories.push(CategoryStats {
                category: c,
                clusters: of.len() as u32,
                mean,
                variance,
            });
        }
        let mut model = LabelModel {
            fitted_on: fitted_on.to_string(),
            features: FEATURE_NAMES.iter().map(|s| (*s).to_string()).collect(),
            categories,
            clutter: (clutter.len() >= 2).then(|| {
                let of: Vec<&ClusterFeatures> = clutter.iter().collect();
                let (mean, variance) = moments(&of);
                ClutterStats {
                    clusters: clutter.len() as u32,
                    mean,
                    variance,
                }
            }),
            clutter_margin: 0.0,
            max_mean_z2: f32::INFINITY,
        };
        let mut own: Vec<f32> = samples
            .iter()
            .filter_map(|(c, f)| model.mean_z2(*c, f))
            .collect();
        own.sort_by(f32::total_cmp);
        model.max_mean_z2 = own[(own.len() * 99 / 100).min(own.len() - 1)];
        let accuracy = |m: &LabelModel| {
            let right = samples
                .iter()
                .filter(|(c, f)| m.classify(f, &Category::ALL).is_some_and(|(k, _)| k == *c))
                .count();
            100.0 * right as f64 / samples.len() as f64
        };
        if model.clutter.is_some() {
            let clutter = model.clutter.take();
            let without = accuracy(&model);
            model.clutter = clutter;
            model.clutter_margin = (0..=200)
                .map(|i| i as f32 * 0.5)
                .find(|&m| {
                    model.clutter_margin = m;
                    accuracy(&model) >= without - CLUTTER_COST_PCT
                })
                .unwrap_or(100.0);
        }
        Ok(model)
    }

    /// Read a model file.
    ///
    /// # Errors
    /// The file is missing, not the format, or has other features or a bad variance.
    pub fn load(path: &Path) -> Result<LabelModel, LabelModelError> {
        let bad = |why: String| LabelModelError::Invalid {
            path: path.display().to_string(),
            why,
        };
        let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
        let model: LabelModel = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        if model.features != FEATURE_NAMES {
            return Err(bad(format!(
                "features {:?}, this build measures {FEATURE_NAMES:?}",
                model.features
            )));
        }
        if !(model.clutter_margin.is_finite() && model.clutter_margin >= 0.0) {
            return Err(bad(format!(
                "clutter_margin {} must be a number at least 0",
                model.clutter_margin
            )));
        }
        if model.max_mean_z2.is_nan() || model.max_mean_z2 <= 0.0 {
            return Err(bad(format!(
                "max_mean_z2 {} must be positive",
                model.max_mean_z2
            )));
        }
        for s in &model.categories {
            let finite = s.mean.iter().all(|v| v.is_finite());
            let positive = s.variance.iter().all(|v| v.is_finite() && *v > 0.0);
            if !finite || !positive {
                return Err(bad(format!(
                    "{}: means must be finite and variances positive",
                    s.category.name()
                )));
            }
        }
        Ok(model)
    }

    /// The mean over the features of the squared z-score of `f` under category `c`.
    pub fn mean_z2(&self, c: Category, f: &ClusterFeatures) -> Option<f32> {
        let s = self.categories.iter().find(|s| s.category == c)?;
        let sum: f32 = (0..FEATURES)
            .map(|j| (f.0[j] - s.mean[j]).powi(2) / s.variance[j])
            .sum();
        Some(sum / FEATURES as f32)
    }

    /// The log-likelihood of `f` under category `c`, `None` when the model lacks `c`.
    pub fn log_likelihood(&self, c: Category, f: &ClusterFeatures) -> Option<f32> {
        let s = self.categories.iter().find(|s| s.category == c)?;
        Some(log_likelihood(&s.mean, &s.variance, f))
    }

    /// The most likely of `allowed` for `f`, with its posterior among them (equal priors).
    /// Allocation-free. `None` when no allowed category is in the model, or when `f` is
    /// likelier clutter than the likeliest or further from it than
    /// [`LabelModel::max_mean_z2`] (none of them).
    pub fn classify(&self, f: &ClusterFeatures, allowed: &[Category]) -> Option<(Category, f32)> {
        let mut best: Option<(Category, f32)> = None;
        for &c in allowed {
            if let Some(ll) = self.log_likelihood(c, f)
                && best.is_none_or(|(_, b)| ll > b)
            {
                best = Some((c, ll));
            }
        }
        let (c, top) = best?;
        if self.mean_z2(c, f)? > self.max_mean_z2 {
            return None;
        }
        if let Some(k) = &self.clutter
            && log_likelihood(&k.mean, &k.variance, f) > top + self.clutter_margin
        {
            return None;
        }
        let total: f32 = allowed
            .iter()
            .filter_map(|&k| self.log_likelihood(k, f))
            .map(|ll| (ll - top).exp())
            .sum();
        Some((c, 1.0 / total.max(1.0)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The whole 64×64 image as a box.
    const WHOLE: [f32; 4] = [0.0, 0.0, 64.0, 64.0];

    /// A table 1 m below a camera looking straight down at it, and a box standing on it.
    fn box_on_table(side_px: usize, height_m: f32) -> (Vec<u16>, Vec<u8>, Intrinsics, Plane) {
        let k = Intrinsics {
            fx: 500.0,
            fy: 500.0,
            cx: 32.0,
            cy: 32.0,
            width: 64,
            height: 64,
        };
        let plane = Plane {
            normal: Vector3::new(0.0, 0.0, -1.0),
            offset_m: 1.0,
        };
        let mut depth = vec![1000u16; 64 * 64];
        let mut mask = vec![0u8; 64 * 64];
        let top = ((1.0 - height_m) * 1000.0) as u16;
        for y in 20..20 + side_px {
            for x in 20..20 + side_px {
                depth[y * 64 + x] = top;
                mask[y * 64 + x] = 3;
            }
        }
        (depth, mask, k, plane)
    }

    #[test]
    fn features_measure_height_and_footprint_in_the_table_frame() {
        let (depth, mask, k, plane) = box_on_table(20, 0.2);
        let f = measure(&depth, &mask, 3, WHOLE, &k, &plane).unwrap();
        assert!((f.0[0].exp() - 0.2).abs() < 1e-3, "height {}", f.0[0].exp());
        assert_eq!(
            measure(&depth, &mask, 3, [20.0, 20.0, 40.0, 40.0], &k, &plane),
            Some(f),
            "the cluster's box holds all of it"
        );
        // 20 px at 0.8 m with f = 500: a 3.2 cm square; 4 σ of a uniform side is 1.15 × it.
        let side = 20.0 * 0.8 / 500.0;
        for j in [1, 2] {
            let got = f.0[j].exp();
            assert!(
                (got / side - 1.155).abs() < 0.05,
                "extent {got} m, side {side} m"
            );
        }
        assert!(f.0[9] > 0.99, "every point on the top: {:?}", f.0);
        assert!(
            measure(&depth, &mask, 4, WHOLE, &k, &plane).is_none(),
            "no such cluster"
        );
    }

    #[test]
    fn the_likelier_allowed_category_wins() {
        let (depth, mask, k, plane) = box_on_table(20, 0.2);
        let tall = measure(&depth, &mask, 3, WHOLE, &k, &plane).unwrap();
        let (depth, mask, k, plane) = box_on_table(30, 0.05);
        let flat = measure(&depth, &mask, 3, WHOLE, &k, &plane).unwrap();
        let jitter = |f: ClusterFeatures, e: f32| {
            let mut g = f;
            g.0.iter_mut().for_each(|v| *v += e);
            g
        };
        let mut samples = Vec::new();
        for c in Category::ALL {
            let base = if c == Category::Bottle { tall } else { flat };
            samples.push((c, jitter(base, 0.01)));
            samples.push((c, jitter(base, -0.01)));
        }
        let model = LabelModel::fit(&samples, &[], "test").unwrap();
        assert_eq!(
            model
                .classify(&tall, &[Category::Bowl, Category::Bottle])
                .unwrap()
                .0,
            Category::Bottle
        );
        assert_eq!(
            model
                .classify(&flat, &[Category::Bowl, Category::Bottle])
                .unwrap()
                .0,
            Category::Bowl
        );
        let (c, p) = model.classify(&flat, &[Category::Mug]).unwrap();
        assert_eq!((c, p), (Category::Mug, 1.0), "the only one allowed");
        // Far from every category: none of them.
        let (depth, mask, k, plane) = box_on_table(8, 0.4);
        let odd = measure(&depth, &mask, 3, WHOLE, &k, &plane).unwrap();
        assert_eq!(model.classify(&odd, &Category::ALL), None);
        assert!(LabelModel::fit(&samples[..4], &[], "too few").is_err());
        // With clutter that looks like the flat box, the flat box is none of them.
        let clutter = [jitter(flat, 0.005), jitter(flat, -0.005)];
        let with_clutter = LabelModel::fit(&samples, &clutter, "test").unwrap();
        assert_eq!(with_clutter.classify(&flat, &[Category::Bowl]), None);
        assert_eq!(
            with_clutter.classify(&tall, &Category::ALL).unwrap().0,
            Category::Bottle
        );
    }
}
