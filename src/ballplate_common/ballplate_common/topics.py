"""Topic names and the frame of the topic contract (pure Python; docs/interfaces.md).

Every name except ``/diagnostics`` and ``/clock`` is relative, so
``--ros-args -r __ns:=/plate2`` moves a whole rig into a namespace of its own.
"""

FRAME_ID = "plate"

BALL_POSITION = "ball/position"
#: Simulator only: the ball's true position (no screen noise, quantisation or
#: dropouts), so a simulated run can be scored against the truth.
BALL_TRUE_POSITION = "ball/true_position"
REFERENCE = "reference"
REFERENCE_ACCEL = "reference/accel"
SERVO_COMMAND = "servo/command"
SERVO_STATE = "servo/state"
#: An identification experiment's excitation, added to every command (controller).
SERVO_EXCITATION = "servo/excitation"
CONTROLLER_ERROR = "controller/error"
#: The consecutive compensator's adapted gain κ̂ (x, y), while its adaptation is on.
CONTROLLER_KAPPA = "controller/kappa"
PLATE_MARKERS = "plate/markers"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"
SERVO_JOINTS = ("servo_x", "servo_y")

# The topic contract's types (docs/interfaces.md): the recorder subscribes to each at
# once, before any publisher exists, so nothing a node publishes right after it
# starts is missed; the live view serves each with its schema.
CONTRACT_TYPES = {
    BALL_POSITION: "geometry_msgs/msg/PointStamped",
    BALL_TRUE_POSITION: "geometry_msgs/msg/PointStamped",
    REFERENCE: "geometry_msgs/msg/PointStamped",
    REFERENCE_ACCEL: "geometry_msgs/msg/Vector3Stamped",
    SERVO_COMMAND: "sensor_msgs/msg/JointState",
    SERVO_STATE: "sensor_msgs/msg/JointState",
    SERVO_EXCITATION: "sensor_msgs/msg/JointState",
    CONTROLLER_ERROR: "geometry_msgs/msg/Vector3Stamped",
    CONTROLLER_KAPPA: "geometry_msgs/msg/Vector3Stamped",
    PLATE_MARKERS: "visualization_msgs/msg/MarkerArray",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    CLOCK: "rosgraph_msgs/msg/Clock",
}
