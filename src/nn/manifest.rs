//! `models/<category>/manifest.toml`: what a model directory promises, written by
//! `training/train_category.py` (see `training/icaps_train/manifest.py`), and the checks Rust
//! makes before it trusts a file: the category, the format version, every file's SHA-256 and
//! every net's input and output shapes.
//!
//! The manifest also records training facts (losses, timings, evaluation); this reader keeps
//! only what the tracker needs and ignores the rest, so a newer trainer that adds fields still
//! loads.

use super::ModelError;
use crate::Category;
use serde::Deserialize;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

/// The manifest format this reader understands.
pub const FORMAT_VERSION: u32 = 1;

/// One ONNX network of the manifest (`[nets.<name>]`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct NetSpec {
    pub file: String,
    pub sha256: String,
    pub input_name: String,
    pub input_shape: Vec<usize>,
    pub output_name: String,
    pub output_shape: Vec<usize>,
}

/// The raw SDF-decoder weights for Rust's analytic SDF (`[nets.sdf_decoder_weights]`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct WeightsSpec {
    pub file: String,
    pub sha256: String,
    pub data_file: String,
    pub data_sha256: String,
}

/// A recorded input/output pair of one net (`[golden.<name>]`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct GoldenSpec {
    pub input_file: String,
    pub input_sha256: String,
    pub output_file: String,
    pub output_sha256: String,
    /// The ONNX file the pair was recorded with.
    pub net: String,
    /// Largest allowed absolute difference; absent where the recording runtime's integer
    /// kernels may round differently from tract's (int8).
    pub tolerance: Option<f32>,
    pub gradient_file: Option<String>,
    pub gradient_sha256: Option<String>,
}

/// The crop and point normalisation constants (`[normalisation]`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct Normalisation {
    /// Truncation of the SDF decoder's output, canonical units.
    pub sdf_clamp: f32,
    /// Render distance of the canonical instance, in object sizes.
    pub z0: f32,
    /// Metric crop side per unit of object size.
    pub side_per_size: f32,
}

/// The training data a model was trained on (`[data]`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct TrainingData {
    pub seed: u64,
    pub canonical: String,
    pub train_instances: Vec<String>,
    pub val_instances: Vec<String>,
}

/// The parts of `manifest.toml` the tracker uses.
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct Manifest {
    pub format_version: u32,
    pub category: Category,
    pub git_commit: String,
    pub crop_px: usize,
    pub latent_dim: usize,
    pub code_dim: usize,
    pub encoder_chunk: usize,
    pub data: TrainingData,
    pub normalisation: Normalisation,
    pub nets: Nets,
    #[serde(default)]
    pub golden: BTreeMap<String, GoldenSpec>,
}

/// The networks a category ships.
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct Nets {
    pub encoder: NetSpec,
    pub encoder_b1: Option<NetSpec>,
    pub encoder_int8: Option<NetSpec>,
    pub latentnet: NetSpec,
    pub sdf_decoder: NetSpec,
    pub sdf_decoder_weights: WeightsSpec,
}

impl Manifest {
    /// Read `dir/manifest.toml`, check its format version and that it is for `category`.
    ///
    /// # Errors
    /// A missing or unparsable file, another format version, or another category.
    pub fn load(dir: &Path, category: Category) -> Result<Manifest, ModelError> {
        let path = dir.join("manifest.toml");
        let text = crate::settings::read_small_text(&path, crate::settings::MAX_CONFIG_BYTES)
            .map_err(|source| ModelError::Io {
                path: path.clone(),
                source,
            })?;
        let manifest: Manifest = toml::from_str(&text).map_err(|e| ModelError::Manifest {
            path: path.clone(),
            message: e.to_string(),
        })?;
        if manifest.format_version != FORMAT_VERSION {
            return Err(ModelError::Manifest {
                path,
                message: format!(
                    "format_version {} is not the supported {FORMAT_VERSION}",
                    manifest.format_version
                ),
            });
        }
        if manifest.category != category {
            return Err(ModelError::Manifest {
                path,
                message: format!(
                    "the models are for {}, not {}",
                    manifest.category.name(),
                    category.name()
                ),
            });
        }
        Ok(manifest)
    }
}

/// Hex SHA-256 of a file.
///
/// # Errors
/// The file cannot be read.
pub fn sha256_file(path: &Path) -> Result<String, ModelError> {
    let io = |source| ModelError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let mut hasher = Sha256::new();
    let mut block = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut block).map_err(io)?;
        if n == 0 {
            break;
        }
        hasher.update(&block[..n]);
    }
    Ok(hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

/// `dir/name`, after checking that its SHA-256 is `expected`.
///
/// # Errors
/// The file is missing, unreadable, or its hash differs (the error shows both hashes).
pub fn verified_path(dir: &Path, name: &str, expected: &str) -> Result<PathBuf, ModelError> {
    let path = dir.join(name);
    let actual = sha256_file(&path)?;
    if actual != expected {
        return Err(ModelError::Hash {
            path,
            expected: expected.to_string(),
            actual,
        });
    }
    Ok(path)
}
