//! V4L2 depth cameras (feature `v4l`, Linux): [`V4lCapture`] drives a `/dev/video*` node
//! through the `v4l` crate (mmap streaming), and [`V4lSource`] is it behind the
//! [`LiveSource`] retry and reconnect policy. [`list_devices`] is what `icaps devices` prints.
//!
//! A device is named by path (`/dev/video2`) or by a substring of its name (`RealSense`,
//! case-insensitive). By name, the first node (in path order) that offers a 16-bit depth mode at
//! the camera file's size is taken: depth cameras expose several nodes with one name (depth,
//! infrared, colour, metadata). The name is resolved again at every reconnection, so a camera
//! that comes back under another node number is found.
//!
//! The driver's buffer is converted once, straight from the mmap memory into the frame
//! ([`super::depth_format::convert_to_mm`]); V4L2 formats do not say their depth unit, so it
//! is the camera file's `depth_unit_mm`.
//!
//! Known limits of the `v4l` crate 0.14 that this module works around: its stream re-queues the
//! last buffer on every `next()`, which fails after a timed-out wait, so after a timeout one
//! buffer is dequeued by hand first (one frame is lost); and its stream's `Drop` panics when
//! `STREAMOFF` fails with anything but `ENODEV`, so such a stream is leaked instead of dropped.

use super::SourceError;
use super::depth_format::{
    DepthPixelFormat, FourCc, FrameInterval, ModeRequest, NegotiatedMode, OfferedMode, RateOffer,
    RawLayout, negotiate,
};
use super::live::{Capture, CaptureError, LiveSource, RawBuffer, StreamFormat};
use crate::source::{camera::CameraConfig, device::DeviceConfig};
use std::io;
use std::path::{Path, PathBuf};
use std::time::Duration;
use v4l::buffer::{Flags as BufferFlags, Type};
use v4l::capability::Flags as CapFlags;
use v4l::frameinterval::FrameIntervalEnum;
use v4l::framesize::FrameSizeEnum;
use v4l::io::mmap::Stream as MmapStream;
use v4l::io::traits::{CaptureStream, Stream as _};
use v4l::video::Capture as _;
use v4l::{Device, Format, FourCC, Fraction};

/// `ENODEV`: the device node is gone (unplugged).
const ENODEV: i32 = 19;

/// A V4L2 capture node, opened on demand ([`Capture::open`]).
pub struct V4lCapture {
    /// What the user asked for: a path, or a name substring.
    target: String,
    /// The target with the node it resolved to, for messages.
    label: String,
    buffers: u32,
    open: Option<Open>,
}

/// An open, configured node.
struct Open {
    device: Device,
    /// `None` after a stop (or before the first `open`).
    stream: Option<MmapStream<'static>>,
    format: StreamFormat,
    fourcc: FourCc,
    timeout: Option<Duration>,
    /// A wait timed out: the buffer the crate's `next()` re-queues is still queued.
    dequeue_first: bool,
}

impl V4lCapture {
    /// A capture of `target` (a path such as `/dev/video2`, or a substring of the device name)
    /// with `buffers` mmap buffers. Nothing is opened yet.
    pub fn new(target: &str, buffers: u32) -> V4lCapture {
        V4lCapture {
            target: target.to_string(),
            label: target.to_string(),
            buffers,
            open: None,
        }
    }

    /// Open one node and set the best mode for `request`.
    fn open_path(
        &self,
        path: &Path,
        request: ModeRequest,
    ) -> Result<(Device, NegotiatedMode, Format), CaptureError> {
        let device = Device::with_path(path).map_err(|e| io_error(path, "cannot open", e))?;
        let caps = device
            .query_caps()
            .map_err(|e| io_error(path, "cannot query", e))?;
        if !caps.capabilities.contains(CapFlags::VIDEO_CAPTURE) {
            return Err(CaptureError::Unsupported(format!(
                "{}: `{}` is not a video capture node",
                path.display(),
                caps.card
            )));
        }
        let offered = offered_modes(&device, Some(request))
            .map_err(|e| io_error(path, "cannot list the formats of", e))?;
        let mode = negotiate(&offered, request)
            .map_err(|e| CaptureError::Unsupported(format!("{}: {e}", path.display())))?;
        let wanted = Format::new(
            mode.width,
            mode.height,
            FourCC::new(&mode.format.fourcc().0),
        );
        let set = device
            .set_format(&wanted)
            .map_err(|e| io_error(path, "cannot set the format of", e))?;
        let got = FourCc(set.fourcc.repr);
        if got != mode.format.fourcc() || (set.width, set.height) != (mode.width, mode.height) {
            return Err(CaptureError::Unsupported(format!(
                "{}: asked for {} {}×{}, the driver set {} {}×{}",
                path.display(),
                mode.format,
                mode.width,
                mode.height,
                got,
                set.width,
                set.height
            )));
        }
        // Not every driver can set the rate (VIDIOC_S_PARM is optional): the negotiated one is
        // what it offered for this mode, so a refusal keeps the driver's default.
        let interval = Fraction::new(mode.interval.numerator, mode.interval.denominator);
        let _ = device.set_params(&v4l::video::capture::Parameters::new(interval));
        Ok((device, mode, set))
    }
}

impl Capture for V4lCapture {
    fn device(&self) -> &str {
        &self.label
    }

    fn open(&mut self, request: ModeRequest) -> Result<StreamFormat, CaptureError> {
        self.stop();
        let candidates: Vec<PathBuf> = if self.target.starts_with('/') {
            vec![PathBuf::from(&self.target)]
        } else {
            let needle = self.target.to_lowercase();
            let found: Vec<PathBuf> = video_nodes()
                .into_iter()
                .filter(|p| node_name(p).is_some_and(|n| n.to_lowercase().contains(&needle)))
                .collect();
            if found.is_empty() {
                return Err(CaptureError::Disconnected(format!(
                    "no V4L2 device whose name contains `{}` (see `icaps devices`)",
                    self.target
                )));
            }
            found
        };
        let mut errors = Vec::new();
        for path in &candidates {
            match self.open_path(path, request) {
                Ok((device, mode, set)) => {
                    let bytes_per_line = if set.stride == 0 {
                        2 * set.width as usize
                    } else {
                        set.stride as usize
                    };
                    let format = StreamFormat {
                        pixel: pixel_name(mode.format),
                        layout: RawLayout {
                            width: set.width,
                            height: set.height,
                            bytes_per_line,
                        },
                        unit_m: None,
                        fps: mode.interval.fps(),
                    };
                    let stream =
                        MmapStream::with_buffers(&device, Type::VideoCapture, self.buffers)
                            .map_err(|e| io_error(path, "cannot map the buffers of", e))?;
                    self.label = if self.target.starts_with('/') {
                        self.target.clone()
                    } else {
                        format!("{} (`{}`)", path.display(), self.target)
                    };
                    self.open = Some(Open {
                        device,
                        stream: Some(stream),
                        format,
                        fourcc: mode.format.fourcc(),
                        timeout: None,
                        dequeue_first: false,
                    });
                    return Ok(format);
                }
                Err(e) => errors.push(e),
            }
        }
        // One candidate: its own error. Several: unsupported unless one was unreachable.
        match errors.len() {
            1 => Err(errors.remove(0)),
            _ => {
                let text: Vec<String> = errors.iter().map(ToString::to_string).collect();
                let all_unsupported = errors
                    .iter()
                    .all(|e| matches!(e, CaptureError::Unsupported(_)));
                let message = format!(
                    "no device named `{}` streams depth: {}",
                    self.target,
                    text.join("; ")
                );
                Err(if all_unsupported {
                    CaptureError::Unsupported(message)
                } else {
                    CaptureError::Disconnected(message)
                })
            }
        }
    }

    /// Streaming starts with the first [`Capture::next_buffer`] (the crate queues every buffer
    /// then); here only the device's presence is checked.
    fn start(&mut self) -> Result<(), CaptureError> {
        match &self.open {
            Some(o) if o.stream.is_some() => Ok(()),
            _ => Err(CaptureError::Disconnected(format!(
                "{}: not open",
                self.label
            ))),
        }
    }

    fn next_buffer(&mut self, timeout: Duration) -> Result<RawBuffer<'_>, CaptureError> {
        let label = &self.label;
        let Some(open) = self.open.as_mut() else {
            return Err(CaptureError::Disconnected(format!("{label}: not open")));
        };
        let Some(stream) = open.stream.as_mut() else {
            return Err(CaptureError::Disconnected(format!(
                "{label}: not streaming"
            )));
        };
        if open.timeout != Some(timeout) {
            stream.set_timeout(timeout);
            open.timeout = Some(timeout);
        }
        if open.dequeue_first {
            match CaptureStream::dequeue(stream) {
                Ok(_) => open.dequeue_first = false,
                Err(e) => return Err(stream_error(label, e)),
            }
        }
        let (bytes, meta) = match CaptureStream::next(stream) {
            Ok(b) => b,
            Err(e) => {
                if e.kind() == io::ErrorKind::TimedOut {
                    open.dequeue_first = true;
                }
                return Err(stream_error(label, e));
            }
        };
        let used = match meta.bytesused as usize {
            0 => bytes.len(),
            n => n.min(bytes.len()),
        };
        let mut format = open.format;
        if used < format.layout.min_bytes() || meta.flags.contains(BufferFlags::ERROR) {
            // A short buffer: either a corrupt frame (converted, it is a transient error) or a
            // format change, which the driver's current format tells.
            if let Ok(now) = open.device.format()
                && (FourCc(now.fourcc.repr) != open.fourcc
                    || (now.width, now.height) != (format.layout.width, format.layout.height)
                    || (now.stride != 0 && now.stride as usize != format.layout.bytes_per_line))
            {
                format.pixel = DepthPixelFormat::from_fourcc(FourCc(now.fourcc.repr))
                    .map_or("not a depth format", pixel_name);
                format.layout = RawLayout {
                    width: now.width,
                    height: now.height,
                    bytes_per_line: now.stride as usize,
                };
            }
        }
        let bytes = if meta.flags.contains(BufferFlags::ERROR) {
            // The driver marks the data as corrupt: deliver nothing, a transient short frame.
            &bytes[..0]
        } else {
            &bytes[..used]
        };
        let device_time_s = Some(meta.timestamp.sec as f64 + meta.timestamp.usec as f64 * 1e-6);
        Ok(RawBuffer {
            bytes,
            format,
            device_time_s,
        })
    }

    fn stop(&mut self) {
        let Some(mut open) = self.open.take() else {
            return;
        };
        if let Some(mut stream) = open.stream.take() {
            match stream.stop() {
                // Its Drop stops again (a no-op on a stopped stream) and unmaps the buffers.
                Ok(()) => drop(stream),
                Err(e) if e.raw_os_error() == Some(ENODEV) => drop(stream),
                // Its Drop would panic on the same error: leak the buffers instead (a lost
                // device's memory, once).
                Err(_) => std::mem::forget(stream),
            }
        }
    }
}

impl Drop for V4lCapture {
    fn drop(&mut self) {
        self.stop();
    }
}

fn pixel_name(format: DepthPixelFormat) -> &'static str {
    match format {
        DepthPixelFormat::Z16 => "Z16",
        DepthPixelFormat::Y16 => "Y16",
    }
}

/// An error of opening or configuring `path`; a missing node (or a vanished one) is worth
/// retrying, so it is `Disconnected`.
fn io_error(path: &Path, what: &str, e: io::Error) -> CaptureError {
    CaptureError::Disconnected(format!("{what} {}: {e}", path.display()))
}

/// An error of a streaming call.
fn stream_error(label: &str, e: io::Error) -> CaptureError {
    if e.kind() == io::ErrorKind::TimedOut {
        CaptureError::Timeout
    } else {
        CaptureError::Disconnected(format!("{label}: {e}"))
    }
}

/// The `/dev/video<N>` nodes, in number order.
fn video_nodes() -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir("/dev") else {
        return Vec::new();
    };
    let mut nodes: Vec<(u32, PathBuf)> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name();
            let n = name.to_str()?.strip_prefix("video")?.parse::<u32>().ok()?;
            Some((n, e.path()))
        })
        .collect();
    nodes.sort();
    nodes.into_iter().map(|(_, p)| p).collect()
}

/// The name a node's driver gives it (`/sys/class/video4linux/videoN/name`).
fn node_name(path: &Path) -> Option<String> {
    let file = path.file_name()?.to_str()?;
    let name = std::fs::read_to_string(Path::new("/sys/class/video4linux").join(file).join("name"));
    name.ok().map(|n| n.trim().to_string())
}

/// Every format × size × rate the device offers. Stepwise sizes are given as the requested size
/// when it lies on their grid (else their smallest and largest). Sizes or rates a driver cannot
/// enumerate are skipped.
///
/// # Errors
/// When the formats cannot be listed at all.
fn offered_modes(device: &Device, request: Option<ModeRequest>) -> io::Result<Vec<OfferedMode>> {
    let mut modes = Vec::new();
    for desc in device.enum_formats()? {
        let fourcc = FourCc(desc.fourcc.repr);
        let Ok(sizes) = device.enum_framesizes(desc.fourcc) else {
            continue;
        };
        for size in sizes {
            let dims: Vec<(u32, u32)> = match size.size {
                FrameSizeEnum::Discrete(d) => vec![(d.width, d.height)],
                FrameSizeEnum::Stepwise(s) => {
                    let on_grid = |v: u32, min: u32, max: u32, step: u32| {
                        v >= min && v <= max && (v - min).is_multiple_of(step.max(1))
                    };
                    match request {
                        Some(r)
                            if on_grid(r.width, s.min_width, s.max_width, s.step_width)
                                && on_grid(r.height, s.min_height, s.max_height, s.step_height) =>
                        {
                            vec![(r.width, r.height)]
                        }
                        _ => vec![(s.min_width, s.min_height), (s.max_width, s.max_height)],
                    }
                }
            };
            for (width, height) in dims {
                let rates = match device.enum_frameintervals(desc.fourcc, width, height) {
                    Ok(list) => rate_offer(list.into_iter().map(|i| i.interval)),
                    Err(_) => RateOffer::Discrete(Vec::new()),
                };
                modes.push(OfferedMode {
                    fourcc,
                    width,
                    height,
                    rates,
                });
            }
        }
    }
    Ok(modes)
}

/// The rates of a node's interval list: discrete intervals as they are, a stepwise or
/// continuous range as `[1 / max interval, 1 / min interval]`.
fn rate_offer(intervals: impl Iterator<Item = FrameIntervalEnum>) -> RateOffer {
    let fract = |f: Fraction| FrameInterval {
        numerator: f.numerator,
        denominator: f.denominator,
    };
    let mut discrete = Vec::new();
    for interval in intervals {
        match interval {
            FrameIntervalEnum::Discrete(f) => discrete.push(fract(f)),
            FrameIntervalEnum::Stepwise(s) => {
                return RateOffer::Range {
                    min_fps: fract(s.max).fps(),
                    max_fps: fract(s.min).fps(),
                };
            }
        }
    }
    RateOffer::Discrete(discrete)
}

/// One V4L2 node as `icaps devices` lists it.
#[derive(Debug, Clone, PartialEq)]
pub struct V4lDeviceInfo {
    pub path: PathBuf,
    /// The card name (`Intel(R) RealSense(TM) Depth Camera 435`).
    pub name: String,
    pub driver: String,
    /// Its 16-bit depth modes (Z16, Y16), with their rates.
    pub depth_modes: Vec<OfferedMode>,
    /// Why the node could not be queried, if it could not (busy, no permission).
    pub error: Option<String>,
}

/// Every V4L2 node with its name, driver and 16-bit depth modes. Nodes that cannot be opened are
/// listed with the reason. No node attached: an empty list.
pub fn list_devices() -> Vec<V4lDeviceInfo> {
    video_nodes()
        .into_iter()
        .map(|path| {
            let name = node_name(&path).unwrap_or_default();
            let queried = Device::with_path(&path).and_then(|device| {
                let caps = device.query_caps()?;
                let modes = offered_modes(&device, None).unwrap_or_default();
                Ok((caps, modes))
            });
            match queried {
                Ok((caps, modes)) => V4lDeviceInfo {
                    path,
                    name: if caps.card.is_empty() {
                        name
                    } else {
                        caps.card
                    },
                    driver: caps.driver,
                    depth_modes: modes
                        .into_iter()
                        .filter(|m| DepthPixelFormat::from_fourcc(m.fourcc).is_some())
                        .collect(),
                    error: None,
                },
                Err(e) => V4lDeviceInfo {
                    path,
                    name,
                    driver: String::new(),
                    depth_modes: Vec::new(),
                    error: Some(e.to_string()),
                },
            }
        })
        .collect()
}

/// A V4L2 depth camera as a [`DepthSource`](super::DepthSource) (see the module doc).
pub type V4lSource = LiveSource<V4lCapture>;

/// Open `target` (`/dev/video2`, or a name substring) at the camera file's size and
/// `device.fps`, with `device.buffers` mmap buffers, and start streaming.
///
/// # Errors
/// [`SourceError::Device`] naming the device: it cannot be opened (a missing path is
/// named), it offers no 16-bit depth mode at the size (the error lists what it offers), or
/// it does not start.
pub fn open(
    target: &str,
    camera: CameraConfig,
    device: DeviceConfig,
) -> Result<V4lSource, SourceError> {
    let capture = V4lCapture::new(target, device.buffers);
    LiveSource::new(capture, camera, device)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nocs() -> CameraConfig {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware_config/cameras/nocs_real275.toml");
        CameraConfig::load(&path).unwrap()
    }

    #[test]
    fn a_missing_device_path_is_an_error_naming_it() {
        let path = "/dev/video-icaps-missing-42";
        let err = open(path, nocs(), DeviceConfig::default()).err().unwrap();
        assert!(!err.is_transient());
        let msg = err.to_string();
        assert!(msg.starts_with(path), "{msg}");
        assert!(msg.contains("cannot open"), "{msg}");
        // Through the spec string, as `icaps track --source` opens it.
        let err = super::super::open_live(&format!("v4l:{path}"), nocs(), &DeviceConfig::default())
            .err()
            .unwrap();
        assert!(err.to_string().contains(path), "{err}");
    }

    #[test]
    fn a_missing_device_name_says_so() {
        let err = open("NoSuchCamera-icaps", nocs(), DeviceConfig::default())
            .err()
            .unwrap();
        let msg = err.to_string();
        assert!(
            msg.contains("no V4L2 device whose name contains `NoSuchCamera-icaps`"),
            "{msg}"
        );
    }

    #[test]
    fn listing_without_devices_is_empty_not_an_error() {
        // Whatever is attached, every listed node is a /dev/video<N> path.
        for d in list_devices() {
            assert!(d.path.to_string_lossy().starts_with("/dev/video"), "{d:?}");
        }
    }

    #[test]
    fn interval_lists_become_rate_offers() {
        let list = [
            FrameIntervalEnum::Discrete(Fraction::new(1, 30)),
            FrameIntervalEnum::Discrete(Fraction::new(1, 15)),
        ];
        assert_eq!(
            rate_offer(list.into_iter()),
            RateOffer::Discrete(vec![
                FrameInterval {
                    numerator: 1,
                    denominator: 30
                },
                FrameInterval {
                    numerator: 1,
                    denominator: 15
                }
            ])
        );
        let range = [FrameIntervalEnum::Stepwise(v4l::frameinterval::Stepwise {
            min: Fraction::new(1, 90),
            max: Fraction::new(1, 6),
            step: Fraction::new(1, 1),
        })];
        assert_eq!(
            rate_offer(range.into_iter()),
            RateOffer::Range {
                min_fps: 6.0,
                max_fps: 90.0
            }
        );
    }
}
