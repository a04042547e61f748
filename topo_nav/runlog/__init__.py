"""Run logs: every run written to one MCAP file (ROS 2 messages), read back, replayed.

Writing: :class:`RunLog` (an ``Observer`` of ``topo_nav.records``); commands use
:func:`add_log_arguments` and :func:`open_run_log`. Reading: :func:`read_run_log`
(complete or truncated files). Replay into rerun: ``topo_nav.runlog.replay``
(imports rerun; only the ``replay`` command loads it).

Topics and their types (standard messages open directly in ``rerun RUN.mcap``):

=============================  ==================================
``/camera/image/compressed``   sensor_msgs/msg/CompressedImage (jpeg)
``/tf``                        tf2_msgs/msg/TFMessage (world -> base_link)
``/ground_truth/pose``         geometry_msgs/msg/PoseStamped
``/target/pose``               geometry_msgs/msg/PoseStamped (home / target node)
``/cmd_vel``                   geometry_msgs/msg/Twist (step / cycle time)
``/rosout``                    rcl_interfaces/msg/Log (events)
``/homing/state``              topo_nav_msgs/msg/HomingState
``/nav/events``                topo_nav_msgs/msg/NavEvent
``/camera/features``           topo_nav_msgs/msg/ImageFeatures
``/map/keyframes``             topo_nav_msgs/msg/Keyframe
``/map/graph``                 topo_nav_msgs/msg/MapGraph
``/world/landmarks``           topo_nav_msgs/msg/Landmarks
``/world/walls``               topo_nav_msgs/msg/Walls
=============================  ==================================
"""

from ._cli import add_log_arguments, default_log_path, open_run_log
from ._messages import LogSetup
from ._reader import RunLogReader, check_mcap, read_run_log
from ._writer import END_METADATA, RUN_METADATA, RunLog, partial_path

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
