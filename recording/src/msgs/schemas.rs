//! The `ros2msg` schema texts (rosbag2 format: definition, then each dependency after a line of 80 '=' and
//! `MSG: pkg/Name`) of every ROS 2 type we read or write. Texts only: no parsing, no encoding.
//!
//! Upstream definitions are from ros2/common_interfaces, ros2/rcl_interfaces, ros2/geometry2 and
//! Livox-SDK/livox_ros_driver2, with most comments trimmed; ours are `recording/msg/*.msg`.

/// The schema encoding of these texts in MCAP.
pub const SCHEMA_ENCODING: &str = "ros2msg";

/// The message encoding of ROS 2 channels in MCAP.
pub const MESSAGE_ENCODING: &str = "cdr";

macro_rules! dep {
    ($name:literal, $text:expr) => {
        concat!(
            "================================================================================\n",
            "MSG: ",
            $name,
            "\n",
            $text
        )
    };
}

macro_rules! time_msg {
    () => {
        "# This message communicates ROS Time defined here:
# https://design.ros2.org/articles/clock_and_time.html

# The seconds component, valid over all int32 values.
int32 sec

# The nanoseconds component, valid in the range [0, 10e9).
uint32 nanosec
"
    };
}

macro_rules! header_msg {
    () => {
        "# Standard metadata for higher-level stamped data types.
# This is generally used to communicate timestamped data
# in a particular coordinate frame.

# Two-integer timestamp that is expressed as seconds and nanoseconds.
builtin_interfaces/Time stamp

# Transform frame with which this data is associated.
string frame_id
"
    };
}

macro_rules! header_deps {
    () => {
        concat!(dep!("std_msgs/Header", header_msg!()), dep!("builtin_interfaces/Time", time_msg!()))
    };
}

macro_rules! point_field_msg {
    () => {
        "# This message holds the description of one point entry in the
# PointCloud2 message format.
uint8 INT8    = 1
uint8 UINT8   = 2
uint8 INT16   = 3
uint8 UINT16  = 4
uint8 INT32   = 5
uint8 UINT32  = 6
uint8 FLOAT32 = 7
uint8 FLOAT64 = 8

# Common PointField names are x, y, z, intensity, rgb, rgba
string name      # Name of field
uint32 offset    # Offset from start of point struct
uint8  datatype  # Datatype enumeration, see above
uint32 count     # How many elements in the field
"
    };
}

macro_rules! roi_msg {
    () => {
        "# This message is used to specify a region of interest within an image.
uint32 x_offset  # Leftmost pixel of the ROI
                 # (0 if the ROI includes the left edge of the image)
uint32 y_offset  # Topmost pixel of the ROI
                 # (0 if the ROI includes the top edge of the image)
uint32 height    # Height of ROI
uint32 width     # Width of ROI

# True if a distinct rectified ROI should be calculated from the \"raw\"
# ROI in this message. Typically this should be False if the full image
# is captured (ROI not used), and True if a subwindow is captured (ROI
# used).
bool do_rectify
"
    };
}

macro_rules! vector3_msg {
    () => {
        "# This represents a vector in free space.

float64 x
float64 y
float64 z
"
    };
}

macro_rules! point_msg {
    () => {
        "# This contains the position of a point in free space
float64 x
float64 y
float64 z
"
    };
}

macro_rules! quaternion_msg {
    () => {
        "# This represents an orientation in free space in quaternion form.

float64 x 0
float64 y 0
float64 z 0
float64 w 1
"
    };
}

macro_rules! pose_msg {
    () => {
        "# A representation of pose in free space, composed of position and orientation.

Point position
Quaternion orientation
"
    };
}

macro_rules! transform_msg {
    () => {
        "# This represents the transform between two coordinate frames in free space.

Vector3 translation
Quaternion rotation
"
    };
}

macro_rules! transform_stamped_msg {
    () => {
        "# This expresses a transform from coordinate frame header.frame_id
# to the coordinate frame child_frame_id at the time of header.stamp
#
# This message is mostly used by the
# <a href=\"https://docs.ros.org/en/rolling/p/tf2/\">tf2</a> package.
# See its documentation for more information.
#
# The child_frame_id is necessary in addition to the frame_id
# in the Header to communicate the full reference for the transform
# in a self contained message.

# The frame id in the header is used as the reference frame of this transform.
std_msgs/Header header

# The frame id of the child frame to which this transform points.
string child_frame_id

# Translation and rotation in 3-dimensions of child_frame_id from header.frame_id.
Transform transform
"
    };
}

macro_rules! custom_point_msg {
    () => {
        "# Livox costom pointcloud format.

uint32 offset_time      # offset time relative to the base time
float32 x               # X axis, unit:m
float32 y               # Y axis, unit:m
float32 z               # Z axis, unit:m
uint8 reflectivity      # reflectivity, 0~255
uint8 tag               # livox tag
uint8 line              # laser number in lidar
"
    };
}

/// `sensor_msgs/msg/CompressedImage`.
pub const COMPRESSED_IMAGE: &str = concat!(
    "# This message contains a compressed image.

std_msgs/Header header # Header timestamp should be acquisition time of image
                             # Header frame_id should be optical frame of camera
                             # origin of frame should be optical center of cameara
                             # +x should point to the right in the image
                             # +y should point down in the image
                             # +z should point into to plane of the image

string format                # Specifies the format of the data
                             #   Acceptable values differ by the image transport used:
                             #   - compressed_image_transport:
                             #       ORIG_PIXFMT; CODEC compressed [COMPRESSED_PIXFMT]
                             #     where:
                             #     - ORIG_PIXFMT is pixel format of the raw image, i.e.
                             #       the content of sensor_msgs/Image/encoding with
                             #       values from include/sensor_msgs/image_encodings.h
                             #     - CODEC is one of [jpeg, png, tiff]
                             #     - COMPRESSED_PIXFMT is only appended for color images
                             #       and is the pixel format used by the compression
                             #       algorithm. Valid values for jpeg encoding are:
                             #       [bgr8, rgb8]. Valid values for png encoding are:
                             #       [bgr8, rgb8, bgr16, rgb16].
                             #     If the field is empty or does not correspond to the
                             #     above pattern, the image is treated as bgr8 or mono8
                             #     jpeg image (depending on the number of channels).
                             #   - compressed_depth_image_transport:
                             #       ORIG_PIXFMT; compressedDepth CODEC
                             #     where:
                             #     - ORIG_PIXFMT is pixel format of the raw image, i.e.
                             #       the content of sensor_msgs/Image/encoding with
                             #       values from include/sensor_msgs/image_encodings.h
                             #       It is usually one of [16UC1, 32FC1].
                             #     - CODEC is one of [png, rvl]
                             #     If the field is empty or does not correspond to the
                             #     above pattern, the image is treated as png image.
                             #   - Other image transports can store whatever values they
                             #     need for successful decoding of the image. Refer to
                             #     documentation of the other transports for details.

uint8[] data                 # Compressed image buffer
",
    header_deps!()
);

/// `sensor_msgs/msg/Image`.
pub const IMAGE: &str = concat!(
    "# This message contains an uncompressed image
# (0, 0) is at top-left corner of image

std_msgs/Header header # Header timestamp should be acquisition time of image
                             # Header frame_id should be optical frame of camera
                             # origin of frame should be optical center of cameara
                             # +x should point to the right in the image
                             # +y should point down in the image
                             # +z should point into to plane of the image
                             # If the frame_id here and the frame_id of the CameraInfo
                             # message associated with the image conflict
                             # the behavior is undefined

uint32 height                # image height, that is, number of rows
uint32 width                 # image width, that is, number of columns

# The legal values for encoding are in file include/sensor_msgs/image_encodings.hpp
# If you want to standardize a new string format, join
# ros-users@lists.ros.org and send an email proposing a new encoding.

string encoding       # Encoding of pixels -- channel meaning, ordering, size
                      # taken from the list of strings in include/sensor_msgs/image_encodings.hpp

uint8 is_bigendian    # is this data bigendian?
uint32 step           # Full row length in bytes
uint8[] data          # actual matrix data, size is (step * rows)
",
    header_deps!()
);

/// `sensor_msgs/msg/PointCloud2`.
pub const POINT_CLOUD2: &str = concat!(
    "# This message holds a collection of N-dimensional points, which may
# contain additional information such as normals, intensity, etc. The
# point data is stored as a binary blob, its layout described by the
# contents of the \"fields\" array.
#
# The point cloud data may be organized 2d (image-like) or 1d (unordered).
# Point clouds organized as 2d images may be produced by camera depth sensors
# such as stereo or time-of-flight.

# Time of sensor data acquisition, and the coordinate frame ID (for 3d points).
std_msgs/Header header

# 2D structure of the point cloud. If the cloud is unordered, height is
# 1 and width is the length of the point cloud.
uint32 height
uint32 width

# Describes the channels and their layout in the binary data blob.
PointField[] fields

bool    is_bigendian # Is this data bigendian?
uint32  point_step   # Length of a point in bytes
uint32  row_step     # Length of a row in bytes
uint8[] data         # Actual point data, size is (row_step*height)

bool is_dense        # True if there are no invalid points
",
    header_deps!(),
    dep!("sensor_msgs/PointField", point_field_msg!())
);

/// `sensor_msgs/msg/CameraInfo`.
pub const CAMERA_INFO: &str = concat!(
    "# This message defines meta information for a camera. It should be in a
# camera namespace on topic \"camera_info\" and accompanied by up to five
# image topics named:
#
#   image_raw - raw data from the camera driver, possibly Bayer encoded
#   image            - monochrome, distorted
#   image_color      - color, distorted
#   image_rect       - monochrome, rectified
#   image_rect_color - color, rectified
#
# (Comments on the calibration parameters trimmed; see sensor_msgs/msg/CameraInfo.msg upstream.)

#######################################################################
#                     Image acquisition info                          #
#######################################################################

# Time of image acquisition, camera coordinate frame ID
std_msgs/Header header # Header timestamp should be acquisition time of image
                             # Header frame_id should be optical frame of camera
                             # origin of frame should be optical center of camera
                             # +x should point to the right in the image
                             # +y should point down in the image
                             # +z should point into the plane of the image

#######################################################################
#                      Calibration Parameters                         #
#######################################################################

# The image dimensions with which the camera was calibrated.
uint32 height
uint32 width

# The distortion model used. Supported models are listed in
# sensor_msgs/distortion_models.hpp. For most cameras, \"plumb_bob\" - a
# simple model of radial and tangential distortion - is sufficent.
string distortion_model

# The distortion parameters, size depending on the distortion model.
# For \"plumb_bob\", the 5 parameters are: (k1, k2, t1, t2, k3).
float64[] d

# Intrinsic camera matrix for the raw (distorted) images.
#     [fx  0 cx]
# K = [ 0 fy cy]
#     [ 0  0  1]
float64[9]  k # 3x3 row-major matrix

# Rectification matrix (stereo cameras only)
float64[9]  r # 3x3 row-major matrix

# Projection/camera matrix
#     [fx'  0  cx' Tx]
# P = [ 0  fy' cy' Ty]
#     [ 0   0   1   0]
float64[12] p # 3x4 row-major matrix

#######################################################################
#                      Operational Parameters                         #
#######################################################################

# Binning refers here to any camera setting which combines rectangular
#  neighborhoods of pixels into larger \"super-pixels.\" It reduces the
#  resolution of the output image to
#  (width / binning_x) x (height / binning_y).
# The default values binning_x = binning_y = 0 is considered the same
#  as binning_x = binning_y = 1 (no subsampling).
uint32 binning_x
uint32 binning_y

# Region of interest (subwindow of full camera resolution), given in
#  full resolution (unbinned) image coordinates. A particular ROI
#  always denotes the same window of pixels on the camera sensor,
#  regardless of binning settings.
# The default setting of roi (all values 0) is considered the same as
#  full resolution (roi.width = width, roi.height = height).
RegionOfInterest roi
",
    header_deps!(),
    dep!("sensor_msgs/RegionOfInterest", roi_msg!())
);

/// `tf2_msgs/msg/TFMessage`.
pub const TF_MESSAGE: &str = concat!(
    "geometry_msgs/TransformStamped[] transforms
",
    dep!("geometry_msgs/TransformStamped", transform_stamped_msg!()),
    header_deps!(),
    dep!("geometry_msgs/Transform", transform_msg!()),
    dep!("geometry_msgs/Vector3", vector3_msg!()),
    dep!("geometry_msgs/Quaternion", quaternion_msg!())
);

/// `livox_ros_driver2/msg/CustomMsg`.
pub const LIVOX_CUSTOM_MSG: &str = concat!(
    "# Livox publish pointcloud msg format.

std_msgs/Header header    # ROS standard message header
uint64 timebase          # The time of first point
uint32 point_num         # Total number of pointclouds
uint8  lidar_id          # Lidar device id number
uint8[3]  rsvd           # Reserved use
CustomPoint[] points     # Pointcloud data
",
    header_deps!(),
    dep!("livox_ros_driver2/CustomPoint", custom_point_msg!())
);

/// `humanoidpano_msgs/msg/BevMap` (`recording/msg/BevMap.msg`).
pub const BEV_MAP: &str = concat!(
    include_str!("../../msg/BevMap.msg"),
    header_deps!(),
    dep!("geometry_msgs/Pose", pose_msg!()),
    dep!("geometry_msgs/Point", point_msg!()),
    dep!("geometry_msgs/Quaternion", quaternion_msg!())
);

/// `humanoidpano_msgs/msg/SdaTrace` (`recording/msg/SdaTrace.msg`).
pub const SDA_TRACE: &str = concat!(
    include_str!("../../msg/SdaTrace.msg"),
    header_deps!(),
    dep!("humanoidpano_msgs/SdaQuery", include_str!("../../msg/SdaQuery.msg"))
);

/// Every type of this module: (canonical `pkg/msg/Name`, full schema text).
pub const ALL: [(&str, &str); 8] = [
    ("sensor_msgs/msg/CompressedImage", COMPRESSED_IMAGE),
    ("sensor_msgs/msg/Image", IMAGE),
    ("sensor_msgs/msg/PointCloud2", POINT_CLOUD2),
    ("sensor_msgs/msg/CameraInfo", CAMERA_INFO),
    ("tf2_msgs/msg/TFMessage", TF_MESSAGE),
    ("livox_ros_driver2/msg/CustomMsg", LIVOX_CUSTOM_MSG),
    ("humanoidpano_msgs/msg/BevMap", BEV_MAP),
    ("humanoidpano_msgs/msg/SdaTrace", SDA_TRACE),
];

/// `sensor_msgs/msg/Image` and `sensor_msgs/Image` both become `sensor_msgs/Image`.
pub fn short_type_name(schema_name: &str) -> std::borrow::Cow<'_, str> {
    match schema_name.split_once("/msg/") {
        Some((package, name)) => format!("{package}/{name}").into(),
        None => schema_name.into(),
    }
}

/// The full schema text of a known type, given as `pkg/msg/Name` or `pkg/Name`.
pub fn schema_text(schema_name: &str) -> Option<&'static str> {
    let wanted = short_type_name(schema_name);
    ALL.iter().find(|(name, _)| short_type_name(name) == wanted).map(|(_, text)| *text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_dependency_block_has_a_separator_and_a_name() {
        for (name, text) in ALL {
            let blocks: Vec<&str> = text.split(&format!("{}\n", "=".repeat(80))).collect();
            assert!(blocks.len() >= 3, "{name} lists its dependencies");
            for block in &blocks[1..] {
                let first = block.lines().next().unwrap();
                assert!(first.starts_with("MSG: ") && first.matches('/').count() == 1, "{name}: {first}");
            }
            assert!(text.contains("MSG: builtin_interfaces/Time\n"), "{name}");
        }
    }

    #[test]
    fn lookup_accepts_both_name_forms() {
        assert_eq!(schema_text("sensor_msgs/Image"), Some(IMAGE));
        assert_eq!(schema_text("sensor_msgs/msg/Image"), Some(IMAGE));
        assert_eq!(schema_text("humanoidpano_msgs/BevMap"), Some(BEV_MAP));
        assert_eq!(schema_text("sensor_msgs/msg/Imu"), None);
        assert!(BEV_MAP.starts_with(include_str!("../../msg/BevMap.msg")));
    }
}
