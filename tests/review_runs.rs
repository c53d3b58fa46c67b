//! `hpano review` end to end on synthetic runs written inside the test: a clean walk, a miscalibrated one,
//! one whose camera mount drifts, one with dropped panoramas and scans (removed by the `mcap` crate's own
//! reader and writer), a truncated copy and a file that is not MCAP. Each must be flagged for its own reason
//! (drift at the frames where the truth drifts), the tables must round-trip, and a resumed review reuses
//! its parts.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::AtomicBool;

use anyhow::{Context as _, Result};
use humanoidpano::calib::rotation_vector_deg;
use pipeline::source::Source;
use review::batch::{Batch, Event, review_all, write_outputs};
use review::flags::Thresholds;
use review::measure::ReviewOptions;
use review::report::ReportContext;
use review::{Flag, RunReview, tables};
use synthetic::{RecordOptions, SynthConfig, World, record};

const SECONDS: f64 = 3.0;
const WIDTH: u32 = 1024;

fn synth(
    path: &Path,
    seed: u64,
    drift_deg: f64,
    miscalibration: Option<humanoidpano::Isometry3>,
) -> Result<World> {
    let world = World::new(SynthConfig { seed, duration_s: SECONDS, drift_deg, ..Default::default() })?;
    let options = RecordOptions { pano_width: WIDTH, jpeg_quality: 80, miscalibration, ..Default::default() };
    record(&world, path, &options, &mut |_| {})?;
    Ok(world)
}

/// A copy of `input` without the panoramas of frames `pano_drops` and the scans of frames `scan_drops`
/// (counted in log-time order on each topic), written with the `mcap` crate.
fn drop_frames(input: &Path, output: &Path, pano_drops: &[usize], scan_drops: &[usize]) -> Result<()> {
    let bytes = std::fs::read(input)?;
    let mut writer = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(output)?))?;
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes)? {
        let message = message?;
        let topic = message.channel.topic.clone();
        let n = seen.entry(topic.clone()).or_default();
        let k = *n;
        *n += 1;
        if (topic == "/pano/image/compressed" && pano_drops.contains(&k))
            || (topic == "/livox/lidar" && scan_drops.contains(&k))
        {
            continue;
        }
        let id = match channels.get(&message.channel.id) {
            Some(&id) => id,
            None => {
                let schema = message.channel.schema.as_ref().context("schema")?;
                let schema_id = writer.add_schema(&schema.name, &schema.encoding, &schema.data)?;
                let id = writer.add_channel(
                    schema_id,
                    &topic,
                    &message.channel.message_encoding,
                    &message.channel.metadata,
                )?;
                channels.insert(message.channel.id, id);
                id
            }
        };
        writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: message.sequence,
                log_time: message.log_time,
                publish_time: message.publish_time,
            },
            &message.data,
        )?;
    }
    writer.finish()?;
    Ok(())
}

fn review_of<'a>(reviews: &'a [RunReview], path: &Path) -> &'a RunReview {
    reviews.iter().find(|r| Path::new(&r.run.path) == path).expect("a row for every run")
}

fn flagged_frames(review: &RunReview, flag: Flag) -> Vec<u32> {
    review.frames.iter().filter(|f| f.flags.contains(&flag)).map(|f| f.frame).collect()
}

#[test]
fn review_flags_each_run_for_its_reason_at_its_frames() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let runs_dir = dir.path().join("runs");
    std::fs::create_dir_all(&runs_dir)?;
    let clean = runs_dir.join("clean.mcap");
    let miscalibrated = runs_dir.join("miscalibrated.mcap");
    let drift = runs_dir.join("drift.mcap");
    let dropped = runs_dir.join("dropped.mcap");
    let truncated = runs_dir.join("truncated.mcap");
    let not_mcap = runs_dir.join("notes.mcap");
    synth(&clean, 5, 0.0, None)?;
    let error = humanoidpano::Isometry3::from_yaw_pitch_roll(
        2f64.to_radians(),
        -1f64.to_radians(),
        1f64.to_radians(),
        glam::DVec3::new(0.03, -0.02, 0.0),
    );
    synth(&miscalibrated, 6, 0.0, Some(error))?;
    let drift_world = synth(&drift, 7, 1.5, None)?;
    drop_frames(&clean, &dropped, &[10, 11, 12], &[20])?;
    let whole = std::fs::read(&clean)?;
    std::fs::write(&truncated, &whole[..whole.len() * 6 / 10])?;
    std::fs::write(&not_mcap, b"these are notes, not a recording\n")?;

    let out = dir.path().join("review");
    let runs = review::collect::collect_runs(std::slice::from_ref(&runs_dir))?;
    assert_eq!(runs.len(), 6);
    let batch = Batch {
        runs: runs.clone(),
        out: out.clone(),
        options: ReviewOptions { calib_frames: 15, ..ReviewOptions::default() },
        model: None,
        jobs: 2,
        memory_budget_bytes: 2 << 30,
        fresh: false,
    };
    let events = std::sync::Mutex::new(Vec::new());
    let outcome = review_all(
        &batch,
        &|e| {
            if let Event::Finished { review, reused, .. } = e {
                events.lock().unwrap().push((review.run.run_id.clone(), reused));
            }
        },
        &AtomicBool::new(false),
    )?;
    assert_eq!((outcome.reviewed, outcome.reused), (6, 0));
    let reviews = &outcome.reviews;
    let mut summary = String::new();
    for r in reviews {
        summary.push_str(&format!(
            "{}: {:?} offset {:?} drift {:?} refine {:?} +- {:?} deg {:?} m\n",
            r.run.run_id,
            r.run.flags,
            r.run.extrinsic_offset_deg,
            r.run.drift_deg,
            r.run.refine_rotation_deg,
            r.run.refine_rotation_sd_deg,
            r.run.refine_translation_m
        ));
    }
    eprintln!("{summary}");

    assert!(review_of(reviews, &clean).run.flags.is_empty(), "clean:\n{summary}");
    assert_eq!(review_of(reviews, &miscalibrated).run.flags, [Flag::Miscalibrated], "{summary}");
    assert_eq!(review_of(reviews, &not_mcap).run.flags, [Flag::Unreadable], "{summary}");
    let t = review_of(reviews, &truncated);
    assert!(t.run.flags.contains(&Flag::Damaged) && t.run.error.is_none(), "{summary}");
    assert!(t.run.damage.iter().any(|d| d.contains("truncat")), "{:?}", t.run.damage);
    assert!(t.run.frames > 0 && t.run.frames < review_of(reviews, &clean).run.frames);

    // Dropped: the panoramas after the gap and the scan counted; the frame after the gap flagged.
    let d = review_of(reviews, &dropped);
    assert_eq!(d.run.flags, [Flag::DroppedFrames], "{summary}");
    assert_eq!((d.run.pano_dropped, d.run.lidar_dropped), (3, 1));
    assert_eq!(flagged_frames(d, Flag::DroppedFrames), [10], "frame 10 is the old frame 13");
    assert_eq!(d.frames[10].dropped_before, 3);
    assert!(d.frames[19].offset_ms.is_none() || d.frames[18].points.is_some());

    // Drift: flagged exactly where the truth moves away from the run's own rotation by clearly more than
    // the threshold, and not where it clearly does not.
    let r = review_of(reviews, &drift);
    assert!(r.run.flags.contains(&Flag::Drift), "{summary}");
    assert!(r.run.flags.iter().all(|f| [Flag::Drift, Flag::Miscalibrated].contains(f)), "{summary}");
    let source = Source::open(&drift)?;
    let recorded = source.frame(0)?.pano_from_lidar.context("recorded extrinsic")?;
    let scored: Vec<&review::FrameRow> = r.frames.iter().filter(|f| f.drift_deg.is_some()).collect();
    let truth: Vec<[f64; 3]> = scored
        .iter()
        .map(|f| rotation_vector_deg(&recorded, &drift_world.pano_from_lidar(f.stamp_ns)))
        .collect();
    let centre = [0, 1, 2].map(|a| {
        let mut v: Vec<f64> = truth.iter().map(|t| t[a]).collect();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
    });
    let limit = Thresholds::default().max_drift_deg;
    let mut checked = (0, 0);
    for (f, t) in scored.iter().zip(&truth) {
        let true_drift =
            ((t[0] - centre[0]).powi(2) + (t[1] - centre[1]).powi(2) + (t[2] - centre[2]).powi(2)).sqrt();
        let estimated = f.drift_deg.unwrap_or(0.0);
        eprintln!("frame {:>3}: true drift {true_drift:.3} deg, estimated {estimated:.3}", f.frame);
        if true_drift > limit + 0.25 {
            assert!(f.flags.contains(&Flag::Drift), "frame {} drifts {true_drift:.2} deg", f.frame);
            checked.0 += 1;
        } else if true_drift < limit - 0.25 {
            assert!(!f.flags.contains(&Flag::Drift), "frame {} drifts only {true_drift:.2} deg", f.frame);
            checked.1 += 1;
        }
    }
    assert!(checked.0 >= 2 && checked.1 >= 2, "both kinds of frames checked: {checked:?}");
    // The run's own extrinsic is off the recorded one by the drift's mean: miscalibrated exactly when the
    // truth's median rotation clearly is.
    let true_offset = (centre[0].powi(2) + centre[1].powi(2) + centre[2].powi(2)).sqrt();
    eprintln!(
        "drift run: true median offset {true_offset:.3} deg, estimated {:?}",
        r.run.extrinsic_offset_deg
    );
    if true_offset > Thresholds::default().max_extrinsic_deg + 0.15 {
        assert!(r.run.flags.contains(&Flag::Miscalibrated), "{summary}");
    } else if true_offset < Thresholds::default().max_extrinsic_deg - 0.15 {
        assert!(!r.run.flags.contains(&Flag::Miscalibrated), "{summary}");
    }

    // The tables hold what the parts hold, and round-trip.
    let context = ReportContext {
        title: "test".into(),
        generated_at: "2026-12-20 00:00:00Z".into(),
        command: "hpano review runs".into(),
        thresholds: Thresholds::default().named(),
    };
    let [runs_table, frames_table, report] = write_outputs(&out, reviews, &context)?;
    let rows = tables::read_runs(&runs_table)?;
    assert_eq!(rows, reviews.iter().map(|r| r.run.clone()).collect::<Vec<_>>());
    let frames = tables::read_frames(&frames_table)?;
    assert_eq!(frames, reviews.iter().flat_map(|r| r.frames.clone()).collect::<Vec<_>>());
    let html = std::fs::read_to_string(&report)?;
    assert!(html.contains(&format!("--frame {}", flagged_frames(d, Flag::DroppedFrames)[0])));

    // Resumed: every part is reused; a changed run is reviewed again; --fresh reviews all.
    let again = review_all(&batch, &|_| {}, &AtomicBool::new(false))?;
    assert_eq!((again.reviewed, again.reused), (0, 6));
    assert_eq!(strip_timing(&again.reviews), strip_timing(reviews));
    std::fs::write(&not_mcap, b"longer notes, still not a recording\n")?;
    let changed = review_all(&batch, &|_| {}, &AtomicBool::new(false))?;
    assert_eq!((changed.reviewed, changed.reused), (1, 5));
    // The inputs are never modified.
    assert_eq!(std::fs::read(&clean)?, whole);
    Ok(())
}

fn strip_timing(reviews: &[RunReview]) -> Vec<Cow<'_, RunReview>> {
    reviews
        .iter()
        .map(|r| {
            let mut r = r.clone();
            r.run.review_seconds = 0.0;
            Cow::Owned(r)
        })
        .collect()
}

/// With `--weights`, the review runs the model on every frame with ground truth (on the depth of the
/// accumulation window it is given) and scores it as the viewer compares maps; `hpano eval`'s own scoring of
/// the same frames with the same window agrees within a point.
#[test]
fn review_runs_the_model_given_weights() -> Result<()> {
    use humanoidpano::model::weights::Weights;
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("walk.mcap");
    let world = World::new(SynthConfig { seed: 3, duration_s: 0.6, ..Default::default() })?;
    record(&world, &path, &RecordOptions { pano_width: 512, ..Default::default() }, &mut |_| {})?;
    let weights = Weights::load(&hpano_tests::repo_root().join("sample_logs/tiny.safetensors"))?;
    let model = weights.model()?;
    // The depth of both: each frame's scan and those of the last 0.3 s (`--accumulate 0.3`).
    let depth = pipeline::model_io::DepthOptions::new(0.3)?;
    let run = review::measure::ModelRun {
        model: &model,
        cfg: &weights.config,
        adjustment: None,
        depth,
        id: "tiny".into(),
    };
    let options = ReviewOptions { refine: false, calib_frames: 2, ..ReviewOptions::default() };
    let review = review::measure::review_run(&path, &options, Some(&run), &mut |_| {}, &|| false)
        .context("not cancelled")?;
    assert_eq!(review.run.model.as_deref(), Some("weights"));
    let scored = review.frames.iter().filter(|f| f.accuracy.is_some()).count();
    assert_eq!(scored, review.frames.len(), "every frame has ground truth");
    let accuracy = review.run.accuracy.context("a run accuracy")?;
    let evaluation = pipeline::eval::evaluate(
        std::slice::from_ref(&path),
        &weights.config,
        Some(&model),
        &pipeline::eval::EvalOptions { frame_stride: 1, depth, ..Default::default() },
        &mut |_| {},
    )?;
    assert!(
        (accuracy - evaluation.camera_visible.acc).abs() < 0.01,
        "review {accuracy} vs eval {}",
        evaluation.camera_visible.acc
    );
    // Without weights the same file has no predictions to score.
    let plain = review::measure::review_run(&path, &options, None, &mut |_| {}, &|| false)
        .context("not cancelled")?;
    assert!(plain.run.model.is_none() && plain.run.accuracy.is_none());
    Ok(())
}

/// A scan stamped later than its panorama beyond `--max-offset-ms`: the livox_insta360 fixture's scans come
/// 12.5 ms after their panoramas (written by `tests/common.rs` with its own writer).
#[test]
fn a_camera_lidar_offset_is_flagged_at_every_frame() -> Result<()> {
    let path = hpano_tests::fixture("livox_insta360.mcap");
    let mut options = ReviewOptions { refine: false, calib_frames: 3, ..ReviewOptions::default() };
    let review = review::measure::review_run(&path, &options, None, &mut |_| {}, &|| false).context("ran")?;
    let delay_ms = hpano_tests::livox_insta360::LIDAR_DELAY_NS as f64 * 1e-6;
    assert!(!review.run.flags.contains(&Flag::ClockOffset), "12.5 ms is within the default 20 ms");
    assert!(review.frames.iter().all(|f| f.offset_ms.is_some_and(|o| (o - delay_ms).abs() < 1e-9)));
    options.thresholds.max_offset_ms = 10.0;
    let review = review::measure::review_run(&path, &options, None, &mut |_| {}, &|| false).context("ran")?;
    assert!(review.run.flags.contains(&Flag::ClockOffset), "{:?}", review.run.flags);
    assert_eq!(flagged_frames(&review, Flag::ClockOffset), [0, 1, 2]);
    assert_eq!(review.run.offset_ms_median, Some(delay_ms));
    Ok(())
}
