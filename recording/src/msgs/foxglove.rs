//! Foxglove protobuf messages (`foxglove.CompressedImage`, `RawImage`, `PointCloud`, `FrameTransform(s)`):
//! a bounds-checked protobuf wire decoder into the typed messages, and a minimal encoder for test data.
//! Must not read MCAP containers or interpret pixels/points; it only maps wire fields to typed structs.
//!
//! Field numbers and wire types follow github.com/foxglove/schemas (`schemas/proto/foxglove/*.proto`):
//! sizes such as `RawImage.width` and `PointCloud.point_stride` are `fixed32`, not varints.
//! The decoder follows proto3 semantics: fields may come in any order, unknown fields are skipped, a
//! repeated singular scalar keeps its last value and a repeated singular sub-message is merged.

use glam::{DQuat, DVec3};
use humanoidpano::Isometry3;

use crate::msgs::types::{
    CompressedImage, FieldType, Header, Image, PointCloud2, PointField, TfMessage, TransformStamped,
};
use crate::{Error, Result};

/// The `message_encoding` (and schema encoding) of Foxglove protobuf channels in MCAP.
pub const MESSAGE_ENCODING: &str = "protobuf";

/// Schema names this module decodes.
pub const SCHEMA_NAMES: [&str; 5] = [
    "foxglove.CompressedImage",
    "foxglove.RawImage",
    "foxglove.PointCloud",
    "foxglove.FrameTransform",
    "foxglove.FrameTransforms",
];

/// A decoded Foxglove message, as the encoding-neutral typed structs.
#[derive(Clone, Debug, PartialEq)]
pub enum FoxgloveMsg<'a> {
    /// `foxglove.CompressedImage`.
    CompressedImage(CompressedImage<'a>),
    /// `foxglove.RawImage` (`is_bigendian` false: Foxglove raw images are little-endian).
    Image(Image<'a>),
    /// `foxglove.PointCloud` as a one-row cloud whose `pose` is the cloud's `frame_from_points`.
    PointCloud2(PointCloud2<'a>),
    /// `foxglove.FrameTransform` (one transform) or `foxglove.FrameTransforms`.
    Tf(TfMessage),
}

/// Whether [`decode`] knows `schema_name`.
pub fn is_supported(schema_name: &str) -> bool {
    SCHEMA_NAMES.contains(&schema_name)
}

/// Decodes one protobuf message of the Foxglove schema `schema_name`. Blobs borrow from `data`.
pub fn decode<'a>(schema_name: &str, data: &'a [u8]) -> Result<FoxgloveMsg<'a>> {
    match schema_name {
        "foxglove.CompressedImage" => decode_compressed_image(data).map(FoxgloveMsg::CompressedImage),
        "foxglove.RawImage" => decode_raw_image(data).map(FoxgloveMsg::Image),
        "foxglove.PointCloud" => decode_point_cloud(data).map(FoxgloveMsg::PointCloud2),
        "foxglove.FrameTransform" => {
            let transform = decode_frame_transform(data)?;
            Ok(FoxgloveMsg::Tf(TfMessage { transforms: vec![transform] }))
        }
        "foxglove.FrameTransforms" => decode_frame_transforms(data).map(FoxgloveMsg::Tf),
        _ => Err(Error::UnsupportedSchema {
            schema: schema_name.to_owned(),
            encoding: MESSAGE_ENCODING.to_owned(),
        }),
    }
}

/// Decodes `foxglove.CompressedImage`.
pub fn decode_compressed_image(data: &[u8]) -> Result<CompressedImage<'_>> {
    const WHAT: &str = "foxglove.CompressedImage";
    let mut header = Header::default();
    let mut format = String::new();
    let mut blob: &[u8] = &[];
    let mut reader = Reader::new(data, WHAT);
    while let Some((number, value)) = reader.next_field()? {
        match number {
            1 => header.stamp_ns = merge_timestamp(header.stamp_ns, value.bytes(WHAT, "timestamp")?)?,
            2 => blob = value.bytes(WHAT, "data")?,
            3 => format = value.string(WHAT, "format")?,
            4 => header.frame_id = value.string(WHAT, "frame_id")?,
            _ => {}
        }
    }
    Ok(CompressedImage { header, format, data: blob })
}

/// Decodes `foxglove.RawImage`.
pub fn decode_raw_image(data: &[u8]) -> Result<Image<'_>> {
    const WHAT: &str = "foxglove.RawImage";
    let mut image = Image {
        header: Header::default(),
        height: 0,
        width: 0,
        encoding: String::new(),
        is_bigendian: false,
        step: 0,
        data: &[],
    };
    let mut reader = Reader::new(data, WHAT);
    while let Some((number, value)) = reader.next_field()? {
        match number {
            1 => {
                image.header.stamp_ns =
                    merge_timestamp(image.header.stamp_ns, value.bytes(WHAT, "timestamp")?)?
            }
            2 => image.width = value.fixed32(WHAT, "width")?,
            3 => image.height = value.fixed32(WHAT, "height")?,
            4 => image.encoding = value.string(WHAT, "encoding")?,
            5 => image.step = value.fixed32(WHAT, "step")?,
            6 => image.data = value.bytes(WHAT, "data")?,
            7 => image.header.frame_id = value.string(WHAT, "frame_id")?,
            _ => {}
        }
    }
    Ok(image)
}

/// Decodes `foxglove.PointCloud` into a one-row [`PointCloud2`]: `width = data.len() / point_stride`
/// (a trailing partial point is dropped, as Foxglove's viewer does), `point_step = row_step / width =
/// point_stride`, little-endian, `count` 1 per field. Fields of type `UNKNOWN` or of an enum value newer
/// than this decoder cannot be read and are left out; the others stay usable.
pub fn decode_point_cloud(data: &[u8]) -> Result<PointCloud2<'_>> {
    const WHAT: &str = "foxglove.PointCloud";
    let mut header = Header::default();
    let mut pose = PoseParts::default();
    let mut point_stride = 0u32;
    let mut fields = Vec::new();
    let mut blob: &[u8] = &[];
    let mut reader = Reader::new(data, WHAT);
    while let Some((number, value)) = reader.next_field()? {
        match number {
            1 => header.stamp_ns = merge_timestamp(header.stamp_ns, value.bytes(WHAT, "timestamp")?)?,
            2 => header.frame_id = value.string(WHAT, "frame_id")?,
            3 => pose.merge(value.bytes(WHAT, "pose")?)?,
            4 => point_stride = value.fixed32(WHAT, "point_stride")?,
            5 => {
                if let Some(field) = decode_packed_element_field(value.bytes(WHAT, "fields")?)? {
                    fields.push(field);
                }
            }
            6 => blob = value.bytes(WHAT, "data")?,
            _ => {}
        }
    }
    let width = if point_stride == 0 {
        if !blob.is_empty() {
            return Err(Error::BadLayout(format!("{WHAT}: point_stride 0 with {} data bytes", blob.len())));
        }
        0
    } else {
        blob.len() / point_stride as usize
    };
    let width = u32::try_from(width)
        .map_err(|_| Error::InvalidValue { what: format!("{WHAT} point count"), value: width.to_string() })?;
    let used = width as usize * point_stride as usize;
    Ok(PointCloud2 {
        header,
        height: 1,
        width,
        fields,
        is_bigendian: false,
        point_step: point_stride,
        row_step: width.saturating_mul(point_stride),
        data: &blob[..used],
        is_dense: false,
        pose: pose.to_isometry(WHAT)?,
    })
}

/// Decodes `foxglove.FrameTransform` as `parent_from_child` (Foxglove's "transform from parent frame to
/// child frame" is the child's pose in the parent, the same as a ROS `/tf` entry).
pub fn decode_frame_transform(data: &[u8]) -> Result<TransformStamped> {
    const WHAT: &str = "foxglove.FrameTransform";
    let mut header = Header::default();
    let mut child_frame_id = String::new();
    let mut pose = PoseParts::default();
    let mut reader = Reader::new(data, WHAT);
    while let Some((number, value)) = reader.next_field()? {
        match number {
            1 => header.stamp_ns = merge_timestamp(header.stamp_ns, value.bytes(WHAT, "timestamp")?)?,
            2 => header.frame_id = value.string(WHAT, "parent_frame_id")?,
            3 => child_frame_id = value.string(WHAT, "child_frame_id")?,
            4 => merge_vector3(&mut pose.position, value.bytes(WHAT, "translation")?)?,
            5 => merge_quaternion(&mut pose.orientation, value.bytes(WHAT, "rotation")?)?,
            _ => {}
        }
    }
    Ok(TransformStamped { header, child_frame_id, parent_from_child: pose.to_isometry(WHAT)? })
}

/// Decodes `foxglove.FrameTransforms`.
pub fn decode_frame_transforms(data: &[u8]) -> Result<TfMessage> {
    const WHAT: &str = "foxglove.FrameTransforms";
    let mut transforms = Vec::new();
    let mut reader = Reader::new(data, WHAT);
    while let Some((number, value)) = reader.next_field()? {
        if number == 1 {
            transforms.push(decode_frame_transform(value.bytes(WHAT, "transforms")?)?);
        }
    }
    Ok(TfMessage { transforms })
}

fn decode_packed_element_field(data: &[u8]) -> Result<Option<PointField>> {
    const WHAT: &str = "foxglove.PackedElementField";
    let mut name = String::new();
    let mut offset = 0u32;
    let mut numeric_type = 0u64;
    let mut reader = Reader::new(data, WHAT);
    while let Some((number, value)) = reader.next_field()? {
        match number {
            1 => name = value.string(WHAT, "name")?,
            2 => offset = value.fixed32(WHAT, "offset")?,
            3 => numeric_type = value.varint(WHAT, "type")?,
            _ => {}
        }
    }
    let datatype = match numeric_type {
        1 => FieldType::U8,
        2 => FieldType::I8,
        3 => FieldType::U16,
        4 => FieldType::I16,
        5 => FieldType::U32,
        6 => FieldType::I32,
        7 => FieldType::F32,
        8 => FieldType::F64,
        _ => return Ok(None),
    };
    Ok(Some(PointField { name, offset, datatype, count: 1 }))
}

/// `foxglove.PackedElementField.NumericType` of a field type; `None` for the 64-bit integers that
/// `sensor_msgs/PointField` cannot hold either.
fn numeric_type(datatype: FieldType) -> Option<u64> {
    Some(match datatype {
        FieldType::U8 => 1,
        FieldType::I8 => 2,
        FieldType::U16 => 3,
        FieldType::I16 => 4,
        FieldType::U32 => 5,
        FieldType::I32 => 6,
        FieldType::F32 => 7,
        FieldType::F64 => 8,
        FieldType::I64 | FieldType::U64 => return None,
    })
}

/// `google.protobuf.Timestamp` merged onto a previous value (proto3 merge of a repeated sub-message).
fn merge_timestamp(previous_ns: u64, data: &[u8]) -> Result<u64> {
    const WHAT: &str = "google.protobuf.Timestamp";
    let mut seconds = (previous_ns / 1_000_000_000) as i64;
    let mut nanos = (previous_ns % 1_000_000_000) as i64;
    let mut reader = Reader::new(data, WHAT);
    while let Some((number, value)) = reader.next_field()? {
        match number {
            // int64 and int32 are two's complement varints (negative int32 is sign-extended to 10 bytes).
            1 => seconds = value.varint(WHAT, "seconds")? as i64,
            2 => nanos = value.varint(WHAT, "nanos")? as i64,
            _ => {}
        }
    }
    let total = i128::from(seconds) * 1_000_000_000 + i128::from(nanos);
    u64::try_from(total).map_err(|_| Error::InvalidValue {
        what: format!("{WHAT} (seconds {seconds}, nanos {nanos}) as ns since the epoch"),
        value: total.to_string(),
    })
}

/// Position and orientation as read so far; a quaternion of zero norm is the identity (what an
/// absent `rotation` / `orientation` decodes to, and the `w = 1` default of Foxglove's other encodings).
#[derive(Default)]
struct PoseParts {
    position: DVec3,
    orientation: [f64; 4],
}

impl PoseParts {
    fn merge(&mut self, data: &[u8]) -> Result<()> {
        const WHAT: &str = "foxglove.Pose";
        let mut reader = Reader::new(data, WHAT);
        while let Some((number, value)) = reader.next_field()? {
            match number {
                1 => merge_vector3(&mut self.position, value.bytes(WHAT, "position")?)?,
                2 => merge_quaternion(&mut self.orientation, value.bytes(WHAT, "orientation")?)?,
                _ => {}
            }
        }
        Ok(())
    }

    fn to_isometry(&self, what: &str) -> Result<Isometry3> {
        let [x, y, z, w] = self.orientation;
        if !self.position.is_finite() {
            return Err(Error::InvalidValue {
                what: format!("{what} translation"),
                value: self.position.to_string(),
            });
        }
        if ![x, y, z, w].iter().all(|c| c.is_finite()) {
            return Err(Error::InvalidValue {
                what: format!("{what} rotation"),
                value: format!("({x}, {y}, {z}, {w})"),
            });
        }
        let rotation = if x == 0.0 && y == 0.0 && z == 0.0 && w == 0.0 {
            DQuat::IDENTITY
        } else {
            DQuat::from_xyzw(x, y, z, w)
        };
        let rotation = rotation.normalize();
        if !rotation.is_finite() {
            // A quaternion whose squared norm underflows cannot be normalised.
            return Err(Error::InvalidValue {
                what: format!("{what} rotation (cannot be normalised)"),
                value: format!("({x}, {y}, {z}, {w})"),
            });
        }
        Ok(Isometry3::new(rotation, self.position))
    }
}

fn merge_vector3(vector: &mut DVec3, data: &[u8]) -> Result<()> {
    const WHAT: &str = "foxglove.Vector3";
    let mut reader = Reader::new(data, WHAT);
    while let Some((number, value)) = reader.next_field()? {
        match number {
            1 => vector.x = value.double(WHAT, "x")?,
            2 => vector.y = value.double(WHAT, "y")?,
            3 => vector.z = value.double(WHAT, "z")?,
            _ => {}
        }
    }
    Ok(())
}

fn merge_quaternion(xyzw: &mut [f64; 4], data: &[u8]) -> Result<()> {
    const WHAT: &str = "foxglove.Quaternion";
    let mut reader = Reader::new(data, WHAT);
    while let Some((number, value)) = reader.next_field()? {
        match number {
            1 => xyzw[0] = value.double(WHAT, "x")?,
            2 => xyzw[1] = value.double(WHAT, "y")?,
            3 => xyzw[2] = value.double(WHAT, "z")?,
            4 => xyzw[3] = value.double(WHAT, "w")?,
            _ => {}
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------------------
// Wire format

/// One field's value as it appears on the wire.
#[derive(Clone, Copy, Debug)]
enum Wire<'a> {
    Varint(u64),
    Fixed64(u64),
    Bytes(&'a [u8]),
    Fixed32(u32),
}

impl<'a> Wire<'a> {
    fn kind(self) -> &'static str {
        match self {
            Wire::Varint(_) => "varint",
            Wire::Fixed64(_) => "fixed64",
            Wire::Bytes(_) => "length-delimited",
            Wire::Fixed32(_) => "fixed32",
        }
    }

    fn mismatch(self, message: &str, field: &str, expected: &str) -> Error {
        Error::InvalidValue {
            what: format!("{message}.{field} wire type (expected {expected})"),
            value: self.kind().to_owned(),
        }
    }

    fn varint(self, message: &str, field: &str) -> Result<u64> {
        match self {
            Wire::Varint(v) => Ok(v),
            other => Err(other.mismatch(message, field, "varint")),
        }
    }

    fn fixed32(self, message: &str, field: &str) -> Result<u32> {
        match self {
            Wire::Fixed32(v) => Ok(v),
            other => Err(other.mismatch(message, field, "fixed32")),
        }
    }

    fn double(self, message: &str, field: &str) -> Result<f64> {
        match self {
            Wire::Fixed64(v) => Ok(f64::from_bits(v)),
            other => Err(other.mismatch(message, field, "fixed64")),
        }
    }

    fn bytes(self, message: &str, field: &str) -> Result<&'a [u8]> {
        match self {
            Wire::Bytes(v) => Ok(v),
            other => Err(other.mismatch(message, field, "length-delimited")),
        }
    }

    fn string(self, message: &str, field: &str) -> Result<String> {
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
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> Reader<'a> {
    fn new(buf: &'a [u8], what: &'static str) -> Self {
        Self { buf, pos: 0, what }
    }

    fn truncated(&self, needed: usize) -> Error {
        Error::Truncated { what: self.what.to_owned(), offset: self.pos, needed, len: self.buf.len() }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let end =
            self.pos.checked_add(n).filter(|&end| end <= self.buf.len()).ok_or_else(|| self.truncated(n))?;
        let bytes = &self.buf[self.pos..end];
        self.pos = end;
        Ok(bytes)
    }

    fn varint(&mut self) -> Result<u64> {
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
    fn next_field(&mut self) -> Result<Option<(u64, Wire<'a>)>> {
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

// ---------------------------------------------------------------------------------------------------------
// Encoder (for test data and fixtures)

/// A minimal protobuf writer, used to build Foxglove test data and fixture recordings. Scalars equal to
/// their proto3 default are omitted, as canonical encoders do; sub-messages are always written.
#[derive(Debug, Default)]
struct Writer {
    buf: Vec<u8>,
}

impl Writer {
    fn varint_raw(&mut self, mut value: u64) {
        while value >= 0x80 {
            self.buf.push((value as u8) | 0x80);
            value >>= 7;
        }
        self.buf.push(value as u8);
    }

    fn key(&mut self, number: u32, wire_type: u8) {
        self.varint_raw((u64::from(number) << 3) | u64::from(wire_type));
    }

    fn varint(&mut self, number: u32, value: u64) {
        if value != 0 {
            self.key(number, 0);
            self.varint_raw(value);
        }
    }

    fn fixed32(&mut self, number: u32, value: u32) {
        if value != 0 {
            self.key(number, 5);
            self.buf.extend_from_slice(&value.to_le_bytes());
        }
    }

    fn double(&mut self, number: u32, value: f64) {
        if value.to_bits() != 0 {
            self.key(number, 1);
            self.buf.extend_from_slice(&value.to_le_bytes());
        }
    }

    fn bytes(&mut self, number: u32, value: &[u8]) {
        if !value.is_empty() {
            self.key(number, 2);
            self.varint_raw(value.len() as u64);
            self.buf.extend_from_slice(value);
        }
    }

    fn message(&mut self, number: u32, build: impl FnOnce(&mut Writer)) {
        let mut inner = Writer::default();
        build(&mut inner);
        self.key(number, 2);
        self.varint_raw(inner.buf.len() as u64);
        self.buf.extend_from_slice(&inner.buf);
    }

    fn timestamp(&mut self, number: u32, stamp_ns: u64) {
        self.message(number, |w| {
            w.varint(1, stamp_ns / 1_000_000_000);
            w.varint(2, stamp_ns % 1_000_000_000);
        });
    }

    fn vector3(&mut self, number: u32, v: DVec3) {
        self.message(number, |w| {
            w.double(1, v.x);
            w.double(2, v.y);
            w.double(3, v.z);
        });
    }

    fn quaternion(&mut self, number: u32, q: DQuat) {
        self.message(number, |w| {
            w.double(1, q.x);
            w.double(2, q.y);
            w.double(3, q.z);
            w.double(4, q.w);
        });
    }
}

/// Encodes `foxglove.CompressedImage` (for test data and fixtures).
pub fn encode_compressed_image(image: &CompressedImage<'_>) -> Vec<u8> {
    let mut w = Writer::default();
    w.timestamp(1, image.header.stamp_ns);
    w.bytes(2, image.data);
    w.bytes(3, image.format.as_bytes());
    w.bytes(4, image.header.frame_id.as_bytes());
    w.buf
}

/// Encodes `foxglove.RawImage` (for test data and fixtures). Foxglove raw images are little-endian, so a
/// big-endian image with 16- or 32-bit samples is refused.
pub fn encode_raw_image(image: &Image<'_>) -> Result<Vec<u8>> {
    let multi_byte =
        !matches!(image.encoding.as_str(), "rgb8" | "bgr8" | "rgba8" | "bgra8" | "mono8" | "8UC1");
    if image.is_bigendian && multi_byte {
        return Err(Error::InvalidValue {
            what: "foxglove.RawImage encoder: is_bigendian (Foxglove raw images are little-endian)"
                .to_owned(),
            value: image.encoding.clone(),
        });
    }
    let mut w = Writer::default();
    w.timestamp(1, image.header.stamp_ns);
    w.fixed32(2, image.width);
    w.fixed32(3, image.height);
    w.bytes(4, image.encoding.as_bytes());
    w.fixed32(5, image.step);
    w.bytes(6, image.data);
    w.bytes(7, image.header.frame_id.as_bytes());
    Ok(w.buf)
}

/// Encodes a [`PointCloud2`] as `foxglove.PointCloud` (for test data and fixtures). The rows are packed
/// (row padding dropped); `pose` becomes the cloud's pose. Refused: big-endian data, fields with
/// `count != 1` or 64-bit integer types (not expressible in Foxglove's schema), a layout whose rows do not
/// fit `data`.
pub fn encode_point_cloud(cloud: &PointCloud2<'_>) -> Result<Vec<u8>> {
    let refuse = |what: &str, value: String| Error::InvalidValue {
        what: format!("foxglove.PointCloud encoder: {what}"),
        value,
    };
    if cloud.is_bigendian {
        return Err(refuse("is_bigendian", "true".to_owned()));
    }
    let mut fields = Vec::with_capacity(cloud.fields.len());
    for field in &cloud.fields {
        if field.count != 1 {
            return Err(refuse(&format!("count of field {:?}", field.name), field.count.to_string()));
        }
        let numeric = numeric_type(field.datatype).ok_or_else(|| {
            refuse(&format!("type of field {:?}", field.name), format!("{:?}", field.datatype))
        })?;
        fields.push((field, numeric));
    }
    let row_bytes = cloud.width as usize * cloud.point_step as usize;
    let mut packed = Vec::with_capacity(row_bytes * cloud.height as usize);
    for row in 0..cloud.height as usize {
        let start = row * cloud.row_step as usize;
        let bytes = cloud
            .data
            .get(start..start + row_bytes)
            .ok_or_else(|| refuse(&format!("row {row} past the data"), cloud.data.len().to_string()))?;
        packed.extend_from_slice(bytes);
    }
    let mut w = Writer::default();
    w.timestamp(1, cloud.header.stamp_ns);
    w.bytes(2, cloud.header.frame_id.as_bytes());
    w.message(3, |w| {
        w.vector3(1, cloud.pose.translation);
        w.quaternion(2, cloud.pose.rotation);
    });
    w.fixed32(4, cloud.point_step);
    for (field, numeric) in fields {
        w.message(5, |w| {
            w.bytes(1, field.name.as_bytes());
            w.fixed32(2, field.offset);
            w.varint(3, numeric);
        });
    }
    w.bytes(6, &packed);
    Ok(w.buf)
}

fn write_frame_transform(w: &mut Writer, transform: &TransformStamped) {
    w.timestamp(1, transform.header.stamp_ns);
    w.bytes(2, transform.header.frame_id.as_bytes());
    w.bytes(3, transform.child_frame_id.as_bytes());
    w.vector3(4, transform.parent_from_child.translation);
    w.quaternion(5, transform.parent_from_child.rotation);
}

/// Encodes `foxglove.FrameTransform` (for test data and fixtures).
pub fn encode_frame_transform(transform: &TransformStamped) -> Vec<u8> {
    let mut w = Writer::default();
    write_frame_transform(&mut w, transform);
    w.buf
}

/// Encodes `foxglove.FrameTransforms` (for test data and fixtures).
pub fn encode_frame_transforms(tf: &TfMessage) -> Vec<u8> {
    let mut w = Writer::default();
    for transform in &tf.transforms {
        w.message(1, |w| write_frame_transform(w, transform));
    }
    w.buf
}

// ---------------------------------------------------------------------------------------------------------
// Schema records (for writing Foxglove recordings)

/// A field of a `.proto` message: name, number, `FieldDescriptorProto.Type`, type name (for messages and
/// enums), repeated.
type ProtoField = (&'static str, u32, u64, &'static str, bool);

const TYPE_DOUBLE: u64 = 1;
const TYPE_INT64: u64 = 3;
const TYPE_INT32: u64 = 5;
const TYPE_FIXED32: u64 = 7;
const TYPE_STRING: u64 = 9;
const TYPE_MESSAGE: u64 = 11;
const TYPE_BYTES: u64 = 12;
const TYPE_ENUM: u64 = 14;

/// One `.proto` file of the schemas above: (file name, package, dependencies, message name, fields).
struct ProtoFile {
    name: &'static str,
    package: &'static str,
    dependencies: &'static [&'static str],
    message: &'static str,
    fields: &'static [ProtoField],
}

const TIMESTAMP_PROTO: &str = "google/protobuf/timestamp.proto";

/// The files, dependencies first, transcribed from github.com/foxglove/schemas (`schemas/proto`).
const PROTO_FILES: [ProtoFile; 10] = [
    ProtoFile {
        name: TIMESTAMP_PROTO,
        package: "google.protobuf",
        dependencies: &[],
        message: "Timestamp",
        fields: &[("seconds", 1, TYPE_INT64, "", false), ("nanos", 2, TYPE_INT32, "", false)],
    },
    ProtoFile {
        name: "foxglove/Vector3.proto",
        package: "foxglove",
        dependencies: &[],
        message: "Vector3",
        fields: &[
            ("x", 1, TYPE_DOUBLE, "", false),
            ("y", 2, TYPE_DOUBLE, "", false),
            ("z", 3, TYPE_DOUBLE, "", false),
        ],
    },
    ProtoFile {
        name: "foxglove/Quaternion.proto",
        package: "foxglove",
        dependencies: &[],
        message: "Quaternion",
        fields: &[
            ("x", 1, TYPE_DOUBLE, "", false),
            ("y", 2, TYPE_DOUBLE, "", false),
            ("z", 3, TYPE_DOUBLE, "", false),
            ("w", 4, TYPE_DOUBLE, "", false),
        ],
    },
    ProtoFile {
        name: "foxglove/Pose.proto",
        package: "foxglove",
        dependencies: &["foxglove/Quaternion.proto", "foxglove/Vector3.proto"],
        message: "Pose",
        fields: &[
            ("position", 1, TYPE_MESSAGE, ".foxglove.Vector3", false),
            ("orientation", 2, TYPE_MESSAGE, ".foxglove.Quaternion", false),
        ],
    },
    ProtoFile {
        name: "foxglove/PackedElementField.proto",
        package: "foxglove",
        dependencies: &[],
        message: "PackedElementField",
        fields: &[
            ("name", 1, TYPE_STRING, "", false),
            ("offset", 2, TYPE_FIXED32, "", false),
            ("type", 3, TYPE_ENUM, ".foxglove.PackedElementField.NumericType", false),
        ],
    },
    ProtoFile {
        name: "foxglove/CompressedImage.proto",
        package: "foxglove",
        dependencies: &[TIMESTAMP_PROTO],
        message: "CompressedImage",
        fields: &[
            ("timestamp", 1, TYPE_MESSAGE, ".google.protobuf.Timestamp", false),
            ("frame_id", 4, TYPE_STRING, "", false),
            ("data", 2, TYPE_BYTES, "", false),
            ("format", 3, TYPE_STRING, "", false),
        ],
    },
    ProtoFile {
        name: "foxglove/RawImage.proto",
        package: "foxglove",
        dependencies: &[TIMESTAMP_PROTO],
        message: "RawImage",
        fields: &[
            ("timestamp", 1, TYPE_MESSAGE, ".google.protobuf.Timestamp", false),
            ("frame_id", 7, TYPE_STRING, "", false),
            ("width", 2, TYPE_FIXED32, "", false),
            ("height", 3, TYPE_FIXED32, "", false),
            ("encoding", 4, TYPE_STRING, "", false),
            ("step", 5, TYPE_FIXED32, "", false),
            ("data", 6, TYPE_BYTES, "", false),
        ],
    },
    ProtoFile {
        name: "foxglove/PointCloud.proto",
        package: "foxglove",
        dependencies: &["foxglove/PackedElementField.proto", "foxglove/Pose.proto", TIMESTAMP_PROTO],
        message: "PointCloud",
        fields: &[
            ("timestamp", 1, TYPE_MESSAGE, ".google.protobuf.Timestamp", false),
            ("frame_id", 2, TYPE_STRING, "", false),
            ("pose", 3, TYPE_MESSAGE, ".foxglove.Pose", false),
            ("point_stride", 4, TYPE_FIXED32, "", false),
            ("fields", 5, TYPE_MESSAGE, ".foxglove.PackedElementField", true),
            ("data", 6, TYPE_BYTES, "", false),
        ],
    },
    ProtoFile {
        name: "foxglove/FrameTransform.proto",
        package: "foxglove",
        dependencies: &["foxglove/Quaternion.proto", "foxglove/Vector3.proto", TIMESTAMP_PROTO],
        message: "FrameTransform",
        fields: &[
            ("timestamp", 1, TYPE_MESSAGE, ".google.protobuf.Timestamp", false),
            ("parent_frame_id", 2, TYPE_STRING, "", false),
            ("child_frame_id", 3, TYPE_STRING, "", false),
            ("translation", 4, TYPE_MESSAGE, ".foxglove.Vector3", false),
            ("rotation", 5, TYPE_MESSAGE, ".foxglove.Quaternion", false),
        ],
    },
    ProtoFile {
        name: "foxglove/FrameTransforms.proto",
        package: "foxglove",
        dependencies: &["foxglove/FrameTransform.proto"],
        message: "FrameTransforms",
        fields: &[("transforms", 1, TYPE_MESSAGE, ".foxglove.FrameTransform", true)],
    },
];

/// `PackedElementField.NumericType`, nested in `PackedElementField`.
const NUMERIC_TYPE_VALUES: [(&str, u64); 9] = [
    ("UNKNOWN", 0),
    ("UINT8", 1),
    ("INT8", 2),
    ("UINT16", 3),
    ("INT16", 4),
    ("UINT32", 5),
    ("INT32", 6),
    ("FLOAT32", 7),
    ("FLOAT64", 8),
];

/// The MCAP schema record data of a Foxglove channel: a serialized `google.protobuf.FileDescriptorSet`
/// holding the schema's `.proto` file and everything it imports (what Foxglove's own writers store,
/// and what generic protobuf readers need). `None` for a schema [`decode`] does not know.
pub fn schema_data(schema_name: &str) -> Option<Vec<u8>> {
    let message = schema_name.strip_prefix("foxglove.")?;
    let root = PROTO_FILES.iter().position(|f| f.package == "foxglove" && f.message == message)?;
    // Collect the transitive imports; PROTO_FILES is in dependency order, so sorting by index keeps it.
    let mut needed = vec![root];
    let mut next = 0;
    while let Some(&index) = needed.get(next) {
        for dependency in PROTO_FILES[index].dependencies {
            let found = PROTO_FILES.iter().position(|f| f.name == *dependency)?;
            if !needed.contains(&found) {
                needed.push(found);
            }
        }
        next += 1;
    }
    needed.sort_unstable();
    let mut set = Writer::default();
    for index in needed {
        let file = &PROTO_FILES[index];
        set.message(1, |w| write_file_descriptor(w, file));
    }
    Some(set.buf)
}

fn write_file_descriptor(w: &mut Writer, file: &ProtoFile) {
    // FileDescriptorProto: name 1, package 2, dependency 3, message_type 4, syntax 12.
    w.bytes(1, file.name.as_bytes());
    w.bytes(2, file.package.as_bytes());
    for dependency in file.dependencies {
        w.bytes(3, dependency.as_bytes());
    }
    w.message(4, |w| {
        // DescriptorProto: name 1, field 2, enum_type 4.
        w.bytes(1, file.message.as_bytes());
        for &(name, number, field_type, type_name, repeated) in file.fields {
            w.message(2, |w| {
                // FieldDescriptorProto: name 1, number 3, label 4 (1 optional, 3 repeated), type 5,
                // type_name 6, json_name 10.
                w.bytes(1, name.as_bytes());
                w.varint(3, u64::from(number));
                w.varint(4, if repeated { 3 } else { 1 });
                w.varint(5, field_type);
                w.bytes(6, type_name.as_bytes());
                w.bytes(10, json_name(name).as_bytes());
            });
        }
        if file.message == "PackedElementField" {
            w.message(4, |w| {
                // EnumDescriptorProto: name 1, value 2 (EnumValueDescriptorProto: name 1, number 2).
                w.bytes(1, b"NumericType");
                for (name, number) in NUMERIC_TYPE_VALUES {
                    w.message(2, |w| {
                        w.bytes(1, name.as_bytes());
                        w.varint(2, number);
                    });
                }
            });
        }
    });
    w.bytes(12, b"proto3");
}

/// protoc's json_name: lowerCamelCase of a snake_case field name.
fn json_name(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    let mut upper = false;
    for c in name.chars() {
        if c == '_' {
            upper = true;
        } else if upper {
            out.push(c.to_ascii_uppercase());
            upper = false;
        } else {
            out.push(c);
        }
    }
    out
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

    #[test]
    fn negative_nanos_are_sign_extended() {
        // seconds = 2, nanos = -1 (10-byte sign-extended varint) -> 1.999999999 s.
        let mut ts = vec![0x08, 0x02, 0x10];
        ts.extend_from_slice(&[0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01]);
        assert_eq!(merge_timestamp(0, &ts).unwrap(), 1_999_999_999);
        // seconds = -1 is before the epoch.
        let negative = [0x08, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01];
        assert!(matches!(merge_timestamp(0, &negative), Err(Error::InvalidValue { .. })));
    }

    #[test]
    fn compressed_image_round_trip_and_known_bytes() {
        let image = CompressedImage {
            header: Header { stamp_ns: 1_500_000_002, frame_id: "pano".into() },
            format: "jpeg".into(),
            data: &[1, 2, 3],
        };
        let bytes = encode_compressed_image(&image);
        // Hand-checked: Timestamp{1: 1, 2: 500000002}, data, format, frame_id.
        let expected: Vec<u8> = [
            &[0x0a, 0x08, 0x08, 0x01, 0x10, 0x82, 0xca, 0xb5, 0xee, 0x01][..],
            &[0x12, 0x03, 1, 2, 3],
            &[0x1a, 0x04, b'j', b'p', b'e', b'g'],
            &[0x22, 0x04, b'p', b'a', b'n', b'o'],
        ]
        .concat();
        assert_eq!(bytes, expected);
        assert_eq!(decode("foxglove.CompressedImage", &bytes).unwrap(), FoxgloveMsg::CompressedImage(image));
    }

    #[test]
    fn unknown_fields_are_skipped_and_wrong_wire_types_rejected() {
        let mut bytes = vec![0x78, 0x05]; // field 15 varint
        bytes.extend_from_slice(&[0x7d, 1, 2, 3, 4]); // field 15 fixed32
        bytes.extend_from_slice(&[0x15, 0x10, 0, 0, 0]); // width = 16 (fixed32)
        let image = decode_raw_image(&bytes).unwrap();
        assert_eq!(image.width, 16);
        // width as a varint is a schema mismatch, not silently ignored.
        assert!(matches!(decode_raw_image(&[0x10, 0x10]), Err(Error::InvalidValue { .. })));
        // A group wire type.
        assert!(matches!(decode_raw_image(&[0x0b]), Err(Error::InvalidValue { .. })));
    }

    /// Walks a serialized FileDescriptorSet with this module's own reader: file names in order, and the
    /// fields of the root message as (name, number, type).
    fn descriptor_summary(set: &[u8]) -> (Vec<String>, Vec<(String, u64, u64)>) {
        let mut files = Vec::new();
        let mut fields = Vec::new();
        let mut r = Reader::new(set, "set");
        while let Some((1, file)) = r.next_field().unwrap() {
            let mut f = Reader::new(file.bytes("set", "file").unwrap(), "file");
            fields.clear();
            while let Some((number, value)) = f.next_field().unwrap() {
                match number {
                    1 => files.push(value.string("file", "name").unwrap()),
                    4 => {
                        let mut m = Reader::new(value.bytes("file", "message_type").unwrap(), "message");
                        while let Some((number, value)) = m.next_field().unwrap() {
                            if number != 2 {
                                continue;
                            }
                            let mut d = Reader::new(value.bytes("message", "field").unwrap(), "field");
                            let (mut name, mut num, mut ty) = (String::new(), 0, 0);
                            while let Some((number, value)) = d.next_field().unwrap() {
                                match number {
                                    1 => name = value.string("field", "name").unwrap(),
                                    3 => num = value.varint("field", "number").unwrap(),
                                    5 => ty = value.varint("field", "type").unwrap(),
                                    _ => {}
                                }
                            }
                            fields.push((name, num, ty));
                        }
                    }
                    _ => {}
                }
            }
        }
        (files, fields)
    }

    #[test]
    fn schema_data_holds_the_file_and_its_imports() {
        let (files, fields) = descriptor_summary(&schema_data("foxglove.PointCloud").unwrap());
        assert_eq!(
            files,
            [
                "google/protobuf/timestamp.proto",
                "foxglove/Vector3.proto",
                "foxglove/Quaternion.proto",
                "foxglove/Pose.proto",
                "foxglove/PackedElementField.proto",
                "foxglove/PointCloud.proto"
            ]
        );
        let point_stride = fields.iter().find(|f| f.0 == "point_stride").unwrap();
        assert_eq!((point_stride.1, point_stride.2), (4, TYPE_FIXED32));
        let (files, _) = descriptor_summary(&schema_data("foxglove.FrameTransforms").unwrap());
        assert_eq!(files.last().unwrap(), "foxglove/FrameTransforms.proto");
        assert_eq!(files.len(), 5);
        assert!(SCHEMA_NAMES.iter().all(|name| schema_data(name).is_some()));
        assert!(schema_data("foxglove.Grid").is_none());
        assert_eq!(json_name("parent_frame_id"), "parentFrameId");
    }

    #[test]
    fn frame_transform_defaults_to_identity_rotation() {
        let bytes = [0x12, 0x01, b'a', 0x1a, 0x01, b'b'];
        let FoxgloveMsg::Tf(tf) = decode("foxglove.FrameTransform", &bytes).unwrap() else { panic!() };
        assert_eq!(tf.transforms.len(), 1);
        assert_eq!(tf.transforms[0].header.frame_id, "a");
        assert_eq!(tf.transforms[0].child_frame_id, "b");
        assert_eq!(tf.transforms[0].parent_from_child, Isometry3::IDENTITY);
    }
}
