//! The Rao-Blackwellised particle filter (paper §III-B): particle buffers, motion model,
//! observation (RoI crop → encoder → codebook similarity), resampling and estimates.
//!
//! Pure maths: no I/O, no threads; buffers are allocated at construction and reused.

pub mod crop;
pub mod rbpf;
pub mod resample;
pub mod rotation_estimate;

pub use rbpf::{DetectionEvidence, Estimate, FilterParams, Hypothesis, Rbpf, ShapePrior};
pub use rotation_estimate::RotationMeanParams;
