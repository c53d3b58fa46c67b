//! Bad input is expected input: the Foxglove decoder (`protobuf`), point-cloud layouts (`clouds`) and image
//! helpers (`images`) give typed errors on truncated or garbage bytes, exact results on small cases.

mod clouds;
mod images;
mod protobuf;

use recording::msgs::Header;

const STAMP_NS: u64 = 1_700_000_000_123_456_789;

fn header(frame_id: &str) -> Header {
    Header { stamp_ns: STAMP_NS, frame_id: frame_id.to_owned() }
}

/// A deterministic byte stream (64-bit LCG), so garbage tests are reproducible without a rand dependency.
fn garbage(seed: u64, len: usize) -> Vec<u8> {
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (0..len)
        .map(|_| {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 56) as u8
        })
        .collect()
}

/// Little-endian bytes of `values`.
fn f32_le(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}
