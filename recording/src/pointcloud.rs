//! Point clouds to `humanoidpano::LidarScan`: layout validation and decoding of any `PointCloud2` (ROS or
//! Foxglove), with a fast path for livox_ros_driver2, and `LivoxCustomMsg` scans. No wire decoding here.
//!
//! Per-point time, by the first field name found in this order (`time_offset_ns` is relative to the
//! header stamp, as `LidarPoint` defines it):
//! - `t`, `offset_time`: ns after the header stamp (Ouster, Livox converters), any numeric type;
//! - `time`: seconds relative to the header stamp (Velodyne, Hesai), any numeric type;
//! - `timestamp`: absolute time (livox_ros_driver2: float64 ns). Seconds are accepted too: the unit (ns or
//!   s) is chosen once per scan, from the first finite value, as the one that puts it nearer the header
//!   stamp; so 1.7e18 is ns and 1.7e9 is s for a wall-clock stamp, and a simulated stamp of 5e9 ns keeps
//!   5.05e9 in ns.
//!
//! Points with a non-finite coordinate (the "no return" marker of non-dense clouds) are dropped.
//! Times saturate at the `i64` range rather than wrap.

use glam::{DVec3, Vec3};
use humanoidpano::{Isometry3, LidarPoint, LidarScan};

use crate::msgs::types::{FieldType, Header, LivoxCustomMsg, PointCloud2, PointField};
use crate::{Error, Result};

/// Point clouds with more points than this are refused before anything is allocated.
pub const MAX_POINTS: u64 = 1 << 28;

/// One field of a [`PointLayout`] (`count` 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayoutField {
    pub name: &'static str,
    /// Byte offset inside the point.
    pub offset: u32,
    pub datatype: FieldType,
}

/// A fixed little-endian `PointCloud2` point layout: its fields and the bytes per point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PointLayout {
    pub fields: &'static [LayoutField],
    pub point_step: u32,
}

/// The livox_ros_driver2 `PointCloud2` layout (conventions.md, Sensors): x, y, z, intensity f32 at 0, 4,
/// 8, 12; tag u8 at 16; line u8 at 17; timestamp f64 (absolute ns) at 18; point_step 26; little-endian.
/// It has a dedicated decoding loop ([`CloudLayout::is_livox`]).
pub const LIVOX_LAYOUT: PointLayout = PointLayout {
    fields: &[
        LayoutField { name: "x", offset: 0, datatype: FieldType::F32 },
        LayoutField { name: "y", offset: 4, datatype: FieldType::F32 },
        LayoutField { name: "z", offset: 8, datatype: FieldType::F32 },
        LayoutField { name: "intensity", offset: 12, datatype: FieldType::F32 },
        LayoutField { name: "tag", offset: 16, datatype: FieldType::U8 },
        LayoutField { name: "line", offset: 17, datatype: FieldType::U8 },
        LayoutField { name: "timestamp", offset: 18, datatype: FieldType::F64 },
    ],
    point_step: 26,
};

/// [`LIVOX_LAYOUT`]'s point step and offsets, as constants for the packing and decoding loops.
const LIVOX_STEP: usize = LIVOX_LAYOUT.point_step as usize;
const LIVOX_X: usize = LIVOX_LAYOUT.offset_of("x");
const LIVOX_Y: usize = LIVOX_LAYOUT.offset_of("y");
const LIVOX_Z: usize = LIVOX_LAYOUT.offset_of("z");
const LIVOX_INTENSITY: usize = LIVOX_LAYOUT.offset_of("intensity");
const LIVOX_TAG: usize = LIVOX_LAYOUT.offset_of("tag");
const LIVOX_LINE: usize = LIVOX_LAYOUT.offset_of("line");
const LIVOX_TIMESTAMP: usize = LIVOX_LAYOUT.offset_of("timestamp");

impl PointLayout {
    /// The byte offset of field `name` (usable in constants; panics, at compile time there, when the
    /// layout has no such field).
    pub const fn offset_of(&self, name: &str) -> usize {
        let mut i = 0;
        while i < self.fields.len() {
            if const_str_eq(self.fields[i].name, name) {
                return self.fields[i].offset as usize;
            }
            i += 1;
        }
        panic!("no such field in the point layout");
    }

    /// The `PointCloud2` field list of this layout.
    pub fn point_fields(&self) -> Vec<PointField> {
        let field = |f: &LayoutField| PointField {
            name: f.name.to_owned(),
            offset: f.offset,
            datatype: f.datatype,
            count: 1,
        };
        self.fields.iter().map(field).collect()
    }

    /// A one-row, dense, little-endian cloud of this layout over `data` (`data.len() / point_step` points;
    /// a trailing partial point is not counted), with the identity pose.
    pub fn cloud<'a>(&self, header: Header, data: &'a [u8]) -> PointCloud2<'a> {
        let width = u32::try_from(data.len() / self.point_step as usize).unwrap_or(u32::MAX);
        PointCloud2 {
            header,
            height: 1,
            width,
            fields: self.point_fields(),
            is_bigendian: false,
            point_step: self.point_step,
            row_step: width.saturating_mul(self.point_step),
            data,
            is_dense: true,
            pose: Isometry3::IDENTITY,
        }
    }
}

/// `a == b` for constants (`PartialEq` is not const).
const fn const_str_eq(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// One point packed in [`LIVOX_LAYOUT`]; `timestamp_ns` is absolute, as livox_ros_driver2 stores it.
pub fn livox_point_bytes(
    position: Vec3,
    intensity: f32,
    tag: u8,
    line: u8,
    timestamp_ns: f64,
) -> [u8; LIVOX_STEP] {
    let mut point = [0u8; LIVOX_STEP];
    let mut put = |offset: usize, bytes: &[u8]| point[offset..offset + bytes.len()].copy_from_slice(bytes);
    put(LIVOX_X, &position.x.to_le_bytes());
    put(LIVOX_Y, &position.y.to_le_bytes());
    put(LIVOX_Z, &position.z.to_le_bytes());
    put(LIVOX_INTENSITY, &intensity.to_le_bytes());
    put(LIVOX_TAG, &[tag]);
    put(LIVOX_LINE, &[line]);
    put(LIVOX_TIMESTAMP, &timestamp_ns.to_le_bytes());
    point
}

/// Where one scalar of a point lives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FieldSlot {
    /// Byte offset inside the point.
    pub offset: usize,
    pub datatype: FieldType,
}

/// How a cloud's per-point time field is read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimeKind {
    /// `t` / `offset_time`: ns relative to the header stamp.
    OffsetNs,
    /// `time`: seconds relative to the header stamp.
    OffsetSeconds,
    /// `timestamp`: absolute ns or seconds since the epoch (decided per scan).
    Absolute,
}

/// A validated cloud layout: the slots of the fields a `LidarScan` needs.
#[derive(Clone, Debug, PartialEq)]
pub struct CloudLayout {
    pub x: FieldSlot,
    pub y: FieldSlot,
    pub z: FieldSlot,
    /// `intensity`, else `reflectivity`.
    pub intensity: Option<FieldSlot>,
    /// The time field, its name and how it is read.
    pub time: Option<(String, FieldSlot, TimeKind)>,
    pub point_step: usize,
    pub row_step: usize,
    pub width: usize,
    pub height: usize,
    pub is_bigendian: bool,
}

impl CloudLayout {
    /// Validates `cloud`'s layout against its data: every field inside `point_step`, rows inside
    /// `row_step`, `row_step * height` bytes present, x/y/z present, and at most [`MAX_POINTS`] points.
    pub fn of(cloud: &PointCloud2<'_>) -> Result<Self> {
        let point_step = u64::from(cloud.point_step);
        for field in &cloud.fields {
            let size = u64::from(field.datatype.size()) * u64::from(field.count);
            if u64::from(field.offset) + size > point_step {
                return Err(Error::FieldOverrunsPoint {
                    field: field.name.clone(),
                    offset: field.offset,
                    size: u32::try_from(size).unwrap_or(u32::MAX),
                    point_step: cloud.point_step,
                });
            }
        }
        let (width, height, row_step) =
            (u64::from(cloud.width), u64::from(cloud.height), u64::from(cloud.row_step));
        let points = width * height;
        if points > MAX_POINTS {
            return Err(Error::TooManyPoints {
                width: cloud.width,
                height: cloud.height,
                max_points: MAX_POINTS,
            });
        }
        if points > 0 && point_step * width > row_step {
            return Err(Error::RowOverrunsRowStep {
                point_step: cloud.point_step,
                width: cloud.width,
                row_step: cloud.row_step,
            });
        }
        // The last row needs only its points, not its padding.
        let needed = if points == 0 { 0 } else { row_step * (height - 1) + point_step * width };
        if (cloud.data.len() as u64) < needed {
            return Err(Error::Truncated {
                what: format!("PointCloud2 data ({width} x {height} points, row_step {row_step})"),
                offset: 0,
                needed: usize::try_from(needed).unwrap_or(usize::MAX),
                len: cloud.data.len(),
            });
        }
        let find = |name: &str| -> Option<FieldSlot> {
            cloud
                .fields
                .iter()
                .find(|f| f.name == name && f.count > 0)
                .map(|f| FieldSlot { offset: f.offset as usize, datatype: f.datatype })
        };
        let coordinate = |name: &str| {
            find(name).ok_or_else(|| Error::MissingField {
                field: name.to_owned(),
                available: field_names(&cloud.fields),
            })
        };
        let (x, y, z) = (coordinate("x")?, coordinate("y")?, coordinate("z")?);
        let intensity = find("intensity").or_else(|| find("reflectivity"));
        let time = [
            ("t", TimeKind::OffsetNs),
            ("offset_time", TimeKind::OffsetNs),
            ("time", TimeKind::OffsetSeconds),
        ]
        .into_iter()
        .chain([("timestamp", TimeKind::Absolute)])
        .find_map(|(name, kind)| find(name).map(|slot| (name.to_owned(), slot, kind)));
        Ok(Self {
            x,
            y,
            z,
            intensity,
            time,
            point_step: cloud.point_step as usize,
            row_step: cloud.row_step as usize,
            width: width as usize,
            height: height as usize,
            is_bigendian: cloud.is_bigendian,
        })
    }

    /// Whether this is [`LIVOX_LAYOUT`] (its x, y, z, intensity and timestamp slots, its point step,
    /// little-endian), which has a dedicated loop.
    pub fn is_livox(&self) -> bool {
        let at = |slot: FieldSlot, name: &str| {
            LIVOX_LAYOUT
                .fields
                .iter()
                .any(|f| f.name == name && slot.datatype == f.datatype && slot.offset == f.offset as usize)
        };
        !self.is_bigendian
            && self.point_step == LIVOX_STEP
            && at(self.x, "x")
            && at(self.y, "y")
            && at(self.z, "z")
            && self.intensity.is_some_and(|slot| at(slot, "intensity"))
            && self
                .time
                .as_ref()
                .is_some_and(|(_, slot, kind)| *kind == TimeKind::Absolute && at(*slot, "timestamp"))
    }
}

fn field_names(fields: &[PointField]) -> String {
    if fields.is_empty() {
        return "none".to_owned();
    }
    fields.iter().map(|f| f.name.as_str()).collect::<Vec<_>>().join(", ")
}

fn type_name(datatype: FieldType) -> &'static str {
    match datatype {
        FieldType::I8 => "i8",
        FieldType::U8 => "u8",
        FieldType::I16 => "i16",
        FieldType::U16 => "u16",
        FieldType::I32 => "i32",
        FieldType::U32 => "u32",
        FieldType::F32 => "f32",
        FieldType::F64 => "f64",
        FieldType::I64 => "i64",
        FieldType::U64 => "u64",
    }
}

/// The layout as one line for `hpano info`, e.g.
/// `x:f32@0 y:f32@4 z:f32@8 intensity:f32@12 tag:u8@16 line:u8@17 timestamp:f64@18 step 26`
/// (`[n]` after the type when `count > 1`; row padding and byte order when they are not the default).
pub fn describe_layout(cloud: &PointCloud2<'_>) -> String {
    let mut parts: Vec<String> = cloud
        .fields
        .iter()
        .map(|f| {
            let count = if f.count == 1 { String::new() } else { format!("[{}]", f.count) };
            format!("{}:{}{count}@{}", f.name, type_name(f.datatype), f.offset)
        })
        .collect();
    parts.push(format!("step {}", cloud.point_step));
    if u64::from(cloud.row_step) != u64::from(cloud.point_step) * u64::from(cloud.width) {
        parts.push(format!("row_step {}", cloud.row_step));
    }
    if cloud.height > 1 {
        parts.push(format!("height {}", cloud.height));
    }
    if cloud.is_bigendian {
        parts.push("big-endian".to_owned());
    }
    parts.join(" ")
}

/// Decodes `cloud` into a scan in `header.frame_id`: the cloud's `pose` (Foxglove clouds) is applied.
pub fn scan_from_cloud(cloud: &PointCloud2<'_>) -> Result<LidarScan> {
    let layout = CloudLayout::of(cloud)?;
    let stamp_ns = cloud.header.stamp_ns;
    let frame_id = cloud.header.frame_id.clone();
    if layout.width == 0 || layout.height == 0 {
        return Ok(LidarScan { stamp_ns, frame_id, points: Vec::new() });
    }
    // In bounds: CloudLayout::of checked row_step * (height - 1) + point_step * width <= data.len().
    let row_bytes = layout.point_step * layout.width;
    let rows = || (0..layout.height).map(|row| &cloud.data[row * layout.row_step..][..row_bytes]);
    let unit = match &layout.time {
        Some((_, slot, TimeKind::Absolute)) => rows()
            .flat_map(|row| row.chunks_exact(layout.point_step))
            .map(|p| read_f64(p, *slot, layout.is_bigendian))
            .find(|t| t.is_finite())
            .map(|t| absolute_unit(t, stamp_ns)),
        _ => None,
    };
    let mut points = Vec::with_capacity(layout.width * layout.height);
    let livox = layout.is_livox();
    for row in rows() {
        if livox {
            decode_livox_row(row, stamp_ns, unit, &mut points);
        } else {
            decode_generic_row(&layout, row, stamp_ns, unit, &mut points);
        }
    }
    let mut scan = LidarScan { stamp_ns, frame_id, points };
    if cloud.pose != Isometry3::IDENTITY {
        apply_pose(&mut scan, &cloud.pose);
    }
    Ok(scan)
}

/// Maps every point through `frame_from_points` (f64 arithmetic, stored back as f32). Points the pose
/// carries out of the f32 range are dropped, like other non-finite points.
pub fn apply_pose(scan: &mut LidarScan, frame_from_points: &Isometry3) {
    for point in &mut scan.points {
        point.position = frame_from_points.transform_point(point.position.as_dvec3()).as_vec3();
    }
    scan.points.retain(|point| point.position.is_finite());
}

/// Converts a `livox_ros_driver2/msg/CustomMsg`: time is `timebase + offset_time` made relative to the
/// header stamp; reflectivity becomes intensity. `point_num` is not trusted: the point list is.
pub fn scan_from_livox(msg: &LivoxCustomMsg) -> LidarScan {
    let stamp_ns = msg.header.stamp_ns;
    let base_offset = i128::from(msg.timebase) - i128::from(stamp_ns);
    let points = msg
        .points
        .iter()
        .filter(|p| p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
        .map(|p| LidarPoint {
            position: Vec3::new(p.x, p.y, p.z),
            intensity: f32::from(p.reflectivity),
            time_offset_ns: saturate_i64(base_offset + i128::from(p.offset_time)),
        })
        .collect();
    LidarScan { stamp_ns, frame_id: msg.header.frame_id.clone(), points }
}

fn saturate_i64(value: i128) -> i64 {
    value.clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64
}

/// Unit of an absolute `timestamp` field, chosen once per scan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum AbsoluteUnit {
    Ns,
    Seconds,
}

fn absolute_unit(first_value: f64, stamp_ns: u64) -> AbsoluteUnit {
    let stamp = stamp_ns as f64;
    if (first_value * 1e9 - stamp).abs() < (first_value - stamp).abs() {
        AbsoluteUnit::Seconds
    } else {
        AbsoluteUnit::Ns
    }
}

/// Absolute ns (as f64) minus the stamp, saturating (`as` casts of f64 saturate and map NaN to 0).
fn offset_from_absolute_ns(absolute_ns: f64, stamp_ns: u64) -> i64 {
    let absolute = absolute_ns as i128;
    saturate_i64(absolute.saturating_sub(i128::from(stamp_ns)))
}

fn decode_livox_row(row: &[u8], stamp_ns: u64, unit: Option<AbsoluteUnit>, points: &mut Vec<LidarPoint>) {
    // Fixed-size chunks make every byte index below a constant, so the loop has no bounds checks.
    let (chunks, _) = row.as_chunks::<LIVOX_STEP>();
    let f32_at = |p: &[u8; LIVOX_STEP], o: usize| f32::from_le_bytes([p[o], p[o + 1], p[o + 2], p[o + 3]]);
    let f64_at = |p: &[u8; LIVOX_STEP]| {
        let bytes: [u8; 8] = std::array::from_fn(|k| p[LIVOX_TIMESTAMP + k]);
        f64::from_le_bytes(bytes)
    };
    let scale = match unit {
        Some(AbsoluteUnit::Seconds) => 1e9,
        _ => 1.0,
    };
    // Times stay in i64 here (i128 arithmetic would slow the loop); a stamp beyond i64::MAX ns (year 2262)
    // saturates like the times do.
    let stamp = i64::try_from(stamp_ns).unwrap_or(i64::MAX);
    points.reserve(chunks.len());
    for p in chunks {
        let position = Vec3::new(f32_at(p, LIVOX_X), f32_at(p, LIVOX_Y), f32_at(p, LIVOX_Z));
        if !position.is_finite() {
            continue;
        }
        let time_ns = (f64_at(p) * scale) as i64;
        points.push(LidarPoint {
            position,
            intensity: f32_at(p, LIVOX_INTENSITY),
            time_offset_ns: time_ns.saturating_sub(stamp),
        });
    }
}

/// Reads one scalar as f64 (64-bit integers lose precision above 2^53, which no coordinate reaches).
#[inline]
fn read_f64(point: &[u8], slot: FieldSlot, big_endian: bool) -> f64 {
    macro_rules! read {
        ($t:ty, $n:literal) => {{
            let mut bytes = [0u8; $n];
            bytes.copy_from_slice(&point[slot.offset..slot.offset + $n]);
            if big_endian { <$t>::from_be_bytes(bytes) as f64 } else { <$t>::from_le_bytes(bytes) as f64 }
        }};
    }
    match slot.datatype {
        FieldType::I8 => read!(i8, 1),
        FieldType::U8 => read!(u8, 1),
        FieldType::I16 => read!(i16, 2),
        FieldType::U16 => read!(u16, 2),
        FieldType::I32 => read!(i32, 4),
        FieldType::U32 => read!(u32, 4),
        FieldType::F32 => read!(f32, 4),
        FieldType::F64 => read!(f64, 8),
        FieldType::I64 => read!(i64, 8),
        FieldType::U64 => read!(u64, 8),
    }
}

/// Reads an integer field exactly (for ns times); `None` for float fields.
#[inline]
fn read_i128(point: &[u8], slot: FieldSlot, big_endian: bool) -> Option<i128> {
    macro_rules! read {
        ($t:ty, $n:literal) => {{
            let mut bytes = [0u8; $n];
            bytes.copy_from_slice(&point[slot.offset..slot.offset + $n]);
            let value = if big_endian { <$t>::from_be_bytes(bytes) } else { <$t>::from_le_bytes(bytes) };
            Some(i128::from(value))
        }};
    }
    match slot.datatype {
        FieldType::I8 => read!(i8, 1),
        FieldType::U8 => read!(u8, 1),
        FieldType::I16 => read!(i16, 2),
        FieldType::U16 => read!(u16, 2),
        FieldType::I32 => read!(i32, 4),
        FieldType::U32 => read!(u32, 4),
        FieldType::I64 => read!(i64, 8),
        FieldType::U64 => read!(u64, 8),
        FieldType::F32 | FieldType::F64 => None,
    }
}

/// `unit`: the scan's absolute-time unit, when the time field is `timestamp`.
fn decode_generic_row(
    layout: &CloudLayout,
    row: &[u8],
    stamp_ns: u64,
    unit: Option<AbsoluteUnit>,
    points: &mut Vec<LidarPoint>,
) {
    let be = layout.is_bigendian;
    let time = layout.time.as_ref().map(|(_, slot, kind)| (*slot, *kind));
    for p in row.chunks_exact(layout.point_step) {
        let position =
            DVec3::new(read_f64(p, layout.x, be), read_f64(p, layout.y, be), read_f64(p, layout.z, be))
                .as_vec3();
        if !position.is_finite() {
            continue;
        }
        let intensity = layout.intensity.map_or(0.0, |slot| read_f64(p, slot, be) as f32);
        let time_offset_ns = match time {
            None => 0,
            Some((slot, TimeKind::OffsetNs)) => match read_i128(p, slot, be) {
                Some(ns) => saturate_i64(ns),
                None => read_f64(p, slot, be).round() as i64,
            },
            Some((slot, TimeKind::OffsetSeconds)) => (read_f64(p, slot, be) * 1e9).round() as i64,
            Some((slot, TimeKind::Absolute)) => match (read_i128(p, slot, be), unit) {
                (Some(value), Some(AbsoluteUnit::Seconds)) => {
                    saturate_i64(value.saturating_mul(1_000_000_000).saturating_sub(i128::from(stamp_ns)))
                }
                (Some(ns), _) => saturate_i64(ns - i128::from(stamp_ns)),
                (None, Some(AbsoluteUnit::Seconds)) => {
                    offset_from_absolute_ns(read_f64(p, slot, be) * 1e9, stamp_ns)
                }
                (None, _) => offset_from_absolute_ns(read_f64(p, slot, be), stamp_ns),
            },
        };
        points.push(LidarPoint { position, intensity, time_offset_ns });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::types::Header;

    fn livox_point(x: f32, y: f32, z: f32, intensity: f32, timestamp: f64) -> Vec<u8> {
        livox_point_bytes(Vec3::new(x, y, z), intensity, 7, 3, timestamp).to_vec()
    }

    fn livox_fields() -> Vec<PointField> {
        LIVOX_LAYOUT.point_fields()
    }

    fn cloud<'a>(fields: Vec<PointField>, point_step: u32, width: u32, data: &'a [u8]) -> PointCloud2<'a> {
        PointCloud2 {
            header: Header { stamp_ns: 1_700_000_000_000_000_000, frame_id: "livox_frame".into() },
            height: 1,
            width,
            fields,
            is_bigendian: false,
            point_step,
            row_step: point_step * width,
            data,
            is_dense: true,
            pose: Isometry3::IDENTITY,
        }
    }

    #[test]
    fn livox_fast_path_matches_generic_path() {
        let stamp = 1_700_000_000_000_000_000u64;
        let mut data = livox_point(1.0, 2.0, 3.0, 40.0, (stamp + 1_000) as f64);
        data.extend(livox_point(f32::NAN, 0.0, 0.0, 1.0, stamp as f64));
        data.extend(livox_point(-4.0, 5.5, 0.25, 255.0, (stamp - 2_048) as f64));
        let c = cloud(livox_fields(), 26, 3, &data);
        assert_eq!(LIVOX_LAYOUT.cloud(c.header.clone(), &data), c);
        let layout = CloudLayout::of(&c).unwrap();
        assert!(layout.is_livox());
        let scan = scan_from_cloud(&c).unwrap();
        assert_eq!(scan.points.len(), 2, "the NaN point is dropped");
        assert_eq!(scan.points[0].position, Vec3::new(1.0, 2.0, 3.0));
        assert_eq!(scan.points[0].intensity, 40.0);
        // f64 holds 1.7e18 to 256 ns.
        assert!((scan.points[0].time_offset_ns - 1_000).abs() <= 256, "{}", scan.points[0].time_offset_ns);
        assert!((scan.points[1].time_offset_ns + 2_048).abs() <= 256);
        let mut generic = Vec::new();
        decode_generic_row(&layout, &data, stamp, Some(AbsoluteUnit::Ns), &mut generic);
        assert_eq!(generic, scan.points);
        assert_eq!(
            describe_layout(&c),
            "x:f32@0 y:f32@4 z:f32@8 intensity:f32@12 tag:u8@16 line:u8@17 timestamp:f64@18 step 26"
        );
    }

    /// The packed bytes sit where conventions.md says, written independently of the layout table.
    #[test]
    fn livox_point_bytes_follow_the_documented_offsets() {
        let bytes = livox_point_bytes(Vec3::new(1.0, -2.0, 0.5), 42.0, 9, 3, 1.5e18);
        assert_eq!(f32::from_le_bytes(bytes[0..4].try_into().unwrap()), 1.0);
        assert_eq!(f32::from_le_bytes(bytes[4..8].try_into().unwrap()), -2.0);
        assert_eq!(f32::from_le_bytes(bytes[8..12].try_into().unwrap()), 0.5);
        assert_eq!(f32::from_le_bytes(bytes[12..16].try_into().unwrap()), 42.0);
        assert_eq!((bytes[16], bytes[17]), (9, 3));
        assert_eq!(f64::from_le_bytes(bytes[18..26].try_into().unwrap()), 1.5e18);
        assert_eq!(LIVOX_LAYOUT.point_step, 26);
    }

    #[test]
    fn timestamp_unit_is_the_one_nearer_the_stamp() {
        assert_eq!(absolute_unit(1.7e18, 1_700_000_000_000_000_000), AbsoluteUnit::Ns);
        assert_eq!(absolute_unit(1.7e9 + 0.05, 1_700_000_000_000_000_000), AbsoluteUnit::Seconds);
        assert_eq!(absolute_unit(5.05e9, 5_000_000_000), AbsoluteUnit::Ns);
        assert_eq!(absolute_unit(5.05, 5_000_000_000), AbsoluteUnit::Seconds);
    }

    #[test]
    fn livox_custom_msg_times_are_relative_to_the_stamp() {
        use crate::msgs::types::LivoxPoint;
        let msg = LivoxCustomMsg {
            header: Header { stamp_ns: 1_000, frame_id: "livox_frame".into() },
            timebase: 900,
            point_num: 2,
            points: vec![
                LivoxPoint { offset_time: 0, x: 1.0, y: 0.0, z: 0.0, reflectivity: 9, tag: 0, line: 1 },
                LivoxPoint { offset_time: 250, x: 0.0, y: 2.0, z: 0.0, reflectivity: 200, tag: 0, line: 2 },
            ],
            ..Default::default()
        };
        let scan = scan_from_livox(&msg);
        let times: Vec<i64> = scan.points.iter().map(|p| p.time_offset_ns).collect();
        assert_eq!(times, [-100, 150]);
        assert_eq!(scan.points[1].intensity, 200.0);
        assert_eq!(scan.frame_id, "livox_frame");
    }
}
