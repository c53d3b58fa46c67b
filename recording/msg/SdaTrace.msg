# Spherical deformable attention trace of one panorama frame (/humanoidpano/sda): for a selection of BEV
# queries, where the model looked on the panoramic feature map and with which weights.

std_msgs/Header header          # stamp: time of the panorama frame; frame_id: frame of point_bev_m (normally "bev")
string model                    # model / config name that produced the trace
uint32 num_layers               # number of decoder layers of the model
uint32 num_heads                # attention heads per query
uint32 num_points               # sampling points per head
uint32 feature_width            # width of the feature map, feature pixels
uint32 feature_height           # height of the feature map, feature pixels
SdaQuery[] queries              # the traced queries, any order, any layers
