"""plate/markers and /tf: the plate and the ball for RViz / Foxglove.

Shared by every node that stands for the rig (the simulated plant, the hardware
driver), so the picture is the same whichever runs (``RigPicture``).

Where ``tf2_msgs`` is installed (a native Jazzy install), the rig publishes ``tf``
(``/tf`` in the root namespace) with ``world → plate``, the plate's tilt, and
``plate → ball``, the ball on it; the markers are then drawn in the tilted frame
``plate``, level in it. The ROS 2 pip wheels do not ship ``tf2_msgs``: there the
node says once that no ``/tf`` is published, and the markers carry the tilt
themselves, in the frame ``plate``, which is then the fixed frame to pick.
"""

from __future__ import annotations

import math

from geometry_msgs.msg import TransformStamped
from visualization_msgs.msg import Marker, MarkerArray

from ballplate_common.topics import FRAME_ID as PLATE_FRAME

PLATE_THICKNESS_M = 0.004
WORLD_FRAME = "world"
BALL_FRAME = "ball"


def plate_quaternion(plate_angle_rad: tuple[float, float]) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the plate's attitude, ``plate_angle_rad`` = (α, β): the two small
    rotations of the tilt axes, each half-angle on its own axis.

    The signs are the plant's (30a–b): ẍ = −k g sin α, so α > 0 sends the ball to −x
    and must raise the plate's +x edge, a rotation of −α about y; likewise β > 0
    raises the +y edge, +β about x.
    """
    alpha, beta = plate_angle_rad
    qx, qy = math.sin(beta / 2), -math.sin(alpha / 2)
    return qx, qy, 0.0, math.sqrt(max(0.0, 1 - qx**2 - qy**2))


def plate_and_ball(stamp, frame_id: str, plate_half_size_m: tuple[float, float],
                   plate_angle_rad: tuple[float, float], ball_radius_m: float,
                   ball_position_m: tuple[float, float] | None) -> MarkerArray:
    """``plate_angle_rad`` = (α, β), drawn as ``plate_quaternion`` turns them; no ball
    marker when its position is unknown (``None``: the screen reports no contact)."""
    plate = Marker(ns="plate", id=0, type=Marker.CUBE, action=Marker.ADD)
    plate.header.frame_id, plate.header.stamp = frame_id, stamp
    plate.scale.x, plate.scale.y = 2 * plate_half_size_m[0], 2 * plate_half_size_m[1]
    plate.scale.z = PLATE_THICKNESS_M
    plate.pose.position.z = -PLATE_THICKNESS_M / 2
    q = plate.pose.orientation
    q.x, q.y, q.z, q.w = plate_quaternion(plate_angle_rad)
    plate.color.r, plate.color.g, plate.color.b, plate.color.a = 0.6, 0.6, 0.65, 0.8
    ball = Marker(ns="ball", id=1, type=Marker.SPHERE)
    ball.header.frame_id, ball.header.stamp = frame_id, stamp
    if ball_position_m is None:
        ball.action = Marker.DELETE
    else:
        ball.action = Marker.ADD
        ball.scale.x = ball.scale.y = ball.scale.z = 2 * ball_radius_m
        ball.pose.position.x, ball.pose.position.y = ball_position_m
        ball.pose.position.z = ball_radius_m
        ball.pose.orientation.w = 1.0
        ball.color.r, ball.color.g, ball.color.b, ball.color.a = 0.8, 0.2, 0.1, 1.0
    return MarkerArray(markers=[plate, ball])


def rig_transforms(stamp, plate_angle_rad: tuple[float, float], ball_radius_m: float,
                   ball_position_m: tuple[float, float] | None) -> list[TransformStamped]:
    """``world → plate`` (the tilt, about the plate's centre) and, while the ball's
    position is known, ``plate → ball`` (its centre, a radius above the plate)."""
    tilt = TransformStamped(child_frame_id=PLATE_FRAME)
    tilt.header.frame_id, tilt.header.stamp = WORLD_FRAME, stamp
    r = tilt.transform.rotation
    r.x, r.y, r.z, r.w = plate_quaternion(plate_angle_rad)
    if ball_position_m is None:
        return [tilt]
    ball = TransformStamped(child_frame_id=BALL_FRAME)
    ball.header.frame_id, ball.header.stamp = PLATE_FRAME, stamp
    t = ball.transform.translation
    (t.x, t.y), t.z = ball_position_m, ball_radius_m
    ball.transform.rotation.w = 1.0
    return [tilt, ball]


def tf_message_type():
    """tf2_msgs/TFMessage where it is installed, else None (the pip wheels)."""
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:
        return None
    return TFMessage


NO_TF = ("no /tf: tf2_msgs is not installed (the ROS 2 pip wheels do not ship it); "
         f"in RViz or Foxglove pick '{PLATE_FRAME}' as the fixed frame")
# tf2_ros's TransformBroadcaster QoS: reliable, volatile, depth 100.
TF_DEPTH = 100


class RigPicture:
    """plate/markers and, where tf2_msgs is installed, ``tf``, for a node standing for
    the rig; says once (at its creation) when there is no /tf."""

    def __init__(self, node, markers_publisher, plate_half_size_m: tuple[float, float],
                 ball_radius_m: float) -> None:
        self._node = node
        self._markers = markers_publisher
        self._half = plate_half_size_m
        self._ball_radius = ball_radius_m
        tf_type = self._tf_type = tf_message_type()
        self._tf = None if tf_type is None else node.create_publisher(tf_type, "tf", TF_DEPTH)
        if self._tf is None:
            node.get_logger().info(NO_TF)

    def publish(self, plate_angle_rad: tuple[float, float],
                ball_position_m: tuple[float, float] | None) -> None:
        stamp = self._node.get_clock().now().to_msg()
        # With /tf the tilt is world → plate, and the plate is level in its own frame.
        drawn_tilt = (0.0, 0.0) if self._tf is not None else plate_angle_rad
        self._markers.publish(plate_and_ball(stamp, PLATE_FRAME, self._half, drawn_tilt,
                                             self._ball_radius, ball_position_m))
        if self._tf is not None:
            self._tf.publish(self._tf_type(transforms=rig_transforms(
                stamp, plate_angle_rad, self._ball_radius, ball_position_m)))
