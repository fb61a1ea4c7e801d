//! The ROS 2 wire layout of a pose, as the Zenoh middleware of ROS 2 (`rmw_zenoh_cpp`) puts
//! it on the network, so that a ROS 2 system running that middleware sees our poses as
//! `geometry_msgs/msg/PoseStamped` topics without a ROS install on our side. Pure: no I/O,
//! no threads; [`super::zenoh`] (feature `zenoh`) publishes what this module lays out.
//!
//! What we implement, and where it is specified (read, not copied):
//! - **Payload**: the message in CDR, XCDR1 ("plain CDR", what Fast CDR writes in its
//!   `DDS_CDR` mode and what `rmw_zenoh_cpp` uses, `rmw_zenoh_cpp/src/detail/cdr.cpp`),
//!   little-endian, after the 4-byte encapsulation header `00 01 00 00` (CDR_LE, OMG DDS-XTypes
//!   1.3 §7.6.3.1.2). Primitives are aligned to their own size relative to the first byte after
//!   that header; a string is a `u32` length that counts the terminating NUL, the bytes, then
//!   the NUL (OMG CDR, CORBA 3.x §9.3).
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
//! - **Type hash** `RIHS01_…` of `geometry_msgs/msg/PoseStamped`: the SHA-256 of the type's
//!   description as REP-2011 defines it, as `rosidl` generates it for ROS 2 Iron and later
//!   (the same value is published by several independent ROS 2 client libraries).
//!
//! The pose published is the object's `camera_from_object` (position in metres, orientation
//! as the unit quaternion) in the camera's optical frame (`frame_id`; REP-103 optical frames
//! are x right, y down, z forward: our camera convention). The size and extents have no field
//! in `PoseStamped`; the UDP JSON sink carries them.

use crate::Category;
use std::fmt::Write as _;

/// The DDS type name of `geometry_msgs/msg/PoseStamped`, as `rmw_zenoh` puts it in key
/// expressions.
pub const POSE_STAMPED_TYPE_NAME: &str = "geometry_msgs::msg::dds_::PoseStamped_";

/// The REP-2011 type hash of `geometry_msgs/msg/PoseStamped` (ROS 2 Iron, Jazzy, Kilted, Rolling:
/// the message definition has not changed).
pub const POSE_STAMPED_TYPE_HASH: &str =
    "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8";

/// The XCDR1 little-endian encapsulation header (representation id CDR_LE, options 0).
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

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

/// Bytes of an encoded `PoseStamped` with an empty frame id: header, stamp, string length and
/// NUL, padding to 8, seven `f64`. Each byte of the frame id adds one, up to the padding.
pub const POSE_STAMPED_MIN_LEN: usize = 4 + 16 + 56;

/// A ROS 2 time (`builtin_interfaces/msg/Time`): `sec` seconds plus `nanosec` nanoseconds,
/// `nanosec` in `[0, 1e9)`, so -1.7 s is `{sec: -2, nanosec: 300_000_000}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RosTime {
    pub sec: i32,
    pub nanosec: u32,
}

impl RosTime {
    /// The time `seconds` (rounded to the nearest nanosecond), or `None` when it is not finite
    /// or outside the `i32` seconds range. Allocation-free.
    pub fn from_seconds(seconds: f64) -> Option<RosTime> {
        if !seconds.is_finite() {
            return None;
        }
        let total_ns = (seconds * 1e9).round();
        let sec = (total_ns / 1e9).floor();
        if sec < f64::from(i32::MIN) || sec > f64::from(i32::MAX) {
            return None;
        }
        // total_ns - sec * 1e9 is in [0, 1e9] up to rounding; clamp the top end.
        let nanosec = (total_ns - sec * 1e9).clamp(0.0, 999_999_999.0) as u32;
        Some(RosTime {
            sec: sec as i32,
            nanosec,
        })
    }

    /// Seconds as `f64`.
    pub fn as_seconds(self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// A `geometry_msgs/msg/PoseStamped`: header (stamp, frame id) and pose (position in metres,
/// orientation quaternion in x y z w order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseStamped<'a> {
    pub stamp: RosTime,
    pub frame_id: &'a str,
    pub position: [f64; 3],
    pub orientation_xyzw: [f64; 4],
}

/// Why CDR bytes do not decode as a `PoseStamped`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// The first four bytes are not the XCDR1 little-endian encapsulation header.
    #[error("not little-endian XCDR1 (encapsulation header {0:02x?})")]
    Encapsulation([u8; 4]),
    /// The bytes end before the message does.
    #[error("truncated: {needed} bytes needed, {got} present")]
    Truncated { needed: usize, got: usize },
    /// The frame id is not NUL-terminated UTF-8.
    #[error("the frame id is not a NUL-terminated UTF-8 string")]
    BadString,
}

/// Write `msg` as little-endian XCDR1 into `out` (cleared first). Allocation-free once `out`
/// has [`POSE_STAMPED_MIN_LEN`] plus the frame id's length in capacity; called once per
/// object per frame on the publisher thread.
pub fn encode_pose_stamped(msg: &PoseStamped<'_>, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&CDR_LE_HEADER);
    let mut w = CdrWriter { out };
    w.put(&msg.stamp.sec.to_le_bytes());
    w.put(&msg.stamp.nanosec.to_le_bytes());
    // The length counts the terminating NUL. A frame id beyond u32::MAX bytes cannot exist in
    // memory we are given here in practice; saturate rather than wrap.
    let len = u32::try_from(msg.frame_id.len() + 1).unwrap_or(u32::MAX);
    w.put(&len.to_le_bytes());
    w.out.extend_from_slice(msg.frame_id.as_bytes());
    w.out.push(0);
    for v in msg.position.iter().chain(&msg.orientation_xyzw) {
        w.put(&v.to_le_bytes());
    }
}

/// Appends primitives at their natural alignment, counted from the byte after the
/// encapsulation header, padding with zeros.
struct CdrWriter<'a> {
    out: &'a mut Vec<u8>,
}

impl CdrWriter<'_> {
    /// Align to `bytes.len()` (a primitive's size: 4 or 8) and append.
    fn put(&mut self, bytes: &[u8]) {
        let pos = self.out.len() - CDR_LE_HEADER.len();
        let pad = pos.next_multiple_of(bytes.len()) - pos;
        self.out.extend(std::iter::repeat_n(0u8, pad));
        self.out.extend_from_slice(bytes);
    }
}

/// Read a little-endian XCDR1 `PoseStamped`; the frame id borrows from `bytes`.
/// Allocation-free.
///
/// # Errors
/// A [`CdrError`] naming what is wrong.
pub fn decode_pose_stamped(bytes: &[u8]) -> Result<PoseStamped<'_>, CdrError> {
    let head = match bytes.get(..4) {
        Some(&[a, b, c, d]) => [a, b, c, d],
        _ => {
            return Err(CdrError::Truncated {
                needed: 4,
                got: bytes.len(),
            });
        }
    };
    if head != CDR_LE_HEADER {
        return Err(CdrError::Encapsulation(head));
    }
    let mut r = CdrReader { bytes, pos: 4 };
    let sec = i32::from_le_bytes(r.array::<4>()?);
    let nanosec = u32::from_le_bytes(r.array::<4>()?);
    let len = u32::from_le_bytes(r.array::<4>()?) as usize;
    let start = r.pos;
    let raw = r.take(start, len)?;
    r.pos = start + len;
    let (&nul, text) = raw.split_last().ok_or(CdrError::BadString)?;
    if nul != 0 {
        return Err(CdrError::BadString);
    }
    let frame_id = std::str::from_utf8(text).map_err(|_| CdrError::BadString)?;
    let mut f = [0.0f64; 7];
    for v in &mut f {
        *v = f64::from_le_bytes(r.array::<8>()?);
    }
    Ok(PoseStamped {
        stamp: RosTime { sec, nanosec },
        frame_id,
        position: [f[0], f[1], f[2]],
        orientation_xyzw: [f[3], f[4], f[5], f[6]],
    })
}

struct CdrReader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    fn take(&self, start: usize, len: usize) -> Result<&'a [u8], CdrError> {
        self.bytes
            .get(start..start + len)
            .ok_or(CdrError::Truncated {
                needed: start + len,
                got: self.bytes.len(),
            })
    }

    /// The next `N`-byte primitive, aligned to `N` from the end of the header.
    fn array<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        let body = self.pos - CDR_LE_HEADER.len();
        let start = CDR_LE_HEADER.len() + body.next_multiple_of(N);
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(start, N)?);
        self.pos = start + N;
        Ok(a)
    }
}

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

/// Where and under which names our poses appear in a ROS 2 graph.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ros2Names {
    /// `ROS_DOMAIN_ID` of the receiving system (0 by default).
    pub domain_id: u32,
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

    /// The Zenoh key expression samples of `topic` are put on.
    pub fn topic_key_expr(&self, topic: &str) -> String {
        format!(
            "{}/{}/{POSE_STAMPED_TYPE_NAME}/{POSE_STAMPED_TYPE_HASH}",
            self.domain_id,
            topic.trim_matches('/')
        )
    }

    /// The liveliness token of our node, for Zenoh session id `zid` (hex, as zenoh prints
    /// it) and node id `node_id` (unique within the session).
    pub fn node_token(&self, zid: &str, node_id: u32) -> String {
        let mut s = String::new();
        self.token_prefix(&mut s, zid, node_id, node_id, "NN");
        s
    }

    /// The liveliness token of the publisher `entity_id` (unique within the session) of
    /// node `node_id` on `topic`.
    pub fn publisher_token(&self, zid: &str, node_id: u32, entity_id: u32, topic: &str) -> String {
        let mut s = String::new();
        self.token_prefix(&mut s, zid, node_id, entity_id, "MP");
        s.push('/');
        mangle(&mut s, topic);
        let _ = write!(
            s,
            "/{POSE_STAMPED_TYPE_NAME}/{POSE_STAMPED_TYPE_HASH}/{PUBLISHER_QOS}"
        );
        s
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

/// Append `name` with every `/` replaced by `%` (a liveliness token component cannot hold a
/// `/`).
fn mangle(s: &mut String, name: &str) {
    s.extend(name.chars().map(|c| if c == '/' { '%' } else { c }));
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

    fn pose(frame_id: &str) -> PoseStamped<'_> {
        PoseStamped {
            stamp: RosTime {
                sec: 1,
                nanosec: 500_000_000,
            },
            frame_id,
            position: [1.0, -2.0, 0.5],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        }
    }

    /// Hand-computed: 1.0 = 0x3FF0_0000_0000_0000, -2.0 = 0xC000_…, 0.5 = 0x3FE0_…,
    /// 500_000_000 = 0x1DCD_6500.
    fn golden_tail() -> Vec<u8> {
        let mut v = Vec::new();
        v.extend([0, 0, 0, 0, 0, 0, 0xF0, 0x3F]); // x = 1
        v.extend([0, 0, 0, 0, 0, 0, 0x00, 0xC0]); // y = -2
        v.extend([0, 0, 0, 0, 0, 0, 0xE0, 0x3F]); // z = 0.5
        v.extend([0; 24]); // qx qy qz = 0
        v.extend([0, 0, 0, 0, 0, 0, 0xF0, 0x3F]); // qw = 1
        v
    }

    #[test]
    fn cdr_golden_bytes_without_padding() {
        // "cam" + NUL = 4 bytes ends the string at body offset 16: already 8-aligned.
        let mut golden = vec![
            0x00, 0x01, 0x00, 0x00, // CDR_LE
            0x01, 0x00, 0x00, 0x00, // sec = 1
            0x00, 0x65, 0xCD, 0x1D, // nanosec = 5e8
            0x04, 0x00, 0x00, 0x00, // strlen incl. NUL
            b'c', b'a', b'm', 0x00,
        ];
        golden.extend(golden_tail());
        let mut out = Vec::new();
        encode_pose_stamped(&pose("cam"), &mut out);
        assert_eq!(out, golden);
        assert_eq!(out.len(), POSE_STAMPED_MIN_LEN);
    }

    #[test]
    fn cdr_golden_bytes_with_padding() {
        // "camera" + NUL = 7 bytes ends at body offset 19: 5 zero bytes pad to 24.
        let mut golden = vec![
            0x00, 0x01, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00, 0x00, 0x65, 0xCD, 0x1D, 0x07, 0x00,
            0x00, 0x00,
        ];
        golden.extend(b"camera\0");
        golden.extend([0; 5]);
        golden.extend(golden_tail());
        let mut out = vec![0xAA; 3]; // stale content is cleared
        encode_pose_stamped(&pose("camera"), &mut out);
        assert_eq!(out, golden);
        assert_eq!(decode_pose_stamped(&out).unwrap(), pose("camera"));
    }

    #[test]
    fn decode_round_trips_and_rejects_bad_bytes() {
        let mut out = Vec::new();
        for id in ["", "c", "camera_depth_optical_frame", "a/b_c"] {
            let msg = PoseStamped {
                stamp: RosTime {
                    sec: -2,
                    nanosec: 300_000_000,
                },
                frame_id: id,
                position: [0.1, -0.05, 0.7],
                orientation_xyzw: [0.1, 0.2, 0.3, 0.927],
            };
            encode_pose_stamped(&msg, &mut out);
            assert_eq!(decode_pose_stamped(&out).unwrap(), msg, "{id:?}");
            assert_eq!(out.len() % 8, 4, "the body ends on an f64");
        }
        let err = decode_pose_stamped(&out[..out.len() - 1]).unwrap_err();
        assert!(matches!(err, CdrError::Truncated { .. }), "{err}");
        let mut big_endian = out.clone();
        big_endian[1] = 0x00;
        assert_eq!(
            decode_pose_stamped(&big_endian).unwrap_err(),
            CdrError::Encapsulation([0, 0, 0, 0])
        );
        assert!(matches!(
            decode_pose_stamped(&out[..2]),
            Err(CdrError::Truncated { needed: 4, got: 2 })
        ));
    }

    #[test]
    fn encode_does_not_grow_a_warm_buffer() {
        let mut out = Vec::with_capacity(POSE_STAMPED_MIN_LEN + 32);
        let ptr = out.as_ptr();
        for _ in 0..3 {
            encode_pose_stamped(&pose("camera_depth_optical_frame"), &mut out);
        }
        assert_eq!(out.as_ptr(), ptr);
    }

    #[test]
    fn ros_time_floors_to_non_negative_nanoseconds() {
        assert_eq!(
            RosTime::from_seconds(-1.7),
            Some(RosTime {
                sec: -2,
                nanosec: 300_000_000
            })
        );
        assert_eq!(
            RosTime::from_seconds(1.7),
            Some(RosTime {
                sec: 1,
                nanosec: 700_000_000
            })
        );
        // 1 ns below a whole second rounds within the second, not to nanosec = 1e9.
        let t = RosTime::from_seconds(2.999_999_999_9).unwrap();
        assert_eq!((t.sec, t.nanosec), (3, 0));
        assert_eq!(RosTime::from_seconds(f64::NAN), None);
        assert_eq!(RosTime::from_seconds(3e9), None);
        assert!((RosTime::from_seconds(12.25).unwrap().as_seconds() - 12.25).abs() < 1e-12);
    }

    #[test]
    fn topic_and_key_expression_follow_rmw_zenoh() {
        let names = Ros2Names::default();
        let topic = names.topic(Category::Mug, 3);
        assert_eq!(topic, "/icaps/mug_3/pose");
        assert_eq!(
            names.topic_key_expr(&topic),
            "0/icaps/mug_3/pose/geometry_msgs::msg::dds_::PoseStamped_/\
             RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
        );
        let robot = Ros2Names {
            domain_id: 7,
            namespace: "/robot1/arm".to_string(),
            ..Ros2Names::default()
        };
        let topic = robot.topic(Category::Can, 12);
        assert_eq!(topic, "/robot1/arm/icaps/can_12/pose");
        assert!(
            robot
                .topic_key_expr(&topic)
                .starts_with("7/robot1/arm/icaps/can_12/pose/")
        );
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
            names.publisher_token(zid, 0, 5, "/icaps/mug_3/pose"),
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
