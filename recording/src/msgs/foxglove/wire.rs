//! The protobuf wire format as the decoder reads it: tagged fields (varint, fixed32/64, length-delimited)
//! behind a bounds-checked cursor. Must not know any Foxglove schema: field meaning is `mod.rs`'s.

use crate::{Error, Result};

/// One field's value as it appears on the wire.
#[derive(Clone, Copy, Debug)]
pub(super) enum Wire<'a> {
    Varint(u64),
    Fixed64(u64),
    Bytes(&'a [u8]),
    Fixed32(u32),
}

impl<'a> Wire<'a> {
    pub(super) fn kind(self) -> &'static str {
        match self {
            Wire::Varint(_) => "varint",
            Wire::Fixed64(_) => "fixed64",
            Wire::Bytes(_) => "length-delimited",
            Wire::Fixed32(_) => "fixed32",
        }
    }

    pub(super) fn mismatch(self, message: &str, field: &str, expected: &str) -> Error {
        Error::InvalidValue {
            what: format!("{message}.{field} wire type (expected {expected})"),
            value: self.kind().to_owned(),
        }
    }

    pub(super) fn varint(self, message: &str, field: &str) -> Result<u64> {
        match self {
            Wire::Varint(v) => Ok(v),
            other => Err(other.mismatch(message, field, "varint")),
        }
    }

    pub(super) fn fixed32(self, message: &str, field: &str) -> Result<u32> {
        match self {
            Wire::Fixed32(v) => Ok(v),
            other => Err(other.mismatch(message, field, "fixed32")),
        }
    }

    pub(super) fn double(self, message: &str, field: &str) -> Result<f64> {
        match self {
            Wire::Fixed64(v) => Ok(f64::from_bits(v)),
            other => Err(other.mismatch(message, field, "fixed64")),
        }
    }

    pub(super) fn bytes(self, message: &str, field: &str) -> Result<&'a [u8]> {
        match self {
            Wire::Bytes(v) => Ok(v),
            other => Err(other.mismatch(message, field, "length-delimited")),
        }
    }

    pub(super) fn string(self, message: &str, field: &str) -> Result<String> {
        let bytes = self.bytes(message, field)?;
        match std::str::from_utf8(bytes) {
            Ok(s) => Ok(s.to_owned()),
            Err(e) => Err(Error::InvalidValue {
                what: format!("{message}.{field} (protobuf strings are UTF-8)"),
                value: e.to_string(),
            }),
        }
    }
}

/// A cursor over one protobuf message; every read is bounds-checked.
pub(super) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> Reader<'a> {
    pub(super) fn new(buf: &'a [u8], what: &'static str) -> Self {
        Self { buf, pos: 0, what }
    }

    pub(super) fn truncated(&self, needed: usize) -> Error {
        Error::Truncated { what: self.what.to_owned(), offset: self.pos, needed, len: self.buf.len() }
    }

    pub(super) fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let end =
            self.pos.checked_add(n).filter(|&end| end <= self.buf.len()).ok_or_else(|| self.truncated(n))?;
        let bytes = &self.buf[self.pos..end];
        self.pos = end;
        Ok(bytes)
    }

    pub(super) fn varint(&mut self) -> Result<u64> {
        let mut value = 0u64;
        for i in 0..10 {
            let Some(&byte) = self.buf.get(self.pos) else {
                return Err(self.truncated(1));
            };
            self.pos += 1;
            // The tenth byte holds only bit 63; anything more does not fit a u64.
            if i == 9 && byte > 1 {
                return Err(Error::InvalidValue {
                    what: format!("{} varint at offset {}", self.what, self.pos - 10),
                    value: "more than 64 bits".to_owned(),
                });
            }
            value |= u64::from(byte & 0x7f) << (7 * i);
            if byte & 0x80 == 0 {
                return Ok(value);
            }
        }
        unreachable!("the tenth varint byte either ends the varint or is rejected")
    }

    /// The next field number and value, or `None` at the end of the message.
    pub(super) fn next_field(&mut self) -> Result<Option<(u64, Wire<'a>)>> {
        if self.pos >= self.buf.len() {
            return Ok(None);
        }
        let key_offset = self.pos;
        let key = self.varint()?;
        let number = key >> 3;
        if number == 0 || number > (1 << 29) - 1 {
            return Err(Error::InvalidValue {
                what: format!("{} field number at offset {key_offset}", self.what),
                value: number.to_string(),
            });
        }
        let value = match key & 7 {
            0 => Wire::Varint(self.varint()?),
            1 => {
                let bytes = self.take(8)?;
                Wire::Fixed64(u64::from_le_bytes(bytes.try_into().expect("take(8) returns 8 bytes")))
            }
            2 => {
                let len = self.varint()?;
                let len = usize::try_from(len).map_err(|_| self.truncated(usize::MAX))?;
                Wire::Bytes(self.take(len)?)
            }
            5 => {
                let bytes = self.take(4)?;
                Wire::Fixed32(u32::from_le_bytes(bytes.try_into().expect("take(4) returns 4 bytes")))
            }
            wire_type => {
                // 3 and 4 are the deprecated groups, which no Foxglove schema uses; 6 and 7 do not exist.
                return Err(Error::InvalidValue {
                    what: format!("{} wire type of field {number} at offset {key_offset}", self.what),
                    value: wire_type.to_string(),
                });
            }
        };
        Ok(Some((number, value)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varint_reads_multi_byte_and_rejects_overlong() {
        let mut r = Reader::new(&[0xac, 0x02], "t");
        assert_eq!(r.varint().unwrap(), 300);
        let max = [0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01];
        assert_eq!(Reader::new(&max, "t").varint().unwrap(), u64::MAX);
        let overlong = [0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x02];
        assert!(matches!(Reader::new(&overlong, "t").varint(), Err(Error::InvalidValue { .. })));
        assert!(matches!(Reader::new(&[0x80], "t").varint(), Err(Error::Truncated { offset: 1, .. })));
    }
}
