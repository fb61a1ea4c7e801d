//! Live detections from a ROS 2 graph: `--detections ros2:TOPIC[@ENDPOINT]` (feature `zenoh`)
//! subscribes, in the layout of `rmw_zenoh_cpp` and under the same names as the Zenoh sink
//! ([`crate::sink::ros2`]: domain, distribution, namespace), to a 2D detector's two topics:
//!
//! - `TOPIC`: `vision_msgs/msg/Detection2DArray` (`vision_msgs` 4, Humble and later), one per
//!   image. Per detection, the hypothesis with the highest score gives the category (its
//!   `class_id`: one of our category names, in any case; any other class is ignored and
//!   counted) and the score (in `[0, 1]`); the box is `bbox` (centre and size in pixels; a
//!   rotated box gives the axis-aligned box around it); `id`, when it is a number, is the
//!   detector's track id (a hint for association).
//! - `TOPIC/mask` ([`MASK_SUFFIX`]): `sensor_msgs/msg/Image`, `mono8` or `8UC1`, of the depth
//!   frames' size, with the `header.stamp` of its array: pixel value k is the k-th detection
//!   of the array (1-based), 0 is no detection.
//!
//! A relative TOPIC is resolved under `--ros-namespace`, as ROS 2 resolves names. The arrays
//! are matched to the depth frames by `header.stamp`: the nearest within half a frame interval
//! of the frame's time on the ROS clock ([`Stamp`]: for a live source the UNIX time at which
//! the first frame was captured plus the stream's time since, so the detector's clock and ours
//! must agree to a fraction of a frame; a ROS 2 bag's frames keep their stamps). A mask goes
//! with the array of the same stamp.
//!
//! As with the file and UDP inputs ([`super::file`], [`super::udp`]), the capture thread never
//! waits ([`super::arrivals`]), and a detection without pixels is dropped: a frame whose array
//! has not arrived is tracked without detections, and so is a frame whose array came without
//! its mask. Frames matched and missing, arrays late, messages that do not decode (or a mask
//! of another encoding or size), detections of an unknown class, arrays without their mask and
//! detections dropped are counted and printed at the end of the run.
//!
//! [`Ros2Inbox`] takes the messages' CDR bytes; the Zenoh subscriber ([`open`]) feeds it from
//! its own threads.

use super::arrivals::{self, Arrival, Arrivals, Inbox};
use crate::Category;
use crate::frame::{DepthFrame, FrameDetection, NO_DETECTION};
use crate::ros2::msg::{BoundingBox2D, RosTime, decode_detection2d_array, decode_image};
use crate::sink::ros2::{NameError, Ros2Names, Stamp, StampClock};
use crate::source::{DepthSource, SourceError, SourceStatus};

/// The mask topic is the detections topic with this after it.
pub const MASK_SUFFIX: &str = "/mask";

/// The encodings a mask may have (`sensor_msgs/image_encodings.hpp`): one byte per pixel.
pub const MASK_ENCODINGS: [&str; 2] = ["mono8", "8UC1"];

/// Arrays in flight, and as many waiting for their frame, at most.
pub const PENDING_ARRAYS: usize = 64;

/// Masks in flight, and as many waiting, at most (each is a frame's pixels).
pub const PENDING_MASKS: usize = 8;

/// The node the subscriptions belong to in the ROS 2 graph (beside the sink's `icaps`).
pub const NODE_NAME: &str = "icaps_detections";

/// The largest mask value, so the last detection of an array a mask can name.
const MAX_MASK_VALUE: usize = u8::MAX as usize;

/// Why `--detections ros2:…` cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Ros2InputError {
    /// The spec is not `TOPIC[@ENDPOINT]`, or the topic breaks the ROS 2 naming rules.
    #[error("--detections ros2:{spec}: {why}")]
    Spec { spec: String, why: String },
    /// Zenoh refused the configuration, or could not open the session or declare the
    /// subscriptions.
    #[error("--detections ros2:{spec}: {message}")]
    Middleware { spec: String, message: String },
    /// The build has no Zenoh.
    #[error("--detections ros2:{spec} needs a build with `--features zenoh`")]
    NotBuilt { spec: String },
}

/// Where the detections come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ros2InputOptions {
    /// The spec as given, after `ros2:`, for messages.
    spec: String,
    /// The detections topic, fully qualified; the masks are on it with [`MASK_SUFFIX`].
    topic: String,
    /// Domain, distribution and namespace; the node is [`NODE_NAME`].
    names: Ros2Names,
    /// The clock the frames' times are put on to meet the stamps.
    stamp: Stamp,
    /// Zenoh locators to connect to (the router) and to listen on.
    connect: Vec<String>,
    listen: Vec<String>,
}

impl Ros2InputOptions {
    /// Read `TOPIC[@ENDPOINT]` (what follows `ros2:`): the topic, resolved in `names`'
    /// namespace, and the Zenoh router to connect to (by default `tcp/localhost:7447`, as the
    /// sink); the session listens on `tcp/localhost:0` as an `rmw_zenoh` node does.
    ///
    /// # Errors
    /// [`Ros2InputError::Spec`] for an empty or invalid topic or endpoint.
    pub fn parse(spec: &str, names: &Ros2Names, stamp: Stamp) -> Result<Self, Ros2InputError> {
        let bad = |why: String| Ros2InputError::Spec {
            spec: spec.to_string(),
            why,
        };
        let (topic, endpoint) = match spec.split_once('@') {
            Some((t, e)) if e.contains('/') && !e.starts_with('/') && !e.ends_with('/') => (t, e),
            Some(_) => {
                return Err(bad(
                    "the endpoint after @ is not a Zenoh locator, e.g. tcp/192.168.1.5:7447".into(),
                ));
            }
            None => (spec, crate::sink::spec::DEFAULT_ZENOH_ENDPOINT),
        };
        let names = Ros2Names {
            node_name: NODE_NAME.to_string(),
            ..names.clone()
        };
        let topic = names
            .resolve_topic(topic)
            .map_err(|e: NameError| bad(e.to_string()))?;
        Ok(Ros2InputOptions {
            spec: spec.to_string(),
            topic,
            names,
            stamp,
            connect: vec![endpoint.to_string()],
            listen: vec!["tcp/localhost:0".to_string()],
        })
    }

    /// The detections' topic, fully qualified.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// The masks' topic: the detections topic and [`MASK_SUFFIX`].
    pub fn mask_topic(&self) -> String {
        format!("{}{MASK_SUFFIX}", self.topic)
    }
}

/// What a [`Ros2Detections`] did over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Ros2DetectionCounts {
    /// Frames whose array had arrived.
    pub matched: u64,
    /// Frames whose array had not arrived (tracked without detections).
    pub missing: u64,
    /// Arrays that arrived after their frame, or were pushed out of the queue unmatched.
    pub late: u64,
    /// Messages (arrays or masks) that did not decode, and masks of another encoding or size.
    pub invalid: u64,
    /// Detections of the matched arrays whose best class is not one of our categories (or
    /// that have no hypothesis).
    pub unknown_class: u64,
    /// Matched arrays with detections whose mask had not arrived: their detections dropped.
    pub masks_missing: u64,
    /// Detections dropped otherwise: a box that is not finite and of positive size, a score
    /// outside `[0, 1]`, beyond the mask's 255 values or the frame's 254 ids, or no pixels.
    pub dropped: u64,
}

impl Ros2DetectionCounts {
    /// The counts in a line, for the input `label`.
    pub fn describe(&self, label: &str) -> String {
        format!(
            "detections from {label}: {} frames matched, {} frames without (not arrived in \
             time), {} arrays late, {} messages invalid, {} detections of an unknown class, {} \
             arrays without their mask (used without detections), {} detections dropped (bad \
             box or score, no pixels in the mask, or beyond the frame's ids)",
            self.matched,
            self.missing,
            self.late,
            self.invalid,
            self.unknown_class,
            self.masks_missing,
            self.dropped
        )
    }
}

/// One detection of an array, as the tracker takes it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Received {
    /// Its pixels' value in the mask: its place in the array, from 1.
    value: u8,
    category: Category,
    score: f32,
    box_px: [f32; 4],
    track_hint: Option<u32>,
}

/// An array, checked, waiting for its frame.
#[derive(Debug, Clone, PartialEq)]
struct ArrayArrival {
    stamp: RosTime,
    detections: Vec<Received>,
    unknown_class: u64,
    bad: u64,
}

/// A mask, checked (the frames' size, one byte per pixel), waiting for its frame.
#[derive(Debug, Clone, PartialEq)]
struct MaskArrival {
    stamp: RosTime,
    /// Row-major, the row padding removed.
    pixels: Vec<u8>,
}

impl Arrival for ArrayArrival {
    fn frame(&self) -> Option<u64> {
        None
    }

    fn time_s(&self) -> Option<f64> {
        Some(self.stamp.as_seconds())
    }
}

impl Arrival for MaskArrival {
    fn frame(&self) -> Option<u64> {
        None
    }

    fn time_s(&self) -> Option<f64> {
        Some(self.stamp.as_seconds())
    }
}

/// The axis-aligned box `[x0, y0, x1, y1]` around `b`: a `w × h` box turned by θ spans
/// `(|cos θ| w + |sin θ| h) / 2` either side of its centre in x and `(|sin θ| w + |cos θ| h) / 2`
/// in y. `None` unless finite and of positive size.
fn box_px(b: &BoundingBox2D) -> Option<[f32; 4]> {
    let (c, s) = (b.theta.cos().abs(), b.theta.sin().abs());
    let [w, h] = b.size;
    let (hx, hy) = ((c * w + s * h) / 2.0, (s * w + c * h) / 2.0);
    let [x, y] = b.center;
    let r = [x - hx, y - hy, x + hx, y + hy].map(|v| v as f32);
    (r.iter().all(|v| v.is_finite()) && r[0] < r[2] && r[1] < r[3]).then_some(r)
}

/// Decode and check an array: what the tracker takes of each detection.
fn array_arrival(bytes: &[u8]) -> Result<ArrayArrival, crate::ros2::cdr::CdrError> {
    let msg = decode_detection2d_array(bytes)?;
    let mut a = ArrayArrival {
        stamp: msg.stamp,
        detections: Vec::with_capacity(msg.detections.len().min(MAX_MASK_VALUE)),
        unknown_class: 0,
        bad: 0,
    };
    for (i, d) in msg.detections.iter().enumerate() {
        let Some((category, best)) = d
            .best()
            .and_then(|h| Some((h.class_id.parse::<Category>().ok()?, h)))
        else {
            a.unknown_class += 1;
            continue;
        };
        let value = u8::try_from(i + 1).ok();
        match (value, box_px(&d.bbox)) {
            (Some(value), Some(box_px)) if (0.0..=1.0).contains(&best.score) => {
                a.detections.push(Received {
                    value,
                    category,
                    score: best.score as f32,
                    box_px,
                    track_hint: d.id.parse().ok(),
                });
            }
            _ => a.bad += 1,
        }
    }
    Ok(a)
}

/// Decode and check a mask for frames of `width × height`; `None` when it does not decode,
/// is not one byte per pixel, is of another size or has fewer bytes than its rows need.
fn mask_arrival(bytes: &[u8], (width, height): (u32, u32)) -> Option<MaskArrival> {
    let image = decode_image(bytes).ok()?;
    if !MASK_ENCODINGS.contains(&image.encoding)
        || (image.width, image.height) != (width, height)
        || image.step < width
        || image.step == 0
    {
        return None;
    }
    let (w, h) = (width as usize, height as usize);
    let mut pixels = Vec::with_capacity(w * h);
    for row in image.data.chunks(image.step as usize).take(h) {
        pixels.extend_from_slice(row.get(..w)?);
    }
    (pixels.len() == w * h).then_some(MaskArrival {
        stamp: image.stamp,
        pixels,
    })
}

/// Takes the CDR bytes of the detector's messages, from whatever receives them (Zenoh's
/// threads), and queues them for their frames. Never blocks.
#[derive(Debug, Clone)]
pub struct Ros2Inbox {
    arrays: Inbox<ArrayArrival>,
    masks: Inbox<MaskArrival>,
    size: (u32, u32),
}

impl Ros2Inbox {
    /// A `Detection2DArray`'s bytes.
    pub fn array(&self, bytes: &[u8]) {
        match array_arrival(bytes) {
            Ok(a) => {
                self.arrays.push(a);
            }
            Err(_) => self.arrays.invalid(),
        }
    }

    /// A mask `Image`'s bytes.
    pub fn mask(&self, bytes: &[u8]) {
        match mask_arrival(bytes, self.size) {
            Some(m) => {
                self.masks.push(m);
            }
            None => self.masks.invalid(),
        }
    }
}

/// A source whose frames get their detections from a ROS 2 detector's arrays and masks (any
/// the source had are replaced).
pub struct Ros2Detections<S> {
    inner: S,
    label: String,
    arrays: Arrivals<ArrayArrival>,
    masks: Arrivals<MaskArrival>,
    clock: StampClock,
    counts: Ros2DetectionCounts,
    /// What keeps the messages coming (the Zenoh session and its subscriptions), dropped with
    /// the source.
    _link: Option<Box<dyn Send>>,
}

impl<S: DepthSource> Ros2Detections<S> {
    /// `inner`'s frames with the detections given to the returned inbox; `label` names the
    /// input in the notes, `stamp` says how frame times meet the stamps.
    pub fn new(inner: S, label: &str, stamp: Stamp) -> (Self, Ros2Inbox) {
        let (array_inbox, arrays) = arrivals::queue(PENDING_ARRAYS);
        let (mask_inbox, masks) = arrivals::queue(PENDING_MASKS);
        let inbox = Ros2Inbox {
            arrays: array_inbox,
            masks: mask_inbox,
            size: inner.size(),
        };
        let source = Ros2Detections {
            inner,
            label: label.to_string(),
            arrays,
            masks,
            clock: StampClock::new(stamp),
            counts: Ros2DetectionCounts::default(),
            _link: None,
        };
        (source, inbox)
    }

    pub fn counts(&self) -> Ros2DetectionCounts {
        Ros2DetectionCounts {
            late: self.arrays.late(),
            invalid: self.arrays.invalid() + self.masks.invalid(),
            ..self.counts
        }
    }
}

/// Replace `frame`'s detections and mask with `array`'s, painted from `mask`; the detections
/// dropped (beyond the frame's ids, or without pixels). Allocation-free; called once per frame
/// on the capture thread.
fn apply(array: &ArrayArrival, mask: &MaskArrival, frame: &mut DepthFrame) -> u64 {
    arrivals::clear_detections(frame);
    // The frame's id of each mask value, and the pixels of each id.
    let mut id_of = [NO_DETECTION; MAX_MASK_VALUE + 1];
    let mut dropped = 0;
    for (id, d) in (1..NO_DETECTION).zip(&array.detections) {
        id_of[usize::from(d.value)] = id;
    }
    dropped += array
        .detections
        .len()
        .saturating_sub(usize::from(NO_DETECTION - 1)) as u64;
    let mut pixels = [0u32; MAX_MASK_VALUE + 1];
    for (m, &v) in frame.detection_mask_mut().iter_mut().zip(&mask.pixels) {
        *m = id_of[usize::from(v)];
        pixels[usize::from(*m)] += 1;
    }
    for d in &array.detections {
        let id = id_of[usize::from(d.value)];
        if id == NO_DETECTION || pixels[usize::from(id)] == 0 {
            dropped += u64::from(id != NO_DETECTION);
            continue;
        }
        frame.offer_detection(FrameDetection {
            mask_id: id,
            track_hint: d.track_hint,
            category: d.category,
            box_px: d.box_px,
            score: d.score,
        });
    }
    dropped
}

impl<S: DepthSource> DepthSource for Ros2Detections<S> {
    crate::source::forward_to_inner!(inner);

    fn notes(&self, out: &mut Vec<String>) {
        self.inner.notes(out);
        out.push(self.counts().describe(&self.label));
    }

    /// Fill from the inner source, then replace the frame's detections and mask with the
    /// array (and mask) that has arrived for it, if any. Never waits for the network.
    fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
        let status = self.inner.fill(frame)?;
        if status == SourceStatus::EndOfStream {
            return Ok(status);
        }
        let tolerance_s = arrivals::tolerance_s(self.inner.nominal_rate_hz());
        let t = self.clock.ros_seconds(frame.timestamp_s);
        let Some(array) = self.arrays.take(frame.index, t, tolerance_s) else {
            arrivals::clear_detections(frame);
            self.counts.missing += 1;
            return Ok(status);
        };
        self.counts.matched += 1;
        self.counts.unknown_class += array.unknown_class;
        self.counts.dropped += array.bad;
        let mask = self
            .masks
            .take(frame.index, t, tolerance_s)
            .filter(|m| m.stamp == array.stamp);
        match mask {
            Some(mask) => self.counts.dropped += apply(&array, &mask, frame),
            None => {
                arrivals::clear_detections(frame);
                self.counts.masks_missing += u64::from(!array.detections.is_empty());
            }
        }
        Ok(status)
    }
}

/// Subscribe to the detector's topics over Zenoh and give `inner`'s frames their detections.
///
/// # Errors
/// [`Ros2InputError::Middleware`] when Zenoh refuses the configuration (e.g. a malformed
/// locator) or cannot open the session or declare the subscriptions.
#[cfg(feature = "zenoh")]
pub fn open<S: DepthSource>(
    inner: S,
    options: &Ros2InputOptions,
) -> Result<Ros2Detections<S>, Ros2InputError> {
    use crate::ros2::{DETECTION_2D_ARRAY, IMAGE};
    use crate::sink::ros2::Entity;
    use zenoh::Wait;
    let fail = |message: String| Ros2InputError::Middleware {
        spec: options.spec.clone(),
        message,
    };
    let (mut source, inbox) =
        Ros2Detections::new(inner, &format!("ros2:{}", options.topic), options.stamp);
    let session =
        crate::sink::zenoh::open_peer_session(&options.connect, &options.listen).map_err(fail)?;
    let zid = session.zid().to_string();
    let names = &options.names;
    let node = session
        .liveliness()
        .declare_token(names.node_token(&zid, 0))
        .wait()
        .map_err(|e| fail(format!("declaring the node's liveliness token: {e}")))?;
    let mut link = Link {
        session,
        subscribers: Vec::new(),
        tokens: vec![node],
    };
    let mask_topic = options.mask_topic();
    /// What a subscription does with a sample's bytes.
    type Take = fn(&Ros2Inbox, &[u8]);
    let topics: [(u32, &str, _, Take); 2] = [
        (
            1,
            options.topic.as_str(),
            &DETECTION_2D_ARRAY,
            Ros2Inbox::array,
        ),
        (2, mask_topic.as_str(), &IMAGE, Ros2Inbox::mask),
    ];
    for (entity_id, topic, ty, take) in topics {
        let inbox = inbox.clone();
        let subscriber = link
            .session
            .declare_subscriber(names.topic_key_expr(topic, ty))
            .callback(move |sample| take(&inbox, &sample.payload().to_bytes()))
            .wait()
            .map_err(|e| fail(format!("subscribing to {topic}: {e}")))?;
        let token = link
            .session
            .liveliness()
            .declare_token(names.entity_token(
                &zid,
                (0, entity_id),
                Entity::Subscription,
                topic,
                ty,
            ))
            .wait()
            .map_err(|e| fail(format!("declaring the liveliness token of {topic}: {e}")))?;
        link.subscribers.push(subscriber);
        link.tokens.push(token);
    }
    source._link = Some(Box::new(link));
    Ok(source)
}

/// Without Zenoh there is nothing to subscribe with.
///
/// # Errors
/// Always [`Ros2InputError::NotBuilt`].
#[cfg(not(feature = "zenoh"))]
pub fn open<S: DepthSource>(
    _inner: S,
    options: &Ros2InputOptions,
) -> Result<Ros2Detections<S>, Ros2InputError> {
    Err(Ros2InputError::NotBuilt {
        spec: options.spec.clone(),
    })
}

/// The Zenoh session and its subscriptions; dropping it undeclares them (the graph sees them
/// leave) and closes the session.
#[cfg(feature = "zenoh")]
struct Link {
    session: zenoh::Session,
    subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    tokens: Vec<zenoh::liveliness::LivelinessToken>,
}

#[cfg(feature = "zenoh")]
impl Drop for Link {
    fn drop(&mut self) {
        use zenoh::Wait;
        self.subscribers.clear();
        self.tokens.clear();
        let _ = self.session.close().wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::arrivals::tests::Frames;
    use crate::ros2::msg::{
        Detection2D, Detection2DArray, Hypothesis, Image, Pose, encode_detection2d_array,
        encode_image,
    };

    /// The first frame's time, seconds: a ROS 2 time, as a bag's frames keep.
    const T0_S: f64 = 1_700_000_000.0;

    /// Frame `i`'s stamp: the frames' times, `T0_S` + i / 30.
    fn stamp(i: u64) -> RosTime {
        RosTime::from_seconds(T0_S + i as f64 / 30.0).unwrap()
    }

    /// A detection: its hypotheses, box centre and size, id.
    type Det<'a> = (&'a [(&'a str, f64)], [f64; 2], [f64; 2], &'a str);

    fn array_bytes(stamp: RosTime, dets: &[Det<'_>]) -> Vec<u8> {
        let pose = Pose {
            position: [0.0; 3],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        };
        let detections = dets
            .iter()
            .map(|&(results, center, size, id)| Detection2D {
                stamp,
                frame_id: "cam",
                results: results
                    .iter()
                    .map(|&(class_id, score)| Hypothesis {
                        class_id,
                        score,
                        pose,
                    })
                    .collect(),
                bbox: BoundingBox2D {
                    center,
                    theta: 0.0,
                    size,
                },
                id,
            })
            .collect();
        let mut out = Vec::new();
        encode_detection2d_array(
            &Detection2DArray {
                stamp,
                frame_id: "cam",
                detections,
            },
            &mut out,
        );
        out
    }

    fn mask_bytes(stamp: RosTime, width: u32, step: u32, encoding: &str, data: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        encode_image(
            &Image {
                stamp,
                frame_id: "cam",
                height: data.len() as u32 / step,
                width,
                encoding,
                is_bigendian: false,
                step,
                data,
            },
            &mut out,
        );
        out
    }

    /// Frame 0's array: a mug (track 5) in column 1, a person, and a can whose best
    /// hypothesis is `can` at (0, 3); its mask names all three.
    fn frame_0(inbox_array: impl Fn(&[u8]), inbox_mask: impl Fn(&[u8])) {
        inbox_array(&array_bytes(
            stamp(0),
            &[
                (&[("mug", 0.9)], [1.5, 1.0], [1.0, 2.0], "5"),
                (&[("person", 0.8)], [0.5, 1.5], [1.0, 1.0], ""),
                (
                    &[("bowl", 0.2), ("Can", 0.7)],
                    [3.0, 0.5],
                    [2.0, 1.0],
                    "can_2",
                ),
            ],
        ));
        inbox_mask(&mask_bytes(
            stamp(0),
            4,
            4,
            "mono8",
            &[0, 1, 0, 3, 2, 1, 0, 0],
        ));
    }

    /// What frame 0 gets.
    fn check_frame_0(frame: &DepthFrame) {
        let n = NO_DETECTION;
        assert_eq!(frame.detection_mask(), &[n, 1, n, 2, n, 1, n, n]);
        let d = &frame.detections;
        assert_eq!(d.len(), 2);
        assert_eq!(
            (d[0].category, d[0].score, d[0].box_px, d[0].track_hint),
            (Category::Mug, 0.9, [1.0, 0.0, 2.0, 2.0], Some(5))
        );
        assert_eq!(
            (d[1].category, d[1].box_px, d[1].track_hint, d[1].mask_id),
            (Category::Can, [2.0, 0.0, 4.0, 1.0], None, 2)
        );
    }

    #[test]
    fn frames_get_the_array_and_mask_of_their_stamp_and_the_rest_is_counted() {
        let (mut source, inbox) = Ros2Detections::new(Frames::at(T0_S), "ros2:/det", Stamp::Stream);
        frame_0(|b| inbox.array(b), |b| inbox.mask(b));
        // Frame 1: an array without its mask. Frame 2: its mask is padded to 6 bytes a row
        // and 8UC1, its one detection has a score out of range and one has no pixels.
        inbox.array(&array_bytes(
            stamp(1),
            &[(&[("bowl", 0.5)], [1.0, 1.0], [2.0, 2.0], "")],
        ));
        inbox.array(&array_bytes(
            stamp(2),
            &[
                (&[("bowl", 1.5)], [1.0, 1.0], [2.0, 2.0], ""),
                (&[("laptop", 0.5)], [1.0, 1.0], [2.0, 2.0], "12"),
                (&[("bottle", 0.5)], [1.0, 1.0], [2.0, 2.0], ""),
            ],
        ));
        inbox.mask(&mask_bytes(
            stamp(2),
            4,
            6,
            "8UC1",
            &[0, 2, 2, 0, 9, 9, 1, 1, 0, 0, 9, 9],
        ));
        // Not a message; a mask of another size; a mask of 16-bit pixels.
        inbox.array(b"\x00\x01\x00\x00garbage");
        inbox.mask(&mask_bytes(stamp(3), 2, 2, "mono8", &[0, 1, 0, 1]));
        inbox.mask(&mask_bytes(stamp(3), 4, 8, "16UC1", &[0; 16]));
        let mut frame = DepthFrame::new(4, 2);
        source.fill(&mut frame).unwrap();
        check_frame_0(&frame);
        source.fill(&mut frame).unwrap();
        assert!(frame.detections.is_empty(), "no mask: no pixels");
        source.fill(&mut frame).unwrap();
        let n = NO_DETECTION;
        assert_eq!(frame.detection_mask(), &[n, 1, 1, n, n, n, n, n]);
        assert_eq!(frame.detections.len(), 1);
        assert_eq!(
            (frame.detections[0].category, frame.detections[0].track_hint),
            (Category::Laptop, Some(12))
        );
        // Frame 3: nothing arrived for it. Then frame 4's array comes after frame 5.
        source.fill(&mut frame).unwrap();
        assert!(frame.detections.is_empty());
        source.fill(&mut frame).unwrap();
        inbox.array(&array_bytes(stamp(4), &[]));
        source.fill(&mut frame).unwrap();
        assert_eq!(
            source.counts(),
            Ros2DetectionCounts {
                matched: 3,
                missing: 3,
                late: 1,
                invalid: 3,
                unknown_class: 1,
                masks_missing: 1,
                dropped: 2,
            }
        );
        let mut notes = Vec::new();
        source.notes(&mut notes);
        assert!(
            notes[0].starts_with("detections from ros2:/det: 3 frames matched"),
            "{notes:?}"
        );
    }

    #[test]
    fn a_turned_box_gives_the_box_around_it_and_bad_ones_none() {
        let b = |theta: f64, size| BoundingBox2D {
            center: [10.0, 20.0],
            theta,
            size,
        };
        assert_eq!(box_px(&b(0.0, [4.0, 2.0])), Some([8.0, 19.0, 12.0, 21.0]));
        let turned = box_px(&b(std::f64::consts::FRAC_PI_2, [4.0, 2.0])).unwrap();
        let want = [9.0, 18.0, 11.0, 22.0];
        assert!(
            turned.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-5),
            "{turned:?}"
        );
        assert_eq!(box_px(&b(0.0, [0.0, 2.0])), None);
        assert_eq!(box_px(&b(0.0, [-1.0, 2.0])), None);
        assert_eq!(box_px(&b(f64::NAN, [1.0, 2.0])), None);
        assert_eq!(box_px(&b(0.0, [1e300, 2.0])), None, "not an f32");
    }

    #[test]
    fn topics_resolve_in_the_namespace_and_specs_are_checked() {
        let names = Ros2Names {
            namespace: "/robot1".to_string(),
            ..Ros2Names::default()
        };
        let o = Ros2InputOptions::parse("detector/detections", &names, Stamp::Anchored).unwrap();
        assert_eq!(o.topic, "/robot1/detector/detections");
        assert_eq!(o.mask_topic(), "/robot1/detector/detections/mask");
        assert_eq!(o.connect, ["tcp/localhost:7447"]);
        assert_eq!(o.names.node_name, NODE_NAME);
        let parse = |spec| Ros2InputOptions::parse(spec, &names, Stamp::Anchored);
        let o = parse("/detections@tcp/192.168.1.5:7447").expect("absolute, with a router");
        assert_eq!(
            (o.topic.as_str(), o.connect[0].as_str()),
            ("/detections", "tcp/192.168.1.5:7447")
        );
        for (spec, why) in [
            ("", "empty token"),
            ("a//b", "empty token"),
            ("1st", "starts with a digit"),
            ("det-ections", "only letters"),
            ("/det@localhost", "not a Zenoh locator"),
        ] {
            let e = parse(spec).unwrap_err().to_string();
            assert!(e.contains(why) && e.contains("ros2:"), "{spec}: {e}");
        }
    }

    /// The Zenoh subscriber end to end: a peer session publishes a detector's array and mask
    /// under `rmw_zenoh`'s key expressions, and the frames get the detections.
    #[cfg(feature = "zenoh")]
    #[test]
    fn loopback_detector_arrays_and_masks_reach_the_frames() {
        use crate::sink::zenoh::tests::{free_port, live_tokens, subscriber_session};
        use std::time::{Duration, Instant};
        use zenoh::Wait;
        let locator = format!("tcp/127.0.0.1:{}", free_port());
        let names = Ros2Names {
            domain_id: 7,
            ..Ros2Names::default()
        };
        let mut options =
            Ros2InputOptions::parse("detector/detections", &names, Stamp::Stream).unwrap();
        options.connect.clear();
        options.listen = vec![locator.clone()];
        let mut source = open(Frames::at(T0_S), &options).unwrap();
        let peer = subscriber_session(&locator);
        let key = |topic: &str, ty| names.topic_key_expr(topic, ty);
        assert_eq!(
            key(&options.topic, &crate::ros2::DETECTION_2D_ARRAY),
            "7/detector/detections/vision_msgs::msg::dds_::Detection2DArray_/\
             RIHS01_214274120007f4a683866481336b70310268cfa107aebe9d594a6acf75bda968"
        );
        let arrays = peer
            .declare_publisher(key(&options.topic, &crate::ros2::DETECTION_2D_ARRAY))
            .wait()
            .unwrap();
        let masks = peer
            .declare_publisher(key(&options.mask_topic(), &crate::ros2::IMAGE))
            .wait()
            .unwrap();
        // Puts before the subscriptions have reached the peer go nowhere: wait for them.
        let deadline = Instant::now() + Duration::from_secs(10);
        let matched =
            |p: &zenoh::pubsub::Publisher<'_>| p.matching_status().wait().unwrap().matching();
        while !(matched(&arrays) && matched(&masks)) {
            assert!(Instant::now() < deadline, "no subscriber within 10 s");
            std::thread::sleep(Duration::from_millis(20));
        }
        frame_0(
            |b| arrays.put(b).wait().unwrap(),
            |b| masks.put(b).wait().unwrap(),
        );
        arrays.put(&b"not CDR"[..]).wait().unwrap();
        while source.arrays.in_flight() < 1
            || source.masks.in_flight() < 1
            || source.counts().invalid < 1
        {
            assert!(Instant::now() < deadline, "the messages did not arrive");
            std::thread::sleep(Duration::from_millis(5));
        }
        let mut frame = DepthFrame::new(4, 2);
        source.fill(&mut frame).unwrap();
        check_frame_0(&frame);
        source.fill(&mut frame).unwrap();
        assert!(frame.detections.is_empty());
        let c = source.counts();
        assert_eq!(
            (c.matched, c.missing, c.invalid, c.unknown_class, c.dropped),
            (1, 1, 1, 1, 0),
            "{c:?}"
        );
        // The graph sees the node and its two subscriptions.
        let tokens = live_tokens(&peer, "@ros2_lv/7/**");
        assert_eq!(tokens.len(), 3, "{tokens:?}");
        for want in [
            "/1/MS/%/%/icaps_detections/%detector%detections/vision_msgs::msg::dds_::\
             Detection2DArray_/RIHS01_2142",
            "/2/MS/%/%/icaps_detections/%detector%detections%mask/sensor_msgs::msg::dds_::Image_/",
        ] {
            assert!(
                tokens.iter().any(|t| t.contains(want)),
                "{want}: {tokens:?}"
            );
        }
        drop(source);
        peer.close().wait().unwrap();
    }
}
