//! Shape and pose in rounds (paper §III-C/D): object points from the eroded mask, the LatentNet
//! input, the SDF decoder with its input gradient, the Gauss-Newton pose (and size) refinement
//! against it, and the decoded surface. Pure maths: no I/O except loading the decoder's weight
//! files, no threads.

pub mod object_points;
pub mod points;
pub mod refine;
pub mod sdf;
pub mod sdf_mlp;
pub mod surface;

pub use refine::{PoseRefiner, RefineConfig, RefineConfigError, RefineOutcome};
pub use sdf::{BoxSdf, FiniteDifferenceSdf, Sdf, SphereSdf};
pub use sdf_mlp::{LatentError, SdfEvaluator, SdfMlp, ShapeModelError};
