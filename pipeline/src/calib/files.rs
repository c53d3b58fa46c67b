//! Text forms of a calibrated extrinsic and their parsers: our JSON (with koide3's `T_lidar_camera`), a URDF
//! joint, a ROS 2 `static_transform_publisher` command. Strings only; writing files and MCAPs is the caller's.
//!
//! Conventions of each form:
//! - JSON `pano_from_lidar`: maps LiDAR points into the `pano` body frame (x forward, y left, z up),
//!   translation in metres, rotation as a unit quaternion [qx, qy, qz, qw].
//! - JSON `T_lidar_camera` (koide3's direct_visual_lidar_calibration, `results.T_lidar_camera`):
//!   `lidar_from_pano_optical` as [x, y, z, qx, qy, qz, qw], where `pano_optical` has OpenCV axes
//!   (x right, y down, z forward): `T_lidar_camera = pano_from_lidar^-1 * pano_from_pano_optical`.
//! - URDF joint: parent link `pano`, child link the LiDAR frame, `<origin xyz rpy>` = `pano_from_lidar`
//!   with rpy the fixed-axis roll, pitch, yaw (R = Rz(yaw) Ry(pitch) Rx(roll)), radians.
//! - `static_transform_publisher`: `--frame-id pano --child-frame-id <lidar>` publishes `pano_from_lidar`
//!   (tf's parent_from_child), translation and quaternion flags.

use glam::{DQuat, DVec3};
use serde_json::{Value, json};

use humanoidpano::Isometry3;
use humanoidpano::equirect::pano_from_pano_optical;
use humanoidpano::geometry::frames;

use crate::{Error, Result};

/// A calibrated extrinsic with the frame names it connects: `parent_from_child`, normally `pano_from_lidar`.
#[derive(Clone, Debug, PartialEq)]
pub struct Extrinsic {
    pub parent_frame: String,
    pub child_frame: String,
    pub parent_from_child: Isometry3,
}

impl Extrinsic {
    /// `pano_from_lidar` between the default frames `pano` and `livox_frame`.
    pub fn pano_from_lidar(pano_from_lidar: Isometry3) -> Self {
        Self {
            parent_frame: frames::PANO.to_owned(),
            child_frame: frames::LIDAR.to_owned(),
            parent_from_child: pano_from_lidar,
        }
    }
}

/// The format tag of our JSON.
pub const JSON_FORMAT: &str = "hpano-calibration/1";

/// koide3's `T_lidar_camera` = `lidar_from_pano_optical` as [x, y, z, qx, qy, qz, qw].
pub fn koide3_t_lidar_camera(pano_from_lidar: &Isometry3) -> [f64; 7] {
    let lidar_from_optical = pano_from_lidar.inverse() * pano_from_pano_optical();
    let (t, q) = (lidar_from_optical.translation, lidar_from_optical.rotation);
    [t.x, t.y, t.z, q.x, q.y, q.z, q.w]
}

/// `pano_from_lidar` from koide3's `T_lidar_camera` [x, y, z, qx, qy, qz, qw].
pub fn from_koide3_t_lidar_camera(t_lidar_camera: &[f64]) -> Result<Isometry3> {
    let [x, y, z, qx, qy, qz, qw] = seven(t_lidar_camera, "T_lidar_camera")?;
    let lidar_from_optical =
        Isometry3::new(quaternion(qx, qy, qz, qw, "T_lidar_camera")?, DVec3::new(x, y, z));
    Ok(pano_from_pano_optical() * lidar_from_optical.inverse())
}

fn seven(values: &[f64], format: &'static str) -> Result<[f64; 7]> {
    let array: [f64; 7] = values
        .try_into()
        .map_err(|_| parse_error(format, format!("expected 7 numbers, got {}", values.len())))?;
    if array.iter().any(|v| !v.is_finite()) {
        return Err(parse_error(format, "non-finite number".into()));
    }
    Ok(array)
}

fn quaternion(x: f64, y: f64, z: f64, w: f64, format: &'static str) -> Result<DQuat> {
    let q = DQuat::from_xyzw(x, y, z, w);
    let n = q.length();
    if !(n.is_finite() && (n - 1.0).abs() < 1e-3) {
        return Err(parse_error(format, format!("quaternion norm {n} is not 1")));
    }
    Ok(q.normalize())
}

fn parse_error(format: &'static str, message: String) -> Error {
    Error::Parse { format, message }
}

/// Our JSON document (pretty-printed). `extra` (an object, e.g. scores and the method) is merged in.
pub fn to_json(extrinsic: &Extrinsic, extra: Option<&Value>) -> String {
    let e = &extrinsic.parent_from_child;
    let (t, q) = (e.translation, e.rotation);
    let (yaw, pitch, roll) = e.yaw_pitch_roll();
    let mut doc = json!({
        "format": JSON_FORMAT,
        "parent_frame": extrinsic.parent_frame,
        "child_frame": extrinsic.child_frame,
        "pano_from_lidar": {
            "translation_m": [t.x, t.y, t.z],
            "rotation_xyzw": [q.x, q.y, q.z, q.w],
            "yaw_pitch_roll_deg": [yaw.to_degrees(), pitch.to_degrees(), roll.to_degrees()],
        },
        "results": {
            "T_lidar_camera": koide3_t_lidar_camera(e),
        },
        "conventions": {
            "pano_from_lidar": "p_pano = pano_from_lidar * p_lidar; pano: x forward (centre column), y left, z up",
            "T_lidar_camera": "koide3 direct_visual_lidar_calibration: lidar_from_pano_optical [x y z qx qy qz qw]; \
                               pano_optical: x right, y down, z forward (OpenCV)",
        },
    });
    if let (Some(Value::Object(extra)), Value::Object(map)) = (extra, &mut doc) {
        for (k, v) in extra {
            map.entry(k.clone()).or_insert_with(|| v.clone());
        }
    }
    serde_json::to_string_pretty(&doc).unwrap_or_default()
}

fn numbers(value: &Value, format: &'static str, what: &str) -> Result<Vec<f64>> {
    let array = value.as_array().ok_or_else(|| parse_error(format, format!("{what} is not an array")))?;
    array
        .iter()
        .map(|v| v.as_f64().ok_or_else(|| parse_error(format, format!("{what} holds a non-number"))))
        .collect()
}

/// Reads our JSON, or koide3's `calib.json` (`results.T_lidar_camera`). Frame names default to
/// `pano` / `livox_frame` when the document has none.
pub fn from_json(text: &str) -> Result<Extrinsic> {
    const F: &str = "calibration JSON";
    let doc: Value = serde_json::from_str(text).map_err(|e| parse_error(F, e.to_string()))?;
    let name = |key: &str, default: &str| doc.get(key).and_then(Value::as_str).unwrap_or(default).to_owned();
    let parent_frame = name("parent_frame", frames::PANO);
    let child_frame = name("child_frame", frames::LIDAR);
    let parent_from_child = if let Some(p) = doc.get("pano_from_lidar") {
        let t = numbers(p.get("translation_m").unwrap_or(&Value::Null), F, "pano_from_lidar.translation_m")?;
        let q = numbers(p.get("rotation_xyzw").unwrap_or(&Value::Null), F, "pano_from_lidar.rotation_xyzw")?;
        let all: Vec<f64> = t.iter().chain(&q).copied().collect();
        let [x, y, z, qx, qy, qz, qw] = seven(&all, F)?;
        Isometry3::new(quaternion(qx, qy, qz, qw, F)?, DVec3::new(x, y, z))
    } else if let Some(t) = doc.get("results").and_then(|r| r.get("T_lidar_camera")) {
        from_koide3_t_lidar_camera(&numbers(t, F, "results.T_lidar_camera")?)?
    } else {
        return Err(parse_error(F, "neither pano_from_lidar nor results.T_lidar_camera".into()));
    };
    Ok(Extrinsic { parent_frame, child_frame, parent_from_child })
}

/// The camera time offset (stamp minus true mid-exposure, milliseconds) a calibration JSON of ours states
/// (`time_offset_ms`), if any; an error when it is there but not a finite number.
pub fn time_offset_ms_from_json(text: &str) -> Result<Option<f64>> {
    const F: &str = "calibration JSON";
    let doc: Value = serde_json::from_str(text).map_err(|e| parse_error(F, e.to_string()))?;
    match doc.get("time_offset_ms") {
        None | Some(Value::Null) => Ok(None),
        Some(v) => match v.as_f64() {
            Some(ms) if ms.is_finite() => Ok(Some(ms)),
            _ => Err(parse_error(F, format!("time_offset_ms {v} is not a finite number"))),
        },
    }
}

/// A URDF fixed joint placing the LiDAR link in the camera link.
pub fn to_urdf_joint(extrinsic: &Extrinsic) -> String {
    let e = &extrinsic.parent_from_child;
    let t = e.translation;
    let (yaw, pitch, roll) = e.yaw_pitch_roll();
    format!(
        "<!-- hpano calibration: {parent}_from_{child}, rpy = fixed-axis roll pitch yaw (rad) -->\n\
         <joint name=\"{parent}_to_{child}\" type=\"fixed\">\n  \
         <parent link=\"{parent}\"/>\n  <child link=\"{child}\"/>\n  \
         <origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/>\n</joint>\n",
        t.x,
        t.y,
        t.z,
        roll,
        pitch,
        yaw,
        parent = extrinsic.parent_frame,
        child = extrinsic.child_frame,
    )
}

/// The value of `attribute="..."` in the first element `<tag ...>` of `xml`.
fn xml_attribute<'a>(xml: &'a str, tag: &str, attribute: &str) -> Option<&'a str> {
    let start = xml.find(&format!("<{tag}"))?;
    let element = &xml[start..];
    let element = &element[..element.find('>')?];
    let key = format!("{attribute}=\"");
    let at = element.find(&key)? + key.len();
    let rest = &element[at..];
    Some(&rest[..rest.find('"')?])
}

fn three(text: &str, format: &'static str, what: &str) -> Result<DVec3> {
    let v: Vec<f64> = text
        .split_whitespace()
        .map(|s| s.parse::<f64>().map_err(|_| parse_error(format, format!("{what}: {s:?} is not a number"))))
        .collect::<Result<_>>()?;
    match v[..] {
        [x, y, z] if v.iter().all(|a| a.is_finite()) => Ok(DVec3::new(x, y, z)),
        _ => Err(parse_error(format, format!("{what} needs 3 finite numbers, got {text:?}"))),
    }
}

/// Reads the joint written by [`to_urdf_joint`] (the first `<joint>` with an `<origin>`).
pub fn from_urdf_joint(xml: &str) -> Result<Extrinsic> {
    const F: &str = "URDF joint";
    let joint = &xml[xml.find("<joint").ok_or_else(|| parse_error(F, "no <joint>".into()))?..];
    let missing = |what: &str| parse_error(F, format!("no {what}"));
    let parent = xml_attribute(joint, "parent", "link").ok_or_else(|| missing("<parent link>"))?;
    let child = xml_attribute(joint, "child", "link").ok_or_else(|| missing("<child link>"))?;
    let xyz = three(xml_attribute(joint, "origin", "xyz").unwrap_or("0 0 0"), F, "xyz")?;
    let rpy = three(xml_attribute(joint, "origin", "rpy").unwrap_or("0 0 0"), F, "rpy")?;
    Ok(Extrinsic {
        parent_frame: parent.to_owned(),
        child_frame: child.to_owned(),
        parent_from_child: Isometry3::from_yaw_pitch_roll(rpy.z, rpy.y, rpy.x, xyz),
    })
}

/// A ROS 2 command publishing the extrinsic on `/tf_static`.
pub fn to_static_transform_publisher(extrinsic: &Extrinsic) -> String {
    let e = &extrinsic.parent_from_child;
    let (t, q) = (e.translation, e.rotation);
    format!(
        "ros2 run tf2_ros static_transform_publisher --x {} --y {} --z {} --qx {} --qy {} --qz {} --qw {} \
         --frame-id {} --child-frame-id {}",
        t.x, t.y, t.z, q.x, q.y, q.z, q.w, extrinsic.parent_frame, extrinsic.child_frame
    )
}

/// Reads a `static_transform_publisher` command line: the flag form (`--x .. --qw` or `--roll --pitch
/// --yaw`, `--frame-id`, `--child-frame-id`) or the legacy positional forms `x y z yaw pitch roll parent
/// child` and `x y z qx qy qz qw parent child`.
pub fn from_static_transform_publisher(command: &str) -> Result<Extrinsic> {
    const F: &str = "static_transform_publisher command";
    let tokens: Vec<&str> = command.split_whitespace().collect();
    let start = tokens.iter().position(|t| t.ends_with("static_transform_publisher")).map_or(0, |k| k + 1);
    let args = &tokens[start..];
    let num = |s: &str| s.parse::<f64>().ok().filter(|v| v.is_finite());
    if args.iter().any(|a| a.starts_with("--")) {
        let mut values = std::collections::HashMap::new();
        let mut names = std::collections::HashMap::new();
        let mut k = 0;
        while k < args.len() {
            let flag = args[k].trim_start_matches("--");
            let value = args.get(k + 1).ok_or_else(|| parse_error(F, format!("--{flag} has no value")))?;
            match flag {
                "frame-id" | "child-frame-id" => {
                    names.insert(flag, value.to_string());
                }
                "x" | "y" | "z" | "qx" | "qy" | "qz" | "qw" | "roll" | "pitch" | "yaw" => {
                    let v = num(value).ok_or_else(|| parse_error(F, format!("--{flag} {value:?}")))?;
                    values.insert(flag, v);
                }
                _ => return Err(parse_error(F, format!("unknown flag --{flag}"))),
            }
            k += 2;
        }
        let get = |k: &str, d: f64| values.get(k).copied().unwrap_or(d);
        let translation = DVec3::new(get("x", 0.0), get("y", 0.0), get("z", 0.0));
        let rotation = if ["qx", "qy", "qz", "qw"].iter().any(|k| values.contains_key(k)) {
            quaternion(get("qx", 0.0), get("qy", 0.0), get("qz", 0.0), get("qw", 1.0), F)?
        } else {
            DQuat::from_euler(glam::EulerRot::ZYX, get("yaw", 0.0), get("pitch", 0.0), get("roll", 0.0))
        };
        let name = |k: &str| names.get(k).cloned().ok_or_else(|| parse_error(F, format!("no --{k}")));
        return Ok(Extrinsic {
            parent_frame: name("frame-id")?,
            child_frame: name("child-frame-id")?,
            parent_from_child: Isometry3::new(rotation, translation),
        });
    }
    let parsed: Vec<f64> = args.iter().map_while(|a| num(a)).collect();
    let frames_at = parsed.len();
    let (parent, child) = match args.get(frames_at..frames_at + 2) {
        Some([p, c]) => (p.to_string(), c.to_string()),
        _ => return Err(parse_error(F, "expected the parent and child frame after the numbers".into())),
    };
    let parent_from_child = match parsed[..] {
        [x, y, z, yaw, pitch, roll] => Isometry3::from_yaw_pitch_roll(yaw, pitch, roll, DVec3::new(x, y, z)),
        [x, y, z, qx, qy, qz, qw] => Isometry3::new(quaternion(qx, qy, qz, qw, F)?, DVec3::new(x, y, z)),
        _ => return Err(parse_error(F, format!("expected 6 or 7 numbers, got {frames_at}"))),
    };
    Ok(Extrinsic { parent_frame: parent, child_frame: child, parent_from_child })
}

#[cfg(test)]
mod tests {
    use super::*;
    use humanoidpano::equirect::{PANO_FROM_PANO_OPTICAL, optical_to_pano};

    fn sample() -> Extrinsic {
        Extrinsic::pano_from_lidar(Isometry3::from_yaw_pitch_roll(
            0.031,
            0.17,
            -0.02,
            DVec3::new(0.012, -0.004, -0.131),
        ))
    }

    fn assert_close(a: &Isometry3, b: &Isometry3, tol: f64) {
        let (angle, distance) = a.distance_to(b);
        assert!(angle < tol && distance < tol, "{a:?} vs {b:?}: {angle} rad {distance} m");
    }

    #[test]
    fn json_round_trips_both_forms() {
        let e = sample();
        let text = to_json(&e, Some(&json!({"method": "test", "format": "ignored"})));
        let back = from_json(&text).unwrap();
        assert_eq!(back.parent_frame, "pano");
        assert_eq!(back.child_frame, "livox_frame");
        assert_close(&back.parent_from_child, &e.parent_from_child, 1e-12);
        let doc: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(doc["format"], JSON_FORMAT);
        assert_eq!(doc["method"], "test");
        // The koide3 form alone (their calib.json layout) gives the same transform.
        let koide = json!({"camera": {"camera_model": "equirectangular"}, "results": doc["results"].clone()});
        let back = from_json(&koide.to_string()).unwrap();
        assert_close(&back.parent_from_child, &e.parent_from_child, 1e-12);
    }

    #[test]
    fn koide3_form_maps_optical_axes() {
        // Identity pano_from_lidar: T_lidar_camera is pano_from_pano_optical itself, so the optical z axis
        // (forward) maps to the LiDAR's +x.
        let t = koide3_t_lidar_camera(&Isometry3::IDENTITY);
        let q = DQuat::from_xyzw(t[3], t[4], t[5], t[6]);
        assert!((q * DVec3::Z - DVec3::X).length() < 1e-12);
        assert!((q * DVec3::X - DVec3::NEG_Y).length() < 1e-12);
        assert!((q * DVec3::Y - DVec3::NEG_Z).length() < 1e-12);
        assert!((PANO_FROM_PANO_OPTICAL * DVec3::Z - optical_to_pano(DVec3::Z)).length() < 1e-12);
        // A LiDAR point maps to the same optical point through both forms.
        let e = sample().parent_from_child;
        let t = koide3_t_lidar_camera(&e);
        let lidar_from_optical =
            Isometry3::new(DQuat::from_xyzw(t[3], t[4], t[5], t[6]), DVec3::new(t[0], t[1], t[2]));
        let p_lidar = DVec3::new(2.0, -1.0, 0.5);
        let via_ours = humanoidpano::equirect::pano_to_optical(e * p_lidar);
        let via_koide = lidar_from_optical.inverse() * p_lidar;
        assert!((via_ours - via_koide).length() < 1e-12);
    }

    #[test]
    fn urdf_and_static_publisher_round_trip() {
        let e = sample();
        let urdf = to_urdf_joint(&e);
        assert!(urdf.contains("<parent link=\"pano\"/>") && urdf.contains("type=\"fixed\""), "{urdf}");
        let back = from_urdf_joint(&urdf).unwrap();
        assert_eq!((back.parent_frame.as_str(), back.child_frame.as_str()), ("pano", "livox_frame"));
        assert_close(&back.parent_from_child, &e.parent_from_child, 1e-12);
        let cmd = to_static_transform_publisher(&e);
        let back = from_static_transform_publisher(&cmd).unwrap();
        assert_eq!((back.parent_frame.as_str(), back.child_frame.as_str()), ("pano", "livox_frame"));
        assert_close(&back.parent_from_child, &e.parent_from_child, 1e-12);
        // Legacy positional forms.
        let legacy = from_static_transform_publisher("static_transform_publisher 1 2 3 0.5 0 0 a b").unwrap();
        assert_eq!(legacy.parent_frame, "a");
        assert_close(
            &legacy.parent_from_child,
            &Isometry3::from_yaw_pitch_roll(0.5, 0.0, 0.0, DVec3::new(1.0, 2.0, 3.0)),
            1e-12,
        );
        let legacy = from_static_transform_publisher("1 2 3 0 0 0 1 a b").unwrap();
        assert_close(
            &legacy.parent_from_child,
            &Isometry3::from_translation(DVec3::new(1.0, 2.0, 3.0)),
            1e-12,
        );
    }

    #[test]
    fn bad_text_gives_typed_errors() {
        for bad in [
            "",
            "{",
            "{}",
            r#"{"pano_from_lidar": {"translation_m": [1, 2], "rotation_xyzw": [0, 0, 0, 1]}}"#,
            r#"{"pano_from_lidar": {"translation_m": [1, 2, 3], "rotation_xyzw": [0, 0, 0, 2]}}"#,
            r#"{"results": {"T_lidar_camera": [1, 2, 3, "a", 0, 0, 1]}}"#,
        ] {
            assert!(matches!(from_json(bad), Err(Error::Parse { .. })), "{bad}");
        }
        for bad in
            ["", "<joint>", "<joint><parent link=\"a\"/><child link=\"b\"/><origin xyz=\"1 2\"/></joint>"]
        {
            assert!(matches!(from_urdf_joint(bad), Err(Error::Parse { .. })), "{bad}");
        }
        for bad in [
            "",
            "1 2 3",
            "--x 1 --frame-id a",
            "--x",
            "--bogus 1",
            "1 2 3 4 5 a b",
            "--x nan --frame-id a --child-frame-id b",
        ] {
            assert!(matches!(from_static_transform_publisher(bad), Err(Error::Parse { .. })), "{bad}");
        }
    }
}
