//! CDR as ROS 2 puts messages on the wire and in bags: XCDR1 ("plain CDR", what Fast CDR writes
//! in its `DDS_CDR` mode), a 4-byte encapsulation header (OMG DDS-XTypes 1.3 §7.6.3.1.2:
//! `00 01 00 00` little-endian, `00 00 00 00` big-endian), then the fields in order. Each
//! primitive is aligned to its own size counted from the byte after the header; a string is a
//! `u32` length that counts the terminating NUL, the bytes, then the NUL; a sequence is a `u32`
//! count then its elements; a fixed array is its elements (OMG CDR, CORBA 3.x §9.3).
//!
//! [`CdrWriter`] writes little-endian (what every ROS 2 platform we run on writes);
//! [`CdrReader`] reads either byte order. Both are allocation-free: the writer appends to a
//! caller's buffer, the reader borrows strings and byte sequences from its input.

/// The XCDR1 little-endian encapsulation header (representation id CDR_LE, options 0).
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// The XCDR1 big-endian encapsulation header (representation id CDR_BE).
pub const CDR_BE_HEADER: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// Bytes of the encapsulation header.
const HEADER_LEN: usize = 4;

/// Why CDR bytes do not decode as the message asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// The first four bytes are not an XCDR1 encapsulation header we read.
    #[error("not XCDR1 (encapsulation header {0:02x?})")]
    Encapsulation([u8; 4]),
    /// The bytes end before the message does.
    #[error("truncated: {needed} bytes needed, {got} present")]
    Truncated { needed: usize, got: usize },
    /// A string is not NUL-terminated UTF-8.
    #[error("a string is not NUL-terminated UTF-8")]
    BadString,
}

/// Reads the fields of one CDR message in order.
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    bytes: &'a [u8],
    pos: usize,
    little_endian: bool,
}

impl<'a> CdrReader<'a> {
    /// A reader positioned after the encapsulation header of `bytes`.
    ///
    /// # Errors
    /// [`CdrError::Truncated`] for fewer than 4 bytes, [`CdrError::Encapsulation`] for a header
    /// that is not XCDR1 of either byte order.
    pub fn new(bytes: &'a [u8]) -> Result<Self, CdrError> {
        let head: [u8; HEADER_LEN] = match bytes.get(..HEADER_LEN) {
            Some(&[a, b, c, d]) => [a, b, c, d],
            _ => {
                return Err(CdrError::Truncated {
                    needed: HEADER_LEN,
                    got: bytes.len(),
                });
            }
        };
        let little_endian = match head {
            CDR_LE_HEADER => true,
            CDR_BE_HEADER => false,
            other => return Err(CdrError::Encapsulation(other)),
        };
        Ok(CdrReader {
            bytes,
            pos: HEADER_LEN,
            little_endian,
        })
    }

    /// Whether the message is little-endian.
    pub fn is_little_endian(&self) -> bool {
        self.little_endian
    }

    /// Bytes of the message read so far, header included.
    pub fn position(&self) -> usize {
        self.pos
    }

    fn take(&mut self, start: usize, len: usize) -> Result<&'a [u8], CdrError> {
        let end = start.checked_add(len).ok_or(CdrError::Truncated {
            needed: usize::MAX,
            got: self.bytes.len(),
        })?;
        let slice = self.bytes.get(start..end).ok_or(CdrError::Truncated {
            needed: end,
            got: self.bytes.len(),
        })?;
        self.pos = end;
        Ok(slice)
    }

    /// The next `N`-byte primitive, aligned to `N`, in the message's byte order, as
    /// little-endian bytes.
    fn primitive<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        let body = self.pos - HEADER_LEN;
        let start = HEADER_LEN + body.next_multiple_of(N);
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(start, N)?);
        if !self.little_endian {
            a.reverse();
        }
        Ok(a)
    }

    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.primitive::<1>()?[0])
    }

    /// A `bool`: any non-zero byte is true.
    pub fn bool(&mut self) -> Result<bool, CdrError> {
        Ok(self.u8()? != 0)
    }

    pub fn u32(&mut self) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.primitive()?))
    }

    pub fn i32(&mut self) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.primitive()?))
    }

    pub fn f64(&mut self) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.primitive()?))
    }

    /// A string, borrowed from the message.
    ///
    /// # Errors
    /// [`CdrError::BadString`] when it is not NUL-terminated UTF-8; `Truncated`.
    pub fn string(&mut self) -> Result<&'a str, CdrError> {
        let len = self.u32()? as usize;
        let raw = self.take(self.pos, len)?;
        let (&nul, text) = raw.split_last().ok_or(CdrError::BadString)?;
        if nul != 0 {
            return Err(CdrError::BadString);
        }
        std::str::from_utf8(text).map_err(|_| CdrError::BadString)
    }

    /// A `uint8[]` (or `byte[]`) sequence, borrowed from the message. The count is checked
    /// against the bytes present before anything is read, so a hostile count costs nothing.
    pub fn byte_sequence(&mut self) -> Result<&'a [u8], CdrError> {
        let len = self.u32()? as usize;
        self.take(self.pos, len)
    }

    /// The element count of a sequence whose elements are `element_bytes` wide primitives,
    /// checked against the bytes left (so a caller may size a buffer by it).
    pub fn sequence_len(&mut self, element_bytes: usize) -> Result<usize, CdrError> {
        let len = self.u32()? as usize;
        let needed = len.saturating_mul(element_bytes);
        let left = self.bytes.len() - self.pos;
        // Alignment padding before the first element is at most element_bytes - 1.
        if needed > left {
            return Err(CdrError::Truncated {
                needed: self.pos.saturating_add(needed),
                got: self.bytes.len(),
            });
        }
        Ok(len)
    }

    /// `N` consecutive `f64`s (a `float64[N]` array).
    pub fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], CdrError> {
        let mut a = [0.0; N];
        for v in &mut a {
            *v = self.f64()?;
        }
        Ok(a)
    }
}

/// Appends the fields of one little-endian CDR message to a caller's buffer.
#[derive(Debug)]
pub struct CdrWriter<'a> {
    out: &'a mut Vec<u8>,
}

impl<'a> CdrWriter<'a> {
    /// Clear `out` and write the little-endian encapsulation header. Allocation-free once `out`
    /// has the message's capacity.
    pub fn new(out: &'a mut Vec<u8>) -> Self {
        out.clear();
        out.extend_from_slice(&CDR_LE_HEADER);
        CdrWriter { out }
    }

    /// Align to `bytes.len()` (a primitive's size) and append.
    fn put(&mut self, bytes: &[u8]) {
        let pos = self.out.len() - HEADER_LEN;
        let pad = pos.next_multiple_of(bytes.len()) - pos;
        self.out.extend(std::iter::repeat_n(0u8, pad));
        self.out.extend_from_slice(bytes);
    }

    pub fn u8(&mut self, v: u8) {
        self.out.push(v);
    }

    pub fn bool(&mut self, v: bool) {
        self.out.push(u8::from(v));
    }

    pub fn u32(&mut self, v: u32) {
        self.put(&v.to_le_bytes());
    }

    pub fn i32(&mut self, v: i32) {
        self.put(&v.to_le_bytes());
    }

    pub fn f32(&mut self, v: f32) {
        self.put(&v.to_le_bytes());
    }

    pub fn f64(&mut self, v: f64) {
        self.put(&v.to_le_bytes());
    }

    /// A sequence's element count. A count beyond `u32::MAX` cannot be held in the memory we
    /// are given in practice; it saturates rather than wraps.
    pub fn sequence_len(&mut self, len: usize) {
        self.u32(u32::try_from(len).unwrap_or(u32::MAX));
    }

    /// A string: its length with the NUL, the bytes, the NUL.
    pub fn string(&mut self, s: &str) {
        self.sequence_len(s.len() + 1);
        self.out.extend_from_slice(s.as_bytes());
        self.out.push(0);
    }

    /// A `uint8[]` sequence.
    pub fn byte_sequence(&mut self, bytes: &[u8]) {
        self.sequence_len(bytes.len());
        self.out.extend_from_slice(bytes);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_align_from_the_end_of_the_header_and_round_trip() {
        let mut out = Vec::new();
        let mut w = CdrWriter::new(&mut out);
        w.u8(7);
        w.u32(0x0102_0304);
        w.string("ab");
        w.f64(-1.5);
        w.bool(true);
        w.byte_sequence(&[9, 8, 7]);
        w.i32(-2);
        #[rustfmt::skip]
        let expected: Vec<u8> = [
            &CDR_LE_HEADER[..],
            &[7, 0, 0, 0], &[4, 3, 2, 1],          // u8, pad to 4, u32
            &[3, 0, 0, 0], b"ab\0",                 // string of 2 + NUL
            &[0], &(-1.5f64).to_le_bytes(),         // pad to 16, f64
            &[1],                                    // bool
            &[0, 0, 0], &[3, 0, 0, 0], &[9, 8, 7],  // pad to 28, byte sequence
            &[0], &(-2i32).to_le_bytes(),            // pad to 36, i32
        ]
        .concat();
        assert_eq!(out, expected);

        let mut r = CdrReader::new(&out).unwrap();
        assert!(r.is_little_endian());
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.u32().unwrap(), 0x0102_0304);
        assert_eq!(r.string().unwrap(), "ab");
        assert_eq!(r.f64().unwrap(), -1.5);
        assert!(r.bool().unwrap());
        assert_eq!(r.byte_sequence().unwrap(), &[9, 8, 7]);
        assert_eq!(r.i32().unwrap(), -2);
        assert_eq!(r.position(), out.len());
        assert!(matches!(r.u8(), Err(CdrError::Truncated { .. })));
    }

    #[test]
    fn big_endian_messages_read_and_bad_headers_and_counts_are_refused() {
        let mut be = CDR_BE_HEADER.to_vec();
        be.extend_from_slice(&[0, 0, 0, 5, 0, 0, 0, 0]);
        be.extend_from_slice(&2.0f64.to_be_bytes());
        let mut r = CdrReader::new(&be).unwrap();
        assert!(!r.is_little_endian());
        assert_eq!(r.u32().unwrap(), 5);
        assert_eq!(r.f64().unwrap(), 2.0);

        assert_eq!(
            CdrReader::new(&[0, 7, 0, 0]).unwrap_err(),
            CdrError::Encapsulation([0, 7, 0, 0])
        );
        assert_eq!(
            CdrReader::new(&[0, 1]).unwrap_err(),
            CdrError::Truncated { needed: 4, got: 2 }
        );
        // A sequence that claims 4 G elements is refused before anything is sized by it.
        let mut huge = CDR_LE_HEADER.to_vec();
        huge.extend_from_slice(&u32::MAX.to_le_bytes());
        let mut r = CdrReader::new(&huge).unwrap();
        assert!(matches!(r.sequence_len(8), Err(CdrError::Truncated { .. })));
        let mut r = CdrReader::new(&huge).unwrap();
        assert!(matches!(r.byte_sequence(), Err(CdrError::Truncated { .. })));
        // A string without its NUL.
        let mut s = CDR_LE_HEADER.to_vec();
        s.extend_from_slice(&[2, 0, 0, 0, b'a', b'b']);
        assert_eq!(
            CdrReader::new(&s).unwrap().string(),
            Err(CdrError::BadString)
        );
    }
}
