//! The synthetic world and `hpano synth` recordings: determinism, miscalibration, sensor physics, BEV
//! truth and panorama/LiDAR consistency, checked on short recordings made by the committed code.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{Context as _, Result, ensure};
use glam::DVec3;
use humanoidpano::Isometry3;
use humanoidpano::bev::BevGrid;
use recording::msgs::decode::{Decoded, decode_message};
use recording::msgs::types::{BevMap, PointCloud2, TfMessage};
use synthetic::recorder::{self as rec, RecordOptions};
use synthetic::truth::{TRUTH_METADATA, isometry_from_json};
use synthetic::world::raycast::Ray;
use synthetic::{BevSpec, SynthConfig, World};

const SEED: u64 = 11;

fn world(seed: u64, seconds: f64, drift_deg: f64) -> World {
    let config = SynthConfig {
        seed,
        duration_s: seconds,
        drift_deg,
        bev: BevSpec { grid: BevGrid { rows: 80, cols: 80, resolution_m: 0.05 }, ..BevSpec::default() },
        ..SynthConfig::default()
    };
    World::new(config).unwrap()
}

fn options(miscalibration: Option<Isometry3>) -> RecordOptions {
    RecordOptions { pano_width: 256, miscalibration, ..RecordOptions::default() }
}

struct Fixture {
    _dir: tempfile::TempDir,
    world: World,
    clean: PathBuf,
    miscalibrated: PathBuf,
    error: Isometry3,
}

/// One clean and one miscalibrated 1 s recording of the same world, made once per test binary.
fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let world = world(SEED, 1.0, 0.0);
        let error = Isometry3::from_yaw_pitch_roll(
            3f64.to_radians(),
            -2f64.to_radians(),
            1f64.to_radians(),
            DVec3::new(0.03, 0.0, -0.02),
        );
        let clean = rec::record(&world, &dir.path().join("clean.mcap"), &options(None), &mut |_| {}).unwrap();
        let miscalibrated =
            rec::record(&world, &dir.path().join("mis.mcap"), &options(Some(error)), &mut |_| {}).unwrap();
        Fixture { _dir: dir, world, clean, miscalibrated, error }
    })
}

/// Every message of a recording: (topic, log time, decoded-with-owned-bytes).
struct Message {
    topic: String,
    log_time_ns: u64,
    schema: String,
    data: Vec<u8>,
}

fn messages(path: &Path) -> Result<(Vec<Message>, BTreeMap<String, BTreeMap<String, String>>)> {
    let bytes = std::fs::read(path)?;
    let mut out = Vec::new();
    for message in mcap::MessageStream::new(&bytes)? {
        let message = message?;
        let schema = message.channel.schema.as_ref().context("schema")?;
        out.push(Message {
            topic: message.channel.topic.clone(),
            log_time_ns: message.log_time,
            schema: schema.name.clone(),
            data: message.data.into_owned(),
        });
    }
    let summary = mcap::Summary::read(&bytes)?.context("summary")?;
    let mut metadata = BTreeMap::new();
    for index in &summary.metadata_indexes {
        let record = mcap::read::metadata(&bytes, index)?;
        metadata.insert(record.name.clone(), record.metadata.clone());
    }
    Ok((out, metadata))
}

fn decode(m: &Message) -> Result<Decoded<'_>> {
    Ok(decode_message(&m.schema, "ros2msg", &[], "cdr", &m.data)?)
}

fn on<'a>(all: &'a [Message], topic: &str) -> Vec<&'a Message> {
    all.iter().filter(|m| m.topic == topic).collect()
}

fn tf_static(all: &[Message]) -> Result<(Isometry3, Isometry3)> {
    let m = on(all, rec::TF_STATIC_TOPIC);
    ensure!(m.len() == 1, "one /tf_static message, got {}", m.len());
    let Decoded::Tf(TfMessage { transforms }) = decode(m[0])? else { anyhow::bail!("not a TFMessage") };
    let find = |child: &str| {
        transforms
            .iter()
            .find(|t| t.header.frame_id == "base_link" && t.child_frame_id == child)
            .map(|t| t.parent_from_child)
            .context(child.to_owned())
    };
    Ok((find("pano")?, find("livox_frame")?))
}

fn clouds(all: &[Message]) -> Result<Vec<humanoidpano::LidarScan>> {
    on(all, rec::LIDAR_TOPIC)
        .into_iter()
        .map(|m| match decode(m)? {
            Decoded::PointCloud2(cloud) => {
                let cloud: PointCloud2<'_> = cloud;
                ensure!(cloud.point_step == 26 && cloud.height == 1);
                Ok(recording::pointcloud::scan_from_cloud(&cloud)?)
            }
            _ => anyhow::bail!("not a PointCloud2"),
        })
        .collect()
}

fn angle_deg(a: &Isometry3, b: &Isometry3) -> f64 {
    a.distance_to(b).0.to_degrees()
}

#[test]
fn same_seed_gives_byte_identical_recordings() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let w = world(5, 0.3, 0.0);
    let a = std::fs::read(rec::record(&w, &dir.path().join("a.mcap"), &options(None), &mut |_| {})?)?;
    let w2 = world(5, 0.3, 0.0);
    let b = std::fs::read(rec::record(&w2, &dir.path().join("b.mcap"), &options(None), &mut |_| {})?)?;
    ensure!(a == b, "two runs with seed 5 differ");
    let other = world(6, 0.3, 0.0);
    let c = std::fs::read(rec::record(&other, &dir.path().join("c.mcap"), &options(None), &mut |_| {})?)?;
    ensure!(a != c, "seeds 5 and 6 give the same file");
    Ok(())
}

#[test]
fn every_topic_decodes_at_its_rate() -> Result<()> {
    let f = fixture();
    let (all, metadata) = messages(&f.clean)?;
    for m in &all {
        let decoded = decode(m).with_context(|| m.topic.clone())?;
        ensure!(!matches!(decoded, Decoded::Generic(_)), "{} decodes only generically", m.topic);
    }
    ensure!(on(&all, rec::PANO_TOPIC).len() == 10 && on(&all, rec::LIDAR_TOPIC).len() == 10);
    ensure!(on(&all, rec::BEV_GT_TOPIC).len() == 10);
    // /tf at 100 Hz through the end of the last LiDAR frame.
    ensure!(on(&all, rec::TF_TOPIC).len() == 101, "{} /tf messages", on(&all, rec::TF_TOPIC).len());
    ensure!(on(&all, rec::TRUTH_TF_TOPIC).is_empty(), "no drift truth without --drift-deg");
    ensure!(all.windows(2).all(|w| w[0].log_time_ns <= w[1].log_time_ns), "log times ascend");
    ensure!(all[0].log_time_ns == synthetic::EPOCH_NS);
    let truth = &metadata[TRUTH_METADATA];
    ensure!(truth["miscalibrated"] == "false");
    ensure!(metadata.contains_key(rec::SYNTH_METADATA));
    Ok(())
}

#[test]
fn miscalibration_changes_only_the_recorded_extrinsic() -> Result<()> {
    let f = fixture();
    let (clean, clean_meta) = messages(&f.clean)?;
    let (mis, mis_meta) = messages(&f.miscalibrated)?;
    ensure!(clean.len() == mis.len());
    for (a, b) in clean.iter().zip(&mis) {
        ensure!(a.topic == b.topic && a.log_time_ns == b.log_time_ns);
        if a.topic != rec::TF_STATIC_TOPIC {
            ensure!(a.data == b.data, "{} differs", a.topic);
        }
    }
    let true_pano_from_lidar = isometry_from_json(&clean_meta[TRUTH_METADATA]["pano_from_lidar"])?;
    ensure!(clean_meta[TRUTH_METADATA]["pano_from_lidar"] == mis_meta[TRUTH_METADATA]["pano_from_lidar"]);
    ensure!(mis_meta[TRUTH_METADATA]["miscalibrated"] == "true");
    // Clean: /tf_static gives the truth. Miscalibrated: the error times the truth; the camera mount is unchanged.
    let (base_from_pano, base_from_lidar) = tf_static(&clean)?;
    let recorded = base_from_pano.inverse() * base_from_lidar;
    ensure!(angle_deg(&recorded, &true_pano_from_lidar) < 1e-6);
    ensure!(angle_deg(&true_pano_from_lidar, &f.world.pano_from_lidar(f.world.frame_stamp_ns(0))) < 1e-6);
    let (mis_base_from_pano, mis_base_from_lidar) = tf_static(&mis)?;
    ensure!(angle_deg(&mis_base_from_pano, &base_from_pano) < 1e-9);
    let mis_recorded = mis_base_from_pano.inverse() * mis_base_from_lidar;
    let expected = f.error * true_pano_from_lidar;
    let (angle, distance) = mis_recorded.distance_to(&expected);
    ensure!(angle < 1e-9 && distance < 1e-9, "recorded {mis_recorded:?} expected {expected:?}");
    ensure!(angle_deg(&mis_recorded, &true_pano_from_lidar) > 3.0);
    Ok(())
}

/// Ranges from the true sensor pose at each point's own timestamp.
#[test]
fn lidar_points_lie_on_scene_surfaces_within_the_noise() -> Result<()> {
    let f = fixture();
    let (all, _) = messages(&f.clean)?;
    let scans = clouds(&all)?;
    let boxes: Vec<_> = f.world.scene.boxes.iter().map(|b| b.aabb).collect();
    for (k, scan) in scans.iter().enumerate().take(3) {
        ensure!(scan.stamp_ns == f.world.frame_stamp_ns(k));
        let n = scan.points.len();
        ensure!((19_000..=20_000).contains(&n), "scan {k}: {n} points");
        let (mut residuals, mut on_surface, mut on_surface_unskewed) = (Vec::new(), Vec::new(), Vec::new());
        let scan_pose = f.world.odom_from_lidar(scan.stamp_ns);
        for p in &scan.points {
            ensure!((0..100_000_000).contains(&p.time_offset_ns), "time offset {}", p.time_offset_ns);
            let d = p.position;
            let elevation = d.z.atan2(d.truncate().length()).to_degrees();
            // Points are reported in whole mm, which moves their direction by up to 0.87 mm / range.
            let slack = (0.00087 / d.length()).to_degrees() + 1e-3;
            ensure!((-7.0 - slack..=52.0 + slack).contains(&elevation), "elevation {elevation}");
            let t = scan.stamp_ns + p.time_offset_ns as u64;
            let pose = f.world.odom_from_lidar(t);
            let world_point = pose.transform_point(d.as_dvec3()).as_vec3();
            on_surface
                .push(boxes.iter().map(|b| b.distance_to_surface(world_point)).fold(f32::INFINITY, f32::min));
            let unskewed = scan_pose.transform_point(d.as_dvec3()).as_vec3();
            on_surface_unskewed
                .push(boxes.iter().map(|b| b.distance_to_surface(unskewed)).fold(f32::INFINITY, f32::min));
            let ray = Ray::new(pose.translation.as_vec3(), pose.transform_vector(d.as_dvec3()).as_vec3());
            let hit = f.world.scene.cast(&ray, 1e-4, 50.0).context("point without a surface")?;
            residuals.push((d.length() - hit.hit.distance_m) as f64);
        }
        // Robust statistics: the ray through a point's (whole-mm) position may graze a surface other than
        // the one the laser hit, which gives a few large residuals.
        residuals.sort_by(f64::total_cmp);
        let median = residuals[n / 2];
        let mut deviations: Vec<f64> = residuals.iter().map(|r| (r - median).abs()).collect();
        deviations.sort_by(f64::total_cmp);
        let sigma = 1.4826 * deviations[n / 2];
        ensure!(
            median.abs() < 0.002 && (0.017..0.023).contains(&sigma),
            "range error median {median} sigma {sigma}"
        );
        let within = |v: &[f32], limit: f32| v.iter().filter(|&&d| d < limit).count() as f64 / n as f64;
        ensure!(
            within(&on_surface, 0.08) > 0.999,
            "{} within 4 sigma of a surface",
            within(&on_surface, 0.08)
        );
        // Ignoring the per-point times (motion distortion) puts points visibly off the surfaces.
        let (good, skewed) = (within(&on_surface, 0.04), within(&on_surface_unskewed, 0.04));
        if k > 0 {
            ensure!(skewed < good - 0.05, "motion distortion invisible: {skewed} vs {good}");
        }
    }
    Ok(())
}

/// Every observed cell's reference point P (centre x, y at the cell's height, Eq. 2) seen from the camera:
/// the camera ray towards P hits a surface of the cell's class, and hits it at P (the box it enters holds
/// P); P is the top of the scene at the cell centre (nothing just above it, up to the clip).
#[test]
fn bev_labels_are_the_surface_hit_at_each_reference_point() -> Result<()> {
    let f = fixture();
    let (all, _) = messages(&f.clean)?;
    let maps: Vec<BevMap> = on(&all, rec::BEV_GT_TOPIC)
        .into_iter()
        .map(|m| match decode(m) {
            Ok(Decoded::BevMap(map)) => Ok(map),
            _ => anyhow::bail!("not a BevMap"),
        })
        .collect::<Result<_>>()?;
    ensure!(maps.len() == 10);
    let z_clip_m = f.world.config.bev.z_clip_m;
    let boxes: Vec<_> = f.world.scene.boxes.iter().map(|b| b.aabb).collect();
    let (mut observed, mut mismatched, mut classes) = (0usize, Vec::new(), std::collections::BTreeSet::new());
    for (k, map) in maps.iter().enumerate() {
        ensure!(map.rows == 80 && map.cols == 80 && (map.resolution_m - 0.05).abs() < 1e-6);
        let grid = BevGrid::new(map.rows, map.cols, map.resolution_m)?;
        let odom_from_pano = f.world.odom_from_pano(f.world.frame_stamp_ns(k));
        let odom_from_bev = map.parent_from_bev.context("BEV pose")?;
        // `bev`: at the camera centre, gravity-aligned, with the camera's yaw.
        let camera = odom_from_bev.translation;
        ensure!(camera.distance(odom_from_pano.translation) < 1e-9);
        let ((yaw, pitch, roll), (pano_yaw, _, _)) =
            (odom_from_bev.yaw_pitch_roll(), odom_from_pano.yaw_pitch_roll());
        ensure!(pitch.abs() < 1e-9 && roll.abs() < 1e-9 && (yaw - pano_yaw).abs() < 1e-9);
        let mut frame_observed = 0;
        for row in 0..map.rows {
            for col in 0..map.cols {
                let i = map.index(row, col).context("index")?;
                if !map.is_observed(i) {
                    ensure!(map.labels[i] == 0 && map.heights[i].is_nan());
                    continue;
                }
                frame_observed += 1;
                let height_m = map.heights[i];
                ensure!(height_m <= z_clip_m, "cell ({row}, {col}) height {height_m} above the clip");
                let (x, y) = grid.cell_centre_f64(row as f64, col as f64);
                let reference = odom_from_bev.transform_point(DVec3::new(x, y, height_m as f64));
                let towards = reference - camera;
                let ray = Ray::new(camera.as_vec3(), towards.as_vec3());
                let hit = f.world.scene.cast(&ray, 1e-4, 50.0).context("reference ray escapes")?;
                classes.insert(map.labels[i]);
                if hit.material.class_id != map.labels[i] {
                    mismatched.push((k, row, col, map.labels[i], hit.material.class_id));
                }
                let p = reference.as_vec3();
                let entered = boxes[hit.hit.box_index as usize];
                let slack = glam::Vec3::splat(1e-3);
                ensure!(
                    p.cmpge(entered.min - slack).all() && p.cmple(entered.max + slack).all(),
                    "frame {k} cell ({row}, {col}): the ray at P hits {:?} {} m before P",
                    hit.hit.point,
                    towards.length() - hit.hit.distance_m as f64
                );
                if (height_m as f64) < z_clip_m as f64 - 0.01 {
                    let above = p + glam::Vec3::new(0.0, 0.0, 0.01);
                    ensure!(
                        !boxes.iter().any(|b| b.contains(above)),
                        "frame {k} cell ({row}, {col}): P is not the top"
                    );
                }
            }
        }
        ensure!(frame_observed > 1500, "frame {k}: {frame_observed} of 6400 cells observed");
        observed += frame_observed;
    }
    eprintln!("BEV: {observed} observed cells, {} mismatched, classes {classes:?}", mismatched.len());
    ensure!(
        mismatched.is_empty(),
        "{} of {observed} cells: (frame, row, col, label, hit) {:?}",
        mismatched.len(),
        &mismatched[..mismatched.len().min(10)]
    );
    ensure!(classes.len() >= 3 && classes.contains(&2) && classes.contains(&1), "{classes:?}");
    Ok(())
}

/// Share of LiDAR points whose projection (with the recorded extrinsic, motion-compensated by /tf truth)
/// lands on a panorama pixel of the class of the point's surface.
fn projection_agreement(path: &Path, world: &World) -> Result<f64> {
    let (all, _) = messages(path)?;
    let scans = clouds(&all)?;
    let (base_from_pano, base_from_lidar) = tf_static(&all)?;
    let (mut agree, mut total) = (0usize, 0usize);
    for (k, scan) in scans.iter().enumerate().step_by(3) {
        let stamp = world.frame_stamp_ns(k);
        let pano = world.render_panorama(k, 512);
        let pano_from_odom = (world.odom_from_base(stamp) * base_from_pano).inverse();
        for p in &scan.points {
            let t = scan.stamp_ns + p.time_offset_ns as u64;
            let truth_pose = world.odom_from_lidar(t);
            let ray = Ray::new(
                truth_pose.translation.as_vec3(),
                truth_pose.transform_vector(p.position.as_dvec3()).as_vec3(),
            );
            let Some(surface) = world.scene.cast(&ray, 1e-4, 50.0) else { continue };
            let point_in_pano =
                pano_from_odom * world.odom_from_base(t) * base_from_lidar * p.position.as_dvec3();
            let (u, v) = pano.equirect.direction_to_pixel(point_in_pano);
            let Some((col, row)) = pano.equirect.pixel_of(u, v) else { continue };
            total += 1;
            if pano.class_at(col, row) == Some(surface.material.class_id) {
                agree += 1;
            }
        }
    }
    Ok(agree as f64 / total.max(1) as f64)
}

#[test]
fn panorama_shows_the_class_of_projected_lidar_points() -> Result<()> {
    let f = fixture();
    let clean = projection_agreement(&f.clean, &f.world)?;
    let miscalibrated = projection_agreement(&f.miscalibrated, &f.world)?;
    eprintln!("projection agreement: clean {clean:.4}, miscalibrated {miscalibrated:.4}");
    ensure!(clean > 0.95, "clean {clean}");
    ensure!(miscalibrated < clean - 0.02, "miscalibration not visible: {miscalibrated} vs {clean}");
    Ok(())
}

#[test]
fn panorama_is_not_blank() -> Result<()> {
    let f = fixture();
    let (all, _) = messages(&f.clean)?;
    let m = on(&all, rec::PANO_TOPIC)[0];
    let Decoded::CompressedImage(image) = decode(m)? else { anyhow::bail!("not a CompressedImage") };
    ensure!(image.format == "jpeg");
    let rgb = image::load_from_memory(image.data)?.to_rgb8();
    ensure!(rgb.width() == 256 && rgb.height() == 128);
    let lum: Vec<f64> =
        rgb.pixels().map(|p| 0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64).collect();
    let mean = lum.iter().sum::<f64>() / lum.len() as f64;
    let var = lum.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / lum.len() as f64;
    ensure!((40.0..220.0).contains(&mean) && var > 200.0, "mean {mean} variance {var}");
    let pano = f.world.render_panorama(0, 256);
    let mut counts = [0usize; 21];
    for &c in &pano.class_ids {
        counts[c as usize] += 1;
    }
    let visible = counts.iter().filter(|&&n| n * 100 >= pano.class_ids.len()).count();
    ensure!(visible >= 5 && counts[0] == 0, "classes {counts:?}");
    Ok(())
}

#[test]
fn the_walk_looks_like_a_humanoid() -> Result<()> {
    let w = world(SEED, 6.0, 0.0);
    let (mut lo, mut hi, mut tilt) = (f64::MAX, f64::MIN, 0.0f64);
    let step = 10_000_000;
    for k in 0..600u64 {
        let pano = w.odom_from_pano(synthetic::EPOCH_NS + k * step);
        lo = lo.min(pano.translation.z);
        hi = hi.max(pano.translation.z);
        let (_, pitch, roll) = pano.yaw_pitch_roll();
        tilt = tilt.max(pitch.abs().max(roll.abs()).to_degrees());
    }
    ensure!(lo > 1.42 && hi < 1.58 && hi - lo > 0.02, "head height {lo}..{hi}");
    ensure!(tilt > 1.0 && tilt < 8.0, "sway {tilt} deg");
    let a = w.odom_from_base(synthetic::EPOCH_NS).translation;
    let b = w.odom_from_base(synthetic::EPOCH_NS + 5_000_000_000).translation;
    let mut path = 0.0;
    for k in 0..500u64 {
        let p = w.odom_from_base(synthetic::EPOCH_NS + k * step).translation.truncate();
        let q = w.odom_from_base(synthetic::EPOCH_NS + (k + 1) * step).translation.truncate();
        path += p.distance(q);
    }
    ensure!((4.3..6.0).contains(&path), "walked {path} m in 5 s");
    ensure!(a.truncate().distance(b.truncate()) > 1.0);
    Ok(())
}

#[test]
fn drift_is_recorded_per_frame() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let w = world(SEED, 2.0, 2.0);
    let path = rec::record(&w, &dir.path().join("drift.mcap"), &options(None), &mut |_| {})?;
    let (all, metadata) = messages(&path)?;
    let truth: Vec<Isometry3> = on(&all, rec::TRUTH_TF_TOPIC)
        .into_iter()
        .map(|m| match decode(m) {
            Ok(Decoded::Tf(tf)) if tf.transforms.len() == 1 && tf.transforms[0].header.frame_id == "pano" => {
                Ok(tf.transforms[0].parent_from_child)
            }
            _ => anyhow::bail!("bad truth message"),
        })
        .collect::<Result<_>>()?;
    ensure!(truth.len() == 20);
    let (base_from_pano, base_from_lidar) = tf_static(&all)?;
    let first = base_from_pano.inverse() * base_from_lidar;
    ensure!(angle_deg(&truth[0], &first) < 1e-6, "/tf_static holds the first frame's extrinsic");
    let largest = truth.iter().map(|t| angle_deg(t, &first)).fold(0.0, f64::max);
    ensure!(largest > 0.2 && largest < 3.5, "drift {largest} deg");
    ensure!(metadata[TRUTH_METADATA]["drift_topic"] == rec::TRUTH_TF_TOPIC);
    Ok(())
}

#[test]
fn a_realistic_recording_states_every_true_value() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let config = SynthConfig { realism: synthetic::Realism::REALISTIC, ..world(SEED, 1.0, 0.0).config };
    let w = World::new(config)?;
    let path = rec::record(&w, &dir.path().join("real.mcap"), &options(None), &mut |_| {})?;
    let (all, metadata) = messages(&path)?;
    let truth = &metadata[TRUTH_METADATA];
    ensure!(truth["time_offset_ms"] == "35" && truth["rolling_shutter_ms"] == "25");
    ensure!(truth["reflectivity_coupling"] == "0.3" && truth["exposure_drift"] == "true");
    ensure!(truth["seam_parallax_m"] == "0.03" && truth["stitch_radius_m"] == "2");
    let errors: Vec<f64> = serde_json::from_str(&truth["camera_stamp_error_ms"])?;
    let stops: Vec<f64> = serde_json::from_str(&truth["exposure_stops"])?;
    ensure!(errors.len() == 10 && stops.len() == 10);
    ensure!(errors.iter().all(|e| (e - 35.0).abs() < 5.0), "stamp errors {errors:?}");
    ensure!(errors.iter().any(|e| (e - 35.0).abs() > 0.05), "the jitter is there: {errors:?}");
    // The readout is not truth: a camera's data sheet states it, and calibration may read it.
    ensure!(metadata[rec::CAMERA_METADATA][rec::READOUT_MS_KEY] == "25");
    // So are the lens separation and the stitch radius (the stitching software's setting).
    ensure!(metadata[rec::CAMERA_METADATA][rec::LENS_SEPARATION_M_KEY] == "0.03");
    ensure!(metadata[rec::CAMERA_METADATA][rec::STITCH_RADIUS_M_KEY] == "2");
    let opened = recording::file::Recording::open(&path)?;
    ensure!(opened.camera_stitch_m() == Some((0.03, 2.0)));
    // The panoramas keep the frame grid's stamps; the world rebuilt from the metadata is the same world.
    let stamps: Vec<u64> = on(&all, rec::PANO_TOPIC).iter().map(|m| m.log_time_ns).collect();
    ensure!(stamps == (0..10).map(|k| w.frame_stamp_ns(k)).collect::<Vec<_>>());
    let rebuilt = world_of(&opened)?;
    ensure!(rebuilt.config.realism == w.config.realism);
    ensure!(rebuilt.render_panorama(3, 64) == w.render_panorama(3, 64));
    // /tf covers the last row the camera exposed and the last LiDAR firing.
    let last_tf = on(&all, rec::TF_TOPIC).iter().map(|m| m.log_time_ns).max().context("no /tf")?;
    ensure!(last_tf >= w.frame_stamp_ns(9) + w.frame_period_ns());
    Ok(())
}

/// The world a synthetic recording was made from, rebuilt from its `hpano.synth` and `hpano.truth` metadata.
fn world_of(recording: &recording::file::Recording) -> Result<World> {
    let synth = recording.metadata_named(rec::SYNTH_METADATA).context("hpano.synth metadata")?;
    let truth = recording.metadata_named(TRUTH_METADATA).context("hpano.truth metadata")?;
    let get = |key: &str| synth.get(key).with_context(|| format!("hpano.synth {key}"));
    let config = SynthConfig {
        seed: get("seed")?.parse()?,
        duration_s: get("seconds")?.parse()?,
        frame_rate_hz: get("frame_rate_hz")?.parse()?,
        drift_deg: truth.get("drift_deg").context("hpano.truth drift_deg")?.parse()?,
        lidar: synthetic::Mid360 {
            points_per_second: get("lidar_points_per_second")?.parse()?,
            ..Default::default()
        },
        bev: BevSpec {
            grid: BevGrid::new(
                get("bev_rows")?.parse()?,
                get("bev_cols")?.parse()?,
                get("bev_resolution_m")?.parse()?,
            )?,
            z_clip_m: get("bev_z_clip_m")?.parse()?,
        },
        realism: synthetic::truth::realism_from_truth(truth)?,
    };
    Ok(World::new(config)?)
}

/// The committed sample walks, read the way `hpano info` reads them (`recording::file` and
/// `frames::decode`): every message of every topic present decodes to its typed message (whatever topics
/// later tools add, such as predictions and SDA traces), the default topics are there, and the panorama is
/// not blank: its brightness varies, it is the rendering of the recorded world, and several classes cover
/// visible parts of it in distinguishable colours.
#[test]
fn sample_logs_decode_completely() -> Result<()> {
    use recording::frames;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../sample_logs");
    let mut total_bytes = 0u64;
    for entry in std::fs::read_dir(&dir)? {
        total_bytes += entry?.metadata()?.len();
    }
    // The budget for the bundled recordings, later additions included.
    ensure!(total_bytes < 40_000_000, "sample_logs/ takes {total_bytes} bytes");
    for name in ["walk_clean.mcap", "walk_miscalibrated.mcap"] {
        let path = dir.join(name);
        let recording =
            recording::file::Recording::open(&path).with_context(|| path.display().to_string())?;
        ensure!(recording.report().damage.is_empty(), "{name}: {:?}", recording.report().damage);
        let mut counts = BTreeMap::new();
        for (index, channel) in recording.channels().iter().enumerate() {
            let messages = recording.messages(index as u32);
            ensure!(
                !messages.is_empty() && messages.len() as u64 == channel.message_count,
                "{name} {}: {} messages indexed of {}",
                channel.topic,
                messages.len(),
                channel.message_count
            );
            for message in messages {
                let raw = recording.read(message).with_context(|| format!("{name} {}", channel.topic))?;
                let decoded = frames::decode(&raw).with_context(|| format!("{name} {}", channel.topic))?;
                ensure!(
                    !matches!(decoded, Decoded::Generic(_)),
                    "{name}: {} ({}) decodes only generically",
                    channel.topic,
                    channel.schema_name()
                );
            }
            counts.insert(channel.topic.clone(), messages.len());
        }
        let count = |topic: &str| counts.get(topic).copied().unwrap_or(0);
        let frames_n = count(rec::PANO_TOPIC);
        ensure!(frames_n >= 100, "{name}: {frames_n} panoramas (10 s at 10 Hz expected)");
        ensure!(
            count(rec::LIDAR_TOPIC) == frames_n && count(rec::BEV_GT_TOPIC) == frames_n,
            "{name}: {counts:?}"
        );
        ensure!(
            count(rec::TF_STATIC_TOPIC) == 1 && count(rec::TF_TOPIC) >= 10 * frames_n,
            "{name}: {counts:?}"
        );
        ensure!(recording.metadata_named(TRUTH_METADATA).is_some_and(|t| t.contains_key("pano_from_lidar")));

        let world = world_of(&recording)?;
        ensure!(world.frame_count() == frames_n, "{name}: metadata describe {} frames", world.frame_count());
        let (pano_channel, _) = recording.channel_by_topic(rec::PANO_TOPIC).context("panorama topic")?;
        for k in [frames_n / 5, 4 * frames_n / 5] {
            let raw = recording.read(&recording.messages(pano_channel)[k])?;
            let Decoded::CompressedImage(image) = frames::decode(&raw)? else { anyhow::bail!("image") };
            let rgb = image::load_from_memory(image.data)?.to_rgb8();
            let (w, h) = rgb.dimensions();
            ensure!(w >= 1024 && h * 2 == w, "{name}: {w} x {h}");
            let lum: Vec<f64> = rgb
                .pixels()
                .map(|p| 0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64)
                .collect();
            let mean = lum.iter().sum::<f64>() / lum.len() as f64;
            let var = lum.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / lum.len() as f64;
            ensure!(
                (30.0..220.0).contains(&mean) && var > 200.0,
                "{name} frame {k}: mean {mean} variance {var}"
            );
            // The picture is the world's rendering of that frame (JPEG losses aside)...
            let pano = world.render_panorama(k, w);
            let diff =
                rgb.as_raw().iter().zip(&pano.rgb).map(|(&a, &b)| (a as f64 - b as f64).abs()).sum::<f64>()
                    / pano.rgb.len() as f64;
            ensure!(diff < 6.0, "{name} frame {k}: the JPEG differs from the rendering by {diff} levels");
            // ...in which several classes each cover a visible part, in colours that tell them apart.
            let mut sums = [[0f64; 4]; 21];
            for (c, p) in pano.class_ids.iter().zip(rgb.pixels()) {
                let s = &mut sums[*c as usize];
                for (sum, v) in s.iter_mut().zip(p.0) {
                    *sum += v as f64;
                }
                s[3] += 1.0;
            }
            let visible: Vec<(usize, [f64; 3])> = sums
                .iter()
                .enumerate()
                .filter(|(_, s)| s[3] >= 0.01 * lum.len() as f64)
                .map(|(c, s)| (c, [s[0] / s[3], s[1] / s[3], s[2] / s[3]]))
                .collect();
            let distinct = visible
                .iter()
                .enumerate()
                .filter(|(i, (_, a))| {
                    visible[..*i]
                        .iter()
                        .all(|(_, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f64>() > 12.0)
                })
                .count();
            eprintln!(
                "{name} frame {k}: luminance {mean:.1} +- {:.1}, JPEG - render {diff:.2}, classes {:?}, {distinct} distinct colours",
                var.sqrt(),
                visible.iter().map(|(c, _)| *c).collect::<Vec<_>>()
            );
            ensure!(visible.len() >= 5 && distinct >= 4, "{name} frame {k}: classes {visible:?}");
        }
    }
    Ok(())
}
