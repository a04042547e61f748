"""The ROS 2 topic names we publish and listen on by default, in one place.

The run log writes these; ``sim serve`` publishes the camera, ground truth and listens
on the velocity topic under the same names; ``follow --robot``, ``map record`` and the
bag reader default to them. The standard-message ones open directly in rerun, Foxglove
and ``ros2 bag``.
"""

from __future__ import annotations

TOPIC_IMAGE = "/camera/image/compressed"  #: sensor_msgs/msg/CompressedImage (jpeg)
TOPIC_CAMERA_INFO = "/camera/camera_info"  #: sensor_msgs/msg/CameraInfo, one per image
TOPIC_FEATURES = "/camera/features"  #: topo_nav_msgs/msg/ImageFeatures
TOPIC_ANNOTATIONS = "/camera/annotations"  #: foxglove_msgs/msg/ImageAnnotations (keypoints)
TOPIC_TF = "/tf"  #: tf2_msgs/msg/TFMessage, world -> base_link (ground truth)
TOPIC_TF_STATIC = "/tf_static"  #: tf2_msgs/msg/TFMessage, base_link -> camera (once)
TOPIC_CLOCK = "/clock"  #: rosgraph_msgs/msg/Clock, simulated runs only
TOPIC_POSE = "/ground_truth/pose"  #: geometry_msgs/msg/PoseStamped
TOPIC_PATH = "/ground_truth/path"  #: nav_msgs/msg/Path, the driven path so far
TOPIC_PATH_POINTS = "/ground_truth/path/points"  #: sensor_msgs/msg/PointCloud2 of it
TOPIC_ODOM = "/odom"  #: nav_msgs/msg/Odometry, the robot's own estimate (odom -> base_link)
TOPIC_TARGET_POSE = "/target/pose"  #: geometry_msgs/msg/PoseStamped, home / target node
TOPIC_CMD_VEL = "/cmd_vel"  #: geometry_msgs/msg/Twist, m/s and rad/s
TOPIC_ROSOUT = "/rosout"  #: rcl_interfaces/msg/Log, every event as text
TOPIC_HOMING = "/homing/state"  #: topo_nav_msgs/msg/HomingState
TOPIC_EVENTS = "/nav/events"  #: topo_nav_msgs/msg/NavEvent
TOPIC_KEYFRAMES = "/map/keyframes"  #: topo_nav_msgs/msg/Keyframe
TOPIC_MAP = "/map/graph"  #: topo_nav_msgs/msg/MapGraph
TOPIC_MAP_MARKERS = "/map/markers"  #: visualization_msgs/msg/MarkerArray: nodes, edges
TOPIC_MAP_POINTS = "/map/graph/points"  #: sensor_msgs/msg/PointCloud2: nodes, edges sampled
TOPIC_PLAN = "/plan"  #: nav_msgs/msg/Path through the planned route's nodes
TOPIC_ROUTE_MARKERS = "/route/markers"  #: visualization_msgs/msg/MarkerArray: route, start, goal
TOPIC_LANDMARKS = "/world/landmarks"  #: topo_nav_msgs/msg/Landmarks
TOPIC_WALLS = "/world/walls"  #: topo_nav_msgs/msg/Walls
TOPIC_WORLD_MARKERS = "/world/markers"  #: visualization_msgs/msg/MarkerArray: walls, landmarks
TOPIC_WORLD_POINTS = "/world/points"  #: sensor_msgs/msg/PointCloud2: walls sampled, landmarks

#: tf2's topics: transforms that change, and the ones that hold for good.
TF_TOPICS = (TOPIC_TF, TOPIC_TF_STATIC)
