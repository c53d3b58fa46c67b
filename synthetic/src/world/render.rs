//! The panorama renderer: an equirectangular RGB image with simple lighting (room lamps, shadows, one
//! mirror bounce), its depth and its class image, ray cast in parallel rows. No image encoding.

use glam::{Mat3, Vec3};
use rayon::prelude::*;

use super::raycast::Ray;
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
    /// Range from the camera centre along the pixel's ray, metres; 0 where nothing was hit.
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

/// Renders what a camera at `odom_from_pano` sees (all pixels at one instant).
pub fn render_panorama(scene: &Scene, odom_from_pano: &Isometry3, equirect: Equirect) -> Panorama {
    let (w, h) = (equirect.width as usize, equirect.height as usize);
    let rotation = Mat3::from_quat(odom_from_pano.rotation.as_quat());
    let origin = odom_from_pano.translation.as_vec3();
    // Longitude of every column, shared by all rows.
    let columns: Vec<(f32, f32)> = (0..w)
        .map(|i| {
            let phi = equirect.u_to_phi(i as f64 + 0.5);
            let (s, c) = phi.sin_cos();
            (s as f32, c as f32)
        })
        .collect();
    let mut rgb = vec![0u8; 3 * w * h];
    let mut depth_m = vec![0f32; w * h];
    let mut class_ids = vec![0u8; w * h];
    rgb.par_chunks_mut(3 * w.max(1))
        .zip(depth_m.par_chunks_mut(w.max(1)))
        .zip(class_ids.par_chunks_mut(w.max(1)))
        .enumerate()
        .for_each(|(row, ((rgb_row, depth_row), class_row))| {
            let lat = equirect.v_to_lat(row as f64 + 0.5);
            let (sl, cl) = (lat.sin() as f32, lat.cos() as f32);
            for (i, &(sp, cp)) in columns.iter().enumerate() {
                let direction = rotation * Vec3::new(cl * cp, cl * sp, sl);
                let ray = Ray { origin, direction };
                let (colour, depth, class_id) = match scene.cast(&ray, 1e-3, MAX_RANGE_M) {
                    Some(hit) => (shade(scene, &ray, &hit, true), hit.hit.distance_m, hit.material.class_id),
                    None => (Vec3::ZERO, 0.0, 0),
                };
                let srgb = to_srgb(colour);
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
    use crate::world::fixtures::box_room;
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
}
