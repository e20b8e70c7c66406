"""The reference node as a process: eq. (31) samples, rejected and accepted live changes."""

from __future__ import annotations

import itertools
import math

import pytest
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from ballplate_common import node_common as nc

H_NS = 20_000_000  # h = 0.02 s, as in config/ballplate.yaml
RADIUS, OMEGA = 0.06, 1.0


class SimClockDriver:
    """Plays the lockstep plant's part: ticks /clock and collects each reference sample."""

    def __init__(self, probe, namespace: str = ""):
        node = probe.node
        self.probe = probe
        self.samples: dict[int, tuple[float, float]] = {}
        self.accels: dict[int, tuple[float, float]] = {}
        self.order: list[int] = []
        self.clock_pub = node.create_publisher(Clock, nc.CLOCK, nc.CLOCK_QOS)
        subs = [node.create_subscription(PointStamped, f"{namespace}/reference",
                                         self._on_ref, nc.CONTROL_QOS),
                node.create_subscription(Vector3Stamped, f"{namespace}/reference/accel",
                                         self._on_accel, nc.CONTROL_QOS)]
        self.set_params = node.create_client(SetParameters, f"{namespace}/reference/set_parameters")
        self.k = 0
        # Both of this probe's subscriptions matched, not only the node seen: a sample
        # published before /reference/accel matched here is lost to it (volatile).
        probe.spin_until(
            lambda: self.clock_pub.get_subscription_count() >= 1
            and all(sub.get_publisher_count() >= 1 for sub in subs),
            20.0, "the reference node to appear",
        )

    def _on_ref(self, msg: PointStamped) -> None:
        assert msg.header.frame_id == "plate"
        t = nc.stamp_to_ns(msg.header.stamp)
        self.samples[t] = (msg.point.x, msg.point.y)
        self.order.append(t)

    def _on_accel(self, msg: Vector3Stamped) -> None:
        self.accels[nc.stamp_to_ns(msg.header.stamp)] = (msg.vector.x, msg.vector.y)

    def tick(self, n: int = 1) -> None:
        for _ in range(n):
            t_ns = self.k * H_NS
            msg = Clock()
            nc.ns_to_stamp(t_ns, msg.clock)
            # Like the lockstep plant, offer a tick again until it is answered: the
            # node's /clock subscription may match a moment after its time source's.
            for _attempt in range(25):
                self.clock_pub.publish(msg)
                try:
                    self.probe.spin_until(lambda t=t_ns: t in self.samples, 0.2)
                    break
                except AssertionError:
                    continue
            else:
                raise AssertionError(f"no reference sample for t = {t_ns} ns within 5 s")
            self.k += 1

    def set(self, name: str, value):
        req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return self.probe.call(self.set_params, req).results[0]


def eq31(t: float) -> tuple[float, float]:
    """The paper's eq. (31) in the plate frame (centre at the origin), in metres."""
    return RADIUS * math.sin(OMEGA * t), RADIUS * math.sin(OMEGA * t + math.pi / 2)


def assert_matches_eq31(samples: dict[int, tuple[float, float]], stamps) -> None:
    for t_ns in stamps:
        x, y = samples[t_ns]
        ex, ey = eq31(t_ns * 1e-9)
        assert abs(x - ex) <= 1e-9 and abs(y - ey) <= 1e-9, (t_ns, x, y, ex, ey)


def test_samples_follow_eq31_and_bogus_trajectory_is_rejected(graph, probe):
    graph.start("ballplate_control", "reference", params={"use_sim_time": True})
    clock = SimClockDriver(probe)
    clock.tick(50)
    assert_matches_eq31(clock.samples, clock.order)
    # Acceleration is the analytic ÿ_m of (31), with the same stamps.
    for t_ns in clock.order:
        t = t_ns * 1e-9
        probe.spin_until(lambda t=t_ns: t in clock.accels, 5.0, "reference/accel")
        ax, ay = clock.accels[t_ns]
        assert abs(ax + RADIUS * math.sin(t)) < 1e-9 and abs(ay + RADIUS * math.cos(t)) < 1e-9

    result = clock.set("trajectory", "bogus")
    assert not result.successful
    assert "bogus" in result.reason and "circle" in result.reason
    # The stream continues unchanged: still eq. (31), no blend, no restart.
    before = len(clock.order)
    clock.tick(50)
    assert_matches_eq31(clock.samples, clock.order[before:])

    # Other invalid values, each with a reason, none changing the stream.
    for name, value, words in [
        ("radius", 0.5, "leaves the plate"),
        ("h", -0.02, "h"),
        ("model_omega", 0.0, "model_omega"),
        ("model_zeta", -1.0, "model_zeta"),
        ("waypoints", [0.0, 0.0, 0.4, 0.0], "leaves the plate"),
    ]:
        r = clock.set(name, value)
        assert not r.successful, name
        assert words in r.reason, (name, r.reason)
    before = len(clock.order)
    clock.tick(10)
    assert_matches_eq31(clock.samples, clock.order[before:])


def test_switch_to_figure8_is_bumpless(graph, probe):
    graph.start("ballplate_control", "reference", params={"use_sim_time": True})
    clock = SimClockDriver(probe)
    clock.tick(40)
    result = clock.set("trajectory", "figure8")
    assert result.successful, result.reason
    # The cross-fade is sized to the largest separation of the two running paths
    # (about 9 s here); 14 s of ticks see it end.
    clock.tick(700)
    # Peak speed of the new path: A·ω·√2 for the lemniscate x = A sin ωτ, y = A/2 sin 2ωτ.
    bound = 0.06 * OMEGA * math.sqrt(2.0) * (H_NS * 1e-9) * 1.5
    points = [clock.samples[t] for t in clock.order]
    steps = [math.dist(a, b) for a, b in itertools.pairwise(points)]
    assert max(steps) <= bound, (max(steps), bound)
    # And it did switch: the last samples lie on the figure-eight, off the circle.
    x, y = points[-1]
    tau = (clock.order[-1] - 40 * H_NS) * 1e-9
    assert abs(x - 0.06 * math.sin(tau)) < 1e-9 and abs(y - 0.03 * math.sin(2 * tau)) < 1e-9


@pytest.mark.realtime
def test_wall_clock_stream_in_a_namespace(graph, probe):
    """Without sim time the node ticks on its own at h; names follow the namespace."""
    graph.start("ballplate_control", "reference", namespace="/plate2")
    stamps: list[int] = []
    points: list[tuple[float, float]] = []

    def on_ref(msg):
        stamps.append(nc.stamp_to_ns(msg.header.stamp))
        points.append((msg.point.x, msg.point.y))

    probe.node.create_subscription(PointStamped, "/plate2/reference", on_ref, nc.CONTROL_QOS)
    probe.spin_until(lambda: len(stamps) >= 60, 20.0, "60 samples on /plate2/reference")
    assert all(b > a for a, b in itertools.pairwise(stamps))
    # Stamped on the timer's grid t_0 + k·h, not at each callback's own (late) time,
    # so a held-up timer delays samples but leaves no gap in their stamps.
    h_ns = 20_000_000
    assert all((s - stamps[0]) % h_ns == 0 for s in stamps), [s - stamps[0] for s in stamps]
    # Each sample lies on the circle, at the phase eq. (31) gives for its own stamp
    # relative to the first sample received.
    x0, y0 = points[0]
    phase0 = math.atan2(x0, y0)  # x = R sin φ, y = R cos φ
    for (x, y), t in zip(points, stamps, strict=True):
        assert abs(math.hypot(x, y) - RADIUS) < 1e-9
        phi = phase0 + OMEGA * (t - stamps[0]) * 1e-9
        assert abs(x - RADIUS * math.sin(phi)) < 1e-9 and abs(y - RADIUS * math.cos(phi)) < 1e-9
