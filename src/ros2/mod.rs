//! ROS 2 messages as bytes: CDR ([`cdr`]) and the message types the tracker reads from bags and
//! writes to a ROS 2 graph ([`msg`]). Pure: no I/O, no ROS install. The bag reader is
//! [`crate::source::rosbag`]; the publisher is [`crate::sink::ros2`] (names, key expressions
//! and liveliness of `rmw_zenoh`) with [`crate::sink::zenoh`] (feature `zenoh`).

pub mod cdr;
pub mod msg;
