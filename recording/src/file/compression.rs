//! Chunk decompression (zstd, lz4: the C libraries natively, pure Rust in the browser) and the chunk CRC
//! check. Must not trust a chunk's claimed size: output grows only as data really decompresses.

use super::records::ChunkLoc;
use crate::{Error, Result};

/// A chunk larger than this when decompressed is refused rather than allocated.
const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// Appends at most `limit` decompressed bytes of a `kind` ("zstd" or "lz4") stream to `out`: the C
/// libraries on native targets.
#[cfg(not(target_arch = "wasm32"))]
fn decompress(kind: &str, data: &[u8], limit: u64, out: &mut Vec<u8>) -> std::io::Result<()> {
    use std::io::Read as _;
    match kind {
        "zstd" => zstd::stream::read::Decoder::new(data)?.take(limit).read_to_end(out)?,
        _ => lz4::Decoder::new(data)?.take(limit).read_to_end(out)?,
    };
    Ok(())
}

/// The browser build has no C toolchain: the pure-Rust decoders.
#[cfg(target_arch = "wasm32")]
fn decompress(kind: &str, data: &[u8], limit: u64, out: &mut Vec<u8>) -> std::io::Result<()> {
    decompress_pure(kind, data, limit, out)
}

/// [`decompress`] with pure-Rust decoders (ruzstd, lz4_flex): what the browser build reads chunks with,
/// compiled everywhere so that native tests check it against the C libraries.
#[cfg_attr(not(any(test, target_arch = "wasm32")), allow(dead_code))]
pub(crate) fn decompress_pure(kind: &str, data: &[u8], limit: u64, out: &mut Vec<u8>) -> std::io::Result<()> {
    use std::io::Read as _;
    match kind {
        "zstd" => {
            let decoder = ruzstd::decoding::StreamingDecoder::new(data)
                .map_err(|err| std::io::Error::new(std::io::ErrorKind::InvalidData, err.to_string()))?;
            decoder.take(limit).read_to_end(out)?
        }
        _ => lz4_flex::frame::FrameDecoder::new(data).take(limit).read_to_end(out)?,
    };
    Ok(())
}

/// Decompresses a chunk's records and checks their CRC (when the writer stored one).
pub(super) fn decompress_chunk(file: &[u8], loc: &ChunkLoc) -> Result<Vec<u8>> {
    let corrupt = |reason: String| Error::CorruptRecord { offset: loc.record_offset, reason };
    let start = usize::try_from(loc.data_start).map_err(|_| corrupt("offset overflow".into()))?;
    let len = usize::try_from(loc.data_len).map_err(|_| corrupt("length overflow".into()))?;
    let data = file.get(start..start.saturating_add(len)).ok_or_else(|| corrupt("chunk past end".into()))?;
    if loc.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(corrupt(format!("chunk claims {} uncompressed bytes", loc.uncompressed_size)));
    }
    let size = loc.uncompressed_size as usize;
    // Grow the output as data really decompresses: a corrupt header must not reserve gigabytes up front.
    let mut out = Vec::with_capacity(match loc.compression.as_str() {
        "" => 0,
        _ => size.min(data.len().saturating_mul(16).saturating_add(1 << 16)),
    });
    let records = match loc.compression.as_str() {
        "" => data.to_vec(),
        kind @ ("zstd" | "lz4") => {
            decompress(kind, data, size as u64 + 1, &mut out)
                .map_err(|err| corrupt(format!("{kind}: {err}")))?;
            out
        }
        other => return Err(Error::UnknownCompression { compression: other.to_owned() }),
    };
    if records.len() != size {
        return Err(corrupt(format!("chunk decompressed to {} bytes, header says {size}", records.len())));
    }
    if loc.uncompressed_crc != 0 {
        let calculated = crc32fast::hash(&records);
        if calculated != loc.uncompressed_crc {
            return Err(Error::BadChunkCrc {
                chunk_offset: loc.record_offset,
                saved: loc.uncompressed_crc,
                calculated,
            });
        }
    }
    Ok(records)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `data` compressed by the C zstd and lz4 libraries, as native writers store chunks.
    fn compressed_by_c(data: &[u8]) -> (Vec<u8>, Vec<u8>) {
        let zstd_bytes = zstd::encode_all(data, 3).unwrap();
        let mut lz4_bytes = Vec::new();
        let mut encoder = lz4::EncoderBuilder::new().build(&mut lz4_bytes).unwrap();
        std::io::Write::write_all(&mut encoder, data).unwrap();
        encoder.finish().1.unwrap();
        (zstd_bytes, lz4_bytes)
    }

    /// The browser's pure-Rust decoders read what the C libraries write, byte for byte, stop at the limit,
    /// and refuse garbage with an error.
    #[test]
    fn pure_rust_decoders_match_the_c_ones() {
        let data: Vec<u8> =
            (0..200_000u32).map(|k| (k.wrapping_mul(2_654_435_761) >> 13) as u8 % 7).collect();
        let (zstd_bytes, lz4_bytes) = compressed_by_c(&data);
        for (kind, bytes) in [("zstd", &zstd_bytes), ("lz4", &lz4_bytes)] {
            let (mut c, mut pure) = (Vec::new(), Vec::new());
            decompress(kind, bytes, u64::MAX, &mut c).unwrap();
            decompress_pure(kind, bytes, u64::MAX, &mut pure).unwrap();
            assert_eq!(c, data, "{kind}");
            assert_eq!(pure, data, "{kind}");
            let mut short = Vec::new();
            decompress_pure(kind, bytes, 1000, &mut short).unwrap();
            assert_eq!(short, data[..1000], "{kind}");
            let mut junk = Vec::new();
            assert!(
                decompress_pure(kind, b"definitely not compressed", u64::MAX, &mut junk).is_err(),
                "{kind}"
            );
        }
    }

    /// The browser's decoders on damaged streams (bits flipped, cut short): an error or at most `limit`
    /// bytes, never a panic or an unbounded output.
    #[test]
    fn pure_rust_decoders_survive_damaged_streams() {
        let data: Vec<u8> =
            (0..50_000u32).map(|k| (k.wrapping_mul(2_654_435_761) >> 11) as u8 % 13).collect();
        let (zstd_bytes, lz4_bytes) = compressed_by_c(&data);
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (state >> 33) as usize
        };
        let limit = data.len() as u64 + 1;
        for (kind, bytes) in [("zstd", &zstd_bytes), ("lz4", &lz4_bytes)] {
            let mut errors = 0;
            for round in 0..400 {
                let mut damaged = bytes.clone();
                if round % 2 == 0 {
                    for _ in 0..1 + next() % 4 {
                        let at = next() % damaged.len();
                        damaged[at] ^= 1 << (next() % 8);
                    }
                } else {
                    damaged.truncate(next() % bytes.len());
                }
                let mut out = Vec::new();
                errors += decompress_pure(kind, &damaged, limit, &mut out).is_err() as usize;
                assert!(out.len() as u64 <= limit, "{kind} round {round}: {} bytes", out.len());
            }
            // Most damage is noticed (the rest flips literal bytes, or cuts a trailing checksum).
            assert!(errors > 200, "{kind}: only {errors} of 400 damaged streams were refused");
        }
    }
}
