//! De-skew against a synthetic walk's truth: an `hpano synth` recording of a 1 m/s walk, each scan
//! de-skewed to its panorama stamp with the recording's `/tf` (`pipeline::deskew`, the path calibration and
//! the viewer use), then placed in the world with the true pose at the stamp and measured against the
//! scene's boxes.

use anyhow::{Context as _, Result, ensure};
use glam::DVec3;
use pipeline::deskew::{DEFAULT_ODOM_FRAME, deskew_to_pano_stamp};
use recording::file::Recording;
use recording::frames::{FrameIndex, PAIRING_TOLERANCE_NS, Topics, load_frame, load_transforms};
use synthetic::world::raycast::Aabb;
use synthetic::{Mid360, RecordOptions, SynthConfig, World, record};

/// Distance from `point` (odom) to the nearest box surface of the scene.
fn distance_to_scene(boxes: &[Aabb], point: DVec3) -> f64 {
    let point = point.as_vec3();
    f64::from(boxes.iter().map(|b| b.distance_to_surface(point)).fold(f32::INFINITY, f32::min))
}

/// Sorted distances, metres.
struct Distances(Vec<f64>);

impl Distances {
    fn new(mut values: Vec<f64>) -> Self {
        values.sort_by(f64::total_cmp);
        Self(values)
    }

    fn percentile(&self, p: f64) -> f64 {
        let last = self.0.len().saturating_sub(1);
        self.0.get(((p / 100.0) * last as f64).round() as usize).copied().unwrap_or(f64::NAN)
    }

    fn max(&self) -> f64 {
        self.0.last().copied().unwrap_or(f64::NAN)
    }

    fn share_above(&self, limit_m: f64) -> f64 {
        self.0.iter().filter(|&&d| d > limit_m).count() as f64 / self.0.len().max(1) as f64
    }

    fn summary(&self) -> String {
        format!(
            "p50 {:.4} p95 {:.4} p99 {:.4} max {:.4} m",
            self.percentile(50.0),
            self.percentile(95.0),
            self.percentile(99.0),
            self.max()
        )
    }
}

/// What one walk measures, metres.
struct Measured {
    frames: usize,
    /// De-skewed points placed with the true pose at the pano stamp: to the nearest scene surface, and to
    /// the point the laser hit (the recorded point from the true pose at its own firing time).
    on_surface: Distances,
    to_hit: Distances,
    /// The recorded points taken as if all were fired at the pano stamp: to the nearest scene surface.
    raw_on_surface: Distances,
    /// How far the LiDAR moves in one frame period (one scan).
    walked_m: f64,
}

/// A walk of `seed` lasting `duration_s` at exactly 1 m/s with range noise off, recorded with 64-pixel
/// panoramas into a temporary directory (kept alive by the returned guard).
fn record_walk(seed: u64, duration_s: f64) -> Result<(World, tempfile::TempDir, std::path::PathBuf)> {
    let config = SynthConfig {
        seed,
        duration_s,
        lidar: Mid360 { range_noise_m: 0.0, ..Mid360::default() },
        ..SynthConfig::default()
    };
    let mut world = World::new(config)?;
    world.walk.speed_mps = 1.0;
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("walk.mcap");
    record(&world, &path, &RecordOptions { pano_width: 64, ..RecordOptions::default() }, &mut |_| {})?;
    Ok((world, dir, path))
}

/// Records a 0.6 s walk of `seed` at exactly 1 m/s with range noise off and measures every scan.
fn measure_walk(seed: u64) -> Result<Measured> {
    let (world, _dir, path) = record_walk(seed, 0.6)?;

    let rec = Recording::open(&path)?;
    let topics = Topics::default();
    let index = FrameIndex::build(&rec, &topics, PAIRING_TOLERANCE_NS)?;
    let tf = load_transforms(&rec, &topics)?;
    let boxes: Vec<Aabb> = world.scene.boxes.iter().map(|b| b.aabb).collect();
    let (mut on_surface, mut to_hit, mut raw_on_surface) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..index.len() {
        let frame = load_frame(&rec, &index, i, &tf)?;
        let scan = frame.scan.as_ref().context("a scan in every frame")?;
        let deskewed = deskew_to_pano_stamp(&frame, &tf, DEFAULT_ODOM_FRAME).context("odometry in /tf")?;
        ensure!(deskewed.len() == scan.points.len() && !deskewed.is_empty());
        let stamp_ns = frame.pano_stamp_ns;
        ensure!(stamp_ns == world.frame_stamp_ns(i) && scan.stamp_ns == stamp_ns);
        let odom_from_lidar_at_stamp = world.odom_from_lidar(stamp_ns);
        for (raw, point) in scan.points.iter().zip(&deskewed) {
            ensure!(point.time_offset_ns == 0, "de-skewed points belong to the pano stamp");
            let in_odom = odom_from_lidar_at_stamp.transform_point(point.position.as_dvec3());
            on_surface.push(distance_to_scene(&boxes, in_odom));
            let fired_ns = (scan.stamp_ns as i64 + raw.time_offset_ns) as u64;
            let hit = world.odom_from_lidar(fired_ns).transform_point(raw.position.as_dvec3());
            to_hit.push((in_odom - hit).length());
            let raw_in_odom = odom_from_lidar_at_stamp.transform_point(raw.position.as_dvec3());
            raw_on_surface.push(distance_to_scene(&boxes, raw_in_odom));
        }
    }
    let walked_m = (world.odom_from_lidar(world.frame_stamp_ns(1)).translation
        - world.odom_from_lidar(world.frame_stamp_ns(0)).translation)
        .length();
    Ok(Measured {
        frames: index.len(),
        on_surface: Distances::new(on_surface),
        to_hit: Distances::new(to_hit),
        raw_on_surface: Distances::new(raw_on_surface),
        walked_m,
    })
}

/// Points of a 1 m/s walk land on the surfaces they hit once de-skewed with the recording's `/tf`: every
/// one (the maximum, not a percentile) within 2 cm of a surface and of the point the laser hit. Range noise
/// is off, so that what is measured is the de-skew (the 1 mm rounding of the Livox protocol, under 0.9 mm,
/// is all that is left of the sensor model; 2 cm noise would swamp a per-point bound). The same points
/// taken as recorded are visibly off (the 10 cm walked during a scan, more where the walk turns), so the
/// test fails when de-skew does nothing.
#[test]
fn deskewed_points_of_a_walk_land_on_the_surfaces_they_hit() -> Result<()> {
    for seed in [3, 8] {
        let m = measure_walk(seed)?;
        let raw = &m.raw_on_surface;
        eprintln!(
            "seed {seed}: {} points of {} frames at 1 m/s ({:.3} m a scan)\n  de-skewed, to the nearest \
             surface: {}\n  de-skewed, to the hit point: {}\n  as recorded, to the nearest surface: {} ({:.1} % \
             beyond 2 cm)",
            m.on_surface.0.len(),
            m.frames,
            m.walked_m,
            m.on_surface.summary(),
            m.to_hit.summary(),
            raw.summary(),
            100.0 * raw.share_above(0.02)
        );
        ensure!(
            (0.08..0.12).contains(&m.walked_m),
            "seed {seed}: walked {} m in one frame period",
            m.walked_m
        );
        ensure!(
            m.on_surface.max() <= 0.02,
            "seed {seed}: de-skewed off the surfaces: {}",
            m.on_surface.summary()
        );
        ensure!(m.to_hit.max() <= 0.02, "seed {seed}: de-skewed off the hit points: {}", m.to_hit.summary());
        ensure!(
            raw.max() > 0.05 && raw.share_above(0.02) > 0.05,
            "seed {seed}: motion distortion invisible: {}",
            raw.summary()
        );
    }
    Ok(())
}

/// The depth the model sees (`pipeline::model_io`): each frame's own scan and, with `--accumulate 0.5`, the
/// scans of the frames of the half second before, all moved to the panorama stamp with the recording's
/// `/tf`. Placed with the true pose at the stamp, every point lies within 2 cm of a surface of the scene,
/// and the accumulated depth observes more grid cells than the frame's scan alone.
#[test]
fn accumulated_model_depth_lands_on_surfaces_and_observes_more_cells() -> Result<()> {
    use humanoidpano::model::ModelConfig;
    use pipeline::model_io::{DepthOptions, depth_observed_mask, frame_depth, frame_gravity, frame_points};
    use pipeline::source::Source;

    let (world, _dir, path) = record_walk(3, 1.2)?;
    let source = Source::open(&path)?;
    let boxes: Vec<Aabb> = world.scene.boxes.iter().map(|b| b.aabb).collect();
    let cfg = ModelConfig::tiny();
    let window = DepthOptions::new(0.5)?;
    assert!(DepthOptions::new(-1.0).is_err() && DepthOptions::new(f64::NAN).is_err());
    let (mut own_cells, mut accumulated_cells, mut worst_m) = (0usize, 0usize, 0.0f64);
    for i in 6..source.frames.len() {
        let frame = source.frame(i)?;
        let earlier = source.scans_before(i, window.accumulate_s);
        ensure!((4..=5).contains(&earlier.len()), "frame {i}: {} earlier scans in 0.5 s", earlier.len());
        let own = frame.scan.as_ref().context("a scan")?.points.len();
        let points = frame_points(&frame, &source.tf, &earlier);
        ensure!(points.len() == own + earlier.iter().map(|s| s.points.len()).sum::<usize>());
        let odom_from_lidar = world.odom_from_lidar(frame.pano_stamp_ns);
        for p in &points {
            worst_m = worst_m
                .max(distance_to_scene(&boxes, odom_from_lidar.transform_point(p.position.as_dvec3())));
        }
        let gravity = frame_gravity(&frame, &source.tf);
        let count = |earlier: &[humanoidpano::LidarScan]| -> Result<usize> {
            let depth = frame_depth(&frame, &source.tf, earlier, &cfg)?;
            Ok(depth_observed_mask(&cfg, &depth, &gravity)?.iter().filter(|&&m| m != 0).count())
        };
        own_cells += count(&[])?;
        accumulated_cells += count(&earlier)?;
    }
    eprintln!(
        "accumulating 0.5 s: {own_cells} -> {accumulated_cells} depth-observed cells; worst point {worst_m:.4} m \
         from a surface"
    );
    ensure!(worst_m <= 0.02, "an accumulated point lies {worst_m} m from every surface");
    ensure!(
        accumulated_cells as f64 > 1.2 * own_cells as f64,
        "accumulation observed {accumulated_cells} cells against {own_cells}"
    );
    Ok(())
}
