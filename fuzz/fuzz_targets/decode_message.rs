//! Every message decoder on arbitrary bytes: the first byte picks a (schema, encoding) pair, the rest is the
//! message. Typed results go on through the point-cloud and image helpers, as the viewer would use them.
#![no_main]

use libfuzzer_sys::fuzz_target;
use recording::image_decode;
use recording::msgs::decode::{Decoded, decode_message};
use recording::msgs::{foxglove, schemas};
use recording::pointcloud;

/// Generic (`ros2msg` schema text) channels: a known type under an unknown name goes to the generic decoder.
const GENERIC: [(&str, &str); 3] = [
    (
        "test_msgs/msg/Everything",
        "int8 a\nuint64[] b\nstring c\nfloat64[3] d\nbool e\nEverything2 f\n================================================================================\nMSG: test_msgs/Everything2\nstring[] names\nbyte[] blob\nint32 x\n",
    ),
    (
        "test_msgs/msg/Nested",
        "std_msgs/Header header\ngeometry_msgs/Point[] points\nuint8 kind\nstring<=10 label\n================================================================================\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n================================================================================\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n================================================================================\nMSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n",
    ),
    ("test_msgs/msg/Bounded", "int16[<=4] small\nstring s\nchar c\nfloat32 f\nint64 big 7\n"),
];

fn exercise(decoded: &Decoded<'_>) {
    match decoded {
        Decoded::PointCloud2(cloud) => {
            let _ = pointcloud::describe_layout(cloud);
            if let Ok(scan) = pointcloud::scan_from_cloud(cloud) {
                assert!(scan.points.iter().all(|p| p.position.is_finite()));
            }
        }
        Decoded::LivoxCustom(msg) => {
            let _ = pointcloud::scan_from_livox(msg);
        }
        Decoded::CompressedImage(image) => {
            // A full decode only for small claimed sizes, to keep executions fast.
            if let Ok((w, h)) = image_decode::image_size(image)
                && u64::from(w) * u64::from(h) <= 1 << 16
            {
                let _ = image_decode::decode_rgb8(image);
            }
        }
        Decoded::Image(image) => {
            if let Ok(rgb) = image_decode::image_to_rgb8(image) {
                assert_eq!(rgb.data.len(), rgb.width as usize * rgb.height as usize * 3);
            }
        }
        _ => {}
    }
}

fuzz_target!(|input: &[u8]| {
    let Some((&selector, data)) = input.split_first() else { return };
    let typed = schemas::ALL.len();
    let proto = foxglove::SCHEMA_NAMES.len();
    let index = usize::from(selector) % (typed + proto + GENERIC.len());
    let (name, schema_encoding, schema_data, message_encoding) = if index < typed {
        let (name, text) = schemas::ALL[index];
        (name, schemas::SCHEMA_ENCODING, text, schemas::MESSAGE_ENCODING)
    } else if index < typed + proto {
        (foxglove::SCHEMA_NAMES[index - typed], foxglove::MESSAGE_ENCODING, "", foxglove::MESSAGE_ENCODING)
    } else {
        let (name, text) = GENERIC[index - typed - proto];
        (name, schemas::SCHEMA_ENCODING, text, schemas::MESSAGE_ENCODING)
    };
    if let Ok(decoded) = decode_message(name, schema_encoding, schema_data.as_bytes(), message_encoding, data)
    {
        exercise(&decoded);
    }
    // The typed ROS 2 schemas through the generic decoder too (the same bytes, another reader).
    if index < typed {
        let _ = decode_message(
            "fuzz_msgs/msg/Same",
            schema_encoding,
            schema_data.as_bytes(),
            message_encoding,
            data,
        );
    }
});
