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
