//! `PointCloud2 -> LidarScan` on arbitrary layouts: the input's first bytes describe the fields, sizes and
//! byte order (what a CDR or protobuf cloud can claim), the rest is the point data.
#![no_main]

use input::cloud_from;
use libfuzzer_sys::fuzz_target;
use recording::pointcloud;

mod input {
    use recording::msgs::{FieldType, Header, PointCloud2, PointField};

    const NAMES: [&str; 10] =
        ["x", "y", "z", "intensity", "reflectivity", "t", "time", "timestamp", "offset_time", "ring"];

    fn u32_at(b: &[u8], i: usize) -> u32 {
        u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
    }

    /// Header: stamp (8), width, height, point_step, row_step (4 each, small values mostly), flags (1),
    /// field count (1), then 4 bytes per field (name, type, offset, count).
    pub fn cloud_from(input: &[u8]) -> Option<PointCloud2<'_>> {
        if input.len() < 26 {
            return None;
        }
        let stamp_ns = u64::from_le_bytes(input[..8].try_into().ok()?);
        // Mostly small sizes, sometimes anything: bit 1 of the flags picks.
        let flags = input[24];
        let size = |i: usize| if flags & 2 == 0 { u32_at(input, i) % 64 } else { u32_at(input, i) };
        let (width, height, point_step, row_step) = (size(8), size(12), size(16), size(20));
        let count = usize::from(input[25] % 12);
        let fields_end = 26 + 4 * count;
        let descriptions = input.get(26..fields_end)?;
        let fields = descriptions
            .chunks_exact(4)
            .map(|f| PointField {
                name: NAMES[usize::from(f[0]) % NAMES.len()].to_owned(),
                offset: u32::from(f[2]),
                datatype: FieldType::ALL[usize::from(f[1]) % FieldType::ALL.len()],
                count: u32::from(f[3] % 4),
            })
            .collect();
        Some(PointCloud2 {
            header: Header { stamp_ns, frame_id: "fuzz".to_owned() },
            height,
            width,
            fields,
            is_bigendian: flags & 1 == 1,
            point_step,
            row_step,
            data: &input[fields_end..],
            is_dense: false,
            pose: Default::default(),
        })
    }
}

fuzz_target!(|input: &[u8]| {
    let Some(cloud) = cloud_from(input) else { return };
    let _ = pointcloud::describe_layout(&cloud);
    if let Ok(scan) = pointcloud::scan_from_cloud(&cloud) {
        assert!(scan.points.len() as u64 <= u64::from(cloud.width) * u64::from(cloud.height));
        assert!(scan.points.iter().all(|p| p.position.is_finite()));
    }
});
