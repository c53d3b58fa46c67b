//! The protobuf encoder of Foxglove messages, for test data and fixtures (feature `test-support`).
//! Must not be needed to read recordings: the `hpano` binary and the browser build leave it out.

use glam::{DQuat, DVec3};

use super::NUMERIC_TYPES;
use crate::msgs::types::{CompressedImage, FieldType, Image, PointCloud2, TfMessage, TransformStamped};
use crate::{Error, Result};

/// A minimal protobuf writer, used to build Foxglove test data and fixture recordings. Scalars equal to
/// their proto3 default are omitted, as canonical encoders do; sub-messages are always written.
#[derive(Debug, Default)]
pub(super) struct Writer {
    pub(super) buf: Vec<u8>,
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

    pub(super) fn varint(&mut self, number: u32, value: u64) {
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

    pub(super) fn bytes(&mut self, number: u32, value: &[u8]) {
        if !value.is_empty() {
            self.key(number, 2);
            self.varint_raw(value.len() as u64);
            self.buf.extend_from_slice(value);
        }
    }

    pub(super) fn message(&mut self, number: u32, build: impl FnOnce(&mut Writer)) {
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

/// `foxglove.PackedElementField.NumericType` of a field type; `None` for the 64-bit integers.
fn numeric_type(datatype: FieldType) -> Option<u64> {
    NUMERIC_TYPES.iter().find(|(field_type, _)| *field_type == datatype).map(|&(_, numeric)| numeric)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{
        foxglove::{FoxgloveMsg, decode},
        types::Header,
    };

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
}
