//! The synthetic world: procedural category shapes, the sensor noise model, a simulated 2D
//! detector, table-top scenes with hand-held camera sweeps, and the named benchmark suites.
//! Meshes from users and the depth rasteriser it draws with are in [`crate::mesh`].
//!
//! The same code makes the training data, the codebook renders, the test sequences and the
//! benchmark suites, so what the tracker is trained on and what it is measured on agree.

pub mod detector;
pub mod noise;
pub mod scene;
pub mod shapes;
pub mod suite;
pub mod user_meshes;

/// Why the synthetic world could not build a scene or render a frame.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// Shape parameters are out of range.
    #[error(transparent)]
    Shape(#[from] shapes::ShapeError),
    /// The sensor noise model's parameters are invalid.
    #[error(transparent)]
    Noise(#[from] noise::NoiseError),
    /// The simulated detector's parameters or inputs are invalid.
    #[error(transparent)]
    Detector(#[from] detector::DetectorError),
    /// A user's mesh folder could not be read.
    #[error(transparent)]
    UserMeshes(#[from] user_meshes::UserMeshError),
}
