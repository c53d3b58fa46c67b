//! The writer: byte-identical output, summary, metadata and attachments read back, atomic finish,
//! refused messages, and copy-and-add. Must not re-test per-type encoding (that is `messages`).

use anyhow::{Context as _, Result};
use recording::Error;
use recording::msgs::decode::{Decoded, decode_message};
use recording::msgs::ros2::{self, Ros2Message as _};
use recording::msgs::types::{BevMap, TfMessage};
use recording::writer::{RecordingWriter, WriterOptions, copy_and_add};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::samples::*;

/// Writes one of every type (plus metadata and an attachment) to `path`.
fn write_sample(path: &Path) -> Result<PathBuf> {
    let mut writer = RecordingWriter::create(path)?;
    let jpeg = vec![0xFFu8, 0xD8, 1, 2, 3];
    let pixels: Vec<u8> = (0..18).collect();
    let cloud_data = cloud_bytes(Layout::Livox, &POINTS).data;
    writer.write("/tf_static", &tf_message(), 0)?;
    for i in 0..3u64 {
        let t = 1_000_000 * i;
        writer.write("/pano/image/compressed", &compressed_image(&jpeg), t)?;
        writer.write("/pano/image", &image(&pixels), t)?;
        writer.write("/livox/lidar", &point_cloud(Layout::Livox, &cloud_data), t + 1)?;
        writer.write("/livox/custom", &livox_custom(), t + 2)?;
        writer.write("/humanoidpano/bev/gt", &bev_map(true, false), t + 3)?;
    }
    writer.write("/pano/camera_info", &camera_info(), 5)?;
    writer.write("/humanoidpano/sda", &sda_trace(), 6)?;
    let truth = BTreeMap::from([("pano_from_lidar".to_owned(), "[0, 0, 0, 1, 0.1, 0, 0.2]".to_owned())]);
    writer.write_metadata("hpano.truth", truth)?;
    writer.attach("calibration.json", "application/json", 7, b"{\"ok\": true}")?;
    Ok(writer.finish()?)
}

#[test]
fn same_calls_give_byte_identical_files() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let a = std::fs::read(write_sample(&dir.path().join("a.mcap"))?)?;
    let b = std::fs::read(write_sample(&dir.path().join("b.mcap"))?)?;
    assert!(a == b, "two identical runs differ");
    Ok(())
}

#[test]
fn summary_metadata_and_attachments_read_back() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let bytes = std::fs::read(write_sample(&dir.path().join("s.mcap"))?)?;
    let summary = mcap::Summary::read(&bytes)?.context("summary")?;
    let mut topics: Vec<&str> = summary.channels.values().map(|c| c.topic.as_str()).collect();
    topics.sort_unstable();
    assert_eq!(
        topics,
        [
            "/humanoidpano/bev/gt",
            "/humanoidpano/sda",
            "/livox/custom",
            "/livox/lidar",
            "/pano/camera_info",
            "/pano/image",
            "/pano/image/compressed",
            "/tf_static"
        ]
    );
    assert_eq!(summary.schemas.len(), 8);
    for schema in summary.schemas.values() {
        let text = std::str::from_utf8(&schema.data)?;
        assert_eq!(Some(text), recording::msgs::schemas::schema_text(&schema.name), "{}", schema.name);
    }
    assert_eq!(summary.stats.as_ref().map(|s| s.message_count), Some(18));
    assert_eq!(summary.metadata_indexes.len(), 1);
    let truth = mcap::read::metadata(&bytes, &summary.metadata_indexes[0])?;
    assert_eq!(truth.name, "hpano.truth");
    assert_eq!(truth.metadata["pano_from_lidar"], "[0, 0, 0, 1, 0.1, 0, 0.2]");
    assert_eq!(summary.attachment_indexes.len(), 1);
    let attachment = mcap::read::attachment(&bytes, &summary.attachment_indexes[0])?;
    assert_eq!(attachment.name, "calibration.json");
    assert_eq!(attachment.data.as_ref(), b"{\"ok\": true}");
    // Every message decodes to its typed struct; sequences count up per channel.
    let mut sequences: BTreeMap<String, Vec<u32>> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes)? {
        let message = message?;
        let schema = message.channel.schema.as_ref().context("schema")?;
        let decoded = decode_message(
            &schema.name,
            &schema.encoding,
            &schema.data,
            &message.channel.message_encoding,
            &message.data,
        )?;
        assert!(!matches!(decoded, Decoded::Generic(_)), "{}", schema.name);
        sequences.entry(message.channel.topic.clone()).or_default().push(message.sequence);
    }
    assert_eq!(sequences["/pano/image"], [0, 1, 2]);
    Ok(())
}

#[test]
fn unfinished_writer_leaves_no_file() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("out.mcap");
    let mut writer = RecordingWriter::create(&path)?;
    let tmp = writer.tmp_path().to_path_buf();
    assert_eq!(tmp.file_name().unwrap().to_string_lossy(), format!("out.mcap.tmp-{}", std::process::id()));
    writer.write("/tf", &tf_message(), 1)?;
    assert!(tmp.exists() && !path.exists());
    drop(writer);
    assert!(!tmp.exists() && !path.exists());
    assert_eq!(std::fs::read_dir(dir.path())?.count(), 0);

    // A finished writer leaves exactly the final file.
    let mut writer = RecordingWriter::create(&path)?;
    writer.write("/tf", &tf_message(), 1)?;
    // One topic keeps one type.
    assert!(matches!(writer.write("/tf", &camera_info(), 2), Err(Error::InvalidValue { .. })));
    writer.finish()?;
    let names: Vec<_> = std::fs::read_dir(dir.path())?.map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names, ["out.mcap"]);
    Ok(())
}

#[test]
fn writer_rejects_unencodable_messages() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let mut writer = RecordingWriter::create(dir.path().join("x.mcap"))?;
    let mut late = tf_message();
    late.transforms[0].header.stamp_ns = u64::MAX;
    assert!(matches!(writer.write("/tf", &late, 0), Err(Error::InvalidValue { .. })));
    let mut bad = bev_map(false, false);
    bad.heights.pop();
    assert!(matches!(writer.write("/bev", &bad, 0), Err(Error::InvalidValue { .. })));
    // The writer is still usable after a rejected message.
    writer.write("/tf", &tf_message(), 0)?;
    let bytes = std::fs::read(writer.finish()?)?;
    assert_eq!(mcap::MessageStream::new(&bytes)?.count(), 1);
    Ok(())
}

/// Topic, sequence, log time, publish time, data.
type CopiedMessage = (String, u32, u64, u64, Vec<u8>);

#[test]
fn copy_and_add_keeps_everything_and_adds_channels() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let input = write_sample(&dir.path().join("in.mcap"))?;
    let before = std::fs::read(&input)?;
    let output = dir.path().join("out.mcap");

    let pred = bev_map(false, true);
    let mut writer =
        copy_and_add(&input, &output, &WriterOptions::default(), &["/humanoidpano/sda"], |msg, w| {
            if msg.channel.topic == "/pano/image/compressed" {
                w.write("/humanoidpano/bev/pred", &pred, msg.log_time)?;
            }
            Ok(())
        })?;
    writer.write_metadata("hpano.infer", BTreeMap::from([("model".to_owned(), "tiny".to_owned())]))?;
    writer.finish()?;
    assert_eq!(std::fs::read(&input)?, before, "input modified");

    let after = std::fs::read(&output)?;
    let read_all = |bytes: &[u8]| -> Result<Vec<CopiedMessage>> {
        mcap::MessageStream::new(bytes)?
            .map(|m| {
                let m = m?;
                Ok((m.channel.topic.clone(), m.sequence, m.log_time, m.publish_time, m.data.to_vec()))
            })
            .collect()
    };
    let mut original: Vec<_> =
        read_all(&before)?.into_iter().filter(|m| m.0 != "/humanoidpano/sda").collect();
    let copied = read_all(&after)?;
    let (added, kept): (Vec<_>, Vec<_>) = copied.into_iter().partition(|m| m.0 == "/humanoidpano/bev/pred");
    // The copy is in log-time order (ties in channel order); the input was written in another order.
    assert!(kept.windows(2).all(|w| w[0].2 <= w[1].2), "log-time order");
    let mut kept_sorted = kept.clone();
    kept_sorted.sort();
    original.sort();
    assert_eq!(kept_sorted, original);
    assert_eq!(added.len(), 3);
    assert_eq!(
        added.iter().map(|m| (m.1, m.2)).collect::<Vec<_>>(),
        [(0, 0), (1, 1_000_000), (2, 2_000_000)]
    );
    let decoded = decode_message(BevMap::SCHEMA_NAME, "ros2msg", &[], "cdr", &added[0].4)?;
    assert_eq!(decoded, Decoded::BevMap(pred));

    let summary = mcap::Summary::read(&after)?.context("summary")?;
    assert!(summary.channels.values().all(|c| c.topic != "/humanoidpano/sda"));
    let names: Vec<String> = summary
        .metadata_indexes
        .iter()
        .map(|i| mcap::read::metadata(&after, i).map(|m| m.name))
        .collect::<Result<_, _>>()?;
    assert_eq!(names, ["hpano.truth", "hpano.infer"]);
    assert_eq!(summary.attachment_indexes.len(), 1);

    // Copying onto the input itself is refused and leaves it alone.
    let refused = copy_and_add(&input, &input, &WriterOptions::default(), &[], |_, _| Ok(()));
    assert!(matches!(refused, Err(Error::InvalidValue { .. })), "{refused:?}");
    assert_eq!(std::fs::read(&input)?, before);
    // A truncated input is an error and leaves no output.
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &before[..before.len() / 2])?;
    let out2 = dir.path().join("out2.mcap");
    assert!(copy_and_add(&cut, &out2, &WriterOptions::default(), &[], |_, _| Ok(())).is_err());
    assert!(!out2.exists());
    Ok(())
}

#[test]
fn copy_and_add_of_a_foreign_file_without_summary() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let input = dir.path().join("foreign.mcap");
    {
        let options = mcap::WriteOptions::new()
            .profile("")
            .compression(None)
            .repeat_channels(false)
            .repeat_schemas(false)
            .compression_threads(0);
        let mut w = options.create(std::io::BufWriter::new(std::fs::File::create(&input)?))?;
        // A schemaless JSON channel with a high id and a CDR channel with a non-default id.
        let json = w.add_channel_with_id(40, 0, "/notes", "json", &BTreeMap::new())?;
        let schema =
            w.add_schema_with_id(9, TfMessage::SCHEMA_NAME, "ros2msg", TfMessage::schema_text().as_bytes())?;
        let tf = w.add_channel_with_id(7, schema, "/tf", "cdr", &BTreeMap::new())?;
        let header = |channel_id, sequence, t| mcap::records::MessageHeader {
            channel_id,
            sequence,
            log_time: t,
            publish_time: t + 1,
        };
        w.write_to_known_channel(&header(json, 5, 10), b"{\"a\": 1}")?;
        w.write_to_known_channel(&header(tf, 9, 20), &ros2::encode(&tf_message())?)?;
        w.finish()?;
    }
    let bytes = std::fs::read(&input)?;
    let summary = mcap::Summary::read(&bytes)?.context("summary")?;
    assert!(summary.channels.is_empty(), "the input must exercise the no-summary path");

    let output = dir.path().join("copy.mcap");
    let mut seen = Vec::new();
    let writer = copy_and_add(&input, &output, &WriterOptions::default(), &[], |msg, w| {
        seen.push((msg.channel.topic.clone(), msg.channel.schema.as_ref().map(|s| s.name.clone())));
        w.write("/tf/added", &tf_message(), msg.log_time)
    })?;
    writer.finish()?;
    assert_eq!(
        seen,
        [("/notes".to_owned(), None), ("/tf".to_owned(), Some(TfMessage::SCHEMA_NAME.to_owned()))]
    );

    let copied = std::fs::read(&output)?;
    let summary = mcap::Summary::read(&copied)?.context("summary")?;
    let ids: BTreeMap<&str, u16> = summary.channels.values().map(|c| (c.topic.as_str(), c.id)).collect();
    assert_eq!(ids["/notes"], 40);
    assert_eq!(ids["/tf"], 7);
    assert!(![40, 7].contains(&ids["/tf/added"]));
    let messages: Vec<_> = mcap::MessageStream::new(&copied)?.collect::<Result<_, _>>()?;
    let summary_of =
        |m: &mcap::Message<'_>| (m.channel.topic.clone(), m.sequence, m.log_time, m.publish_time);
    assert_eq!(
        messages.iter().map(summary_of).collect::<Vec<_>>(),
        [
            ("/notes".to_owned(), 5, 10, 11),
            ("/tf/added".to_owned(), 0, 10, 10),
            ("/tf".to_owned(), 9, 20, 21),
            ("/tf/added".to_owned(), 1, 20, 20),
        ]
    );
    assert_eq!(messages[0].data.as_ref(), b"{\"a\": 1}");
    let Some(Ok(mcap::records::Record::Header(header))) = mcap::read::LinearReader::new(&copied)?.next()
    else {
        anyhow::bail!("no header");
    };
    assert_eq!(header.profile, "", "the input's profile is kept");
    Ok(())
}
