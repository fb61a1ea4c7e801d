//! NumPy `.npy` files (format 1.0): we write our training data so Python reads it with
//! `np.load`, and read the golden network inputs and outputs that training recorded.

use std::io::Write;
use std::path::Path;

/// Element types we write.
pub trait NpyElement: Copy {
    /// The NumPy dtype string (little endian).
    const DESCR: &'static str;
    /// Append the little-endian bytes of `self`.
    fn put(self, out: &mut Vec<u8>);
}

impl NpyElement for u8 {
    const DESCR: &'static str = "|u1";
    fn put(self, out: &mut Vec<u8>) {
        out.push(self);
    }
}

impl NpyElement for f32 {
    const DESCR: &'static str = "<f4";
    fn put(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
}

impl NpyElement for i32 {
    const DESCR: &'static str = "<i4";
    fn put(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
}

/// The bytes of an `.npy` file holding `data` with C-order `shape`.
///
/// # Errors
/// `data.len()` is not the product of `shape`.
pub fn encode<T: NpyElement>(shape: &[usize], data: &[T]) -> Result<Vec<u8>, String> {
    let n: usize = shape.iter().product();
    if n != data.len() {
        return Err(format!(
            "npy: shape {shape:?} holds {n} values, got {}",
            data.len()
        ));
    }
    let dims = match shape {
        [one] => format!("({one},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut header = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {dims}, }}",
        T::DESCR
    );
    // Magic (6) + version (2) + header length (2) + header, padded with spaces to 64 bytes, '\n'.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for &v in data {
        v.put(&mut out);
    }
    Ok(out)
}

/// Why an `.npy` file could not be written or read. Both variants name the file.
#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    /// The data does not match its shape, or the file is not a C-order array of the type.
    #[error("{path}: {why}")]
    Format {
        path: std::path::PathBuf,
        why: String,
    },
}

/// Write `data` with `shape` to `path` as `.npy`.
///
/// # Errors
/// A shape mismatch or a file that cannot be written (the error names it).
pub fn write<T: NpyElement>(path: &Path, shape: &[usize], data: &[T]) -> Result<(), NpyError> {
    let bytes = encode(shape, data).map_err(|why| NpyError::Format {
        path: path.to_path_buf(),
        why,
    })?;
    let mut f = std::fs::File::create(path).map_err(|source| NpyError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    f.write_all(&bytes).map_err(|source| NpyError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A little-endian `float32` array read from an `.npy` file: C-order `shape` and the values.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyF32 {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// Parse the bytes of an `.npy` file (version 1 or 2) holding a C-order `<f4` array.
///
/// # Errors
/// A bad magic, a truncated file, another dtype, Fortran order or a header that does not parse.
pub fn decode_f32(bytes: &[u8]) -> Result<NpyF32, String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("not an .npy file (bad magic)".into());
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(format!("unsupported .npy version {v}")),
    };
    let header = bytes
        .get(start..start + header_len)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or("truncated or non-UTF-8 header")?;
    if !header.contains("'descr': '<f4'") {
        return Err(format!(
            "dtype is not little-endian float32: {}",
            header.trim()
        ));
    }
    if !header.contains("'fortran_order': False") {
        return Err("Fortran-order arrays are not supported".into());
    }
    let dims = header
        .split("'shape': (")
        .nth(1)
        .and_then(|rest| rest.split(')').next())
        .ok_or("no shape in header")?;
    let shape = dims
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .map(|d| {
            d.parse::<usize>()
                .map_err(|e| format!("bad dimension {d:?}: {e}"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let n: usize = shape.iter().product();
    let body = &bytes[start + header_len..];
    if body.len() != n * 4 {
        return Err(format!(
            "shape {shape:?} needs {} data bytes, the file has {}",
            n * 4,
            body.len()
        ));
    }
    let data = body
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok(NpyF32 { shape, data })
}

/// Read a `float32` `.npy` file.
///
/// # Errors
/// The file cannot be read or is not a C-order `<f4` array; the error names the file.
pub fn read_f32(path: &Path) -> Result<NpyF32, NpyError> {
    let bytes = std::fs::read(path).map_err(|source| NpyError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    decode_f32(&bytes).map_err(|e| NpyError::Format {
        path: path.to_path_buf(),
        why: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f32_arrays_round_trip_and_bad_files_are_rejected() {
        let values = [1.5f32, -2.0, 3.25, 0.0, 5.0, 6.0];
        let b = encode(&[3, 2], &values).unwrap();
        let a = decode_f32(&b).unwrap();
        assert_eq!(a.shape, vec![3, 2]);
        assert_eq!(a.data, values);
        assert!(
            decode_f32(&b[..b.len() - 1])
                .unwrap_err()
                .contains("data bytes")
        );
        assert!(decode_f32(b"hello world").unwrap_err().contains("magic"));
        let bytes_u8 = encode(&[2], &[1u8, 2]).unwrap();
        assert!(decode_f32(&bytes_u8).unwrap_err().contains("float32"));
        let one = decode_f32(&encode(&[3], &[1.0f32, 2.0, 3.0]).unwrap()).unwrap();
        assert_eq!(one.shape, vec![3]);
    }

    #[test]
    fn header_is_aligned_and_describes_the_array() {
        let b = encode(&[2, 3], &[1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
        let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        let header = std::str::from_utf8(&b[10..10 + hlen]).unwrap();
        assert!(header.contains("'shape': (2, 3)"), "{header}");
        assert!(header.ends_with('\n'));
        assert_eq!(b.len(), 10 + hlen + 24);
        assert_eq!(&b[10 + hlen..10 + hlen + 4], &1.0f32.to_le_bytes());
        assert!(encode(&[4], &[1u8, 2]).is_err());
        let one = encode(&[3], &[1i32, 2, 3]).unwrap();
        assert!(std::str::from_utf8(&one[10..]).unwrap().contains("(3,)"));
    }
}
