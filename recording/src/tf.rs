//! The transform buffer: `/tf` and `/tf_static` edges, answering `a_from_b` at a time (interpolated).
//! Owns the tf tree; it does not read files (callers feed it decoded `TfMessage`s).

use std::collections::BTreeMap;

use humanoidpano::Isometry3;

use crate::{Error, Result, msgs::TransformStamped};

/// One parent->child edge: static, or a time series of `parent_from_child`.
#[derive(Clone, Debug, Default)]
struct Edge {
    parent: String,
    is_static: bool,
    /// Sorted by stamp; a static edge holds one sample.
    samples: Vec<(u64, Isometry3)>,
}

impl Edge {
    /// `parent_from_child` at `time_ns`: interpolated between neighbours, held at the ends.
    fn at(&self, time_ns: u64) -> Option<Isometry3> {
        if self.is_static {
            return self.samples.last().map(|(_, t)| *t);
        }
        let after = self.samples.partition_point(|(stamp, _)| *stamp <= time_ns);
        match (after.checked_sub(1).map(|i| self.samples[i]), self.samples.get(after)) {
            (Some((t0, a)), Some(&(t1, b))) if t1 > t0 => {
                Some(a.interpolate(&b, (time_ns - t0) as f64 / (t1 - t0) as f64))
            }
            (Some((_, a)), _) => Some(a),
            (None, Some((_, b))) => Some(*b),
            (None, None) => None,
        }
    }
}

/// A tf tree: each child frame has one parent. Lookups compose edges through the common ancestor.
#[derive(Clone, Debug, Default)]
pub struct TfBuffer {
    /// Keyed by child frame.
    edges: BTreeMap<String, Edge>,
}

impl TfBuffer {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one transform. A child re-parented keeps its newest parent (as tf2 does).
    pub fn insert(&mut self, transform: &TransformStamped, is_static: bool) {
        let parent = &transform.header.frame_id;
        let edge = self.edges.entry(transform.child_frame_id.clone()).or_default();
        if edge.parent != *parent || edge.is_static != is_static {
            *edge = Edge { parent: parent.clone(), is_static, samples: Vec::new() };
        }
        let stamp = transform.header.stamp_ns;
        if is_static {
            edge.samples = vec![(stamp, transform.parent_from_child)];
            return;
        }
        let at = edge.samples.partition_point(|(s, _)| *s <= stamp);
        if at > 0 && edge.samples[at - 1].0 == stamp {
            edge.samples[at - 1].1 = transform.parent_from_child;
        } else {
            edge.samples.insert(at, (stamp, transform.parent_from_child));
        }
    }

    /// All frames named by any edge, sorted.
    pub fn frames(&self) -> Vec<String> {
        let mut frames: Vec<String> =
            self.edges.iter().flat_map(|(child, edge)| [child.clone(), edge.parent.clone()]).collect();
        frames.sort();
        frames.dedup();
        frames
    }

    /// The parent of `frame`, if it has one.
    pub fn parent(&self, frame: &str) -> Option<&str> {
        self.edges.get(frame).map(|edge| edge.parent.as_str())
    }

    /// Whether the edge `parent -> child` is static.
    pub fn is_static(&self, child: &str) -> Option<bool> {
        self.edges.get(child).map(|edge| edge.is_static)
    }

    /// `ancestor_from_frame` for every ancestor of `frame` (frame first, root last).
    fn to_root(&self, frame: &str, time_ns: u64) -> Result<Vec<(String, Isometry3)>> {
        let mut chain = vec![(frame.to_owned(), Isometry3::IDENTITY)];
        let mut current = frame.to_owned();
        while let Some(edge) = self.edges.get(&current) {
            if chain.iter().any(|(name, _)| *name == edge.parent) || chain.len() > self.edges.len() + 1 {
                return Err(Error::NoTransform {
                    target: edge.parent.clone(),
                    source_frame: frame.to_owned(),
                    reason: "the tf tree has a cycle".into(),
                });
            }
            let parent_from_current = edge.at(time_ns).ok_or_else(|| Error::NoTransform {
                target: edge.parent.clone(),
                source_frame: current.clone(),
                reason: "edge has no samples".into(),
            })?;
            // parent_from_frame = parent_from_current * current_from_frame.
            let current_from_frame = chain.last().map(|(_, t)| *t).unwrap_or_default();
            chain.push((edge.parent.clone(), parent_from_current * current_from_frame));
            current = edge.parent.clone();
        }
        Ok(chain)
    }

    /// `target_from_source` at `time_ns` (ns), through their common ancestor.
    pub fn lookup(&self, target: &str, source: &str, time_ns: u64) -> Result<Isometry3> {
        if target == source {
            return Ok(Isometry3::IDENTITY);
        }
        let up_source = self.to_root(source, time_ns)?;
        let up_target = self.to_root(target, time_ns)?;
        for (ancestor, ancestor_from_source) in &up_source {
            if let Some((_, ancestor_from_target)) = up_target.iter().find(|(name, _)| name == ancestor) {
                return Ok(ancestor_from_target.inverse() * *ancestor_from_source);
            }
        }
        Err(Error::NoTransform {
            target: target.to_owned(),
            source_frame: source.to_owned(),
            reason: format!(
                "frames are not connected (roots {} and {})",
                up_target.last().map_or("?", |(n, _)| n.as_str()),
                up_source.last().map_or("?", |(n, _)| n.as_str())
            ),
        })
    }
}

#[cfg(test)]
mod tests {
    use glam::{DQuat, DVec3};

    use super::*;

    fn stamped(stamp_ns: u64, parent: &str, child: &str, t: DVec3, yaw: f64) -> TransformStamped {
        TransformStamped::new(stamp_ns, parent, child, t, DQuat::from_rotation_z(yaw))
    }

    #[test]
    fn composes_through_common_ancestor_and_interpolates() {
        let mut tf = TfBuffer::new();
        tf.insert(&stamped(0, "odom", "base_link", DVec3::ZERO, 0.0), false);
        tf.insert(&stamped(1_000, "odom", "base_link", DVec3::new(2.0, 0.0, 0.0), 1.0), false);
        tf.insert(&stamped(0, "base_link", "pano", DVec3::new(0.0, 0.0, 1.5), 0.0), true);
        tf.insert(&stamped(0, "base_link", "livox_frame", DVec3::new(0.1, 0.0, 1.3), 0.2), true);

        // Halfway: translation 1 m, yaw 0.5 rad.
        let odom_from_base = tf.lookup("odom", "base_link", 500).unwrap();
        assert!((odom_from_base.translation - DVec3::new(1.0, 0.0, 0.0)).length() < 1e-12);
        assert!((odom_from_base.yaw_pitch_roll().0 - 0.5).abs() < 1e-12);

        let pano_from_lidar = tf.lookup("pano", "livox_frame", 700).unwrap();
        let expected = Isometry3::from_translation(DVec3::new(0.0, 0.0, -1.5))
            * Isometry3::new(DQuat::from_rotation_z(0.2), DVec3::new(0.1, 0.0, 1.3));
        let (rot, trans) = pano_from_lidar.distance_to(&expected);
        assert!(rot < 1e-12 && trans < 1e-12, "{pano_from_lidar:?}");

        let odom_from_pano = tf.lookup("odom", "pano", 2_000).unwrap(); // held at the last sample
        let p = odom_from_pano * DVec3::ZERO;
        assert!((p - DVec3::new(2.0, 0.0, 1.5)).length() < 1e-12);
        let inverse = tf.lookup("pano", "odom", 2_000).unwrap();
        assert!(
            ((inverse * odom_from_pano) * DVec3::new(1.0, 2.0, 3.0) - DVec3::new(1.0, 2.0, 3.0)).length()
                < 1e-9
        );
    }

    #[test]
    fn unconnected_frames_and_cycles_are_errors() {
        let mut tf = TfBuffer::new();
        tf.insert(&stamped(0, "a", "b", DVec3::X, 0.0), true);
        tf.insert(&stamped(0, "c", "d", DVec3::X, 0.0), true);
        assert!(matches!(tf.lookup("a", "d", 0), Err(Error::NoTransform { .. })));
        tf.insert(&stamped(0, "b", "a", DVec3::X, 0.0), true);
        assert!(tf.lookup("a", "c", 0).is_err());
    }
}
