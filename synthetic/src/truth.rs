//! The `hpano.truth` metadata record of synthetic recordings: its name, the JSON form of a transform in it,
//! and reading the true extrinsic back. Scoring only: no estimation path may read it.

use humanoidpano::Isometry3;
use recording::file::Recording;
use recording::frames::decode;
use recording::msgs::decode::Decoded;
use recording::{Error, Result};

use crate::world::Realism;

/// Metadata record holding the true extrinsic (`pano_from_lidar`: `[qx, qy, qz, qw, tx, ty, tz]`).
pub const TRUTH_METADATA: &str = "hpano.truth";

/// Key of the true `pano_from_lidar` in the [`TRUTH_METADATA`] record.
pub const PANO_FROM_LIDAR_KEY: &str = "pano_from_lidar";

/// `[qx, qy, qz, qw, tx, ty, tz]` of a transform, the form of the `hpano.truth` record.
pub fn isometry_to_json(t: &Isometry3) -> String {
    let q = t.rotation;
    let p = t.translation;
    let values = [q.x, q.y, q.z, q.w, p.x, p.y, p.z];
    serde_json::to_string(&values).unwrap_or_default()
}

/// Parses `[qx, qy, qz, qw, tx, ty, tz]` (the `hpano.truth` form).
pub fn isometry_from_json(text: &str) -> Result<Isometry3> {
    let bad = || Error::InvalidValue {
        what: "transform [qx, qy, qz, qw, tx, ty, tz]".into(),
        value: text.to_owned(),
    };
    let v: Vec<f64> = serde_json::from_str(text).map_err(|_| bad())?;
    let [qx, qy, qz, qw, tx, ty, tz] = v[..] else { return Err(bad()) };
    let q = glam::DQuat::from_xyzw(qx, qy, qz, qw);
    if !q.is_finite() || q.length() <= 0.5 || !(tx.is_finite() && ty.is_finite() && tz.is_finite()) {
        return Err(bad());
    }
    Ok(Isometry3::new(q, glam::DVec3::new(tx, ty, tz)))
}

/// The rig's imperfections a synthetic recording's `hpano.truth` record states (the ideal rig's values for
/// keys it lacks: recordings made before the options existed).
pub fn realism_from_truth(truth: &std::collections::BTreeMap<String, String>) -> Result<Realism> {
    let ideal = Realism::default();
    let number = |key: &str, default: f64| -> Result<f64> {
        truth.get(key).map_or(Ok(default), |v| {
            v.parse()
                .map_err(|_| Error::InvalidValue { what: format!("hpano.truth {key}"), value: v.clone() })
        })
    };
    let exposure_drift = match truth.get("exposure_drift").map(String::as_str) {
        None => ideal.exposure_drift,
        Some("true") => true,
        Some("false") => false,
        Some(v) => {
            return Err(Error::InvalidValue { what: "hpano.truth exposure_drift".into(), value: v.into() });
        }
    };
    Ok(Realism {
        time_offset_ms: number("time_offset_ms", ideal.time_offset_ms)?,
        time_jitter_ms: number("time_jitter_ms", ideal.time_jitter_ms)?,
        rolling_shutter_ms: number("rolling_shutter_ms", ideal.rolling_shutter_ms)?,
        reflectivity_coupling: number("reflectivity_coupling", ideal.reflectivity_coupling)?,
        exposure_drift,
        seam_parallax_m: number("seam_parallax_m", ideal.seam_parallax_m)?,
    })
}

/// The true `pano_from_lidar` a synthetic recording stores in its `hpano.truth` metadata, if any.
pub fn truth_pano_from_lidar(recording: &Recording) -> Option<Result<Isometry3>> {
    let truth = recording.metadata_named(TRUTH_METADATA)?;
    let text = truth.get(PANO_FROM_LIDAR_KEY)?;
    Some(isometry_from_json(text))
}

/// The true per-frame extrinsic of a recording made with `--drift-deg`: every `pano_from_lidar` on
/// [`crate::recorder::TRUTH_TF_TOPIC`], with its stamp, in stamp order. `None` when the recording has no
/// such topic (no drift, or not synthetic); an error when a message there is not a `TFMessage` or holds a
/// non-finite transform. Scoring only.
pub fn truth_drift(recording: &Recording) -> Option<Result<Vec<(u64, Isometry3)>>> {
    let (channel, _) = recording.channel_by_topic(crate::recorder::TRUTH_TF_TOPIC)?;
    let read = || -> Result<Vec<(u64, Isometry3)>> {
        let mut out = Vec::with_capacity(recording.messages(channel).len());
        for message in recording.messages(channel) {
            let raw = recording.read(message)?;
            let bad = |value: String| Error::InvalidValue {
                what: format!("{} message", crate::recorder::TRUTH_TF_TOPIC),
                value,
            };
            let Decoded::Tf(tf) = decode(&raw)? else {
                return Err(bad("not a TFMessage".into()));
            };
            for t in &tf.transforms {
                let e = t.parent_from_child;
                if !(e.rotation.is_finite() && e.translation.is_finite()) {
                    return Err(bad(format!("non-finite transform at {} ns", t.header.stamp_ns)));
                }
                out.push((t.header.stamp_ns, e));
            }
        }
        out.sort_by_key(|&(stamp, _)| stamp);
        Ok(out)
    };
    Some(read())
}

/// The true extrinsic at `stamp_ns` from [`truth_drift`]'s list: the sample at that stamp, else the nearest
/// one (the truth is written once per panorama, at its stamp). `None` for an empty list.
pub fn truth_at(truth: &[(u64, Isometry3)], stamp_ns: u64) -> Option<Isometry3> {
    let k = truth.partition_point(|&(s, _)| s < stamp_ns);
    let after = truth.get(k);
    let before = k.checked_sub(1).and_then(|k| truth.get(k));
    match (before, after) {
        (Some(b), Some(a)) => Some(if stamp_ns - b.0 <= a.0 - stamp_ns { b.1 } else { a.1 }),
        (Some(x), None) | (None, Some(x)) => Some(x.1),
        (None, None) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearest_truth_sample_is_taken() {
        let at = |yaw: f64| Isometry3::from_yaw_pitch_roll(yaw, 0.0, 0.0, glam::DVec3::ZERO);
        let truth = [(100, at(0.1)), (200, at(0.2)), (300, at(0.3))];
        let yaw = |s: u64| truth_at(&truth, s).map(|t| t.yaw_pitch_roll().0);
        assert!((yaw(200).unwrap() - 0.2).abs() < 1e-12);
        assert!((yaw(240).unwrap() - 0.2).abs() < 1e-12);
        assert!((yaw(260).unwrap() - 0.3).abs() < 1e-12);
        assert!((yaw(5).unwrap() - 0.1).abs() < 1e-12 && (yaw(900).unwrap() - 0.3).abs() < 1e-12);
        assert_eq!(truth_at(&[], 5), None);
    }

    #[test]
    fn truth_json_round_trips() {
        let t = Isometry3::from_yaw_pitch_roll(0.1, -0.2, 0.3, glam::DVec3::new(0.01, -0.02, -0.12));
        let back = isometry_from_json(&isometry_to_json(&t)).unwrap();
        assert!(t.distance_to(&back).0 < 1e-12 && t.distance_to(&back).1 < 1e-12);
        assert!(isometry_from_json("[1, 2]").is_err());
        assert!(isometry_from_json("[0, 0, 0, 0, 0, 0, 0]").is_err());
        assert!(isometry_from_json("not json").is_err());
    }
}
