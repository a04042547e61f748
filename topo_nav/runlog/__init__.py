"""Run logs: every run written to one MCAP file (ROS 2 messages), read back, replayed.

Writing: :class:`RunLog` (an ``Observer`` of ``topo_nav.records``); commands use
:func:`add_log_arguments` and :func:`open_run_log`. Reading: :func:`read_run_log`
(complete or truncated files). Replay into rerun: ``topo_nav.runlog.replay``
(imports rerun; only the ``replay`` command loads it).

Topics and their types. Standard messages open directly in Foxglove, RViz and
``rerun RUN.mcap`` (rerun's loader draws PointCloud2, TF, poses, images, CameraInfo):

=============================  ===================================================
``/camera/image/compressed``   sensor_msgs/msg/CompressedImage (jpeg)
``/camera/camera_info``        sensor_msgs/msg/CameraInfo (same stamp and frame)
``/camera/annotations``        foxglove_msgs/msg/ImageAnnotations (keypoints)
``/tf``, ``/tf_static``        tf2_msgs/msg/TFMessage (world -> base_link; base_link -> camera)
``/clock``                     rosgraph_msgs/msg/Clock (simulated runs)
``/ground_truth/pose``         geometry_msgs/msg/PoseStamped
``/ground_truth/path``         nav_msgs/msg/Path (the driven path; ``/points``: PointCloud2)
``/odom``                      nav_msgs/msg/Odometry (odom -> base_link)
``/target/pose``               geometry_msgs/msg/PoseStamped (home / target node)
``/cmd_vel``                   geometry_msgs/msg/Twist (m/s, rad/s, by kinematics)
``/plan``                      nav_msgs/msg/Path (the planned route's nodes)
``/map/markers``               visualization_msgs/msg/MarkerArray (nodes, edges, labels)
``/route/markers``             visualization_msgs/msg/MarkerArray (route, start, goal)
``/world/markers``             visualization_msgs/msg/MarkerArray (walls, landmarks)
``/map/graph/points``          sensor_msgs/msg/PointCloud2 (nodes, edges sampled)
``/world/points``              sensor_msgs/msg/PointCloud2 (walls sampled, landmarks)
``/rosout``                    rcl_interfaces/msg/Log (events)
``/homing/state``              topo_nav_msgs/msg/HomingState
``/nav/events``                topo_nav_msgs/msg/NavEvent
``/camera/features``           topo_nav_msgs/msg/ImageFeatures
``/map/keyframes``             topo_nav_msgs/msg/Keyframe
``/map/graph``                 topo_nav_msgs/msg/MapGraph
``/world/landmarks``           topo_nav_msgs/msg/Landmarks
``/world/walls``               topo_nav_msgs/msg/Walls
=============================  ===================================================

Time: header stamps, log times and ``/clock`` are one clock, the wall clock when the
log opened plus the simulated time; a robot's own (Unix) stamps are kept as they are.
"""

from ._clock import LogSetup
from ._reader import RunLogReader, check_mcap, read_run_log
from ._writer import END_METADATA, RUN_METADATA, RunLog, partial_path
from .options import add_log_arguments, default_log_path, open_run_log

__all__ = [
    "END_METADATA",
    "RUN_METADATA",
    "LogSetup",
    "RunLog",
    "RunLogReader",
    "add_log_arguments",
    "check_mcap",
    "default_log_path",
    "open_run_log",
    "partial_path",
    "read_run_log",
]
