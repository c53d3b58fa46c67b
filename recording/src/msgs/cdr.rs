//! OMG CDR (XCDR1, the ROS 2 default): a bounds-checked reader for both byte orders and a little-endian
//! writer, aligned relative to the payload start. Knows no message types; must never panic on input.

use crate::{Error, Result};

/// Length of the encapsulation header that precedes every ROS 2 CDR payload.
pub const ENCAPSULATION_LEN: usize = 4;

/// A reader over one CDR-encoded message (encapsulation header included).
///
/// Every read is bounds-checked and yields [`Error::Truncated`] past the end; sequence counts are checked
/// against the bytes left before anything is allocated, so a corrupt count cannot request gigabytes.
#[derive(Clone, Debug)]
pub struct CdrReader<'a> {
    /// The payload after the encapsulation header; alignment is relative to its start.
    payload: &'a [u8],
    pos: usize,
    big_endian: bool,
}

macro_rules! read_primitive {
    ($(#[$doc:meta])* $name:ident, $t:ty) => {
        $(#[$doc])*
        pub fn $name(&mut self, what: &str) -> Result<$t> {
            const N: usize = std::mem::size_of::<$t>();
            self.align(N, what)?;
            let bytes: [u8; N] = self.take(N, what)?.try_into().expect("take returns exactly N bytes");
            Ok(if self.big_endian { <$t>::from_be_bytes(bytes) } else { <$t>::from_le_bytes(bytes) })
        }
    };
}

macro_rules! read_array {
    ($(#[$doc:meta])* $name:ident, $seq:ident, $t:ty) => {
        $(#[$doc])*
        pub fn $name<const N: usize>(&mut self, what: &str) -> Result<[$t; N]> {
            let mut out = [<$t>::default(); N];
            self.read_into(&mut out, what)?;
            Ok(out)
        }

        /// A sequence (`T[]`: u32 count, then the elements) of this primitive.
        pub fn $seq(&mut self, what: &str) -> Result<Vec<$t>> {
            const SIZE: usize = std::mem::size_of::<$t>();
            let count = self.read_sequence_len(SIZE, what)?;
            let mut out = vec![<$t>::default(); count];
            self.read_into(&mut out, what)?;
            Ok(out)
        }
    };
}

impl<'a> CdrReader<'a> {
    /// Reads the 4-byte encapsulation header (`00 00` big-endian CDR, `00 01` little-endian CDR; the
    /// options bytes are ignored). XCDR2 and parameter-list encodings are rejected.
    pub fn new(data: &'a [u8]) -> Result<Self> {
        let Some((header, payload)) = data.split_first_chunk::<ENCAPSULATION_LEN>() else {
            return Err(Error::Truncated {
                what: "CDR encapsulation header".into(),
                offset: 0,
                needed: ENCAPSULATION_LEN,
                len: data.len(),
            });
        };
        let big_endian = match [header[0], header[1]] {
            [0x00, 0x00] => true,
            [0x00, 0x01] => false,
            other => {
                return Err(Error::InvalidValue {
                    what: "CDR encapsulation kind (only plain CDR 00 00 / 00 01 is supported)".into(),
                    value: format!("{:02x} {:02x}", other[0], other[1]),
                });
            }
        };
        Ok(Self { payload, pos: 0, big_endian })
    }

    /// A reader over a bare payload (no encapsulation header).
    pub fn from_payload(payload: &'a [u8], big_endian: bool) -> Self {
        Self { payload, pos: 0, big_endian }
    }

    pub fn is_big_endian(&self) -> bool {
        self.big_endian
    }

    /// Position in the payload (after the encapsulation header).
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Bytes left after the current position.
    pub fn remaining(&self) -> usize {
        self.payload.len() - self.pos
    }

    fn truncated(&self, what: &str, needed: usize) -> Error {
        Error::Truncated {
            what: what.to_owned(),
            offset: self.pos + ENCAPSULATION_LEN,
            needed,
            len: self.payload.len() + ENCAPSULATION_LEN,
        }
    }

    /// Skips padding so that the position is a multiple of `n` (a power of two, 1 to 8).
    pub fn align(&mut self, n: usize, what: &str) -> Result<()> {
        debug_assert!(n.is_power_of_two() && n <= 8);
        let pad = (n - self.pos % n) % n;
        if pad > self.remaining() {
            return Err(self.truncated(what, pad));
        }
        self.pos += pad;
        Ok(())
    }

    /// The next `n` raw bytes, borrowed from the buffer.
    pub fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8]> {
        if n > self.remaining() {
            return Err(self.truncated(what, n));
        }
        let bytes = &self.payload[self.pos..self.pos + n];
        self.pos += n;
        Ok(bytes)
    }

    read_primitive!(read_u8, u8);
    read_primitive!(read_i8, i8);
    read_primitive!(read_u16, u16);
    read_primitive!(read_i16, i16);
    read_primitive!(read_u32, u32);
    read_primitive!(read_i32, i32);
    read_primitive!(read_u64, u64);
    read_primitive!(read_i64, i64);
    read_primitive!(read_f32, f32);
    read_primitive!(read_f64, f64);

    /// A CDR boolean: one byte, nonzero is true.
    pub fn read_bool(&mut self, what: &str) -> Result<bool> {
        Ok(self.read_u8(what)? != 0)
    }

    /// A sequence count (u32), checked so that `count * min_element_size` bytes are still left.
    ///
    /// `min_element_size` is the smallest number of bytes one element can occupy (4 for a string, the
    /// sum of the field sizes for a struct); 0 disables the check (only sensible for empty structs).
    pub fn read_sequence_len(&mut self, min_element_size: usize, what: &str) -> Result<usize> {
        let count = self.read_u32(what)? as usize;
        let needed = count.saturating_mul(min_element_size);
        if needed > self.remaining() {
            return Err(self.truncated(what, needed));
        }
        Ok(count)
    }

    /// A string: u32 length including the terminating NUL, the bytes, the NUL. A length of 0 (written by
    /// some serializers) is the empty string. Invalid UTF-8 is replaced, not rejected.
    pub fn read_string(&mut self, what: &str) -> Result<String> {
        let bytes = self.read_string_bytes(what)?;
        Ok(String::from_utf8_lossy(bytes).into_owned())
    }

    /// The bytes of a string without its NUL terminator, borrowed from the buffer.
    pub fn read_string_bytes(&mut self, what: &str) -> Result<&'a [u8]> {
        let len = self.read_u32(what)? as usize;
        let bytes = self.take(len, what)?;
        Ok(match bytes.split_last() {
            Some((0, text)) => text,
            _ => bytes,
        })
    }

    /// A `uint8[]` / `byte[]` sequence, borrowed from the buffer (no copy).
    pub fn read_byte_sequence(&mut self, what: &str) -> Result<&'a [u8]> {
        let count = self.read_sequence_len(1, what)?;
        self.take(count, what)
    }

    /// A fixed `uint8[N]` array.
    pub fn read_byte_array<const N: usize>(&mut self, what: &str) -> Result<[u8; N]> {
        let bytes = self.take(N, what)?;
        Ok(bytes.try_into().expect("take returns exactly N bytes"))
    }

    /// Fills `out` with consecutive primitives (one alignment step, then a bulk conversion).
    pub fn read_into<T: Primitive>(&mut self, out: &mut [T], what: &str) -> Result<()> {
        if out.is_empty() {
            return Ok(());
        }
        self.align(T::SIZE, what)?;
        let needed = out.len().saturating_mul(T::SIZE);
        let bytes = self.take(needed, what)?;
        let big_endian = self.big_endian;
        for (value, chunk) in out.iter_mut().zip(bytes.chunks_exact(T::SIZE)) {
            *value = T::from_bytes(chunk, big_endian);
        }
        Ok(())
    }

    read_array!(
        /// A fixed `float64[N]` array.
        read_f64_array,
        read_f64_sequence,
        f64
    );
    read_array!(
        /// A fixed `float32[N]` array.
        read_f32_array,
        read_f32_sequence,
        f32
    );
    read_array!(
        /// A fixed `uint32[N]` array.
        read_u32_array,
        read_u32_sequence,
        u32
    );
}

/// A fixed-size CDR primitive that can be converted in bulk.
pub trait Primitive: Copy + Default {
    const SIZE: usize;
    /// `bytes` has exactly `SIZE` bytes.
    fn from_bytes(bytes: &[u8], big_endian: bool) -> Self;
    fn append_le(self, out: &mut Vec<u8>);
}

macro_rules! impl_primitive {
    ($($t:ty),*) => {$(
        impl Primitive for $t {
            const SIZE: usize = std::mem::size_of::<$t>();
            fn from_bytes(bytes: &[u8], big_endian: bool) -> Self {
                let mut raw = [0u8; std::mem::size_of::<$t>()];
                raw.copy_from_slice(bytes);
                if big_endian { <$t>::from_be_bytes(raw) } else { <$t>::from_le_bytes(raw) }
            }
            fn append_le(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
        }
    )*};
}
impl_primitive!(u8, i8, u16, i16, u32, i32, u64, i64, f32, f64);

/// A little-endian CDR writer; the buffer starts with the encapsulation header `00 01 00 00`.
#[derive(Clone, Debug)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

macro_rules! write_primitive {
    ($name:ident, $t:ty) => {
        pub fn $name(&mut self, value: $t) {
            self.align(std::mem::size_of::<$t>());
            self.buf.extend_from_slice(&value.to_le_bytes());
        }
    };
}

impl CdrWriter {
    pub fn new() -> Self {
        Self::with_capacity(64)
    }

    /// A writer whose buffer can take `capacity` payload bytes without reallocating.
    pub fn with_capacity(capacity: usize) -> Self {
        let mut buf = Vec::with_capacity(capacity + ENCAPSULATION_LEN);
        buf.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        Self { buf }
    }

    /// Empties the writer (keeping its allocation) for the next message.
    pub fn clear(&mut self) {
        self.buf.truncate(ENCAPSULATION_LEN);
    }

    /// Position in the payload (after the encapsulation header).
    pub fn position(&self) -> usize {
        self.buf.len() - ENCAPSULATION_LEN
    }

    /// The whole message, encapsulation header included.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buf
    }

    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }

    /// Pads with zeros to a multiple of `n` relative to the payload start.
    pub fn align(&mut self, n: usize) {
        let pad = (n - self.position() % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    write_primitive!(write_u8, u8);
    write_primitive!(write_i8, i8);
    write_primitive!(write_u16, u16);
    write_primitive!(write_i16, i16);
    write_primitive!(write_u32, u32);
    write_primitive!(write_i32, i32);
    write_primitive!(write_u64, u64);
    write_primitive!(write_i64, i64);
    write_primitive!(write_f32, f32);
    write_primitive!(write_f64, f64);

    pub fn write_bool(&mut self, value: bool) {
        self.write_u8(u8::from(value));
    }

    /// A sequence count; fails for more than `u32::MAX` elements.
    pub fn write_sequence_len(&mut self, len: usize, what: &str) -> Result<()> {
        let len = u32::try_from(len).map_err(|_| Error::InvalidValue {
            what: format!("{what}: sequence length (CDR allows at most u32::MAX)"),
            value: len.to_string(),
        })?;
        self.write_u32(len);
        Ok(())
    }

    /// A string as u32 length (including NUL), bytes, NUL. Interior NULs are rejected: readers would cut
    /// the string there.
    pub fn write_string(&mut self, value: &str, what: &str) -> Result<()> {
        if value.as_bytes().contains(&0) {
            return Err(Error::InvalidValue {
                what: format!("{what}: string with a NUL byte"),
                value: value.into(),
            });
        }
        self.write_sequence_len(value.len() + 1, what)?;
        self.buf.extend_from_slice(value.as_bytes());
        self.buf.push(0);
        Ok(())
    }

    /// Raw bytes with no count and no alignment (a fixed `uint8[N]`).
    pub fn write_raw(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// A `uint8[]` sequence.
    pub fn write_byte_sequence(&mut self, bytes: &[u8], what: &str) -> Result<()> {
        self.write_sequence_len(bytes.len(), what)?;
        self.buf.extend_from_slice(bytes);
        Ok(())
    }

    /// Consecutive primitives (a fixed array `T[N]`): one alignment step, no count.
    pub fn write_array<T: Primitive>(&mut self, values: &[T]) {
        if values.is_empty() {
            return;
        }
        self.align(T::SIZE);
        self.buf.reserve(values.len() * T::SIZE);
        for &value in values {
            value.append_le(&mut self.buf);
        }
    }

    /// A sequence of primitives (`T[]`): u32 count, then the elements.
    pub fn write_sequence<T: Primitive>(&mut self, values: &[T], what: &str) -> Result<()> {
        self.write_sequence_len(values.len(), what)?;
        self.write_array(values);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_count_past_the_end_is_truncated_without_allocating() {
        // count = 0xFFFF_FFF0 float64s, but only 8 bytes follow.
        let data = [0x00, 0x01, 0x00, 0x00, 0xF0, 0xFF, 0xFF, 0xFF, 1, 2, 3, 4, 5, 6, 7, 8];
        let mut r = CdrReader::new(&data).unwrap();
        match r.read_f64_sequence("d") {
            Err(Error::Truncated { what, offset, needed, len }) => {
                assert_eq!(what, "d");
                assert_eq!(offset, 8);
                assert_eq!(needed, 0xFFFF_FFF0usize * 8);
                assert_eq!(len, 16);
            }
            other => panic!("expected Truncated, got {other:?}"),
        }
        let mut r = CdrReader::new(&data).unwrap();
        assert!(matches!(r.read_byte_sequence("data"), Err(Error::Truncated { .. })));
        let mut r = CdrReader::new(&data).unwrap();
        assert!(matches!(r.read_string("frame_id"), Err(Error::Truncated { .. })));
    }

    #[test]
    fn every_prefix_of_a_message_fails_cleanly() {
        let mut w = CdrWriter::new();
        w.write_u8(7);
        w.write_f64(1.5);
        w.write_string("odom", "frame").unwrap();
        w.write_sequence(&[1.0f32, 2.0], "v").unwrap();
        let full = w.into_bytes();
        let read_all = |data: &[u8]| -> Result<(u8, f64, String, Vec<f32>)> {
            let mut r = CdrReader::new(data)?;
            Ok((r.read_u8("a")?, r.read_f64("b")?, r.read_string("c")?, r.read_f32_sequence("d")?))
        };
        assert_eq!(read_all(&full).unwrap(), (7, 1.5, "odom".into(), vec![1.0, 2.0]));
        for cut in 0..full.len() {
            assert!(read_all(&full[..cut]).is_err(), "prefix of {cut} bytes decoded");
        }
    }

    #[test]
    fn big_endian_decode() {
        // u8 1, pad to 4, u32 0x01020304, f64 1.0 (aligned to 8 from the payload start), string "ab".
        let mut data = vec![0x00, 0x00, 0x00, 0x00];
        data.extend_from_slice(&[1, 0, 0, 0]);
        data.extend_from_slice(&[1, 2, 3, 4]);
        data.extend_from_slice(&1.0f64.to_be_bytes());
        data.extend_from_slice(&[0, 0, 0, 3, b'a', b'b', 0]);
        let mut r = CdrReader::new(&data).unwrap();
        assert!(r.is_big_endian());
        assert_eq!(r.read_u8("a").unwrap(), 1);
        assert_eq!(r.read_u32("b").unwrap(), 0x0102_0304);
        assert_eq!(r.read_f64("c").unwrap(), 1.0);
        assert_eq!(r.read_string("d").unwrap(), "ab");
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn alignment_is_relative_to_the_payload_start() {
        let mut w = CdrWriter::new();
        w.write_u8(0xAA);
        w.write_u16(0xBBCC);
        w.write_u8(0xDD);
        w.write_u64(0x1122_3344_5566_7788);
        w.write_u8(0xEE);
        w.write_f32(2.0);
        let bytes = w.into_bytes();
        let mut expected = vec![0x00, 0x01, 0x00, 0x00];
        expected.extend_from_slice(&[0xAA, 0x00, 0xCC, 0xBB, 0xDD, 0, 0, 0]);
        expected.extend_from_slice(&0x1122_3344_5566_7788u64.to_le_bytes());
        expected.extend_from_slice(&[0xEE, 0, 0, 0]);
        expected.extend_from_slice(&2.0f32.to_le_bytes());
        assert_eq!(bytes, expected);

        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.read_u8("a").unwrap(), 0xAA);
        assert_eq!(r.read_u16("b").unwrap(), 0xBBCC);
        assert_eq!(r.read_u8("c").unwrap(), 0xDD);
        assert_eq!(r.position(), 5);
        assert_eq!(r.read_u64("d").unwrap(), 0x1122_3344_5566_7788);
        assert_eq!(r.read_u8("e").unwrap(), 0xEE);
        assert_eq!(r.read_f32("f").unwrap(), 2.0);
    }

    #[test]
    fn strings_empty_and_zero_length() {
        let mut w = CdrWriter::new();
        w.write_string("", "s").unwrap();
        assert_eq!(w.as_bytes()[4..], [1, 0, 0, 0, 0]);
        let data = [0x00, 0x01, 0x00, 0x00, 0, 0, 0, 0];
        assert_eq!(CdrReader::new(&data).unwrap().read_string("s").unwrap(), "");
        assert!(CdrWriter::new().write_string("a\0b", "s").is_err());
    }

    #[test]
    fn encapsulation_header() {
        assert!(matches!(CdrReader::new(&[0x00]), Err(Error::Truncated { needed: 4, len: 1, .. })));
        assert!(matches!(CdrReader::new(&[0x00, 0x07, 0, 0]), Err(Error::InvalidValue { .. })));
        assert!(!CdrReader::new(&[0x00, 0x01, 0, 0]).unwrap().is_big_endian());
    }

    #[test]
    fn fixed_arrays_and_sequences_round_trip() {
        let mut w = CdrWriter::new();
        w.write_u8(1);
        w.write_array(&[1.0f64, 2.0, 3.0]);
        w.write_raw(&[9, 8, 7]);
        w.write_sequence(&[5u32, 6], "u").unwrap();
        w.write_byte_sequence(&[1, 2, 3, 4, 5], "b").unwrap();
        let bytes = w.into_bytes();
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.read_u8("a").unwrap(), 1);
        assert_eq!(r.read_f64_array::<3>("k").unwrap(), [1.0, 2.0, 3.0]);
        assert_eq!(r.read_byte_array::<3>("r").unwrap(), [9, 8, 7]);
        assert_eq!(r.read_u32_sequence("u").unwrap(), vec![5, 6]);
        assert_eq!(r.read_byte_sequence("b").unwrap(), &[1, 2, 3, 4, 5]);
        assert_eq!(r.remaining(), 0);
    }
}
