"""The rig's picture (plate/markers) and its transforms: the plate drawn as the plant
tilts it, so that the ball in the picture rolls the way the plant rolls it."""

from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from scipy.spatial.transform import Rotation

from ballplate_common import markers
from ballplate_sim.plant import Plant, PlantParams


def _rotation(q) -> Rotation:
    return Rotation.from_quat([q.x, q.y, q.z, q.w])


def _tilted_plant(servo_rad: tuple[float, float]) -> Plant:
    """The plant with the ball at rest at the centre, after 0.3 s of this command."""
    plant = Plant(PlantParams())
    plant.reset((0.0, 0.0))
    plant.step(servo_rad, 0.3)
    return plant


@pytest.mark.parametrize(("servo_rad", "axis"), [((0.2, 0.0), 0), ((0.0, 0.2), 1),
                                                ((-0.2, 0.0), 0), ((0.0, -0.2), 1)])
def test_the_drawn_plate_slopes_down_the_way_the_plant_rolls_the_ball(servo_rad, axis):
    plant = _tilted_plant(servo_rad)
    angle = tuple(float(a) for a in np.ravel(plant.plate_angle)[:2])
    rolled = float(np.ravel(plant.ball_position)[axis])
    assert abs(rolled) > 1e-3, "the ball did not roll"
    picture = markers.plate_and_ball(Time(), "plate", (0.15, 0.11), angle, 0.01, None)
    plate = picture.markers[0]
    edge = np.zeros(3)
    edge[axis] = 1.0
    height = _rotation(plate.pose.orientation).apply(edge)[2]  # of the plate's +axis edge
    # Downhill is where that edge is low: the ball went there.
    assert np.sign(height) == -np.sign(rolled), (angle, rolled, height)


def test_the_transforms_carry_the_tilt_and_the_ball_on_the_plate():
    angle = (0.05, -0.03)
    tilt, ball = markers.rig_transforms(Time(sec=3), angle, 0.02, (0.04, -0.01))
    assert (tilt.header.frame_id, tilt.child_frame_id) == ("world", "plate")
    assert (ball.header.frame_id, ball.child_frame_id) == ("plate", "ball")
    assert tilt.header.stamp.sec == ball.header.stamp.sec == 3
    drawn = markers.plate_and_ball(Time(), "plate", (0.15, 0.11), angle, 0.02, None)
    q, d = tilt.transform.rotation, drawn.markers[0].pose.orientation
    assert (q.x, q.y, q.z, q.w) == (d.x, d.y, d.z, d.w)
    t = ball.transform.translation
    assert (t.x, t.y, t.z) == (0.04, -0.01, 0.02)
    assert ball.transform.rotation.w == 1.0
    assert len(markers.rig_transforms(Time(), angle, 0.02, None)) == 1  # no ball, no frame


def test_the_plate_quaternion_is_a_unit_rotation_about_the_tilt_axes_only():
    for angle in [(0.0, 0.0), (0.3, 0.0), (0.0, -0.3), (0.2, 0.25)]:
        x, y, z, w = markers.plate_quaternion(angle)
        assert z == 0.0 and x * x + y * y + z * z + w * w == pytest.approx(1.0)
    assert markers.plate_quaternion((0.0, 0.0)) == (0.0, 0.0, 0.0, 1.0)
