//! # icaps: category-level 6D pose, size and shape tracking from depth
//!
//! A Rust rebuild of iCaps (Deng et al., "iCaps: Iterative Category-level Object Pose and Shape
//! Estimation") for robot onboard computers: depth only, no GPU, fixed memory, a hard per-frame
//! time budget.
//!
//! The crate follows the data flow (see the README):
//!
//! - [`geometry`]: intrinsics, projection, poses, SO(3) helpers, the errors the metrics use. Pure.
//! - [`world`]: the synthetic world (procedural category shapes, mesh I/O, the depth rasteriser,
//!   sensor noise, table-top scenes and hand-held camera sweeps) that makes training data, test
//!   sequences and the benchmark suites.
//! - [`dataset`]: our sequences on disk in the NOCS-REAL275 layout, and a reader for the real one.
//! - [`eval`]: the paper's yardstick (5°5cm, IoU25, rotation and translation error, Chamfer).
//! - [`detect`]: detection without an external detector: the tabletop detector (support plane,
//!   clusters on it, proposed boxes and masks) and a source adapter that adds its detections.
//! - [`viz`]: pictures of frames, masks and boxes.
//! - [`frame`], [`source`], [`pipeline`], [`sink`]: the real-time plumbing. A [`source`] fills
//!   preallocated [`frame::DepthFrame`]s on a capture thread, the [`pipeline::FrameExchange`]
//!   hands them lock-free to the tracker thread (latest frame wins), and the reports go to the
//!   [`sink`]s, with per-stage [`pipeline::Telemetry`].
//! - [`config`]: `firmware_config/*.toml`, validated into SI values.
//!
//! Conventions used everywhere: camera frame OpenCV (x right, y down, z forward); depth files
//! u16 millimetres with 0 = no data, f32 metres in memory; object frame NOCS canonical (box
//! centred, y up, box diagonal 1); a pose is `camera_from_object` with the size `s` (box diagonal
//! in metres) kept apart: `p_camera = R · (s · p_object) + t`.

pub mod app;
pub mod category;
pub mod codebook;
pub mod config;
#[cfg(feature = "world")]
pub mod datagen;
pub mod dataset;
pub mod detect;
pub mod error;
#[cfg(feature = "world")]
pub mod eval;
pub mod filter;
pub mod frame;
pub mod geometry;
pub mod mesh;
pub mod nn;
pub mod npy;
pub mod pipeline;
pub mod report;
pub mod rng;
pub mod settings;
pub mod shape;
pub mod sink;
pub mod source;
pub mod tracker;
pub mod viz;
#[cfg(feature = "world")]
pub mod world;

pub use category::Category;
pub use error::{Error, Result};
