//! Property tests of the geometric core: pixel round trips, projection round trips, augmentation commuting
//! with BEV -> panorama projection, and sphere rotation round trips.

use std::f64::consts::{FRAC_PI_2, TAU};

use glam::{DVec3, Vec3};
use humanoidpano::augment::JointTransform;
use humanoidpano::bev::{BevGrid, BevLabels, cell_reference_point};
use humanoidpano::equirect::Equirect;
use humanoidpano::geometry::Isometry3;
use humanoidpano::image::{ImageF32, RgbImage};
use humanoidpano::projection::{ProjectionOptions, Projector, back_project};
use humanoidpano::rotate::{psnr_rows, rotate_rgb, sphere_rotation};
use proptest::prelude::*;

/// Distance between two u coordinates on the circle of circumference `w`.
fn u_distance(a: f64, b: f64, w: f64) -> f64 {
    let d = (a - b).rem_euclid(w);
    d.min(w - d)
}

fn sizes() -> impl Strategy<Value = Equirect> {
    prop_oneof![Just(64u32), Just(2048), Just(5760), Just(7680)].prop_map(|w| Equirect::new(w, w / 2))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn pixel_direction_pixel_round_trip(e in sizes(), fu in 0.0f64..1.0, fv in 0.0f64..1.0, seam in any::<bool>(),
                                        pole in 0usize..3) {
        let (w, h) = (e.width as f64, e.height as f64);
        // Half of the cases sit within a pixel of the seam.
        let u = if seam { (w - 1.0 + 2.0 * fu).rem_euclid(w) } else { fu * w };
        let v = match pole { 0 => 1e-3 + fv * (1.0 - 1e-3), 1 => h - 1.0 + fv * (1.0 - 1e-3), _ => 1e-3 + fv * (h - 2e-3) };
        let d = e.pixel_to_direction(u, v);
        prop_assert!((d.length() - 1.0).abs() < 1e-12);
        let (u2, v2) = e.direction_to_pixel(d);
        prop_assert!(u2 >= 0.0 && u2 < w);
        prop_assert!(u_distance(u, u2, w) < 1e-4, "u {u} -> {u2}");
        prop_assert!((v - v2).abs() < 1e-4, "v {v} -> {v2}");
        // The Vec3 entry point agrees to f32 precision.
        let (u3, v3) = e.direction_to_pixel(d.as_vec3());
        prop_assert!(u_distance(u, u3, w) < 1e-2 && (v - v3).abs() < 1e-2);
    }

    #[test]
    fn project_then_back_project_returns_the_point(
        e in sizes(),
        x in -40.0f32..40.0, y in -40.0f32..40.0, z in -10.0f32..10.0,
        yaw in -3.2f64..3.2, pitch in -0.3f64..0.3, roll in -0.3f64..0.3,
        tx in -0.2f64..0.2, tz in -0.3f64..0.3,
    ) {
        let pano_from_lidar = Isometry3::from_yaw_pitch_roll(yaw, pitch, roll, DVec3::new(tx, 0.05, tz));
        let projector = Projector::new(e, pano_from_lidar, ProjectionOptions::default()).unwrap();
        let p_lidar = Vec3::new(x, y, z);
        let p_pano = pano_from_lidar.transform_point(p_lidar.as_dvec3());
        prop_assume!(p_pano.length() > 0.2);
        let projected = projector.project_point(p_lidar, 1.0);
        prop_assert!(projected.visible);
        let back = back_project(e, projected.u as f64, projected.v as f64, projected.range_m as f64);
        prop_assert!((back - p_pano).length() < 1e-4, "{back} vs {p_pano}");
        // The f32 fast path agrees with the f64 model within its documented 1e-6 rad.
        let direction = e.pixel_to_direction(projected.u as f64, projected.v as f64);
        prop_assert!(direction.angle_between(p_pano) < 1e-6);
    }

    #[test]
    fn augmentation_commutes_with_projecting_reference_points(
        flip in any::<bool>(), yaw in -3.2f64..3.2, row in 0u32..16, col in 0u32..16, height in -1.5f64..0.7,
    ) {
        let grid = BevGrid::new(16, 16, 0.25).unwrap();
        let e = Equirect::new(512, 256);
        let t = JointTransform { flip, yaw_rad: yaw };
        let p = cell_reference_point(&grid, row, col, height);
        let (u, v) = e.direction_to_pixel(p);
        let (ua, va) = t.apply_to_pixel(e, u, v);
        let (ub, vb) = e.direction_to_pixel(t.apply_to_point(p));
        prop_assert!(u_distance(ua, ub, 512.0) < 1e-6 && (va - vb).abs() < 1e-6);
        let (us, vs) = t.source_of_pixel(e, ua, va);
        prop_assert!(u_distance(us, u, 512.0) < 1e-6 && (vs - v).abs() < 1e-9);
    }

    #[test]
    fn augmented_cells_land_on_augmented_pixels(flip in any::<bool>(), quarter in 0i64..4, columns in -256i64..256) {
        // Labels are the cell ids, so every output cell says where it came from.
        let grid = BevGrid::new(16, 16, 0.25).unwrap();
        let e = Equirect::new(512, 256);
        let bev = BevLabels::fully_observed(grid, (0..=255).collect()).unwrap();
        let height = -0.8;
        // Quarter turns are exact permutations of the grid; arbitrary whole-column yaws go through nearest.
        for (t, exact) in [
            (JointTransform { flip, yaw_rad: JointTransform::yaw_for_columns(quarter * 128, 512) }, true),
            (JointTransform { flip, yaw_rad: JointTransform::yaw_for_columns(columns, 512) }, false),
        ] {
            let out = t.apply_to_bev(&bev);
            for k in 0..grid.cell_count() {
                let (r, c) = grid.cell_of_index(k).unwrap();
                let Some(id) = out.get(r, c) else {
                    prop_assert!(!exact, "a quarter turn leaves no cell unobserved");
                    continue;
                };
                let (sr, sc) = grid.cell_of_index(id as usize).unwrap();
                let source = cell_reference_point(&grid, sr, sc, height);
                let here = cell_reference_point(&grid, r, c, height);
                let moved = t.apply_to_point(source);
                if exact {
                    let (ua, va) = e.direction_to_pixel(source);
                    let (ua, va) = t.apply_to_pixel(e, ua, va);
                    let (uh, vh) = e.direction_to_pixel(here);
                    prop_assert!(u_distance(ua, uh, 512.0) < 1e-6 && (va - vh).abs() < 1e-6);
                } else {
                    // Nearest resampling: within half a cell diagonal.
                    prop_assert!((moved - here).length() <= 0.25 * std::f64::consts::FRAC_1_SQRT_2 + 1e-9);
                }
            }
            // The panorama follows the same map: a marked pixel moves to the augmented pixel.
            let mut img = ImageF32::new(512, 256, 1).unwrap();
            let (i, j) = (37u32, 201u32);
            img.data[(j * 512 + i) as usize] = 1.0;
            let moved = t.apply_to_f32(&img);
            let (ua, va) = t.apply_to_pixel(e, i as f64 + 0.5, j as f64 + 0.5);
            let (ci, cj) = e.pixel_of(ua, va).unwrap();
            prop_assert_eq!(moved.data[(cj * 512 + ci) as usize], 1.0);
            prop_assert_eq!(moved.data.iter().sum::<f32>(), 1.0);
        }
    }
}

fn textured(width: u32, height: u32) -> RgbImage {
    let mut img = RgbImage::new(width, height).unwrap();
    let e = img.equirect();
    for row in 0..height {
        for col in 0..width {
            let d = e.pixel_centre_direction(col, row);
            let k = (row as usize * width as usize + col as usize) * 3;
            img.data[k] = (127.5 + 100.0 * (7.0 * d.x + 4.0 * d.z).sin()) as u8;
            img.data[k + 1] = (127.5 + 100.0 * (5.0 * d.y - 3.0 * d.x).cos()) as u8;
            img.data[k + 2] = (127.5 + 100.0 * (8.0 * d.z * d.y + d.x).sin()) as u8;
        }
    }
    img
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    #[test]
    fn rotation_then_transpose_restores_the_panorama(pitch in -0.35f64..0.35, roll in -0.35f64..0.35,
                                                     yaw in -3.2f64..3.2) {
        let img = textured(1024, 512);
        let r = sphere_rotation(pitch, roll, yaw);
        let back = rotate_rgb(&rotate_rgb(&img, r), r.transpose());
        // Interior: the top and bottom 32 rows (within 11 deg of the poles) are excluded.
        let psnr = psnr_rows(&img, &back, 32, 480).unwrap();
        prop_assert!(psnr >= 40.0, "PSNR {psnr:.2} dB");
    }
}

#[test]
fn noise_rotation_matches_the_paper_axes() {
    // R(alpha, 0, 0) with alpha = 90 deg about y maps +x onto -z: the forward pixel after rotation shows
    // what was straight up... i.e. output direction d samples R^T d.
    let r = sphere_rotation(FRAC_PI_2, 0.0, 0.0);
    assert!((r * DVec3::X - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-12);
    assert!((sphere_rotation(0.0, 0.0, TAU / 4.0) * DVec3::X - DVec3::Y).length() < 1e-12);
    assert!((sphere_rotation(0.0, FRAC_PI_2, 0.0) * DVec3::Y - DVec3::Z).length() < 1e-12);
}
