//! ROS 2 over Zenoh (feature `zenoh`): each track's pose published as a
//! `geometry_msgs/msg/PoseStamped` on `/icaps/<category>_<track>/pose`, in the layout of the
//! ROS 2 Zenoh middleware (`rmw_zenoh_cpp`, see [`super::ros2`]), so that a ROS 2 system
//! running `RMW_IMPLEMENTATION=rmw_zenoh_cpp` and its router (`ros2 run rmw_zenoh_cpp
//! rmw_zenohd`) lists the topics (`ros2 topic list`) and echoes them, with no ROS install here.
//!
//! **Threads.** A Zenoh session runs its own async runtime (tokio worker threads that zenoh
//! spawns and owns) and allocates on every put. The tracker thread does neither: its
//! [`PoseSink::publish`] copies each object's pose into a fixed-size batch and `try_send`s it
//! into a bounded crossbeam channel (allocation-free, never blocks; a full channel drops the
//! batch and counts it). A publisher thread (`icaps-zenoh`) owns the session: it declares a
//! Zenoh publisher and a liveliness token per track on first sight, encodes the CDR into a
//! reused buffer and puts it with `rmw_zenoh`'s attachment. Puts use Zenoh's default
//! congestion control for puts (drop, never block).
//!
//! **Session.** Peer mode, like an `rmw_zenoh` node: connect to the router (by default
//! `tcp/localhost:7447`; if it is not up, the session starts anyway and Zenoh keeps retrying),
//! listen on `tcp/localhost:0` for peer-to-peer links, multicast scouting off (`rmw_zenoh`'s
//! defaults, `docs/design.md`).
//!
//! **Stamps.** `header.stamp` is the frame's capture time on the wall clock: by default the
//! first report is anchored at the UNIX time it is published and later ones keep the stream's
//! spacing ([`Stamp::Anchored`]); a replay can keep its recorded times instead
//! ([`Stamp::Stream`]).

pub use super::ros2::Stamp;
use super::ros2::{
    self, Attachment, Entity, FrameEncoder, Ros2Names, RosObject, StampClock, unix_now_s,
};
use super::{MAX_TRACKS, PoseReport, PoseSink, SinkError};
use crate::Category;
use crate::ros2::MsgType;
use crate::ros2::msg::RosTime;
use crossbeam::channel::{Receiver, Sender, TrySendError};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::JoinHandle;
use zenoh::Wait;

/// Where the Zenoh sink connects and what it calls things.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ZenohOptions {
    /// Zenoh locators to connect to (the router), e.g. `tcp/localhost:7447`.
    pub connect: Vec<String>,
    /// Zenoh locators to listen on, e.g. `tcp/localhost:0` (a free port).
    pub listen: Vec<String>,
    /// ROS 2 domain, namespace, node name and frame id.
    pub names: Ros2Names,
    /// Stamp policy.
    pub stamp: Stamp,
    /// Batches (frames) the channel to the publisher thread holds before it drops.
    pub queue_frames: usize,
    /// Most tracks with a declared topic; the track seen least recently is undeclared to
    /// make room (its topic disappears from the graph).
    pub max_topics: usize,
}

impl Default for ZenohOptions {
    /// `rmw_zenoh`'s session defaults, default names, anchored stamps, 8 queued frames, 64
    /// topics.
    fn default() -> Self {
        ZenohOptions {
            connect: vec![super::spec::DEFAULT_ZENOH_ENDPOINT.to_string()],
            listen: vec!["tcp/localhost:0".to_string()],
            names: Ros2Names::default(),
            stamp: Stamp::Anchored,
            queue_frames: 8,
            max_topics: 64,
        }
    }
}

/// Longest frame id, bytes.
pub const FRAME_ID_CAPACITY: usize = 64;

/// One frame's poses.
#[derive(Debug, Clone)]
struct Batch {
    timestamp_s: f64,
    frame_index: u64,
    objects: heapless::Vec<RosObject, MAX_TRACKS>,
}

/// Counters shared with the publisher thread.
#[derive(Debug, Default)]
struct Counters {
    samples: AtomicU64,
    dropped_frames: AtomicU64,
    errors: AtomicU64,
}

/// What the Zenoh sink has done so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ZenohStats {
    /// Samples (one per object per frame) put.
    pub samples: u64,
    /// Frames dropped because the publisher thread was behind.
    pub dropped_frames: u64,
    /// Puts or declarations that failed (counted, the run goes on).
    pub errors: u64,
}

/// Publishes poses as ROS 2 `PoseStamped` topics over Zenoh.
pub struct ZenohSink {
    endpoint: String,
    zid: String,
    tx: Option<Sender<Batch>>,
    thread: Option<JoinHandle<Result<(), String>>>,
    counters: Arc<Counters>,
}

fn middleware(endpoint: &str, what: &str, e: impl std::fmt::Display) -> SinkError {
    SinkError::Middleware {
        endpoint: endpoint.to_string(),
        message: format!("{what}: {e}"),
    }
}

/// A JSON array of strings, for the Zenoh config.
fn json_list(items: &[String]) -> String {
    serde_json::Value::from(items.to_vec()).to_string()
}

/// Open a Zenoh session as an `rmw_zenoh` node does: peer mode, connecting to `connect` (the
/// router), listening on `listen`, multicast scouting off.
///
/// # Errors
/// What Zenoh refused (a malformed locator, an address it cannot listen on), as text.
pub fn open_peer_session(connect: &[String], listen: &[String]) -> Result<zenoh::Session, String> {
    let mut config = zenoh::Config::default();
    let settings = [
        ("mode", "\"peer\"".to_string()),
        ("connect/endpoints", json_list(connect)),
        ("listen/endpoints", json_list(listen)),
        ("scouting/multicast/enabled", "false".to_string()),
    ];
    for (key, value) in &settings {
        config
            .insert_json5(key, value)
            .map_err(|e| format!("config {key} = {value}: {e}"))?;
    }
    zenoh::open(config)
        .wait()
        .map_err(|e| format!("opening the Zenoh session: {e}"))
}

impl ZenohSink {
    /// Open a Zenoh session with `options`, announce the node, start the publisher thread.
    ///
    /// # Errors
    /// [`SinkError::Spec`] for ROS 2 names that break the rules or a zero queue or topic
    /// count; [`SinkError::Middleware`] when Zenoh rejects the configuration (e.g. a malformed
    /// locator), cannot listen, or the thread cannot start.
    pub fn open(options: ZenohOptions) -> Result<Self, SinkError> {
        let endpoint = options.connect.join(",");
        let spec = || format!("zenoh:{endpoint}");
        options.names.validate().map_err(|e| SinkError::Spec {
            spec: spec(),
            why: e.to_string(),
        })?;
        if options.queue_frames == 0 || options.max_topics == 0 {
            return Err(SinkError::Spec {
                spec: spec(),
                why: "queue_frames and max_topics must be at least 1".to_string(),
            });
        }
        if options.names.frame_id.len() > FRAME_ID_CAPACITY {
            return Err(SinkError::Spec {
                spec: spec(),
                why: format!("the frame id is over {FRAME_ID_CAPACITY} bytes"),
            });
        }
        let session = open_peer_session(&options.connect, &options.listen).map_err(|message| {
            SinkError::Middleware {
                endpoint: endpoint.clone(),
                message,
            }
        })?;
        let zid = session.zid().to_string();
        let node_token = session
            .liveliness()
            .declare_token(options.names.node_token(&zid, 0))
            .wait()
            .map_err(|e| middleware(&endpoint, "declaring the node's liveliness token", e))?;
        let (tx, rx) = crossbeam::channel::bounded(options.queue_frames);
        let counters = Arc::new(Counters::default());
        let names = &options.names;
        let declare = |entity_id, topic: &str, ty: &MsgType| {
            Publication::declare(&session, &zid, names, entity_id, topic, ty)
                .map_err(|e| middleware(&endpoint, &format!("declaring {topic}"), e))
        };
        let detections = declare(
            1,
            &names.detections_topic(),
            &crate::ros2::DETECTION_3D_ARRAY,
        )?;
        let tf = declare(2, &names.tf_topic(), &crate::ros2::TF_MESSAGE)?;
        let worker = Worker {
            encoder: FrameEncoder::new(&options.names.frame_id),
            clock: StampClock::new(options.stamp),
            session,
            zid: zid.clone(),
            options,
            counters: counters.clone(),
            detections,
            tf,
            tracks: Vec::new(),
            next_entity_id: 3,
        };
        let thread = std::thread::Builder::new()
            .name("icaps-zenoh".to_string())
            .spawn(move || worker.run(rx, node_token))
            .map_err(|e| middleware(&endpoint, "starting the publisher thread", e))?;
        Ok(ZenohSink {
            endpoint,
            zid,
            tx: Some(tx),
            thread: Some(thread),
            counters,
        })
    }

    /// The Zenoh session id (hex), as it appears in the liveliness tokens.
    pub fn zid(&self) -> &str {
        &self.zid
    }

    /// Samples put, frames dropped and errors so far.
    pub fn stats(&self) -> ZenohStats {
        ZenohStats {
            samples: self.counters.samples.load(Ordering::Relaxed),
            dropped_frames: self.counters.dropped_frames.load(Ordering::Relaxed),
            errors: self.counters.errors.load(Ordering::Relaxed),
        }
    }

    /// Stop the publisher thread (it undeclares the topics and closes the session) and
    /// return its result.
    fn stop(&mut self) -> Result<(), SinkError> {
        self.tx = None;
        match self.thread.take().map(JoinHandle::join) {
            None | Some(Ok(Ok(()))) => Ok(()),
            Some(Ok(Err(message))) => Err(SinkError::Middleware {
                endpoint: self.endpoint.clone(),
                message,
            }),
            Some(Err(_)) => Err(SinkError::Middleware {
                endpoint: self.endpoint.clone(),
                message: "the publisher thread panicked".to_string(),
            }),
        }
    }
}

impl PoseSink for ZenohSink {
    /// Allocation-free and never blocks; called once per frame on the tracker thread.
    fn publish(&mut self, out: &PoseReport) -> Result<(), SinkError> {
        let mut batch = Batch {
            timestamp_s: out.timestamp_s,
            frame_index: out.frame_index,
            objects: heapless::Vec::new(),
        };
        for o in &out.objects {
            // Same capacity as the report's: cannot overflow.
            let _ = batch.objects.push(RosObject::of(o));
        }
        let Some(tx) = &self.tx else {
            return Err(SinkError::Middleware {
                endpoint: self.endpoint.clone(),
                message: "published after finish".to_string(),
            });
        };
        match tx.try_send(batch) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => {
                self.counters.dropped_frames.fetch_add(1, Ordering::Relaxed);
                Ok(())
            }
            // The thread ended early: its error is the one to report.
            Err(TrySendError::Disconnected(_)) => {
                self.stop()?;
                Err(SinkError::Middleware {
                    endpoint: self.endpoint.clone(),
                    message: "the publisher thread stopped".to_string(),
                })
            }
        }
    }

    /// Waits for the queued frames to go out, undeclares the topics, closes the session.
    fn finish(&mut self) -> Result<(), SinkError> {
        self.stop()
    }

    fn notes(&self, out: &mut Vec<String>) {
        let s = self.stats();
        out.push(format!(
            "zenoh {}: {} samples put, {} frames dropped (publisher behind), {} failed puts",
            self.endpoint, s.samples, s.dropped_frames, s.errors
        ));
    }
}

impl Drop for ZenohSink {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

/// A declared publisher with its liveliness token, GID and sequence number.
struct Publication {
    publisher: zenoh::pubsub::Publisher<'static>,
    _token: zenoh::liveliness::LivelinessToken,
    gid: [u8; ros2::GID_LEN],
    sequence_number: i64,
}

impl Publication {
    /// Declare the publisher `entity_id` of node 0 on `topic` with its liveliness token.
    fn declare(
        session: &zenoh::Session,
        zid: &str,
        names: &Ros2Names,
        entity_id: u32,
        topic: &str,
        ty: &MsgType,
    ) -> zenoh::Result<Publication> {
        let token_key = names.entity_token(zid, (0, entity_id), Entity::Publisher, topic, ty);
        let publisher = session
            .declare_publisher(names.topic_key_expr(topic, ty))
            .wait()?;
        let token = session
            .liveliness()
            .declare_token(token_key.clone())
            .wait()?;
        Ok(Publication {
            publisher,
            _token: token,
            gid: ros2::publisher_gid(&token_key),
            sequence_number: 0,
        })
    }

    /// Put one sample with `rmw_zenoh`'s attachment.
    fn put(&mut self, bytes: &[u8]) -> zenoh::Result<()> {
        self.sequence_number += 1;
        let attachment = Attachment {
            sequence_number: self.sequence_number,
            source_timestamp_ns: (unix_now_s() * 1e9) as i64,
            gid: self.gid,
        };
        self.publisher
            .put(bytes)
            .attachment(attachment.encode())
            .wait()
    }
}

/// One track's topic on the publisher thread.
struct Track {
    category: Category,
    track_id: u32,
    publication: Publication,
    last_frame: u64,
}

/// The publisher thread's state.
struct Worker {
    session: zenoh::Session,
    zid: String,
    options: ZenohOptions,
    counters: Arc<Counters>,
    encoder: FrameEncoder,
    detections: Publication,
    tf: Publication,
    tracks: Vec<Track>,
    next_entity_id: u32,
    clock: StampClock,
}

impl Worker {
    fn run(
        mut self,
        rx: Receiver<Batch>,
        node_token: zenoh::liveliness::LivelinessToken,
    ) -> Result<(), String> {
        for batch in rx.iter() {
            let stamp_s = self.clock.ros_seconds(batch.timestamp_s);
            let stamp = RosTime::from_seconds(stamp_s).unwrap_or_default();
            for o in &batch.objects {
                self.count(|w| w.put(o, stamp, batch.frame_index));
            }
            self.count(|w| {
                let bytes = w.encoder.detections(stamp, &batch.objects);
                w.detections.put(bytes)
            });
            self.count(|w| {
                let bytes = w.encoder.tf(stamp, &batch.objects);
                w.tf.put(bytes)
            });
        }
        // Undeclare publishers and tokens before closing, so the graph sees them leave.
        self.tracks.clear();
        drop(node_token);
        self.session
            .close()
            .wait()
            .map_err(|e| format!("closing the Zenoh session: {e}"))
    }

    /// Run one put and count it as a sample or an error.
    fn count(&mut self, put: impl FnOnce(&mut Worker) -> zenoh::Result<()>) {
        let counter = match put(self) {
            Ok(()) => &self.counters.samples,
            Err(_) => &self.counters.errors,
        };
        counter.fetch_add(1, Ordering::Relaxed);
    }

    /// Publish one object's pose, declaring its topic on first sight.
    fn put(&mut self, o: &RosObject, stamp: RosTime, frame: u64) -> zenoh::Result<()> {
        let i = match self
            .tracks
            .iter()
            .position(|t| t.track_id == o.track_id && t.category == o.category)
        {
            Some(i) => i,
            None => self.declare(o.category, o.track_id)?,
        };
        let track = &mut self.tracks[i];
        track.last_frame = frame;
        let bytes = self.encoder.pose(stamp, o);
        track.publication.put(bytes)
    }

    /// Declare the publisher and liveliness token of a new track (evicting the least
    /// recently seen one at `max_topics`); its index in `tracks`.
    fn declare(&mut self, category: Category, track_id: u32) -> zenoh::Result<usize> {
        if self.tracks.len() >= self.options.max_topics
            && let Some(oldest) = (0..self.tracks.len()).min_by_key(|&i| self.tracks[i].last_frame)
        {
            self.tracks.swap_remove(oldest);
        }
        let names = &self.options.names;
        let topic = names.topic(category, track_id);
        let entity_id = self.next_entity_id;
        self.next_entity_id += 1;
        let publication = Publication::declare(
            &self.session,
            &self.zid,
            names,
            entity_id,
            &topic,
            &crate::ros2::POSE_STAMPED,
        )?;
        self.tracks.push(Track {
            category,
            track_id,
            publication,
            last_frame: 0,
        });
        Ok(self.tracks.len() - 1)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::report::tests::report;
    use std::time::{Duration, Instant};

    /// A TCP port that was free a moment ago.
    pub(crate) fn free_port() -> u16 {
        std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    }

    /// The liveliness tokens alive under `key` as `session` sees them, sorted.
    pub(crate) fn live_tokens(session: &zenoh::Session, key: &str) -> Vec<String> {
        let replies = session
            .liveliness()
            .get(key)
            .timeout(Duration::from_secs(5))
            .wait()
            .unwrap();
        let mut tokens = Vec::new();
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                tokens.push(sample.key_expr().as_str().to_string());
            }
        }
        tokens.sort();
        tokens
    }

    /// A peer session connected to `locator`, multicast scouting off, not listening.
    pub(crate) fn subscriber_session(locator: &str) -> zenoh::Session {
        open_peer_session(&[locator.to_string()], &[]).unwrap()
    }

    #[test]
    fn loopback_subscriber_decodes_pose_stamped() {
        let locator = format!("tcp/127.0.0.1:{}", free_port());
        let names = Ros2Names {
            frame_id: "camera_color_optical_frame".to_string(),
            ..Ros2Names::default()
        };
        let mut sink = ZenohSink::open(ZenohOptions {
            connect: Vec::new(),
            listen: vec![locator.clone()],
            names: names.clone(),
            stamp: Stamp::Stream,
            ..ZenohOptions::default()
        })
        .unwrap();
        let sub_session = subscriber_session(&locator);
        let sub = sub_session
            .declare_subscriber("0/icaps/*/pose/**")
            .wait()
            .unwrap();
        let frame_subs = ["0/icaps/detections/**", "0/tf/**"]
            .map(|k| sub_session.declare_subscriber(k).wait().unwrap());
        // Until the subscription has reached the sink's session, puts go nowhere: publish
        // until the first sample arrives.
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut frame = 0;
        let first = loop {
            sink.publish(&report(frame, &[2])).unwrap();
            frame += 1;
            if let Some(s) = sub.recv_timeout(Duration::from_millis(100)).unwrap() {
                break s;
            }
            assert!(Instant::now() < deadline, "no sample within 10 s");
        };
        let topic = "/icaps/can_2/pose";
        assert_eq!(
            first.key_expr().as_str(),
            names.topic_key_expr(topic, &crate::ros2::POSE_STAMPED)
        );
        let first_seq = Attachment::decode(&first.attachment().unwrap().to_bytes())
            .unwrap()
            .sequence_number;
        // A known report, then its samples: track 2 then track 5, each on its own topic.
        while sub.try_recv().unwrap().is_some() {}
        let known = report(1000, &[2, 5]);
        sink.publish(&known).unwrap();
        let mut got = Vec::new();
        while got.len() < 2 {
            let s = sub.recv_timeout(Duration::from_secs(5)).unwrap().unwrap();
            let payload = s.payload().to_bytes().into_owned();
            let msg = crate::ros2::msg::decode_pose_stamped(&payload).unwrap();
            if (msg.stamp.as_seconds() - known.timestamp_s).abs() > 1e-6 {
                continue; // a late sample of the warm-up frames
            }
            let att = Attachment::decode(&s.attachment().unwrap().to_bytes()).unwrap();
            got.push((s.key_expr().as_str().to_string(), payload.clone(), att));
        }
        for ((key, payload, att), o) in got.iter().zip(&known.objects) {
            let topic = names.topic(o.category, o.track_id);
            assert_eq!(
                key,
                &names.topic_key_expr(&topic, &crate::ros2::POSE_STAMPED)
            );
            let msg = crate::ros2::msg::decode_pose_stamped(payload).unwrap();
            assert_eq!(msg.frame_id, "camera_color_optical_frame");
            let t = o.camera_from_object.translation_m;
            let q = o.camera_from_object.rotation.quaternion();
            assert_eq!(msg.position, [t.x, t.y, t.z].map(f64::from));
            assert_eq!(msg.orientation_xyzw, [q.i, q.j, q.k, q.w].map(f64::from));
            let entity = if o.track_id == 2 { 3 } else { 4 };
            let token = names.entity_token(
                sink.zid(),
                (0, entity),
                Entity::Publisher,
                &topic,
                &crate::ros2::POSE_STAMPED,
            );
            assert_eq!(att.gid, ros2::publisher_gid(&token));
        }
        // The known frame's Detection3DArray and TFMessage, as the encoder lays them out.
        let objects: Vec<RosObject> = known.objects.iter().map(RosObject::of).collect();
        let stamp = RosTime::from_seconds(known.timestamp_s).unwrap();
        let mut encoder = FrameEncoder::new(&names.frame_id);
        let want = [
            (
                names.topic_key_expr(&names.detections_topic(), &crate::ros2::DETECTION_3D_ARRAY),
                encoder.detections(stamp, &objects).to_vec(),
            ),
            (
                names.topic_key_expr(&names.tf_topic(), &crate::ros2::TF_MESSAGE),
                encoder.tf(stamp, &objects).to_vec(),
            ),
        ];
        for (frame_sub, (key, bytes)) in frame_subs.iter().zip(&want) {
            let found = (0..200).any(|_| {
                frame_sub
                    .recv_timeout(Duration::from_millis(50))
                    .ok()
                    .flatten()
                    .is_some_and(|s| {
                        s.key_expr().as_str() == key && s.payload().to_bytes()[..] == bytes[..]
                    })
            });
            assert!(found, "no sample on {key} with the known frame's bytes");
        }
        // Track 2's sequence continues from the warm-up; track 5 starts at 1.
        assert!(got[0].2.sequence_number > first_seq);
        assert_eq!(got[1].2.sequence_number, 1);
        // The graph: the node and both publishers are alive.
        let tokens = live_tokens(&sub_session, "@ros2_lv/0/**");
        let pose = &crate::ros2::POSE_STAMPED;
        let mut want = vec![
            names.node_token(sink.zid(), 0),
            names.entity_token(
                sink.zid(),
                (0, 1),
                Entity::Publisher,
                "/icaps/detections",
                &crate::ros2::DETECTION_3D_ARRAY,
            ),
            names.entity_token(
                sink.zid(),
                (0, 2),
                Entity::Publisher,
                "/tf",
                &crate::ros2::TF_MESSAGE,
            ),
            names.entity_token(
                sink.zid(),
                (0, 3),
                Entity::Publisher,
                "/icaps/can_2/pose",
                pose,
            ),
            names.entity_token(
                sink.zid(),
                (0, 4),
                Entity::Publisher,
                "/icaps/can_5/pose",
                pose,
            ),
        ];
        want.sort();
        assert_eq!(tokens, want);
        sink.finish().unwrap();
        let stats = sink.stats();
        assert_eq!(stats.errors, 0);
        // Each frame put is its poses, its detections and its TF: the known frame's 4 and at
        // least the first warm-up frame's 3.
        assert!(stats.samples >= 7, "{stats:?}");
        sub_session.close().wait().unwrap();
    }

    #[test]
    fn bad_options_fail_at_open() {
        let names = Ros2Names {
            namespace: "robot".to_string(),
            ..Ros2Names::default()
        };
        let err = ZenohSink::open(ZenohOptions {
            names,
            ..ZenohOptions::default()
        })
        .err()
        .unwrap();
        assert!(matches!(err, SinkError::Spec { .. }), "{err}");
        let err = ZenohSink::open(ZenohOptions {
            connect: vec!["nonsense".to_string()],
            listen: Vec::new(),
            ..ZenohOptions::default()
        })
        .err()
        .unwrap();
        assert!(err.to_string().starts_with("nonsense: "), "{err}");
    }
}
