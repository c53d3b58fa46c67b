//! The humanoid's walk: a collision-free tour through the rooms (grid A*, string pulling, corner
//! smoothing) followed at about 1 m/s with gait sway and bob. Owns `odom_from_base` only; no sensors.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use glam::{DVec2, DVec3, Vec2};
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;

use super::SynthError;
use super::scene::{Rect, Scene};
use humanoidpano::Isometry3;

/// Grid cell size of the planner, metres.
const CELL_M: f32 = 0.1;
/// Clearance the planner keeps from obstacles (body half-width plus margin), metres.
const PLAN_CLEARANCE_M: f32 = 0.4;
/// Clearance every point of the final path keeps, metres.
pub const SAFE_CLEARANCE_M: f32 = 0.3;
/// Spacing of the stored path samples, metres.
const SAMPLE_M: f64 = 0.02;

/// Gait of the walker: periodic motion of the torso on top of the path.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gait {
    /// Steps per second.
    pub step_hz: f64,
    /// Height of `base_link` above the floor, metres.
    pub torso_height_m: f64,
    /// Vertical bob amplitude (once per step), metres.
    pub bob_m: f64,
    /// Lateral sway amplitude (once per stride), metres.
    pub sway_m: f64,
    /// Roll sway amplitude (once per stride), radians.
    pub roll_rad: f64,
    /// Pitch nod amplitude (once per step), radians.
    pub pitch_rad: f64,
    /// Torso twist amplitude (once per stride), radians.
    pub yaw_rad: f64,
}

impl Gait {
    fn generate(rng: &mut ChaCha8Rng) -> Self {
        Self {
            step_hz: rng.random_range(1.7..2.0),
            torso_height_m: 1.0,
            bob_m: rng.random_range(0.015..0.025),
            sway_m: rng.random_range(0.015..0.03),
            roll_rad: rng.random_range(1.5f64..3.0).to_radians(),
            pitch_rad: rng.random_range(1.0f64..2.5).to_radians(),
            yaw_rad: rng.random_range(0.5f64..1.5).to_radians(),
        }
    }
}

/// A planned walk: the smoothed floor path and the gait on it.
#[derive(Clone, Debug)]
pub struct Walk {
    /// Path samples every `SAMPLE_M` metres of arc length, `odom` x/y.
    samples: Vec<DVec2>,
    /// Heading (yaw of travel) at each sample, radians, unwrapped.
    headings: Vec<f64>,
    pub speed_mps: f64,
    pub gait: Gait,
}

impl Walk {
    /// Plans a tour of at least `length_m` metres through `scene`.
    pub fn plan(scene: &Scene, rng: &mut ChaCha8Rng, length_m: f64) -> Result<Self, SynthError> {
        let gait = Gait::generate(rng);
        let speed_mps = rng.random_range(0.9..1.1);
        let mut planner = Grid::new(scene, PLAN_CLEARANCE_M);
        keep_largest_region(&mut planner);
        let safe = Grid::new(scene, SAFE_CLEARANCE_M);
        // Corner rounding shortens the tour a little: plan 10 % more.
        let legs = tour(scene, &planner, rng, 1.1 * length_m + 2.0)?;
        let mut corners: Vec<DVec2> = Vec::new();
        for leg in &legs {
            let skip = usize::from(!corners.is_empty());
            corners.extend_from_slice(&leg[skip.min(leg.len())..]);
        }
        // Round the corners as much as the safe clearance allows.
        let mut path = corners.clone();
        for iterations in (0..=3).rev() {
            let candidate = chaikin(&corners, iterations);
            if polyline_free(&safe, &candidate) {
                path = candidate;
                break;
            }
        }
        let samples = resample(&path, SAMPLE_M);
        if samples.len() < 2 {
            return Err(SynthError::NoWalk { reason: "the planned path is empty".into() });
        }
        let headings = headings(&samples);
        Ok(Self { samples, headings, speed_mps, gait })
    }

    /// Arc length of the path, metres.
    pub fn length_m(&self) -> f64 {
        (self.samples.len() - 1) as f64 * SAMPLE_M
    }

    /// Floor position and heading of travel after `t_s` seconds (clamped to the path).
    pub fn path_pose(&self, t_s: f64) -> (DVec2, f64) {
        let s = (self.speed_mps * t_s.max(0.0)) / SAMPLE_M;
        let last = self.samples.len() - 1;
        let i = (s.floor() as usize).min(last);
        let j = (i + 1).min(last);
        let f = (s - i as f64).clamp(0.0, 1.0);
        let position = self.samples[i].lerp(self.samples[j], f);
        let heading = self.headings[i] + (self.headings[j] - self.headings[i]) * f;
        (position, heading)
    }

    /// The torso pose `odom_from_base` at `t_s` seconds after the start of the walk.
    pub fn odom_from_base(&self, t_s: f64) -> Isometry3 {
        let (position, heading) = self.path_pose(t_s);
        let g = &self.gait;
        let phase = std::f64::consts::TAU * g.step_hz * t_s.max(0.0);
        let stride = 0.5 * phase;
        let left = DVec2::new(-heading.sin(), heading.cos());
        let xy = position + g.sway_m * stride.sin() * left;
        let z = g.torso_height_m + g.bob_m * phase.cos();
        let yaw = heading + g.yaw_rad * (stride + 1.0).sin();
        let pitch = g.pitch_rad * (phase + 0.5).sin();
        let roll = g.roll_rad * stride.sin();
        Isometry3::from_yaw_pitch_roll(yaw, pitch, roll, DVec3::new(xy.x, xy.y, z))
    }

    /// Every stored sample of the floor path (for tests and plots).
    pub fn samples(&self) -> &[DVec2] {
        &self.samples
    }
}

/// Occupancy grid over the building: a cell is blocked when its centre is within `clearance` of a body
/// obstacle or outside every room.
struct Grid {
    origin: Vec2,
    cols: usize,
    rows: usize,
    blocked: Vec<bool>,
}

/// Marks the free cells not 4-connected to the largest free region as blocked, so that every free cell
/// is reachable from every other (pockets behind furniture never become targets).
fn keep_largest_region(grid: &mut Grid) {
    let n = grid.blocked.len();
    let mut label = vec![u32::MAX; n];
    let mut sizes = Vec::new();
    for seed in 0..n {
        if grid.blocked[seed] || label[seed] != u32::MAX {
            continue;
        }
        let id = sizes.len() as u32;
        let mut stack = vec![seed];
        label[seed] = id;
        let mut size = 0usize;
        while let Some(i) = stack.pop() {
            size += 1;
            let (c, r) = (i % grid.cols, i / grid.cols);
            let mut visit = |j: usize| {
                if !grid.blocked[j] && label[j] == u32::MAX {
                    label[j] = id;
                    stack.push(j);
                }
            };
            if c > 0 {
                visit(i - 1);
            }
            if c + 1 < grid.cols {
                visit(i + 1);
            }
            if r > 0 {
                visit(i - grid.cols);
            }
            if r + 1 < grid.rows {
                visit(i + grid.cols);
            }
        }
        sizes.push(size);
    }
    let Some(main) = (0..sizes.len()).max_by_key(|&k| (sizes[k], std::cmp::Reverse(k))) else { return };
    for i in 0..n {
        if label[i] != main as u32 {
            grid.blocked[i] = true;
        }
    }
}

impl Grid {
    fn new(scene: &Scene, clearance: f32) -> Self {
        let footprint = scene.footprint().expand(0.5);
        let cols = (footprint.size().x / CELL_M).ceil() as usize + 1;
        let rows = (footprint.size().y / CELL_M).ceil() as usize + 1;
        let origin = footprint.min;
        let mut blocked = vec![true; cols * rows];
        let mut grid = Self { origin, cols, rows, blocked: Vec::new() };
        for room in &scene.rooms {
            grid.for_cells(&room.rect, |i, _| blocked[i] = false);
        }
        for obstacle in scene.body_obstacles() {
            let rect = Rect::new(obstacle.min.truncate(), obstacle.max.truncate());
            grid.for_cells(&rect.expand(clearance), |i, c| {
                if rect.distance(c) < clearance {
                    blocked[i] = true;
                }
            });
        }
        grid.blocked = blocked;
        grid
    }

    fn centre(&self, i: usize) -> Vec2 {
        self.origin + CELL_M * Vec2::new((i % self.cols) as f32 + 0.5, (i / self.cols) as f32 + 0.5)
    }

    fn cell_of(&self, p: Vec2) -> Option<usize> {
        let q = (p - self.origin) / CELL_M;
        if q.x < 0.0 || q.y < 0.0 {
            return None;
        }
        let (c, r) = (q.x as usize, q.y as usize);
        (c < self.cols && r < self.rows).then_some(r * self.cols + c)
    }

    fn free(&self, p: Vec2) -> bool {
        self.cell_of(p).is_some_and(|i| !self.blocked[i])
    }

    fn for_cells(&self, rect: &Rect, mut f: impl FnMut(usize, Vec2)) {
        let lo = ((rect.min - self.origin) / CELL_M).floor().max(Vec2::ZERO);
        let hi = ((rect.max - self.origin) / CELL_M).ceil();
        let (c0, r0) = (lo.x as usize, lo.y as usize);
        let (c1, r1) = ((hi.x as usize).min(self.cols), (hi.y as usize).min(self.rows));
        for r in r0..r1 {
            for c in c0..c1 {
                let i = r * self.cols + c;
                let centre = self.centre(i);
                if rect.contains(centre) {
                    f(i, centre);
                }
            }
        }
    }

    /// 8-connected A* (no corner cutting), integer costs so that ties break the same way every run.
    fn astar(&self, start: usize, goal: usize) -> Option<Vec<usize>> {
        if self.blocked[start] || self.blocked[goal] {
            return None;
        }
        let n = self.blocked.len();
        let (gc, gr) = ((goal % self.cols) as i64, (goal / self.cols) as i64);
        let h = |i: usize| {
            let dx = ((i % self.cols) as i64 - gc).unsigned_abs();
            let dy = ((i / self.cols) as i64 - gr).unsigned_abs();
            (10 * dx.max(dy) + 4 * dx.min(dy)) as u32
        };
        let mut cost = vec![u32::MAX; n];
        let mut came = vec![usize::MAX; n];
        let mut open = BinaryHeap::new();
        cost[start] = 0;
        open.push(Reverse((h(start), start)));
        while let Some(Reverse((_, i))) = open.pop() {
            if i == goal {
                let mut path = vec![goal];
                let mut k = goal;
                while k != start {
                    k = came[k];
                    path.push(k);
                }
                path.reverse();
                return Some(path);
            }
            let (c, r) = ((i % self.cols) as i64, (i / self.cols) as i64);
            for (dc, dr) in [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)] {
                let (nc, nr) = (c + dc, r + dr);
                if nc < 0 || nr < 0 || nc >= self.cols as i64 || nr >= self.rows as i64 {
                    continue;
                }
                let j = nr as usize * self.cols + nc as usize;
                if self.blocked[j] {
                    continue;
                }
                if dc != 0 && dr != 0 {
                    let a = r as usize * self.cols + nc as usize;
                    let b = nr as usize * self.cols + c as usize;
                    if self.blocked[a] || self.blocked[b] {
                        continue;
                    }
                }
                let step = if dc != 0 && dr != 0 { 14 } else { 10 };
                let next = cost[i].saturating_add(step);
                if next < cost[j] {
                    cost[j] = next;
                    came[j] = i;
                    open.push(Reverse((next + h(j), j)));
                }
            }
        }
        None
    }

    /// A free cell of `rect` near `target` (the nearest of the candidates that are free).
    fn free_cell_near(&self, rect: &Rect, target: Vec2) -> Option<usize> {
        let mut best: Option<(f32, usize)> = None;
        self.for_cells(rect, |i, c| {
            if !self.blocked[i] {
                let d = c.distance_squared(target);
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, i));
                }
            }
        });
        best.map(|(_, i)| i)
    }
}

/// The legs of a tour, each string-pulled on its own (a later leg may come back into sight of an earlier
/// one and must not be shortcut): start in the largest room, then walk from room to room through doors, now and
/// then stopping at another spot of the same room, until the tour is `length_m` long.
fn tour(
    scene: &Scene,
    grid: &Grid,
    rng: &mut ChaCha8Rng,
    length_m: f64,
) -> Result<Vec<Vec<DVec2>>, SynthError> {
    let rooms = &scene.rooms;
    let mut by_area: Vec<usize> = (0..rooms.len()).collect();
    by_area.sort_by(|&a, &b| rooms[b].rect.area().total_cmp(&rooms[a].rect.area()).then(a.cmp(&b)));
    let (start_room, start) = by_area
        .iter()
        .find_map(|&r| grid.free_cell_near(&rooms[r].interior, rooms[r].interior.centre()).map(|c| (r, c)))
        .ok_or_else(|| SynthError::NoWalk { reason: "no free floor in any room".into() })?;
    let mut legs: Vec<Vec<DVec2>> = Vec::new();
    let mut here = start;
    let mut length = 0.0f64;
    let (mut current, mut previous) = (start_room, usize::MAX);
    let mut failures = 0;
    while length < length_m {
        if failures > 50 {
            return Err(SynthError::NoWalk { reason: "no reachable target rooms".into() });
        }
        let mut neighbours: Vec<usize> = scene
            .doors
            .iter()
            .filter_map(|d| match d.rooms {
                [a, b] if a == current => Some(b),
                [a, b] if b == current => Some(a),
                _ => None,
            })
            .collect();
        neighbours.sort_unstable();
        neighbours.dedup();
        if neighbours.len() > 1 {
            neighbours.retain(|&r| r != previous);
        }
        let stay = neighbours.is_empty() || rng.random::<f32>() < 0.3;
        let next = if stay { current } else { neighbours[rng.random_range(0..neighbours.len())] };
        let interior = rooms[next].interior.expand(-0.2);
        let size = interior.size();
        let spot = interior.min + Vec2::new(rng.random::<f32>() * size.x, rng.random::<f32>() * size.y);
        let path = grid.free_cell_near(&interior, spot).and_then(|goal| grid.astar(here, goal));
        match path {
            Some(path) if path.len() > 5 => {
                here = *path.last().unwrap_or(&here);
                let pulled = string_pull(grid, &path);
                length += pulled.windows(2).map(|w| w[0].distance(w[1])).sum::<f64>();
                legs.push(pulled);
                if next != current {
                    previous = current;
                    current = next;
                }
                failures = 0;
            }
            _ => failures += 1,
        }
    }
    Ok(legs)
}

fn line_free(grid: &Grid, a: Vec2, b: Vec2) -> bool {
    let steps = (a.distance(b) / (0.5 * CELL_M)).ceil().max(1.0) as usize;
    (0..=steps).all(|k| grid.free(a.lerp(b, k as f32 / steps as f32)))
}

/// Keeps only the corners of a cell path: from each corner, the farthest later cell still in sight.
fn string_pull(grid: &Grid, cells: &[usize]) -> Vec<DVec2> {
    let points: Vec<Vec2> = cells.iter().map(|&i| grid.centre(i)).collect();
    let mut out = vec![points[0]];
    let mut i = 0;
    while i + 1 < points.len() {
        let mut best = i + 1;
        for j in (i + 2..points.len().min(i + 200)).rev() {
            if line_free(grid, points[i], points[j]) {
                best = j;
                break;
            }
        }
        out.push(points[best]);
        i = best;
    }
    out.dedup_by(|a, b| a.distance(*b) < 1e-4);
    out.into_iter().map(|p| p.as_dvec2()).collect()
}

fn chaikin(points: &[DVec2], iterations: usize) -> Vec<DVec2> {
    let mut p = points.to_vec();
    for _ in 0..iterations {
        if p.len() < 3 {
            break;
        }
        let mut q = vec![p[0]];
        for w in p.windows(2) {
            q.push(w[0].lerp(w[1], 0.25));
            q.push(w[0].lerp(w[1], 0.75));
        }
        q.push(p[p.len() - 1]);
        p = q;
    }
    p
}

fn polyline_free(grid: &Grid, points: &[DVec2]) -> bool {
    points.windows(2).all(|w| line_free(grid, w[0].as_vec2(), w[1].as_vec2()))
}

fn resample(points: &[DVec2], step: f64) -> Vec<DVec2> {
    let mut out = Vec::new();
    let mut carry = 0.0;
    for w in points.windows(2) {
        let len = w[0].distance(w[1]);
        let mut s = carry;
        while s < len {
            out.push(w[0].lerp(w[1], s / len));
            s += step;
        }
        carry = s - len;
    }
    if let Some(&last) = points.last() {
        out.push(last);
    }
    out
}

/// Heading of travel at every sample from a centred difference over +-0.4 m, unwrapped.
fn headings(samples: &[DVec2]) -> Vec<f64> {
    let half = (0.4 / SAMPLE_M) as usize;
    let last = samples.len() - 1;
    let mut out: Vec<f64> = Vec::with_capacity(samples.len());
    for i in 0..samples.len() {
        let a = samples[i.saturating_sub(half)];
        let b = samples[(i + half).min(last)];
        let d = b - a;
        let raw =
            if d.length_squared() > 1e-12 { d.y.atan2(d.x) } else { out.last().copied().unwrap_or(0.0) };
        let h = match out.last() {
            Some(&prev) => prev + wrap_pi(raw - prev),
            None => raw,
        };
        out.push(h);
    }
    out
}

fn wrap_pi(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    a - t * ((a + std::f64::consts::PI) / t).floor()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng as _;

    fn walk(seed: u64, length_m: f64) -> (Scene, Walk) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let scene = Scene::generate(&mut rng);
        let walk = Walk::plan(&scene, &mut rng, length_m).unwrap();
        (scene, walk)
    }

    #[test]
    fn the_walk_is_collision_free_and_visits_rooms() {
        for seed in 0..8 {
            let (scene, walk) = walk(seed, 25.0);
            assert!(walk.length_m() >= 25.0, "seed {seed}: {} m", walk.length_m());
            let obstacles: Vec<Rect> =
                scene.body_obstacles().map(|b| Rect::new(b.min.truncate(), b.max.truncate())).collect();
            let mut rooms = Vec::new();
            for p in walk.samples() {
                let p = p.as_vec2();
                let d = obstacles.iter().map(|r| r.distance(p)).fold(f32::INFINITY, f32::min);
                assert!(d > 0.25, "seed {seed}: path point {p} is {d} m from an obstacle");
                let room = scene.room_at(p).unwrap();
                if rooms.last() != Some(&room) {
                    rooms.push(room);
                }
            }
            assert!(rooms.len() >= 2, "seed {seed}: the walk stays in one room");
        }
    }

    #[test]
    fn gait_moves_at_about_one_metre_per_second_with_small_sway() {
        let (_, walk) = walk(2, 20.0);
        let (a, _) = walk.path_pose(2.0);
        let (b, _) = walk.path_pose(12.0);
        let path_speed = walk.speed_mps;
        assert!((0.9..=1.1).contains(&path_speed));
        assert!(a.distance(b) <= 10.0 * path_speed + 1e-6);
        let mut max_roll = 0.0f64;
        let mut max_pitch = 0.0f64;
        let (mut z_lo, mut z_hi) = (f64::MAX, f64::MIN);
        for k in 0..1000 {
            let pose = walk.odom_from_base(k as f64 * 0.01);
            let (_, pitch, roll) = pose.yaw_pitch_roll();
            max_roll = max_roll.max(roll.abs());
            max_pitch = max_pitch.max(pitch.abs());
            z_lo = z_lo.min(pose.translation.z);
            z_hi = z_hi.max(pose.translation.z);
        }
        assert!(max_roll.to_degrees() > 1.0 && max_roll.to_degrees() < 5.0, "roll {}", max_roll.to_degrees());
        assert!(max_pitch.to_degrees() > 0.5 && max_pitch.to_degrees() < 5.0);
        assert!(z_hi - z_lo > 0.02 && z_hi - z_lo < 0.06, "bob {}", z_hi - z_lo);
        // Heading follows the direction of travel.
        let (p0, h0) = walk.path_pose(5.0);
        let (p1, _) = walk.path_pose(5.05);
        let d = p1 - p0;
        assert!(wrap_pi(d.y.atan2(d.x) - h0).abs() < 0.35);
    }

    #[test]
    fn planning_is_deterministic() {
        let (_, a) = walk(9, 15.0);
        let (_, b) = walk(9, 15.0);
        assert_eq!(a.samples(), b.samples());
        assert_eq!(a.odom_from_base(3.3), b.odom_from_base(3.3));
    }
}
