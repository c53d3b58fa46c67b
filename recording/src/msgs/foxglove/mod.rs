//! Foxglove protobuf messages (`foxglove.CompressedImage`, `RawImage`, `PointCloud`, `FrameTransform(s)`):
//! a bounds-checked protobuf wire decoder into the typed messages; with the feature `test-support`, an
//! encoder and schema records for writing test data and fixtures (`encode`, `descriptor`).
//! Must not read MCAP containers or interpret pixels/points; it only maps wire fields to typed structs.
//!
//! Field numbers and wire types follow github.com/foxglove/schemas (`schemas/proto/foxglove/*.proto`):
//! sizes such as `RawImage.width` and `PointCloud.point_stride` are `fixed32`, not varints.
//! The decoder follows proto3 semantics: fields may come in any order, unknown fields are skipped, a
//! repeated singular scalar keeps its last value and a repeated singular sub-message is merged.

#[cfg(any(test, feature = "test-support"))]
mod descriptor;
#[cfg(any(test, feature = "test-support"))]
mod encode;
mod wire;

use glam::{DQuat, DVec3};
use humanoidpano::Isometry3;

use crate::msgs::types::{
    CompressedImage, FieldType, Header, Image, PointCloud2, PointField, TfMessage, TransformStamped,
};
use crate::{Error, Result};

use self::wire::Reader;
#[cfg(any(test, feature = "test-support"))]
pub use self::{
    descriptor::schema_data,
    encode::{
        encode_compressed_image, encode_frame_transform, encode_frame_transforms, encode_point_cloud,
        encode_raw_image,
    },
};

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
            return Err(Error::ZeroPointStride { data_len: blob.len() });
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
    let Some(&(datatype, _)) = NUMERIC_TYPES.iter().find(|(_, numeric)| *numeric == numeric_type) else {
        return Ok(None);
    };
    Ok(Some(PointField { name, offset, datatype, count: 1 }))
}

/// `foxglove.PackedElementField.NumericType` of each field type it can express (not the 64-bit integers,
/// which `sensor_msgs/PointField` cannot hold either); 0 is `UNKNOWN`.
const NUMERIC_TYPES: [(FieldType, u64); 8] = [
    (FieldType::U8, 1),
    (FieldType::I8, 2),
    (FieldType::U16, 3),
    (FieldType::I16, 4),
    (FieldType::U32, 5),
    (FieldType::I32, 6),
    (FieldType::F32, 7),
    (FieldType::F64, 8),
];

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

#[cfg(test)]
mod tests {
    use super::*;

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
