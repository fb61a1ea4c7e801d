//! The networks, run by tract: a category's depth encoder, LatentNet and SDF decoder, loaded
//! from `models/<category>/` and checked against its `manifest.toml` (hashes and shapes) before
//! anything runs. The SDF decoder's pose refinement runs in Rust from its raw weights
//! (`shape::sdf_mlp`); its ONNX file is loaded here only for the golden tests.

pub mod golden;
pub mod manifest;
pub mod models;
pub mod net;

pub use manifest::Manifest;
pub use models::{CategoryModels, Encoder, LatentNet, Precision};
pub use net::Net;

use std::path::PathBuf;

/// What the tracker needs of a depth encoder: normalised crops in, codes out, into the
/// caller's buffers. [`Encoder`] (tract) is the one we ship; a test can put a fake one in a
/// tracker to exercise the filter, loss and re-initialisation without a network.
pub trait CropEncoder: Send + std::fmt::Debug {
    /// Crops the encoder prefers per call (a split of the work keeps to multiples of it).
    fn chunk(&self) -> usize;

    /// Values per crop (`crop_px²`).
    fn crop_len(&self) -> usize;

    /// Code length.
    fn code_dim(&self) -> usize;

    /// Encode `crops.len() / crop_len()` crops into `codes` (`code_dim()` each).
    ///
    /// # Errors
    /// The buffers are not whole crops and codes, or the network fails.
    fn encode(&mut self, crops: &[f32], codes: &mut [f32]) -> Result<(), ModelError>;
}

/// What can go wrong when loading or running a network.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A model file cannot be read.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The manifest is missing a field, does not parse, or is for another category or format.
    #[error("{path}: {message}")]
    Manifest { path: PathBuf, message: String },
    /// A file's SHA-256 differs from the manifest's (the file was replaced or corrupted).
    #[error(
        "{path}: SHA-256 {actual} does not match the manifest's {expected}; the file was changed \
         after training (retrain, or restore it from git)"
    )]
    Hash {
        path: PathBuf,
        expected: String,
        actual: String,
    },
    /// A graph's shapes differ from the manifest's.
    #[error("{path}: {message}")]
    Shape { path: PathBuf, message: String },
    /// tract could not load, optimise or run a graph.
    #[error("{path}: tract: {message}")]
    Tract { path: PathBuf, message: String },
    /// A caller passed buffers of the wrong length (a bug in the caller).
    #[error("{path}: buffers of {got:?} values (input, output), the net takes {expected:?}")]
    Buffer {
        path: PathBuf,
        expected: (usize, usize),
        got: (usize, usize),
    },
}
