//! Detection without an external detector: the tabletop detector finds the support plane,
//! groups what stands on it into clusters, and proposes a box and a mask for each; the user
//! names the category (or picks one cluster by index), or names several and each cluster is
//! labelled by its shape ([`labels`]).
//!
//! - [`plane`]: the plane fit (RANSAC on back-projected depth samples, least-squares refinement).
//! - [`tabletop`]: [`TabletopDetector`], its parameters, and the [`Selection`] of proposals.
//! - [`labels`]: the category of a cluster from its shape on the table ([`labels::LabelModel`]).
//! - [`source`]: [`DetectingSource`], a [`crate::source::DepthSource`] adapter that runs the
//!   detector on every frame of any source.
//! - [`file`]: [`file::FileDetections`], the same for a robot's own detector: boxes and masks
//!   from a file, matched to the frames by index or time; [`udp`], the same live, one datagram
//!   per image; [`ros2`], live from a ROS 2 detector's `vision_msgs/Detection2DArray` and mask
//!   topics over Zenoh (feature `zenoh`). The live inputs share [`arrivals`]: what has arrived,
//!   matched to the frames as they are captured.

pub mod arrivals;
pub mod file;
pub mod labels;
pub mod plane;
pub mod ros2;
pub mod source;
pub mod tabletop;
pub mod udp;

pub use plane::Plane;
pub use source::DetectingSource;
pub use tabletop::{
    CategorySet, DetectError, Outcome, PixelClass, Proposal, Selection, TabletopDetector,
    TabletopParams,
};
