//! Raw 16-bit depth pixel formats, their conversion to millimetres, and the choice of a camera
//! mode. Pure (no device), so that everything a live source decides is unit-tested here.
//!
//! A depth camera delivers little-endian 16-bit pixels in rows of `bytes_per_line` bytes (the
//! row may be padded), in a device-specific unit: 1 mm for most V4L2 `Z16` cameras and OpenNI2's
//! `DEPTH_1_MM`, 0.1 mm for OpenNI2's `DEPTH_100_UM`, 1/8 mm for an Intel SR300. The camera file
//! (`firmware_config/cameras/*.toml`, key `depth_unit_mm`) names the unit when the stream does
//! not. [`convert_to_mm`] turns such a buffer into the frame's row-major u16 millimetres.
//!
//! [`negotiate`] picks the mode a source asks for among what a device offers; see its rules.

use std::fmt;
use std::str::FromStr;

/// A V4L2 four-character code (`Z16 `, `YUYV`), in the byte order of the kernel's
/// `v4l2_fourcc(a, b, c, d)` (`a` first).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FourCc(pub [u8; 4]);

impl FourCc {
    /// The code as the kernel's little-endian `u32` (`a | b << 8 | c << 16 | d << 24`).
    pub fn to_u32(self) -> u32 {
        u32::from_le_bytes(self.0)
    }

    /// The code of a kernel `u32`.
    pub fn from_u32(code: u32) -> FourCc {
        FourCc(code.to_le_bytes())
    }
}

impl fmt::Display for FourCc {
    /// The four characters, trailing spaces trimmed (`Z16`); a non-printable byte as `.`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let text: String = self
            .0
            .iter()
            .map(|&b| {
                if b.is_ascii_graphic() || b == b' ' {
                    b as char
                } else {
                    '.'
                }
            })
            .collect();
        f.write_str(text.trim_end())
    }
}

/// Why a four-character code could not be parsed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{text}` is not a four-character code: 1 to 4 ASCII characters, padded with spaces")]
pub struct FourCcError {
    pub text: String,
}

impl FromStr for FourCc {
    type Err = FourCcError;

    /// 1 to 4 printable ASCII characters, padded with spaces on the right (`"Z16"` is `Z16 `).
    fn from_str(s: &str) -> Result<FourCc, FourCcError> {
        let bytes = s.as_bytes();
        if bytes.is_empty() || bytes.len() > 4 || !bytes.iter().all(|b| b.is_ascii_graphic()) {
            return Err(FourCcError {
                text: s.to_string(),
            });
        }
        let mut code = [b' '; 4];
        code[..bytes.len()].copy_from_slice(bytes);
        Ok(FourCc(code))
    }
}

/// The 16-bit depth formats a live source accepts. Both are one little-endian `u16` per pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DepthPixelFormat {
    /// V4L2 `Z16 ` (`V4L2_PIX_FMT_Z16`): depth, by definition of the format.
    Z16,
    /// V4L2 `Y16 ` (`V4L2_PIX_FMT_Y16`): 16-bit greyscale. Some depth cameras deliver depth
    /// this way, but others use it for their infrared image, so it is only taken when the
    /// device has no `Z16` mode at the requested size.
    Y16,
}

impl DepthPixelFormat {
    /// Every accepted format, most preferred first (the order [`negotiate`] tries them in).
    pub const PREFERENCE: [DepthPixelFormat; 2] = [DepthPixelFormat::Z16, DepthPixelFormat::Y16];

    /// The V4L2 code of the format.
    pub fn fourcc(self) -> FourCc {
        match self {
            DepthPixelFormat::Z16 => FourCc(*b"Z16 "),
            DepthPixelFormat::Y16 => FourCc(*b"Y16 "),
        }
    }

    /// The format of a V4L2 code, if it is an accepted depth format.
    pub fn from_fourcc(code: FourCc) -> Option<DepthPixelFormat> {
        DepthPixelFormat::PREFERENCE
            .into_iter()
            .find(|f| f.fourcc() == code)
    }

    /// Bytes per pixel (2 for both).
    pub fn bytes_per_pixel(self) -> usize {
        2
    }
}

impl fmt::Display for DepthPixelFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.fourcc().fmt(f)
    }
}

/// Why a raw buffer could not be converted. Copy and allocation-free, for the hot path.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ConvertError {
    /// The buffer holds fewer bytes than the image needs (a short or corrupt frame).
    #[error(
        "raw depth buffer of {got} bytes is shorter than the {expected} bytes of a \
         {width}×{height} image with {bytes_per_line} bytes per line"
    )]
    Truncated {
        expected: usize,
        got: usize,
        width: u32,
        height: u32,
        bytes_per_line: usize,
    },
    /// The output slice is not `width × height` pixels.
    #[error("output of {got} pixels does not fit a {width}×{height} image ({expected} pixels)")]
    SizeMismatch {
        expected: usize,
        got: usize,
        width: u32,
        height: u32,
    },
    /// The row pitch is shorter than a row of 16-bit pixels.
    #[error(
        "{bytes_per_line} bytes per line is less than the {needed} bytes of a row of {width} pixels"
    )]
    Stride {
        bytes_per_line: usize,
        needed: usize,
        width: u32,
    },
    /// The depth unit is not a positive finite number of metres.
    #[error("depth unit {unit_m} m per raw value is not a positive finite number")]
    Unit { unit_m: f32 },
}

/// Layout of a raw 16-bit image: `height` rows of `width` little-endian `u16`, each row starting
/// `bytes_per_line` bytes after the previous one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawLayout {
    pub width: u32,
    pub height: u32,
    /// Row pitch in bytes, at least `2 · width` (V4L2 `bytesperline`, OpenNI2 `stride`).
    pub bytes_per_line: usize,
}

impl RawLayout {
    /// A layout with unpadded rows.
    pub fn packed(width: u32, height: u32) -> RawLayout {
        RawLayout {
            width,
            height,
            bytes_per_line: 2 * width as usize,
        }
    }

    /// Fewest bytes a buffer of this layout holds: every row but the last at full pitch, the
    /// last without its padding.
    pub fn min_bytes(&self) -> usize {
        match self.height {
            0 => 0,
            h => self.bytes_per_line * (h as usize - 1) + 2 * self.width as usize,
        }
    }
}

/// Convert a raw 16-bit depth buffer to millimetres in `out` (row-major, `width × height`).
///
/// `unit_m` is metres per raw value. A unit of exactly 1 mm copies the values; any other unit
/// scales them with rounding to the nearest millimetre, saturating at `u16::MAX` (65.5 m). A
/// raw 0 ("no data") stays 0; a non-zero value that rounds to 0 mm (below 0.5 mm, closer than any
/// depth camera measures) becomes 0 as well.
///
/// Allocation-free; called once per frame on the capture thread.
///
/// # Errors
/// [`ConvertError`] when `out` is not `width × height` long, the pitch is shorter than a row,
/// `raw` is shorter than [`RawLayout::min_bytes`] (both sizes named), or the unit is not
/// positive; `out` is left unchanged.
pub fn convert_to_mm(
    raw: &[u8],
    layout: RawLayout,
    unit_m: f32,
    out: &mut [u16],
) -> Result<(), ConvertError> {
    let RawLayout {
        width,
        height,
        bytes_per_line,
    } = layout;
    let pixels = width as usize * height as usize;
    if out.len() != pixels {
        return Err(ConvertError::SizeMismatch {
            expected: pixels,
            got: out.len(),
            width,
            height,
        });
    }
    let row_bytes = 2 * width as usize;
    if bytes_per_line < row_bytes {
        return Err(ConvertError::Stride {
            bytes_per_line,
            needed: row_bytes,
            width,
        });
    }
    if raw.len() < layout.min_bytes() {
        return Err(ConvertError::Truncated {
            expected: layout.min_bytes(),
            got: raw.len(),
            width,
            height,
            bytes_per_line,
        });
    }
    if !(unit_m.is_finite() && unit_m > 0.0) {
        return Err(ConvertError::Unit { unit_m });
    }
    if pixels == 0 {
        return Ok(());
    }
    let mm_per_unit = unit_m * 1000.0;
    // 1 mm within f32 rounding of the camera file's `depth_unit_mm / 1000`.
    let copy = (mm_per_unit - 1.0).abs() < 1e-6;
    let rows = raw
        .chunks(bytes_per_line)
        .zip(out.chunks_exact_mut(width as usize));
    for (src, dst) in rows {
        let pairs = src[..row_bytes].chunks_exact(2).zip(dst.iter_mut());
        if copy {
            for (b, d) in pairs {
                *d = u16::from_le_bytes([b[0], b[1]]);
            }
        } else {
            for (b, d) in pairs {
                let v = u16::from_le_bytes([b[0], b[1]]) as f32 * mm_per_unit;
                // `as` saturates at u16::MAX; v >= 0, so +0.5 then truncation rounds.
                *d = (v + 0.5) as u16;
            }
        }
    }
    Ok(())
}

/// A frame interval, `numerator / denominator` seconds (V4L2's `v4l2_fract`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameInterval {
    pub numerator: u32,
    pub denominator: u32,
}

impl FrameInterval {
    /// The interval of `fps` frames per second, to the microsecond.
    pub fn from_fps(fps: f32) -> FrameInterval {
        FrameInterval {
            numerator: 1_000,
            denominator: (fps * 1000.0).round().max(1.0) as u32,
        }
    }

    /// Frames per second (0 for a degenerate interval).
    pub fn fps(self) -> f32 {
        if self.numerator == 0 {
            0.0
        } else {
            self.denominator as f32 / self.numerator as f32
        }
    }
}

/// The frame rates a device offers for one format and size.
#[derive(Debug, Clone, PartialEq)]
pub enum RateOffer {
    /// A list of intervals.
    Discrete(Vec<FrameInterval>),
    /// Any rate in `[min_fps, max_fps]` (V4L2 stepwise or continuous intervals).
    Range { min_fps: f32, max_fps: f32 },
}

/// One format at one size, with its rates, as a device offers it.
#[derive(Debug, Clone, PartialEq)]
pub struct OfferedMode {
    pub fourcc: FourCc,
    pub width: u32,
    pub height: u32,
    pub rates: RateOffer,
}

impl fmt::Display for OfferedMode {
    /// `Z16 640×480 @ 30, 15 fps` or `Z16 640×480 @ 6–90 fps`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} {}×{}", self.fourcc, self.width, self.height)?;
        if matches!(&self.rates, RateOffer::Discrete(list) if list.is_empty()) {
            return f.write_str(" (no frame rate)");
        }
        f.write_str(" @ ")?;
        match &self.rates {
            RateOffer::Discrete(list) => {
                for (i, r) in list.iter().enumerate() {
                    let sep = if i == 0 { "" } else { ", " };
                    write!(f, "{sep}{}", r.fps())?;
                }
            }
            RateOffer::Range { min_fps, max_fps } => write!(f, "{min_fps}–{max_fps}")?,
        }
        f.write_str(" fps")
    }
}

/// The mode a source asks for: the camera file's image size and the configured rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModeRequest {
    pub width: u32,
    pub height: u32,
    pub fps: f32,
}

/// The mode [`negotiate`] chose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NegotiatedMode {
    pub format: DepthPixelFormat,
    pub width: u32,
    pub height: u32,
    pub interval: FrameInterval,
}

/// No offered mode fits the request. The message lists what the device offers.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "no 16-bit depth mode (Z16 or Y16) at {width}×{height}; the device offers: {}",
    offered_list(offered)
)]
pub struct NegotiationError {
    pub width: u32,
    pub height: u32,
    /// Every mode the device offers, one line each (as [`OfferedMode`] prints).
    pub offered: Vec<String>,
}

fn offered_list(offered: &[String]) -> String {
    if offered.is_empty() {
        "nothing".to_string()
    } else {
        offered.join("; ")
    }
}

/// Pick the mode to stream among `offered`.
///
/// Rules, in order:
/// 1. the size must be exactly the requested one (the intrinsics are calibrated at one size; a
///    source never rescales);
/// 2. the format is the most preferred of [`DepthPixelFormat::PREFERENCE`] offered at that
///    size: `Z16` (depth by definition) before `Y16` (which some cameras use for infrared), even
///    at a rate further from the request;
/// 3. the rate is the offered one closest to the request (a range containing the request gives
///    it exactly), the higher one on a tie.
///
/// # Errors
/// [`NegotiationError`] listing every offered mode when no accepted format is offered at the
/// requested size with at least one rate.
pub fn negotiate(
    offered: &[OfferedMode],
    request: ModeRequest,
) -> Result<NegotiatedMode, NegotiationError> {
    for format in DepthPixelFormat::PREFERENCE {
        let mut best: Option<(f32, FrameInterval)> = None;
        let at_size = offered.iter().filter(|m| {
            m.fourcc == format.fourcc() && m.width == request.width && m.height == request.height
        });
        for mode in at_size {
            for candidate in rate_candidates(&mode.rates, request.fps) {
                let distance = (candidate.fps() - request.fps).abs();
                let better = match best {
                    None => true,
                    Some((d, current)) => {
                        distance < d || (distance == d && candidate.fps() > current.fps())
                    }
                };
                if better {
                    best = Some((distance, candidate));
                }
            }
        }
        // The device's own fraction is kept (1001/30000 for "30 fps" on an NTSC-rate camera).
        if let Some((_, interval)) = best {
            return Ok(NegotiatedMode {
                format,
                width: request.width,
                height: request.height,
                interval,
            });
        }
    }
    Err(NegotiationError {
        width: request.width,
        height: request.height,
        offered: offered.iter().map(ToString::to_string).collect(),
    })
}

/// The intervals of `rates` worth comparing for a request of `fps`: every listed one, or for a
/// range the requested rate clamped into it.
fn rate_candidates(rates: &RateOffer, fps: f32) -> Vec<FrameInterval> {
    match rates {
        RateOffer::Discrete(list) => list.iter().copied().filter(|r| r.fps() > 0.0).collect(),
        RateOffer::Range { min_fps, max_fps } if min_fps <= max_fps && *max_fps > 0.0 => {
            vec![FrameInterval::from_fps(fps.clamp(*min_fps, *max_fps))]
        }
        RateOffer::Range { .. } => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn le(values: &[u16]) -> Vec<u8> {
        values.iter().flat_map(|v| v.to_le_bytes()).collect()
    }

    #[test]
    fn fourcc_parses_prints_and_matches_the_kernel_codes() {
        let z16: FourCc = "Z16".parse().unwrap();
        assert_eq!(z16, FourCc(*b"Z16 "));
        assert_eq!(z16.to_string(), "Z16");
        // v4l2_fourcc('Z', '1', '6', ' ') from videodev2.h.
        assert_eq!(z16.to_u32(), 0x2036_315A);
        assert_eq!(FourCc::from_u32(0x2036_315A), z16);
        assert_eq!("YUYV".parse::<FourCc>().unwrap().to_string(), "YUYV");
        assert_eq!(FourCc([b'Y', 0, 1, b' ']).to_string(), "Y..");
        for bad in ["", "Z16  X", "Z 16", "Zé"] {
            assert!(bad.parse::<FourCc>().is_err(), "{bad:?}");
        }
        assert_eq!(
            DepthPixelFormat::from_fourcc(FourCc(*b"Y16 ")),
            Some(DepthPixelFormat::Y16)
        );
        assert_eq!(DepthPixelFormat::from_fourcc(FourCc(*b"YUYV")), None);
    }

    #[test]
    fn one_millimetre_units_copy_and_others_scale() {
        let raw = le(&[0, 1, 1234, 65535]);
        let layout = RawLayout::packed(2, 2);
        let mut out = [7u16; 4];
        convert_to_mm(&raw, layout, 0.001, &mut out).unwrap();
        assert_eq!(out, [0, 1, 1234, 65535]);
        // 0.1 mm (OpenNI2 DEPTH_100_UM): 12346 → 1234.6 → 1235, 4 → 0.4 → 0 (no data).
        let raw = le(&[0, 4, 12346, 65534]);
        convert_to_mm(&raw, layout, 0.0001, &mut out).unwrap();
        assert_eq!(out, [0, 0, 1235, 6553]);
        // 1/8 mm (SR300): 8 → 1, 8005 → 1000.6 → 1001, 65535 → 8191.9 → 8192.
        let raw = le(&[0, 8, 8005, 65535]);
        convert_to_mm(&raw, layout, 0.000125, &mut out).unwrap();
        assert_eq!(out, [0, 1, 1001, 8192]);
        // 2 mm per unit saturates instead of wrapping.
        let raw = le(&[0, 30000, 32767, 40000]);
        convert_to_mm(&raw, layout, 0.002, &mut out).unwrap();
        assert_eq!(out, [0, 60000, 65534, 65535]);
    }

    #[test]
    fn padded_rows_skip_their_padding() {
        // 3×2 image, 8 bytes per line: 6 bytes of pixels and 2 of padding (0xEE), the last row
        // without its padding.
        let mut raw = le(&[10, 20, 30]);
        raw.extend_from_slice(&[0xEE, 0xEE]);
        raw.extend(le(&[40, 50, 60]));
        let layout = RawLayout {
            width: 3,
            height: 2,
            bytes_per_line: 8,
        };
        assert_eq!(layout.min_bytes(), 14);
        let mut out = [0u16; 6];
        convert_to_mm(&raw, layout, 0.001, &mut out).unwrap();
        assert_eq!(out, [10, 20, 30, 40, 50, 60]);
        convert_to_mm(&raw, layout, 0.0005, &mut out).unwrap();
        assert_eq!(out, [5, 10, 15, 20, 25, 30]);
    }

    #[test]
    fn bad_buffers_are_errors_naming_both_sizes_and_leave_the_output() {
        let layout = RawLayout {
            width: 3,
            height: 2,
            bytes_per_line: 8,
        };
        let mut out = [9u16; 6];
        let err = convert_to_mm(&[0; 13], layout, 0.001, &mut out).unwrap_err();
        assert_eq!(
            err,
            ConvertError::Truncated {
                expected: 14,
                got: 13,
                width: 3,
                height: 2,
                bytes_per_line: 8
            }
        );
        let msg = err.to_string();
        assert!(
            msg.contains("13 bytes") && msg.contains("14 bytes"),
            "{msg}"
        );
        let mut small = [0u16; 5];
        let err = convert_to_mm(&[0; 16], layout, 0.001, &mut small).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("5 pixels") && msg.contains("(6 pixels)"),
            "{msg}"
        );
        let narrow = RawLayout {
            bytes_per_line: 5,
            ..layout
        };
        assert!(matches!(
            convert_to_mm(&[0; 16], narrow, 0.001, &mut out),
            Err(ConvertError::Stride { needed: 6, .. })
        ));
        for unit in [0.0, -0.001, f32::NAN] {
            assert!(matches!(
                convert_to_mm(&[0; 16], layout, unit, &mut out),
                Err(ConvertError::Unit { .. })
            ));
        }
        assert_eq!(out, [9; 6], "output untouched by failed conversions");
    }

    fn discrete(code: &str, w: u32, h: u32, fps: &[u32]) -> OfferedMode {
        OfferedMode {
            fourcc: code.parse().unwrap(),
            width: w,
            height: h,
            rates: RateOffer::Discrete(
                fps.iter()
                    .map(|&f| FrameInterval {
                        numerator: 1,
                        denominator: f,
                    })
                    .collect(),
            ),
        }
    }

    const VGA30: ModeRequest = ModeRequest {
        width: 640,
        height: 480,
        fps: 30.0,
    };

    #[test]
    fn negotiation_prefers_z16_at_the_exact_size_and_rate() {
        let offered = [
            discrete("YUYV", 640, 480, &[30]),
            discrete("Y16", 640, 480, &[30, 60]),
            discrete("Z16", 848, 480, &[30]),
            discrete("Z16", 640, 480, &[6, 15, 30, 60]),
        ];
        let m = negotiate(&offered, VGA30).unwrap();
        assert_eq!(m.format, DepthPixelFormat::Z16);
        assert_eq!((m.width, m.height), (640, 480));
        assert_eq!(m.interval.fps(), 30.0);
        // Z16 only at 15 fps still beats Y16 at 30: Y16 may be the infrared image.
        let offered = [
            discrete("Y16", 640, 480, &[30]),
            discrete("Z16", 640, 480, &[15]),
        ];
        let m = negotiate(&offered, VGA30).unwrap();
        assert_eq!((m.format, m.interval.fps()), (DepthPixelFormat::Z16, 15.0));
        // Y16 when it is the only 16-bit format at the size.
        let offered = [
            discrete("Z16", 320, 240, &[30]),
            discrete("Y16", 640, 480, &[30]),
        ];
        assert_eq!(
            negotiate(&offered, VGA30).unwrap().format,
            DepthPixelFormat::Y16
        );
    }

    #[test]
    fn negotiation_takes_the_closest_rate_higher_on_a_tie() {
        let offered = [discrete("Z16", 640, 480, &[15, 60, 90])];
        let m = negotiate(&offered, VGA30).unwrap();
        assert_eq!(m.interval.fps(), 15.0, "15 is 15 away, 60 is 30 away");
        let offered = [discrete("Z16", 640, 480, &[20, 40])];
        assert_eq!(negotiate(&offered, VGA30).unwrap().interval.fps(), 40.0);
        // NTSC rates keep the device's fraction.
        let ntsc = FrameInterval {
            numerator: 1001,
            denominator: 30000,
        };
        let offered = [OfferedMode {
            rates: RateOffer::Discrete(vec![ntsc]),
            ..discrete("Z16", 640, 480, &[])
        }];
        assert_eq!(negotiate(&offered, VGA30).unwrap().interval, ntsc);
        // A range: the request if inside, else clamped to the nearer end.
        let range = |min_fps, max_fps| OfferedMode {
            rates: RateOffer::Range { min_fps, max_fps },
            ..discrete("Z16", 640, 480, &[])
        };
        let m = negotiate(&[range(5.0, 90.0)], VGA30).unwrap();
        assert_eq!(m.interval.fps(), 30.0);
        let m = negotiate(&[range(45.0, 90.0)], VGA30).unwrap();
        assert_eq!(m.interval.fps(), 45.0);
    }

    #[test]
    fn negotiation_failure_lists_what_the_device_offers() {
        let offered = [
            discrete("YUYV", 640, 480, &[30]),
            discrete("Z16", 1280, 720, &[30, 15]),
            discrete("Z16", 640, 480, &[]),
        ];
        let err = negotiate(&offered, VGA30).unwrap_err();
        let msg = err.to_string();
        for needle in [
            "640×480",
            "YUYV 640×480 @ 30 fps",
            "Z16 1280×720 @ 30, 15 fps",
            "Z16 640×480 (no frame rate)",
        ] {
            assert!(msg.contains(needle), "`{needle}` not in `{msg}`");
        }
        let none = negotiate(&[], VGA30).unwrap_err().to_string();
        assert!(none.ends_with("offers: nothing"), "{none}");
    }
}
