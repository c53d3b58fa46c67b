//! Issue 16's acceptance test: every `hpano` command that takes a FILE takes a rosbag2 bag folder.
//! A short synthetic walk is split, by log time, into a bag of three MCAP parts the way rosbag2 writes
//! them (each part defines the schemas and channels it uses, under ids of its own; zstd chunks), with a
//! `metadata.yaml` that lists the parts out of order. Each command's entry point (what `main` dispatches
//! to) then runs on the folder; a second bag misses a part.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result};
use humanoidpano::model::weights::Weights;
use pipeline::eval::{EvalOptions, Evaluation, evaluate};
use recording::file::{Damage, PartStatus, Recording};
use recording::frames::Topics;

use crate::train::LogitAdjust;

/// The committed tiny model (sample_logs/README.md).
const WEIGHTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../sample_logs/tiny.safetensors");
const PARTS: usize = 3;
/// The order `metadata.yaml` lists the parts in (not their time order).
const LISTED: [usize; PARTS] = [2, 0, 1];

fn part_name(part: usize) -> String {
    format!("run_{part}.mcap")
}

/// The walk: a single MCAP file and the same messages as a bag folder.
struct Walk {
    dir: tempfile::TempDir,
    file: PathBuf,
    bag: PathBuf,
    /// Messages of the whole walk, per topic.
    counts: BTreeMap<String, u64>,
    messages: u64,
    frames: usize,
    /// Messages in each part, in time order.
    part_messages: Vec<u64>,
}

/// `hpano synth` of 0.6 s (6 frames, 256 x 128 panoramas, a thin LiDAR) with a 1 degree calibration error,
/// split into a bag.
fn walk() -> Result<Walk> {
    let dir = tempfile::tempdir()?;
    let file = dir.path().join("walk.mcap");
    crate::synth::run(crate::synth::SynthArgs {
        out: file.clone(),
        seed: 3,
        seconds: 0.6,
        pano_width: 256,
        bev_cells: 50,
        bev_res: 0.2,
        miscalibrate: Some("1,-0.5,0 deg".into()),
        drift_deg: 0.0,
        lidar_rate: 20_000,
        jpeg_quality: 80,
        ..crate::synth::SynthArgs::defaults()
    })?;
    let recording = Recording::open(&file)?;
    let counts = topic_counts(&recording);
    let messages = counts.values().sum();
    let frames = pipeline::source::Source::open(&file)?.frames.len();
    anyhow::ensure!(frames >= PARTS, "the walk has {frames} frames");
    let bag = dir.path().join("walk_bag");
    let part_messages = write_bag(&recording, &bag)?;
    Ok(Walk { dir, file, bag, counts, messages, frames, part_messages })
}

fn topic_counts(recording: &Recording) -> BTreeMap<String, u64> {
    recording.channels().iter().map(|c| (c.topic.clone(), c.message_count)).collect()
}

/// Writes `recording` as a rosbag2 bag folder of [`PARTS`] parts cut by log time; returns the messages
/// of each part.
fn write_bag(recording: &Recording, bag: &Path) -> Result<Vec<u64>> {
    std::fs::create_dir_all(bag)?;
    let messages = recording.all_messages();
    let (t0, t1) = recording.time_range_ns().context("an empty walk")?;
    let span = u128::from(t1 - t0) + 1;
    let part_of = |t: u64| (u128::from(t - t0) * PARTS as u128 / span) as usize;
    let profile = recording.report().profile;
    let mut part_messages = Vec::new();
    let mut files = String::new();
    for part in 0..PARTS {
        let in_part: Vec<_> = messages.iter().filter(|m| part_of(m.log_time_ns) == part).collect();
        let mut writer = mcap::WriteOptions::new()
            .profile(profile.clone())
            .library("hpano bag_tests (rosbag2-like)")
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(64 << 10))
            .create(BufWriter::new(File::create(bag.join(part_name(part)))?))?;
        // The channels this part uses, registered in an order of its own: their ids differ between parts.
        let mut used: Vec<u32> = in_part.iter().map(|m| m.channel).collect();
        used.sort_unstable();
        used.dedup();
        let turn = part % used.len().max(1);
        used.rotate_left(turn);
        let mut ids = HashMap::new();
        for &k in &used {
            let channel = &recording.channels()[k as usize];
            let schema_id = match &channel.schema {
                Some(s) => writer.add_schema(&s.name, &s.encoding, &s.data)?,
                None => 0,
            };
            let id = writer.add_channel(
                schema_id,
                &channel.topic,
                &channel.message_encoding,
                &channel.metadata,
            )?;
            ids.insert(k, id);
        }
        for message in &in_part {
            let raw = recording.read(message)?;
            let header = mcap::records::MessageHeader {
                channel_id: ids[&message.channel],
                sequence: raw.sequence,
                log_time: raw.log_time_ns,
                publish_time: raw.publish_time_ns,
            };
            writer.write_to_known_channel(&header, &raw.data)?;
        }
        // Metadata and attachments at the end, as rosbag2's MCAP storage writes its own.
        if part == 0 {
            for metadata in recording.metadata() {
                writer.write_metadata(metadata)?;
            }
            for attachment in recording.attachments() {
                writer.attach(&mcap::Attachment {
                    log_time: attachment.log_time_ns,
                    create_time: attachment.create_time_ns,
                    name: attachment.name.clone(),
                    media_type: attachment.media_type.clone(),
                    data: std::borrow::Cow::Borrowed(recording.attachment_data(attachment)?),
                })?;
            }
        }
        writer.finish()?;
        writer.into_inner().flush()?;
        let (first, last) =
            in_part.first().zip(in_part.last()).map_or((t0, t0), |(a, b)| (a.log_time_ns, b.log_time_ns));
        part_messages.push(in_part.len() as u64);
        files.push_str(&format!(
            "    - path: {}\n      starting_time:\n        nanoseconds_since_epoch: {first}\n      \
             duration:\n        nanoseconds: {}\n      message_count: {}\n",
            part_name(part),
            last - first,
            in_part.len()
        ));
    }
    let mut topics = String::new();
    for channel in recording.channels() {
        topics.push_str(&format!(
            "    - topic_metadata:\n        name: {}\n        type: {}\n        serialization_format: {}\n        \
             offered_qos_profiles: \"\"\n        type_description_hash: \"\"\n      message_count: {}\n",
            channel.topic,
            channel.schema_name(),
            channel.message_encoding,
            channel.message_count
        ));
    }
    let listed: String = LISTED.iter().map(|&p| format!("    - {}\n", part_name(p))).collect();
    let yaml = format!(
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n  duration:\n    \
         nanoseconds: {}\n  starting_time:\n    nanoseconds_since_epoch: {t0}\n  message_count: {}\n  \
         topics_with_message_count:\n{topics}  compression_format: \"\"\n  compression_mode: \"\"\n  \
         relative_file_paths:\n{listed}  files:\n{files}  custom_data: ~\n  ros_distro: jazzy\n",
        t1 - t0,
        messages.len()
    );
    std::fs::write(bag.join("metadata.yaml"), yaml)?;
    Ok(part_messages)
}

fn eval_args(files: Vec<PathBuf>) -> crate::eval::EvalArgs {
    crate::eval::EvalArgs {
        files,
        weights: Some(WEIGHTS.into()),
        noise: None,
        json: true,
        baseline: false,
        frame_stride: 1,
        logit_adjust: LogitAdjust { tau: 0.0 },
        exclude_void: false,
        protocol: pipeline::eval::Protocol::CameraVisible,
        accumulate: crate::train::Accumulate::default(),
    }
}

fn export_args(file: &Path, rerun: PathBuf) -> crate::export::ExportArgs {
    crate::export::ExportArgs {
        file: file.to_owned(),
        rerun,
        from: None,
        to: None,
        every: 1,
        world_frame: "base_link".into(),
        max_range: 20.0,
    }
}

fn calib_args(file: &Path, out: &Path, write_mcap: Option<PathBuf>) -> crate::calib::CalibArgs {
    crate::calib::CalibArgs {
        file: file.to_owned(),
        frames: 3,
        init: None,
        json: true,
        max_width: 128,
        coarsest_width: 256,
        regions: crate::calib::Regions(humanoidpano::calib::RefineOptions::default().cost.regions),
        stitch: None,
        rotation_only: false,
        write_json: Some(out.join("calib.json")),
        write_urdf: Some(out.join("calib.urdf")),
        write_mcap,
        odom_frame: pipeline::calib::ODOM_FRAME.into(),
        fixed_time_offset: false,
        time_offset_ms: None,
        time_starts: 3,
    }
}

fn infer_args(input: &Path, out: PathBuf) -> crate::infer::InferArgs {
    crate::infer::InferArgs {
        input: input.to_owned(),
        weights: WEIGHTS.into(),
        out,
        trace_stride: 10,
        logit_adjust: LogitAdjust { tau: 0.0 },
        accumulate: crate::train::Accumulate::default(),
    }
}

/// The model's scores on `path`, as `hpano eval` computes them.
fn scores(path: &Path) -> Result<Evaluation> {
    let weights = Weights::load(Path::new(WEIGHTS))?;
    let model = weights.model()?;
    let options = EvalOptions { frame_stride: 1, ..EvalOptions::default() };
    Ok(evaluate(&[path.to_owned()], &weights.config, Some(&model), &options, &mut |_| {})?)
}

#[test]
fn every_command_that_takes_a_file_takes_a_bag_folder() -> Result<()> {
    let walk = walk()?;
    let out = walk.dir.path();
    assert_eq!(walk.part_messages.iter().sum::<u64>(), walk.messages);
    assert!(walk.part_messages.iter().all(|&n| n > 0), "{:?}", walk.part_messages);
    // The parts number the same topics differently: opening the bag has to merge them by topic.
    let ids: Vec<BTreeMap<String, u16>> = (0..PARTS)
        .map(|p| {
            let part = Recording::open(walk.bag.join(part_name(p)))?;
            Ok(part.channels().iter().map(|c| (c.topic.clone(), c.id)).collect())
        })
        .collect::<Result<_>>()?;
    assert!(ids[1..].iter().all(|other| other != &ids[0]), "{ids:?}");

    // info: the three parts, in metadata.yaml's order, and every message of the walk.
    crate::info::run(crate::info::InfoArgs { file: walk.bag.clone(), json: false, linear: false })?;
    crate::info::run(crate::info::InfoArgs { file: walk.bag.clone(), json: true, linear: true })?;
    let recording = Recording::open(&walk.bag)?;
    let report = pipeline::info::report(&recording, &walk.bag);
    let bag = report.bag.as_ref().context("the report names the bag")?;
    let listed: Vec<String> = LISTED.iter().map(|&p| part_name(p)).collect();
    assert_eq!(bag.parts.iter().map(|p| p.file.clone()).collect::<Vec<_>>(), listed);
    assert_eq!(bag.storage, "mcap");
    for part in &bag.parts {
        assert_eq!(part.status, PartStatus::Read, "{}", part.file);
        let number: usize = part.file["run_".len()..part.file.len() - ".mcap".len()].parse()?;
        assert_eq!(part.message_count, walk.part_messages[number], "{}", part.file);
    }
    assert_eq!(report.message_count, walk.messages);
    assert_eq!(report.frame_count, walk.frames);
    assert!(report.damage.is_empty(), "{:?}", report.damage);
    assert_eq!(topic_counts(&recording), walk.counts);
    let single = pipeline::info::report(&Recording::open(&walk.file)?, &walk.file);
    assert_eq!((report.start_ns, report.end_ns), (single.start_ns, single.end_ns));
    assert_eq!(report.metadata, single.metadata);
    eprintln!(
        "info: {} parts, {} messages, {} frames, {} chunks, indexed by {}",
        bag.parts.len(),
        report.message_count,
        report.frame_count,
        report.chunk_count,
        report.indexed_by
    );

    // view: what `hpano view DIR` opens, with the walk's frames and topics; a frame loads.
    let opened = crate::view::loader::open_source(crate::view::loader::Source::Path(walk.bag.clone()))?;
    assert_eq!(opened.frames.len(), walk.frames);
    assert!(opened.damage.is_empty(), "{:?}", opened.damage);
    assert_eq!(opened.topics.len(), walk.counts.len());
    let last = recording::frames::load_frame(&opened.recording, &opened.frames, walk.frames - 1, &opened.tf)?;
    assert!(last.bev_gt.is_some() && last.pano_from_lidar.is_some());

    // export: an .rrd with every frame, scan and ground truth.
    let rrd = out.join("walk_bag.rrd");
    crate::export::run(export_args(&walk.bag, rrd.clone()))?;
    let rrd_bytes = std::fs::metadata(&rrd)?.len();
    assert!(rrd_bytes > 10_000, "{rrd_bytes} bytes");
    let options = crate::export::options(&export_args(&walk.bag, rrd.clone()))?;
    let summary = rerun_export::export(&recording, &options, &out.join("again.rrd"), &mut |_, _| {
        std::ops::ControlFlow::Continue(())
    })?;
    assert_eq!(
        (summary.frames, summary.lidar_scans, summary.bev_gt),
        (walk.frames, walk.frames, walk.frames)
    );
    eprintln!("export: {} ({rrd_bytes} bytes)", crate::export::describe(&summary));

    // calib: refines from the bag's /tf_static and writes all three outputs; the corrected copy is a
    // single file with every message of the bag.
    let corrected = out.join("walk_bag.corrected.mcap");
    crate::calib::run(calib_args(&walk.bag, out, Some(corrected.clone())))?;
    let json = std::fs::read_to_string(out.join("calib.json"))?;
    let estimate = pipeline::calib::files::from_json(&json)?;
    assert!(std::fs::read_to_string(out.join("calib.urdf"))?.contains("livox_frame"));
    let copy = Recording::open(&corrected)?;
    assert!(copy.bag().is_none());
    assert_eq!(topic_counts(&copy), walk.counts);
    let copied = pipeline::source::Source::open(&corrected)?;
    assert_eq!(copied.frames.len(), walk.frames);
    let recorded = copied.frame(0)?.pano_from_lidar.context("the copy's extrinsic")?;
    let (deg, m) = humanoidpano::calib::error_deg_m(&recorded, &estimate.parent_from_child);
    assert!(deg < 1e-6 && m < 1e-6, "the copy carries the estimate ({deg} deg, {m} m off)");
    assert!(copy.metadata_named("hpano.calib").is_some());
    eprintln!("calib: {}", json.lines().take(12).collect::<Vec<_>>().join(" "));

    // drift: tracks the bag's frames at the refined extrinsic; bad options are refused.
    let drift_args = |frames| crate::drift::DriftArgs {
        file: walk.bag.clone(),
        frames,
        track: true,
        init: Some(out.join("calib.json")),
        time_offset_ms: None,
        width: 256,
        neighbours: 1,
        regions: crate::calib::Regions((4, 2)),
        stitch: None,
        odom_frame: pipeline::calib::ODOM_FRAME.into(),
        json: true,
    };
    crate::drift::run(drift_args(3))?;
    let refused = format!("{:#}", crate::drift::run(drift_args(0)).unwrap_err());
    assert!(refused.contains("--frames 0"), "{refused}");

    // eval: the bag scores exactly as the file does.
    crate::eval::run(eval_args(vec![walk.bag.clone()]))?;
    let (from_bag, from_file) = (scores(&walk.bag)?, scores(&walk.file)?);
    assert_eq!(from_bag.frames, walk.frames);
    assert_eq!(from_bag.frames, from_file.frames);
    assert_eq!(format!("{:?}", from_bag.camera_visible), format!("{:?}", from_file.camera_visible));
    eprintln!(
        "eval: {} frames, Acc {:.4}, mIoU {:.4} (the file: Acc {:.4})",
        from_bag.frames,
        from_bag.camera_visible.acc,
        from_bag.camera_visible.m_iou,
        from_file.camera_visible.acc
    );

    // infer: one MCAP file with every message of the bag and a prediction and a trace per frame.
    let inferred = out.join("walk_bag.infer.mcap");
    crate::infer::run(infer_args(&walk.bag, inferred.clone()))?;
    let result = Recording::open(&inferred)?;
    assert!(result.bag().is_none() && result.report().damage.is_empty());
    let mut expected = walk.counts.clone();
    let topics = Topics::default();
    expected.insert(topics.bev_pred.clone(), walk.frames as u64);
    expected.insert(topics.sda.clone(), walk.frames as u64);
    assert_eq!(topic_counts(&result), expected);
    assert_eq!(result.metadata().len(), recording.metadata().len());
    eprintln!(
        "infer: {} messages ({} predictions) in {}",
        expected.values().sum::<u64>(),
        walk.frames,
        inferred.display()
    );

    // train reads its --data through the same Source: one short epoch on the bag.
    let weights = out.join("bag.safetensors");
    crate::train::run(crate::train::TrainArgs {
        data: vec![walk.bag.clone()],
        config: "tiny".into(),
        out: weights.clone(),
        aug: false,
        epochs: 1,
        batch: 2,
        lr: 2e-3,
        seed: 0,
        resume: None,
        frame_stride: 2,
        no_sda: false,
        no_sgc: false,
        zero_padding: false,
        value_proj: false,
        accumulate: crate::train::Accumulate::default(),
        class_balance: 0.0,
    })?;
    Weights::load(&weights)?.model()?;
    Ok(())
}

#[test]
fn a_bag_missing_a_part_is_read_where_it_can_be_and_never_copied() -> Result<()> {
    let walk = walk()?;
    let out = walk.dir.path();
    let missing = part_name(1);
    std::fs::remove_file(walk.bag.join(&missing))?;
    let is_missing = |d: &Damage| matches!(d, Damage::MissingPart { file } if *file == missing);

    // info: what the other parts hold, and the missing part named.
    crate::info::run(crate::info::InfoArgs { file: walk.bag.clone(), json: false, linear: false })?;
    let recording = Recording::open(&walk.bag)?;
    assert!(recording.report().damage.iter().any(is_missing), "{:?}", recording.report().damage);
    let report = pipeline::info::report(&recording, &walk.bag);
    let bag = report.bag.as_ref().context("the report names the bag")?;
    let part = bag.parts.iter().find(|p| p.file == missing).context("the missing part is listed")?;
    assert_eq!(part.status, PartStatus::Missing);
    assert_eq!(report.message_count, walk.messages - walk.part_messages[1]);
    assert!(report.damage.iter().any(|d| d.contains(&missing)), "{:?}", report.damage);
    assert!(report.frame_count > 0 && report.frame_count < walk.frames, "{} frames", report.frame_count);

    // view opens it and says it is damaged.
    let opened = crate::view::loader::open_source(crate::view::loader::Source::Path(walk.bag.clone()))?;
    assert_eq!(opened.frames.len(), report.frame_count);
    assert!(opened.lossy_damage.iter().any(|d| d.contains(&missing)), "{:?}", opened.lossy_damage);

    // export and eval run on what is there.
    let rrd = out.join("damaged.rrd");
    crate::export::run(export_args(&walk.bag, rrd.clone()))?;
    assert!(std::fs::metadata(&rrd)?.len() > 10_000);
    crate::eval::run(eval_args(vec![walk.bag.clone()]))?;
    assert_eq!(scores(&walk.bag)?.frames, report.frame_count);

    // infer and the calibration's corrected copy would write a recording without the part: refused.
    let inferred = out.join("damaged.infer.mcap");
    let err = crate::infer::run(infer_args(&walk.bag, inferred.clone())).unwrap_err();
    let message = format!("{err:#}");
    assert!(message.contains(&missing), "{message}");
    assert!(!inferred.exists(), "nothing is left behind");
    let corrected = out.join("damaged.corrected.mcap");
    let err = crate::calib::run(calib_args(&walk.bag, out, Some(corrected.clone()))).unwrap_err();
    let calib_message = format!("{err:#}");
    assert!(calib_message.contains(&missing), "{calib_message}");
    assert!(!corrected.exists(), "nothing is left behind");
    // The refinement itself reads what is there.
    crate::calib::run(calib_args(&walk.bag, out, None))?;
    eprintln!("missing part: infer: {message}\ncalib --write-mcap: {calib_message}");
    Ok(())
}

/// Every FILE argument's help names bag folders.
#[test]
fn the_help_of_every_command_that_takes_a_recording_names_bag_folders() {
    use clap::CommandFactory as _;
    let mut cli = crate::Cli::command();
    for name in ["info", "view", "export", "calib", "drift", "eval", "infer", "train"] {
        let command = cli.find_subcommand_mut(name).expect("a subcommand");
        let help = command.render_long_help().to_string();
        let words = help.split_whitespace().collect::<Vec<_>>().join(" ");
        assert!(words.contains("rosbag2 bag folder"), "hpano {name} --help:\n{help}");
    }
}
