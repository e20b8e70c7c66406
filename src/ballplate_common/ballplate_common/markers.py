"""plate/markers: the plate (a tilted cube) and the ball (a sphere) for RViz / Foxglove.

Shared by every node that stands for the rig (the simulated plant, the hardware
driver), so the picture is the same whichever runs.
"""

from __future__ import annotations

import math

from visualization_msgs.msg import Marker, MarkerArray

PLATE_THICKNESS_M = 0.004


def plate_and_ball(stamp, frame_id: str, plate_half_size_m: tuple[float, float],
                   plate_angle_rad: tuple[float, float], ball_radius_m: float,
                   ball_position_m: tuple[float, float] | None) -> MarkerArray:
    """``plate_angle_rad`` = (α about y, β about x); no ball marker when its position is
    unknown (``None``: the screen reports no contact)."""
    plate = Marker(ns="plate", id=0, type=Marker.CUBE, action=Marker.ADD)
    plate.header.frame_id, plate.header.stamp = frame_id, stamp
    plate.scale.x, plate.scale.y = 2 * plate_half_size_m[0], 2 * plate_half_size_m[1]
    plate.scale.z = PLATE_THICKNESS_M
    plate.pose.position.z = -PLATE_THICKNESS_M / 2
    alpha, beta = plate_angle_rad
    # Plate attitude as a quaternion (small rotations about y for α and x for β).
    q = plate.pose.orientation
    q.y = math.sin(alpha / 2)
    q.x = -math.sin(beta / 2)
    q.w = math.sqrt(max(0.0, 1 - q.x**2 - q.y**2))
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
