//! What the recorded-stream sources ([`super::tum`], [`super::bop`], [`super::raw`]) share: the
//! depth unit conversion to millimetres, reading a 16-bit depth PNG so that a bad frame
//! (transient) is told from a recording of the wrong size (fatal), and camera files.

use super::SourceError;
use crate::dataset::{DatasetError, png};
use crate::frame::{DepthFrame, NO_DETECTION};
use crate::geometry::Intrinsics;
use image::ColorType;
use std::path::Path;

/// Nominal rate assumed for a recording whose rate cannot be told (one frame, no spacing), Hz.
pub(crate) const FALLBACK_RATE_HZ: f32 = 30.0;

/// How a recording's raw depth values map to millimetres: `mm = raw · mm_per_unit`, rounded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthScale {
    /// Millimetres per raw unit (TUM: 0.2, i.e. 5000 units per metre; BOP: `depth_scale`).
    pub mm_per_unit: f64,
}

impl DepthScale {
    /// Raw values are millimetres.
    pub const MILLIMETRES: DepthScale = DepthScale { mm_per_unit: 1.0 };

    /// A scale of `units_per_m` raw units per metre (TUM: 5000).
    pub fn per_metre(units_per_m: f64) -> DepthScale {
        DepthScale {
            mm_per_unit: 1000.0 / units_per_m,
        }
    }

    /// Whether the scale is a positive finite number.
    pub fn is_valid(self) -> bool {
        self.mm_per_unit.is_finite() && self.mm_per_unit > 0.0
    }

    /// A raw value in millimetres; 0 stays 0 (no data), and a depth beyond 65535 mm becomes 0
    /// (no data: it cannot be stored). Allocation-free.
    #[inline]
    pub fn to_mm(self, raw: u16) -> u16 {
        if self.mm_per_unit == 1.0 {
            return raw;
        }
        let mm = (raw as f64 * self.mm_per_unit).round();
        if mm > u16::MAX as f64 { 0 } else { mm as u16 }
    }

    /// The raw value of `mm` millimetres, `None` when it does not fit 16 bits (the writers store
    /// such pixels as 0, no data). `to_mm(from_mm(mm)) == mm` whenever `1 / mm_per_unit` is an
    /// integer (TUM's 5000 per metre, BOP's 0.1 or 1 mm).
    #[inline]
    pub fn from_mm(self, mm: u16) -> Option<u16> {
        if self.mm_per_unit == 1.0 {
            return Some(mm);
        }
        let raw = (mm as f64 / self.mm_per_unit).round();
        (raw <= u16::MAX as f64).then_some(raw as u16)
    }
}

/// Decode the 16-bit depth PNG at `path` (into `bytes`, reused) and convert it into `frame`'s
/// depth. The frame is changed only on success.
///
/// # Errors
/// [`SourceError::BadFrame`] (transient) for a missing, truncated or corrupt PNG or one that is
/// not 16-bit grey; [`SourceError::Recording`] (fatal) for an image whose size is not the
/// stream's: every later frame would be wrong too.
pub(crate) fn read_depth_png(
    path: &Path,
    index: u64,
    scale: DepthScale,
    bytes: &mut Vec<u8>,
    frame: &mut DepthFrame,
) -> Result<(), SourceError> {
    let bad = |source| SourceError::BadFrame {
        frame: index,
        source,
    };
    let d = png::decode(path, "depth image", bytes).map_err(bad)?;
    if d.color != ColorType::L16 {
        return Err(bad(DatasetError::invalid(
            path,
            format!(
                "depth image must be a 16-bit grey PNG, found {}",
                png::describe(d.color)
            ),
        )));
    }
    if (d.width, d.height) != (frame.width(), frame.height()) {
        return Err(SourceError::Recording(DatasetError::invalid(
            path,
            format!(
                "frame {index}: image is {}×{}, the stream is {}×{}",
                d.width,
                d.height,
                frame.width(),
                frame.height()
            ),
        )));
    }
    for (out, b) in frame.depth_mm_mut().iter_mut().zip(bytes.chunks_exact(2)) {
        *out = scale.to_mm(u16::from_ne_bytes([b[0], b[1]]));
    }
    Ok(())
}

/// Read only the header of a PNG: its size, pixels.
///
/// # Errors
/// `Missing` or `Invalid` (naming the file) when it cannot be opened or is not a PNG.
pub(crate) fn png_size(path: &Path) -> Result<(u32, u32), DatasetError> {
    use image::ImageDecoder;
    let file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e, "depth image"))?;
    let decoder = image::codecs::png::PngDecoder::new(std::io::BufReader::new(file))
        .map_err(|e| DatasetError::invalid(path, format!("corrupt PNG header: {e}")))?;
    Ok(decoder.dimensions())
}

/// A frame without detections: the detection mask all [`NO_DETECTION`], no detections.
/// Allocation-free.
pub(crate) fn clear_detections(frame: &mut DepthFrame) {
    frame.detection_mask_mut().fill(NO_DETECTION);
    frame.reset_detections();
}

/// Finish a depth-only recorded frame whose depth is in `frame`: no detections, its index,
/// time and name (`<stream>/<index>`), the capture time since `start`; then wait until
/// `pacer` says it is due. Allocation-free.
pub(crate) fn release_depth_frame(
    frame: &mut DepthFrame,
    index: u64,
    timestamp_s: f64,
    stream: &str,
    start: std::time::Instant,
    pacer: &mut super::Pacer,
) -> super::SourceStatus {
    clear_detections(frame);
    frame.index = index;
    frame.timestamp_s = timestamp_s;
    frame.set_name(format_args!("{stream}/{index:04}"));
    frame.capture_ms = (start.elapsed().as_secs_f64() * 1e3) as f32;
    pacer.wait_until_due(timestamp_s);
    super::SourceStatus::Frame
}

/// The nominal rate of a stream from its timestamps: one over the median spacing of successive
/// frames (robust to dropped frames), [`FALLBACK_RATE_HZ`] when there are fewer than two.
pub(crate) fn rate_from_timestamps(timestamps_s: impl Iterator<Item = f64>) -> f32 {
    let t: Vec<f64> = timestamps_s.collect();
    let mut dt: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    if dt.is_empty() {
        return FALLBACK_RATE_HZ;
    }
    dt.sort_by(f64::total_cmp);
    (1.0 / dt[dt.len() / 2]) as f32
}

/// The text of a camera file in the `firmware_config/cameras/*.toml` format (what
/// [`crate::source::camera::CameraConfig::load`] reads), with `comment` as its first lines.
pub fn camera_file_text(k: &Intrinsics, depth_unit_mm: f64, comment: &str) -> String {
    let mut text: String = comment.lines().map(|l| format!("# {l}\n")).collect();
    // `{:?}` prints the shortest representation that reads back to the same value, always with
    // a decimal point or exponent (TOML floats).
    text.push_str(&format!(
        "fx = {:?}\nfy = {:?}\ncx = {:?}\ncy = {:?}\nwidth_px = {}\nheight_px = {}\n\
         depth_unit_mm = {:?}\n",
        k.fx, k.fy, k.cx, k.cy, k.width, k.height, depth_unit_mm
    ));
    text
}

/// Write [`camera_file_text`] to `path`.
///
/// # Errors
/// `Io` naming the file.
pub fn write_camera_file(
    path: &Path,
    k: &Intrinsics,
    depth_unit_mm: f64,
    comment: &str,
) -> Result<(), DatasetError> {
    std::fs::write(path, camera_file_text(k, depth_unit_mm, comment))
        .map_err(|e| DatasetError::io(path, e, "camera file"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::camera::CameraConfig;

    #[test]
    fn depth_scales_round_trip_every_millimetre_that_fits() {
        let tum = DepthScale::per_metre(5000.0);
        for mm in 0..=13_107u16 {
            let raw = tum.from_mm(mm).unwrap();
            assert_eq!(raw, mm * 5);
            assert_eq!(tum.to_mm(raw), mm);
        }
        assert_eq!(tum.from_mm(13_108), None, "13.108 m × 5000 > 65535");
        let bop = DepthScale { mm_per_unit: 0.1 };
        for mm in 0..=6553u16 {
            assert_eq!(bop.to_mm(bop.from_mm(mm).unwrap()), mm);
        }
        let coarse = DepthScale { mm_per_unit: 2.0 };
        assert_eq!(coarse.to_mm(40_000), 0, "80 m does not fit: no data");
        assert_eq!(DepthScale::MILLIMETRES.to_mm(65_535), 65_535);
    }

    #[test]
    fn rate_is_the_median_spacing() {
        // 30 Hz with one dropped frame: the median ignores the gap.
        let t = [0.0, 1.0 / 30.0, 2.0 / 30.0, 4.0 / 30.0, 5.0 / 30.0];
        assert!((rate_from_timestamps(t.into_iter()) - 30.0).abs() < 1e-3);
        assert_eq!(rate_from_timestamps([1.0].into_iter()), FALLBACK_RATE_HZ);
    }

    #[test]
    fn camera_files_read_back_exactly() {
        let k = Intrinsics::NOCS_REAL.crop(0.0, 0.0, 2.0, 320, 240);
        let text = camera_file_text(&k, 0.2, "written by a test\nsecond line");
        assert!(
            text.starts_with("# written by a test\n# second line\n"),
            "{text}"
        );
        let c = CameraConfig::from_toml(&text, Path::new("test.toml")).unwrap();
        assert_eq!(c.intrinsics, k);
        assert_eq!(c.depth_unit_m, 0.2 / 1000.0);
    }
}
