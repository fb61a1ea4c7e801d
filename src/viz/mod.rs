//! Pictures: depth colour-mapped, masks, projected 3D boxes of ground truth and predictions.
//!
//! [`Canvas`] is a plain RGB8 image with the few drawing primitives the overlays need (lines,
//! blended fills, a 5×7 bitmap font); [`colormap`] maps depth to colour; [`overlay`] draws the
//! things a person wants to see on a frame.

pub mod canvas;
pub mod colormap;
pub mod font;
pub mod overlay;
pub mod stream;

pub use canvas::Canvas;

/// A picture or its folder could not be written; names the file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {why}")]
pub struct VizError {
    pub path: std::path::PathBuf,
    pub why: String,
}
