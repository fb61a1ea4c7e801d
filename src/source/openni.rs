//! OpenNI2 depth devices and `.oni` recordings (feature `openni`): [`OniCapture`] over the
//! OpenNI2 C API (Debian `libopenni2-dev`, through the raw `openni2-sys` bindings), and
//! [`OpenNiSource`], it behind the [`LiveSource`] retry and reconnect policy.
//! [`list_devices`] is what `icaps devices` prints.
//!
//! The `openni2` crate (0.4) was not used: its frame access asserts (panics) on a size
//! mismatch, its reads have no timeout, its stream borrows its device (no owned, `Send` pair for
//! the capture thread). This module is the small FFI layer instead; every `unsafe` block states
//! why it is sound. Invariants: a handle is non-null from a successful `oni*Open`/`Create` until
//! the one place it is closed ([`OniCapture::stop`]); a frame pointer is non-null from a
//! successful `oniStreamReadFrame` until its one `oniFrameRelease`; the bytes handed out borrow
//! `&self`, so they cannot outlive the frame.
//!
//! OpenNI2 pixel formats carry their unit (`DEPTH_1_MM`, `DEPTH_100_UM`), so the stream's unit
//! overrides the camera file's `depth_unit_mm`. A recording plays at its recorded rate, once.

use super::SourceError;
use super::depth_format::{ModeRequest, RawLayout};
use super::live::{Capture, CaptureError, LiveSource, RawBuffer, StreamFormat};
use crate::source::{camera::CameraConfig, device::DeviceConfig};
use openni2_sys as oni;
use std::ffi::{CStr, CString, c_char, c_int, c_void};
use std::path::Path;
use std::sync::OnceLock;
use std::time::Duration;

/// OpenNI2 API version asked for: 2.2 (`major · 1000 + minor`), Debian's 2.2.0.33.
const API_VERSION: c_int = 2 * 1000 + 2;

/// The library's initialisation, once per process (it is never shut down: the library's
/// threads and drivers live until exit, and a shutdown would invalidate other sources' handles).
static INIT: OnceLock<Result<(), String>> = OnceLock::new();

/// Initialise OpenNI2 (once).
///
/// # Errors
/// The library's message when it cannot initialise (no drivers found, wrong version).
pub fn init() -> Result<(), String> {
    INIT.get_or_init(|| {
        // SAFETY: takes an integer, no pointers; the library serialises its own initialisation.
        let status = unsafe { oni::oniInitialize(API_VERSION) };
        check(status, "OpenNI2 initialisation")
    })
    .clone()
}

/// The library's last error message for this thread.
fn extended_error() -> String {
    // SAFETY: returns a pointer to a NUL-terminated buffer owned by the library (thread-local,
    // valid until the next OpenNI2 call on this thread); it is copied out at once, and a null
    // pointer is checked for.
    unsafe {
        let p = oni::oniGetExtendedError();
        if p.is_null() {
            String::new()
        } else {
            CStr::from_ptr(p).to_string_lossy().trim().to_string()
        }
    }
}

/// `Ok` for `ONI_STATUS_OK`, else `what` with the status name and the library's message.
fn check(status: oni::OniStatus, what: &str) -> Result<(), String> {
    if status == oni::ONI_STATUS_OK {
        return Ok(());
    }
    let name = match status {
        oni::ONI_STATUS_ERROR => "error",
        oni::ONI_STATUS_NOT_IMPLEMENTED => "not implemented",
        oni::ONI_STATUS_NOT_SUPPORTED => "not supported",
        oni::ONI_STATUS_BAD_PARAMETER => "bad parameter",
        oni::ONI_STATUS_OUT_OF_FLOW => "out of flow",
        oni::ONI_STATUS_NO_DEVICE => "no device",
        oni::ONI_STATUS_TIME_OUT => "timeout",
        _ => "unknown status",
    };
    let detail = extended_error();
    Err(if detail.is_empty() {
        format!("{what} failed ({name})")
    } else {
        format!("{what} failed ({name}): {detail}")
    })
}

/// A fixed `char` array of the C API as a string (up to its first NUL).
fn c_text(chars: &[c_char]) -> String {
    let bytes: Vec<u8> = chars
        .iter()
        .take_while(|&&c| c != 0)
        .map(|&c| c as u8)
        .collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

/// One depth video mode of an OpenNI2 sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OniMode {
    /// `ONI_PIXEL_FORMAT_*`.
    pub pixel_format: i32,
    pub width: u32,
    pub height: u32,
    pub fps: u32,
}

impl OniMode {
    fn from_raw(m: &oni::OniVideoMode) -> OniMode {
        OniMode {
            pixel_format: m.pixelFormat,
            width: m.resolutionX.max(0) as u32,
            height: m.resolutionY.max(0) as u32,
            fps: m.fps.max(0) as u32,
        }
    }

    /// Metres per raw value of a depth format (`None` for others).
    pub fn unit_m(&self) -> Option<f32> {
        match self.pixel_format {
            oni::ONI_PIXEL_FORMAT_DEPTH_1_MM => Some(0.001),
            oni::ONI_PIXEL_FORMAT_DEPTH_100_UM => Some(0.0001),
            _ => None,
        }
    }

    /// The format's name (`DEPTH_1_MM`).
    pub fn pixel_name(&self) -> &'static str {
        match self.pixel_format {
            oni::ONI_PIXEL_FORMAT_DEPTH_1_MM => "DEPTH_1_MM",
            oni::ONI_PIXEL_FORMAT_DEPTH_100_UM => "DEPTH_100_UM",
            oni::ONI_PIXEL_FORMAT_SHIFT_9_2 => "SHIFT_9_2",
            oni::ONI_PIXEL_FORMAT_SHIFT_9_3 => "SHIFT_9_3",
            oni::ONI_PIXEL_FORMAT_GRAY16 => "GRAY16",
            _ => "not a depth format",
        }
    }
}

impl std::fmt::Display for OniMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} {}×{} @ {} fps",
            self.pixel_name(),
            self.width,
            self.height,
            self.fps
        )
    }
}

/// Pick a depth mode: the exact requested size, `DEPTH_1_MM` before `DEPTH_100_UM` (65 m of
/// range instead of 6.5 m), then the rate closest to the request (the higher on a tie), as
/// [`super::depth_format::negotiate`] does for V4L2.
///
/// # Errors
/// A message listing every offered mode when none is a depth mode at the size.
pub fn choose_mode(modes: &[OniMode], request: ModeRequest) -> Result<OniMode, String> {
    for format in [
        oni::ONI_PIXEL_FORMAT_DEPTH_1_MM,
        oni::ONI_PIXEL_FORMAT_DEPTH_100_UM,
    ] {
        let best = modes
            .iter()
            .filter(|m| {
                m.pixel_format == format
                    && (m.width, m.height) == (request.width, request.height)
                    && m.fps > 0
            })
            .min_by(|a, b| {
                let da = (a.fps as f32 - request.fps).abs();
                let db = (b.fps as f32 - request.fps).abs();
                da.total_cmp(&db).then(b.fps.cmp(&a.fps))
            });
        if let Some(m) = best {
            return Ok(*m);
        }
    }
    let offered: Vec<String> = modes.iter().map(ToString::to_string).collect();
    Err(format!(
        "no depth mode (DEPTH_1_MM or DEPTH_100_UM) at {}×{}; the sensor offers: {}",
        request.width,
        request.height,
        if offered.is_empty() {
            "nothing".to_string()
        } else {
            offered.join("; ")
        }
    ))
}

/// An open device and its depth stream. Not `Sync`; moved to the capture thread whole.
struct Handles {
    device: oni::OniDeviceHandle,
    stream: oni::OniStreamHandle,
    /// The frame handed out by the last `next_buffer`, released at the next one or at stop.
    frame: *mut oni::OniFrame,
}

// SAFETY: the handles are opaque pointers to objects the library owns and locks internally
// (its drivers deliver frames on their own threads); `Handles` is only used through `&mut` of
// one `OniCapture` at a time, so moving it to another thread is sound.
unsafe impl Send for Handles {}

impl Handles {
    /// Release the frame, stop and destroy the stream, close the device. Idempotent.
    fn close(&mut self) {
        // SAFETY: each pointer is either null (skipped) or valid per the module invariants,
        // and is nulled right after its one release, so nothing is released twice.
        unsafe {
            if !self.frame.is_null() {
                oni::oniFrameRelease(self.frame);
                self.frame = std::ptr::null_mut();
            }
            if !self.stream.is_null() {
                oni::oniStreamStop(self.stream);
                oni::oniStreamDestroy(self.stream);
                self.stream = std::ptr::null_mut();
            }
            if !self.device.is_null() {
                oni::oniDeviceClose(self.device);
                self.device = std::ptr::null_mut();
            }
        }
    }
}

impl Drop for Handles {
    fn drop(&mut self) {
        self.close();
    }
}

/// The attached devices, without their modes.
///
/// # Errors
/// When the library does not initialise or cannot list.
fn device_infos() -> Result<Vec<OpenNiDeviceInfo>, String> {
    init()?;
    let mut list: *mut oni::OniDeviceInfo = std::ptr::null_mut();
    let mut count: c_int = 0;
    // SAFETY: both out-parameters point to live locals.
    let status = unsafe { oni::oniGetDeviceList(&mut list, &mut count) };
    check(status, "listing OpenNI2 devices")?;
    if list.is_null() {
        return Ok(Vec::new());
    }
    let infos = if count > 0 {
        // SAFETY: on success the library returns `count` contiguous infos at `list`, valid
        // until `oniReleaseDeviceList`; they are copied out before the release below.
        let slice = unsafe { std::slice::from_raw_parts(list, count as usize) };
        slice
            .iter()
            .map(|i| OpenNiDeviceInfo {
                uri: c_text(&i.uri),
                vendor: c_text(&i.vendor),
                name: c_text(&i.name),
                usb_vendor_id: i.usbVendorId,
                usb_product_id: i.usbProductId,
                depth_modes: Vec::new(),
            })
            .collect()
    } else {
        Vec::new()
    };
    // SAFETY: `list` came from `oniGetDeviceList` and is released once.
    unsafe { oni::oniReleaseDeviceList(list) };
    Ok(infos)
}

/// The depth modes of an open device's depth sensor (empty when it has none).
fn depth_modes(device: oni::OniDeviceHandle) -> Vec<OniMode> {
    // SAFETY: `device` is a valid open handle (caller); the returned info is owned by the
    // library and valid while the device is open; it is copied out at once, with both pointers
    // checked for null.
    unsafe {
        let info = oni::oniDeviceGetSensorInfo(device, oni::ONI_SENSOR_DEPTH);
        if info.is_null() {
            return Vec::new();
        }
        let info = &*info;
        if info.pSupportedVideoModes.is_null() || info.numSupportedVideoModes <= 0 {
            return Vec::new();
        }
        std::slice::from_raw_parts(
            info.pSupportedVideoModes,
            info.numSupportedVideoModes as usize,
        )
        .iter()
        .map(OniMode::from_raw)
        .collect()
    }
}

/// Open a device by URI (`None`: the first one).
fn open_device(uri: Option<&CString>) -> Result<oni::OniDeviceHandle, String> {
    let mut device: oni::OniDeviceHandle = std::ptr::null_mut();
    let uri_ptr = uri.map_or(std::ptr::null(), |u| u.as_ptr());
    // SAFETY: `uri_ptr` is null (any device) or a NUL-terminated string alive for the call;
    // the out-parameter points to a live local.
    let status = unsafe { oni::oniDeviceOpen(uri_ptr, &mut device) };
    check(status, "opening the device")?;
    if device.is_null() {
        return Err("opening the device returned no handle".to_string());
    }
    Ok(device)
}

/// What an [`OniCapture`] opens.
#[derive(Debug, Clone, PartialEq)]
enum Target {
    /// The first device OpenNI2 finds.
    First,
    /// A device by URI.
    Uri(String),
    /// A `.oni` recording.
    File(String),
}

/// An OpenNI2 device or recording, opened on demand ([`Capture::open`]).
pub struct OniCapture {
    target: Target,
    label: String,
    handles: Option<Handles>,
    format: Option<StreamFormat>,
    /// Index of the last frame read, and the recording's frame count (recordings only).
    last_index: i64,
    frames_in_file: Option<i64>,
}

impl OniCapture {
    /// A capture of `target`: empty for the first device, a path ending in `.oni` for a
    /// recording, else a device URI (as `icaps devices` lists them). Nothing is opened yet.
    pub fn new(target: &str) -> OniCapture {
        let target = if target.is_empty() {
            Target::First
        } else if target.to_ascii_lowercase().ends_with(".oni") {
            Target::File(target.to_string())
        } else {
            Target::Uri(target.to_string())
        };
        let label = match &target {
            Target::First => "openni (first device)".to_string(),
            Target::Uri(u) => format!("openni device {u}"),
            Target::File(f) => f.clone(),
        };
        OniCapture {
            target,
            label,
            handles: None,
            format: None,
            last_index: -1,
            frames_in_file: None,
        }
    }

    fn open_handles(
        &mut self,
        request: ModeRequest,
    ) -> Result<(Handles, StreamFormat), CaptureError> {
        init().map_err(CaptureError::Unsupported)?;
        let uri = match &self.target {
            Target::First => {
                let n = device_infos().map_err(CaptureError::Disconnected)?.len();
                if n == 0 {
                    return Err(CaptureError::Disconnected(
                        "no OpenNI2 device attached (OpenNI2 found 0 devices; check the USB \
                         connection and permissions, or play a recording with openni:FILE.oni)"
                            .to_string(),
                    ));
                }
                None
            }
            Target::Uri(u) => Some(u.clone()),
            Target::File(f) => {
                if !Path::new(f).is_file() {
                    return Err(CaptureError::Unsupported(format!("{f}: no such recording")));
                }
                Some(f.clone())
            }
        };
        let uri = uri
            .map(|u| {
                CString::new(u.clone())
                    .map_err(|_| CaptureError::Unsupported(format!("`{u}` contains a NUL byte")))
            })
            .transpose()?;
        let device = open_device(uri.as_ref()).map_err(CaptureError::Disconnected)?;
        let mut handles = Handles {
            device,
            stream: std::ptr::null_mut(),
            frame: std::ptr::null_mut(),
        };
        let is_file = matches!(self.target, Target::File(_));
        if is_file {
            let off: c_int = 0;
            // SAFETY: a valid device handle; the value is a live `c_int` of the size passed.
            // Repeat off: a recording plays once, then the source reports its end. A driver
            // without the property keeps its default (the status is ignored on purpose).
            unsafe {
                oni::oniDeviceSetProperty(
                    handles.device,
                    oni::ONI_DEVICE_PROPERTY_PLAYBACK_REPEAT_ENABLED,
                    &off as *const c_int as *const c_void,
                    std::mem::size_of::<c_int>() as c_int,
                );
            }
        }
        let modes = depth_modes(handles.device);
        // SAFETY: a valid device handle; the out-parameter points into `handles`, which closes
        // the stream if anything below fails.
        let status = unsafe {
            oni::oniDeviceCreateStream(handles.device, oni::ONI_SENSOR_DEPTH, &mut handles.stream)
        };
        check(status, "creating the depth stream").map_err(CaptureError::Unsupported)?;
        if handles.stream.is_null() {
            return Err(CaptureError::Unsupported("no depth stream".to_string()));
        }
        if !is_file {
            let mode = choose_mode(&modes, request).map_err(CaptureError::Unsupported)?;
            let raw = oni::OniVideoMode {
                pixelFormat: mode.pixel_format,
                resolutionX: mode.width as c_int,
                resolutionY: mode.height as c_int,
                fps: mode.fps as c_int,
            };
            // SAFETY: a valid stream handle; the value is a live `OniVideoMode` of the size passed.
            let status = unsafe {
                oni::oniStreamSetProperty(
                    handles.stream,
                    oni::ONI_STREAM_PROPERTY_VIDEO_MODE,
                    &raw as *const oni::OniVideoMode as *const c_void,
                    std::mem::size_of::<oni::OniVideoMode>() as c_int,
                )
            };
            check(status, &format!("setting {mode}")).map_err(CaptureError::Unsupported)?;
        }
        let mut raw = oni::OniVideoMode {
            pixelFormat: 0,
            resolutionX: 0,
            resolutionY: 0,
            fps: 0,
        };
        let mut size = std::mem::size_of::<oni::OniVideoMode>() as c_int;
        // SAFETY: a valid stream handle; `raw` and `size` are live locals, `size` their size.
        let status = unsafe {
            oni::oniStreamGetProperty(
                handles.stream,
                oni::ONI_STREAM_PROPERTY_VIDEO_MODE,
                &mut raw as *mut oni::OniVideoMode as *mut c_void,
                &mut size,
            )
        };
        check(status, "reading the video mode").map_err(CaptureError::Unsupported)?;
        let mode = OniMode::from_raw(&raw);
        if mode.unit_m().is_none() {
            return Err(CaptureError::Unsupported(format!(
                "the depth stream is {mode}, not millimetres or 100 µm"
            )));
        }
        self.frames_in_file = None;
        if is_file {
            let mut n: c_int = 0;
            let mut size = std::mem::size_of::<c_int>() as c_int;
            // SAFETY: a valid stream handle; `n` and `size` are live locals.
            let status = unsafe {
                oni::oniStreamGetProperty(
                    handles.stream,
                    oni::ONI_STREAM_PROPERTY_NUMBER_OF_FRAMES,
                    &mut n as *mut c_int as *mut c_void,
                    &mut size,
                )
            };
            if status == oni::ONI_STATUS_OK && n > 0 {
                self.frames_in_file = Some(n as i64);
            }
        }
        let format = StreamFormat {
            pixel: mode.pixel_name(),
            layout: RawLayout::packed(mode.width, mode.height),
            unit_m: mode.unit_m(),
            fps: mode.fps as f32,
        };
        Ok((handles, format))
    }
}

impl Capture for OniCapture {
    fn device(&self) -> &str {
        &self.label
    }

    fn open(&mut self, request: ModeRequest) -> Result<StreamFormat, CaptureError> {
        self.stop();
        let (handles, format) = self.open_handles(request)?;
        self.handles = Some(handles);
        self.format = Some(format);
        self.last_index = -1;
        Ok(format)
    }

    fn start(&mut self) -> Result<(), CaptureError> {
        let Some(h) = &self.handles else {
            return Err(CaptureError::Disconnected("not open".to_string()));
        };
        // SAFETY: a valid stream handle (non-null while `handles` is set).
        let status = unsafe { oni::oniStreamStart(h.stream) };
        check(status, "starting the depth stream").map_err(CaptureError::Disconnected)
    }

    fn next_buffer(&mut self, timeout: Duration) -> Result<RawBuffer<'_>, CaptureError> {
        let (Some(h), Some(negotiated)) = (self.handles.as_mut(), self.format) else {
            return Err(CaptureError::Disconnected("not open".to_string()));
        };
        if !h.frame.is_null() {
            // SAFETY: the previous frame, released once and nulled (module invariants).
            unsafe { oni::oniFrameRelease(h.frame) };
            h.frame = std::ptr::null_mut();
        }
        let mut streams = [h.stream];
        let mut ready: c_int = -1;
        let timeout_ms = timeout.as_millis().min(i32::MAX as u128) as c_int;
        // SAFETY: `streams` holds one valid stream handle and its length is passed; `ready` is
        // a live local.
        let status =
            unsafe { oni::oniWaitForAnyStream(streams.as_mut_ptr(), 1, &mut ready, timeout_ms) };
        if status == oni::ONI_STATUS_TIME_OUT {
            if let Some(n) = self.frames_in_file
                && self.last_index + 1 >= n
            {
                return Err(CaptureError::EndOfStream);
            }
            return Err(CaptureError::Timeout);
        }
        check(status, "waiting for a depth frame").map_err(CaptureError::Disconnected)?;
        let mut frame: *mut oni::OniFrame = std::ptr::null_mut();
        // SAFETY: a valid stream handle; the out-parameter points to a live local.
        let status = unsafe { oni::oniStreamReadFrame(h.stream, &mut frame) };
        check(status, "reading a depth frame").map_err(CaptureError::Disconnected)?;
        if frame.is_null() {
            return Err(CaptureError::Disconnected(
                "reading a depth frame returned no frame".to_string(),
            ));
        }
        h.frame = frame;
        // SAFETY: `frame` is valid until its release at the next call or at stop; the struct
        // is copied out, and its data (`dataSize` bytes at `data`, checked for null and a
        // negative size) is borrowed for the lifetime of `&mut self`, which ends before the
        // release can happen.
        let (info, bytes) = unsafe {
            let info = *frame;
            let bytes: &[u8] = if info.data.is_null() || info.dataSize <= 0 {
                &[]
            } else {
                std::slice::from_raw_parts(info.data as *const u8, info.dataSize as usize)
            };
            (info, bytes)
        };
        self.last_index = info.frameIndex as i64;
        let mode = OniMode::from_raw(&info.videoMode);
        let width = info.width.max(0) as u32;
        let height = info.height.max(0) as u32;
        let stride = info.stride.max(0) as usize;
        let format = StreamFormat {
            pixel: mode.pixel_name(),
            layout: RawLayout {
                width,
                height,
                bytes_per_line: if stride == 0 {
                    2 * width as usize
                } else {
                    stride
                },
            },
            unit_m: mode.unit_m(),
            fps: mode.fps as f32,
        };
        // A stream whose mode is the negotiated one is reported in exactly that format, so
        // that only a real change (size, stride, unit) triggers renegotiation.
        let format = if format.layout == negotiated.layout && format.unit_m == negotiated.unit_m {
            negotiated
        } else {
            format
        };
        Ok(RawBuffer {
            bytes,
            format,
            device_time_s: Some(info.timestamp as f64 * 1e-6),
        })
    }

    fn stop(&mut self) {
        if let Some(mut h) = self.handles.take() {
            h.close();
        }
        self.format = None;
    }
}

/// One OpenNI2 device as `icaps devices` lists it.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenNiDeviceInfo {
    /// The URI to open it by (`openni:URI`).
    pub uri: String,
    pub vendor: String,
    pub name: String,
    pub usb_vendor_id: u16,
    pub usb_product_id: u16,
    /// Its depth sensor's modes (empty when it could not be opened).
    pub depth_modes: Vec<OniMode>,
}

/// Every attached OpenNI2 device, with its depth modes (each device is opened briefly).
///
/// # Errors
/// When OpenNI2 does not initialise or cannot list devices.
pub fn list_devices() -> Result<Vec<OpenNiDeviceInfo>, String> {
    let mut infos = device_infos()?;
    for info in &mut infos {
        let opened = CString::new(info.uri.clone())
            .ok()
            .and_then(|c| open_device(Some(&c)).ok());
        if let Some(device) = opened {
            info.depth_modes = depth_modes(device);
            // SAFETY: the handle just opened, closed once.
            unsafe { oni::oniDeviceClose(device) };
        }
    }
    Ok(infos)
}

/// An OpenNI2 device or `.oni` recording as a [`DepthSource`](super::DepthSource) (see the
/// module doc).
pub type OpenNiSource = LiveSource<OniCapture>;

/// Open `target` (empty: the first device; `FILE.oni`: a recording; else a device URI) at
/// the camera file's size and `device.fps`, and start streaming.
///
/// # Errors
/// [`SourceError::Device`] naming the target: no device attached, a missing recording, no
/// depth mode at the size (the error lists the sensor's modes), or a stream of another size
/// than the camera file's.
pub fn open(
    target: &str,
    camera: CameraConfig,
    device: DeviceConfig,
) -> Result<OpenNiSource, SourceError> {
    LiveSource::new(OniCapture::new(target), camera, device)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn primesense() -> CameraConfig {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("firmware_config/cameras/primesense_640x480.toml");
        CameraConfig::load(&path).unwrap()
    }

    #[test]
    fn no_device_gives_a_clear_error() {
        init().unwrap();
        let devices = list_devices().unwrap();
        if !devices.is_empty() {
            return; // A machine with a sensor attached: nothing to check here.
        }
        let err = open("", primesense(), DeviceConfig::default())
            .err()
            .unwrap();
        assert!(!err.is_transient());
        let msg = err.to_string();
        assert!(msg.contains("no OpenNI2 device attached"), "{msg}");
        let err = super::super::open_live("openni:", primesense(), &DeviceConfig::default())
            .err()
            .unwrap();
        assert!(err.to_string().contains("0 devices"), "{err}");
    }

    #[test]
    fn a_missing_recording_or_uri_is_named() {
        let file = "/no/such/dir/take1.oni";
        let err = open(file, primesense(), DeviceConfig::default())
            .err()
            .unwrap();
        let msg = err.to_string();
        assert!(
            msg.starts_with(file) && msg.contains("no such recording"),
            "{msg}"
        );
        let err = open("1d27/0601@99/99", primesense(), DeviceConfig::default())
            .err()
            .unwrap();
        let msg = err.to_string();
        assert!(msg.starts_with("openni device 1d27/0601@99/99"), "{msg}");
        assert!(msg.contains("opening the device failed"), "{msg}");
    }

    #[test]
    fn mode_choice_prefers_millimetres_at_the_size_and_lists_the_rest() {
        let m = |pixel_format, width, height, fps| OniMode {
            pixel_format,
            width,
            height,
            fps,
        };
        let mm = oni::ONI_PIXEL_FORMAT_DEPTH_1_MM;
        let um = oni::ONI_PIXEL_FORMAT_DEPTH_100_UM;
        let modes = [
            m(um, 640, 480, 30),
            m(mm, 320, 240, 30),
            m(mm, 640, 480, 25),
            m(mm, 640, 480, 60),
        ];
        let request = ModeRequest {
            width: 640,
            height: 480,
            fps: 30.0,
        };
        assert_eq!(choose_mode(&modes, request).unwrap(), m(mm, 640, 480, 25));
        assert_eq!(
            choose_mode(&modes[..2], request).unwrap(),
            m(um, 640, 480, 30)
        );
        let err = choose_mode(&modes[1..2], request).unwrap_err();
        assert!(err.contains("DEPTH_1_MM 320×240 @ 30 fps"), "{err}");
        assert_eq!(m(um, 1, 1, 1).unit_m(), Some(0.0001));
        assert_eq!(m(oni::ONI_PIXEL_FORMAT_SHIFT_9_2, 1, 1, 1).unit_m(), None);
    }
}
