"""What one publish costs the publishing thread when a reader in another process listens.

Run: ``python bench/bench_remote_send.py [--rounds N]`` in a shell where ``env.sh``
is sourced.  This process publishes pre-serialised geometry_msgs/PointStamped on
two RELIABLE topics, ``/send_cost/read`` (recorded by the installed ``record`` at
``nice 10`` in a process of its own, as ``make demo`` runs it) and
``/send_cost/unread`` (no reader).  Blocks of publishes alternate between the two,
so the machine's drifting speed hits both alike; the figure is the median over the
blocks of the difference per publish.  With ``--spacing-us`` the publisher spins
that long between publishes, as the lockstep loop computes between its messages.

Each variant is a Fast DDS profile, run in a process of its own (the profile is read
once per process): the project's (src/ballplate_common/config/fastdds.xml) and the same without its
``nackSupressionDuration`` (Fast DDS's default, 0).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import machine  # noqa: E402

BLOCK = 300


def measure(rounds: int, spacing_us: float, domain: int) -> dict:
    """One variant, in this process: µs per publish with and without a remote reader."""
    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from ballplate_bringup.graph import find_executable
    from ballplate_common import cdr

    rclpy.init(domain_id=domain)
    node = Node("send_cost")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    read = node.create_publisher(PointStamped, "/send_cost/read", qos)
    unread = node.create_publisher(PointStamped, "/send_cost/unread", qos)
    with tempfile.TemporaryDirectory() as tmp:
        recorder = subprocess.Popen(
            ["nice", "-n", "10", str(find_executable("ballplate_bag", "record")),
             "/send_cost/read", "-o", str(Path(tmp) / "bag")],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            env=dict(os.environ, ROS_DOMAIN_ID=str(domain)))
        try:
            end = time.monotonic() + 30
            while read.get_subscription_count() == 0:
                if time.monotonic() > end or recorder.poll() is not None:
                    raise SystemExit("the recorder did not subscribe within 30 s")
                time.sleep(0.05)
            time.sleep(1.0)  # discovery traffic settles
            data = cdr.stamped3(0, "plate", 0.01, 0.02)
            spin_s = spacing_us * 1e-6
            per = {"read": [], "unread": []}
            for _ in range(rounds):
                for name, pub in (("read", read), ("unread", unread)):
                    t0 = time.perf_counter()
                    for _ in range(BLOCK):
                        pub.publish(data)
                        if spin_s:
                            until = time.perf_counter() + spin_s
                            while time.perf_counter() < until:
                                pass
                    per[name].append((time.perf_counter() - t0) / BLOCK * 1e6 - spacing_us)
        finally:
            recorder.send_signal(signal.SIGINT)
            recorder.wait(timeout=60)
    node.destroy_node()
    rclpy.shutdown()
    extra = [a - b for a, b in zip(per["read"], per["unread"], strict=True)]
    return {"read_us": statistics.median(per["read"]),
            "unread_us": statistics.median(per["unread"]),
            "extra_us": statistics.median(extra)}


def without_nack_suppression(profile: Path, out: Path) -> Path:
    text = re.sub(r"\s*<nackSupressionDuration>.*?</nackSupressionDuration>", "",
                  profile.read_text(), flags=re.S)
    out.write_text(text)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=40)
    ap.add_argument("--spacing-us", type=float, nargs="*", default=[0.0, 100.0, 400.0])
    ap.add_argument("--child", nargs=2, metavar=("SPACING_US", "DOMAIN"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(measure(args.rounds, float(args.child[0]), int(args.child[1]))))
        return 0
    from ballplate_common import node_common as nc

    os.environ.pop(nc.DDS_PROFILE_VARIABLE, None)
    nc.use_project_dds_profile()
    project = Path(os.environ[nc.DDS_PROFILE_VARIABLE])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        variants = [("project profile (NACK suppression 10 ms)", project),
                    ("Fast DDS default NACK suppression (0)",
                     without_nack_suppression(project, Path(tmp) / "default_nack.xml"))]
        for spacing in args.spacing_us:
            for i, (label, path) in enumerate(variants):
                print(f"{label}, {spacing:g} µs apart", file=sys.stderr, flush=True)
                proc = subprocess.run(
                    [sys.executable, __file__, "--rounds", str(args.rounds),
                     "--child", str(spacing), str(170 + i)],
                    capture_output=True, text=True, timeout=600,
                    env=dict(os.environ, **{nc.DDS_PROFILE_VARIABLE: str(path)}))
                if proc.returncode != 0:
                    raise SystemExit(f"measurement failed:\n{proc.stdout}\n{proc.stderr}")
                rows.append((spacing, label, json.loads(proc.stdout.splitlines()[-1])))
    print("### One publish with a reader in another process\n")
    print(machine.describe())
    print(f"- {args.rounds} alternating blocks of {BLOCK} publishes per row\n")
    print("| publishes apart (µs) | profile | no reader (µs) | reader in another process (µs) "
          "| extra (µs) |")
    print("|---:|---|---:|---:|---:|")
    for spacing, label, r in rows:
        print(f"| {spacing:g} | {label} | {r['unread_us']:.1f} | {r['read_us']:.1f} "
              f"| {r['extra_us']:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
