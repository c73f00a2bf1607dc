"""Topic names and message types: the contract between the nodes.

The names are written as a graph in the root namespace sees them (and as run
bags record them). The nodes create their endpoints with ``relative(name)``,
so a graph started in a namespace (``launch --namespace cell2``, or
``--ros-args -r __ns:=/cell2``) talks on ``/cell2/camera/ir/image_raw`` and
so on; ``/diagnostics`` and ``/clock`` stay global, as ROS 2 tools expect them.
"""

IMAGE = "/camera/ir/image_raw"
CAMERA_INFO = "/camera/ir/camera_info"  # a driver's sensor_msgs/CameraInfo, if it sends one
GROUND_TRUTH = "/gap/ground_truth"
# The gap's true width (PointStamped, y m) of each frame: rendered bags carry it.
GROUND_TRUTH_WIDTH = "/gap/ground_truth_width"
MEASUREMENT = "/gap/measurement"
# The ridge's width on the P1 row (PointStamped, y m; NaN where the frame shows no
# gap's ridge): the gap's width as the camera sees it.
GAP_WIDTH = "/gap/width"
ESTIMATE = "/gap/estimate"
ESTIMATE_PF = "/gap/estimate_pf"
ESTIMATE_KF = "/gap/estimate_kf"
# The gap's lateral position in the path frame (PointStamped, y m) at each frame's
# stamp: the head position the estimator filtered the frame at + its deviation.
PATH_POSITION = "/gap/path_position"
HEAD_POSITION = "/welding_head/position"
CMD_TWIST = "/welding_head/cmd_twist"
CMD_OFFSET = "/welding_head/cmd_offset"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"

IMAGE_TYPE = "sensor_msgs/msg/Image"
POINT_TYPE = "geometry_msgs/msg/PointStamped"
POSE_COV_TYPE = "geometry_msgs/msg/PoseWithCovarianceStamped"
TWIST_TYPE = "geometry_msgs/msg/TwistStamped"

TYPES = {
    IMAGE: IMAGE_TYPE,
    GROUND_TRUTH: POINT_TYPE,
    GROUND_TRUTH_WIDTH: POINT_TYPE,
    MEASUREMENT: POINT_TYPE,
    GAP_WIDTH: POINT_TYPE,
    ESTIMATE: POSE_COV_TYPE,
    ESTIMATE_PF: POSE_COV_TYPE,
    ESTIMATE_KF: POSE_COV_TYPE,
    PATH_POSITION: POINT_TYPE,
    HEAD_POSITION: POINT_TYPE,
    CMD_TWIST: TWIST_TYPE,
    CMD_OFFSET: POINT_TYPE,
}

# Written by `gap-tracking offline` only: the paper's own measurement, for comparison.
MEASUREMENT_REFERENCE = "/gap/measurement_reference"
TYPES[MEASUREMENT_REFERENCE] = POINT_TYPE

# Latency probes (sensor_msgs/TimeReference: header.stamp = the frame's stamp,
# time_ref = the system clock when the message left): the frame source publishes
# one right after each frame, offset_command one right after each command.
# cmd_sent - frame_sent is the frame-to-command latency, whatever the delay of
# whoever records them (the recorder's own receive times are not used).
FRAME_SENT = "/camera/ir/frame_sent"
CMD_SENT = "/welding_head/cmd_sent"
TIME_REFERENCE_TYPE = "sensor_msgs/msg/TimeReference"
TYPES[FRAME_SENT] = TIME_REFERENCE_TYPE
TYPES[CMD_SENT] = TIME_REFERENCE_TYPE
TYPES[DIAGNOSTICS] = "diagnostic_msgs/msg/DiagnosticArray"

# Each node says (std_msgs/Header, frame_id = its name) that its DDS endpoints
# are matched; the replay waits for them before the first frame.
GRAPH_READY = "/gap_tracking/ready"
# The replay says (std_msgs/Header, stamp = its last frame's) that its stream has
# ended cleanly: the command node then stops on purpose, not on a watchdog fault.
END_OF_STREAM = "/gap_tracking/end_of_stream"


# What the measurement found, for RViz and foxglove_bridge (debug_image, at most 30 Hz):
# the annotated frame (sensor_msgs/Image, bgr8, the weld advancing down) and the measured,
# estimated and true gap as markers in the seam frame (visualization_msgs/MarkerArray).
DEBUG_IMAGE = "/gap/debug_image"
MARKERS = "/gap/markers"

GLOBAL = (DIAGNOSTICS, CLOCK)

# What a run bag holds besides the frames (the recorder's default ``topics``; the launcher
# leaves out what nobody sends in the run).
RECORDED = (GROUND_TRUTH, MEASUREMENT, GAP_WIDTH, ESTIMATE, ESTIMATE_PF, ESTIMATE_KF,
            PATH_POSITION, CMD_TWIST, CMD_OFFSET, HEAD_POSITION, FRAME_SENT, CMD_SENT)


def relative(name: str) -> str:
    """The name a node creates its endpoint with: relative to the node's namespace
    (``/gap/estimate`` -> ``gap/estimate``), except the global topics."""
    return name if name in GLOBAL else name.lstrip("/")
