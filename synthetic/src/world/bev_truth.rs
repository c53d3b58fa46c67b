//! BEV ground truth from the scene itself at each cell's reference point: the top of the scene at the centre,
//! its class and whether the camera sees it, in the gravity-aligned `bev` frame. No rendering, no formats.

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use super::raycast::Ray;
use super::scene::Scene;
use humanoidpano::Isometry3;
use humanoidpano::bev::{BevGrid, DEFAULT_Z_CLIP_M};

/// How far (metres) a reference point may lie outside the box the camera ray hits and still count as seen
/// (f32 rounding of the stored height and of the ray).
const SEEN_TOLERANCE_M: f32 = 1e-3;

/// The BEV grid of `conventions.md` ([`BevGrid`]) and the height clip of the ground truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BevSpec {
    pub grid: BevGrid,
    /// Surfaces more than this above the camera are cut off at this height (360BEV: 0.8 m).
    pub z_clip_m: f32,
}

impl Default for BevSpec {
    fn default() -> Self {
        Self { grid: BevGrid { rows: 200, cols: 200, resolution_m: 0.05 }, z_clip_m: DEFAULT_Z_CLIP_M }
    }
}

impl BevSpec {
    pub fn cell_count(&self) -> usize {
        self.grid.cell_count()
    }
}

/// One BEV ground-truth map; buffers row-major, row 0 first.
#[derive(Clone, Debug, PartialEq)]
pub struct BevTruth {
    pub spec: BevSpec,
    /// Class of the surface at each observed cell's reference point, void (0) elsewhere.
    pub labels: Vec<u8>,
    pub observed: Vec<bool>,
    /// Height in `bev` of the top of the scene at the cell centre (at most `z_clip_m`), metres; NaN where
    /// unobserved.
    pub heights_m: Vec<f32>,
}

impl BevTruth {
    pub fn observed_count(&self) -> usize {
        self.observed.iter().filter(|&&o| o).count()
    }
}

pub use humanoidpano::bev::bev_from_pano;

/// The ground truth seen from the `bev` origin at `odom_from_bev` (a yaw and a translation; the origin is
/// the camera centre).
///
/// For each cell, with centre (x, y): the height h is the top of the scene on the vertical line through the
/// centre, cut off `z_clip_m` above the camera (inside a box that reaches above the clip, h is the clip).
/// The reference point P = (x, y, h) of `conventions.md` then lies on (or, when clipped, inside) a box. The
/// cell is observed when the camera ray towards P first hits a box holding P, i.e. the camera sees the
/// cell's top at its centre, and its label is that box's class. So every observed cell's label is the class
/// of the surface that the camera ray at its reference point hits, which is what the model's spherical
/// reference point S (Eq. 2) looks at. Sampling at the centre rather than taking the top-most panorama pixel
/// in the cell keeps that exact at object edges and makes the truth independent of the panorama size.
pub fn bev_truth(scene: &Scene, odom_from_bev: &Isometry3, spec: BevSpec) -> BevTruth {
    let grid = spec.grid;
    let n = grid.cell_count();
    let cols = (grid.cols as usize).max(1);
    let mut labels = vec![0u8; n];
    let mut observed = vec![false; n];
    let mut heights_m = vec![f32::NAN; n];
    labels
        .par_chunks_mut(cols)
        .zip(observed.par_chunks_mut(cols))
        .zip(heights_m.par_chunks_mut(cols))
        .enumerate()
        .for_each(|(row, ((labels, observed), heights))| {
            for col in 0..cols {
                if let Some((class_id, height_m)) = cell_truth(scene, odom_from_bev, &spec, row, col) {
                    labels[col] = class_id;
                    observed[col] = true;
                    heights[col] = height_m;
                }
            }
        });
    BevTruth { spec, labels, observed, heights_m }
}

/// Class and height of one cell, `None` where the camera does not see the top of the scene at its centre.
fn cell_truth(
    scene: &Scene,
    odom_from_bev: &Isometry3,
    spec: &BevSpec,
    row: usize,
    col: usize,
) -> Option<(u8, f32)> {
    let (x, y) = spec.grid.cell_centre_f64(row as f64, col as f64);
    let camera = odom_from_bev.translation;
    let centre = odom_from_bev.transform_point(DVec3::new(x, y, 0.0));
    let clip_z = camera.z + spec.z_clip_m as f64;
    let top_z = scene.top_below(centre.x as f32, centre.y as f32, clip_z as f32)?;
    // The height as recorded (f32), so that P below is the point a reader of the map reconstructs.
    let height_m = ((top_z as f64 - camera.z) as f32).min(spec.z_clip_m);
    let reference = odom_from_bev.transform_point(DVec3::new(x, y, height_m as f64));
    let towards = reference - camera;
    let ray = Ray::new(camera.as_vec3(), towards.as_vec3());
    let hit = scene.cast(&ray, 1e-4, towards.length() as f32 + 1.0)?;
    let seen = scene.boxes.get(hit.hit.box_index as usize)?.aabb;
    let p = reference.as_vec3();
    let tolerance = Vec3::splat(SEEN_TOLERANCE_M);
    let holds_p = p.cmpge(seen.min - tolerance).all() && p.cmple(seen.max + tolerance).all();
    holds_p.then_some((hit.material.class_id, height_m))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::fixtures::{box_room, scene_box};
    use crate::world::scene::class;
    use crate::world::texture::{Material, Pattern};

    #[test]
    fn bev_frame_removes_roll_and_pitch_but_keeps_yaw() {
        let odom_from_pano = Isometry3::from_yaw_pitch_roll(0.7, 0.05, -0.04, DVec3::new(1.0, 2.0, 1.5));
        let bev_from_pano = bev_from_pano(&odom_from_pano);
        assert!(bev_from_pano.translation.length() < 1e-12);
        let (yaw, pitch, roll) = bev_from_pano.yaw_pitch_roll();
        assert!(yaw.abs() < 1e-12 && (pitch - 0.05).abs() < 1e-12 && (roll + 0.04).abs() < 1e-12);
    }

    /// A 4 x 4 x 3 m room (walls 2.0 ..= 2.1 m from the centre) with a solid 0.75 m table at x 0.5 ..= 1.0.
    fn room_with_table() -> Scene {
        let m = |class_id| Material::new(class_id, Vec3::splat(0.5), Pattern::Plain, 0.5);
        let materials = vec![m(class::FLOOR), m(class::CEILING), m(class::WALL), m(class::TABLE)];
        let table = scene_box([0.5, -0.25, 0.0], [1.0, 0.25, 0.75], 3);
        box_room(materials, 0, 1, [2; 4], vec![table])
    }

    /// 44 x 44 cells of 0.1 m: centres at +-0.05, +-0.15, ..., +-2.15 m.
    fn spec(z_clip_m: f32) -> BevSpec {
        BevSpec { grid: BevGrid { rows: 44, cols: 44, resolution_m: 0.1 }, z_clip_m }
    }

    /// The cell whose centre is (x, y) in `bev`.
    fn at(truth: &BevTruth, x: f32, y: f32) -> (bool, u8, f32) {
        let (r, c) = truth.spec.grid.cell_at(x, y).unwrap();
        let i = truth.spec.grid.index(r, c);
        (truth.observed[i], truth.labels[i], truth.heights_m[i])
    }

    #[test]
    fn cells_hold_the_top_surface_the_camera_sees_at_their_centre() {
        let scene = room_with_table();
        let odom_from_bev = Isometry3::from_translation(DVec3::new(0.0, 0.0, 1.5));
        let truth = bev_truth(&scene, &odom_from_bev, spec(0.8));
        let close = |a: f32, b: f32| (a - b).abs() < 1e-6;
        // Floor in front of the table, the table top, the wall cut off at the clip.
        let (seen, label, h) = at(&truth, 0.25, 0.05);
        assert!(seen && label == class::FLOOR && close(h, -1.5), "{label} {h}");
        let (seen, label, h) = at(&truth, 0.75, -0.15);
        assert!(seen && label == class::TABLE && close(h, -0.75), "{label} {h}");
        let (seen, label, h) = at(&truth, -2.05, 0.35);
        assert!(seen && label == class::WALL && close(h, 0.8), "{label} {h}");
        // Floor hidden behind the table (seen from 1.5 m over a 0.75 m edge at 1 m: hidden up to 2 m).
        assert!(!at(&truth, 1.45, 0.05).0 && !at(&truth, 1.85, -0.05).0);
        assert!(at(&truth, 1.45, 1.05).0, "beside the table the floor is seen");
        // Outside the walls nothing is below the cell.
        assert!(!at(&truth, 2.15, 0.05).0 && !at(&truth, -0.05, -2.15).0);
        for i in 0..truth.spec.cell_count() {
            assert_eq!(truth.observed[i], !truth.heights_m[i].is_nan());
            if !truth.observed[i] {
                assert_eq!(truth.labels[i], 0);
            }
        }
        // Every observed cell: the camera ray at its reference point hits a surface of its class.
        let grid = truth.spec.grid;
        for (i, _) in truth.observed.iter().enumerate().filter(|(_, o)| **o) {
            let (r, c) = grid.cell_of_index(i).unwrap();
            let (x, y) = grid.cell_centre_f64(r as f64, c as f64);
            let p = odom_from_bev.transform_point(DVec3::new(x, y, truth.heights_m[i] as f64));
            let towards = p - odom_from_bev.translation;
            let ray = Ray::new(odom_from_bev.translation.as_vec3(), towards.as_vec3());
            let hit = scene.cast(&ray, 1e-4, 50.0).unwrap();
            assert_eq!(hit.material.class_id, truth.labels[i], "cell ({r}, {c})");
        }
    }

    #[test]
    fn the_clip_cuts_tall_boxes_and_yaw_turns_the_grid() {
        let scene = room_with_table();
        // Clip 1.2 m below a 1.5 m camera (0.3 m above the floor): the table is cut at the clip.
        let low = bev_truth(&scene, &Isometry3::from_translation(DVec3::new(0.0, 0.0, 1.5)), spec(-1.2));
        let (seen, label, h) = at(&low, 0.75, 0.05);
        assert!(seen && label == class::TABLE && (h + 1.2).abs() < 1e-6, "{label} {h}");
        assert!(low.heights_m.iter().filter(|h| !h.is_nan()).all(|&h| h <= -1.2));
        // Facing +y (yaw 90 deg), forward (+x in bev) is +y in the room: the table is now on the right.
        let yawed =
            Isometry3::from_yaw_pitch_roll(std::f64::consts::FRAC_PI_2, 0.0, 0.0, DVec3::new(0.0, 0.0, 1.5));
        let turned = bev_truth(&scene, &yawed, spec(0.8));
        assert_eq!(at(&turned, 0.05, -0.75).1, class::TABLE);
        assert_eq!(at(&turned, 0.75, 0.05).1, class::FLOOR);
    }
}
