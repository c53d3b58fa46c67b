//! What the calibration view draws for one frame and extrinsic (pure): the LiDAR overlay dots, the point
//! pairs measured against the extrinsic, the frame's alignment score and the image under the dots. No UI.

use std::borrow::Cow;

use egui::{Color32, ColorImage};
use humanoidpano::calib::cost::{AlignmentCost, CostOptions, CostTerms};
use humanoidpano::calib::overlay::{OverlayPoint, at_camera_time, overlay_points};
use humanoidpano::calib::pairs::{PairResidual, PointPair, residuals};
use humanoidpano::calib::{CalibFrame, CameraTiming, GreyImage};
use humanoidpano::{Equirect, Isometry3, LidarPoint};
use serde::{Deserialize, Serialize};

use super::CalibSettings;
use crate::colormap::{AUTO_SCALE_QUANTILES, ScaleSource, percentile_range, turbo, turbo_range};
use crate::view_frame::ViewFrame;

/// What the overlay shows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum OverlayMode {
    /// The panorama, points by range.
    #[default]
    Range,
    /// The panorama's edge strength, with the points on the near side of depth discontinuities.
    Edges,
    /// The panorama in grey, points by LiDAR intensity (what the NID cost compares).
    Intensity,
}

impl OverlayMode {
    pub(super) const ALL: [OverlayMode; 3] = [OverlayMode::Range, OverlayMode::Edges, OverlayMode::Intensity];

    pub(super) fn label(self) -> &'static str {
        match self {
            OverlayMode::Range => "range on panorama",
            OverlayMode::Edges => "depth edges on image edges",
            OverlayMode::Intensity => "intensity on image grey",
        }
    }
}

/// Colour of the depth-edge points in [`OverlayMode::Edges`].
pub(super) const DEPTH_EDGE_COLOUR: Color32 = Color32::from_rgb(255, 40, 200);

/// A LiDAR point as drawn on the panorama.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OverlayDot {
    /// Recorded-panorama pixels.
    pub u: f32,
    pub v: f32,
    pub color: Color32,
}

/// One point pair as drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairDrawable {
    pub pair: PointPair,
    /// Where the pair's LiDAR point lands on the panorama under the current extrinsic.
    pub projected_uv: (f32, f32),
    pub residual: PairResidual,
}

/// What [`prepare`] produces for one frame, extrinsic and settings.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CalibDrawables {
    pub pano_size: [u32; 2],
    pub dots: Vec<OverlayDot>,
    pub scan_points: usize,
    /// Points culled as hidden from the camera.
    pub hidden: usize,
    /// Points on the near side of a depth discontinuity.
    pub depth_edges: usize,
    /// The points were moved to the camera's time ([`scan_at_camera_time`]); false: drawn as recorded.
    pub time_corrected: bool,
    /// The range mode's colour scale, metres, and where it comes from.
    pub range_scale_m: (f32, f32),
    pub range_scale: ScaleSource,
    /// This frame's alignment terms at the extrinsic (lower is better), when computable.
    pub terms: Option<CostTerms>,
    pub pairs: Vec<PairDrawable>,
    /// Why nothing is drawn.
    pub note: Option<String>,
}

/// Working width of the live score (the refinement's coarse levels are about this size).
pub const LIVE_SCORE_WIDTH: u32 = 512;

/// The inlier threshold of residuals and of the point-pair solve, degrees.
pub const PAIR_INLIER_DEG: f64 = 1.0;

/// Largest width of the overlay backgrounds and of the LiDAR panorama, pixels.
pub const BACKGROUND_WIDTH: u32 = 1024;

/// Projects the frame's scan through `pano_from_lidar` (visibility, depth edges, colours by `settings`),
/// scores the frame at it and measures `pairs` against it (pure). With `settings.time_correction` the
/// points are those of [`scan_at_camera_time`] for a camera stamped `time_offset_s` late.
pub fn prepare(
    frame: &ViewFrame,
    settings: &CalibSettings,
    pano_from_lidar: &Isometry3,
    time_offset_s: f64,
    pairs: &[PointPair],
) -> CalibDrawables {
    let [width, height] = frame.pano_size;
    let mut out = CalibDrawables { pano_size: frame.pano_size, ..Default::default() };
    if width == 0 || height == 0 {
        out.note = Some("the panorama has no pixels".into());
        return out;
    }
    let equirect = Equirect::new(width, height);
    out.pairs = pair_drawables(pairs, equirect, pano_from_lidar);
    let Some(scan) = &frame.frame.scan else {
        out.note = Some("no LiDAR scan paired with this frame".into());
        return out;
    };
    out.scan_points = scan.points.len();
    let scan_points = drawn_points(frame, settings.time_correction, pano_from_lidar, time_offset_s);
    out.time_corrected = matches!(scan_points, Some(Cow::Owned(_)));
    let scan_points = scan_points.as_deref().unwrap_or(&scan.points);
    let points = overlay_points(scan_points, pano_from_lidar, equirect);
    add_dots(&mut out, &points, settings);
    if out.dots.is_empty() {
        out.note = Some(match settings.overlay {
            OverlayMode::Edges => "no depth discontinuities visible at this extrinsic".into(),
            _ => format!("none of {} points can be drawn", scan.points.len()),
        });
    }
    out.terms = frame_terms(frame, scan_points, pano_from_lidar);
    out
}

/// The scan points the overlay draws and scores: [`scan_at_camera_time`] (owned) with `time_correction`
/// where the frame allows it, else the scan as recorded (borrowed); `None` without a scan.
pub fn drawn_points<'a>(
    frame: &'a ViewFrame,
    time_correction: bool,
    pano_from_lidar: &Isometry3,
    time_offset_s: f64,
) -> Option<Cow<'a, [LidarPoint]>> {
    let timed = time_correction.then(|| scan_at_camera_time(frame, pano_from_lidar, time_offset_s)).flatten();
    match timed {
        Some(points) => Some(Cow::Owned(points)),
        None => frame.frame.scan.as_ref().map(|s| Cow::Borrowed(&s.points[..])),
    }
}

/// The frame's scan as the camera saw it under a time offset of `time_offset_s` (stamp minus true
/// mid-exposure): de-skewed to the panorama stamp, then moved with the LiDAR's motion to each row's exposure
/// (`humanoidpano::calib::overlay::at_camera_time`, the refinement's model, with the recording's
/// rolling-shutter readout). `None` when the loader found no de-skewed points or no motion (no odometry or
/// extrinsic): then the scan can only be drawn as recorded.
pub fn scan_at_camera_time(
    frame: &ViewFrame,
    pano_from_lidar: &Isometry3,
    time_offset_s: f64,
) -> Option<Vec<LidarPoint>> {
    frame.frame.scan.as_ref()?;
    let deskewed = frame.deskewed_scan()?;
    let motion = frame.lidar_motion.as_ref()?;
    let timing = CameraTiming { offset_s: time_offset_s, readout_s: frame.readout_s };
    Some(at_camera_time(deskewed, pano_from_lidar, motion, timing))
}

/// `pairs` with where their LiDAR points land under `pano_from_lidar` and their residuals.
fn pair_drawables(pairs: &[PointPair], equirect: Equirect, pano_from_lidar: &Isometry3) -> Vec<PairDrawable> {
    let measured = residuals(pairs, equirect, pano_from_lidar, PAIR_INLIER_DEG);
    pairs
        .iter()
        .zip(measured)
        .map(|(pair, residual)| {
            let (u, v) = equirect.direction_to_pixel(pano_from_lidar.transform_point(pair.point_in_lidar));
            PairDrawable { pair: *pair, projected_uv: (u as f32, v as f32), residual }
        })
        .collect()
}

/// Counts the hidden and depth-edge points and colours the ones `settings` draws.
fn add_dots(out: &mut CalibDrawables, points: &[OverlayPoint], settings: &CalibSettings) {
    let alpha = settings.opacity.clamp(0.0, 1.0);
    (out.range_scale_m, out.range_scale) = range_scale(points, settings);
    let (lo, hi) = out.range_scale_m;
    for p in points {
        out.hidden += usize::from(!p.visible);
        out.depth_edges += usize::from(p.visible && p.depth_edge);
        if !p.visible && !settings.show_hidden {
            continue;
        }
        let color = match settings.overlay {
            OverlayMode::Range => turbo_range(p.range_m, lo, hi),
            OverlayMode::Intensity => turbo(p.intensity),
            OverlayMode::Edges if p.depth_edge && p.visible => DEPTH_EDGE_COLOUR,
            OverlayMode::Edges => continue,
        };
        let color = if p.visible { color.gamma_multiply(alpha) } else { color.gamma_multiply(alpha * 0.25) };
        out.dots.push(OverlayDot { u: p.u, v: p.v, color });
    }
}

/// The range mode's colour scale: the 2nd-98th percentile of the camera-visible points' ranges with
/// `auto_range` (hidden points are drawn dimmed and do not count), else 0 to `max_range_m`.
fn range_scale(points: &[OverlayPoint], settings: &CalibSettings) -> ((f32, f32), ScaleSource) {
    let fixed = ((0.0, settings.max_range_m.max(0.1)), ScaleSource::RangeLimits);
    if !settings.auto_range {
        return fixed;
    }
    let (q_lo, q_hi) = AUTO_SCALE_QUANTILES;
    let visible = points.iter().filter(|p| p.visible).map(|p| p.range_m);
    percentile_range(visible, q_lo, q_hi).map_or(fixed, |r| (r, ScaleSource::Percentiles))
}

/// The alignment terms of this frame's panorama and `points` (its scan, as drawn) alone at `pano_from_lidar`
/// (the refinement's cost on one frame), at [`LIVE_SCORE_WIDTH`]. `None` without an image or points.
pub fn frame_terms(
    frame: &ViewFrame,
    points: &[LidarPoint],
    pano_from_lidar: &Isometry3,
) -> Option<CostTerms> {
    if points.is_empty() {
        return None;
    }
    let grey = grey_image(frame.pano_image.as_deref()?, LIVE_SCORE_WIDTH * 2)?;
    let calib = CalibFrame {
        stamp_ns: frame.frame.stamp_ns,
        grey,
        points: points.to_vec(),
        reference_offset_s: 0.0,
        motion: None,
    };
    let cost = AlignmentCost::new(
        std::slice::from_ref(&calib),
        pano_from_lidar,
        LIVE_SCORE_WIDTH,
        CostOptions::default(),
    )
    .ok()?;
    Some(cost.terms(pano_from_lidar))
}

/// Rec. 709 luma of `image` box-averaged to at most `max_width` columns (kept 2:1 when the image is).
pub fn grey_image(image: &ColorImage, max_width: u32) -> Option<GreyImage> {
    let [w, h] = image.size;
    if w == 0 || h == 0 || image.pixels.len() != w * h {
        return None;
    }
    let factor = w.div_ceil(max_width.max(1) as usize).max(1);
    let gw = w / factor;
    let gh = if w == 2 * h { gw / 2 } else { h / factor };
    if gw == 0 || gh == 0 {
        return None;
    }
    let mut data = Vec::with_capacity(gw * gh);
    let norm = 1.0 / (255.0 * (factor * factor) as f32);
    for gy in 0..gh {
        for gx in 0..gw {
            let mut sum = 0.0f32;
            for y in gy * factor..(gy + 1) * factor {
                for c in &image.pixels[y * w + gx * factor..y * w + (gx + 1) * factor] {
                    sum += 0.2126 * c.r() as f32 + 0.7152 * c.g() as f32 + 0.0722 * c.b() as f32;
                }
            }
            data.push(sum * norm);
        }
    }
    GreyImage::from_raw(gw as u32, gh as u32, data).ok()
}

/// The image under the points in `mode`: `None` for the panorama itself, else the edge strength or the
/// equalised grey of the panorama (pure; at most [`BACKGROUND_WIDTH`] wide).
pub fn background(frame: &ViewFrame, mode: OverlayMode) -> Option<ColorImage> {
    let grey = grey_image(frame.pano_image.as_deref()?, BACKGROUND_WIDTH)?;
    let (image, shade): (GreyImage, fn(f32) -> u8) = match mode {
        OverlayMode::Range => return None,
        // sqrt lifts the weak edges so that the outline of the scene reads.
        OverlayMode::Edges => (grey.edge_strength(), |x| (x.clamp(0.0, 1.0).sqrt() * 230.0) as u8),
        OverlayMode::Intensity => (grey.equalised(), |x| (x.clamp(0.0, 1.0) * 255.0) as u8),
    };
    let pixels = image.data.iter().map(|&x| Color32::from_gray(shade(x))).collect();
    Some(ColorImage::new([image.width as usize, image.height as usize], pixels))
}

#[cfg(test)]
mod tests {
    use glam::DVec3;
    use humanoidpano::calib::manual::{Axis, ManualEditor, StepSizes};

    use super::super::tests::ring;
    use super::*;
    use crate::panorama::tests::frame_with;

    #[test]
    fn a_yaw_nudge_moves_every_drawn_point_sideways() {
        let frame = frame_with(&ring(), Some(Isometry3::IDENTITY));
        let settings = CalibSettings { show_hidden: true, ..Default::default() };
        let before = prepare(&frame, &settings, &Isometry3::IDENTITY, 0.0, &[]);
        let mut editor = ManualEditor::new(Isometry3::IDENTITY);
        let steps = StepSizes { coarse_deg: 5.625, ..Default::default() };
        editor.nudge(Axis::Yaw, 1.0, true, &steps);
        let after = prepare(&frame, &settings, &editor.current(), 0.0, &[]);
        assert_eq!(before.dots.len(), after.dots.len());
        assert_eq!(before.scan_points, 760);
        // 64 px = 360 deg: 5.625 deg of yaw is 1 px to the left.
        for (a, b) in before.dots.iter().zip(&after.dots) {
            let du = (b.u - a.u + 32.0).rem_euclid(64.0) - 32.0;
            assert!((du + 1.0).abs() < 1e-3 && (b.v - a.v).abs() < 1e-3, "{a:?} -> {b:?}");
        }
    }

    #[test]
    fn the_time_correction_moves_the_points_to_the_camera_time() {
        let mut frame = frame_with(&ring(), Some(Isometry3::IDENTITY));
        let settings = CalibSettings { show_hidden: true, ..Default::default() };
        let recorded = prepare(&frame, &settings, &Isometry3::IDENTITY, 0.02, &[]);
        assert!(!recorded.time_corrected, "without motion the scan is drawn as recorded");
        // Turning left at 1 rad/s: a camera stamped 20 ms late saw the world 0.02 rad further left.
        frame.deskewed_points = frame.frame.scan.as_ref().map(|s| std::sync::Arc::new(s.points.clone()));
        frame.lidar_motion =
            Some(humanoidpano::calib::Motion { linear: glam::Vec3::ZERO, angular: glam::Vec3::Z });
        let at_stamp = prepare(&frame, &settings, &Isometry3::IDENTITY, 0.0, &[]);
        let late = prepare(&frame, &settings, &Isometry3::IDENTITY, 0.02, &[]);
        assert!(late.time_corrected && at_stamp.time_corrected);
        assert_eq!(at_stamp.dots, recorded.dots, "no offset, no motion of the points");
        let width = frame.pano_size[0] as f32;
        let expected = -(0.02f32).atan() / std::f32::consts::TAU * width;
        for (a, b) in at_stamp.dots.iter().zip(&late.dots) {
            let du = (b.u - a.u + width / 2.0).rem_euclid(width) - width / 2.0;
            assert!((du - expected).abs() < 1e-3 && (b.v - a.v).abs() < 1e-2, "{a:?} -> {b:?}");
        }
        let off = CalibSettings { time_correction: false, ..settings };
        let uncorrected = prepare(&frame, &off, &Isometry3::IDENTITY, 0.02, &[]);
        assert!(!uncorrected.time_corrected);
        assert_eq!(uncorrected.dots, recorded.dots, "the toggle off draws the scan as recorded");
    }

    #[test]
    fn overlay_modes_colour_cull_and_explain() {
        let frame = frame_with(&ring(), Some(Isometry3::IDENTITY));
        let range = prepare(&frame, &CalibSettings::default(), &Isometry3::IDENTITY, 0.0, &[]);
        assert!(range.hidden > 0, "the ring behind the near box is hidden");
        assert_eq!(range.dots.len(), range.scan_points - range.hidden);
        assert!(range.depth_edges > 0);
        let shown = prepare(
            &frame,
            &CalibSettings { show_hidden: true, ..Default::default() },
            &Isometry3::IDENTITY,
            0.0,
            &[],
        );
        assert_eq!(shown.dots.len(), shown.scan_points);
        let edges = prepare(
            &frame,
            &CalibSettings { overlay: OverlayMode::Edges, ..Default::default() },
            &Isometry3::IDENTITY,
            0.0,
            &[],
        );
        assert_eq!(edges.dots.len(), edges.depth_edges, "edge mode draws the depth-edge points only");
        let intensity = prepare(
            &frame,
            &CalibSettings { overlay: OverlayMode::Intensity, ..Default::default() },
            &Isometry3::IDENTITY,
            0.0,
            &[],
        );
        assert_ne!(intensity.dots.first().map(|d| d.color), intensity.dots.last().map(|d| d.color));
        let no_scan = {
            let mut f = frame.clone();
            f.frame.scan = None;
            prepare(&f, &CalibSettings::default(), &Isometry3::IDENTITY, 0.0, &[])
        };
        assert!(no_scan.dots.is_empty() && no_scan.note.as_deref().unwrap().contains("scan"));
        // A flat grey image carries no information: NID is 1 whatever the extrinsic.
        let terms = range.terms.expect("a frame with an image and a scan is scored");
        assert!(terms.nid > 0.99 && terms.points > 0, "{terms:?}");
    }

    #[test]
    fn range_colours_span_the_visible_points_unless_auto_is_off() {
        let frame = crate::panorama::tests::ring_at(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        let auto = prepare(&frame, &CalibSettings::default(), &Isometry3::IDENTITY, 0.0, &[]);
        assert_eq!((auto.dots.len(), auto.hidden, auto.range_scale), (5, 0, ScaleSource::Percentiles));
        // Positions 0.08 and 3.92 of the five sorted ranges.
        let (lo, hi) = auto.range_scale_m;
        assert!((lo - 1.08).abs() < 1e-5 && (hi - 4.92).abs() < 1e-5, "{lo} {hi}");
        let alpha = CalibSettings::default().opacity;
        assert_eq!(auto.dots[0].color, turbo(0.0).gamma_multiply(alpha));
        assert_eq!(auto.dots[4].color, turbo(1.0).gamma_multiply(alpha));
        let fixed = CalibSettings { auto_range: false, ..Default::default() };
        let fixed = prepare(&frame, &fixed, &Isometry3::IDENTITY, 0.0, &[]);
        assert_eq!((fixed.range_scale_m, fixed.range_scale), ((0.0, 15.0), ScaleSource::RangeLimits));
        assert_eq!(fixed.dots[4].color, turbo_range(5.0, 0.0, 15.0).gamma_multiply(alpha));
    }

    #[test]
    fn pair_residuals_follow_the_extrinsic() {
        let frame = frame_with(&ring(), Some(Isometry3::IDENTITY));
        let eq = Equirect::new(64, 32);
        let truth = Isometry3::from_yaw_pitch_roll(0.1, 0.02, -0.03, DVec3::new(0.0, 0.0, -0.1));
        let pairs: Vec<PointPair> = [[3.0, 1.0, 0.5], [-2.0, 2.0, 0.2], [1.0, -3.0, -0.4], [0.5, 0.5, 2.0]]
            .iter()
            .map(|&p| {
                let point_in_lidar = DVec3::from_array(p);
                let (u, v) = eq.direction_to_pixel(truth.transform_point(point_in_lidar));
                PointPair { u, v, point_in_lidar }
            })
            .collect();
        let at_truth = prepare(&frame, &CalibSettings::default(), &truth, 0.0, &pairs);
        assert_eq!(at_truth.pairs.len(), 4);
        for p in &at_truth.pairs {
            assert!(p.residual.angle_deg < 1e-6 && p.residual.inlier, "{p:?}");
            assert!((p.projected_uv.0 as f64 - p.pair.u).abs() < 1e-3);
        }
        let off = prepare(&frame, &CalibSettings::default(), &Isometry3::IDENTITY, 0.0, &pairs);
        assert!(off.pairs.iter().all(|p| p.residual.angle_deg > 1.0 && !p.residual.inlier));
    }

    #[test]
    fn grey_and_backgrounds() {
        let frame = frame_with(&ring(), Some(Isometry3::IDENTITY));
        let grey = grey_image(frame.pano_image.as_deref().unwrap(), 16).unwrap();
        assert_eq!((grey.width, grey.height), (16, 8));
        assert!(grey.data.iter().all(|&x| (x - 100.0 / 255.0).abs() < 1e-4));
        assert!(background(&frame, OverlayMode::Range).is_none());
        let edges = background(&frame, OverlayMode::Edges).unwrap();
        assert_eq!(edges.size, [64, 32]);
    }
}
