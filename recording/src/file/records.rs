//! MCAP record framing: the opcode + length prefix, bounds-checked record bodies, message headers and
//! chunk headers. Must not allocate from a length it has not checked against the buffer holding it.

use mcap::records::{self, Record, op};

use super::info::AttachmentInfo;
use crate::{Error, Result};

/// Opcode (1) + record length (8).
pub(super) const RECORD_PREFIX: usize = 9;
/// channel_id u16, sequence u32, log_time u64, publish_time u64.
pub(super) const MESSAGE_HEADER: usize = 22;

#[derive(Clone, Debug)]
pub(super) struct ChunkLoc {
    /// File offset of the chunk record's opcode.
    pub(super) record_offset: u64,
    /// File range of the compressed records.
    pub(super) data_start: u64,
    pub(super) data_len: u64,
    pub(super) compression: String,
    pub(super) uncompressed_size: u64,
    pub(super) uncompressed_crc: u32,
}

/// The body of the record at `offset` in `buf`, checked to be of opcode `expected`.
pub(super) fn record_body(buf: &[u8], offset: u64, expected: u8) -> Result<&[u8]> {
    let (opcode, body) = read_record(buf, offset)?
        .ok_or(Error::CorruptRecord { offset, reason: "record runs past the end of its buffer".into() })?;
    if opcode != expected {
        return Err(Error::CorruptRecord {
            offset,
            reason: format!("expected opcode {expected:#04x}, found {opcode:#04x}"),
        });
    }
    Ok(body)
}

/// The record at `offset`: `Ok(None)` when it does not fit in `buf` (truncation).
pub(super) fn read_record(buf: &[u8], offset: u64) -> Result<Option<(u8, &[u8])>> {
    let Ok(start) = usize::try_from(offset) else { return Ok(None) };
    let Some(prefix) = buf.get(start..start.saturating_add(RECORD_PREFIX)) else { return Ok(None) };
    let opcode = prefix[0];
    let len = u64::from_le_bytes(prefix[1..9].try_into().expect("8 bytes"));
    let body_start = start + RECORD_PREFIX;
    let Some(body_end) = usize::try_from(len).ok().and_then(|len| body_start.checked_add(len)) else {
        return Ok(None);
    };
    Ok(buf.get(body_start..body_end).map(|body| (opcode, body)))
}

/// `mcap::parse_record` after checking that every length prefix of the record fits inside it: the parser
/// reserves a prefix's length before reading, so a corrupt length would otherwise allocate gigabytes.
/// Only the record types we parse are accepted; `offset` (the record's) goes into the errors.
pub(super) fn parse_checked(opcode: u8, body: &[u8], offset: u64) -> Result<Record<'_>> {
    let corrupt = |reason: String| Error::CorruptRecord { offset, reason };
    let mut c = Cursor { body, at: 0, record_offset: offset };
    match opcode {
        op::HEADER => {
            c.prefixed()?;
            c.prefixed()?;
        }
        op::SCHEMA => {
            c.skip(2)?;
            c.prefixed()?;
            c.prefixed()?;
            c.prefixed()?;
        }
        op::CHANNEL => {
            c.skip(4)?;
            c.prefixed()?;
            c.prefixed()?;
            c.string_map()?;
        }
        op::METADATA => {
            c.prefixed()?;
            c.string_map()?;
        }
        op::CHUNK_INDEX => {
            c.skip(32)?;
            if !c.prefixed()?.is_multiple_of(10) {
                return Err(corrupt("chunk index offsets map has a partial entry".into()));
            }
            c.skip(8)?;
            c.prefixed()?;
            c.skip(16)?;
        }
        op::STATISTICS => {
            c.skip(42)?;
            if !c.prefixed()?.is_multiple_of(10) {
                return Err(corrupt("statistics channel counts map has a partial entry".into()));
            }
        }
        other => return Err(corrupt(format!("record type {other:#04x} is not parsed here"))),
    }
    mcap::parse_record(opcode, body).map_err(|err| corrupt(err.to_string()))
}

/// Walks the fields of a record body, checking each length against the body.
struct Cursor<'b> {
    body: &'b [u8],
    at: usize,
    record_offset: u64,
}

impl Cursor<'_> {
    fn skip(&mut self, n: usize) -> Result<()> {
        match self.at.checked_add(n) {
            Some(end) if end <= self.body.len() => {
                self.at = end;
                Ok(())
            }
            _ => Err(Error::CorruptRecord {
                offset: self.record_offset,
                reason: format!("field at byte {} runs past the record", self.at),
            }),
        }
    }

    /// A u32 length and that many bytes; returns the length.
    fn prefixed(&mut self) -> Result<usize> {
        let start = self.at;
        self.skip(4)?;
        let len = u32::from_le_bytes(self.body[start..start + 4].try_into().expect("4 bytes")) as usize;
        self.skip(len)?;
        Ok(len)
    }

    fn string_map(&mut self) -> Result<()> {
        let start = self.at + 4;
        let len = self.prefixed()?;
        let mut inner =
            Cursor { body: &self.body[start..start + len], at: 0, record_offset: self.record_offset };
        while inner.at < len {
            inner.prefixed()?;
            inner.prefixed()?;
        }
        Ok(())
    }
}

pub(super) fn parse_message_header(body: &[u8], offset: u64) -> Result<records::MessageHeader> {
    if body.len() < MESSAGE_HEADER {
        return Err(Error::CorruptRecord {
            offset,
            reason: format!("message record of {} bytes is shorter than its header", body.len()),
        });
    }
    let u64_at = |at: usize| u64::from_le_bytes(body[at..at + 8].try_into().expect("8 bytes"));
    Ok(records::MessageHeader {
        channel_id: u16::from_le_bytes([body[0], body[1]]),
        sequence: u32::from_le_bytes(body[2..6].try_into().expect("4 bytes")),
        log_time: u64_at(6),
        publish_time: u64_at(14),
    })
}

/// Where an attachment record's data lies in its body, and the CRC stored after it (0: none).
pub(super) struct AttachmentBody {
    pub(super) data: std::ops::Range<usize>,
    pub(super) crc: u32,
}

/// Parses an attachment record body (log time, create time, name, media type, data, CRC; trailing bytes
/// skipped). The returned info's `part` is 0 and `offset` is `offset`.
pub(super) fn parse_attachment(body: &[u8], offset: u64) -> Result<(AttachmentInfo, AttachmentBody)> {
    let mut c = Cursor { body, at: 0, record_offset: offset };
    c.skip(16)?;
    let log_time_ns = u64::from_le_bytes(body[0..8].try_into().expect("8 bytes"));
    let create_time_ns = u64::from_le_bytes(body[8..16].try_into().expect("8 bytes"));
    let text = |c: &mut Cursor<'_>| -> Result<String> {
        let start = c.at + 4;
        let len = c.prefixed()?;
        String::from_utf8(body[start..start + len].to_vec()).map_err(|_| Error::CorruptRecord {
            offset,
            reason: "attachment name or media type is not UTF-8".into(),
        })
    };
    let name = text(&mut c)?;
    let media_type = text(&mut c)?;
    let len_at = c.at;
    c.skip(8)?;
    let data_len = u64::from_le_bytes(body[len_at..len_at + 8].try_into().expect("8 bytes"));
    let data_start = c.at;
    c.skip(
        usize::try_from(data_len).map_err(|_| Error::CorruptRecord {
            offset,
            reason: format!("attachment of {data_len} bytes"),
        })?,
    )?;
    let data = data_start..c.at;
    let crc_at = c.at;
    c.skip(4)?;
    let crc = u32::from_le_bytes(body[crc_at..crc_at + 4].try_into().expect("4 bytes"));
    let info = AttachmentInfo { name, media_type, log_time_ns, create_time_ns, data_len, part: 0, offset };
    Ok((info, AttachmentBody { data, crc }))
}

/// Parses a chunk record body into its location (data range relative to the file).
pub(super) fn parse_chunk(body: &[u8], record_offset: u64) -> Result<ChunkLoc> {
    let corrupt = |reason: &str| Error::CorruptRecord { offset: record_offset, reason: reason.into() };
    let fixed = body.get(..28).ok_or_else(|| corrupt("chunk header too short"))?;
    let uncompressed_size = u64::from_le_bytes(fixed[16..24].try_into().expect("8 bytes"));
    let uncompressed_crc = u32::from_le_bytes(fixed[24..28].try_into().expect("4 bytes"));
    let name_len = body.get(28..32).ok_or_else(|| corrupt("chunk header too short"))?;
    let name_len = u32::from_le_bytes(name_len.try_into().expect("4 bytes")) as usize;
    let name =
        body.get(32..32 + name_len).ok_or_else(|| corrupt("chunk compression name runs past record"))?;
    let compression =
        std::str::from_utf8(name).map_err(|_| corrupt("chunk compression name is not UTF-8"))?.to_owned();
    let after = 32 + name_len;
    let records_len = body.get(after..after + 8).ok_or_else(|| corrupt("chunk header too short"))?;
    let records_len = u64::from_le_bytes(records_len.try_into().expect("8 bytes"));
    let data_rel = (after + 8) as u64;
    if data_rel.checked_add(records_len).is_none_or(|end| end > body.len() as u64) {
        return Err(corrupt("chunk records run past the chunk record"));
    }
    Ok(ChunkLoc {
        record_offset,
        data_start: record_offset + RECORD_PREFIX as u64 + data_rel,
        data_len: records_len,
        compression,
        uncompressed_size,
        uncompressed_crc,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn read_record_never_overruns() {
        let mut buf = vec![op::MESSAGE];
        buf.extend_from_slice(&u64::MAX.to_le_bytes());
        assert_eq!(read_record(&buf, 0).unwrap(), None);
        assert_eq!(read_record(&buf, 5).unwrap(), None);
        assert_eq!(read_record(&buf, u64::MAX).unwrap(), None);
    }
}
