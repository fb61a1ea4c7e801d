//! The yardstick: the paper's metrics (5°5cm, 10°5cm, IoU25, IoU50, rotation and translation
//! error, Chamfer distance), the prediction file, and the report tables.
//!
//! The pieces follow the evaluation code of iCaps, which inherits NOCS' and
//! 6-PACK's code:
//!
//! - [`box3d`]: the exact oriented-box IoU and the legacy NOCS "IoU" (the axis-0 bug) that the
//!   paper's tables use;
//! - [`chamfer`]: the Chamfer distance and surface sampling;
//! - [`prediction`]: the JSON-lines prediction file a tracker writes;
//! - [`metrics`]: the per-frame scores and thresholds;
//! - [`report`]: per-sequence, per-category and overall aggregation, and the Markdown tables;
//! - [`failures`]: the failing frames of each track, classified by their likely cause.

pub mod box3d;
pub mod chamfer;
pub mod failures;
pub mod metrics;
pub mod report;

pub use crate::dataset::prediction::{self, Prediction, read_predictions, write_predictions};
pub use box3d::{OrientedBox, legacy_iou, true_iou};
pub use chamfer::{chamfer_distance, sample_surface};
pub use metrics::{FrameScore, score_frame};
pub use report::{GroundTruthFrame, Report, ShapeLookup, evaluate};

/// Why an evaluation could not be run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    /// The prediction file cannot be read.
    #[error(transparent)]
    Prediction(#[from] crate::dataset::prediction::PredictionError),
    /// The data handed to an evaluation function is inconsistent: a mesh triangle naming a
    /// missing vertex, a mesh without area, two ground-truth entries for one target and frame,
    /// a prediction whose category differs from its target's.
    #[error("{what}")]
    InvalidInput { what: String },
}
