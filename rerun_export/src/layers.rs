//! The derived layers of one frame as plain data: projected LiDAR coloured by range, BEV error map and
//! metrics, SDA samples on the panorama and on the unit sphere. Pure functions; no Rerun types, no I/O.

use humanoidpano::palette::{REFERENCE_COLOUR, head_colour, turbo_range};
use humanoidpano::{
    Equirect, Isometry3, LidarScan,
    metrics::{ConfusionMatrix, MetricOptions},
    projection::{ProjectedPoint, ProjectionOptions, Projector},
};
use recording::msgs::SdaTrace;

use crate::error::{Error, Result};

/// 2-D points in panorama pixels (continuous coordinates, conventions.md).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Points2 {
    pub positions_px: Vec<[f32; 2]>,
    pub colours: Vec<[u8; 3]>,
    /// Radii in panorama pixels.
    pub radii_px: Vec<f32>,
}

/// 3-D points in one frame, metres.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Points3 {
    pub positions_m: Vec<[f32; 3]>,
    pub colours: Vec<[u8; 3]>,
    pub radii_m: Vec<f32>,
}

/// One LiDAR scan as exported: every finite point in its own frame, and the visible ones on the panorama.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LidarLayers {
    /// Finite points in the scan's frame, coloured by their range from the `pano` origin.
    pub points_in_lidar: Points3,
    /// The points the camera sees, at their projected pixel, same colours (radii left empty).
    pub on_pano: Points2,
}

/// Projects `scan` into a `pano_width` x `pano_height` panorama through `pano_from_lidar`; colours are turbo
/// over `range_limits_m` (min, max) of the range from the camera centre, as the viewer colours them.
pub fn lidar_layers(
    scan: &LidarScan,
    pano_width: u32,
    pano_height: u32,
    pano_from_lidar: &Isometry3,
    range_limits_m: (f32, f32),
) -> Result<LidarLayers> {
    let projector = Projector::new(
        Equirect::new(pano_width, pano_height),
        *pano_from_lidar,
        ProjectionOptions::default(),
    )?;
    let mut projected: Vec<ProjectedPoint> = Vec::with_capacity(scan.points.len());
    projector.project_into(&scan.points, &mut projected);
    let mut layers = LidarLayers::default();
    let n = scan.points.len();
    layers.points_in_lidar.positions_m.reserve(n);
    layers.points_in_lidar.colours.reserve(n);
    layers.on_pano.positions_px.reserve(n);
    layers.on_pano.colours.reserve(n);
    for (point, seen) in scan.points.iter().zip(&projected) {
        let p = point.position;
        if !p.is_finite() {
            continue;
        }
        // The projector leaves the range at 0 where it rejects a point; recompute it then.
        let range_m = if seen.visible {
            seen.range_m
        } else {
            pano_from_lidar.transform_point(p.as_dvec3()).length() as f32
        };
        let colour = turbo_range(range_m, range_limits_m.0, range_limits_m.1);
        layers.points_in_lidar.positions_m.push(p.to_array());
        layers.points_in_lidar.colours.push(colour);
        if seen.visible {
            layers.on_pano.positions_px.push([seen.u, seen.v]);
            layers.on_pano.colours.push(colour);
        }
    }
    Ok(layers)
}

/// The scalars exported per frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameScores {
    pub acc: f64,
    pub m_iou: f64,
}

pub fn scores(matrix: &ConfusionMatrix) -> FrameScores {
    let metrics = matrix.metrics(MetricOptions::default());
    FrameScores { acc: metrics.acc, m_iou: metrics.m_iou }
}

/// The SDA trace of one frame as points: sampling locations and SGC reference locations, on the panorama
/// and as directions on the unit sphere in `pano`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SdaLayers {
    /// Sampling locations, coloured by head, radius (0.2 + 0.8 weight) feature pixels.
    pub samples_on_pano: Points2,
    /// Reference locations, white, radius half a feature pixel.
    pub reference_on_pano: Points2,
    pub samples_on_sphere: Points3,
    pub reference_on_sphere: Points3,
    /// Queries whose per-sample vectors disagree in length (left out).
    pub skipped_queries: usize,
}

/// Radius of a sample of attention weight `weight`, in feature pixels.
pub fn sample_radius_feature_px(weight: f32) -> f32 {
    let w = if weight.is_nan() { 0.0 } else { weight.clamp(0.0, 1.0) };
    0.2 + 0.8 * w
}

/// Converts the trace of a model whose feature map is `feature_width` x `feature_height` to points on a
/// `pano_width` x `pano_height` panorama (feature pixel coordinates scale linearly; columns wrap).
pub fn sda_layers(trace: &SdaTrace, pano_width: u32, pano_height: u32) -> Result<SdaLayers> {
    let (fw, fh) = (trace.feature_width, trace.feature_height);
    if fw == 0 || fh == 0 || pano_width == 0 || pano_height == 0 {
        return Err(Error::BadLayer {
            layer: "SDA trace",
            reason: format!("feature map {fw}x{fh} or panorama {pano_width}x{pano_height} is empty"),
        });
    }
    let feature = Equirect::new(fw, fh);
    let scale_u = pano_width as f32 / fw as f32;
    let scale_v = pano_height as f32 / fh as f32;
    // One feature pixel as an arc on the unit sphere, metres.
    let feature_px_on_sphere = std::f32::consts::TAU / fw as f32;
    let on_sphere = |u: f32, v: f32| {
        let d = feature.pixel_to_direction(u as f64, (v as f64).clamp(0.0, fh as f64));
        [d.x as f32, d.y as f32, d.z as f32]
    };
    let wrap_u = |u: f32| u.rem_euclid(pano_width as f32);
    let points_per_head = trace.num_points.max(1) as usize;
    let mut layers = SdaLayers::default();
    for query in &trace.queries {
        let n = query.weights.len();
        if query.sample_u_px.len() != n || query.sample_v_px.len() != n {
            layers.skipped_queries += 1;
            continue;
        }
        let finite = |u: f32, v: f32| u.is_finite() && v.is_finite();
        if finite(query.ref_u_px, query.ref_v_px) {
            let (u, v) = (query.ref_u_px, query.ref_v_px);
            layers.reference_on_pano.positions_px.push([wrap_u(u * scale_u), v * scale_v]);
            layers.reference_on_pano.colours.push(REFERENCE_COLOUR);
            layers.reference_on_pano.radii_px.push(0.5 * scale_u);
            layers.reference_on_sphere.positions_m.push(on_sphere(u, v));
            layers.reference_on_sphere.colours.push(REFERENCE_COLOUR);
            layers.reference_on_sphere.radii_m.push(0.5 * feature_px_on_sphere);
        }
        for k in 0..n {
            let (u, v, weight) = (query.sample_u_px[k], query.sample_v_px[k], query.weights[k]);
            if !finite(u, v) {
                continue;
            }
            let colour = head_colour(k / points_per_head);
            let radius = sample_radius_feature_px(weight);
            layers.samples_on_pano.positions_px.push([wrap_u(u * scale_u), v * scale_v]);
            layers.samples_on_pano.colours.push(colour);
            layers.samples_on_pano.radii_px.push(radius * scale_u);
            layers.samples_on_sphere.positions_m.push(on_sphere(u, v));
            layers.samples_on_sphere.colours.push(colour);
            layers.samples_on_sphere.radii_m.push(radius * feature_px_on_sphere);
        }
    }
    Ok(layers)
}

#[cfg(test)]
mod tests {
    use glam::{DQuat, DVec3, Vec3};
    use humanoidpano::LidarPoint;
    use recording::msgs::SdaQuery;

    use super::*;

    #[test]
    fn scores_read_acc_and_miou_off_the_matrix() {
        let mut matrix = ConfusionMatrix::default();
        matrix.add_slices(&[1, 2, 4], &[1, 5, 4], None).unwrap();
        let s = scores(&matrix);
        assert!((s.acc - 2.0 / 3.0).abs() < 1e-12);
        // Classes 1 and 4 are perfect, 2 and 5 have IoU 0: mean over the four classes that occur.
        assert!((s.m_iou - 0.5).abs() < 1e-12, "{s:?}");
    }

    #[test]
    fn lidar_point_ahead_lands_on_the_centre_column() {
        let scan = LidarScan {
            stamp_ns: 0,
            frame_id: "livox_frame".into(),
            points: vec![
                LidarPoint { position: Vec3::new(4.0, 0.0, 0.0), intensity: 1.0, time_offset_ns: 0 },
                LidarPoint { position: Vec3::new(f32::NAN, 0.0, 0.0), intensity: 1.0, time_offset_ns: 0 },
                // At the camera centre: rejected by the range gate, still exported in 3-D.
                LidarPoint { position: Vec3::new(0.0, 0.0, 0.5), intensity: 1.0, time_offset_ns: 0 },
            ],
        };
        // LiDAR 0.5 m below the camera, yawed by 90 deg: its +x is the camera's +y (left).
        let pano_from_lidar =
            Isometry3::new(DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2), DVec3::new(0.0, 0.0, -0.5));
        let layers = lidar_layers(&scan, 200, 100, &pano_from_lidar, (0.0, 10.0)).unwrap();
        assert_eq!(layers.points_in_lidar.positions_m, vec![[4.0, 0.0, 0.0], [0.0, 0.0, 0.5]]);
        assert_eq!(layers.on_pano.positions_px.len(), 1);
        let [u, v] = layers.on_pano.positions_px[0];
        // Left of the robot = phi 90 deg = u = W/4; 0.5 m below at 4 m: lat = -atan(0.5/4).
        assert!((u - 50.0).abs() < 1e-3, "{u}");
        let v_expected = 100.0 * (0.5 + (0.5f32 / 4.0).atan() / std::f32::consts::PI);
        assert!((v - v_expected).abs() < 1e-3, "{v} vs {v_expected}");
        let range = (16.0f32 + 0.25).sqrt();
        assert_eq!(layers.on_pano.colours[0], turbo_range(range, 0.0, 10.0));
        assert_eq!(layers.points_in_lidar.colours[1], turbo_range(0.0, 0.0, 10.0));
    }

    #[test]
    fn sda_samples_scale_to_the_panorama_and_lie_on_the_sphere() {
        let trace = SdaTrace {
            num_layers: 1,
            num_heads: 2,
            num_points: 2,
            feature_width: 16,
            feature_height: 8,
            queries: vec![
                SdaQuery {
                    ref_u_px: 8.0,
                    ref_v_px: 4.0,
                    sample_u_px: vec![8.0, 17.0, 0.5, 4.0],
                    sample_v_px: vec![4.0, 4.0, 0.0, 2.0],
                    weights: vec![1.0, 0.0, 0.5, f32::NAN],
                    ..Default::default()
                },
                SdaQuery {
                    sample_u_px: vec![1.0],
                    sample_v_px: vec![],
                    weights: vec![1.0],
                    ..Default::default()
                },
            ],
            ..Default::default()
        };
        let layers = sda_layers(&trace, 160, 80).unwrap();
        assert_eq!(layers.skipped_queries, 1);
        let s = &layers.samples_on_pano;
        // Scale 10 px per feature pixel; u = 17 wraps to 1.
        assert_eq!(s.positions_px, vec![[80.0, 40.0], [10.0, 40.0], [5.0, 0.0], [40.0, 20.0]]);
        assert_eq!(s.radii_px, vec![10.0, 2.0, 6.0, 2.0]);
        assert_eq!(s.colours, vec![head_colour(0), head_colour(0), head_colour(1), head_colour(1)]);
        assert_eq!(layers.reference_on_pano.positions_px, vec![[80.0, 40.0]]);
        // The centre of the feature map looks along +x; row 0 is straight up.
        let c = layers.samples_on_sphere.positions_m[0];
        assert!((c[0] - 1.0).abs() < 1e-6 && c[1].abs() < 1e-6 && c[2].abs() < 1e-6, "{c:?}");
        assert!((layers.samples_on_sphere.positions_m[2][2] - 1.0).abs() < 1e-6);
        for p in &layers.samples_on_sphere.positions_m {
            assert!(((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 1.0).abs() < 1e-6);
        }
        assert!(sda_layers(&SdaTrace::default(), 160, 80).is_err());
    }
}
