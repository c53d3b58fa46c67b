//! ROS 2 CDR decode and encode of the typed messages (sensor_msgs, tf2_msgs, livox_ros_driver2 and our
//! humanoidpano_msgs). Maps wire fields to `types.rs` structs only; no MCAP, no pixel or point parsing.

use glam::{DQuat, DVec3};
use humanoidpano::Isometry3;

use crate::msgs::cdr::{CdrReader, CdrWriter, Primitive as _};
use crate::msgs::schemas;
use crate::msgs::types::{
    BevMap, CameraInfo, CompressedImage, FieldType, Header, Image, LivoxCustomMsg, LivoxPoint, PointCloud2,
    PointField, RegionOfInterest, SdaQuery, SdaTrace, TfMessage, TransformStamped,
};
use crate::{Error, Result};

const NS_PER_SEC: u64 = 1_000_000_000;

/// A message type we can write as ROS 2 CDR.
pub trait Ros2Message {
    /// The type name, `pkg/msg/Name`.
    const SCHEMA_NAME: &'static str;

    /// The full `ros2msg` schema text (definition and dependencies).
    fn schema_text() -> &'static str;

    /// Appends the CDR payload of `self`.
    fn encode(&self, w: &mut CdrWriter) -> Result<()>;
}

/// The complete CDR message (encapsulation header included) of `msg`.
pub fn encode<M: Ros2Message>(msg: &M) -> Result<Vec<u8>> {
    let mut w = CdrWriter::new();
    msg.encode(&mut w)?;
    Ok(w.into_bytes())
}

fn invalid(what: &str, value: impl std::fmt::Display) -> Error {
    Error::InvalidValue { what: what.to_owned(), value: value.to_string() }
}

// ---------------------------------------------------------------------------------------------------------
// Shared pieces

/// `builtin_interfaces/Time` (int32 sec, uint32 nanosec) as ns since the epoch; negative times are
/// rejected because stamps are `u64`.
pub fn read_time(r: &mut CdrReader<'_>, what: &str) -> Result<u64> {
    let sec = r.read_i32(what)?;
    let nanosec = r.read_u32(what)?;
    let sec = u64::try_from(sec).map_err(|_| invalid(&format!("{what} (negative time)"), sec))?;
    Ok(sec * NS_PER_SEC + u64::from(nanosec))
}

pub fn write_time(w: &mut CdrWriter, stamp_ns: u64, what: &str) -> Result<()> {
    let sec = i32::try_from(stamp_ns / NS_PER_SEC).map_err(|_| {
        invalid(&format!("{what} (builtin_interfaces/Time seconds overflow int32)"), stamp_ns)
    })?;
    w.write_i32(sec);
    w.write_u32((stamp_ns % NS_PER_SEC) as u32);
    Ok(())
}

/// `std_msgs/Header`.
pub fn read_header(r: &mut CdrReader<'_>) -> Result<Header> {
    let stamp_ns = read_time(r, "header.stamp")?;
    let frame_id = r.read_string("header.frame_id")?;
    Ok(Header { stamp_ns, frame_id })
}

pub fn write_header(w: &mut CdrWriter, header: &Header) -> Result<()> {
    write_time(w, header.stamp_ns, "header.stamp")?;
    w.write_string(&header.frame_id, "header.frame_id")
}

/// A copy of a CDR message that begins with a `std_msgs/Header` (images, point clouds, ...) whose
/// `header.stamp` is moved by `shift_ns`, every other byte kept (either byte order). A stamp that would fall
/// before the epoch or past int32 seconds is an error.
pub fn shift_header_stamp(data: &[u8], shift_ns: i64) -> Result<Vec<u8>> {
    let mut r = CdrReader::new(data)?;
    let stamp_ns = read_time(&mut r, "header.stamp")?;
    let shifted = u64::try_from(stamp_ns as i128 + shift_ns as i128)
        .map_err(|_| invalid("header.stamp (shifted before the epoch)", stamp_ns))?;
    let sec = i32::try_from(shifted / NS_PER_SEC)
        .map_err(|_| invalid("header.stamp (builtin_interfaces/Time seconds overflow int32)", shifted))?;
    let nanosec = (shifted % NS_PER_SEC) as u32;
    let mut out = data.to_vec();
    // The stamp is the payload's first 8 bytes, right after the 4-byte encapsulation header.
    let (sec, nanosec) = if r.is_big_endian() {
        (sec.to_be_bytes(), nanosec.to_be_bytes())
    } else {
        (sec.to_le_bytes(), nanosec.to_le_bytes())
    };
    out[4..8].copy_from_slice(&sec);
    out[8..12].copy_from_slice(&nanosec);
    Ok(out)
}

/// A translation and quaternion from the wire as an isometry. Unit quaternions are kept bit-exact;
/// others are normalised; a zero or non-finite one is an error.
fn isometry_from_wire(translation: [f64; 3], xyzw: [f64; 4], what: &str) -> Result<Isometry3> {
    let rotation = DQuat::from_array(xyzw);
    let translation = DVec3::from_array(translation);
    if !rotation.is_finite() || !translation.is_finite() {
        return Err(invalid(&format!("{what} (non-finite)"), format!("{translation:?} {rotation:?}")));
    }
    let norm_sq = rotation.length_squared();
    if norm_sq < 1e-12 {
        return Err(invalid(&format!("{what} (zero quaternion)"), format!("{rotation:?}")));
    }
    if (norm_sq - 1.0).abs() < 1e-9 {
        Ok(Isometry3 { rotation, translation })
    } else {
        Ok(Isometry3::new(rotation, translation))
    }
}

/// `geometry_msgs/Point` + `Quaternion` (a Pose) or `Vector3` + `Quaternion` (a Transform): the same wire.
fn read_pose(r: &mut CdrReader<'_>, what: &str) -> Result<([f64; 3], [f64; 4])> {
    Ok((r.read_f64_array::<3>(what)?, r.read_f64_array::<4>(what)?))
}

fn write_pose(w: &mut CdrWriter, pose: &Isometry3) {
    w.write_array(&pose.translation.to_array());
    w.write_array(&pose.rotation.to_array());
}

fn read_sequence<'a, T>(
    r: &mut CdrReader<'a>,
    min_element_size: usize,
    what: &str,
    mut read: impl FnMut(&mut CdrReader<'a>) -> Result<T>,
) -> Result<Vec<T>> {
    let count = r.read_sequence_len(min_element_size, what)?;
    let mut out = Vec::with_capacity(count);
    for _ in 0..count {
        out.push(read(r)?);
    }
    Ok(out)
}

/// Checks that a per-cell (or per-sample) array has `expected` entries (or none, if `may_be_empty`).
fn check_len(what: &str, len: usize, expected: usize, may_be_empty: bool) -> Result<()> {
    if len == expected || (may_be_empty && len == 0) {
        Ok(())
    } else {
        Err(invalid(&format!("{what} length"), format!("{len}, expected {expected}")))
    }
}

// ---------------------------------------------------------------------------------------------------------
// sensor_msgs/msg/CompressedImage

pub fn decode_compressed_image(data: &[u8]) -> Result<CompressedImage<'_>> {
    let mut r = CdrReader::new(data)?;
    let header = read_header(&mut r)?;
    let format = r.read_string("CompressedImage.format")?;
    let data = r.read_byte_sequence("CompressedImage.data")?;
    Ok(CompressedImage { header, format, data })
}

impl Ros2Message for CompressedImage<'_> {
    const SCHEMA_NAME: &'static str = "sensor_msgs/msg/CompressedImage";
    fn schema_text() -> &'static str {
        schemas::COMPRESSED_IMAGE
    }
    fn encode(&self, w: &mut CdrWriter) -> Result<()> {
        let Self { header, format, data } = self;
        write_header(w, header)?;
        w.write_string(format, "CompressedImage.format")?;
        w.write_byte_sequence(data, "CompressedImage.data")
    }
}

// ---------------------------------------------------------------------------------------------------------
// sensor_msgs/msg/Image

pub fn decode_image(data: &[u8]) -> Result<Image<'_>> {
    let mut r = CdrReader::new(data)?;
    let header = read_header(&mut r)?;
    let height = r.read_u32("Image.height")?;
    let width = r.read_u32("Image.width")?;
    let encoding = r.read_string("Image.encoding")?;
    let is_bigendian = r.read_u8("Image.is_bigendian")? != 0;
    let step = r.read_u32("Image.step")?;
    let data = r.read_byte_sequence("Image.data")?;
    Ok(Image { header, height, width, encoding, is_bigendian, step, data })
}

impl Ros2Message for Image<'_> {
    const SCHEMA_NAME: &'static str = "sensor_msgs/msg/Image";
    fn schema_text() -> &'static str {
        schemas::IMAGE
    }
    fn encode(&self, w: &mut CdrWriter) -> Result<()> {
        let Self { header, height, width, encoding, is_bigendian, step, data } = self;
        write_header(w, header)?;
        w.write_u32(*height);
        w.write_u32(*width);
        w.write_string(encoding, "Image.encoding")?;
        w.write_u8(u8::from(*is_bigendian));
        w.write_u32(*step);
        w.write_byte_sequence(data, "Image.data")
    }
}

// ---------------------------------------------------------------------------------------------------------
// sensor_msgs/msg/PointCloud2

/// `sensor_msgs/PointField` datatype constant (1 = INT8 .. 8 = FLOAT64) to [`FieldType`].
pub fn field_type_from_ros(datatype: u8) -> Option<FieldType> {
    Some(match datatype {
        1 => FieldType::I8,
        2 => FieldType::U8,
        3 => FieldType::I16,
        4 => FieldType::U16,
        5 => FieldType::I32,
        6 => FieldType::U32,
        7 => FieldType::F32,
        8 => FieldType::F64,
        _ => return None,
    })
}

/// The `sensor_msgs/PointField` constant of a [`FieldType`]; 64-bit integers have none.
pub fn field_type_to_ros(datatype: FieldType) -> Option<u8> {
    Some(match datatype {
        FieldType::I8 => 1,
        FieldType::U8 => 2,
        FieldType::I16 => 3,
        FieldType::U16 => 4,
        FieldType::I32 => 5,
        FieldType::U32 => 6,
        FieldType::F32 => 7,
        FieldType::F64 => 8,
        FieldType::I64 | FieldType::U64 => return None,
    })
}

fn read_point_field(r: &mut CdrReader<'_>) -> Result<PointField> {
    let name = r.read_string("PointField.name")?;
    let offset = r.read_u32("PointField.offset")?;
    let raw = r.read_u8("PointField.datatype")?;
    let datatype =
        field_type_from_ros(raw).ok_or_else(|| invalid(&format!("PointField {name:?} datatype"), raw))?;
    let count = r.read_u32("PointField.count")?;
    Ok(PointField { name, offset, datatype, count })
}

pub fn decode_point_cloud2(data: &[u8]) -> Result<PointCloud2<'_>> {
    let mut r = CdrReader::new(data)?;
    let header = read_header(&mut r)?;
    let height = r.read_u32("PointCloud2.height")?;
    let width = r.read_u32("PointCloud2.width")?;
    // name (4) + offset (4) + datatype (1) + count (4)
    let fields = read_sequence(&mut r, 13, "PointCloud2.fields", read_point_field)?;
    let is_bigendian = r.read_bool("PointCloud2.is_bigendian")?;
    let point_step = r.read_u32("PointCloud2.point_step")?;
    let row_step = r.read_u32("PointCloud2.row_step")?;
    let data = r.read_byte_sequence("PointCloud2.data")?;
    let is_dense = r.read_bool("PointCloud2.is_dense")?;
    Ok(PointCloud2 {
        header,
        height,
        width,
        fields,
        is_bigendian,
        point_step,
        row_step,
        data,
        is_dense,
        pose: Isometry3::IDENTITY,
    })
}

impl Ros2Message for PointCloud2<'_> {
    const SCHEMA_NAME: &'static str = "sensor_msgs/msg/PointCloud2";
    fn schema_text() -> &'static str {
        schemas::POINT_CLOUD2
    }
    /// The `pose` is not part of the ROS message and must be the identity.
    fn encode(&self, w: &mut CdrWriter) -> Result<()> {
        let Self { header, height, width, fields, is_bigendian, point_step, row_step, data, is_dense, pose } =
            self;
        if *pose != Isometry3::IDENTITY {
            return Err(invalid(
                "PointCloud2.pose (sensor_msgs/PointCloud2 has no pose)",
                format!("{pose:?}"),
            ));
        }
        write_header(w, header)?;
        w.write_u32(*height);
        w.write_u32(*width);
        w.write_sequence_len(fields.len(), "PointCloud2.fields")?;
        for PointField { name, offset, datatype, count } in fields {
            w.write_string(name, "PointField.name")?;
            w.write_u32(*offset);
            let raw = field_type_to_ros(*datatype).ok_or_else(|| {
                invalid(&format!("PointField {name:?} datatype (no ROS constant)"), format!("{datatype:?}"))
            })?;
            w.write_u8(raw);
            w.write_u32(*count);
        }
        w.write_bool(*is_bigendian);
        w.write_u32(*point_step);
        w.write_u32(*row_step);
        w.write_byte_sequence(data, "PointCloud2.data")?;
        w.write_bool(*is_dense);
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------------------
// sensor_msgs/msg/CameraInfo

pub fn decode_camera_info(data: &[u8]) -> Result<CameraInfo> {
    let mut r = CdrReader::new(data)?;
    let header = read_header(&mut r)?;
    let height = r.read_u32("CameraInfo.height")?;
    let width = r.read_u32("CameraInfo.width")?;
    let distortion_model = r.read_string("CameraInfo.distortion_model")?;
    let d = r.read_f64_sequence("CameraInfo.d")?;
    let k = r.read_f64_array::<9>("CameraInfo.k")?;
    let rect = r.read_f64_array::<9>("CameraInfo.r")?;
    let p = r.read_f64_array::<12>("CameraInfo.p")?;
    let binning_x = r.read_u32("CameraInfo.binning_x")?;
    let binning_y = r.read_u32("CameraInfo.binning_y")?;
    let roi = RegionOfInterest {
        x_offset: r.read_u32("CameraInfo.roi.x_offset")?,
        y_offset: r.read_u32("CameraInfo.roi.y_offset")?,
        height: r.read_u32("CameraInfo.roi.height")?,
        width: r.read_u32("CameraInfo.roi.width")?,
        do_rectify: r.read_bool("CameraInfo.roi.do_rectify")?,
    };
    Ok(CameraInfo { header, height, width, distortion_model, d, k, r: rect, p, binning_x, binning_y, roi })
}

impl Ros2Message for CameraInfo {
    const SCHEMA_NAME: &'static str = "sensor_msgs/msg/CameraInfo";
    fn schema_text() -> &'static str {
        schemas::CAMERA_INFO
    }
    fn encode(&self, w: &mut CdrWriter) -> Result<()> {
        let Self { header, height, width, distortion_model, d, k, r, p, binning_x, binning_y, roi } = self;
        write_header(w, header)?;
        w.write_u32(*height);
        w.write_u32(*width);
        w.write_string(distortion_model, "CameraInfo.distortion_model")?;
        w.write_sequence(d, "CameraInfo.d")?;
        w.write_array(k);
        w.write_array(r);
        w.write_array(p);
        w.write_u32(*binning_x);
        w.write_u32(*binning_y);
        let RegionOfInterest { x_offset, y_offset, height, width, do_rectify } = roi;
        w.write_u32(*x_offset);
        w.write_u32(*y_offset);
        w.write_u32(*height);
        w.write_u32(*width);
        w.write_bool(*do_rectify);
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------------------
// tf2_msgs/msg/TFMessage

fn read_transform_stamped(r: &mut CdrReader<'_>) -> Result<TransformStamped> {
    let header = read_header(r)?;
    let child_frame_id = r.read_string("TransformStamped.child_frame_id")?;
    let (translation, rotation) = read_pose(r, "TransformStamped.transform")?;
    let parent_from_child = isometry_from_wire(
        translation,
        rotation,
        &format!("transform {}_from_{}", header.frame_id, child_frame_id),
    )?;
    Ok(TransformStamped { header, child_frame_id, parent_from_child })
}

pub fn decode_tf_message(data: &[u8]) -> Result<TfMessage> {
    let mut r = CdrReader::new(data)?;
    // stamp (8) + frame_id (4) + child_frame_id (4) + 7 float64 (56)
    let transforms = read_sequence(&mut r, 72, "TFMessage.transforms", read_transform_stamped)?;
    Ok(TfMessage { transforms })
}

impl Ros2Message for TfMessage {
    const SCHEMA_NAME: &'static str = "tf2_msgs/msg/TFMessage";
    fn schema_text() -> &'static str {
        schemas::TF_MESSAGE
    }
    fn encode(&self, w: &mut CdrWriter) -> Result<()> {
        w.write_sequence_len(self.transforms.len(), "TFMessage.transforms")?;
        for TransformStamped { header, child_frame_id, parent_from_child } in &self.transforms {
            write_header(w, header)?;
            w.write_string(child_frame_id, "TransformStamped.child_frame_id")?;
            write_pose(w, parent_from_child);
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------------------
// livox_ros_driver2/msg/CustomMsg

/// Bytes of one `CustomPoint` with its trailing padding: offset_time (4), xyz (12), 3 bytes, 1 pad.
const LIVOX_POINT_STRIDE: usize = 20;

/// The points of a CustomMsg in one bulk read: after the (4-aligned) count, point i starts at
/// `20 * i`, and the last one has no trailing pad.
fn read_livox_points(r: &mut CdrReader<'_>) -> Result<Vec<LivoxPoint>> {
    let count = r.read_sequence_len(LIVOX_POINT_STRIDE - 1, "CustomMsg.points")?;
    if count == 0 {
        return Ok(Vec::new());
    }
    let bytes = r.take(count * LIVOX_POINT_STRIDE - 1, "CustomMsg.points")?;
    let big_endian = r.is_big_endian();
    let u32_at = |p: &[u8], at: usize| u32::from_bytes(&p[at..at + 4], big_endian);
    let f32_at = |p: &[u8], at: usize| f32::from_bytes(&p[at..at + 4], big_endian);
    Ok(bytes
        .chunks(LIVOX_POINT_STRIDE)
        .map(|p| LivoxPoint {
            offset_time: u32_at(p, 0),
            x: f32_at(p, 4),
            y: f32_at(p, 8),
            z: f32_at(p, 12),
            reflectivity: p[16],
            tag: p[17],
            line: p[18],
        })
        .collect())
}

pub fn decode_livox_custom(data: &[u8]) -> Result<LivoxCustomMsg> {
    let mut r = CdrReader::new(data)?;
    let header = read_header(&mut r)?;
    let timebase = r.read_u64("CustomMsg.timebase")?;
    let point_num = r.read_u32("CustomMsg.point_num")?;
    let lidar_id = r.read_u8("CustomMsg.lidar_id")?;
    let rsvd = r.read_byte_array::<3>("CustomMsg.rsvd")?;
    let points = read_livox_points(&mut r)?;
    Ok(LivoxCustomMsg { header, timebase, point_num, lidar_id, rsvd, points })
}

impl Ros2Message for LivoxCustomMsg {
    const SCHEMA_NAME: &'static str = "livox_ros_driver2/msg/CustomMsg";
    fn schema_text() -> &'static str {
        schemas::LIVOX_CUSTOM_MSG
    }
    fn encode(&self, w: &mut CdrWriter) -> Result<()> {
        let Self { header, timebase, point_num, lidar_id, rsvd, points } = self;
        write_header(w, header)?;
        w.write_u64(*timebase);
        w.write_u32(*point_num);
        w.write_u8(*lidar_id);
        w.write_raw(rsvd);
        w.write_sequence_len(points.len(), "CustomMsg.points")?;
        for LivoxPoint { offset_time, x, y, z, reflectivity, tag, line } in points {
            w.write_u32(*offset_time);
            w.write_array(&[*x, *y, *z]);
            w.write_raw(&[*reflectivity, *tag, *line]);
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------------------
// humanoidpano_msgs/msg/BevMap

pub fn decode_bev_map(data: &[u8]) -> Result<BevMap> {
    let mut r = CdrReader::new(data)?;
    let header = read_header(&mut r)?;
    let map_frame_id = r.read_string("BevMap.map_frame_id")?;
    let has_origin = r.read_bool("BevMap.has_origin")?;
    let (translation, rotation) = read_pose(&mut r, "BevMap.origin")?;
    let parent_from_bev =
        if has_origin { Some(isometry_from_wire(translation, rotation, "BevMap.origin")?) } else { None };
    let rows = r.read_u32("BevMap.rows")?;
    let cols = r.read_u32("BevMap.cols")?;
    let resolution_m = r.read_f32("BevMap.resolution_m")?;
    let labels = r.read_byte_sequence("BevMap.labels")?.to_vec();
    let observed = r.read_byte_sequence("BevMap.observed")?.to_vec();
    let heights = r.read_f32_sequence("BevMap.heights")?;
    let confidence = r.read_f32_sequence("BevMap.confidence")?;
    let cells = (rows as usize)
        .checked_mul(cols as usize)
        .ok_or_else(|| invalid("BevMap rows x cols", format!("{rows} x {cols}")))?;
    check_len("BevMap.labels", labels.len(), cells, false)?;
    check_len("BevMap.observed", observed.len(), cells, true)?;
    check_len("BevMap.heights", heights.len(), cells, true)?;
    check_len("BevMap.confidence", confidence.len(), cells, true)?;
    Ok(BevMap {
        header,
        map_frame_id,
        parent_from_bev,
        rows,
        cols,
        resolution_m,
        labels,
        observed,
        heights,
        confidence,
    })
}

impl Ros2Message for BevMap {
    const SCHEMA_NAME: &'static str = "humanoidpano_msgs/msg/BevMap";
    fn schema_text() -> &'static str {
        schemas::BEV_MAP
    }
    fn encode(&self, w: &mut CdrWriter) -> Result<()> {
        let Self {
            header,
            map_frame_id,
            parent_from_bev,
            rows,
            cols,
            resolution_m,
            labels,
            observed,
            heights,
            confidence,
        } = self;
        let cells = self.cell_count();
        check_len("BevMap.labels", labels.len(), cells, false)?;
        check_len("BevMap.observed", observed.len(), cells, true)?;
        check_len("BevMap.heights", heights.len(), cells, true)?;
        check_len("BevMap.confidence", confidence.len(), cells, true)?;
        write_header(w, header)?;
        w.write_string(map_frame_id, "BevMap.map_frame_id")?;
        w.write_bool(parent_from_bev.is_some());
        write_pose(w, &parent_from_bev.unwrap_or(Isometry3::IDENTITY));
        w.write_u32(*rows);
        w.write_u32(*cols);
        w.write_f32(*resolution_m);
        w.write_byte_sequence(labels, "BevMap.labels")?;
        w.write_byte_sequence(observed, "BevMap.observed")?;
        w.write_sequence(heights, "BevMap.heights")?;
        w.write_sequence(confidence, "BevMap.confidence")
    }
}

// ---------------------------------------------------------------------------------------------------------
// humanoidpano_msgs/msg/SdaTrace

fn read_sda_query(r: &mut CdrReader<'_>, samples: usize) -> Result<SdaQuery> {
    let layer = r.read_u32("SdaQuery.layer")?;
    let row = r.read_u32("SdaQuery.row")?;
    let col = r.read_u32("SdaQuery.col")?;
    let point_bev_m = r.read_f32_array::<3>("SdaQuery.point_bev_m")?;
    let [phi_rad, theta_rad, dphi_rad, dtheta_rad, ref_u_px, ref_v_px] =
        r.read_f32_array::<6>("SdaQuery angles and reference")?;
    let sample_u_px = r.read_f32_sequence("SdaQuery.sample_u_px")?;
    let sample_v_px = r.read_f32_sequence("SdaQuery.sample_v_px")?;
    let weights = r.read_f32_sequence("SdaQuery.weights")?;
    check_len("SdaQuery.sample_u_px", sample_u_px.len(), samples, false)?;
    check_len("SdaQuery.sample_v_px", sample_v_px.len(), samples, false)?;
    check_len("SdaQuery.weights", weights.len(), samples, false)?;
    Ok(SdaQuery {
        layer,
        row,
        col,
        point_bev_m,
        phi_rad,
        theta_rad,
        dphi_rad,
        dtheta_rad,
        ref_u_px,
        ref_v_px,
        sample_u_px,
        sample_v_px,
        weights,
    })
}

fn sda_samples(num_heads: u32, num_points: u32) -> Result<usize> {
    (num_heads as usize)
        .checked_mul(num_points as usize)
        .ok_or_else(|| invalid("SdaTrace num_heads x num_points", format!("{num_heads} x {num_points}")))
}

pub fn decode_sda_trace(data: &[u8]) -> Result<SdaTrace> {
    let mut r = CdrReader::new(data)?;
    let header = read_header(&mut r)?;
    let model = r.read_string("SdaTrace.model")?;
    let [num_layers, num_heads, num_points, feature_width, feature_height] =
        r.read_u32_array::<5>("SdaTrace sizes")?;
    let samples = sda_samples(num_heads, num_points)?;
    // 3 uint32 + float32[3] + 6 float32 + three sequence counts
    let queries = read_sequence(&mut r, 60, "SdaTrace.queries", |r| read_sda_query(r, samples))?;
    Ok(SdaTrace { header, model, num_layers, num_heads, num_points, feature_width, feature_height, queries })
}

impl Ros2Message for SdaTrace {
    const SCHEMA_NAME: &'static str = "humanoidpano_msgs/msg/SdaTrace";
    fn schema_text() -> &'static str {
        schemas::SDA_TRACE
    }
    fn encode(&self, w: &mut CdrWriter) -> Result<()> {
        let Self { header, model, num_layers, num_heads, num_points, feature_width, feature_height, queries } =
            self;
        let samples = sda_samples(*num_heads, *num_points)?;
        write_header(w, header)?;
        w.write_string(model, "SdaTrace.model")?;
        w.write_array(&[*num_layers, *num_heads, *num_points, *feature_width, *feature_height]);
        w.write_sequence_len(queries.len(), "SdaTrace.queries")?;
        for q in queries {
            let SdaQuery {
                layer,
                row,
                col,
                point_bev_m,
                phi_rad,
                theta_rad,
                dphi_rad,
                dtheta_rad,
                ref_u_px,
                ref_v_px,
                sample_u_px,
                sample_v_px,
                weights,
            } = q;
            check_len("SdaQuery.sample_u_px", sample_u_px.len(), samples, false)?;
            check_len("SdaQuery.sample_v_px", sample_v_px.len(), samples, false)?;
            check_len("SdaQuery.weights", weights.len(), samples, false)?;
            w.write_array(&[*layer, *row, *col]);
            w.write_array(point_bev_m);
            w.write_array(&[*phi_rad, *theta_rad, *dphi_rad, *dtheta_rad, *ref_u_px, *ref_v_px]);
            w.write_sequence(sample_u_px, "SdaQuery.sample_u_px")?;
            w.write_sequence(sample_v_px, "SdaQuery.sample_v_px")?;
            w.write_sequence(weights, "SdaQuery.weights")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header { stamp_ns: 1_700_000_000_123_456_789, frame_id: "pano".into() }
    }

    #[test]
    fn a_shifted_header_stamp_changes_those_8_bytes_only() {
        let image = Image {
            header: Header { stamp_ns: 2_000_000_003, frame_id: "p".into() },
            height: 1,
            width: 2,
            encoding: "mono8".into(),
            is_bigendian: false,
            step: 2,
            data: &[7, 9],
        };
        let bytes = encode(&image).unwrap();
        // 35 ms earlier: 1.965000003 s.
        let shifted = shift_header_stamp(&bytes, -35_000_000).unwrap();
        assert_eq!(&shifted[4..12], &[1, 0, 0, 0, 0x43, 0xbb, 0x84, 0x39]);
        assert_eq!((&shifted[..4], &shifted[12..]), (&bytes[..4], &bytes[12..]));
        assert_eq!(decode_image(&shifted).unwrap().header.stamp_ns, 1_965_000_003);
        // Big-endian CDR keeps its byte order.
        let mut be = vec![0, 0, 0, 0, 0, 0, 0, 2, 0, 0, 0, 3];
        be.extend([0, 0, 0, 2, b'p', 0, 0, 0]);
        let moved = shift_header_stamp(&be, 1_000_000_000).unwrap();
        assert_eq!(&moved[4..12], &[0, 0, 0, 3, 0, 0, 0, 3]);
        assert!(shift_header_stamp(&bytes, -3_000_000_000).is_err());
        assert!(shift_header_stamp(&bytes[..8], 1).is_err());
    }

    #[test]
    fn image_wire_bytes_are_exact() {
        let image = Image {
            header: Header { stamp_ns: 2_000_000_003, frame_id: "p".into() },
            height: 1,
            width: 2,
            encoding: "mono8".into(),
            is_bigendian: false,
            step: 2,
            data: &[7, 9],
        };
        let bytes = encode(&image).unwrap();
        #[rustfmt::skip]
        let expected: Vec<u8> = vec![
            0, 1, 0, 0,
            2, 0, 0, 0, 3, 0, 0, 0,         // stamp sec, nanosec
            2, 0, 0, 0, b'p', 0, 0, 0,      // frame_id "p" + pad
            1, 0, 0, 0, 2, 0, 0, 0,         // height, width
            6, 0, 0, 0, b'm', b'o', b'n', b'o', b'8', 0, // encoding
            0, 0,                           // is_bigendian, pad to 4
            2, 0, 0, 0,                     // step (payload offset 36)
            2, 0, 0, 0, 7, 9,               // data
        ];
        assert_eq!(bytes, expected);
        assert_eq!(decode_image(&bytes).unwrap(), image);
    }

    #[test]
    fn bev_map_round_trip_and_length_checks() {
        let map = BevMap {
            header: Header { stamp_ns: 5, frame_id: "odom".into() },
            map_frame_id: "bev".into(),
            parent_from_bev: Some(Isometry3::from_translation(DVec3::new(1.0, 2.0, 0.5))),
            rows: 2,
            cols: 3,
            resolution_m: 0.02,
            labels: vec![0, 1, 2, 3, 4, 20],
            observed: vec![1, 1, 0, 1, 0, 1],
            heights: vec![0.1, 0.2, f32::NAN, 0.4, f32::NAN, -0.3],
            confidence: vec![],
        };
        let bytes = encode(&map).unwrap();
        let back = decode_bev_map(&bytes).unwrap();
        assert_eq!(back.labels, map.labels);
        assert_eq!(back.parent_from_bev, map.parent_from_bev);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back.heights), bits(&map.heights));
        assert!(back.confidence.is_empty());

        let mut bad = map.clone();
        bad.labels.pop();
        assert!(matches!(encode(&bad), Err(Error::InvalidValue { .. })));
    }

    #[test]
    fn tf_quaternions_are_normalised_and_zero_is_rejected() {
        let mut w = CdrWriter::new();
        w.write_sequence_len(1, "t").unwrap();
        write_header(&mut w, &header()).unwrap();
        w.write_string("livox_frame", "c").unwrap();
        w.write_array(&[1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 2.0]);
        let tf = decode_tf_message(w.as_bytes()).unwrap();
        assert_eq!(tf.transforms[0].parent_from_child.rotation, DQuat::IDENTITY);

        let mut zero = w.into_bytes();
        let len = zero.len();
        zero[len - 8..].copy_from_slice(&0.0f64.to_le_bytes());
        assert!(matches!(decode_tf_message(&zero), Err(Error::InvalidValue { .. })));
    }

    #[test]
    fn times_outside_ros_range_are_errors() {
        let mut w = CdrWriter::new();
        assert!(write_time(&mut w, u64::MAX, "t").is_err());
        let mut w = CdrWriter::new();
        w.write_i32(-1);
        w.write_u32(0);
        let bytes = w.into_bytes();
        let mut r = CdrReader::new(&bytes).unwrap();
        assert!(matches!(read_time(&mut r, "t"), Err(Error::InvalidValue { .. })));
    }

    #[test]
    fn unknown_point_field_datatype_is_an_error() {
        let cloud = PointCloud2 {
            header: header(),
            height: 1,
            width: 0,
            fields: vec![PointField { name: "x".into(), offset: 0, datatype: FieldType::F32, count: 1 }],
            is_bigendian: false,
            point_step: 4,
            row_step: 0,
            data: &[],
            is_dense: true,
            pose: Isometry3::IDENTITY,
        };
        let mut bytes = encode(&cloud).unwrap();
        assert_eq!(decode_point_cloud2(&bytes).unwrap(), cloud);
        // datatype byte: encapsulation, header (8 + 4 + 5, padded to 20), height, width, count,
        // name (4 + 2, padded by 2), offset
        let datatype_at = 4 + 20 + 4 + 4 + 4 + 6 + 2 + 4;
        assert_eq!(bytes[datatype_at], 7);
        bytes[datatype_at] = 9;
        assert!(matches!(decode_point_cloud2(&bytes), Err(Error::InvalidValue { .. })));
    }

    #[test]
    fn livox_points_decode_in_both_byte_orders() {
        let points = [(7u32, [1.0f32, -2.0, 0.5], [10u8, 0x10, 3]), (9, [4.0, 5.0, 6.0], [20, 0, 1])];
        for big_endian in [false, true] {
            let mut data = vec![0, u8::from(!big_endian), 0, 0];
            let u32b = |v: u32| if big_endian { v.to_be_bytes() } else { v.to_le_bytes() };
            let f32b = |v: f32| if big_endian { v.to_be_bytes() } else { v.to_le_bytes() };
            data.extend_from_slice(&u32b(0)); // stamp sec
            data.extend_from_slice(&u32b(5)); // stamp nanosec
            data.extend_from_slice(&u32b(1)); // frame_id "" (NUL only)
            data.extend_from_slice(&[0, 0, 0, 0]); // NUL + pad to 16 for the u64
            data.extend_from_slice(&if big_endian { 99u64.to_be_bytes() } else { 99u64.to_le_bytes() });
            data.extend_from_slice(&u32b(2)); // point_num
            data.extend_from_slice(&[1, 0, 0, 0]); // lidar_id, rsvd
            data.extend_from_slice(&u32b(2)); // points count
            for (i, (t, xyz, bytes)) in points.iter().enumerate() {
                data.extend_from_slice(&u32b(*t));
                xyz.iter().for_each(|v| data.extend_from_slice(&f32b(*v)));
                data.extend_from_slice(bytes);
                if i == 0 {
                    data.push(0);
                }
            }
            let msg = decode_livox_custom(&data).unwrap();
            assert_eq!(msg.header.stamp_ns, 5);
            assert_eq!(msg.timebase, 99);
            assert_eq!(msg.points.len(), 2);
            assert_eq!(
                msg.points[1],
                LivoxPoint { offset_time: 9, x: 4.0, y: 5.0, z: 6.0, reflectivity: 20, tag: 0, line: 1 }
            );
            assert_eq!(msg.points[0].line, 3);
            if !big_endian {
                assert_eq!(encode(&msg).unwrap(), data);
            }
            assert!(decode_livox_custom(&data[..data.len() - 1]).is_err());
        }
    }
}
