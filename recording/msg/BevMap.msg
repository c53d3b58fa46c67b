# A bird's-eye-view semantic map of HumanoidPano: ground truth (/humanoidpano/bev/gt) or a prediction
# (/humanoidpano/bev/pred). The grid is square in the gravity-aligned `bev` frame and centred on its origin:
# cell (row r, col c) has its centre at x = (rows/2 - r - 0.5) * resolution_m,
# y = (cols/2 - c - 0.5) * resolution_m (forward is up, left is left in the BEV image).
# Every per-cell array is row-major, row 0 first, and holds rows * cols entries (or none, where allowed).

# Class ids of the 360BEV-Matterport table (21 classes including void).
uint8 CLASS_VOID=0
uint8 CLASS_WALL=1
uint8 CLASS_FLOOR=2
uint8 CLASS_CHAIR=3
uint8 CLASS_DOOR=4
uint8 CLASS_TABLE=5
uint8 CLASS_PICTURE=6
uint8 CLASS_FURNITURE=7
uint8 CLASS_OBJECTS=8
uint8 CLASS_WINDOW=9
uint8 CLASS_SOFA=10
uint8 CLASS_BED=11
uint8 CLASS_SINK=12
uint8 CLASS_STAIRS=13
uint8 CLASS_CEILING=14
uint8 CLASS_TOILET=15
uint8 CLASS_MIRROR=16
uint8 CLASS_SHOWER=17
uint8 CLASS_BATHTUB=18
uint8 CLASS_COUNTER=19
uint8 CLASS_SHELVING=20

std_msgs/Header header          # stamp: time of the panorama frame; frame_id: parent frame of `origin` (e.g. odom), may be empty
string map_frame_id             # frame of the grid itself, normally "bev"
bool has_origin                 # whether `origin` is valid
geometry_msgs/Pose origin       # pose of the map frame's origin in header.frame_id (parent_from_bev); ignored unless has_origin
uint32 rows                     # R, number of rows (along -x)
uint32 cols                     # C, number of columns (along -y)
float32 resolution_m            # edge length of one square cell, metres
uint8[] labels                  # R*C class ids (CLASS_* above)
uint8[] observed                # R*C mask, 1 = the cell received at least one depth point; empty = all observed
float32[] heights               # R*C maximum z in the map frame of the points in the cell, metres (NaN where unobserved); may be empty
float32[] confidence            # R*C maximum softmax probability of a prediction, in [0, 1]; empty when absent (ground truth)
