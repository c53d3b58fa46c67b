# One BEV query traced through spherical deformable attention (HumanoidPano Eq. 2-6), part of SdaTrace.
# Angles are radians, positions on the feature map are continuous feature pixels (u right, v down, pixel
# (i, j) covers [i, i+1) x [j, j+1)). The per-sample arrays have num_heads * num_points entries of the
# enclosing SdaTrace, head-major: entry h * num_points + k is point k of head h.

uint32 layer                    # index of the decoder layer that produced this trace (0 = first)
uint32 row                      # BEV cell row of the query
uint32 col                      # BEV cell column of the query
float32[3] point_bev_m          # P: 3-D reference point (x, y, z) of the cell in the bev frame, metres
float32 phi_rad                 # S: azimuth atan2(y, x) of P (Eq. 2)
float32 theta_rad               # S: polar angle of P from +z, acos(z / |P|) (Eq. 2)
float32 dphi_rad                # SGC spherical offset added to phi (Eq. 3-4)
float32 dtheta_rad              # SGC spherical offset added to theta (Eq. 3-4)
float32 ref_u_px                # reference location on the feature map, column (feature pixels)
float32 ref_v_px                # reference location on the feature map, row (feature pixels)
float32[] sample_u_px           # sampling location per head x point, column (feature pixels, before wrapping)
float32[] sample_v_px           # sampling location per head x point, row (feature pixels)
float32[] weights               # attention weight per head x point (softmaxed over the points of each head)
