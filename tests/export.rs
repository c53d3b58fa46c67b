//! `rerun_export`: a small recording with every layer is exported and read back with Rerun's own decoder
//! (entity paths, frame count, a BEV cell's class, a point's position, a transform, the scores); time range
//! selection, cancel and the committed Livox + Insta360 fixture.

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufReader;
use std::ops::ControlFlow;
use std::path::Path;

use anyhow::Context as _;
use glam::{DQuat, DVec3};
use hpano_tests::fixture;
use humanoidpano::Equirect;
use recording::{
    file::Recording,
    msgs::{
        BevMap, CompressedImage, Header, LivoxCustomMsg, LivoxPoint, SdaQuery, SdaTrace, TfMessage,
        TransformStamped,
    },
    writer::RecordingWriter,
};
use rerun_export::rerun::{
    self, Component, TimelineName,
    components::{
        AnnotationContext, Blob, ImageBuffer, ImageFormat, Position2D, Position3D, Scalar, Translation3D,
    },
    log::{Chunk, LogMsg},
};
use rerun_export::{Error, ExportOptions, entities as path};

const START_NS: u64 = 1_700_000_000_000_000_000;
const PERIOD_NS: u64 = 100_000_000;
const FRAMES: u64 = 4;
const PANO_W: u32 = 64;
const PANO_H: u32 = 32;
const ROWS: u32 = 4;
const COLS: u32 = 6;
/// `base_link_from_pano` and `base_link_from_livox_frame` translations (no rotation).
const PANO_XYZ: [f64; 3] = [0.0, 0.0, 1.4];
const LIDAR_XYZ: [f64; 3] = [0.1, 0.0, 1.2];

fn gt_label(cell: usize) -> u8 {
    (cell % 21) as u8
}

/// A PNG panorama whose pixels depend on the frame, so each frame's bytes differ.
fn pano_png(frame: u64) -> anyhow::Result<Vec<u8>> {
    let image = image::RgbImage::from_fn(PANO_W, PANO_H, |x, y| {
        image::Rgb([x as u8 * 4, y as u8 * 8, frame as u8 * 60])
    });
    let mut bytes = std::io::Cursor::new(Vec::new());
    image.write_to(&mut bytes, image::ImageFormat::Png)?;
    Ok(bytes.into_inner())
}

/// LiDAR points of frame `frame` in `livox_frame`: straight ahead, to the left, and one that moves.
fn lidar_points(frame: u64) -> Vec<[f32; 3]> {
    vec![[3.0, 0.0, 0.2], [0.0, 2.0, 0.0], [1.0 + frame as f32, -1.0, 0.5]]
}

/// Writes 4 frames at 10 Hz: PNG panorama, Livox scan, BEV ground truth and prediction (cell 5 wrong,
/// cell 0 unobserved) and an SDA trace with one query of 2 heads x 1 point.
pub(crate) fn write_recording(path: &Path) -> anyhow::Result<Vec<Vec<u8>>> {
    let mut writer = RecordingWriter::create(path)?;
    let static_tf = TfMessage {
        transforms: vec![
            TransformStamped::new(
                START_NS,
                "base_link",
                "pano",
                DVec3::from_array(PANO_XYZ),
                DQuat::IDENTITY,
            ),
            TransformStamped::new(
                START_NS,
                "base_link",
                "livox_frame",
                DVec3::from_array(LIDAR_XYZ),
                DQuat::IDENTITY,
            ),
        ],
    };
    writer.write("/tf_static", &static_tf, START_NS)?;
    let cells = (ROWS * COLS) as usize;
    let mut pngs = Vec::new();
    for frame in 0..FRAMES {
        let stamp_ns = START_NS + frame * PERIOD_NS;
        let png = pano_png(frame)?;
        let header = |frame_id: &str| Header { stamp_ns, frame_id: frame_id.into() };
        writer.write(
            "/pano/image/compressed",
            &CompressedImage { header: header("pano"), format: "png".into(), data: &png },
            stamp_ns,
        )?;
        pngs.push(png);
        let points: Vec<LivoxPoint> = lidar_points(frame)
            .iter()
            .map(|&[x, y, z]| LivoxPoint { offset_time: 0, x, y, z, reflectivity: 10, tag: 0, line: 0 })
            .collect();
        let scan = LivoxCustomMsg {
            header: header("livox_frame"),
            timebase: stamp_ns,
            point_num: points.len() as u32,
            points,
            ..Default::default()
        };
        writer.write("/livox/lidar", &scan, stamp_ns + 5_000_000)?;
        let labels: Vec<u8> = (0..cells).map(gt_label).collect();
        let mut observed = vec![1u8; cells];
        observed[0] = 0;
        let gt = BevMap {
            header: header(""),
            map_frame_id: "bev".into(),
            rows: ROWS,
            cols: COLS,
            resolution_m: 0.5,
            labels: labels.clone(),
            observed,
            ..Default::default()
        };
        writer.write("/humanoidpano/bev/gt", &gt, stamp_ns)?;
        let mut pred_labels = labels;
        pred_labels[5] = 1;
        let pred = BevMap { labels: pred_labels, observed: vec![], ..gt };
        writer.write("/humanoidpano/bev/pred", &pred, stamp_ns)?;
        let trace = SdaTrace {
            header: header("bev"),
            model: "test".into(),
            num_layers: 1,
            num_heads: 2,
            num_points: 1,
            feature_width: 16,
            feature_height: 8,
            queries: vec![SdaQuery {
                row: 1,
                col: 2,
                ref_u_px: 8.0,
                ref_v_px: 4.0,
                sample_u_px: vec![8.0, 4.0],
                sample_v_px: vec![4.0, 2.0],
                weights: vec![1.0, 0.25],
                ..Default::default()
            }],
        };
        writer.write("/humanoidpano/sda", &trace, stamp_ns)?;
    }
    writer.finish()?;
    Ok(pngs)
}

/// Every chunk of an `.rrd`, decoded by Rerun's own decoder.
pub(crate) fn read_chunks(path: &Path) -> anyhow::Result<Vec<Chunk>> {
    let file = std::fs::File::open(path).with_context(|| path.display().to_string())?;
    let decoder = rerun_export::re_log_encoding::DecoderApp::decode_eager(BufReader::new(file))?;
    let mut chunks = Vec::new();
    for msg in decoder {
        if let LogMsg::ArrowMsg(_, arrow) = msg? {
            chunks.push(Chunk::from_arrow_msg(&arrow)?);
        }
    }
    Ok(chunks)
}

/// The rows of `entity` that carry `component`: (frame number, or None when static; the values).
pub(crate) fn rows<C: Component + Clone>(
    chunks: &[Chunk],
    entity: &str,
    component: rerun::ComponentIdentifier,
) -> Vec<(Option<i64>, Vec<C>)> {
    let mut out = Vec::new();
    for chunk in chunks.iter().filter(|c| c.entity_path().to_string() == entity) {
        let frames =
            chunk.iter_component_indices(TimelineName::from_static_str(path::TIMELINE_FRAME), component);
        for ((time, _), values) in frames.zip(chunk.iter_component::<C>(component)) {
            let frame = (!chunk.is_static()).then(|| time.as_i64());
            out.push((frame, values.to_vec()));
        }
    }
    out.sort_by_key(|(frame, _)| *frame);
    out
}

pub(crate) fn export_all(
    input: &Path,
    out: &Path,
    options: &ExportOptions,
) -> rerun_export::Result<rerun_export::ExportSummary> {
    let recording = Recording::open(input)?;
    rerun_export::export(&recording, options, out, &mut |_, _| ControlFlow::Continue(()))
}

#[test]
fn export_reads_back_with_rerun_decoder() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let input = dir.path().join("walk.mcap");
    let pngs = write_recording(&input)?;
    let out = dir.path().join("walk.rrd");
    let summary = export_all(&input, &out, &ExportOptions::default())?;
    assert_eq!(summary.frames, FRAMES as usize);
    assert_eq!((summary.first_frame, summary.last_frame), (Some(0), Some(3)));
    assert_eq!(summary.world_frame, "base_link");
    assert_eq!((summary.lidar_scans, summary.lidar_points), (4, 12));
    assert_eq!((summary.bev_gt, summary.bev_pred, summary.sda_traces, summary.scored_frames), (4, 4, 4, 4));
    assert!(summary.warnings.is_empty(), "{:?}", summary.warnings);
    // 23 observed cells, one of them wrong.
    assert!((summary.acc.unwrap() - 22.0 / 23.0).abs() < 1e-12);
    assert_eq!(summary.bytes, std::fs::metadata(&out)?.len());

    let chunks = read_chunks(&out)?;
    let entities: BTreeSet<String> = chunks.iter().map(|c| c.entity_path().to_string()).collect();
    for entity in [
        path::WORLD,
        path::WORLD_PANO,
        path::WORLD_LIDAR,
        path::WORLD_LIDAR_POINTS,
        path::WORLD_SDA_SAMPLES,
        path::WORLD_SDA_REFERENCE,
        path::PANO,
        path::PANO_LIDAR,
        path::PANO_SDA_SAMPLES,
        path::PANO_SDA_REFERENCE,
        path::BEV,
        path::BEV_GT,
        path::BEV_PRED,
        path::BEV_ERROR,
        path::BEV_ERROR_MAP,
        path::METRICS_ACC,
        path::METRICS_MIOU,
        path::METRICS_RUNNING_ACC,
        path::METRICS_RUNNING_MIOU,
    ] {
        assert!(entities.contains(entity), "{entity} missing from {entities:?}");
    }

    // The panorama: one encoded image per frame, the recorded PNG bytes untouched, on both timelines.
    let blob = rerun::EncodedImage::descriptor_blob().component;
    let images = rows::<Blob>(&chunks, path::PANO, blob);
    assert_eq!(images.iter().map(|(f, _)| f.unwrap()).collect::<Vec<_>>(), vec![0, 1, 2, 3]);
    for (frame, values) in &images {
        assert_eq!(values.len(), 1);
        assert_eq!(&values[0].0.0[..], &pngs[frame.unwrap() as usize][..]);
    }
    let mut log_times: Vec<i64> = chunks
        .iter()
        .filter(|c| c.entity_path().to_string() == path::PANO)
        .flat_map(|c| {
            c.iter_component_indices(TimelineName::from_static_str(path::TIMELINE_LOG_TIME), blob)
                .map(|(t, _)| t.as_i64())
                .collect::<Vec<_>>()
        })
        .collect();
    log_times.sort();
    let expected: Vec<i64> = (0..FRAMES).map(|f| (START_NS + f * PERIOD_NS) as i64).collect();
    assert_eq!(log_times, expected);

    // BEV: a cell's class, the size, and the error map.
    let buffer = rerun::SegmentationImage::descriptor_buffer().component;
    let format = rerun::SegmentationImage::descriptor_format().component;
    let gt = rows::<ImageBuffer>(&chunks, path::BEV_GT, buffer);
    assert_eq!(gt.len(), FRAMES as usize);
    let cell = (2 * COLS + 3) as usize;
    assert_eq!(gt[1].1[0].0.0[cell], gt_label(cell));
    let gt_format = rows::<ImageFormat>(&chunks, path::BEV_GT, format);
    assert_eq!((gt_format[0].1[0].0.width, gt_format[0].1[0].0.height), (COLS, ROWS));
    let pred = rows::<ImageBuffer>(&chunks, path::BEV_PRED, buffer);
    assert_eq!(pred[0].1[0].0.0[5], 1);
    let error = rows::<ImageBuffer>(&chunks, path::BEV_ERROR_MAP, buffer);
    let error = &error[0].1[0].0.0[..];
    assert_eq!((error[0], error[1], error[5]), (0, 1, 2), "unobserved, correct, wrong");

    // Annotation contexts: the 21 classes, and the error map's three states.
    let context = rerun::AnnotationContext::descriptor_context().component;
    let classes = rows::<AnnotationContext>(&chunks, path::BEV, context);
    assert_eq!(classes.len(), 1);
    assert_eq!(classes[0].0, None, "static");
    assert_eq!(classes[0].1[0].0.len(), 21);
    assert_eq!(rows::<AnnotationContext>(&chunks, path::BEV_ERROR, context)[0].1[0].0.len(), 3);

    // LiDAR: the points in their own frame, and the extrinsic pano_from_lidar that places them.
    let positions = rerun::Points3D::descriptor_positions().component;
    let points = rows::<Position3D>(&chunks, path::WORLD_LIDAR_POINTS, positions);
    assert_eq!(points.len(), FRAMES as usize);
    for (frame, values) in &points {
        let got: Vec<[f32; 3]> = values.iter().map(|p| [p.x(), p.y(), p.z()]).collect();
        assert_eq!(got, lidar_points(frame.unwrap() as u64));
    }
    let translation = rerun::Transform3D::descriptor_translation().component;
    let extrinsic = rows::<Translation3D>(&chunks, path::WORLD_LIDAR, translation);
    let t = extrinsic[0].1[0].0;
    let expected_t = [LIDAR_XYZ[0] - PANO_XYZ[0], LIDAR_XYZ[1] - PANO_XYZ[1], LIDAR_XYZ[2] - PANO_XYZ[2]];
    for k in 0..3 {
        assert!((t.0[k] as f64 - expected_t[k]).abs() < 1e-6, "{t:?} vs {expected_t:?}");
    }
    let world_pano = rows::<Translation3D>(&chunks, path::WORLD_PANO, translation);
    assert!((world_pano[0].1[0].0.0[2] as f64 - PANO_XYZ[2]).abs() < 1e-6);

    // The point straight ahead of the LiDAR on the panorama: 0.1 m ahead of and 0.2 m below the camera.
    let on_pano =
        rows::<Position2D>(&chunks, path::PANO_LIDAR, rerun::Points2D::descriptor_positions().component);
    let (u, v) = Equirect::new(PANO_W, PANO_H).direction_to_pixel(DVec3::new(3.1, 0.0, 0.0));
    let ahead = on_pano[0].1[0];
    assert!(
        (ahead.x() as f64 - u).abs() < 1e-2 && (ahead.y() as f64 - v).abs() < 1e-2,
        "{ahead:?} vs {u},{v}"
    );

    // SDA: the heavier sample sits at the feature map's centre = the panorama's centre.
    let samples = rows::<Position2D>(
        &chunks,
        path::PANO_SDA_SAMPLES,
        rerun::Points2D::descriptor_positions().component,
    );
    assert_eq!(
        samples[0].1.iter().map(|p| [p.x(), p.y()]).collect::<Vec<_>>(),
        vec![[32.0, 16.0], [16.0, 8.0]]
    );
    let on_sphere = rows::<Position3D>(&chunks, path::WORLD_SDA_SAMPLES, positions);
    let ahead = on_sphere[0].1[0];
    assert!((ahead.x() - 1.0).abs() < 1e-6 && ahead.y().abs() < 1e-6 && ahead.z().abs() < 1e-6);

    // Scores per frame.
    let scalars = rerun::Scalars::descriptor_scalars().component;
    let acc = rows::<Scalar>(&chunks, path::METRICS_ACC, scalars);
    assert_eq!(acc.len(), FRAMES as usize);
    assert!((acc[0].1[0].0.0 - 22.0 / 23.0).abs() < 1e-12);
    Ok(())
}

#[test]
fn time_range_and_every_select_frames_and_bad_ranges_are_errors() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let input = dir.path().join("walk.mcap");
    write_recording(&input)?;
    let out = dir.path().join("part.rrd");
    let options = ExportOptions { from_secs: Some(0.15), to_secs: Some(0.25), ..ExportOptions::default() };
    let summary = export_all(&input, &out, &options)?;
    assert_eq!((summary.frames, summary.first_frame), (1, Some(2)));
    let chunks = read_chunks(&out)?;
    let frames: Vec<i64> =
        rows::<Blob>(&chunks, path::PANO, rerun::EncodedImage::descriptor_blob().component)
            .into_iter()
            .filter_map(|(f, _)| f)
            .collect();
    assert_eq!(frames, vec![2]);

    let every = export_all(&input, &out, &ExportOptions { every: 2, ..ExportOptions::default() })?;
    assert_eq!((every.frames, every.first_frame, every.last_frame), (2, Some(0), Some(2)));

    for (from, to) in [
        (Some(5.0), None),
        (Some(0.2), Some(0.1)),
        (Some(-1.0), None),
        (None, Some(f64::NAN)),
        (Some(0.11), Some(0.12)),
    ] {
        let bad = dir.path().join("bad.rrd");
        let err = export_all(
            &input,
            &bad,
            &ExportOptions { from_secs: from, to_secs: to, ..ExportOptions::default() },
        )
        .expect_err("a bad range exports nothing");
        assert!(matches!(err, Error::BadRange { .. }), "{from:?}..{to:?}: {err}");
        assert!(!bad.exists());
    }
    let err = export_all(&input, &input, &ExportOptions::default()).expect_err("writing over the input");
    assert!(matches!(err, Error::InvalidOption { .. }), "{err}");
    Ok(())
}

#[test]
fn cancel_leaves_no_file_behind() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let input = dir.path().join("walk.mcap");
    write_recording(&input)?;
    let out = dir.path().join("cancelled.rrd");
    let recording = Recording::open(&input)?;
    let mut calls = Vec::new();
    let err = rerun_export::export(&recording, &ExportOptions::default(), &out, &mut |done, total| {
        calls.push((done, total));
        if done == 2 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    })
    .expect_err("cancelled");
    assert!(matches!(err, Error::Cancelled));
    assert_eq!(calls, vec![(0, 4), (1, 4), (2, 4)]);
    let left: Vec<String> = std::fs::read_dir(dir.path())?
        .map(|e| e.map(|e| e.file_name().to_string_lossy().into_owned()))
        .collect::<Result<_, _>>()?;
    assert_eq!(left, vec!["walk.mcap".to_owned()]);
    Ok(())
}

#[test]
fn livox_insta360_fixture_exports_every_frame_with_its_points() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let out = dir.path().join("fixture.rrd");
    let summary = export_all(&fixture("livox_insta360.mcap"), &out, &ExportOptions::default())?;
    use hpano_tests::livox_insta360::{FRAMES as N, POINTS};
    assert_eq!(summary.frames, N as usize);
    assert_eq!(summary.world_frame, "base_link");
    assert_eq!((summary.lidar_scans, summary.lidar_points), (N as usize, N * POINTS as u64));
    assert_eq!((summary.bev_gt, summary.sda_traces), (0, 0));
    let chunks = read_chunks(&out)?;
    let mut per_entity: BTreeMap<String, usize> = BTreeMap::new();
    for chunk in &chunks {
        *per_entity.entry(chunk.entity_path().to_string()).or_default() += chunk.num_rows();
    }
    assert_eq!(per_entity.get(path::PANO), Some(&(N as usize)), "{per_entity:?}");
    assert!(!per_entity.contains_key(path::BEV_GT));
    let points = rows::<Position3D>(
        &chunks,
        path::WORLD_LIDAR_POINTS,
        rerun::Points3D::descriptor_positions().component,
    );
    let (x, y, z, ..) = hpano_tests::livox_insta360::point(1, 7);
    let p = points[1].1[7];
    assert_eq!([p.x(), p.y(), p.z()], [x, y, z]);
    Ok(())
}
