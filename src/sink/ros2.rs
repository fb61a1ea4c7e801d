//! Our outputs as ROS 2 topics, and their layout as the Zenoh middleware of ROS 2
//! (`rmw_zenoh_cpp`) puts them on the network, so that a ROS 2 system sees them without a ROS
//! install on our side. Pure: no I/O, no threads (only [`StampClock`] reads the wall clock);
//! [`super::zenoh`] (feature `zenoh`) publishes what this module lays out, [`super::bag`]
//! records the same messages in a bag, and [`crate::detect::ros2`] takes detections in the
//! same layout.
//!
//! The topics ([`Ros2Names`]), under the configured namespace:
//! - `<ns>/icaps/detections`: one `vision_msgs/msg/Detection3DArray` per frame, every tracked
//!   object with its category (`class_id`), confidence (`score`), pose and 3D box, and its
//!   track as `id` (`mug_3`);
//! - `<ns>/tf`: one `tf2_msgs/msg/TFMessage` per frame, a transform per object from the
//!   camera's frame to `icaps/<category>_<track>`;
//! - `<ns>/icaps/<category>_<track>/pose`: one `geometry_msgs/msg/PoseStamped` per object per
//!   frame, a topic per track.
//!
//! What we implement, and where it is specified (read, not copied):
//! - **Payload**: the message in little-endian XCDR1 ([`crate::ros2::cdr`]; what `rmw_zenoh_cpp`
//!   uses, `rmw_zenoh_cpp/src/detail/cdr.cpp`), laid out by [`crate::ros2::msg`].
//! - **Key expression** of a topic: `<domain_id>/<fully qualified name without the leading
//!   slash>/<DDS type name>/<type hash>` (`rmw_zenoh` `docs/design.md`, "Topic and Service name
//!   mapping to Zenoh key expressions").
//! - **Liveliness tokens** that make the node and its publishers visible to `ros2 node list` /
//!   `ros2 topic list`: `@ros2_lv/<domain>/<zid>/<node_id>/<node_id>/NN/<enclave>/<ns>/<node>`
//!   and `@ros2_lv/<domain>/<zid>/<node_id>/<entity_id>/MP/<enclave>/<ns>/<node>/<topic>/<type>/
//!   <hash>/<qos>`, each `/` inside a component replaced by `%`, an empty enclave or namespace
//!   written `%` (same document, "Graph Cache"; the QoS component as `qos_to_keyexpr` in
//!   `rmw_zenoh_cpp/src/detail/liveliness_utils.cpp`, fields left empty where they equal
//!   `rmw_zenoh`'s defaults of `rmw_zenoh_cpp/src/detail/qos.cpp`).
//! - **Attachment** of every sample: sequence number (`i64` LE), source timestamp (ns since the
//!   UNIX epoch, `i64` LE), the GID length as one byte (16) and the 16-byte publisher GID
//!   (`rmw_zenoh` `docs/design.md`, "Publishers").
//! - **Type hash** `RIHS01_…` of each type ([`crate::ros2::MsgType`]), the SHA-256 of its
//!   description as REP-2011 defines it, for ROS 2 Iron and later. Humble has no type hashes:
//!   its `rmw_zenoh_cpp` writes `TypeHashNotSupported` in their place ([`Distro::Humble`]).
//!
//! Poses are the object's `camera_from_object` (position in metres, orientation as the unit
//! quaternion) in the camera's optical frame (`frame_id`; REP-103 optical frames are x right,
//! y down, z forward: our camera convention); the box size is the object's extents.

use crate::Category;
use crate::ros2::MsgType;
use crate::ros2::msg::{self, Detection3D, Pose, RosTime, Transform};
use std::fmt::Write as _;

/// What `rmw_zenoh` of Humble writes where later distributions write a type hash.
pub const NO_TYPE_HASH: &str = "TypeHashNotSupported";

/// The ROS 2 distribution the receiving system runs, as far as the wire layout differs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Distro {
    /// Humble: no type hashes in key expressions and liveliness tokens.
    Humble,
    /// Iron, Jazzy, Kilted, Rolling: REP-2011 type hashes.
    #[default]
    Jazzy,
}

impl std::str::FromStr for Distro {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "humble" => Ok(Distro::Humble),
            "iron" | "jazzy" | "kilted" | "rolling" => Ok(Distro::Jazzy),
            other => Err(format!(
                "ROS 2 distribution `{other}`: humble, iron, jazzy, kilted or rolling"
            )),
        }
    }
}

/// How `header.stamp` is made from a frame's `timestamp_s` (seconds on the stream's clock),
/// and how a stamp that comes in is put back on that clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Stamp {
    /// UNIX time of the first frame stamped plus the time since it: what ROS nodes expect of
    /// a live camera.
    #[default]
    Anchored,
    /// `timestamp_s` as is (a replay's recorded times, such as a ROS 2 bag's stamps).
    Stream,
}

/// Stream times as ROS 2 times under a [`Stamp`] policy; the anchor is taken at the first
/// call. Allocation-free.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StampClock {
    stamp: Stamp,
    anchor_s: Option<f64>,
}

impl StampClock {
    pub fn new(stamp: Stamp) -> StampClock {
        StampClock {
            stamp,
            anchor_s: None,
        }
    }

    /// The ROS 2 time, seconds, of the frame at `timestamp_s`: under [`Stamp::Anchored`] the
    /// first call reads the wall clock and anchors the stream there.
    pub fn ros_seconds(&mut self, timestamp_s: f64) -> f64 {
        match self.stamp {
            Stamp::Stream => timestamp_s,
            Stamp::Anchored => {
                let anchor = *self
                    .anchor_s
                    .get_or_insert_with(|| unix_now_s() - timestamp_s);
                anchor + timestamp_s
            }
        }
    }
}

/// Seconds since the UNIX epoch (0 if the clock is before it).
pub fn unix_now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The liveliness admin space of `rmw_zenoh` (a hermetic Zenoh namespace: `*` and `**` never
/// match it).
pub const ADMIN_SPACE: &str = "@ros2_lv";

/// Our publishers' QoS in `rmw_zenoh`'s liveliness form: reliable, volatile, keep last 10
/// (ROS 2's default publisher profile). The fields, `:`-separated, are reliability,
/// durability, `history,depth`, `deadline_s,deadline_ns`, `lifespan_s,lifespan_ns`,
/// `liveliness,lease_s,lease_ns`; a field equal to `rmw_zenoh`'s default (reliable, volatile,
/// keep last 42, infinite durations, automatic liveliness) is left empty, so only the depth
/// is written.
pub const PUBLISHER_QOS: &str = "::,10:,:,:,,";

/// Bytes of the attachment `rmw_zenoh` expects on every sample.
pub const ATTACHMENT_LEN: usize = 8 + 8 + 1 + GID_LEN;

/// Bytes of a publisher GID (`RMW_GID_STORAGE_SIZE` in ROS 2 Jazzy and later).
pub const GID_LEN: usize = 16;

/// Why a ROS 2 name is not valid.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    /// A namespace, node name or frame id breaks the ROS 2 naming rules
    /// (design.ros2.org "Topic and Service name mapping"): tokens of `[A-Za-z0-9_]`, not starting
    /// with a digit, separated by single `/`.
    #[error("{what} {name:?} is not a valid ROS 2 name: {why}")]
    Invalid {
        what: &'static str,
        name: String,
        why: &'static str,
    },
}

/// The largest `ROS_DOMAIN_ID` ROS 2 allows (design.ros2.org, "ROS_DOMAIN_ID").
pub const MAX_DOMAIN_ID: u32 = 232;

/// The domain `ROS_DOMAIN_ID` names (`value`, the variable's value if set): 0 when unset or
/// empty, as ROS 2 itself takes it.
///
/// # Errors
/// A value that is not a number in `0..=`[`MAX_DOMAIN_ID`], said with the variable's name.
pub fn domain_id_from_env(value: Option<&str>) -> Result<u32, String> {
    match value.map(str::trim) {
        None | Some("") => Ok(0),
        Some(v) => v
            .parse::<u32>()
            .ok()
            .filter(|d| *d <= MAX_DOMAIN_ID)
            .ok_or_else(|| format!("ROS_DOMAIN_ID={v} is not a ROS 2 domain (0 to 232)")),
    }
}

/// Where and under which names our poses appear in a ROS 2 graph.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ros2Names {
    /// `ROS_DOMAIN_ID` of the receiving system (0 by default), at most [`MAX_DOMAIN_ID`].
    pub domain_id: u32,
    /// What the receiving system runs.
    pub distro: Distro,
    /// The namespace, `/` for none, else `/a/b` (no trailing slash).
    pub namespace: String,
    /// The node name the topics are published under.
    pub node_name: String,
    /// `header.frame_id` of every pose: the camera's optical frame in the robot's TF tree.
    pub frame_id: String,
}

impl Default for Ros2Names {
    /// Domain 0, namespace `/`, node `icaps`, frame `camera_depth_optical_frame` (the name
    /// common ROS camera drivers give the depth camera's optical frame).
    fn default() -> Self {
        Ros2Names {
            domain_id: 0,
            distro: Distro::Jazzy,
            namespace: "/".to_string(),
            node_name: "icaps".to_string(),
            frame_id: "camera_depth_optical_frame".to_string(),
        }
    }
}

/// Whether `token` is one ROS 2 name token: non-empty, `[A-Za-z0-9_]`, no leading digit.
fn check_token(token: &str) -> Result<(), &'static str> {
    let first = token.bytes().next().ok_or("empty token")?;
    if first.is_ascii_digit() {
        return Err("a token starts with a digit");
    }
    if !token
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'_')
    {
        return Err("only letters, digits and _ are allowed");
    }
    Ok(())
}

impl Ros2Names {
    /// Check the names against the ROS 2 rules.
    ///
    /// # Errors
    /// [`NameError::Invalid`] naming the field and the rule.
    pub fn validate(&self) -> Result<(), NameError> {
        let bad = |what, name: &str, why| NameError::Invalid {
            what,
            name: name.to_string(),
            why,
        };
        if self.domain_id > MAX_DOMAIN_ID {
            return Err(bad(
                "domain id",
                &self.domain_id.to_string(),
                "ROS 2 domains are 0 to 232",
            ));
        }
        if self.namespace != "/" {
            let rest = self
                .namespace
                .strip_prefix('/')
                .ok_or_else(|| bad("namespace", &self.namespace, "must start with /"))?;
            for t in rest.split('/') {
                check_token(t).map_err(|why| bad("namespace", &self.namespace, why))?;
            }
        }
        check_token(&self.node_name).map_err(|why| bad("node name", &self.node_name, why))?;
        // frame ids are TF names: same token rules, `/` allowed inside but not leading.
        if self.frame_id.starts_with('/') {
            return Err(bad("frame id", &self.frame_id, "must not start with /"));
        }
        for t in self.frame_id.split('/') {
            check_token(t).map_err(|why| bad("frame id", &self.frame_id, why))?;
        }
        Ok(())
    }

    /// The fully qualified topic of one track: `<namespace>/icaps/<category>_<track>/pose`,
    /// e.g. `/icaps/mug_3/pose`. One topic per track, so a ROS subscriber picks an object by
    /// name, and the type (`PoseStamped`) needs no id field.
    pub fn topic(&self, category: Category, track_id: u32) -> String {
        let ns = self.namespace.trim_end_matches('/');
        format!("{ns}/icaps/{}_{track_id}/pose", category.name())
    }

    /// The fully qualified topic of every frame's `Detection3DArray`: `<namespace>/icaps/detections`.
    pub fn detections_topic(&self) -> String {
        format!("{}/icaps/detections", self.namespace.trim_end_matches('/'))
    }

    /// The fully qualified TF topic: `<namespace>/tf` (`/tf` without a namespace).
    pub fn tf_topic(&self) -> String {
        format!("{}/tf", self.namespace.trim_end_matches('/'))
    }

    /// The TF frame of one track: `icaps/<category>_<track>`.
    pub fn object_frame(category: Category, track_id: u32) -> heapless::String<32> {
        let mut s = heapless::String::new();
        let _ = write!(s, "icaps/{}_{track_id}", category.name());
        s
    }

    /// The type hash component of key expressions and tokens for this distribution.
    fn hash_of(&self, ty: &MsgType) -> &'static str {
        match self.distro {
            Distro::Humble => NO_TYPE_HASH,
            Distro::Jazzy => ty.hash,
        }
    }

    /// The Zenoh key expression samples of `topic` (messages of type `ty`) are put on.
    pub fn topic_key_expr(&self, topic: &str, ty: &MsgType) -> String {
        format!(
            "{}/{}/{}/{}",
            self.domain_id,
            topic.trim_matches('/'),
            ty.dds_name,
            self.hash_of(ty)
        )
    }

    /// The liveliness token of our node, for Zenoh session id `zid` (hex, as zenoh prints
    /// it) and node id `node_id` (unique within the session).
    pub fn node_token(&self, zid: &str, node_id: u32) -> String {
        let mut s = String::new();
        self.token_prefix(&mut s, zid, node_id, node_id, "NN");
        s
    }

    /// The liveliness token of the publisher or subscription `entity_id` (unique within the
    /// session) of node `node_id` on `topic` (messages of type `ty`). A subscription's QoS is
    /// written as our publishers' ([`PUBLISHER_QOS`]: ROS 2's default profile, which
    /// subscriptions share).
    pub fn entity_token(
        &self,
        zid: &str,
        (node_id, entity_id): (u32, u32),
        entity: Entity,
        topic: &str,
        ty: &MsgType,
    ) -> String {
        let kind = match entity {
            Entity::Publisher => "MP",
            Entity::Subscription => "MS",
        };
        let mut s = String::new();
        self.token_prefix(&mut s, zid, node_id, entity_id, kind);
        s.push('/');
        mangle(&mut s, topic);
        let _ = write!(s, "/{}/{}/{PUBLISHER_QOS}", ty.dds_name, self.hash_of(ty));
        s
    }

    /// The fully qualified name of `topic` as ROS 2 resolves it in our namespace: a name that
    /// starts with `/` as it is, any other under the namespace (`detections` in `/robot1` is
    /// `/robot1/detections`).
    ///
    /// # Errors
    /// [`NameError::Invalid`] for a name that breaks the ROS 2 naming rules (the `~` and `{}`
    /// substitutions are not supported).
    pub fn resolve_topic(&self, topic: &str) -> Result<String, NameError> {
        let bad = |why| NameError::Invalid {
            what: "topic",
            name: topic.to_string(),
            why,
        };
        let full = match topic.strip_prefix('/') {
            Some(_) => topic.to_string(),
            None => format!("{}/{topic}", self.namespace.trim_end_matches('/')),
        };
        for t in full[1..].split('/') {
            check_token(t).map_err(bad)?;
        }
        Ok(full)
    }

    /// `@ros2_lv/<domain>/<zid>/<node_id>/<entity_id>/<kind>/%/<ns>/<node>`: no enclave (SROS
    /// is not used), the namespace mangled (`%` for none).
    fn token_prefix(&self, s: &mut String, zid: &str, node_id: u32, entity_id: u32, kind: &str) {
        let _ = write!(
            s,
            "{ADMIN_SPACE}/{}/{zid}/{node_id}/{entity_id}/{kind}/%/",
            self.domain_id
        );
        // rcl's empty namespace is "/", which mangles to rmw_zenoh's "%".
        mangle(s, &self.namespace);
        s.push('/');
        mangle(s, &self.node_name);
    }
}

/// What a liveliness token announces on a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Entity {
    /// A publisher (`MP` in the token).
    Publisher,
    /// A subscription (`MS`).
    Subscription,
}

/// Append `name` with every `/` replaced by `%` (a liveliness token component cannot hold a
/// `/`).
fn mangle(s: &mut String, name: &str) {
    s.extend(name.chars().map(|c| if c == '/' { '%' } else { c }));
}

/// One tracked object as the ROS 2 outputs carry it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RosObject {
    pub track_id: u32,
    pub category: Category,
    /// The object in the camera frame: metres, unit quaternion.
    pub pose: Pose,
    /// The box's extents along the object's axes, metres.
    pub extents_m: [f64; 3],
    /// The track's confidence in `[0, 1]`.
    pub score: f64,
}

impl RosObject {
    /// The object of a tracker report.
    pub fn of(o: &crate::report::TrackedObject) -> RosObject {
        let t = o.camera_from_object.translation_m;
        let q = o.camera_from_object.rotation.quaternion();
        RosObject {
            track_id: o.track_id,
            category: o.category,
            pose: Pose {
                position: [t.x, t.y, t.z].map(f64::from),
                orientation_xyzw: [q.i, q.j, q.k, q.w].map(f64::from),
            },
            extents_m: o.extents_m.map(f64::from),
            score: f64::from(o.confidence),
        }
    }
}

/// Encodes a frame's objects into the messages of the three topics, in one reused buffer.
/// Allocation-free once warm (the track ids and frame names live in fixed-capacity strings).
#[derive(Debug)]
pub struct FrameEncoder {
    frame_id: String,
    buf: Vec<u8>,
    ids: heapless::Vec<heapless::String<32>, { crate::report::MAX_TRACKS }>,
    frames: heapless::Vec<heapless::String<32>, { crate::report::MAX_TRACKS }>,
}

impl FrameEncoder {
    /// An encoder of messages in the camera frame `frame_id`.
    pub fn new(frame_id: &str) -> FrameEncoder {
        FrameEncoder {
            frame_id: frame_id.to_string(),
            buf: Vec::with_capacity(4096),
            ids: heapless::Vec::new(),
            frames: heapless::Vec::new(),
        }
    }

    /// One object's `PoseStamped`.
    pub fn pose(&mut self, stamp: RosTime, o: &RosObject) -> &[u8] {
        msg::encode_pose_stamped(
            &msg::PoseStamped {
                stamp,
                frame_id: &self.frame_id,
                position: o.pose.position,
                orientation_xyzw: o.pose.orientation_xyzw,
            },
            &mut self.buf,
        );
        &self.buf
    }

    fn name_tracks(&mut self, objects: &[RosObject]) {
        self.ids.clear();
        self.frames.clear();
        for o in objects.iter().take(crate::report::MAX_TRACKS) {
            let mut id = heapless::String::new();
            let _ = write!(id, "{}_{}", o.category.name(), o.track_id);
            let _ = self.ids.push(id);
            let _ = self
                .frames
                .push(Ros2Names::object_frame(o.category, o.track_id));
        }
    }

    /// The frame's `Detection3DArray` (every object, at most [`crate::report::MAX_TRACKS`]).
    pub fn detections(&mut self, stamp: RosTime, objects: &[RosObject]) -> &[u8] {
        self.name_tracks(objects);
        let mut dets: heapless::Vec<Detection3D<'_>, { crate::report::MAX_TRACKS }> =
            heapless::Vec::new();
        for (o, id) in objects.iter().zip(&self.ids) {
            let _ = dets.push(Detection3D {
                class_id: o.category.name(),
                score: o.score,
                pose: o.pose,
                size: o.extents_m,
                id,
            });
        }
        msg::encode_detection3d_array(stamp, &self.frame_id, &dets, &mut self.buf);
        &self.buf
    }

    /// The frame's `TFMessage`: camera frame to each object's frame.
    pub fn tf(&mut self, stamp: RosTime, objects: &[RosObject]) -> &[u8] {
        self.name_tracks(objects);
        let mut tfs: heapless::Vec<Transform<'_>, { crate::report::MAX_TRACKS }> =
            heapless::Vec::new();
        for (o, child) in objects.iter().zip(&self.frames) {
            let _ = tfs.push(Transform {
                child_frame_id: child,
                translation: o.pose.position,
                rotation_xyzw: o.pose.orientation_xyzw,
            });
        }
        msg::encode_tf_message(stamp, &self.frame_id, &tfs, &mut self.buf);
        &self.buf
    }
}

/// The metadata `rmw_zenoh` attaches to every sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// Per publisher, counting from 1.
    pub sequence_number: i64,
    /// Publication time, nanoseconds since the UNIX epoch.
    pub source_timestamp_ns: i64,
    /// The publisher's GID.
    pub gid: [u8; GID_LEN],
}

impl Attachment {
    /// The attachment bytes. Allocation-free.
    pub fn encode(&self) -> [u8; ATTACHMENT_LEN] {
        let mut b = [0u8; ATTACHMENT_LEN];
        b[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        b[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        b[16] = GID_LEN as u8;
        b[17..].copy_from_slice(&self.gid);
        b
    }

    /// Read attachment bytes; `None` unless they have the layout above.
    pub fn decode(bytes: &[u8]) -> Option<Attachment> {
        if bytes.len() != ATTACHMENT_LEN || usize::from(bytes[16]) != GID_LEN {
            return None;
        }
        let mut gid = [0u8; GID_LEN];
        gid.copy_from_slice(&bytes[17..]);
        Some(Attachment {
            sequence_number: i64::from_le_bytes(bytes[..8].try_into().ok()?),
            source_timestamp_ns: i64::from_le_bytes(bytes[8..16].try_into().ok()?),
            gid,
        })
    }
}

/// A publisher's GID from its liveliness token: the first 16 bytes of the token's SHA-256.
/// `rmw_zenoh_cpp` hashes the same token with XXH3-128 instead; receivers treat the GID as an
/// opaque id of the publisher (message info), so any stable hash of the unique token serves.
pub fn publisher_gid(token: &str) -> [u8; GID_LEN] {
    use sha2::Digest;
    let digest = sha2::Sha256::digest(token.as_bytes());
    let mut gid = [0u8; GID_LEN];
    gid.copy_from_slice(&digest[..GID_LEN]);
    gid
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topic_and_key_expression_follow_rmw_zenoh() {
        let names = Ros2Names::default();
        let topic = names.topic(Category::Mug, 3);
        assert_eq!(topic, "/icaps/mug_3/pose");
        assert_eq!(
            names.topic_key_expr(&topic, &crate::ros2::POSE_STAMPED),
            "0/icaps/mug_3/pose/geometry_msgs::msg::dds_::PoseStamped_/\
             RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
        );
        assert_eq!(names.detections_topic(), "/icaps/detections");
        assert_eq!(names.tf_topic(), "/tf");
        assert_eq!(
            names.topic_key_expr(&names.tf_topic(), &crate::ros2::TF_MESSAGE),
            "0/tf/tf2_msgs::msg::dds_::TFMessage_/\
             RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
        );
        let humble = Ros2Names {
            distro: Distro::Humble,
            ..Ros2Names::default()
        };
        assert_eq!(
            humble.topic_key_expr(&humble.detections_topic(), &crate::ros2::DETECTION_3D_ARRAY),
            "0/icaps/detections/vision_msgs::msg::dds_::Detection3DArray_/TypeHashNotSupported"
        );
        assert_eq!("humble".parse(), Ok(Distro::Humble));
        assert!("foxy".parse::<Distro>().is_err());
        let robot = Ros2Names {
            domain_id: 7,
            namespace: "/robot1/arm".to_string(),
            ..Ros2Names::default()
        };
        let topic = robot.topic(Category::Can, 12);
        assert_eq!(topic, "/robot1/arm/icaps/can_12/pose");
        assert!(
            robot
                .topic_key_expr(&topic, &crate::ros2::POSE_STAMPED)
                .starts_with("7/robot1/arm/icaps/can_12/pose/")
        );
        assert_eq!(robot.detections_topic(), "/robot1/arm/icaps/detections");
        assert_eq!(robot.tf_topic(), "/robot1/arm/tf");
    }

    #[test]
    fn liveliness_tokens_follow_rmw_zenoh() {
        let zid = "aac3178e146ba6f1fc6e6a4085e77f21";
        let names = Ros2Names::default();
        assert_eq!(
            names.node_token(zid, 0),
            "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/icaps"
        );
        assert_eq!(
            names.entity_token(
                zid,
                (0, 5),
                Entity::Publisher,
                "/icaps/mug_3/pose",
                &crate::ros2::POSE_STAMPED
            ),
            "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/5/MP/%/%/icaps/%icaps%mug_3%pose/\
             geometry_msgs::msg::dds_::PoseStamped_/\
             RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8/::,10:,:,:,,"
        );
        let robot = Ros2Names {
            namespace: "/robot1".to_string(),
            ..Ros2Names::default()
        };
        assert_eq!(
            robot.node_token(zid, 2),
            "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/2/2/NN/%/%robot1/icaps"
        );
    }

    #[test]
    fn the_domain_comes_from_ros_domain_id() {
        assert_eq!(domain_id_from_env(None), Ok(0));
        assert_eq!(domain_id_from_env(Some("")), Ok(0));
        assert_eq!(domain_id_from_env(Some(" 42 ")), Ok(42));
        for bad in ["233", "-1", "ten"] {
            let e = domain_id_from_env(Some(bad)).unwrap_err();
            assert!(e.contains("ROS_DOMAIN_ID") && e.contains(bad), "{e}");
        }
        let far = Ros2Names {
            domain_id: 300,
            ..Ros2Names::default()
        };
        assert!(far.validate().is_err());
    }

    #[test]
    fn a_frame_is_encoded_with_track_ids_and_object_frames_without_growing() {
        let objects: Vec<RosObject> = crate::report::tests::report(3, &[2, 5])
            .objects
            .iter()
            .map(RosObject::of)
            .collect();
        let stamp = RosTime { sec: 4, nanosec: 0 };
        let mut enc = FrameEncoder::new("cam");
        let dets = enc.detections(stamp, &objects).to_vec();
        let mut want = Vec::new();
        let d = |o: &RosObject, id| Detection3D {
            class_id: "can",
            score: o.score,
            pose: o.pose,
            size: o.extents_m,
            id,
        };
        msg::encode_detection3d_array(
            stamp,
            "cam",
            &[d(&objects[0], "can_2"), d(&objects[1], "can_5")],
            &mut want,
        );
        assert_eq!(dets, want);
        let tf = enc.tf(stamp, &objects).to_vec();
        let t = |o: &RosObject, child| Transform {
            child_frame_id: child,
            translation: o.pose.position,
            rotation_xyzw: o.pose.orientation_xyzw,
        };
        msg::encode_tf_message(
            stamp,
            "cam",
            &[t(&objects[0], "icaps/can_2"), t(&objects[1], "icaps/can_5")],
            &mut want,
        );
        assert_eq!(tf, want);
        let ptr = enc.detections(stamp, &objects).as_ptr();
        assert_eq!(
            enc.tf(stamp, &objects).as_ptr(),
            ptr,
            "one buffer, not regrown"
        );
    }

    #[test]
    fn names_are_validated() {
        assert_eq!(Ros2Names::default().validate(), Ok(()));
        let cases = [
            ("robot", "icaps", "cam", "namespace", "must start with /"),
            (
                "/1robot",
                "icaps",
                "cam",
                "namespace",
                "a token starts with a digit",
            ),
            ("/a//b", "icaps", "cam", "namespace", "empty token"),
            (
                "/",
                "ic-aps",
                "cam",
                "node name",
                "only letters, digits and _",
            ),
            ("/", "icaps", "/cam", "frame id", "must not start with /"),
            (
                "/",
                "icaps",
                "cam frame",
                "frame id",
                "only letters, digits and _",
            ),
        ];
        for (ns, node, frame, what, why) in cases {
            let names = Ros2Names {
                namespace: ns.to_string(),
                node_name: node.to_string(),
                frame_id: frame.to_string(),
                ..Ros2Names::default()
            };
            let err = names.validate().unwrap_err().to_string();
            assert!(err.starts_with(what) && err.contains(why), "{err}");
        }
    }

    #[test]
    fn attachment_layout() {
        let a = Attachment {
            sequence_number: 2,
            source_timestamp_ns: 0x0102_0304_0506_0708,
            gid: [0xAB; GID_LEN],
        };
        let b = a.encode();
        assert_eq!(&b[..8], &[2, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(&b[8..16], &[8, 7, 6, 5, 4, 3, 2, 1]);
        assert_eq!(b[16], 16);
        assert_eq!(Attachment::decode(&b), Some(a));
        assert_eq!(Attachment::decode(&b[..32]), None);
        let g1 = publisher_gid("@ros2_lv/0/x/0/1/MP/%/%/icaps/%a");
        let g2 = publisher_gid("@ros2_lv/0/x/0/2/MP/%/%/icaps/%a");
        assert_ne!(g1, g2);
        assert_eq!(g1, publisher_gid("@ros2_lv/0/x/0/1/MP/%/%/icaps/%a"));
    }
}
