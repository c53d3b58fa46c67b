//! The panorama renderer: an equirectangular RGB image with simple lighting (room lamps, shadows, one
//! mirror bounce), its depth and its class image, ray cast in parallel rows. No image encoding.

use glam::{Mat3, Vec3};
use rayon::prelude::*;

use super::raycast::Ray;
use super::realism::{SEAM_BLEND_RAD, STITCH_RADIUS_M};
use super::scene::{Scene, SurfaceHit};
use humanoidpano::{Equirect, Isometry3};

/// Farthest surface the renderer looks for, metres.
const MAX_RANGE_M: f32 = 100.0;
const AMBIENT: f32 = 0.22;

/// A rendered panorama; all buffers row-major, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Panorama {
    pub equirect: Equirect,
    /// sRGB, 3 bytes per pixel.
    pub rgb: Vec<u8>,
    /// Range from the camera centre along the pixel's ray (with two lenses: from the lens that saw it, along
    /// its ray), metres; 0 where nothing was hit.
    pub depth_m: Vec<f32>,
    /// Class id of the surface seen by each pixel (void where nothing was hit).
    pub class_ids: Vec<u8>,
}

impl Panorama {
    /// Class id at pixel (column, row), `None` outside the image.
    pub fn class_at(&self, column: u32, row: u32) -> Option<u8> {
        (column < self.equirect.width && row < self.equirect.height)
            .then(|| self.class_ids[row as usize * self.equirect.width as usize + column as usize])
    }

    pub fn depth_at(&self, column: u32, row: u32) -> Option<f32> {
        (column < self.equirect.width && row < self.equirect.height)
            .then(|| self.depth_m[row as usize * self.equirect.width as usize + column as usize])
    }
}

/// How the camera forms its image: where each row is exposed from, where its two lenses sit, its gain.
#[allow(missing_debug_implementations)]
pub struct Camera<'a> {
    /// `odom_from_pano` when `row` was exposed (one pose for a global shutter).
    pub pose_of_row: &'a (dyn Fn(u32) -> Isometry3 + Sync),
    /// Distance between the front and the back lens centre along the camera's x axis, metres (0: one
    /// centre of projection). The two images are stitched at [`STITCH_RADIUS_M`] and blended over
    /// [`SEAM_BLEND_RAD`] either side of the seams (the plane x = 0: longitudes +-90 deg).
    pub lens_separation_m: f32,
    /// Linear RGB multiplier applied before the sRGB curve (exposure and white balance).
    pub gain: Vec3,
}

/// Renders what a camera at `odom_from_pano` sees (all pixels at one instant, one centre of projection).
pub fn render_panorama(scene: &Scene, odom_from_pano: &Isometry3, equirect: Equirect) -> Panorama {
    let pose = *odom_from_pano;
    render_camera(
        scene,
        &Camera { pose_of_row: &|_| pose, lens_separation_m: 0.0, gain: Vec3::ONE },
        equirect,
    )
}

/// What one lens ray sees: linear colour, range along the ray, class id.
fn see(scene: &Scene, ray: &Ray) -> (Vec3, f32, u8) {
    match scene.cast(ray, 1e-3, MAX_RANGE_M) {
        Some(hit) => (shade(scene, ray, &hit, true), hit.hit.distance_m, hit.material.class_id),
        None => (Vec3::ZERO, 0.0, 0),
    }
}

/// Renders what `camera` sees, row by row in parallel.
pub fn render_camera(scene: &Scene, camera: &Camera<'_>, equirect: Equirect) -> Panorama {
    let (w, h) = (equirect.width as usize, equirect.height as usize);
    // Longitude of every column, shared by all rows.
    let columns: Vec<(f32, f32)> = (0..w)
        .map(|i| {
            let phi = equirect.u_to_phi(i as f64 + 0.5);
            let (s, c) = phi.sin_cos();
            (s as f32, c as f32)
        })
        .collect();
    let half = 0.5 * camera.lens_separation_m;
    let mut rgb = vec![0u8; 3 * w * h];
    let mut depth_m = vec![0f32; w * h];
    let mut class_ids = vec![0u8; w * h];
    rgb.par_chunks_mut(3 * w.max(1))
        .zip(depth_m.par_chunks_mut(w.max(1)))
        .zip(class_ids.par_chunks_mut(w.max(1)))
        .enumerate()
        .for_each(|(row, ((rgb_row, depth_row), class_row))| {
            let pose = (camera.pose_of_row)(row as u32);
            let rotation = Mat3::from_quat(pose.rotation.as_quat());
            let origin = pose.translation.as_vec3();
            let lat = equirect.v_to_lat(row as f64 + 0.5);
            let (sl, cl) = (lat.sin() as f32, lat.cos() as f32);
            for (i, &(sp, cp)) in columns.iter().enumerate() {
                let d = Vec3::new(cl * cp, cl * sp, sl);
                let (colour, depth, class_id) = if half > 0.0 {
                    // Each lens sees the point of the stitch sphere the pixel stands for from its own centre.
                    let target = STITCH_RADIUS_M * d;
                    let lens = |x: f32| {
                        let centre = Vec3::new(x, 0.0, 0.0);
                        let ray = Ray {
                            origin: origin + rotation * centre,
                            direction: rotation * (target - centre).normalize(),
                        };
                        see(scene, &ray)
                    };
                    let front = (0.5 + d.x.clamp(-1.0, 1.0).asin() / (2.0 * SEAM_BLEND_RAD)).clamp(0.0, 1.0);
                    if front >= 1.0 {
                        lens(half)
                    } else if front <= 0.0 {
                        lens(-half)
                    } else {
                        let (a, b) = (lens(half), lens(-half));
                        let (depth, class_id) = if front >= 0.5 { (a.1, a.2) } else { (b.1, b.2) };
                        (a.0 * front + b.0 * (1.0 - front), depth, class_id)
                    }
                } else {
                    see(scene, &Ray { origin, direction: rotation * d })
                };
                let srgb = to_srgb(colour * camera.gain);
                rgb_row[3 * i..3 * i + 3].copy_from_slice(&srgb);
                depth_row[i] = depth;
                class_row[i] = class_id;
            }
        });
    Panorama { equirect, rgb, depth_m, class_ids }
}

/// Linear radiance leaving `hit` towards the ray's origin.
fn shade(scene: &Scene, ray: &Ray, hit: &SurfaceHit<'_>, bounce: bool) -> Vec3 {
    let albedo = scene.albedo_at(hit);
    let material = hit.material;
    if material.is_emissive() {
        return albedo;
    }
    let n = hit.hit.normal;
    let p = hit.hit.point;
    // Hemisphere ambient: faces looking up get a little more.
    let mut light = AMBIENT * (0.85 + 0.15 * n.z);
    if let Some(room) = scene.room_at((p + 0.05 * n).truncate()).map(|r| &scene.rooms[r]) {
        let to_light = room.light_m - p;
        let d2 = to_light.length_squared();
        let d = d2.sqrt();
        let l = to_light / d.max(1e-6);
        let cos = n.dot(l);
        if cos > 0.0 && !scene.occluded(&Ray { origin: p + 1e-3 * n, direction: l }, 1e-4, d - 0.1) {
            // The fixture's shade sends most light down: the ceiling gets a quarter of it.
            let downward = 0.25 + 0.75 * l.z.max(0.0);
            light += 0.5 * room.light_power * downward * cos / (d2 + 0.5);
        }
    }
    let mut colour = albedo * light;
    if bounce && material.mirror > 0.0 {
        let reflected = ray.direction - 2.0 * ray.direction.dot(n) * n;
        let mirror_ray = Ray { origin: p + 1e-3 * n, direction: reflected };
        let seen = match scene.cast(&mirror_ray, 1e-4, MAX_RANGE_M) {
            Some(next) => shade(scene, &mirror_ray, &next, false),
            None => Vec3::ZERO,
        };
        colour = colour.lerp(seen * material.albedo, material.mirror);
    }
    colour
}

fn to_srgb(c: Vec3) -> [u8; 3] {
    let f = |x: f32| (255.0 * x.clamp(0.0, 1.0).powf(1.0 / 2.2) + 0.5) as u8;
    [f(c.x), f(c.y), f(c.z)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::fixtures::{box_room, scene_box};
    use crate::world::scene::class;
    use crate::world::texture::{Material, Pattern};
    use glam::DVec3;

    /// A 4 x 4 x 3 m box room centred on the origin with a red wall at +x.
    fn red_wall_room() -> Scene {
        let grey = Material::new(class::WALL, Vec3::splat(0.6), Pattern::Plain, 0.5);
        let red = Material::new(class::PICTURE, Vec3::new(0.8, 0.05, 0.05), Pattern::Plain, 0.5);
        let floor = Material::new(class::FLOOR, Vec3::splat(0.4), Pattern::Plain, 0.5);
        box_room(vec![grey, red, floor], 2, 0, [1, 0, 0, 0], vec![])
    }

    #[test]
    fn pixels_see_the_expected_surfaces_at_the_expected_depth() {
        let scene = red_wall_room();
        let camera = Isometry3::from_translation(DVec3::new(0.0, 0.0, 1.5));
        let eq = Equirect::new(64, 32);
        let pano = render_panorama(&scene, &camera, eq);
        // Centre column looks along +x at the red wall 2 m away; the bottom row sees the floor 1.5 m below.
        let (c, r) = (32, 16);
        assert_eq!(pano.class_at(c, r), Some(class::PICTURE));
        let d = pano.equirect.pixel_centre_direction(c, r);
        assert!((pano.depth_at(c, r).unwrap() as f64 - 2.0 / d.x).abs() < 1e-4);
        let px = &pano.rgb[3 * (r as usize * 64 + c as usize)..][..3];
        assert!(px[0] > 2 * px[1] && px[0] > 100, "red wall renders red: {px:?}");
        assert_eq!(pano.class_at(10, 31), Some(class::FLOOR));
        assert_eq!(pano.class_at(10, 0), Some(class::WALL));
        // The seam (robot's back) sees a grey wall.
        assert_eq!(pano.class_at(0, 16), Some(class::WALL));
        assert!(pano.depth_m.iter().all(|&d| d > 0.5 && d < 4.0));
    }

    #[test]
    fn rotating_the_camera_rotates_the_image() {
        let scene = red_wall_room();
        let eq = Equirect::new(64, 32);
        let a = render_panorama(&scene, &Isometry3::from_translation(DVec3::new(0.0, 0.0, 1.5)), eq);
        // Yaw by +90 deg: the red wall (+x) is now on the camera's right, a quarter turn right of centre.
        let yawed =
            Isometry3::from_yaw_pitch_roll(std::f64::consts::FRAC_PI_2, 0.0, 0.0, DVec3::new(0.0, 0.0, 1.5));
        let b = render_panorama(&scene, &yawed, eq);
        assert_eq!(a.class_at(32, 16), Some(class::PICTURE));
        assert_eq!(b.class_at(48, 16), Some(class::PICTURE));
        assert_eq!(b.class_at(32, 16), Some(class::WALL));
    }

    /// Columns of `row` whose class is `class_id`.
    fn columns_of(pano: &Panorama, row: u32, class_id: u8) -> Vec<u32> {
        (0..pano.equirect.width).filter(|&c| pano.class_at(c, row) == Some(class_id)).collect()
    }

    #[test]
    fn rolling_shutter_bends_a_vertical_edge_by_the_turn_during_the_readout() {
        // The camera yaws at 20 rad/s and reads its rows over 25 ms: the red wall's left edge (the corner
        // at longitude +45 deg) leans by the yaw between each row's exposure.
        let scene = red_wall_room();
        let eq = Equirect::new(512, 256);
        let (rate, readout_s) = (20.0, 0.025);
        let row_time = |row: u32| ((f64::from(row) + 0.5) / 256.0 - 0.5) * readout_s;
        let pose = |row: u32| {
            Isometry3::from_yaw_pitch_roll(rate * row_time(row), 0.0, 0.0, DVec3::new(0.0, 0.0, 1.5))
        };
        let camera = Camera { pose_of_row: &pose, lens_separation_m: 0.0, gain: Vec3::ONE };
        let pano = render_camera(&scene, &camera, eq);
        // The edge seen from the row's pose: longitude 45 deg minus the yaw, where the red region (columns
        // of smaller u for larger longitude) begins.
        let edge = |row: u32| f64::from(*columns_of(&pano, row, class::PICTURE).first().unwrap());
        let expected = |row: u32| eq.phi_to_u(std::f64::consts::FRAC_PI_4 - rate * row_time(row));
        let (top, bottom) = (100, 156);
        for row in [top, 128, bottom] {
            assert!(
                (edge(row) - expected(row)).abs() <= 1.0,
                "row {row}: edge at {} not {}",
                edge(row),
                expected(row)
            );
        }
        let lean = edge(bottom) - edge(top);
        assert!(lean > 3.0 && (lean - (expected(bottom) - expected(top))).abs() <= 1.0, "lean {lean} px");
        // A global shutter keeps the edge vertical.
        let still = render_panorama(&scene, &pose(128), eq);
        let edges: Vec<u32> = [top, bottom].map(|r| columns_of(&still, r, class::PICTURE)[0]).to_vec();
        assert_eq!(edges[0], edges[1]);
    }

    /// Where a point `distance_m` from the camera centre at longitude `phi` (in the horizon) appears
    /// through a lens `lens_x_m` along the camera's x axis, stitched at `STITCH_RADIUS_M`: the longitude
    /// of the stitch sphere's point on the lens's ray to it.
    fn stitched_longitude(phi: f64, distance_m: f64, lens_x_m: f64) -> f64 {
        let p = glam::DVec2::new(phi.cos(), phi.sin()) * distance_m;
        let c = glam::DVec2::new(lens_x_m, 0.0);
        let u = (p - c).normalize();
        let r = f64::from(STITCH_RADIUS_M);
        let s = -c.dot(u) + (c.dot(u).powi(2) - c.length_squared() + r * r).sqrt();
        let q = c + s * u;
        q.y.atan2(q.x)
    }

    #[test]
    fn two_lens_centres_move_near_objects_towards_the_seams_and_leave_the_stitch_radius_alone() {
        let grey = Material::new(class::WALL, Vec3::splat(0.6), Pattern::Plain, 0.5);
        let floor = Material::new(class::FLOOR, Vec3::splat(0.4), Pattern::Plain, 0.5);
        let pole = Material::new(class::CHAIR, Vec3::new(0.1, 0.6, 0.1), Pattern::Plain, 0.5);
        let far = Material::new(class::TABLE, Vec3::new(0.6, 0.1, 0.1), Pattern::Plain, 0.5);
        // Thin poles: one 0.5 m away at longitude 80 deg (front lens), one at the stitch radius at 120 deg
        // (back lens), one 0.5 m away at -100 deg (back lens).
        let at = |phi_deg: f64, d: f64| {
            let (s, c) = phi_deg.to_radians().sin_cos();
            ((c * d) as f32, (s * d) as f32)
        };
        let post =
            |(x, y): (f32, f32), m: u16| scene_box([x - 0.01, y - 0.01, 0.0], [x + 0.01, y + 0.01, 3.0], m);
        let extra = vec![post(at(80.0, 0.5), 2), post(at(120.0, 2.0), 3), post(at(-100.0, 0.5), 2)];
        let scene = box_room(vec![grey, floor, pole, far], 1, 0, [0, 0, 0, 0], extra);
        let eq = Equirect::new(1024, 512);
        let camera = Isometry3::from_translation(DVec3::new(0.0, 0.0, 1.5));
        let separation = 0.1;
        let two = Camera { pose_of_row: &|_| camera, lens_separation_m: separation, gain: Vec3::ONE };
        let (one, two) = (render_panorama(&scene, &camera, eq), render_camera(&scene, &two, eq));
        let row = 256;
        let centre = |pano: &Panorama, class_id: u8, near_u: f64| {
            let cols: Vec<f64> = columns_of(pano, row, class_id)
                .into_iter()
                .map(|c| f64::from(c) + 0.5)
                .filter(|u| (u - near_u).abs() < 60.0)
                .collect();
            assert!(!cols.is_empty(), "class {class_id} not seen near column {near_u}");
            cols.iter().sum::<f64>() / cols.len() as f64
        };
        let half = 0.5 * separation as f64;
        for (phi_deg, d, class_id, lens) in [
            (80.0, 0.5, class::CHAIR, half),
            (-100.0, 0.5, class::CHAIR, -half),
            (120.0, 2.0, class::TABLE, -half),
        ] {
            let phi = f64::to_radians(phi_deg);
            let u0 = eq.phi_to_u(phi);
            let shift = centre(&two, class_id, u0) - centre(&one, class_id, u0);
            let expected = eq.phi_to_u(stitched_longitude(phi, d, lens)) - u0;
            assert!(
                (shift - expected).abs() <= 1.0,
                "pole at {phi_deg} deg: moved {shift} px, not {expected}"
            );
            if d < 1.0 {
                // Towards the nearer seam (longitude +-90 deg): the near poles move by several pixels.
                assert!(
                    expected.abs() > 5.0
                        && (eq.phi_to_u(phi.signum() * std::f64::consts::FRAC_PI_2) - u0).signum()
                            == expected.signum()
                );
            } else {
                assert!(shift.abs() < 0.5, "a pole at the stitch radius moved {shift} px");
            }
        }
    }

    #[test]
    fn the_gain_scales_linear_colour() {
        let scene = red_wall_room();
        let eq = Equirect::new(64, 32);
        let pose = Isometry3::from_translation(DVec3::new(0.0, 0.0, 1.5));
        let bright =
            Camera { pose_of_row: &|_| pose, lens_separation_m: 0.0, gain: Vec3::new(2.0, 2.0, 1.0) };
        let (a, b) = (render_panorama(&scene, &pose, eq), render_camera(&scene, &bright, eq));
        let linear = |x: u8| (f64::from(x) / 255.0).powf(2.2);
        let mut ratios = Vec::new();
        for (pa, pb) in a.rgb.chunks(3).zip(b.rgb.chunks(3)) {
            assert_eq!(pa[2], pb[2], "blue keeps its gain of 1");
            if (40..120).contains(&pa[1]) {
                ratios.push(linear(pb[1]) / linear(pa[1]));
            }
        }
        let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
        assert!(
            ratios.len() > 100 && (mean - 2.0).abs() < 0.05,
            "green gain {mean} over {} pixels",
            ratios.len()
        );
    }
}
