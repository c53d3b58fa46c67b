//! The generic decoder on the schemas we write, hand-made schemas and damaged input.

use super::*;
use crate::Error;
use crate::msgs::cdr::CdrWriter;
use crate::msgs::schemas;
use crate::msgs::schemas::short_type_name;

#[test]
fn parses_every_schema_we_write() {
    for (name, text) in schemas::ALL {
        let schema = MsgSchema::parse(name, text).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(*schema.root_def().name, *short_type_name(name));
        assert!(!schema.root_def().fields.is_empty(), "{name}");
    }
    let cloud = MsgSchema::parse("sensor_msgs/msg/PointCloud2", schemas::POINT_CLOUD2).unwrap();
    let point_field = cloud.defs.iter().find(|d| &*d.name == "sensor_msgs/PointField").unwrap();
    assert_eq!(point_field.constants.len(), 8);
    assert_eq!(
        point_field.constants[6],
        ConstantDef { type_name: "uint8".into(), name: "FLOAT32".into(), value: "7".into() }
    );
    assert_eq!(point_field.fields.len(), 4);
    let root = cloud.root_def();
    let names: Vec<&str> = root.fields.iter().map(|f| &*f.name).collect();
    assert_eq!(
        names,
        ["header", "height", "width", "fields", "is_bigendian", "point_step", "row_step", "data", "is_dense"]
    );
    assert_eq!(root.fields[3].array, ArrayKind::Unbounded);

    let tf = MsgSchema::parse("tf2_msgs/msg/TFMessage", schemas::TF_MESSAGE).unwrap();
    let quaternion = tf.defs.iter().find(|d| &*d.name == "geometry_msgs/Quaternion").unwrap();
    assert_eq!(quaternion.fields[3].default.as_deref(), Some("1"));
    let bev = MsgSchema::parse("humanoidpano_msgs/msg/BevMap", schemas::BEV_MAP).unwrap();
    assert_eq!(bev.root_def().constants.len(), 21);
    let camera = MsgSchema::parse("sensor_msgs/msg/CameraInfo", schemas::CAMERA_INFO).unwrap();
    assert_eq!(camera.root_def().fields[5].array, ArrayKind::Fixed(9));
}

const CUSTOM: &str = "\
# a test type
Header header
string<=4 name        # bounded string
int16[<=3] small      # bounded sequence
char[2] letters
byte flag
float64[2] pair
Inner inner
my_pkg/msg/Inner[] inners
bool ok true
string GREETING = hello # a constant
================================================================================
MSG: my_pkg/Inner
int8 a
uint64 b
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
";

fn custom_message(small: &[i16], name: &str) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.write_i32(-5);
    w.write_u32(7);
    w.write_string("odom", "f").unwrap();
    w.write_string(name, "n").unwrap();
    w.write_sequence(small, "s").unwrap();
    w.write_raw(b"hi");
    w.write_u8(0xFF);
    w.write_array(&[0.5f64, -2.0]);
    w.write_i8(-3);
    w.write_u64(1 << 40);
    w.write_sequence_len(2, "inners").unwrap();
    for (a, b) in [(1i8, 2u64), (3, 4)] {
        w.write_i8(a);
        w.write_u64(b);
    }
    w.write_bool(true);
    w.into_bytes()
}

#[test]
fn decodes_bounded_fixed_nested_and_short_names() {
    let schema = MsgSchema::parse("my_pkg/msg/Custom", CUSTOM).unwrap();
    assert_eq!(schema.root_def().constants[0].value, "hello");
    let tree = schema.decode(&custom_message(&[10, -20], "ab")).unwrap();
    assert_eq!(&*tree.type_name, "my_pkg/Custom");
    assert_eq!(tree.get("header.stamp.sec"), Some(&Value::I32(-5)));
    assert_eq!(tree.get("header.stamp.nanosec"), Some(&Value::U32(7)));
    assert_eq!(tree.get("header.frame_id").and_then(Value::as_str), Some("odom"));
    assert_eq!(tree.get("name").and_then(Value::as_str), Some("ab"));
    assert_eq!(tree.get("small[1]"), Some(&Value::I16(-20)));
    assert_eq!(tree.get("letters"), Some(&Value::Bytes(ByteSummary { len: 2, head: b"hi".to_vec() })));
    assert_eq!(tree.get("flag"), Some(&Value::U8(0xFF)));
    assert_eq!(tree.get("pair[1]"), Some(&Value::F64(-2.0)));
    assert_eq!(tree.get("inner.b"), Some(&Value::U64(1 << 40)));
    assert_eq!(tree.get("inners[1].a"), Some(&Value::I8(3)));
    assert_eq!(tree.get("inners[2].a"), None);
    assert_eq!(tree.get("ok"), Some(&Value::Bool(true)));
    let text = tree.to_string();
    assert!(text.contains("frame_id: \"odom\""), "{text}");
    assert!(text.contains("small: [10, -20]"), "{text}");
}

#[test]
fn bounds_are_enforced() {
    let schema = MsgSchema::parse("my_pkg/Custom", CUSTOM).unwrap();
    let too_many = schema.decode(&custom_message(&[1, 2, 3, 4], "ab"));
    assert!(matches!(too_many, Err(Error::InvalidValue { .. })), "{too_many:?}");
    let too_long = schema.decode(&custom_message(&[1], "abcde"));
    assert!(matches!(too_long, Err(Error::InvalidValue { .. })), "{too_long:?}");
    let bytes = custom_message(&[1], "ab");
    for cut in [0, 5, 20, bytes.len() - 1] {
        assert!(schema.decode(&bytes[..cut]).is_err(), "cut at {cut}");
    }
}

#[test]
fn bad_schemas_are_typed_errors() {
    let missing = MsgSchema::parse("a/B", "Missing m\n");
    assert!(matches!(missing, Err(Error::BadSchemaText { .. })), "{missing:?}");
    let wide = MsgSchema::parse("a/B", "wstring w\n");
    assert!(matches!(wide, Err(Error::BadSchemaText { .. })), "{wide:?}");
    assert!(MsgSchema::parse("a/B", "int32[x] v\n").is_err());
    assert!(MsgSchema::parse("a/B", "int32\n").is_err());
    assert!(MsgSchema::parse("a/B", "int32 v\n====\nnot a header\n").is_err());
}

#[test]
fn recursion_and_huge_counts_fail_without_exhausting_anything() {
    let recursive = MsgSchema::parse("a/Node", "Node child\n").unwrap();
    let data = [0u8, 1, 0, 0, 0, 0, 0, 0];
    assert!(matches!(recursive.decode(&data), Err(Error::InvalidValue { .. } | Error::Truncated { .. })));
    let huge = MsgSchema::parse("a/Big", "float64[4000000000] v\n").unwrap();
    assert!(matches!(huge.decode(&data), Err(Error::Truncated { .. })));
    let seq = MsgSchema::parse("a/Seq", "a/Empty[] v\n====\nMSG: a/Empty\n").unwrap();
    let data = [0u8, 1, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF, 0];
    assert!(matches!(seq.decode(&data), Err(Error::Truncated { .. })));
}

#[test]
fn big_arrays_are_summarised() {
    let schema = MsgSchema::parse("a/Blob", "uint8[] data\nfloat32[] values\n").unwrap();
    let mut w = CdrWriter::new();
    let data: Vec<u8> = (0..10_000).map(|i| i as u8).collect();
    w.write_byte_sequence(&data, "d").unwrap();
    let values: Vec<f32> = (0..5000).map(|i| i as f32).collect();
    w.write_sequence(&values, "v").unwrap();
    let limits = Limits { max_array_items: 10, max_bytes_head: 4 };
    let tree = schema.decode_with(w.as_bytes(), &limits).unwrap();
    assert_eq!(tree.get("data"), Some(&Value::Bytes(ByteSummary { len: 10_000, head: vec![0, 1, 2, 3] })));
    let Some(Value::Array(array)) = tree.get("values") else { panic!() };
    assert_eq!(array.len, 5000);
    assert_eq!(array.items.len(), 10);
    assert_eq!(array.items[9], Value::F32(9.0));
}

#[test]
fn empty_message_carries_one_placeholder_byte() {
    let schema = MsgSchema::parse("std_msgs/msg/Empty", "").unwrap();
    let tree = schema.decode(&[0, 1, 0, 0, 0]).unwrap();
    assert!(tree.fields.is_empty());
    assert!(matches!(schema.decode(&[0, 1, 0, 0]), Err(Error::Truncated { .. })));
}
