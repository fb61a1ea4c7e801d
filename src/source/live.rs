//! Live depth cameras: the [`Capture`] trait a device driver implements (open, start, next
//! buffer with a timeout, stop), and [`LiveSource`], which turns any `Capture` into a
//! [`DepthSource`] with the retry and reconnect policy of `[device]` in
//! `firmware_config/tracker.toml` ([`DeviceConfig`]):
//!
//! - a frame not delivered within `timeout_ms` is lost: a transient
//!   [`DeviceProblem::Timeout`], the stream goes on;
//! - after `timeouts_before_reconnect` timeouts in a row, or as soon as the device reports that
//!   it is gone (unplugged, I/O error), the device is closed and reopened every
//!   `reconnect_interval_ms`, up to `reconnect_attempts` times: a transient
//!   [`DeviceProblem::Reconnected`] when it comes back, a fatal [`DeviceProblem::Lost`] when not;
//! - when the delivered format changes mid-stream, the mode is negotiated again: transient
//!   [`DeviceProblem::Renegotiated`] if the image size is still the camera file's, else a fatal
//!   [`DeviceProblem::FormatChanged`] (the intrinsics would be wrong).
//!
//! Nothing here panics on a device's behaviour; every failure is a [`SourceError::Device`].
//! The drivers are [`super::v4l`] (feature `v4l`) and [`super::openni`] (feature `openni`);
//! [`open_live`] builds one from a spec string such as `v4l:/dev/video2`.

use super::depth_format::{ConvertError, ModeRequest, RawLayout, convert_to_mm};
use super::{DepthSource, SourceError, SourceStatus};
use crate::frame::{DepthFrame, NO_DETECTION};
use crate::geometry::Intrinsics;
use crate::source::{camera::CameraConfig, device::DeviceConfig};
use std::fmt::{self, Write as _};
use std::time::{Duration, Instant};

/// The stream a device delivers once opened.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamFormat {
    /// The pixel format's name, for messages (`Z16`, `DEPTH_1_MM`).
    pub pixel: &'static str,
    pub layout: RawLayout,
    /// Metres per raw value when the stream itself defines it (OpenNI2's `DEPTH_100_UM`);
    /// `None` takes the camera file's `depth_unit_mm` (V4L2, whose formats do not say).
    pub unit_m: Option<f32>,
    /// Frames per second the device was set to.
    pub fps: f32,
}

impl fmt::Display for StreamFormat {
    /// `Z16 640×480 (1280 bytes per line) @ 30 fps`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {}×{} ({} bytes per line) @ {} fps",
            self.pixel, self.layout.width, self.layout.height, self.layout.bytes_per_line, self.fps
        )
    }
}

/// One buffer from the device, borrowed from its memory (V4L2 mmap, an OpenNI2 frame) until the
/// next call.
#[derive(Debug)]
pub struct RawBuffer<'a> {
    pub bytes: &'a [u8],
    /// The format this buffer was delivered in (normally the negotiated one).
    pub format: StreamFormat,
    /// The device's capture time, seconds on its own clock, when it gives one.
    pub device_time_s: Option<f64>,
}

/// What went wrong in a [`Capture`] call.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CaptureError {
    /// No buffer within the timeout.
    #[error("no frame within the timeout")]
    Timeout,
    /// The device is gone or failed (unplugged, I/O error); reopening it may help.
    #[error("{0}")]
    Disconnected(String),
    /// The device cannot deliver what is asked, and retrying will not change that (no 16-bit
    /// depth mode at the size, missing driver support).
    #[error("{0}")]
    Unsupported(String),
    /// A recording has no more frames.
    #[error("end of the recording")]
    EndOfStream,
}

/// A depth camera driver, driven by [`LiveSource`] on the capture thread.
pub trait Capture: Send {
    /// The device as messages name it (its path, URI or file).
    fn device(&self) -> &str;

    /// Open the device and set the best mode for `request` (see
    /// [`super::depth_format::negotiate`]). Called again after [`Capture::stop`] to reconnect.
    ///
    /// # Errors
    /// [`CaptureError::Unsupported`] when no mode fits; [`CaptureError::Disconnected`] when the
    /// device cannot be opened (missing, busy, unplugged).
    fn open(&mut self, request: ModeRequest) -> Result<StreamFormat, CaptureError>;

    /// Start streaming (after [`Capture::open`]).
    ///
    /// # Errors
    /// As [`Capture::open`].
    fn start(&mut self) -> Result<(), CaptureError>;

    /// Wait up to `timeout` for the next buffer. Allocation-free; called once per frame.
    ///
    /// # Errors
    /// [`CaptureError::Timeout`], [`CaptureError::Disconnected`] or
    /// [`CaptureError::EndOfStream`].
    fn next_buffer(&mut self, timeout: Duration) -> Result<RawBuffer<'_>, CaptureError>;

    /// Stop streaming and close the device. Never fails: errors of a device that is already
    /// gone are ignored. Calling it on a closed device does nothing.
    fn stop(&mut self);
}

/// How a live camera failed (the `problem` of [`SourceError::Device`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeviceProblem {
    /// The device could not be opened or set up (missing, busy, no depth mode at the size,
    /// intrinsics of another size, a build without the driver). Fatal.
    #[error("{0}")]
    Open(String),
    /// No frame within the timeout; this frame is lost. Transient.
    #[error("no frame within {timeout_ms} ms ({in_a_row} in a row)")]
    Timeout { timeout_ms: u32, in_a_row: u32 },
    /// The buffer could not be converted (short or corrupt); this frame is lost. Transient.
    #[error("bad frame: {0}")]
    BadBuffer(ConvertError),
    /// The device was lost and reopened; the frames in between are lost. Transient.
    #[error("lost ({cause}) and reopened after {attempts} attempt(s); frames in between are lost")]
    Reconnected { cause: String, attempts: u32 },
    /// The format changed mid-stream and was negotiated again at the same size. Transient.
    #[error("the stream changed from {from} to {to}; renegotiated {now}")]
    Renegotiated {
        from: String,
        to: String,
        now: String,
    },
    /// The format changed to an image size other than the camera file's. Fatal.
    #[error(
        "the stream changed from {from} to {to}, which is not the camera file's \
         {camera_width}×{camera_height}: restart with a camera file of that size"
    )]
    FormatChanged {
        from: String,
        to: String,
        camera_width: u32,
        camera_height: u32,
    },
    /// The device was lost and did not come back. Fatal.
    #[error("lost ({cause}); not back after {attempts} reconnection attempt(s), last: {last}")]
    Lost {
        cause: String,
        attempts: u32,
        last: String,
    },
}

impl DeviceProblem {
    /// Whether only a frame was lost and the stream goes on.
    pub fn is_transient(&self) -> bool {
        match self {
            DeviceProblem::Timeout { .. }
            | DeviceProblem::BadBuffer(_)
            | DeviceProblem::Reconnected { .. }
            | DeviceProblem::Renegotiated { .. } => true,
            DeviceProblem::Open(_)
            | DeviceProblem::FormatChanged { .. }
            | DeviceProblem::Lost { .. } => false,
        }
    }
}

/// A [`Capture`] device as a [`DepthSource`], with the `[device]` retry and reconnect policy.
pub struct LiveSource<C: Capture> {
    capture: C,
    camera: CameraConfig,
    policy: DeviceConfig,
    request: ModeRequest,
    format: StreamFormat,
    /// Whether the device is open and streaming (false after a failed reconnection).
    streaming: bool,
    timeouts_in_a_row: u32,
    frames: u64,
    /// Host time of the source's start: `timestamp_s` counts from it.
    started: Instant,
    /// `(device time, stream time)` of the first buffer since the last (re)start: later
    /// buffers are stamped on the device's clock from there, so that timestamps stay monotonic
    /// across reconnections even when the device's clock restarts.
    clock: Option<(f64, f64)>,
}

impl<C: Capture> LiveSource<C> {
    /// Open `capture` at the camera file's image size and `policy.fps`, and start streaming.
    ///
    /// # Errors
    /// [`SourceError::Device`] with [`DeviceProblem::Open`] when the device cannot be opened,
    /// offers no 16-bit depth mode at the size (the message lists what it offers), delivers a
    /// size other than the camera file's (both named), or does not start.
    pub fn new(
        mut capture: C,
        camera: CameraConfig,
        policy: DeviceConfig,
    ) -> Result<Self, SourceError> {
        let request = ModeRequest {
            width: camera.intrinsics.width,
            height: camera.intrinsics.height,
            fps: policy.fps,
        };
        let open_error = |capture: &C, message: String| SourceError::Device {
            device: capture.device().to_string(),
            problem: DeviceProblem::Open(message),
        };
        let format = match capture.open(request) {
            Ok(f) => f,
            Err(e) => return Err(open_error(&capture, e.to_string())),
        };
        if (format.layout.width, format.layout.height) != (request.width, request.height) {
            capture.stop();
            return Err(open_error(
                &capture,
                format!(
                    "streams {}×{}, but the camera file's intrinsics are for {}×{}: use a camera \
                     file calibrated at the stream's size",
                    format.layout.width, format.layout.height, request.width, request.height
                ),
            ));
        }
        if let Err(e) = capture.start() {
            capture.stop();
            return Err(open_error(&capture, format!("cannot start streaming: {e}")));
        }
        Ok(LiveSource {
            capture,
            camera,
            policy,
            request,
            format,
            streaming: true,
            timeouts_in_a_row: 0,
            frames: 0,
            started: Instant::now(),
            clock: None,
        })
    }

    /// The stream as negotiated.
    pub fn format(&self) -> StreamFormat {
        self.format
    }

    /// The driver.
    pub fn capture(&self) -> &C {
        &self.capture
    }

    fn error(&self, problem: DeviceProblem) -> SourceError {
        SourceError::Device {
            device: self.capture.device().to_string(),
            problem,
        }
    }

    /// Close the device and reopen it every `reconnect_interval` up to `reconnect_attempts`
    /// times. Returns the error to report: transient [`DeviceProblem::Reconnected`] on success,
    /// fatal [`DeviceProblem::Lost`] (or [`DeviceProblem::FormatChanged`] when it came back at
    /// another size) otherwise.
    fn reconnect(&mut self, cause: String) -> SourceError {
        self.capture.stop();
        self.streaming = false;
        self.timeouts_in_a_row = 0;
        let mut last = String::from("no attempt made (reconnect_attempts = 0)");
        for attempt in 1..=self.policy.reconnect_attempts {
            std::thread::sleep(self.policy.reconnect_interval());
            match self.reopen() {
                Ok(()) => {
                    return self.error(DeviceProblem::Reconnected {
                        cause,
                        attempts: attempt,
                    });
                }
                Err(Reopen::Fatal(problem)) => return self.error(problem),
                Err(Reopen::Retry(message)) => last = message,
            }
        }
        self.error(DeviceProblem::Lost {
            cause,
            attempts: self.policy.reconnect_attempts,
            last,
        })
    }

    /// Open and start the device again with the original request.
    fn reopen(&mut self) -> Result<(), Reopen> {
        let format = match self.capture.open(self.request) {
            Ok(f) => f,
            Err(CaptureError::Unsupported(m)) => return Err(Reopen::Fatal(DeviceProblem::Open(m))),
            Err(e) => return Err(Reopen::Retry(e.to_string())),
        };
        if (format.layout.width, format.layout.height) != (self.request.width, self.request.height)
        {
            self.capture.stop();
            return Err(Reopen::Fatal(DeviceProblem::FormatChanged {
                from: self.format.to_string(),
                to: format.to_string(),
                camera_width: self.request.width,
                camera_height: self.request.height,
            }));
        }
        if let Err(e) = self.capture.start() {
            self.capture.stop();
            return Err(match e {
                CaptureError::Unsupported(m) => Reopen::Fatal(DeviceProblem::Open(m)),
                other => Reopen::Retry(other.to_string()),
            });
        }
        self.format = format;
        self.streaming = true;
        self.clock = None;
        Ok(())
    }

    /// The stream delivered `to` instead of the negotiated format: negotiate again.
    fn renegotiate(&mut self, to: StreamFormat) -> SourceError {
        let from = self.format;
        self.capture.stop();
        self.streaming = false;
        match self.reopen() {
            Ok(()) => self.error(DeviceProblem::Renegotiated {
                from: from.to_string(),
                to: to.to_string(),
                now: self.format.to_string(),
            }),
            Err(Reopen::Fatal(problem)) => self.error(problem),
            Err(Reopen::Retry(message)) => {
                self.reconnect(format!("reopening after a format change failed: {message}"))
            }
        }
    }
}

/// Why reopening failed.
enum Reopen {
    /// Worth another attempt (the device is not back yet).
    Retry(String),
    /// Retrying will not help.
    Fatal(DeviceProblem),
}

impl<C: Capture> DepthSource for LiveSource<C> {
    fn intrinsics(&self) -> Intrinsics {
        self.camera.intrinsics
    }

    /// Wait for the next frame (at most `timeout_ms`), convert it to millimetres into `frame`
    /// (the one copy out of the driver's buffer), with no detections. Allocation-free while the
    /// device works; errors allocate their message.
    fn fill(&mut self, frame: &mut DepthFrame) -> Result<SourceStatus, SourceError> {
        if !self.streaming {
            // A previous reconnection failed for good, or a fatal error was reported: keep
            // reporting it rather than silently retrying.
            return Err(self.error(DeviceProblem::Lost {
                cause: "the device was lost earlier".to_string(),
                attempts: self.policy.reconnect_attempts,
                last: "see the previous error".to_string(),
            }));
        }
        let timeout = self.policy.timeout();
        let next = match self.capture.next_buffer(timeout) {
            Ok(buf) if buf.format != self.format => Next::Changed(buf.format),
            Ok(buf) => {
                let t0 = Instant::now();
                let unit_m = buf.format.unit_m.unwrap_or(self.camera.depth_unit_m);
                match convert_to_mm(buf.bytes, buf.format.layout, unit_m, frame.depth_mm_mut()) {
                    Ok(()) => Next::Converted {
                        t0,
                        device_time_s: buf.device_time_s,
                    },
                    Err(e) => Next::Bad(e),
                }
            }
            Err(e) => Next::Failed(e),
        };
        let (t0, device_time_s) = match next {
            Next::Converted { t0, device_time_s } => (t0, device_time_s),
            Next::Changed(to) => return Err(self.renegotiate(to)),
            Next::Bad(e) => {
                self.timeouts_in_a_row = 0;
                return Err(self.error(DeviceProblem::BadBuffer(e)));
            }
            Next::Failed(e) => return self.failed(e),
        };
        self.timeouts_in_a_row = 0;
        frame
            .set_intrinsics(self.camera.intrinsics)
            .map_err(|source| SourceError::DoesNotFit {
                frame: self.frames,
                source,
            })?;
        frame.reset_detections();
        frame.detection_mask_mut().fill(NO_DETECTION);
        frame.index = self.frames;
        let host_s = self.started.elapsed().as_secs_f64();
        frame.timestamp_s = match (device_time_s, self.clock) {
            (Some(dev), Some((dev0, stream0))) if dev >= dev0 => stream0 + (dev - dev0),
            (Some(dev), _) => {
                self.clock = Some((dev, host_s));
                host_s
            }
            (None, _) => host_s,
        };
        frame.name.clear();
        // Cannot overflow: 6 + 20 digits < NAME_CAPACITY.
        let _ = write!(frame.name, "live/{:06}", self.frames);
        frame.capture_ms = t0.elapsed().as_secs_f32() * 1000.0;
        self.frames += 1;
        Ok(SourceStatus::Frame)
    }
}

/// What one `next_buffer` gave.
enum Next {
    /// The buffer is in the frame; `t0` is when the conversion began.
    Converted {
        t0: Instant,
        device_time_s: Option<f64>,
    },
    /// The buffer came in another format than the negotiated one.
    Changed(StreamFormat),
    /// The buffer could not be converted.
    Bad(ConvertError),
    Failed(CaptureError),
}

impl<C: Capture> LiveSource<C> {
    /// Apply the policy to a failed `next_buffer`.
    fn failed(&mut self, e: CaptureError) -> Result<SourceStatus, SourceError> {
        match e {
            CaptureError::EndOfStream => Ok(SourceStatus::EndOfStream),
            CaptureError::Timeout => {
                self.timeouts_in_a_row += 1;
                let in_a_row = self.timeouts_in_a_row;
                let timeout_ms = (self.policy.timeout_s * 1000.0).round() as u32;
                if in_a_row >= self.policy.timeouts_before_reconnect {
                    Err(self.reconnect(format!(
                        "no frame within {timeout_ms} ms {in_a_row} times in a row"
                    )))
                } else {
                    Err(self.error(DeviceProblem::Timeout {
                        timeout_ms,
                        in_a_row,
                    }))
                }
            }
            CaptureError::Disconnected(m) => Err(self.reconnect(m)),
            CaptureError::Unsupported(m) => {
                self.capture.stop();
                self.streaming = false;
                Err(self.error(DeviceProblem::Open(m)))
            }
        }
    }
}

/// Open a live source from a spec string, as `icaps track --source` takes it:
///
/// - `v4l:/dev/video2`: a V4L2 device by path; `v4l:RealSense` the first whose name contains
///   the text (case-insensitive);
/// - `openni:` the first OpenNI2 device; `openni:URI` a device by its URI (see
///   `icaps devices`); `openni:FILE.oni` a recording.
///
/// The image size and intrinsics come from `camera`, the rate and failure policy from `device`.
///
/// # Errors
/// [`SourceError::Device`] ([`DeviceProblem::Open`]) for an unknown scheme, a build without the
/// scheme's feature (naming the `--features` to build with), or a device that cannot be opened.
pub fn open_live(
    spec: &str,
    camera: CameraConfig,
    device: &DeviceConfig,
) -> Result<Box<dyn DepthSource>, SourceError> {
    let open_error = |message: String| SourceError::Device {
        device: spec.to_string(),
        problem: DeviceProblem::Open(message),
    };
    let (scheme, target) = spec.split_once(':').ok_or_else(|| {
        open_error("a live source is `v4l:PATH_OR_NAME` or `openni:[URI_OR_FILE.oni]`".to_string())
    })?;
    match scheme {
        "v4l" => open_v4l(spec, target, camera, device),
        "openni" => open_openni(spec, target, camera, device),
        other => Err(open_error(format!(
            "unknown live source `{other}:`; use `v4l:PATH_OR_NAME` or `openni:[URI_OR_FILE.oni]`"
        ))),
    }
}

#[cfg(all(feature = "v4l", target_os = "linux"))]
fn open_v4l(
    _spec: &str,
    target: &str,
    camera: CameraConfig,
    device: &DeviceConfig,
) -> Result<Box<dyn DepthSource>, SourceError> {
    let source = super::v4l::open(target, camera, device.clone())?;
    Ok(Box::new(source))
}

#[cfg(not(all(feature = "v4l", target_os = "linux")))]
fn open_v4l(
    spec: &str,
    _target: &str,
    _camera: CameraConfig,
    _device: &DeviceConfig,
) -> Result<Box<dyn DepthSource>, SourceError> {
    Err(SourceError::Device {
        device: spec.to_string(),
        problem: DeviceProblem::Open(NO_V4L.to_string()),
    })
}

#[cfg(feature = "openni")]
fn open_openni(
    _spec: &str,
    target: &str,
    camera: CameraConfig,
    device: &DeviceConfig,
) -> Result<Box<dyn DepthSource>, SourceError> {
    let source = super::openni::open(target, camera, device.clone())?;
    Ok(Box::new(source))
}

#[cfg(not(feature = "openni"))]
fn open_openni(
    spec: &str,
    _target: &str,
    _camera: CameraConfig,
    _device: &DeviceConfig,
) -> Result<Box<dyn DepthSource>, SourceError> {
    Err(SourceError::Device {
        device: spec.to_string(),
        problem: DeviceProblem::Open(NO_OPENNI.to_string()),
    })
}

/// What a build without V4L2 support says.
pub const NO_V4L: &str = "this build has no V4L2 support: rebuild with `cargo build --features v4l` \
                          (Linux; needs libclang-dev to build)";

/// What a build without OpenNI2 support says.
pub const NO_OPENNI: &str = "this build has no OpenNI2 support: rebuild with `cargo build --features \
                             openni` (needs libopenni2-dev and OPENNI2_REDIST=/usr/lib/x86_64-linux-gnu \
                             at build time)";

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;

    /// What the fake device does on one `next_buffer` call.
    #[derive(Debug, Clone)]
    enum Event {
        /// A buffer of these raw values in the current format (device time in seconds).
        Frame(Vec<u16>, f64),
        /// A buffer of these bytes, whatever the format says.
        Bytes(Vec<u8>),
        Timeout,
        Unplug,
        /// The format changes to this one; the next buffer comes in it.
        Switch(StreamFormat),
        End,
    }

    /// A scripted device: `events` are what `next_buffer` returns in turn (then timeouts),
    /// `opens` what each `open` returns (then the current format).
    struct Fake {
        events: VecDeque<Event>,
        opens: VecDeque<Result<StreamFormat, CaptureError>>,
        current: StreamFormat,
        buffer: Vec<u8>,
        open_calls: u32,
        start_calls: u32,
        stop_calls: u32,
        streaming: bool,
        open_times: Vec<Instant>,
    }

    fn z16(width: u32, height: u32) -> StreamFormat {
        StreamFormat {
            pixel: "Z16",
            layout: RawLayout::packed(width, height),
            unit_m: None,
            fps: 30.0,
        }
    }

    impl Fake {
        fn new(format: StreamFormat, events: Vec<Event>) -> Fake {
            Fake {
                events: events.into(),
                opens: VecDeque::new(),
                current: format,
                buffer: Vec::new(),
                open_calls: 0,
                start_calls: 0,
                stop_calls: 0,
                streaming: false,
                open_times: Vec::new(),
            }
        }
    }

    impl Capture for Fake {
        fn device(&self) -> &str {
            "/dev/fake7"
        }

        fn open(&mut self, _request: ModeRequest) -> Result<StreamFormat, CaptureError> {
            self.open_calls += 1;
            self.open_times.push(Instant::now());
            let result = self.opens.pop_front().unwrap_or(Ok(self.current));
            if let Ok(f) = result {
                self.current = f;
            }
            result
        }

        fn start(&mut self) -> Result<(), CaptureError> {
            self.start_calls += 1;
            self.streaming = true;
            Ok(())
        }

        fn next_buffer(&mut self, _timeout: Duration) -> Result<RawBuffer<'_>, CaptureError> {
            assert!(self.streaming, "next_buffer on a stopped device");
            let mut device_time_s = None;
            match self.events.pop_front().unwrap_or(Event::Timeout) {
                Event::Frame(values, t) => {
                    self.buffer = values.iter().flat_map(|v| v.to_le_bytes()).collect();
                    device_time_s = Some(t);
                }
                Event::Bytes(b) => self.buffer = b,
                Event::Timeout => return Err(CaptureError::Timeout),
                Event::Unplug => {
                    return Err(CaptureError::Disconnected("ENODEV: no such device".into()));
                }
                Event::Switch(f) => {
                    self.current = f;
                    let n = f.layout.min_bytes();
                    self.buffer = vec![0; n];
                }
                Event::End => return Err(CaptureError::EndOfStream),
            }
            Ok(RawBuffer {
                bytes: &self.buffer,
                format: self.current,
                device_time_s,
            })
        }

        fn stop(&mut self) {
            self.stop_calls += 1;
            self.streaming = false;
        }
    }

    fn camera(width: u32, height: u32, depth_unit_mm: f32) -> CameraConfig {
        CameraConfig {
            intrinsics: Intrinsics {
                fx: 500.0,
                fy: 500.0,
                cx: (width as f32 - 1.0) / 2.0,
                cy: (height as f32 - 1.0) / 2.0,
                width,
                height,
            },
            depth_unit_m: depth_unit_mm / 1000.0,
        }
    }

    fn policy() -> DeviceConfig {
        DeviceConfig {
            fps: 30.0,
            timeout_s: 0.05,
            timeouts_before_reconnect: 3,
            reconnect_interval_s: 0.004,
            reconnect_attempts: 4,
            buffers: 4,
        }
    }

    fn problem(e: &SourceError) -> &DeviceProblem {
        match e {
            SourceError::Device { problem, .. } => problem,
            other => panic!("not a device error: {other}"),
        }
    }

    #[test]
    fn frames_are_converted_with_the_camera_unit_and_stamped() {
        let events = vec![
            Event::Frame(vec![0, 8, 8000, 16], 100.0),
            Event::Frame(vec![80, 0, 0, 0], 100.1),
        ];
        let mut src =
            LiveSource::new(Fake::new(z16(2, 2), events), camera(2, 2, 0.125), policy()).unwrap();
        assert_eq!(src.size(), (2, 2));
        let mut frame = DepthFrame::new(2, 2);
        frame.detection_mask_mut().fill(3);
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
        assert_eq!(frame.depth_mm(), &[0, 1, 1000, 2]);
        assert_eq!(frame.detection_mask(), &[NO_DETECTION; 4]);
        assert_eq!(frame.intrinsics().fx, 500.0);
        assert_eq!((frame.index, frame.name.as_str()), (0, "live/000000"));
        let t0 = frame.timestamp_s;
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
        assert_eq!(frame.depth_mm(), &[10, 0, 0, 0]);
        assert_eq!(frame.index, 1);
        // The second stamp is on the device's clock: exactly 0.1 s after the first.
        assert!(
            (frame.timestamp_s - t0 - 0.1).abs() < 1e-9,
            "{}",
            frame.timestamp_s - t0
        );
    }

    #[test]
    fn a_size_other_than_the_camera_file_is_refused_naming_both() {
        let err = LiveSource::new(Fake::new(z16(4, 2), vec![]), camera(2, 2, 1.0), policy())
            .err()
            .unwrap();
        assert!(!err.is_transient());
        let msg = err.to_string();
        assert!(msg.starts_with("/dev/fake7: streams 4×2"), "{msg}");
        assert!(msg.contains("for 2×2"), "{msg}");
        let mut fake = Fake::new(z16(2, 2), vec![]);
        fake.opens.push_back(Err(CaptureError::Unsupported(
            "no 16-bit depth mode".into(),
        )));
        let err = LiveSource::new(fake, camera(2, 2, 1.0), policy())
            .err()
            .unwrap();
        assert!(matches!(problem(&err), DeviceProblem::Open(m) if m == "no 16-bit depth mode"));
    }

    #[test]
    fn timeouts_lose_frames_then_reconnect() {
        let events = vec![
            Event::Timeout,
            Event::Frame(vec![1; 4], 0.0),
            Event::Timeout,
            Event::Timeout,
            Event::Timeout,
            Event::Frame(vec![2; 4], 0.0),
        ];
        let mut src =
            LiveSource::new(Fake::new(z16(2, 2), events), camera(2, 2, 1.0), policy()).unwrap();
        let mut frame = DepthFrame::new(2, 2);
        let e = src.fill(&mut frame).unwrap_err();
        assert!(e.is_transient());
        assert_eq!(
            problem(&e),
            &DeviceProblem::Timeout {
                timeout_ms: 50,
                in_a_row: 1
            }
        );
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
        // The frame reset the count: two more timeouts are plain losses, the third reconnects.
        for in_a_row in 1..=2 {
            let e = src.fill(&mut frame).unwrap_err();
            assert!(
                matches!(problem(&e), DeviceProblem::Timeout { in_a_row: n, .. } if *n == in_a_row)
            );
        }
        assert_eq!(src.capture().open_calls, 1);
        let e = src.fill(&mut frame).unwrap_err();
        assert!(e.is_transient(), "{e}");
        assert!(
            matches!(problem(&e), DeviceProblem::Reconnected { attempts: 1, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("3 times in a row"), "{e}");
        assert_eq!((src.capture().open_calls, src.capture().stop_calls), (2, 1));
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
        assert_eq!(frame.depth_mm(), &[2; 4]);
    }

    #[test]
    fn an_unplugged_device_is_reopened_at_the_configured_interval() {
        let events = vec![Event::Unplug, Event::Frame(vec![5; 4], 0.0)];
        let mut fake = Fake::new(z16(2, 2), events);
        let mut src = {
            let gone = || {
                Err(CaptureError::Disconnected(
                    "/dev/fake7: no such file".into(),
                ))
            };
            fake.opens.push_back(Ok(z16(2, 2))); // the first open, in new()
            fake.opens.push_back(gone());
            fake.opens.push_back(gone());
            LiveSource::new(fake, camera(2, 2, 1.0), policy()).unwrap()
        };
        let mut frame = DepthFrame::new(2, 2);
        let t = Instant::now();
        let e = src.fill(&mut frame).unwrap_err();
        assert!(e.is_transient(), "{e}");
        assert_eq!(
            problem(&e),
            &DeviceProblem::Reconnected {
                cause: "ENODEV: no such device".into(),
                attempts: 3
            }
        );
        // Three attempts, each after a 4 ms wait.
        assert!(
            t.elapsed() >= Duration::from_millis(12),
            "{:?}",
            t.elapsed()
        );
        let opens = &src.capture().open_times;
        assert_eq!(opens.len(), 4);
        for w in opens[1..].windows(2) {
            assert!(w[1] - w[0] >= Duration::from_millis(4));
        }
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
        assert_eq!(frame.depth_mm(), &[5; 4]);
    }

    #[test]
    fn a_device_that_does_not_come_back_is_fatal() {
        let mut fake = Fake::new(z16(2, 2), vec![Event::Unplug]);
        fake.opens.push_back(Ok(z16(2, 2)));
        for _ in 0..10 {
            fake.opens
                .push_back(Err(CaptureError::Disconnected("no such file".into())));
        }
        let mut src = LiveSource::new(fake, camera(2, 2, 1.0), policy()).unwrap();
        let mut frame = DepthFrame::new(2, 2);
        let e = src.fill(&mut frame).unwrap_err();
        assert!(!e.is_transient(), "{e}");
        let msg = e.to_string();
        assert!(
            msg.starts_with("/dev/fake7: lost (ENODEV: no such device); not back after 4"),
            "{msg}"
        );
        assert!(msg.ends_with("last: no such file"), "{msg}");
        assert_eq!(src.capture().open_calls, 5);
        // Later calls keep failing, without touching the device.
        assert!(!src.fill(&mut frame).unwrap_err().is_transient());
        assert_eq!(src.capture().open_calls, 5);
        // No attempts configured: fatal at once.
        let mut src = LiveSource::new(
            Fake::new(z16(2, 2), vec![Event::Unplug]),
            camera(2, 2, 1.0),
            DeviceConfig {
                reconnect_attempts: 0,
                ..policy()
            },
        )
        .unwrap();
        let e = src.fill(&mut frame).unwrap_err();
        assert!(
            matches!(problem(&e), DeviceProblem::Lost { attempts: 0, .. }),
            "{e}"
        );
    }

    #[test]
    fn a_format_change_renegotiates_or_fails_clearly() {
        let padded = StreamFormat {
            layout: RawLayout {
                bytes_per_line: 8,
                ..RawLayout::packed(2, 2)
            },
            ..z16(2, 2)
        };
        let events = vec![
            Event::Switch(padded),
            Event::Frame(vec![7, 7, 0, 0, 7, 7], 0.0),
        ];
        let mut src =
            LiveSource::new(Fake::new(z16(2, 2), events), camera(2, 2, 1.0), policy()).unwrap();
        let mut frame = DepthFrame::new(2, 2);
        let e = src.fill(&mut frame).unwrap_err();
        assert!(e.is_transient(), "{e}");
        assert!(
            matches!(problem(&e), DeviceProblem::Renegotiated { .. }),
            "{e}"
        );
        assert!(e.to_string().contains("(8 bytes per line)"), "{e}");
        assert_eq!(src.format(), padded);
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
        assert_eq!(frame.depth_mm(), &[7; 4]);

        // Changed to another size: the intrinsics no longer apply.
        let events = vec![Event::Switch(z16(4, 2))];
        let mut src =
            LiveSource::new(Fake::new(z16(2, 2), events), camera(2, 2, 1.0), policy()).unwrap();
        let e = src.fill(&mut frame).unwrap_err();
        assert!(!e.is_transient(), "{e}");
        let msg = e.to_string();
        assert!(
            msg.contains("from Z16 2×2") && msg.contains("to Z16 4×2"),
            "{msg}"
        );
        assert!(msg.contains("camera file's 2×2"), "{msg}");
    }

    #[test]
    fn short_buffers_lose_one_frame_and_recordings_end() {
        let events = vec![
            Event::Bytes(vec![0; 7]),
            Event::Frame(vec![3; 4], 0.0),
            Event::End,
        ];
        let mut src =
            LiveSource::new(Fake::new(z16(2, 2), events), camera(2, 2, 1.0), policy()).unwrap();
        let mut frame = DepthFrame::new(2, 2);
        let e = src.fill(&mut frame).unwrap_err();
        assert!(e.is_transient());
        assert!(
            e.to_string()
                .contains("7 bytes is shorter than the 8 bytes"),
            "{e}"
        );
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::Frame);
        assert_eq!(src.fill(&mut frame).unwrap(), SourceStatus::EndOfStream);
    }

    #[test]
    fn transient_device_problems_are_the_per_frame_ones() {
        let transient = [
            DeviceProblem::Timeout {
                timeout_ms: 1,
                in_a_row: 1,
            },
            DeviceProblem::BadBuffer(ConvertError::Unit { unit_m: 0.0 }),
            DeviceProblem::Reconnected {
                cause: String::new(),
                attempts: 1,
            },
            DeviceProblem::Renegotiated {
                from: String::new(),
                to: String::new(),
                now: String::new(),
            },
        ];
        let fatal = [
            DeviceProblem::Open(String::new()),
            DeviceProblem::FormatChanged {
                from: String::new(),
                to: String::new(),
                camera_width: 1,
                camera_height: 1,
            },
            DeviceProblem::Lost {
                cause: String::new(),
                attempts: 1,
                last: String::new(),
            },
        ];
        let wrap = |problem| SourceError::Device {
            device: "d".into(),
            problem,
        };
        assert!(transient.into_iter().all(|p| wrap(p).is_transient()));
        assert!(fatal.into_iter().all(|p| !wrap(p).is_transient()));
    }

    #[test]
    fn spec_strings_without_the_feature_name_it() {
        let cam = camera(2, 2, 1.0);
        let err = open_live("kinect", cam.clone(), &policy()).err().unwrap();
        assert!(err.to_string().contains("`v4l:PATH_OR_NAME`"), "{err}");
        let err = open_live("usb:/dev/x", cam.clone(), &policy())
            .err()
            .unwrap();
        assert!(
            err.to_string().contains("unknown live source `usb:`"),
            "{err}"
        );
        #[cfg(not(all(feature = "v4l", target_os = "linux")))]
        {
            let err = open_live("v4l:/dev/video2", cam.clone(), &policy())
                .err()
                .unwrap();
            assert!(!err.is_transient());
            assert!(err.to_string().contains("--features v4l"), "{err}");
        }
        #[cfg(not(feature = "openni"))]
        {
            let err = open_live("openni:", cam, &policy()).err().unwrap();
            assert!(err.to_string().contains("--features openni"), "{err}");
        }
    }
}
