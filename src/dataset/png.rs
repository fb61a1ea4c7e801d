//! PNG encoding and decoding of the dataset images, with errors that name the file.

use super::DatasetError;
use crate::frame::MAX_IMAGE_SIDE_PX;
use image::codecs::png::{CompressionType, FilterType, PngDecoder, PngEncoder};
use image::{ColorType, ExtendedColorType, ImageDecoder, ImageEncoder};
use std::io::BufReader;
use std::path::Path;

/// Encode a grey image (8-bit `L8` or 16-bit `L16` from native-endian `bytes`) into `png`
/// with fast deflate and the Sub filter (depth and masks are smooth along rows; this is several
/// times faster than the adaptive default at a similar size), then write it to `path`.
pub(crate) fn write_grey(
    path: &Path,
    width: u32,
    height: u32,
    bytes: &[u8],
    color: ExtendedColorType,
    png: &mut Vec<u8>,
) -> Result<(), DatasetError> {
    png.clear();
    let encoder = PngEncoder::new_with_quality(&mut *png, CompressionType::Fast, FilterType::Sub);
    encoder
        .write_image(bytes, width, height, color)
        .map_err(|e| DatasetError::invalid(path, format!("PNG encoding failed: {e}")))?;
    std::fs::write(path, &*png).map_err(|e| DatasetError::io(path, e, "PNG"))
}

/// Write 16-bit grey pixels (`bytes` is a reusable conversion buffer).
pub(crate) fn write_l16(
    path: &Path,
    width: u32,
    height: u32,
    pixels: &[u16],
    bytes: &mut Vec<u8>,
    png: &mut Vec<u8>,
) -> Result<(), DatasetError> {
    bytes.clear();
    bytes.extend(pixels.iter().flat_map(|p| p.to_ne_bytes()));
    write_grey(path, width, height, bytes, ExtendedColorType::L16, png)
}

/// A decoded PNG: size, colour type and the pixel bytes (native-endian for 16-bit).
pub(crate) struct Decoded {
    pub width: u32,
    pub height: u32,
    pub color: ColorType,
}

/// Decode the PNG at `path` into `bytes`; `what` names the image in a "missing" error. A header
/// claiming more than [`MAX_IMAGE_SIDE_PX`] a side is refused before anything is allocated.
pub(crate) fn decode(
    path: &Path,
    what: &str,
    bytes: &mut Vec<u8>,
) -> Result<Decoded, DatasetError> {
    let file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e, what))?;
    let corrupt = |e: image::ImageError| {
        DatasetError::invalid(path, format!("corrupt or truncated PNG ({what}): {e}"))
    };
    let decoder = PngDecoder::new(BufReader::new(file)).map_err(corrupt)?;
    let (width, height) = decoder.dimensions();
    let color = decoder.color_type();
    // The header is checked before anything is allocated: a few bytes can claim any size.
    if width > MAX_IMAGE_SIDE_PX || height > MAX_IMAGE_SIDE_PX {
        return Err(DatasetError::invalid(
            path,
            format!(
                "PNG ({what}) claims {width}×{height} pixels; at most {MAX_IMAGE_SIDE_PX} a side is read"
            ),
        ));
    }
    let len = usize::try_from(decoder.total_bytes())
        .map_err(|_| DatasetError::invalid(path, "PNG too large"))?;
    bytes.clear();
    bytes.resize(len, 0);
    decoder.read_image(bytes).map_err(corrupt)?;
    Ok(Decoded {
        width,
        height,
        color,
    })
}

/// A human name of a PNG colour type, for error messages.
pub(crate) fn describe(color: ColorType) -> String {
    match color {
        ColorType::L8 => "8-bit grey".into(),
        ColorType::L16 => "16-bit grey".into(),
        ColorType::La8 => "8-bit grey + alpha".into(),
        ColorType::Rgb8 => "8-bit RGB".into(),
        ColorType::Rgba8 => "8-bit RGBA".into(),
        other => format!("{other:?}"),
    }
}

/// Check the decoded size against the expected one.
pub(crate) fn check_size(
    path: &Path,
    d: &Decoded,
    width: u32,
    height: u32,
) -> Result<(), DatasetError> {
    if (d.width, d.height) == (width, height) {
        Ok(())
    } else {
        Err(DatasetError::invalid(
            path,
            format!(
                "image is {}×{}, the intrinsics say {width}×{height}",
                d.width, d.height
            ),
        ))
    }
}

/// Read a 16-bit grey PNG of the given size into `out` (reused).
pub(crate) fn read_l16(
    path: &Path,
    what: &str,
    width: u32,
    height: u32,
    out: &mut Vec<u16>,
    bytes: &mut Vec<u8>,
) -> Result<(), DatasetError> {
    let d = decode(path, what, bytes)?;
    if d.color != ColorType::L16 {
        return Err(DatasetError::invalid(
            path,
            format!(
                "{what} must be a 16-bit grey PNG, found {}",
                describe(d.color)
            ),
        ));
    }
    check_size(path, &d, width, height)?;
    out.clear();
    out.extend(
        bytes
            .chunks_exact(2)
            .map(|b| u16::from_ne_bytes([b[0], b[1]])),
    );
    Ok(())
}

/// Read an 8-bit grey PNG of the given size into `out` (reused).
pub(crate) fn read_l8(
    path: &Path,
    what: &str,
    width: u32,
    height: u32,
    out: &mut Vec<u8>,
) -> Result<(), DatasetError> {
    let d = decode(path, what, out)?;
    if d.color != ColorType::L8 {
        return Err(DatasetError::invalid(
            path,
            format!(
                "{what} must be an 8-bit grey PNG, found {}",
                describe(d.color)
            ),
        ));
    }
    check_size(path, &d, width, height)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A PNG of a valid signature and IHDR that claims `width × height` 16-bit grey pixels,
    /// with almost no data.
    fn claiming(width: u32, height: u32) -> Vec<u8> {
        fn chunk(kind: &[u8], data: &[u8]) -> Vec<u8> {
            let mut c = (data.len() as u32).to_be_bytes().to_vec();
            c.extend_from_slice(kind);
            c.extend_from_slice(data);
            c.extend_from_slice(&crc32(kind.iter().chain(data)).to_be_bytes());
            c
        }
        /// PNG's CRC-32 (ISO 3309, reflected, polynomial 0xEDB88320).
        fn crc32<'a>(bytes: impl Iterator<Item = &'a u8>) -> u32 {
            let mut crc = !0u32;
            for &b in bytes {
                crc ^= b as u32;
                for _ in 0..8 {
                    crc = if crc & 1 == 1 {
                        (crc >> 1) ^ 0xEDB8_8320
                    } else {
                        crc >> 1
                    };
                }
            }
            !crc
        }
        let mut ihdr = width.to_be_bytes().to_vec();
        ihdr.extend_from_slice(&height.to_be_bytes());
        ihdr.extend_from_slice(&[16, 0, 0, 0, 0]);
        let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
        png.extend(chunk(b"IHDR", &ihdr));
        png.extend(chunk(
            b"IDAT",
            &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
        ));
        png.extend(chunk(b"IEND", &[]));
        png
    }

    #[test]
    fn a_header_claiming_a_huge_image_is_refused_before_allocating() {
        let dir = std::env::temp_dir().join(format!("icaps_png_huge_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("0003_depth.png");
        std::fs::write(&path, claiming(60000, 60000)).unwrap();
        let mut bytes = Vec::new();
        let err = decode(&path, "depth image", &mut bytes)
            .err()
            .expect("refused");
        let text = err.to_string();
        assert!(
            text.contains("60000×60000") && text.contains("0003_depth.png"),
            "{text}"
        );
        assert_eq!(bytes.capacity(), 0, "nothing allocated");
        // A small image with the same (truncated) data is merely corrupt.
        std::fs::write(&path, claiming(64, 48)).unwrap();
        let err = decode(&path, "depth image", &mut bytes)
            .err()
            .expect("corrupt");
        assert!(err.to_string().contains("corrupt or truncated"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
