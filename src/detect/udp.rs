//! Live detections over UDP: a robot's own 2D detector sends one datagram per image, a line of
//! the `--detections` format ([`super::file`]: frame index or `timestamp_s`, boxes, masks as
//! COCO RLE; a PNG mask has no file to name here and is dropped), and `--detections
//! udp:HOST:PORT` gives each depth frame the detections of its image.
//!
//! A thread receives and checks the datagrams; the capture thread never waits for them
//! ([`super::arrivals`]). When a frame is captured, the detections that have arrived for it (the
//! same frame index, or the nearest timestamp within half a frame interval) are applied; a frame
//! whose detections have not arrived is tracked without them (counted as missing), and lines
//! that arrive after their frame are dropped (counted as late). Datagrams that are not a valid
//! line are counted. At most [`PENDING_LINES`] lines wait; the oldest go first.

use super::arrivals::{self, Arrival, Arrivals, Inbox};
use super::file::{DetectionLine, apply_line};
use crate::frame::DepthFrame;
use crate::source::{DepthSource, SourceError, SourceStatus};
use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// Lines received and not yet matched that are kept, at most.
pub const PENDING_LINES: usize = 256;

/// The longest datagram read, bytes (an RLE mask of a 640×480 image is a few KB).
const MAX_DATAGRAM: usize = 65_507;

/// What a [`UdpDetections`] did over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UdpDetectionCounts {
    /// Frames whose detections had arrived.
    pub matched: u64,
    /// Frames whose detections had not arrived (tracked without).
    pub missing: u64,
    /// Lines that arrived after their frame, or pushed out of the queue unmatched.
    pub late: u64,
    /// Datagrams that were not a valid line.
    pub invalid: u64,
    /// Detections dropped: without a usable mask, or beyond the frame's capacity.
    pub dropped: u64,
}

/// A source whose frames get their detections from datagrams (any the source had are
/// replaced).
pub struct UdpDetections<S> {
    inner: S,
    local: String,
    lines: Arrivals<DetectionLine>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    counts: UdpDetectionCounts,
    png: Vec<u8>,
}

impl Arrival for DetectionLine {
    fn frame(&self) -> Option<u64> {
        self.frame
    }

    fn time_s(&self) -> Option<f64> {
        self.timestamp_s
    }
}

impl<S: DepthSource> UdpDetections<S> {
    /// Listen on `bind` (`HOST:PORT`, e.g. `0.0.0.0:9871`; port 0 picks a free one).
    ///
    /// # Errors
    /// The address does not resolve or the socket cannot be bound.
    pub fn bind(inner: S, bind: &str) -> std::io::Result<Self> {
        let socket = UdpSocket::bind(bind)?;
        socket.set_read_timeout(Some(Duration::from_millis(100)))?;
        let local = socket.local_addr()?.to_string();
        let (inbox, lines) = arrivals::queue(PENDING_LINES);
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let stop = stop.clone();
            std::thread::Builder::new()
                .name("icaps-detections".into())
                .spawn(move || receive(&socket, &inbox, &stop))?
        };
        Ok(UdpDetections {
            inner,
            local,
            lines,
            stop,
            thread: Some(thread),
            counts: UdpDetectionCounts::default(),
            png: Vec::new(),
        })
    }

    /// The address listened on.
    pub fn local_addr(&self) -> &str {
        &self.local
    }

    pub fn counts(&self) -> UdpDetectionCounts {
        UdpDetectionCounts {
            late: self.lines.late(),
            invalid: self.lines.invalid(),
            ..self.counts
        }
    }
}

/// The receiving thread: every datagram checked and queued, until `stop`.
fn receive(socket: &UdpSocket, inbox: &Inbox<DetectionLine>, stop: &AtomicBool) {
    let mut buf = vec![0u8; MAX_DATAGRAM];
    while !stop.load(Ordering::Relaxed) {
        let Ok(n) = socket.recv(&mut buf) else {
            continue; // the read timeout, or a transient error: look at `stop` again
        };
        let line = std::str::from_utf8(&buf[..n])
            .map_err(|e| e.to_string())
            .and_then(DetectionLine::parse);
        match line {
            Ok(line) => {
                if !inbox.push(line) {
                    return;
                }
            }
            Err(_) => inbox.invalid(),
        }
    }
}

impl<S> Drop for UdpDetections<S> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl<S: DepthSource> DepthSource for UdpDetections<S> {
    crate::source::forward_to_inner!(inner);

    fn notes(&self, out: &mut Vec<String>) {
        self.inner.notes(out);
        let c = self.counts();
        out.push(format!(
            "detections from udp:{}: {} frames matched, {} frames without (not arrived in \
             time), {} lines late, {} datagrams invalid, {} detections dropped (no mask, or a \
             mask of another size)",
            self.local, c.matched, c.missing, c.late, c.invalid, c.dropped
        ));
    }

    /// Fill from the inner source, then replace the frame's detections and mask with the
    /// line that has arrived for it, if any. Never waits for the network.
    fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
        let status = self.inner.fill(frame)?;
        if status == SourceStatus::EndOfStream {
            return Ok(status);
        }
        let tolerance_s = arrivals::tolerance_s(self.inner.nominal_rate_hz());
        match self.lines.take(frame.index, frame.timestamp_s, tolerance_s) {
            Some(line) => {
                self.counts.matched += 1;
                self.counts.dropped += apply_line(&line, None, frame, &mut self.png);
            }
            None => {
                arrivals::clear_detections(frame);
                self.counts.missing += 1;
            }
        }
        Ok(status)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::arrivals::tests::Frames;
    use crate::frame::NO_DETECTION;

    const MUG: &str = r#"{"category":"mug","score":0.8,"bbox_px":[1,0,2,2],"track_id":5,"mask_rle":{"size":[2,4],"counts":[2,2,4]}}"#;

    /// Wait until the receiving thread has queued `lines` lines and counted `invalid`.
    fn settle(source: &UdpDetections<Frames>, lines: usize, invalid: u64) {
        let t0 = std::time::Instant::now();
        while source.lines.in_flight() < lines || source.lines.invalid() < invalid {
            assert!(
                t0.elapsed() < Duration::from_secs(5),
                "datagrams not received"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    #[test]
    fn frames_get_the_detections_that_arrived_and_the_rest_is_counted() {
        let mut source = UdpDetections::bind(Frames::at(0.0), "127.0.0.1:0").unwrap();
        let client = UdpSocket::bind("127.0.0.1:0").unwrap();
        let to = source.local_addr().to_string();
        let send = |text: &str| {
            client.send_to(text.as_bytes(), &to).unwrap();
        };
        // Frame 0's line by index, frame 1's by time, garbage, and frame 3's.
        send(&format!(r#"{{"frame":0,"detections":[{MUG}]}}"#));
        send(&format!(r#"{{"timestamp_s":0.0334,"detections":[{MUG}]}}"#));
        send("not json");
        send(r#"{"frame":3,"detections":[]}"#);
        settle(&source, 3, 1);
        let mut frame = DepthFrame::new(4, 2);
        let n = NO_DETECTION;
        source.fill(&mut frame).unwrap();
        assert_eq!(frame.detections.len(), 1);
        assert_eq!(frame.detections[0].track_hint, Some(5));
        assert_eq!(frame.detection_mask(), &[n, 1, n, n, n, 1, n, n]);
        source.fill(&mut frame).unwrap();
        assert_eq!(frame.detections.len(), 1, "matched by time");
        // Frame 2: nothing arrived for it; tracked without detections, never waited for.
        source.fill(&mut frame).unwrap();
        assert!(frame.detections.is_empty());
        assert_eq!(frame.detection_mask(), &[n; 8]);
        // Frame 2's line arrives after its frame: late, and frame 3 still gets its own.
        send(&format!(r#"{{"frame":2,"detections":[{MUG}]}}"#));
        settle(&source, 1, 1);
        source.fill(&mut frame).unwrap();
        assert!(
            frame.detections.is_empty(),
            "frame 3's line has no detections"
        );
        let c = source.counts();
        assert_eq!(
            c,
            UdpDetectionCounts {
                matched: 3,
                missing: 1,
                late: 1,
                invalid: 1,
                dropped: 0
            }
        );
        let mut notes = Vec::new();
        source.notes(&mut notes);
        assert!(
            notes[0].contains("1 lines late, 1 datagrams invalid"),
            "{notes:?}"
        );
    }
}
