"""Messages of every type of the topic contract, for the bag tests."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

BEST_EFFORT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.BEST_EFFORT)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _stamp(k: int) -> Time:
    return Time(sec=1000 + k, nanosec=7 * k)


def messages(k: int) -> dict:
    """One message of every type of the topic contract; k makes each distinct."""
    p = PointStamped()
    p.header.stamp, p.header.frame_id = _stamp(k), "plate"
    p.point.x, p.point.y, p.point.z = 0.001 * k, -0.002 * k, 0.0
    v = Vector3Stamped()
    v.header.stamp, v.header.frame_id = _stamp(k), "plate"
    v.vector.x, v.vector.y = 0.5 * k, 1.0 / (k + 1)
    j = JointState(name=["servo_x", "servo_y"], position=[0.01 * k, -0.01 * k])
    j.header.stamp = _stamp(k)
    d = DiagnosticArray(status=[DiagnosticStatus(
        level=b"\x01", name="test: probe", message=f"m{k}", hardware_id="probe",
        values=[KeyValue(key="k", value=str(k))])])
    d.header.stamp = _stamp(k)
    m = MarkerArray(markers=[Marker(ns="ball", id=k, type=Marker.SPHERE)])
    m.markers[0].header.stamp = _stamp(k)
    m.markers[0].pose.position.x = 0.003 * k
    c = Clock(clock=_stamp(k))
    return {"ball/position": p, "reference": p, "reference/accel": v, "servo/command": j,
            "servo/state": j, "controller/error": v, "/diagnostics": d, "plate/markers": m,
            "/clock": c}


def _relative(topic: str) -> str:
    """Bag topics are absolute; the contract's control topics are relative."""
    return topic if topic in ("/diagnostics", "/clock") else topic.lstrip("/")


QOS = {"plate/markers": LATCHED, "/clock": BEST_EFFORT}


