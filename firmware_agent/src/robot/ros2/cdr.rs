//! CDR (OMG XCDR1, what Fast-CDR calls `DDS_CDR`) into and out of fixed
//! buffers: the payload format of every ROS 2 message, request and reply
//! that rmw_zenoh and zenoh-bridge-ros2dds carry.
//!
//! Why a small codec of its own: the serde crates (`cdr`, `cdr-encoding`)
//! serialise into growing `Vec`s and deserialise into owned `String`s and
//! `Vec`s, and the agent's loop must not allocate. The format is small: a
//! 4-byte encapsulation header (`00 01 00 00`: CDR, little-endian), then
//! each primitive aligned to its own size (at most 8) counted from the end
//! of the header, strings as a `u32` length that includes the terminating
//! NUL, sequences as a `u32` count, fixed arrays without one. Every layout
//! written here is checked byte for byte against an independent serialiser
//! (`rosbags`, `firmware_agent/tests/ros2_wire.rs`).
//!
//! The reader takes either byte order (a DDS robot behind the bridge may be
//! big-endian), borrows strings from the payload, and refuses anything that
//! would read past the end with [`CdrError`]: outside input never panics.

/// The encapsulation header rmw_zenoh writes: CDR, little-endian, no options.
pub const HEADER_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why bytes could not be written or read as CDR.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// The output buffer is too small for the message.
    #[error("the message does not fit in {0} bytes")]
    Overflow(usize),
    /// The payload ends before the message does.
    #[error("truncated at byte {0}")]
    Truncated(usize),
    /// Not a CDR encapsulation this reader knows (PL_CDR, XCDR2, ...).
    #[error("unknown encapsulation {0:#06x}")]
    Encapsulation(u16),
    /// A string that is not NUL-terminated UTF-8.
    #[error("malformed string at byte {0}")]
    BadString(usize),
    /// A sequence longer than the payload could hold.
    #[error("sequence of {count} at byte {at} is longer than the payload")]
    BadLength { count: u32, at: usize },
}

/// Writes one CDR message into a caller's buffer.
pub struct CdrWriter<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl<'a> CdrWriter<'a> {
    /// Starts a little-endian message (writes the encapsulation header).
    pub fn new(buf: &'a mut [u8]) -> Result<Self, CdrError> {
        let mut w = CdrWriter { buf, pos: 0 };
        w.raw(&HEADER_LE)?;
        Ok(w)
    }

    /// Bytes written so far, header included.
    pub fn len(&self) -> usize {
        self.pos
    }

    /// Whether nothing but the header was written.
    pub fn is_empty(&self) -> bool {
        self.pos <= HEADER_LE.len()
    }

    /// The message written.
    pub fn finish(self) -> &'a [u8] {
        &self.buf[..self.pos]
    }

    fn raw(&mut self, bytes: &[u8]) -> Result<(), CdrError> {
        let end = self.pos + bytes.len();
        let cap = self.buf.len();
        let dst = self
            .buf
            .get_mut(self.pos..end)
            .ok_or(CdrError::Overflow(cap))?;
        dst.copy_from_slice(bytes);
        self.pos = end;
        Ok(())
    }

    fn align(&mut self, n: usize) -> Result<(), CdrError> {
        let offset = self.pos - HEADER_LE.len();
        let pad = (n - offset % n) % n;
        self.raw(&[0u8; 8][..pad])
    }

    pub fn u8(&mut self, v: u8) -> Result<(), CdrError> {
        self.raw(&[v])
    }
    pub fn i8(&mut self, v: i8) -> Result<(), CdrError> {
        self.raw(&v.to_le_bytes())
    }
    pub fn bool(&mut self, v: bool) -> Result<(), CdrError> {
        self.u8(u8::from(v))
    }
    pub fn u16(&mut self, v: u16) -> Result<(), CdrError> {
        self.align(2)?;
        self.raw(&v.to_le_bytes())
    }
    pub fn i16(&mut self, v: i16) -> Result<(), CdrError> {
        self.align(2)?;
        self.raw(&v.to_le_bytes())
    }
    pub fn u32(&mut self, v: u32) -> Result<(), CdrError> {
        self.align(4)?;
        self.raw(&v.to_le_bytes())
    }
    pub fn i32(&mut self, v: i32) -> Result<(), CdrError> {
        self.align(4)?;
        self.raw(&v.to_le_bytes())
    }
    pub fn f32(&mut self, v: f32) -> Result<(), CdrError> {
        self.align(4)?;
        self.raw(&v.to_le_bytes())
    }
    pub fn f64(&mut self, v: f64) -> Result<(), CdrError> {
        self.align(8)?;
        self.raw(&v.to_le_bytes())
    }
    /// A fixed-size array of octets (`uint8[16]`: no count).
    pub fn octets(&mut self, v: &[u8]) -> Result<(), CdrError> {
        self.raw(v)
    }
    /// A sequence count (the elements follow).
    pub fn count(&mut self, n: usize) -> Result<(), CdrError> {
        let n = u32::try_from(n).map_err(|_| CdrError::Overflow(self.buf.len()))?;
        self.u32(n)
    }
    /// A string: length with the NUL, the bytes, the NUL.
    pub fn string(&mut self, s: &str) -> Result<(), CdrError> {
        self.count(s.len() + 1)?;
        self.raw(s.as_bytes())?;
        self.u8(0)
    }
}

/// Reads one CDR message, borrowing from the payload.
#[derive(Clone)]
pub struct CdrReader<'a> {
    data: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header (CDR, either byte order).
    pub fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        let head = data.get(..4).ok_or(CdrError::Truncated(data.len()))?;
        let kind = u16::from_be_bytes([head[0], head[1]]);
        let little = match kind {
            0x0001 => true,
            0x0000 => false,
            other => return Err(CdrError::Encapsulation(other)),
        };
        Ok(CdrReader {
            data,
            pos: 4,
            little,
        })
    }

    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], CdrError> {
        let end = self
            .pos
            .checked_add(n)
            .ok_or(CdrError::Truncated(self.pos))?;
        let s = self
            .data
            .get(self.pos..end)
            .ok_or(CdrError::Truncated(self.pos))?;
        self.pos = end;
        Ok(s)
    }

    fn align(&mut self, n: usize) -> Result<(), CdrError> {
        let offset = self.pos - 4;
        let pad = (n - offset % n) % n;
        self.take(pad).map(|_| ())
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        self.align(N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        if !self.little {
            a.reverse();
        }
        Ok(a)
    }

    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take(1)?[0])
    }
    pub fn i8(&mut self) -> Result<i8, CdrError> {
        Ok(self.u8()? as i8)
    }
    pub fn bool(&mut self) -> Result<bool, CdrError> {
        Ok(self.u8()? != 0)
    }
    pub fn u16(&mut self) -> Result<u16, CdrError> {
        Ok(u16::from_le_bytes(self.array()?))
    }
    pub fn i16(&mut self) -> Result<i16, CdrError> {
        Ok(i16::from_le_bytes(self.array()?))
    }
    pub fn u32(&mut self) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    pub fn i32(&mut self) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.array()?))
    }
    pub fn f32(&mut self) -> Result<f32, CdrError> {
        Ok(f32::from_le_bytes(self.array()?))
    }
    pub fn f64(&mut self) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.array()?))
    }
    /// A fixed-size octet array.
    pub fn octets<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    /// Skips `n` f64 (a covariance matrix).
    pub fn skip_f64(&mut self, n: usize) -> Result<(), CdrError> {
        self.align(8)?;
        self.take(n * 8).map(|_| ())
    }
    /// A sequence count, checked against what is left (each element takes
    /// at least `min_element` bytes).
    pub fn count(&mut self, min_element: usize) -> Result<usize, CdrError> {
        let at = self.pos;
        let count = self.u32()?;
        let n = count as usize;
        if n.saturating_mul(min_element.max(1)) > self.remaining() {
            return Err(CdrError::BadLength { count, at });
        }
        Ok(n)
    }
    /// A string, without its NUL.
    pub fn string(&mut self) -> Result<&'a str, CdrError> {
        let at = self.pos;
        let n = self.count(1)?;
        if n == 0 {
            return Err(CdrError::BadString(at));
        }
        let bytes = self.take(n)?;
        let (text, nul) = bytes.split_at(n - 1);
        if nul != [0] {
            return Err(CdrError::BadString(at));
        }
        core::str::from_utf8(text).map_err(|_| CdrError::BadString(at))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_counts_from_the_end_of_the_header() {
        let mut buf = [0u8; 32];
        let mut w = CdrWriter::new(&mut buf).unwrap();
        w.u8(7).unwrap();
        w.f64(1.0).unwrap();
        w.string("ab").unwrap();
        let bytes = w.finish();
        assert_eq!(&bytes[..4], &HEADER_LE);
        assert_eq!(bytes[4], 7);
        assert_eq!(&bytes[5..12], &[0; 7]); // padding to 8 after the header
        assert_eq!(&bytes[12..20], &1.0f64.to_le_bytes());
        assert_eq!(&bytes[20..24], &3u32.to_le_bytes());
        assert_eq!(&bytes[24..27], b"ab\0");
        let mut r = CdrReader::new(bytes).unwrap();
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.f64().unwrap(), 1.0);
        assert_eq!(r.string().unwrap(), "ab");
    }

    #[test]
    fn bad_input_is_an_error_never_a_panic() {
        assert!(CdrReader::new(&[0, 1]).is_err());
        assert_eq!(
            CdrReader::new(&[0, 2, 0, 0]).err(),
            Some(CdrError::Encapsulation(2))
        );
        // A string claiming four billion bytes.
        let mut r = CdrReader::new(&[0, 1, 0, 0, 0xff, 0xff, 0xff, 0xff, b'a']).unwrap();
        assert!(matches!(r.string(), Err(CdrError::BadLength { .. })));
        // No NUL.
        let mut r = CdrReader::new(&[0, 1, 0, 0, 2, 0, 0, 0, b'a', b'b']).unwrap();
        assert_eq!(r.string(), Err(CdrError::BadString(4)));
        let mut tiny = [0u8; 6];
        let mut w = CdrWriter::new(&mut tiny).unwrap();
        assert_eq!(w.f64(1.0), Err(CdrError::Overflow(6)));
        // Big-endian payloads read too.
        let mut r = CdrReader::new(&[0, 0, 0, 0, 0, 0, 0, 5]).unwrap();
        assert_eq!(r.u32().unwrap(), 5);
    }
}
