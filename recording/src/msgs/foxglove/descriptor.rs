//! The MCAP schema records of Foxglove channels: `google.protobuf.FileDescriptorSet`s transcribed from
//! github.com/foxglove/schemas, for writing Foxglove fixtures (feature `test-support`). Must not decode.

use super::encode::Writer;

/// A field of a `.proto` message: name, number, `FieldDescriptorProto.Type`, type name (for messages and
/// enums), repeated.
type ProtoField = (&'static str, u32, ProtoType, &'static str, bool);

/// `google.protobuf.FieldDescriptorProto.Type` values of the fields the schemas use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
enum ProtoType {
    Double = 1,
    Int64 = 3,
    Int32 = 5,
    Fixed32 = 7,
    String = 9,
    Message = 11,
    Bytes = 12,
    Enum = 14,
}

/// One `.proto` file of the decoded schemas: (file name, package, dependencies, message name, fields).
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
        fields: &[("seconds", 1, ProtoType::Int64, "", false), ("nanos", 2, ProtoType::Int32, "", false)],
    },
    ProtoFile {
        name: "foxglove/Vector3.proto",
        package: "foxglove",
        dependencies: &[],
        message: "Vector3",
        fields: &[
            ("x", 1, ProtoType::Double, "", false),
            ("y", 2, ProtoType::Double, "", false),
            ("z", 3, ProtoType::Double, "", false),
        ],
    },
    ProtoFile {
        name: "foxglove/Quaternion.proto",
        package: "foxglove",
        dependencies: &[],
        message: "Quaternion",
        fields: &[
            ("x", 1, ProtoType::Double, "", false),
            ("y", 2, ProtoType::Double, "", false),
            ("z", 3, ProtoType::Double, "", false),
            ("w", 4, ProtoType::Double, "", false),
        ],
    },
    ProtoFile {
        name: "foxglove/Pose.proto",
        package: "foxglove",
        dependencies: &["foxglove/Quaternion.proto", "foxglove/Vector3.proto"],
        message: "Pose",
        fields: &[
            ("position", 1, ProtoType::Message, ".foxglove.Vector3", false),
            ("orientation", 2, ProtoType::Message, ".foxglove.Quaternion", false),
        ],
    },
    ProtoFile {
        name: "foxglove/PackedElementField.proto",
        package: "foxglove",
        dependencies: &[],
        message: "PackedElementField",
        fields: &[
            ("name", 1, ProtoType::String, "", false),
            ("offset", 2, ProtoType::Fixed32, "", false),
            ("type", 3, ProtoType::Enum, ".foxglove.PackedElementField.NumericType", false),
        ],
    },
    ProtoFile {
        name: "foxglove/CompressedImage.proto",
        package: "foxglove",
        dependencies: &[TIMESTAMP_PROTO],
        message: "CompressedImage",
        fields: &[
            ("timestamp", 1, ProtoType::Message, ".google.protobuf.Timestamp", false),
            ("frame_id", 4, ProtoType::String, "", false),
            ("data", 2, ProtoType::Bytes, "", false),
            ("format", 3, ProtoType::String, "", false),
        ],
    },
    ProtoFile {
        name: "foxglove/RawImage.proto",
        package: "foxglove",
        dependencies: &[TIMESTAMP_PROTO],
        message: "RawImage",
        fields: &[
            ("timestamp", 1, ProtoType::Message, ".google.protobuf.Timestamp", false),
            ("frame_id", 7, ProtoType::String, "", false),
            ("width", 2, ProtoType::Fixed32, "", false),
            ("height", 3, ProtoType::Fixed32, "", false),
            ("encoding", 4, ProtoType::String, "", false),
            ("step", 5, ProtoType::Fixed32, "", false),
            ("data", 6, ProtoType::Bytes, "", false),
        ],
    },
    ProtoFile {
        name: "foxglove/PointCloud.proto",
        package: "foxglove",
        dependencies: &["foxglove/PackedElementField.proto", "foxglove/Pose.proto", TIMESTAMP_PROTO],
        message: "PointCloud",
        fields: &[
            ("timestamp", 1, ProtoType::Message, ".google.protobuf.Timestamp", false),
            ("frame_id", 2, ProtoType::String, "", false),
            ("pose", 3, ProtoType::Message, ".foxglove.Pose", false),
            ("point_stride", 4, ProtoType::Fixed32, "", false),
            ("fields", 5, ProtoType::Message, ".foxglove.PackedElementField", true),
            ("data", 6, ProtoType::Bytes, "", false),
        ],
    },
    ProtoFile {
        name: "foxglove/FrameTransform.proto",
        package: "foxglove",
        dependencies: &["foxglove/Quaternion.proto", "foxglove/Vector3.proto", TIMESTAMP_PROTO],
        message: "FrameTransform",
        fields: &[
            ("timestamp", 1, ProtoType::Message, ".google.protobuf.Timestamp", false),
            ("parent_frame_id", 2, ProtoType::String, "", false),
            ("child_frame_id", 3, ProtoType::String, "", false),
            ("translation", 4, ProtoType::Message, ".foxglove.Vector3", false),
            ("rotation", 5, ProtoType::Message, ".foxglove.Quaternion", false),
        ],
    },
    ProtoFile {
        name: "foxglove/FrameTransforms.proto",
        package: "foxglove",
        dependencies: &["foxglove/FrameTransform.proto"],
        message: "FrameTransforms",
        fields: &[("transforms", 1, ProtoType::Message, ".foxglove.FrameTransform", true)],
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
/// and what generic protobuf readers need). `None` for a schema [`decode`](super::decode) does not know.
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
                w.varint(5, field_type as u64);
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
    use crate::msgs::foxglove::{SCHEMA_NAMES, wire::Reader};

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
        assert_eq!((point_stride.1, point_stride.2), (4, ProtoType::Fixed32 as u64));
        let (files, _) = descriptor_summary(&schema_data("foxglove.FrameTransforms").unwrap());
        assert_eq!(files.last().unwrap(), "foxglove/FrameTransforms.proto");
        assert_eq!(files.len(), 5);
        assert!(SCHEMA_NAMES.iter().all(|name| schema_data(name).is_some()));
        assert!(schema_data("foxglove.Grid").is_none());
        assert_eq!(json_name("parent_frame_id"), "parentFrameId");
    }
}
