//! Poses as JSON over UDP, for anything that can read a socket (a robot controller, a ROS 1 or
//! ROS 2 node through `scripts/udp_to_ros2.py`, a plotting script).
//!
//! **One datagram per report** (per processed frame), not per object: a frame's objects arrive
//! together with one timestamp, an empty `objects` list says "nothing tracked" (so a receiver
//! can time a track out), and a lost datagram loses a whole frame rather than a subset of its
//! objects. The datagram is one [`PoseDatagram`] JSON object, e.g.
//!
//! ```json
//! {"frame_index":12,"name":"scene_2/0012","timestamp_s":0.4,"objects":[{"track_id":1,
//!  "category":"mug","state":"tracking","confidence":0.9,"translation_m":[0.1,-0.05,0.7],
//!  "rotation_xyzw":[0.0,0.0,0.0,1.0],"size_m":0.2,"extents_m":[0.08,0.16,0.08],
//!  "skipped_refinement":false}]}
//! ```
//!
//! with the pose `camera_from_object` in the camera's optical frame (OpenCV: x right, y down,
//! z forward), metres, the quaternion in x y z w order, `size_m` the box diagonal and
//! `extents_m` the box sides along the object axes. The shape latent and stage timings stay
//! out (see the JSON-lines sink for them).
//!
//! **Sending never stops the tracker.** The socket is non-blocking and connected to the
//! target: a full send buffer (`WouldBlock`) drops the datagram, and an error the kernel
//! reports for an earlier datagram (`ConnectionRefused` after the ICMP "port unreachable" that
//! comes back while no one listens, an unreachable network) is counted in [`UdpStats`] and the
//! next frame is sent as usual. Only opening the socket and a report larger than the bound
//! are errors.

use super::{MAX_TRACKS, PoseReport, PoseSink, SinkError, TrackState};
use crate::Category;
use crate::frame::NAME_CAPACITY;
use serde::{Deserialize, Serialize};
use std::io::{self, Write};
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};

/// Default bound on a datagram, bytes: room for a full report (all 16 object slots filled,
/// longest names; about 5.3 kB) with margin, well under UDP's 65,507-byte limit. A datagram
/// over the path MTU (1,472 bytes of payload on Ethernet) is fragmented by IP; set the bound
/// to 1,472 with [`UdpSink::with_max_datagram`] to have oversize reports fail instead.
pub const DEFAULT_MAX_DATAGRAM: usize = 16_384;

/// Largest payload of one IPv4 UDP datagram.
pub const UDP_MAX_PAYLOAD: usize = 65_507;

/// One object in a [`PoseDatagram`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectDatagram {
    pub track_id: u32,
    pub category: Category,
    /// The track's state (`waiting`, `tracking`, `lost`).
    pub state: TrackState,
    /// In `[0, 1]`.
    pub confidence: f32,
    /// `camera_from_object` translation, metres, camera optical frame.
    pub translation_m: [f32; 3],
    /// `camera_from_object` rotation, unit quaternion x y z w.
    pub rotation_xyzw: [f32; 4],
    /// Box diagonal, metres.
    pub size_m: f32,
    /// Box sides along the object axes, metres.
    pub extents_m: [f32; 3],
    pub skipped_refinement: bool,
}

/// The JSON object of one datagram: one frame's report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseDatagram {
    /// The frame's source sequence number.
    pub frame_index: u64,
    /// The frame's name (for a replay, `scene/frame`).
    pub name: heapless::String<NAME_CAPACITY>,
    /// Capture time, seconds from the start of the stream.
    pub timestamp_s: f64,
    pub objects: heapless::Vec<ObjectDatagram, MAX_TRACKS>,
}

impl PoseDatagram {
    /// The datagram of `report`. Allocation-free (fixed-capacity fields).
    pub fn from_report(report: &PoseReport) -> Self {
        let mut objects = heapless::Vec::new();
        for o in &report.objects {
            let t = o.camera_from_object.translation_m;
            let q = o.camera_from_object.rotation.quaternion();
            // Same capacity as the report's: cannot overflow.
            let _ = objects.push(ObjectDatagram {
                track_id: o.track_id,
                category: o.category,
                state: o.state,
                confidence: o.confidence,
                translation_m: [t.x, t.y, t.z],
                rotation_xyzw: [q.i, q.j, q.k, q.w],
                size_m: o.camera_from_object.size_m,
                extents_m: o.extents_m,
                skipped_refinement: o.skipped_refinement,
            });
        }
        PoseDatagram {
            frame_index: report.frame_index,
            name: report.name.clone(),
            timestamp_s: report.timestamp_s,
            objects,
        }
    }
}

/// What happened to the datagrams so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UdpStats {
    /// Datagrams the kernel accepted.
    pub sent: u64,
    /// Datagrams dropped because the socket's send buffer was full.
    pub dropped: u64,
    /// Sends that failed with another error (mostly `ConnectionRefused`: no one listening).
    pub send_errors: u64,
    /// The last send error's kind.
    pub last_error: Option<io::ErrorKind>,
}

/// Sends each [`PoseReport`] as one [`PoseDatagram`] JSON datagram to a fixed target.
pub struct UdpSink {
    socket: UdpSocket,
    /// `host:port` as given, for error messages.
    endpoint: String,
    target: SocketAddr,
    /// The datagram being built; capacity `max_datagram`, never grown.
    buf: Vec<u8>,
    max_datagram: usize,
    stats: UdpStats,
}

impl UdpSink {
    /// A sink sending to `endpoint` (`host:port`, resolved once, the first address), from an
    /// ephemeral port of the same address family.
    ///
    /// # Errors
    /// [`SinkError::Network`] when the name does not resolve or the socket cannot be bound or
    /// connected.
    pub fn connect(endpoint: &str) -> Result<Self, SinkError> {
        let net = |source| SinkError::Network {
            endpoint: endpoint.to_string(),
            source,
        };
        let target = endpoint
            .to_socket_addrs()
            .map_err(net)?
            .next()
            .ok_or_else(|| {
                net(io::Error::new(
                    io::ErrorKind::NotFound,
                    "the name resolves to no address",
                ))
            })?;
        let local: SocketAddr = if target.is_ipv4() {
            (std::net::Ipv4Addr::UNSPECIFIED, 0).into()
        } else {
            (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
        };
        let socket = UdpSocket::bind(local).map_err(net)?;
        socket.connect(target).map_err(net)?;
        socket.set_nonblocking(true).map_err(net)?;
        Ok(UdpSink {
            socket,
            endpoint: endpoint.to_string(),
            target,
            buf: Vec::with_capacity(DEFAULT_MAX_DATAGRAM),
            max_datagram: DEFAULT_MAX_DATAGRAM,
            stats: UdpStats::default(),
        })
    }

    /// Bound datagrams to `bytes` (clamped to `[256, 65_507]`); a larger report fails with
    /// [`SinkError::Oversize`].
    pub fn with_max_datagram(mut self, bytes: usize) -> Self {
        self.max_datagram = bytes.clamp(256, UDP_MAX_PAYLOAD);
        self.buf = Vec::with_capacity(self.max_datagram);
        self
    }

    /// The resolved target address.
    pub fn target(&self) -> SocketAddr {
        self.target
    }

    /// The local address datagrams leave from.
    ///
    /// # Errors
    /// The socket's error, if the OS cannot tell.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Counts of sent, dropped and failed datagrams.
    pub fn stats(&self) -> UdpStats {
        self.stats
    }
}

/// An `io::Write` into a vector that refuses to grow past its bound (so a report never
/// reallocates the buffer, and an oversize one is detected while writing).
struct Bounded<'a> {
    buf: &'a mut Vec<u8>,
    max: usize,
}

impl Write for Bounded<'_> {
    fn write(&mut self, data: &[u8]) -> io::Result<usize> {
        if self.buf.len() + data.len() > self.max {
            return Err(io::ErrorKind::FileTooLarge.into());
        }
        self.buf.extend_from_slice(data);
        Ok(data.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl PoseSink for UdpSink {
    /// Allocation-free; called once per frame on the tracker thread. Never blocks.
    fn publish(&mut self, out: &PoseReport) -> Result<(), SinkError> {
        self.buf.clear();
        let datagram = PoseDatagram::from_report(out);
        let writer = Bounded {
            buf: &mut self.buf,
            max: self.max_datagram,
        };
        // Our types serialise without error; the only failure is the bound.
        if serde_json::to_writer(writer, &datagram).is_err() {
            return Err(SinkError::Oversize {
                endpoint: self.endpoint.clone(),
                frame: out.frame_index,
                max_bytes: self.max_datagram,
            });
        }
        match self.socket.send(&self.buf) {
            Ok(_) => self.stats.sent += 1,
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => self.stats.dropped += 1,
            Err(e) => {
                self.stats.send_errors += 1;
                self.stats.last_error = Some(e.kind());
            }
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<(), SinkError> {
        Ok(())
    }

    fn notes(&self, out: &mut Vec<String>) {
        let s = self.stats;
        let mut line = format!(
            "udp {}: {} datagrams sent, {} dropped (send buffer full), {} failed",
            self.endpoint, s.sent, s.dropped, s.send_errors
        );
        if let Some(kind) = s.last_error {
            line.push_str(&format!(" (last: {kind})"));
        }
        out.push(line);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::tests::report;
    use std::time::Duration;

    fn receiver() -> UdpSocket {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        rx
    }

    #[test]
    fn loopback_datagrams_parse_back() {
        let rx = receiver();
        let mut sink = UdpSink::connect(&rx.local_addr().unwrap().to_string()).unwrap();
        let reports = [report(0, &[1, 2]), report(1, &[]), report(2, &[4])];
        for r in &reports {
            sink.publish(r).unwrap();
        }
        sink.finish().unwrap();
        let mut buf = [0u8; UDP_MAX_PAYLOAD];
        for r in &reports {
            let (n, from) = rx.recv_from(&mut buf).unwrap();
            assert_eq!(from.port(), sink.local_addr().unwrap().port());
            let d: PoseDatagram = serde_json::from_slice(&buf[..n]).unwrap();
            assert_eq!(d, PoseDatagram::from_report(r));
            assert_eq!(d.frame_index, r.frame_index);
            assert_eq!(d.name, r.name);
            assert_eq!(d.objects.len(), r.objects.len());
            for (a, b) in d.objects.iter().zip(&r.objects) {
                let q = b.camera_from_object.rotation.quaternion();
                assert_eq!(a.track_id, b.track_id);
                assert_eq!(a.category, b.category);
                assert_eq!(a.state, b.state);
                // f32 → shortest decimal → f32 is exact.
                assert_eq!(a.translation_m[2], b.camera_from_object.translation_m.z);
                assert_eq!(a.rotation_xyzw, [q.i, q.j, q.k, q.w]);
                assert_eq!(a.size_m, b.camera_from_object.size_m);
                assert_eq!(a.extents_m, b.extents_m);
            }
        }
        let text = {
            sink.publish(&reports[2]).unwrap();
            let (n, _) = rx.recv_from(&mut buf).unwrap();
            String::from_utf8(buf[..n].to_vec()).unwrap()
        };
        assert!(
            text.starts_with("{\"frame_index\":2,\"name\":\"scene_2/0002\""),
            "{text}"
        );
        assert!(!text.contains("latent"), "{text}");
        assert_eq!(
            sink.stats(),
            UdpStats {
                sent: 4,
                ..UdpStats::default()
            }
        );
    }

    #[test]
    fn nobody_listening_is_counted_not_fatal() {
        // Bind then drop a socket: its port is (for now) closed, so the kernel answers our
        // datagrams with ICMP port unreachable and later sends fail with ConnectionRefused.
        let port = receiver().local_addr().unwrap().port();
        let mut sink = UdpSink::connect(&format!("127.0.0.1:{port}")).unwrap();
        for i in 0..5 {
            sink.publish(&report(i, &[1])).unwrap();
            std::thread::sleep(Duration::from_millis(20));
        }
        let s = sink.stats();
        assert_eq!(s.sent + s.dropped + s.send_errors, 5);
        if cfg!(target_os = "linux") {
            assert!(s.send_errors >= 1, "{s:?}");
            assert_eq!(s.last_error, Some(io::ErrorKind::ConnectionRefused));
        }
    }

    #[test]
    fn oversize_reports_fail_clearly_and_a_full_report_fits_the_default() {
        let rx = receiver();
        let endpoint = rx.local_addr().unwrap().to_string();
        let mut full = report(u64::MAX, &[u32::MAX; MAX_TRACKS]);
        full.name.clear();
        full.name.push_str(&"n".repeat(NAME_CAPACITY)).unwrap();
        for o in &mut full.objects {
            o.state = TrackState::Waiting;
            // Values whose shortest decimal is long.
            o.confidence = -1.234_567_9e-11;
            o.extents_m = [-1.234_567_9e-11; 3];
            o.camera_from_object.translation_m.fill(-1.234_567_9e-11);
            o.camera_from_object.size_m = -1.234_567_9e-11;
        }
        let n = serde_json::to_vec(&PoseDatagram::from_report(&full))
            .unwrap()
            .len();
        assert!(n < DEFAULT_MAX_DATAGRAM / 2, "{n} bytes");
        let mut sink = UdpSink::connect(&endpoint).unwrap();
        sink.publish(&full).unwrap();
        let mut small = UdpSink::connect(&endpoint).unwrap().with_max_datagram(300);
        small.publish(&report(0, &[])).unwrap();
        let err = small.publish(&report(7, &[1, 2])).unwrap_err();
        assert!(
            matches!(
                err,
                SinkError::Oversize {
                    frame: 7,
                    max_bytes: 300,
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains(&endpoint), "{err}");
        assert_eq!(small.stats().sent, 1);
    }

    #[test]
    fn bad_endpoints_are_named() {
        for bad in ["no-port", "127.0.0.1:99999"] {
            let err = UdpSink::connect(bad).err().unwrap();
            assert!(matches!(err, SinkError::Network { .. }), "{err}");
            assert!(err.to_string().starts_with(bad), "{err}");
        }
    }
}
