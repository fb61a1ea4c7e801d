//! Geometry: camera intrinsics and projection, object poses, SO(3) helpers (exp/log,
//! allocentric ↔ egocentric, quaternion averaging), the crop window of a hypothesis, and the
//! rotation and translation errors the metrics use. Pure maths: no I/O, no threads, no
//! allocation in the per-frame functions.
//!
//! Frames: the camera frame is OpenCV (x right, y down, z forward); the object frame is NOCS
//! canonical (box centred, y up, box diagonal 1). Poses are `camera_from_object`.

pub mod intrinsics;
pub mod pose;
pub mod roi;
pub mod rotation;
pub mod rotation_grid;

pub use intrinsics::Intrinsics;
pub use pose::ObjectPose;
pub use roi::{PAPER_SIDE_PER_SIZE, Roi, translation_from_uvz, uvz_from_translation};
pub use rotation::{
    allocentric_from_egocentric, egocentric_from_allocentric, rotation_angle_deg, skew, so3_exp,
    so3_log, symmetric_rotation_error_deg, translation_error_m, viewing_ray_rotation,
    weighted_quaternion_mean,
};
