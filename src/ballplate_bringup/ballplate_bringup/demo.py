"""`make demo` (interim): the simulator and controller are not built yet.

Until they are, the demo starts only what exists, the reference node, as `ros2 run`
would, listens to it for a few seconds, and reports what it saw.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenario", default="circle")
    parser.add_argument("--controller", default="consecutive")
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args(argv)
    print("ballplate demo: the simulated plant and the controller are not built yet;")
    print("running only the reference generator (trajectory: %s)." % args.scenario)

    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.node import Node

    from ballplate_control import node_common as nc

    exe = ROOT / "ros2_ws/install/ballplate_control/lib/ballplate_control/reference"
    proc = subprocess.Popen(
        [str(exe), "--ros-args", "--params-file", str(ROOT / "config/ballplate.yaml"),
         "-p", f"trajectory:={args.scenario}"],
        env=dict(os.environ, ROS_DOMAIN_ID=str(90 + os.getpid() % 10)),
    )
    rclpy.init(domain_id=90 + os.getpid() % 10)
    node = Node("demo_listener")
    points: list[tuple[float, float]] = []
    node.create_subscription(
        PointStamped, nc.REFERENCE, lambda m: points.append((m.point.x, m.point.y)),
        nc.CONTROL_QOS,
    )
    try:
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=5)
        node.destroy_node()
        rclpy.try_shutdown()
    if not points:
        print("no reference samples received", file=sys.stderr)
        return 1
    radius = sum(math.hypot(*p) for p in points) / len(points)
    print(f"received {len(points)} reference samples; mean distance from centre "
          f"{radius * 1e3:.2f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
