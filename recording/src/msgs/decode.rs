//! The one entry point from an MCAP message (schema + encoding + bytes) to a typed message or, for other
//! ROS 2 types, a generic field tree. Dispatch only: wire formats live in `ros2`, `foxglove`, `generic`.

use crate::msgs::foxglove::{self, FoxgloveMsg};
use crate::msgs::generic::{FieldTree, Limits, MsgSchema};
use crate::msgs::ros2;
use crate::msgs::schemas::{self, short_type_name};
use crate::msgs::types::{
    BevMap, CameraInfo, CompressedImage, Image, LivoxCustomMsg, PointCloud2, SdaTrace, TfMessage,
};
use crate::{Error, Result};

/// A decoded message. Blobs (pixels, points) borrow from the message bytes.
#[derive(Clone, Debug, PartialEq)]
pub enum Decoded<'a> {
    CompressedImage(CompressedImage<'a>),
    Image(Image<'a>),
    PointCloud2(PointCloud2<'a>),
    CameraInfo(CameraInfo),
    Tf(TfMessage),
    LivoxCustom(LivoxCustomMsg),
    BevMap(BevMap),
    SdaTrace(SdaTrace),
    /// Any other ROS 2 type with a `ros2msg` schema.
    Generic(FieldTree),
}

/// A typed CDR decoder.
type TypedDecoder = for<'a> fn(&'a [u8]) -> Result<Decoded<'a>>;

/// The typed decoder for a ROS 2 type name (`pkg/msg/Name` or `pkg/Name`), if there is one.
fn typed_ros2(schema_name: &str) -> Option<TypedDecoder> {
    Some(match short_type_name(schema_name).as_ref() {
        "sensor_msgs/CompressedImage" => |d| ros2::decode_compressed_image(d).map(Decoded::CompressedImage),
        "sensor_msgs/Image" => |d| ros2::decode_image(d).map(Decoded::Image),
        "sensor_msgs/PointCloud2" => |d| ros2::decode_point_cloud2(d).map(Decoded::PointCloud2),
        "sensor_msgs/CameraInfo" => |d| ros2::decode_camera_info(d).map(Decoded::CameraInfo),
        "tf2_msgs/TFMessage" => |d| ros2::decode_tf_message(d).map(Decoded::Tf),
        "livox_ros_driver2/CustomMsg" => |d| ros2::decode_livox_custom(d).map(Decoded::LivoxCustom),
        "humanoidpano_msgs/BevMap" => |d| ros2::decode_bev_map(d).map(Decoded::BevMap),
        "humanoidpano_msgs/SdaTrace" => |d| ros2::decode_sda_trace(d).map(Decoded::SdaTrace),
        _ => return None,
    })
}

/// Whether [`decode_message`] yields a typed message (not [`Decoded::Generic`]) for this channel.
pub fn is_typed(schema_name: &str, message_encoding: &str) -> bool {
    match message_encoding {
        schemas::MESSAGE_ENCODING => typed_ros2(schema_name).is_some(),
        foxglove::MESSAGE_ENCODING => foxglove::is_supported(schema_name),
        _ => false,
    }
}

fn unsupported(schema_name: &str, message_encoding: &str) -> Error {
    Error::UnsupportedSchema { schema: schema_name.to_owned(), encoding: message_encoding.to_owned() }
}

/// Decodes one message of an MCAP channel.
///
/// - `cdr` with a known ROS 2 type name: the typed message (the schema text is not needed);
/// - `protobuf` with a `foxglove.*` schema: the typed message from the Foxglove decoder;
/// - any other `cdr` channel with a `ros2msg` schema: [`Decoded::Generic`];
/// - anything else: [`Error::UnsupportedSchema`].
pub fn decode_message<'a>(
    schema_name: &str,
    schema_encoding: &str,
    schema_data: &[u8],
    message_encoding: &str,
    data: &'a [u8],
) -> Result<Decoded<'a>> {
    match message_encoding {
        schemas::MESSAGE_ENCODING => match typed_ros2(schema_name) {
            Some(decode) => decode(data),
            None if schema_encoding == schemas::SCHEMA_ENCODING => {
                decode_ros2msg(schema_name, schema_data, data).map(Decoded::Generic)
            }
            None => Err(unsupported(schema_name, message_encoding)),
        },
        foxglove::MESSAGE_ENCODING if foxglove::is_supported(schema_name) => {
            Ok(match foxglove::decode(schema_name, data)? {
                FoxgloveMsg::CompressedImage(m) => Decoded::CompressedImage(m),
                FoxgloveMsg::Image(m) => Decoded::Image(m),
                FoxgloveMsg::PointCloud2(m) => Decoded::PointCloud2(m),
                FoxgloveMsg::Tf(m) => Decoded::Tf(m),
            })
        }
        _ => Err(unsupported(schema_name, message_encoding)),
    }
}

fn decode_ros2msg(schema_name: &str, schema_data: &[u8], data: &[u8]) -> Result<FieldTree> {
    let text = std::str::from_utf8(schema_data).map_err(|e| Error::BadSchemaText {
        schema: schema_name.to_owned(),
        reason: format!("not UTF-8: {e}"),
    })?;
    MsgSchema::parse(schema_name, text)?.decode_with(data, &Limits::default())
}

/// The generic field tree of any `cdr` message (typed ones included), for the message inspector.
///
/// Uses the channel's `ros2msg` schema; for the types we know, a missing or non-`ros2msg` schema falls back
/// to our own schema text. Other encodings give [`Error::UnsupportedSchema`].
pub fn decode_generic(
    schema_name: &str,
    schema_encoding: &str,
    schema_data: &[u8],
    message_encoding: &str,
    data: &[u8],
) -> Result<FieldTree> {
    if message_encoding != schemas::MESSAGE_ENCODING {
        return Err(unsupported(schema_name, message_encoding));
    }
    if schema_encoding == schemas::SCHEMA_ENCODING && !schema_data.is_empty() {
        return decode_ros2msg(schema_name, schema_data, data);
    }
    match schemas::schema_text(schema_name) {
        Some(text) => decode_ros2msg(schema_name, text.as_bytes(), data),
        None => Err(unsupported(schema_name, message_encoding)),
    }
}
