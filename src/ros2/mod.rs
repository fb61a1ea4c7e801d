//! ROS 2 messages as bytes: CDR ([`cdr`]), the message types the tracker reads from bags and
//! writes to a ROS 2 graph or a bag ([`msg`]), and the names, hashes and definitions of those
//! types ([`MsgType`]). Pure: no I/O, no ROS install. The bag reader is
//! [`crate::source::rosbag`]; the publishers are [`crate::sink::bag`] (a bag) and
//! [`crate::sink::zenoh`] (feature `zenoh`), named by [`crate::sink::ros2`]; the subscriber of
//! a 2D detector's messages is [`crate::detect::ros2`].

pub mod cdr;
pub mod msg;

/// A ROS 2 message type: its name, as bags and `rmw_zenoh` write it, its REP-2011 type hash
/// and its definition (the `.msg` fields with every nested type after a line of `=`, as
/// rosbag2 stores a schema in `ros2msg` encoding).
///
/// The hashes are those `rosidl` generates for ROS 2 Iron and later (the definitions have not
/// changed since); they were computed from the definitions with `rosbags` 0.11
/// (`Typestore.hash_rihs01`), which also gives the published value of
/// `geometry_msgs/msg/PoseStamped`. The definitions are `src/ros2/schemas/*.msg`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MsgType {
    /// `package/msg/Name`.
    pub name: &'static str,
    /// The DDS type name `rmw_zenoh` puts in key expressions: `package::msg::dds_::Name_`.
    pub dds_name: &'static str,
    /// `RIHS01_` and the SHA-256 of the type description, hex.
    pub hash: &'static str,
    pub definition: &'static str,
}

pub const IMAGE: MsgType = MsgType {
    name: "sensor_msgs/msg/Image",
    dds_name: "sensor_msgs::msg::dds_::Image_",
    hash: "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
    definition: include_str!("schemas/Image.msg"),
};

pub const CAMERA_INFO: MsgType = MsgType {
    name: "sensor_msgs/msg/CameraInfo",
    dds_name: "sensor_msgs::msg::dds_::CameraInfo_",
    hash: "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
    definition: include_str!("schemas/CameraInfo.msg"),
};

pub const POSE_STAMPED: MsgType = MsgType {
    name: "geometry_msgs/msg/PoseStamped",
    dds_name: "geometry_msgs::msg::dds_::PoseStamped_",
    hash: "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    definition: include_str!("schemas/PoseStamped.msg"),
};

/// `vision_msgs/msg/Detection3DArray` of `vision_msgs` 4 (ROS 2 Humble and later).
pub const DETECTION_3D_ARRAY: MsgType = MsgType {
    name: "vision_msgs/msg/Detection3DArray",
    dds_name: "vision_msgs::msg::dds_::Detection3DArray_",
    hash: "RIHS01_793f5eab9595ac1c0da07873cc859db42eae51f0ee76056db8562515d830e018",
    definition: include_str!("schemas/Detection3DArray.msg"),
};

/// `vision_msgs/msg/Detection2DArray` of `vision_msgs` 4 (ROS 2 Humble and later): what a 2D
/// detector publishes, and what `--detections ros2:TOPIC` takes.
pub const DETECTION_2D_ARRAY: MsgType = MsgType {
    name: "vision_msgs/msg/Detection2DArray",
    dds_name: "vision_msgs::msg::dds_::Detection2DArray_",
    hash: "RIHS01_214274120007f4a683866481336b70310268cfa107aebe9d594a6acf75bda968",
    definition: include_str!("schemas/Detection2DArray.msg"),
};

pub const TF_MESSAGE: MsgType = MsgType {
    name: "tf2_msgs/msg/TFMessage",
    dds_name: "tf2_msgs::msg::dds_::TFMessage_",
    hash: "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    definition: include_str!("schemas/TFMessage.msg"),
};
