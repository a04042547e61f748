# One map-building decision on a frame (topo_nav.records.KeyframeRecord).
std_msgs/Header header
uint32 frame
bool is_keyframe
string node              # node id when kept; empty otherwise
uint32 matches
uint32 inliers
float64 rms_error_rad
string reason
bool has_pose            # ground truth known
float64[4] pose          # x, y, z, yaw (world frame)
