//! Ray casting against axis-aligned boxes: a flattened bounding-volume hierarchy, nearest and any hit.
//! Owns intersection only; materials, shading, sensors and scene generation live in the sibling modules.

use glam::Vec3;

/// An axis-aligned box, metres, in the scene's `odom` frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: Vec3,
    pub max: Vec3,
}

impl Aabb {
    pub const EMPTY: Self = Self { min: Vec3::splat(f32::INFINITY), max: Vec3::splat(f32::NEG_INFINITY) };

    /// The box spanned by two corners in any order.
    pub fn from_corners(a: Vec3, b: Vec3) -> Self {
        Self { min: a.min(b), max: a.max(b) }
    }

    pub fn union(&self, other: &Self) -> Self {
        Self { min: self.min.min(other.min), max: self.max.max(other.max) }
    }

    pub fn centre(&self) -> Vec3 {
        0.5 * (self.min + self.max)
    }

    pub fn size(&self) -> Vec3 {
        self.max - self.min
    }

    pub fn is_valid(&self) -> bool {
        self.min.is_finite() && self.max.is_finite() && self.min.cmplt(self.max).all()
    }

    /// Whether `point` lies inside the box or on its surface.
    pub fn contains(&self, point: Vec3) -> bool {
        point.cmpge(self.min).all() && point.cmple(self.max).all()
    }

    /// Euclidean distance from `point` to the box's surface (zero on it; inside, the distance to the
    /// nearest face).
    pub fn distance_to_surface(&self, point: Vec3) -> f32 {
        let outside = (self.min - point).max(point - self.max).max(Vec3::ZERO);
        if outside != Vec3::ZERO {
            return outside.length();
        }
        let inside = (point - self.min).min(self.max - point);
        inside.min_element()
    }

    /// Entry distance of the ray along `direction` (with `inv_direction` = 1 / direction) and the axis of
    /// the entered face, `None` if the ray misses, starts inside, or enters outside (t_min, t_max).
    #[inline]
    fn entry(&self, origin: Vec3, inv_direction: Vec3, t_min: f32, t_max: f32) -> Option<(f32, usize)> {
        let t0 = (self.min - origin) * inv_direction;
        let t1 = (self.max - origin) * inv_direction;
        let near = t0.min(t1);
        let far = t0.max(t1);
        let (t_near, axis) = if near.x >= near.y && near.x >= near.z {
            (near.x, 0)
        } else if near.y >= near.z {
            (near.y, 1)
        } else {
            (near.z, 2)
        };
        let t_far = far.min_element();
        (t_near <= t_far && t_near > t_min && t_near < t_max).then_some((t_near, axis))
    }

    /// Whether the ray's segment (t_min, t_max) overlaps the box (slab test for BVH nodes).
    #[inline]
    fn overlaps(&self, origin: Vec3, inv_direction: Vec3, t_min: f32, t_max: f32) -> Option<f32> {
        let t0 = (self.min - origin) * inv_direction;
        let t1 = (self.max - origin) * inv_direction;
        let t_near = t0.min(t1).max_element().max(t_min);
        let t_far = t0.max(t1).min_element().min(t_max);
        (t_near <= t_far).then_some(t_near)
    }
}

/// A ray from `origin` along unit `direction`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    pub origin: Vec3,
    pub direction: Vec3,
}

impl Ray {
    pub fn new(origin: Vec3, direction: Vec3) -> Self {
        Self { origin, direction: direction.normalize_or_zero() }
    }

    pub fn at(&self, distance_m: f32) -> Vec3 {
        self.origin + distance_m * self.direction
    }
}

/// The nearest surface a ray enters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub distance_m: f32,
    pub point: Vec3,
    /// Outward normal of the entered face (an axis vector).
    pub normal: Vec3,
    /// Index of the box in the list the hierarchy was built from.
    pub box_index: u32,
}

#[derive(Clone, Copy, Debug)]
struct Node {
    bounds: Aabb,
    /// Leaf: first index into `order`; inner: index of the right child (the left one is next).
    first_or_right: u32,
    /// Leaf: number of boxes (> 0); inner: 0.
    count: u32,
}

const LEAF_SIZE: usize = 4;
const STACK_DEPTH: usize = 64;

/// A bounding-volume hierarchy over a fixed list of boxes (median split on the longest centroid axis).
#[derive(Clone, Debug, Default)]
pub struct Bvh {
    boxes: Vec<Aabb>,
    nodes: Vec<Node>,
    order: Vec<u32>,
}

impl Bvh {
    /// Builds the hierarchy; invalid (empty or non-finite) boxes are kept in the list but never hit.
    pub fn new(boxes: Vec<Aabb>) -> Self {
        let mut order: Vec<u32> = (0..boxes.len() as u32).filter(|&i| boxes[i as usize].is_valid()).collect();
        let mut nodes = Vec::with_capacity(2 * order.len() / LEAF_SIZE + 1);
        if !order.is_empty() {
            let len = order.len();
            build(&boxes, &mut order, 0, len, &mut nodes, 0);
        }
        Self { boxes, nodes, order }
    }

    pub fn boxes(&self) -> &[Aabb] {
        &self.boxes
    }

    /// The nearest box surface the ray enters at a distance in (t_min, t_max).
    pub fn cast(&self, ray: &Ray, t_min: f32, t_max: f32) -> Option<Hit> {
        let inv = ray.direction.recip();
        let mut best: Option<(f32, usize, u32)> = None;
        let mut limit = t_max;
        self.traverse(ray, inv, t_min, &mut limit, |index, t, axis| {
            best = Some((t, axis, index));
            false
        });
        best.map(|(t, axis, index)| {
            let mut normal = Vec3::ZERO;
            normal[axis] = -ray.direction[axis].signum();
            Hit { distance_m: t, point: ray.at(t), normal, box_index: index }
        })
    }

    /// Whether any box surface is entered at a distance in (t_min, t_max) (shadow rays).
    pub fn occluded(&self, ray: &Ray, t_min: f32, t_max: f32) -> bool {
        let inv = ray.direction.recip();
        let mut found = false;
        let mut limit = t_max;
        self.traverse(ray, inv, t_min, &mut limit, |_, _, _| {
            found = true;
            true
        });
        found
    }

    /// Whether `point` lies inside (or on) any box.
    pub fn contains(&self, point: Vec3) -> bool {
        if self.nodes.is_empty() {
            return false;
        }
        let mut stack = [0u32; STACK_DEPTH];
        let mut depth = 1;
        while depth > 0 {
            depth -= 1;
            let index = stack[depth];
            let node = &self.nodes[index as usize];
            if !node.bounds.contains(point) {
                continue;
            }
            if node.count > 0 {
                let first = node.first_or_right as usize;
                let leaf = &self.order[first..first + node.count as usize];
                if leaf.iter().any(|&i| self.boxes[i as usize].contains(point)) {
                    return true;
                }
                continue;
            }
            for child in [index + 1, node.first_or_right] {
                if depth < STACK_DEPTH {
                    stack[depth] = child;
                    depth += 1;
                }
            }
        }
        false
    }

    /// Visits entered boxes nearer than `limit` (which shrinks to each hit); `on_hit` returns true to stop.
    #[inline]
    fn traverse(
        &self,
        ray: &Ray,
        inv: Vec3,
        t_min: f32,
        limit: &mut f32,
        mut on_hit: impl FnMut(u32, f32, usize) -> bool,
    ) {
        if self.nodes.is_empty() {
            return;
        }
        let mut stack = [0u32; STACK_DEPTH];
        let mut depth = 1;
        while depth > 0 {
            depth -= 1;
            let node = &self.nodes[stack[depth] as usize];
            if node.bounds.overlaps(ray.origin, inv, t_min, *limit).is_none() {
                continue;
            }
            if node.count > 0 {
                let first = node.first_or_right as usize;
                for &index in &self.order[first..first + node.count as usize] {
                    if let Some((t, axis)) = self.boxes[index as usize].entry(ray.origin, inv, t_min, *limit)
                    {
                        *limit = t;
                        if on_hit(index, t, axis) {
                            return;
                        }
                    }
                }
                continue;
            }
            let left = stack[depth] + 1;
            let right = node.first_or_right;
            let t_left = self.nodes[left as usize].bounds.overlaps(ray.origin, inv, t_min, *limit);
            let t_right = self.nodes[right as usize].bounds.overlaps(ray.origin, inv, t_min, *limit);
            // Push the farther child first so that the nearer one is visited first and shrinks `limit`.
            let (first, second) = match (t_left, t_right) {
                (Some(a), Some(b)) if a <= b => (Some(right), Some(left)),
                (Some(_), Some(_)) => (Some(left), Some(right)),
                (Some(_), None) => (None, Some(left)),
                (None, Some(_)) => (None, Some(right)),
                (None, None) => (None, None),
            };
            for child in [first, second].into_iter().flatten() {
                if depth < STACK_DEPTH {
                    stack[depth] = child;
                    depth += 1;
                }
            }
        }
    }
}

fn build(boxes: &[Aabb], order: &mut [u32], start: usize, end: usize, nodes: &mut Vec<Node>, depth: usize) {
    let slice = &mut order[start..end];
    let bounds = slice.iter().fold(Aabb::EMPTY, |acc, &i| acc.union(&boxes[i as usize]));
    let node_index = nodes.len();
    nodes.push(Node { bounds, first_or_right: start as u32, count: slice.len() as u32 });
    // Depth is bounded by log2 of the box count for a median split; the cap keeps the stack in range.
    if slice.len() <= LEAF_SIZE || depth + 2 >= STACK_DEPTH {
        return;
    }
    let centroids = slice.iter().fold(Aabb::EMPTY, |acc, &i| {
        let c = boxes[i as usize].centre();
        acc.union(&Aabb { min: c, max: c })
    });
    let extent = centroids.size();
    let axis = if extent.x >= extent.y && extent.x >= extent.z {
        0
    } else if extent.y >= extent.z {
        1
    } else {
        2
    };
    slice.sort_unstable_by(|&a, &b| {
        let ca = boxes[a as usize].centre()[axis];
        let cb = boxes[b as usize].centre()[axis];
        ca.total_cmp(&cb).then(a.cmp(&b))
    });
    let mid = start + slice.len() / 2;
    build(boxes, order, start, mid, nodes, depth + 1);
    let right = nodes.len() as u32;
    build(boxes, order, mid, end, nodes, depth + 1);
    nodes[node_index].first_or_right = right;
    nodes[node_index].count = 0;
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng as _, SeedableRng as _};

    fn unit_box_at(x: f32) -> Aabb {
        Aabb::from_corners(Vec3::new(x, -0.5, -0.5), Vec3::new(x + 1.0, 0.5, 0.5))
    }

    #[test]
    fn nearest_face_and_normal() {
        let bvh = Bvh::new(vec![unit_box_at(5.0), unit_box_at(2.0), unit_box_at(8.0)]);
        let hit = bvh.cast(&Ray::new(Vec3::ZERO, Vec3::X), 1e-4, 100.0).unwrap();
        assert_eq!(hit.box_index, 1);
        assert!((hit.distance_m - 2.0).abs() < 1e-6);
        assert_eq!(hit.normal, -Vec3::X);
        let back = bvh.cast(&Ray::new(Vec3::new(20.0, 0.2, 0.1), -Vec3::X), 1e-4, 100.0).unwrap();
        assert_eq!(back.box_index, 2);
        assert!((back.distance_m - 11.0).abs() < 1e-5);
        assert_eq!(back.normal, Vec3::X);
        assert!(bvh.cast(&Ray::new(Vec3::ZERO, Vec3::Y), 1e-4, 100.0).is_none());
        assert!(bvh.occluded(&Ray::new(Vec3::ZERO, Vec3::X), 1e-4, 2.5));
        assert!(!bvh.occluded(&Ray::new(Vec3::ZERO, Vec3::X), 1e-4, 1.5));
    }

    #[test]
    fn starting_inside_a_box_sees_the_next_one() {
        let bvh = Bvh::new(vec![unit_box_at(-0.5), unit_box_at(3.0)]);
        let hit = bvh.cast(&Ray::new(Vec3::ZERO, Vec3::X), 1e-4, 100.0).unwrap();
        assert_eq!(hit.box_index, 1);
    }

    #[test]
    fn hierarchy_agrees_with_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let boxes: Vec<Aabb> = (0..300)
            .map(|_| {
                let c = Vec3::new(
                    rng.random_range(-10.0..10.0),
                    rng.random_range(-10.0..10.0),
                    rng.random_range(-3.0..3.0),
                );
                let h = Vec3::new(
                    rng.random_range(0.05..1.0),
                    rng.random_range(0.05..1.0),
                    rng.random_range(0.05..1.0),
                );
                Aabb::from_corners(c - h, c + h)
            })
            .collect();
        let bvh = Bvh::new(boxes.clone());
        for _ in 0..2000 {
            let origin = Vec3::new(
                rng.random_range(-12.0..12.0),
                rng.random_range(-12.0..12.0),
                rng.random_range(-4.0..4.0),
            );
            let dir = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let ray = Ray::new(origin, dir);
            if ray.direction == Vec3::ZERO {
                continue;
            }
            let inv = ray.direction.recip();
            let brute = boxes
                .iter()
                .enumerate()
                .filter_map(|(i, b)| b.entry(ray.origin, inv, 1e-4, 50.0).map(|(t, _)| (t, i)))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let fast = bvh.cast(&ray, 1e-4, 50.0).map(|h| (h.distance_m, h.box_index as usize));
            match (brute, fast) {
                (None, None) => {}
                (Some((tb, _)), Some((tf, _))) => assert!((tb - tf).abs() < 1e-5, "{tb} vs {tf}"),
                other => panic!("disagree: {other:?}"),
            }
            assert_eq!(brute.is_some(), bvh.occluded(&ray, 1e-4, 50.0));
            assert_eq!(bvh.contains(origin), boxes.iter().any(|b| b.contains(origin)), "{origin}");
        }
    }

    #[test]
    fn distance_to_surface() {
        let b = unit_box_at(0.0);
        assert!((b.distance_to_surface(Vec3::new(0.5, 0.0, 0.0)) - 0.5).abs() < 1e-6);
        assert!((b.distance_to_surface(Vec3::new(0.9, 0.0, 0.0)) - 0.1).abs() < 1e-6);
        assert!((b.distance_to_surface(Vec3::new(3.0, 0.0, 0.0)) - 2.0).abs() < 1e-6);
        assert!(b.distance_to_surface(Vec3::new(1.0, 0.2, 0.1)).abs() < 1e-6);
    }
}
