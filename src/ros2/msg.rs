//! The ROS 2 messages we read and write, in CDR ([`super::cdr`]): `builtin_interfaces/Time`,
//! `geometry_msgs/PoseStamped`, `vision_msgs/Detection3DArray` and `tf2_msgs/TFMessage` (our
//! poses out), `sensor_msgs/Image` and `sensor_msgs/CameraInfo` (depth and intrinsics in, from
//! bags), and `vision_msgs/Detection2DArray` (a 2D detector's boxes in, with its masks as an
//! `Image`). Each type's fields are those of its `.msg` file in ROS 2 Humble and later
//! (`common_interfaces`, `vision_msgs` 4): the decoders read them in that order and borrow
//! strings and pixel data from the message.

use super::cdr::{CdrError, CdrReader, CdrWriter};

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

/// Write `msg` as little-endian XCDR1 into `out` (cleared first). Allocation-free once `out`
/// has [`POSE_STAMPED_MIN_LEN`] plus the frame id's length in capacity; called once per
/// object per frame on the publisher thread.
pub fn encode_pose_stamped(msg: &PoseStamped<'_>, out: &mut Vec<u8>) {
    let mut w = CdrWriter::new(out);
    write_header(&mut w, msg.stamp, msg.frame_id);
    for &v in msg.position.iter().chain(&msg.orientation_xyzw) {
        w.f64(v);
    }
}

/// Read an XCDR1 `PoseStamped`; the frame id borrows from `bytes`. Allocation-free.
///
/// # Errors
/// A [`CdrError`] naming what is wrong.
pub fn decode_pose_stamped(bytes: &[u8]) -> Result<PoseStamped<'_>, CdrError> {
    let mut r = CdrReader::new(bytes)?;
    let (stamp, frame_id) = read_header(&mut r)?;
    let pose = read_pose(&mut r)?;
    Ok(PoseStamped {
        stamp,
        frame_id,
        position: pose.position,
        orientation_xyzw: pose.orientation_xyzw,
    })
}

/// A `std_msgs/Header`: the stamp, then the frame id.
pub fn write_header(w: &mut CdrWriter<'_>, stamp: RosTime, frame_id: &str) {
    w.i32(stamp.sec);
    w.u32(stamp.nanosec);
    w.string(frame_id);
}

/// Read a `std_msgs/Header`.
///
/// # Errors
/// A [`CdrError`].
pub fn read_header<'a>(r: &mut CdrReader<'a>) -> Result<(RosTime, &'a str), CdrError> {
    let sec = r.i32()?;
    let nanosec = r.u32()?;
    Ok((RosTime { sec, nanosec }, r.string()?))
}

/// A `sensor_msgs/Image`, its pixel bytes borrowed from the message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Image<'a> {
    pub stamp: RosTime,
    pub frame_id: &'a str,
    pub height: u32,
    pub width: u32,
    /// The pixel encoding (`sensor_msgs/image_encodings.hpp`): depth cameras publish `16UC1`
    /// (millimetres) or `32FC1` (metres).
    pub encoding: &'a str,
    pub is_bigendian: bool,
    /// Bytes per row (at least `width` times the pixel size; rows may be padded).
    pub step: u32,
    pub data: &'a [u8],
}

/// Read a `sensor_msgs/Image`. Allocation-free: the pixels stay in `bytes`.
///
/// # Errors
/// A [`CdrError`].
pub fn decode_image(bytes: &[u8]) -> Result<Image<'_>, CdrError> {
    let mut r = CdrReader::new(bytes)?;
    let (stamp, frame_id) = read_header(&mut r)?;
    Ok(Image {
        stamp,
        frame_id,
        height: r.u32()?,
        width: r.u32()?,
        encoding: r.string()?,
        is_bigendian: r.u8()? != 0,
        step: r.u32()?,
        data: r.byte_sequence()?,
    })
}

/// The fields of a `sensor_msgs/CameraInfo` a depth tracker uses: the image size, the
/// distortion model with its coefficients' count and whether any is non-zero, and `k`, the
/// 3×3 intrinsic matrix of the raw image, row-major (`fx 0 cx / 0 fy cy / 0 0 1`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraInfo<'a> {
    pub stamp: RosTime,
    pub frame_id: &'a str,
    pub height: u32,
    pub width: u32,
    pub distortion_model: &'a str,
    /// Whether any coefficient of `d` is non-zero.
    pub distorted: bool,
    pub k: [f64; 9],
}

/// Read a `sensor_msgs/CameraInfo` (the fields after `k` are read too, so a truncated message
/// is refused).
///
/// # Errors
/// A [`CdrError`].
pub fn decode_camera_info(bytes: &[u8]) -> Result<CameraInfo<'_>, CdrError> {
    let mut r = CdrReader::new(bytes)?;
    let (stamp, frame_id) = read_header(&mut r)?;
    let height = r.u32()?;
    let width = r.u32()?;
    let distortion_model = r.string()?;
    let mut distorted = false;
    for _ in 0..r.sequence_len(8)? {
        distorted |= r.f64()? != 0.0;
    }
    let k = r.f64_array::<9>()?;
    let _r = r.f64_array::<9>()?;
    let _p = r.f64_array::<12>()?;
    let _binning = (r.u32()?, r.u32()?);
    let _roi = (r.u32()?, r.u32()?, r.u32()?, r.u32()?, r.bool()?);
    Ok(CameraInfo {
        stamp,
        frame_id,
        height,
        width,
        distortion_model,
        distorted,
        k,
    })
}

/// Write a `sensor_msgs/Image` into `out` (cleared first).
pub fn encode_image(image: &Image<'_>, out: &mut Vec<u8>) {
    let mut w = CdrWriter::new(out);
    write_header(&mut w, image.stamp, image.frame_id);
    w.u32(image.height);
    w.u32(image.width);
    w.string(image.encoding);
    w.u8(u8::from(image.is_bigendian));
    w.u32(image.step);
    w.byte_sequence(image.data);
}

/// Write a `sensor_msgs/CameraInfo` of an undistorted pinhole camera (`plumb_bob` with five
/// zero coefficients, `r` the identity, `p = [k | 0]`, no binning, no region of interest):
/// what a rectified depth stream's driver publishes.
pub fn encode_pinhole_camera_info(
    stamp: RosTime,
    frame_id: &str,
    width: u32,
    height: u32,
    [fx, fy, cx, cy]: [f64; 4],
    out: &mut Vec<u8>,
) {
    let mut w = CdrWriter::new(out);
    write_header(&mut w, stamp, frame_id);
    w.u32(height);
    w.u32(width);
    w.string("plumb_bob");
    w.sequence_len(5);
    for _ in 0..5 {
        w.f64(0.0);
    }
    for v in [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0] {
        w.f64(v);
    }
    for v in [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0] {
        w.f64(v);
    }
    for v in [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0] {
        w.f64(v);
    }
    w.u32(0);
    w.u32(0);
    for _ in 0..4 {
        w.u32(0);
    }
    w.bool(false);
}

/// A `geometry_msgs/Pose`: position in metres, orientation as a unit quaternion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub position: [f64; 3],
    pub orientation_xyzw: [f64; 4],
}

fn write_pose(w: &mut CdrWriter<'_>, pose: &Pose) {
    for &v in pose.position.iter().chain(&pose.orientation_xyzw) {
        w.f64(v);
    }
}

fn read_pose(r: &mut CdrReader<'_>) -> Result<Pose, CdrError> {
    let f = r.f64_array::<7>()?;
    Ok(Pose {
        position: [f[0], f[1], f[2]],
        orientation_xyzw: [f[3], f[4], f[5], f[6]],
    })
}

/// A `vision_msgs/ObjectHypothesisWithPose`: class, score and pose; the pose's covariance is
/// written as zeros (unknown) and skipped when read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hypothesis<'a> {
    pub class_id: &'a str,
    pub score: f64,
    pub pose: Pose,
}

/// Bytes of the smallest `ObjectHypothesisWithPose`: an empty class id (length and NUL), the
/// score, the pose and its 6×6 covariance, alignment left out (a lower bound, to check a
/// sequence's count against the bytes left).
const HYPOTHESIS_MIN_LEN: usize = 5 + 8 + 7 * 8 + 36 * 8;

fn write_hypothesis(w: &mut CdrWriter<'_>, h: &Hypothesis<'_>) {
    w.string(h.class_id);
    w.f64(h.score);
    write_pose(w, &h.pose);
    for _ in 0..36 {
        w.f64(0.0);
    }
}

fn read_hypothesis<'a>(r: &mut CdrReader<'a>) -> Result<Hypothesis<'a>, CdrError> {
    let class_id = r.string()?;
    let score = r.f64()?;
    let pose = read_pose(r)?;
    let _covariance = r.f64_array::<36>()?;
    Ok(Hypothesis {
        class_id,
        score,
        pose,
    })
}

/// One object of a `vision_msgs/Detection3DArray`: one hypothesis (class and score) with the
/// pose, the 3D box (centred on the pose, `size` its extents along the object's axes, metres)
/// and the track's id. The hypothesis' pose covariance is written as zeros (unknown).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection3D<'a> {
    pub class_id: &'a str,
    pub score: f64,
    pub pose: Pose,
    pub size: [f64; 3],
    pub id: &'a str,
}

/// Write a `vision_msgs/Detection3DArray` of `detections`, each stamped like the array, into
/// `out` (cleared first). Allocation-free once `out` has the capacity.
pub fn encode_detection3d_array(
    stamp: RosTime,
    frame_id: &str,
    detections: &[Detection3D<'_>],
    out: &mut Vec<u8>,
) {
    let mut w = CdrWriter::new(out);
    write_header(&mut w, stamp, frame_id);
    w.sequence_len(detections.len());
    for d in detections {
        write_header(&mut w, stamp, frame_id);
        w.sequence_len(1);
        let h = Hypothesis {
            class_id: d.class_id,
            score: d.score,
            pose: d.pose,
        };
        write_hypothesis(&mut w, &h);
        write_pose(&mut w, &d.pose);
        for &v in &d.size {
            w.f64(v);
        }
        w.string(d.id);
    }
}

/// A `vision_msgs/BoundingBox2D`, pixels: the centre (x right, y down), the rotation about it
/// (radians) and the size along the box's own axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundingBox2D {
    pub center: [f64; 2],
    pub theta: f64,
    pub size: [f64; 2],
}

/// One object of a `vision_msgs/Detection2DArray`: its header, its class hypotheses, its box
/// and the detector's id for it (a track id, or empty).
#[derive(Debug, Clone, PartialEq)]
pub struct Detection2D<'a> {
    pub stamp: RosTime,
    pub frame_id: &'a str,
    pub results: Vec<Hypothesis<'a>>,
    pub bbox: BoundingBox2D,
    pub id: &'a str,
}

impl Detection2D<'_> {
    /// The hypothesis with the highest score (the first of equal ones; a NaN score is never
    /// higher), if any.
    pub fn best(&self) -> Option<&Hypothesis<'_>> {
        self.results
            .iter()
            .reduce(|best, h| if h.score > best.score { h } else { best })
    }
}

/// A `vision_msgs/Detection2DArray`: what a 2D detector found in one image.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection2DArray<'a> {
    pub stamp: RosTime,
    pub frame_id: &'a str,
    pub detections: Vec<Detection2D<'a>>,
}

/// Bytes of the smallest `Detection2D`: a header with an empty frame id, no results, the box
/// and an empty id, alignment left out (a lower bound, as [`HYPOTHESIS_MIN_LEN`]).
const DETECTION_2D_MIN_LEN: usize = 13 + 4 + 5 * 8 + 5;

/// Write a `vision_msgs/Detection2DArray` into `out` (cleared first).
pub fn encode_detection2d_array(array: &Detection2DArray<'_>, out: &mut Vec<u8>) {
    let mut w = CdrWriter::new(out);
    write_header(&mut w, array.stamp, array.frame_id);
    w.sequence_len(array.detections.len());
    for d in &array.detections {
        write_header(&mut w, d.stamp, d.frame_id);
        w.sequence_len(d.results.len());
        for h in &d.results {
            write_hypothesis(&mut w, h);
        }
        let b = &d.bbox;
        for v in [b.center[0], b.center[1], b.theta, b.size[0], b.size[1]] {
            w.f64(v);
        }
        w.string(d.id);
    }
}

/// Read a `vision_msgs/Detection2DArray`; the strings borrow from `bytes`. Allocates the
/// detections and their hypotheses, each count first checked against the bytes left (so a
/// hostile count allocates nothing); not for the tracker thread.
///
/// # Errors
/// A [`CdrError`].
pub fn decode_detection2d_array(bytes: &[u8]) -> Result<Detection2DArray<'_>, CdrError> {
    let mut r = CdrReader::new(bytes)?;
    let (stamp, frame_id) = read_header(&mut r)?;
    let n = r.sequence_len(DETECTION_2D_MIN_LEN)?;
    let mut detections = Vec::with_capacity(n);
    for _ in 0..n {
        let (stamp, frame_id) = read_header(&mut r)?;
        let m = r.sequence_len(HYPOTHESIS_MIN_LEN)?;
        let mut results = Vec::with_capacity(m);
        for _ in 0..m {
            results.push(read_hypothesis(&mut r)?);
        }
        let [x, y, theta, size_x, size_y] = r.f64_array::<5>()?;
        detections.push(Detection2D {
            stamp,
            frame_id,
            results,
            bbox: BoundingBox2D {
                center: [x, y],
                theta,
                size: [size_x, size_y],
            },
            id: r.string()?,
        });
    }
    Ok(Detection2DArray {
        stamp,
        frame_id,
        detections,
    })
}

/// One transform of a `tf2_msgs/TFMessage`: the child frame's pose in the parent frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform<'a> {
    pub child_frame_id: &'a str,
    pub translation: [f64; 3],
    pub rotation_xyzw: [f64; 4],
}

/// Write a `tf2_msgs/TFMessage` of `transforms`, each stamped `stamp` with parent frame
/// `frame_id`, into `out` (cleared first). Allocation-free once `out` has the capacity.
pub fn encode_tf_message(
    stamp: RosTime,
    frame_id: &str,
    transforms: &[Transform<'_>],
    out: &mut Vec<u8>,
) {
    let mut w = CdrWriter::new(out);
    w.sequence_len(transforms.len());
    for t in transforms {
        write_header(&mut w, stamp, frame_id);
        w.string(t.child_frame_id);
        for &v in t.translation.iter().chain(&t.rotation_xyzw) {
            w.f64(v);
        }
    }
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
        let mut xcdr2 = out.clone();
        xcdr2[1] = 0x07;
        assert_eq!(
            decode_pose_stamped(&xcdr2).unwrap_err(),
            CdrError::Encapsulation([0, 7, 0, 0])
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

    /// `s` with each `(N*00)` written out as N zero bytes, in hex.
    fn expand_zero_runs(s: &str) -> String {
        let mut out = String::new();
        let mut rest = s;
        while let Some((before, run)) = rest.split_once('(') {
            let (n, after) = run.split_once("*00)").unwrap();
            out.push_str(before);
            out.push_str(&"00".repeat(n.parse().unwrap()));
            rest = after;
        }
        out + rest
    }

    fn hex(s: &str) -> Vec<u8> {
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    /// Bytes written by an independent encoder: `rosbags` 0.11 (`Typestore.serialize_cdr`,
    /// store `ros2_humble`) of the messages `scripts/make_ros2_bags.py` builds, with the frame
    /// id `cam`, a 2×1 image and a fifth distortion coefficient of 0.01.
    #[test]
    fn image_and_camera_info_decode_what_rosbags_writes() {
        let image = hex(
            "0001000000f15365000000000400000063616d00010000000200000006000000313655433100000004\
             0000000400000058025b02",
        );
        assert_eq!(
            decode_image(&image).unwrap(),
            Image {
                stamp: RosTime {
                    sec: 1_700_000_000,
                    nanosec: 0
                },
                frame_id: "cam",
                height: 1,
                width: 2,
                encoding: "16UC1",
                is_bigendian: false,
                step: 4,
                data: &[0x58, 0x02, 0x5b, 0x02],
            }
        );
        let mut ours = Vec::new();
        encode_image(&decode_image(&image).unwrap(), &mut ours);
        assert_eq!(ours, image, "our encoding is rosbags', byte for byte");
        for cut in [image.len() - 1, 30, 3] {
            assert!(decode_image(&image[..cut]).is_err(), "cut at {cut}");
        }
        let info = hex(concat!(
            "0001000000f15365000000000400000063616d0018000000200000000a000000706c756d625f626f",
            "62000000050000000000000000000000000000000000000000000000000000000000000000000000",
            "000000007b14ae47e17a843f0000000000003e4000000000000000000000000000002f4000000000",
            "000000000000000000003f4000000000000027400000000000000000000000000000000000000000",
            "0000f03f000000000000f03f00000000000000000000000000000000000000000000000000000000",
            "0000f03f000000000000000000000000000000000000000000000000000000000000f03f00000000",
            "00003e4000000000000000000000000000002f400000000000000000000000000000000000000000",
            "00003f40000000000000274000000000000000000000000000000000000000000000000000000000",
            "0000f03f000000000000000000000000000000000000000000000000000000000000000000",
        ));
        let k = decode_camera_info(&info).unwrap();
        // Ours, byte for byte (rosbags' message had one non-zero distortion coefficient).
        let mut ours = Vec::new();
        let stamp = RosTime {
            sec: 1_700_000_000,
            nanosec: 0,
        };
        encode_pinhole_camera_info(stamp, "cam", 32, 24, [30.0, 31.0, 15.5, 11.5], &mut ours);
        let mut theirs = info.clone();
        let d4 = 4 + 16 + 8 + 4 + 14 + 2 + 4 + 4 * 8;
        theirs[d4..d4 + 8].copy_from_slice(&0.0f64.to_le_bytes());
        assert_eq!(ours, theirs);
        assert_eq!((k.width, k.height, k.frame_id), (32, 24, "cam"));
        assert_eq!(k.distortion_model, "plumb_bob");
        assert!(k.distorted);
        assert_eq!(k.k, [30.0, 0.0, 15.5, 0.0, 31.0, 11.5, 0.0, 0.0, 1.0]);
        assert!(decode_camera_info(&info[..info.len() - 1]).is_err());
    }

    /// A `vision_msgs/Detection3DArray` of two objects and the `tf2_msgs/TFMessage` of their
    /// frames, byte for byte as `rosbags` 0.11 serialises them (store `ros2_jazzy`,
    /// `vision_msgs` registered from its `.msg` definitions, `src/ros2/schemas`).
    #[test]
    fn detections_and_transforms_are_what_rosbags_writes() {
        let stamp = RosTime {
            sec: 12,
            nanosec: 500_000_000,
        };
        let mug = Pose {
            position: [0.1, -0.05, 0.7],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        };
        let can = Pose {
            position: [-0.2, 0.0, 1.0],
            orientation_xyzw: [0.5, 0.5, 0.5, 0.5],
        };
        let detections = [
            Detection3D {
                class_id: "mug",
                score: 0.75,
                pose: mug,
                size: [0.12, 0.09, 0.1],
                id: "mug_3",
            },
            Detection3D {
                class_id: "can",
                score: 0.5,
                pose: can,
                size: [0.07, 0.12, 0.07],
                id: "can_12",
            },
        ];
        let mut out = Vec::new();
        encode_detection3d_array(stamp, "cam", &detections, &mut out);
        let theirs = hex(concat!(
            "000100000c0000000065cd1d0400000063616d00020000000c0000000065cd1d0400000063616d00",
            "01000000040000006d756700000000000000e83f9a9999999999b93f9a9999999999a9bf66666666",
            "6666e63f000000000000000000000000000000000000000000000000000000000000f03f00000000",
            "00000000000000000000000000000000000000000000000000000000000000000000000000000000",
            "00000000000000000000000000000000000000000000000000000000000000000000000000000000",
            "00000000000000000000000000000000000000000000000000000000000000000000000000000000",
            "00000000000000000000000000000000000000000000000000000000000000000000000000000000",
            "00000000000000000000000000000000000000000000000000000000000000000000000000000000",
            "00000000000000000000000000000000000000000000000000000000000000000000000000000000",
            "00000000000000000000000000000000000000000000000000000000000000000000000000000000",
            "000000009a9999999999b93f9a9999999999a9bf666666666666e63f000000000000000000000000",
            "000000000000000000000000000000000000f03fb81e85eb51b8be3f0ad7a3703d0ab73f9a999999",
            "9999b93f060000006d75675f330000000c0000000065cd1d0400000063616d000100000004000000",
            "63616e00000000000000e03f9a9999999999c9bf0000000000000000000000000000f03f00000000",
            "0000e03f000000000000e03f000000000000e03f000000000000e03f000000000000000000000000",
            "00000000000000000000000000000000000000000000000000000000000000000000000000000000",
            "00000000000000000000000000000000000000000000000000000000000000000000000000000000",
            "00000000000000000000000000000000000000000000000000000000000000000000000000000000",
            "00000000000000000000000000000000000000000000000000000000000000000000000000000000",
            "00000000000000000000000000000000000000000000000000000000000000000000000000000000",
            "00000000000000000000000000000000000000000000000000000000000000000000000000000000",
            "0000000000000000000000000000000000000000000000000000000000000000000000009a999999",
            "9999c9bf0000000000000000000000000000f03f000000000000e03f000000000000e03f00000000",
            "0000e03f000000000000e03fec51b81e85ebb13fb81e85eb51b8be3fec51b81e85ebb13f07000000",
            "63616e5f313200",
        ));
        assert_eq!(out, theirs);
        let transforms = [
            Transform {
                child_frame_id: "icaps/mug_3",
                translation: mug.position,
                rotation_xyzw: mug.orientation_xyzw,
            },
            Transform {
                child_frame_id: "icaps/can_12",
                translation: can.position,
                rotation_xyzw: can.orientation_xyzw,
            },
        ];
        encode_tf_message(stamp, "cam", &transforms, &mut out);
        let theirs = hex(concat!(
            "00010000020000000c0000000065cd1d0400000063616d000c00000069636170732f6d75675f3300",
            "000000009a9999999999b93f9a9999999999a9bf666666666666e63f000000000000000000000000",
            "000000000000000000000000000000000000f03f0c0000000065cd1d0400000063616d000d000000",
            "69636170732f63616e5f313200000000000000009a9999999999c9bf000000000000000000000000",
            "0000f03f000000000000e03f000000000000e03f000000000000e03f000000000000e03f",
        ));
        assert_eq!(out, theirs);
        // A warm buffer does not grow.
        let ptr = out.as_ptr();
        encode_tf_message(stamp, "cam", &transforms, &mut out);
        assert_eq!(out.as_ptr(), ptr);
    }

    /// A `vision_msgs/Detection2DArray` of two objects, the first with two hypotheses, byte
    /// for byte as `rosbags` 0.11 serialises it (store `ros2_jazzy`, `vision_msgs` registered
    /// from `src/ros2/schemas/Detection2DArray.msg` with `get_types_from_msg`, covariances
    /// zero), decodes to those values, and our encoder writes the same bytes.
    #[test]
    fn a_detection2d_array_decodes_what_rosbags_writes() {
        // `(N*00)`: N zero bytes (the poses' zeros and the covariances).
        let theirs = hex(&expand_zero_runs(concat!(
            "000100000c0000000065cd1d0400000063616d00020000000c0000000065cd1d0400000063616d00",
            "0200000005000000626f776c0000000000000000000000000000d03f(54*00)f03f(288*00)0400",
            "00006d756700000000000000ec3f9a9999999999b93f9a9999999999a9bf666666666666e63f",
            "(30*00)f03f(294*00)29400000000000001d400000000000000000000000000000224000000000",
            "00001840060000006d75675f330000000c0000000065cd1d0400000063616d000100000007000000",
            "706572736f6e000000000000000000000000e03f(54*00)f03f(294*00)08400000000000001040",
            "000000000000c03f000000000000004000000000000004400100000000",
        )));
        let stamp = RosTime {
            sec: 12,
            nanosec: 500_000_000,
        };
        let at = |position| Pose {
            position,
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        };
        let want = Detection2DArray {
            stamp,
            frame_id: "cam",
            detections: vec![
                Detection2D {
                    stamp,
                    frame_id: "cam",
                    results: vec![
                        Hypothesis {
                            class_id: "bowl",
                            score: 0.25,
                            pose: at([0.0; 3]),
                        },
                        Hypothesis {
                            class_id: "mug",
                            score: 0.875,
                            pose: at([0.1, -0.05, 0.7]),
                        },
                    ],
                    bbox: BoundingBox2D {
                        center: [12.5, 7.25],
                        theta: 0.0,
                        size: [9.0, 6.0],
                    },
                    id: "mug_3",
                },
                Detection2D {
                    stamp,
                    frame_id: "cam",
                    results: vec![Hypothesis {
                        class_id: "person",
                        score: 0.5,
                        pose: at([0.0; 3]),
                    }],
                    bbox: BoundingBox2D {
                        center: [3.0, 4.0],
                        theta: 0.125,
                        size: [2.0, 2.5],
                    },
                    id: "",
                },
            ],
        };
        let got = decode_detection2d_array(&theirs).unwrap();
        assert_eq!(got, want);
        assert_eq!(got.detections[0].best().map(|h| h.class_id), Some("mug"));
        let mut ours = Vec::new();
        encode_detection2d_array(&want, &mut ours);
        assert_eq!(ours, theirs, "our encoding is rosbags', byte for byte");
    }

    #[test]
    fn a_truncated_or_garbled_detection2d_array_is_an_error() {
        let stamp = RosTime { sec: 1, nanosec: 2 };
        let d = Detection2D {
            stamp,
            frame_id: "cam",
            results: vec![Hypothesis {
                class_id: "mug",
                score: 0.5,
                pose: Pose {
                    position: [0.0; 3],
                    orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
                },
            }],
            bbox: BoundingBox2D {
                center: [1.0, 2.0],
                theta: 0.0,
                size: [3.0, 4.0],
            },
            id: "7",
        };
        let array = Detection2DArray {
            stamp,
            frame_id: "cam",
            detections: vec![d.clone(), d],
        };
        let mut bytes = Vec::new();
        encode_detection2d_array(&array, &mut bytes);
        assert_eq!(decode_detection2d_array(&bytes).unwrap(), array);
        // Every cut is refused, none panics.
        for cut in 0..bytes.len() {
            assert!(
                decode_detection2d_array(&bytes[..cut]).is_err(),
                "cut at {cut}"
            );
        }
        // A count of 4 G detections, or of hypotheses, is refused before anything is sized by
        // it.
        let count_at = 4 + 16;
        let mut huge = bytes.clone();
        huge[count_at..count_at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            decode_detection2d_array(&huge),
            Err(CdrError::Truncated { .. })
        ));
        let results_at = count_at + 4 + 16;
        let mut huge = bytes.clone();
        huge[results_at..results_at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            decode_detection2d_array(&huge),
            Err(CdrError::Truncated { .. })
        ));
        // A class id that is not UTF-8, and bytes that are not CDR at all.
        let mut bad = bytes.clone();
        let class_at = results_at + 4 + 4;
        bad[class_at] = 0xFF;
        assert_eq!(decode_detection2d_array(&bad), Err(CdrError::BadString));
        assert!(decode_detection2d_array(b"not a message").is_err());
    }
}
