//! Training data for the three networks of a category (`icaps datagen`), written as `.npy`
//! arrays that Python reads with `np.load` (the format is documented in `training/README.md`).
//!
//! - [`ae`]: auto-encoder pairs: a normalised depth crop of a random training instance in
//!   clutter, with sensor noise and RoI jitter, and the clean crop of the canonical instance at
//!   the same allocentric rotation (paper §III-B);
//! - [`sdf`]: DeepSDF samples per training instance, near the surface and through the volume;
//! - [`clouds`]: LatentNet inputs: partial point clouds back-projected from rendered depth,
//!   moved into the object frame through a pose with ~5° rotation error and a small size error,
//!   farthest-point sampled.
//!
//! Instances are the category's procedural `train` / `val` splits, or meshes a user brings.

pub mod ae;
pub mod clouds;
pub mod instances;
pub mod sdf;

use crate::Category;
use serde::{Deserialize, Serialize};

/// What `icaps datagen` makes, and from which seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatagenSpec {
    pub category: Category,
    pub seed: u64,
    /// Crop side, pixels (the encoder's input is `crop_px × crop_px`).
    pub crop_px: usize,
    /// Metric crop side per unit of object size (paper: 128·z0/500 = 0.896).
    pub side_per_size: f32,
    /// Render distance of the canonical targets and codebook views, in object sizes.
    pub z0: f32,
    /// Latent size the trainer should use (recorded for it).
    pub latent_dim: usize,
    pub train_count: usize,
    pub val_count: usize,
    pub ae_pairs: usize,
    pub val_ae_pairs: usize,
    /// SDF samples per instance.
    pub sdf_samples: usize,
    /// Surface samples per instance (for Chamfer evaluation).
    pub surface_samples: usize,
    /// Partial views per instance for LatentNet.
    pub clouds_per_instance: usize,
    /// Points per cloud after farthest point sampling.
    pub cloud_points: usize,
}

impl DatagenSpec {
    /// The defaults for a full training run of `category`.
    pub fn full(category: Category) -> Self {
        DatagenSpec {
            category,
            seed: 1,
            crop_px: 64,
            side_per_size: crate::geometry::roi::PAPER_SIDE_PER_SIZE,
            z0: 3.5,
            latent_dim: 64,
            train_count: 120,
            val_count: 12,
            ae_pairs: 40_000,
            val_ae_pairs: 2_000,
            sdf_samples: 16_384,
            surface_samples: 2_048,
            clouds_per_instance: 24,
            cloud_points: 512,
        }
    }

    /// A tiny spec for smoke tests (seconds, not minutes).
    pub fn tiny(category: Category) -> Self {
        DatagenSpec {
            train_count: 4,
            val_count: 2,
            ae_pairs: 64,
            val_ae_pairs: 16,
            sdf_samples: 1_024,
            surface_samples: 256,
            clouds_per_instance: 3,
            ..DatagenSpec::full(category)
        }
    }
}
