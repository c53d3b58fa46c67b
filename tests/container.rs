//! The MCAP container on good and damaged files: indexed vs linear opening agree, seeks are exact,
//! and truncation, bad CRCs, unknown compression, empty and non-MCAP files give typed errors or a
//! recovered prefix (said so), never a panic.

use std::collections::BTreeMap;

use mcap::{Compression, WriteOptions, records::MessageHeader};
use recording::{
    Error,
    file::{Damage, IndexedBy, OpenOptions, Recording},
};

const TOPICS: [&str; 2] = ["/a", "/b"];

/// `count` messages on two channels (channel b at every third stamp), payload = the index as text.
fn write_mcap(options: WriteOptions, count: u64) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    {
        let mut writer = mcap::Writer::with_options(&mut out, options.profile("ros2")).unwrap();
        let schema = writer.add_schema("test_msgs/msg/Blob", "ros2msg", b"uint8[] data").unwrap();
        let channels: Vec<u16> =
            TOPICS.iter().map(|t| writer.add_channel(schema, t, "cdr", &BTreeMap::new()).unwrap()).collect();
        for i in 0..count {
            let channel = if i % 3 == 2 { channels[1] } else { channels[0] };
            let header = MessageHeader {
                channel_id: channel,
                sequence: i as u32,
                log_time: 1_000_000_000 + i * 10_000_000,
                publish_time: 1_000_000_000 + i * 10_000_000,
            };
            writer.write_to_known_channel(&header, format!("message {i:06}").as_bytes()).unwrap();
        }
        let mut metadata = BTreeMap::new();
        metadata.insert("k".to_owned(), "v".to_owned());
        writer.write_metadata(&mcap::records::Metadata { name: "hpano.test".into(), metadata }).unwrap();
        writer.finish().unwrap();
    }
    out.into_inner()
}

fn chunked(compression: Option<Compression>) -> WriteOptions {
    WriteOptions::new().compression(compression).chunk_size(Some(2048))
}

fn payloads(recording: &Recording) -> Vec<(String, u64, Vec<u8>)> {
    recording
        .all_messages()
        .iter()
        .map(|m| {
            let raw = recording.read(m).unwrap();
            (raw.channel.topic.clone(), raw.log_time_ns, raw.data.to_vec())
        })
        .collect()
}

#[test]
fn indexed_and_linear_opening_agree_for_every_layout() {
    let layouts = [
        ("zstd", chunked(Some(Compression::Zstd))),
        ("lz4", chunked(Some(Compression::Lz4))),
        ("none", chunked(None)),
        ("unchunked", WriteOptions::new().use_chunks(false)),
        ("no message index", chunked(Some(Compression::Zstd)).emit_message_indexes(false)),
        (
            "no summary",
            chunked(Some(Compression::Zstd)).emit_summary_records(false).emit_chunk_indexes(false),
        ),
    ];
    for (name, options) in layouts {
        let bytes = write_mcap(options, 500);
        let indexed = Recording::from_bytes(bytes.clone(), OpenOptions::default()).unwrap();
        let linear =
            Recording::from_bytes(bytes, OpenOptions { force_linear_scan: true, strict: true }).unwrap();
        assert!(indexed.report().damage.is_empty(), "{name}: {:?}", indexed.report().damage);
        assert_eq!(indexed.report().profile, "ros2", "{name}");
        let got = payloads(&indexed);
        assert_eq!(got.len(), 500, "{name}");
        assert_eq!(got, payloads(&linear), "{name}");
        assert_eq!(got[7].2, b"message 000007", "{name}");
        let (_, a) = indexed.channel_by_topic("/a").unwrap();
        assert_eq!(a.message_count, 334, "{name}");
        assert_eq!(a.schema_name(), "test_msgs/msg/Blob", "{name}");
        assert_eq!(indexed.metadata_named("hpano.test").unwrap()["k"], "v", "{name}");
        assert_eq!(linear.metadata_named("hpano.test").unwrap()["k"], "v", "{name}");
    }
    let summary_used =
        Recording::from_bytes(write_mcap(chunked(Some(Compression::Zstd)), 50), OpenOptions::default())
            .unwrap();
    assert_eq!(summary_used.report().indexed_by, IndexedBy::Summary);
}

#[test]
fn seek_finds_the_message_at_or_before_a_time() {
    let recording =
        Recording::from_bytes(write_mcap(chunked(Some(Compression::Zstd)), 300), OpenOptions::default())
            .unwrap();
    let (b, info) = recording.channel_by_topic("/b").unwrap();
    // Channel b holds i = 2, 5, 8, ... at 1 s + i * 10 ms.
    let at = |i: u64| 1_000_000_000 + i * 10_000_000;
    assert!(recording.message_at_or_before(b, at(1)).is_none());
    assert_eq!(recording.message_at_or_before(b, at(2)).unwrap().log_time_ns, at(2));
    assert_eq!(recording.message_at_or_before(b, at(4)).unwrap().log_time_ns, at(2));
    assert_eq!(recording.message_at_or_before(b, u64::MAX).unwrap().log_time_ns, at(299));
    assert_eq!(recording.message_nearest(b, at(4)).unwrap().log_time_ns, at(5));
    let raw = recording.read(recording.message_at_or_before(b, at(100)).unwrap()).unwrap();
    assert_eq!(&*raw.data, b"message 000098");
    assert_eq!(raw.sequence, 98);
    let rate = info.mean_rate_hz().unwrap();
    assert!((rate - 100.0 / 3.0).abs() < 1e-6, "{rate}");
}

#[test]
fn truncated_file_recovers_its_prefix_and_says_so() {
    let bytes = write_mcap(chunked(Some(Compression::Zstd)), 2000);
    for keep in [bytes.len() - 5, bytes.len() * 2 / 3, bytes.len() / 3, 40] {
        let cut = bytes[..keep].to_vec();
        let recording = Recording::from_bytes(cut.clone(), OpenOptions::default()).unwrap();
        let damage = recording.report().damage;
        let truncated = damage.iter().find_map(|d| match d {
            Damage::Truncated { readable_bytes, total_bytes } => Some((*readable_bytes, *total_bytes)),
            _ => None,
        });
        let (readable, total) = truncated.unwrap_or_else(|| panic!("no truncation reported: {damage:?}"));
        assert_eq!(total, keep as u64);
        assert!(readable <= total);
        // Every recovered message reads back intact and in order.
        let got = payloads(&recording);
        for (topic, _, data) in &got {
            assert!(TOPICS.contains(&topic.as_str()));
            assert!(data.starts_with(b"message "));
        }
        if keep > bytes.len() / 2 {
            assert!(got.len() > 500, "only {} recovered from {keep} bytes", got.len());
        }
        let strict = Recording::from_bytes(cut, OpenOptions { strict: true, ..Default::default() });
        assert!(matches!(strict, Err(Error::TruncatedFile { .. })), "{strict:?}");
    }
}

/// Offset of the first chunk record's compression string, found by walking the records.
fn first_chunk(bytes: &[u8]) -> usize {
    let mut offset = 8;
    loop {
        let len = u64::from_le_bytes(bytes[offset + 1..offset + 9].try_into().unwrap()) as usize;
        if bytes[offset] == 0x06 {
            return offset;
        }
        offset += 9 + len;
    }
}

#[test]
fn bad_chunk_crc_is_a_typed_error() {
    let mut bytes = write_mcap(chunked(None), 200);
    let chunk = first_chunk(&bytes);
    // Uncompressed chunk: flip a byte of a message payload far inside the records.
    let name_len = u32::from_le_bytes(bytes[chunk + 9 + 28..chunk + 9 + 32].try_into().unwrap()) as usize;
    let records = chunk + 9 + 32 + name_len + 8;
    let target = records + 200;
    bytes[target] ^= 0x55;
    let indexed = Recording::from_bytes(bytes.clone(), OpenOptions::default()).unwrap();
    let first = indexed.all_messages()[0];
    assert!(indexed.report().damage.is_empty(), "the summary path opens without decompressing");
    assert!(matches!(indexed.read(&first), Err(Error::BadChunkCrc { .. })), "{:?}", indexed.read(&first));
    // Found while decoding: listed in the damage, once however often it is read.
    let _ = indexed.read(&first);
    let damage = indexed.report().damage;
    assert!(
        matches!(&damage[..], [Damage::BadChunk { offset, reason }] if *offset == chunk as u64 && reason.contains("CRC")),
        "{damage:?}"
    );
    let linear =
        Recording::from_bytes(bytes.clone(), OpenOptions { force_linear_scan: true, strict: false }).unwrap();
    assert!(
        linear
            .report()
            .damage
            .iter()
            .any(|d| matches!(d, Damage::SkippedChunk { reason, .. } if reason.contains("CRC"))),
        "{:?}",
        linear.report().damage
    );
    assert!(linear.all_messages().len() < 200);
    let strict = Recording::from_bytes(bytes, OpenOptions { force_linear_scan: true, strict: true });
    assert!(strict.is_err());
}

#[test]
fn unknown_compression_is_a_typed_error() {
    let mut bytes = write_mcap(chunked(Some(Compression::Zstd)), 100);
    let chunk = first_chunk(&bytes);
    let name = chunk + 9 + 32;
    assert_eq!(&bytes[name..name + 4], b"zstd");
    bytes[name..name + 4].copy_from_slice(b"brot");
    let indexed = Recording::from_bytes(bytes.clone(), OpenOptions::default()).unwrap();
    let first = indexed.all_messages()[0];
    match indexed.read(&first) {
        Err(Error::UnknownCompression { compression }) => assert_eq!(compression, "brot"),
        other => panic!("{other:?}"),
    }
    let damage = indexed.report().damage;
    assert!(
        matches!(&damage[..], [Damage::BadChunk { offset, reason }] if *offset == chunk as u64 && reason.contains("brot")),
        "{damage:?}"
    );
    let linear =
        Recording::from_bytes(bytes, OpenOptions { force_linear_scan: true, strict: false }).unwrap();
    assert!(linear.report().damage.iter().any(|d| format!("{d}").contains("brot")));
}

#[test]
fn empty_and_non_mcap_files_are_typed_errors() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    assert!(matches!(Recording::open(&empty), Err(Error::EmptyFile { .. })));
    let text = dir.path().join("notes.mcap");
    std::fs::write(&text, b"this is a text file, not a recording\n").unwrap();
    let err = Recording::open(&text).unwrap_err();
    assert!(matches!(err, Error::NotMcap { .. }));
    assert!(err.to_string().contains("not an MCAP file"));
    assert!(matches!(Recording::open(dir.path().join("missing.mcap")), Err(Error::Io { .. })));
}

#[test]
fn opening_never_modifies_the_input() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("walk.mcap");
    let bytes = write_mcap(chunked(Some(Compression::Zstd)), 100);
    std::fs::write(&path, &bytes).unwrap();
    let recording = Recording::open(&path).unwrap();
    assert_eq!(payloads(&recording).len(), 100);
    drop(recording);
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
}

#[test]
fn random_corruption_never_panics() {
    let bytes = write_mcap(chunked(Some(Compression::Zstd)), 300);
    let mut state = 0x2545_f491_4f6c_dd1du64;
    for _ in 0..300 {
        let mut damaged = bytes.clone();
        for _ in 0..4 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let at = (state as usize) % damaged.len();
            damaged[at] = (state >> 32) as u8;
        }
        if let Ok(recording) = Recording::from_bytes(damaged, OpenOptions::default()) {
            for message in recording.all_messages() {
                let _ = recording.read(&message).map(|m| m.data.len());
            }
        }
    }
}

mod livox_insta360_fixture {
    use glam::DVec3;
    use hpano_tests::livox_insta360::*;
    use recording::{
        file::{IndexedBy, Recording},
        frames::{self, FrameIndex, Topics},
        msgs::decode::Decoded,
    };

    #[test]
    fn the_committed_fixture_is_what_its_generator_makes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("livox_insta360.mcap");
        hpano_tests::write_livox_insta360(&path).unwrap();
        hpano_tests::check_golden("livox_insta360.mcap", &std::fs::read(&path).unwrap()).unwrap();
    }

    #[test]
    fn the_fixture_decodes_exactly() {
        let recording = Recording::open(hpano_tests::fixture("livox_insta360.mcap")).unwrap();
        assert_eq!(recording.report().indexed_by, IndexedBy::Summary);
        assert!(recording.report().damage.is_empty());
        assert_eq!(recording.report().profile, "ros2");
        let topics: Vec<&str> = recording.channels().iter().map(|c| c.topic.as_str()).collect();
        assert_eq!(topics, ["/livox/custom", "/livox/lidar", "/pano/image/compressed", "/tf", "/tf_static"]);

        // Point counts and the first point's fields, through both LiDAR message types.
        for topic in ["/livox/lidar", "/livox/custom"] {
            let (channel, info) = recording.channel_by_topic(topic).unwrap();
            assert_eq!(info.message_count, FRAMES, "{topic}");
            let scan = frames::load_scan(&recording, &recording.messages(channel)[0]).unwrap();
            assert_eq!(scan.points.len(), POINTS as usize, "{topic}");
            assert_eq!(scan.stamp_ns, START_NS + LIDAR_DELAY_NS);
            assert_eq!(scan.frame_id, "livox_frame");
            // livox_ros_driver2 stores absolute ns as float64, exact only to 256 ns at today's epoch.
            let expected_offset = |offset_ns: u32| {
                let stamp = START_NS + LIDAR_DELAY_NS;
                if topic == "/livox/lidar" {
                    ((stamp + offset_ns as u64) as f64) as i64 - stamp as i64
                } else {
                    offset_ns as i64
                }
            };
            let (x, y, z, reflectivity, _, _, offset_ns) = point(0, 0);
            let first = scan.points[0];
            assert_eq!(first.position.to_array(), [x, y, z], "{topic}");
            assert_eq!(first.intensity, reflectivity as f32, "{topic}");
            assert_eq!(first.time_offset_ns, expected_offset(offset_ns), "{topic}");
            let (x, y, z, reflectivity, _, _, offset_ns) = point(0, 1234);
            let p = scan.points[1234];
            assert_eq!((p.position.to_array(), p.intensity), ([x, y, z], reflectivity as f32), "{topic}");
            assert_eq!(p.time_offset_ns, expected_offset(offset_ns), "{topic}");
            assert!((p.time_offset_ns - offset_ns as i64).abs() <= 256);
        }
        let (lidar, _) = recording.channel_by_topic("/livox/lidar").unwrap();
        let raw = recording.read(&recording.messages(lidar)[0]).unwrap();
        match frames::decode(&raw).unwrap() {
            Decoded::PointCloud2(cloud) => {
                assert_eq!((cloud.width, cloud.height, cloud.point_step), (POINTS, 1, 26));
                assert_eq!(cloud.fields.len(), 7);
                assert_eq!(
                    recording::pointcloud::describe_layout(&cloud),
                    "x:f32@0 y:f32@4 z:f32@8 intensity:f32@12 tag:u8@16 line:u8@17 timestamp:f64@18 step 26"
                );
            }
            other => panic!("{other:?}"),
        }

        // Image size and frames.
        let index =
            FrameIndex::build(&recording, &Topics::default(), recording::frames::PAIRING_TOLERANCE_NS)
                .unwrap();
        assert_eq!(index.len(), FRAMES as usize);
        assert_eq!(index.entries[1].lidar.unwrap().offset_ns, LIDAR_DELAY_NS as i64);
        let tf = frames::load_transforms(&recording, &Topics::default()).unwrap();
        let frame = frames::load_frame(&recording, &index, 2, &tf).unwrap();
        assert_eq!(frame.pano.size(), (PANO_WIDTH, PANO_HEIGHT));
        assert_eq!(frame.pano_stamp_ns, START_NS + 2 * PERIOD_NS);
        assert_eq!(frame.lidar_offset_ns, Some(LIDAR_DELAY_NS as i64));
        assert!(frame.warnings.is_empty(), "{:?}", frame.warnings);
        let rgb = frame.pano.to_rgb8().unwrap();
        assert_eq!(
            (rgb.width, rgb.height, rgb.data.len()),
            (PANO_WIDTH, PANO_HEIGHT, (PANO_WIDTH * PANO_HEIGHT * 3) as usize)
        );

        // Transform values: pano_from_lidar from the two static edges, odom pose interpolated.
        let pano_from_lidar = frame.pano_from_lidar.unwrap();
        let expected = DVec3::from_array(LIDAR_XYZ) - DVec3::from_array(PANO_XYZ);
        assert!((pano_from_lidar.translation - expected).length() < 1e-12);
        assert!((pano_from_lidar.yaw_pitch_roll().0 - LIDAR_YAW).abs() < 1e-12);
        let odom_from_base = tf.lookup("odom", "base_link", START_NS + PERIOD_NS / 2).unwrap();
        assert!((odom_from_base.translation.x - SPEED * 0.05).abs() < 1e-9);
    }
}

#[test]
fn a_file_with_nothing_after_the_magic_says_so() {
    let recording = Recording::from_bytes(recording::file::MAGIC.to_vec(), OpenOptions::default()).unwrap();
    let damage = recording.report().damage;
    assert_eq!(damage, [Damage::NothingAfterMagic]);
    assert_eq!(damage[0].to_string(), "the file holds nothing after its 8-byte MCAP magic");
    assert!(recording.channels().is_empty());
    let strict = Recording::from_bytes(
        recording::file::MAGIC.to_vec(),
        OpenOptions { strict: true, ..Default::default() },
    );
    assert!(strict.is_err());
}

/// Part `k` of a split bag: `count` messages on both topics, stamps after part `k - 1`'s, channel ids
/// numbered differently from the other parts' (as each rosbag2 file defines its own).
fn bag_part(k: u64, count: u64) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    {
        let mut writer =
            mcap::Writer::with_options(&mut out, chunked(Some(Compression::Zstd)).profile("ros2")).unwrap();
        let schema = writer.add_schema("test_msgs/msg/Blob", "ros2msg", b"uint8[] data").unwrap();
        let mut channels: Vec<u16> =
            TOPICS.iter().map(|t| writer.add_channel(schema, t, "cdr", &BTreeMap::new()).unwrap()).collect();
        if k % 2 == 1 {
            channels.reverse();
        }
        for i in 0..count {
            let stamp = 1_000_000_000 + (k * count + i) * 10_000_000;
            let header = MessageHeader {
                channel_id: channels[(i % 2) as usize],
                sequence: i as u32,
                log_time: stamp,
                publish_time: stamp,
            };
            writer.write_to_known_channel(&header, format!("part {k} message {i}").as_bytes()).unwrap();
        }
        writer.finish().unwrap();
    }
    out.into_inner()
}

#[test]
fn a_split_bag_folder_is_one_timeline_and_a_missing_part_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("run");
    std::fs::create_dir(&bag).unwrap();
    for k in [0u64, 1, 3] {
        std::fs::write(bag.join(format!("run_{k}.mcap")), bag_part(k, 40)).unwrap();
    }
    std::fs::write(bag.join("run_4.mcap"), b"not an mcap at all").unwrap();
    // Listed out of order, run_2 missing, run_4 not MCAP.
    std::fs::write(
        bag.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n  relative_file_paths:\n    - run_3.mcap\n    - run_0.mcap\n    - run_2.mcap\n    - run_1.mcap\n    - run_4.mcap\n",
    )
    .unwrap();
    let recording = Recording::open(&bag).unwrap();
    let topics: Vec<&str> = recording.channels().iter().map(|c| c.topic.as_str()).collect();
    assert_eq!(topics, TOPICS, "one channel per topic across parts");
    let all = recording.all_messages();
    assert_eq!(all.len(), 120);
    assert!(all.windows(2).all(|w| w[0].log_time_ns <= w[1].log_time_ns));
    let texts: Vec<String> =
        all.iter().map(|m| String::from_utf8(recording.read(m).unwrap().data.to_vec()).unwrap()).collect();
    assert_eq!(texts[0], "part 0 message 0");
    assert_eq!(texts[40], "part 1 message 0");
    assert_eq!(texts[80], "part 3 message 0");
    // Message i of part k went to channel (i % 2) of that part's list, which odd parts reverse.
    for (m, text) in all.iter().zip(&texts) {
        let words: Vec<&str> = text.split(' ').collect();
        let (k, i): (u64, u64) = (words[1].parse().unwrap(), words[3].parse().unwrap());
        assert_eq!(recording.channels()[m.channel as usize].topic, TOPICS[((i + k) % 2) as usize], "{text}");
    }
    let damage = recording.report().damage;
    assert!(damage.contains(&Damage::MissingPart { file: "run_2.mcap".into() }), "{damage:?}");
    assert!(
        damage.iter().any(|d| matches!(d, Damage::UnreadablePart { file, .. } if file == "run_4.mcap")),
        "{damage:?}"
    );
    let info = recording.bag().unwrap();
    let listed: Vec<(&str, bool)> =
        info.parts.iter().map(|p| (p.file.as_str(), p.status == recording::file::PartStatus::Read)).collect();
    assert_eq!(
        listed,
        [
            ("run_3.mcap", true),
            ("run_0.mcap", true),
            ("run_2.mcap", false),
            ("run_1.mcap", true),
            ("run_4.mcap", false)
        ]
    );
    assert!(info.parts.iter().filter(|p| p.message_count > 0).all(|p| p.message_count == 40));

    // The recorder died before writing metadata.yaml: the .mcap files, in name order.
    std::fs::remove_file(bag.join("metadata.yaml")).unwrap();
    std::fs::remove_file(bag.join("run_4.mcap")).unwrap();
    let unlisted = Recording::open(&bag).unwrap();
    assert_eq!(unlisted.all_messages().len(), 120);
    assert_eq!(unlisted.report().damage, [Damage::NoBagMetadata { files: 3 }]);

    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    assert!(matches!(Recording::open(&empty), Err(Error::BadBag { .. })));
}

/// With statistics that vouch for the chunk, metadata and attachment indexes, opening does not read the
/// data section at all (on a cold 10 GB file that walk takes seconds): damage only the walk would meet, a
/// Data End record whose length runs past the file, goes unseen there, and a linear scan still finds it.
#[test]
fn a_complete_summary_is_trusted_without_walking_the_data_section() {
    let mut bytes = write_mcap(chunked(Some(Compression::Zstd)), 300);
    let footer = bytes.len() - 8 - 29;
    let summary_start = u64::from_le_bytes(bytes[footer + 9..footer + 17].try_into().unwrap()) as usize;
    let data_end = summary_start - 13;
    assert_eq!(bytes[data_end], 0x0f, "a Data End record before the summary");
    bytes[data_end + 1..data_end + 9].copy_from_slice(&u64::MAX.to_le_bytes());

    let indexed = Recording::from_bytes(bytes.clone(), OpenOptions::default()).unwrap();
    assert_eq!(indexed.report().indexed_by, IndexedBy::Summary);
    assert!(indexed.report().damage.is_empty(), "{:?}", indexed.report().damage);
    assert_eq!(payloads(&indexed).len(), 300);
    assert_eq!(indexed.metadata_named("hpano.test").unwrap()["k"], "v");
    assert_eq!(indexed.report().profile, "ros2");

    let linear =
        Recording::from_bytes(bytes, OpenOptions { force_linear_scan: true, strict: false }).unwrap();
    assert!(!linear.report().damage.is_empty());
}
