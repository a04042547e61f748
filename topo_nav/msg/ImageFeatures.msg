# Keypoints of one camera frame, pixel coordinates (x right, y down), row-major x, y.
std_msgs/Header header
float32[] keypoints_px   # every detected keypoint
float32[] matched_px     # current-image pixels of the inlier matches
