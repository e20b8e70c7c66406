"""Recorder throughput with zero loss, and bytes per message on disk.

Starts the installed ``record`` executable as ``ros2 run ballplate_bag record``
would, publishes small messages (geometry_msgs/PointStamped, 52 bytes of CDR) on
N topics at a fixed total rate from this process, stops the recorder with SIGINT
and counts, from the bag, which messages arrived.  Each message carries its
sequence number in header.stamp, so a loss is found exactly, not estimated.

    python bench/bench_recorder.py                         # the table of docs/benchmarks.md
    python bench/bench_recorder.py --rates 8000 --seconds 20 --compression zstd
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "src" / "ballplate_bag"))

from machine import describe  # noqa: E402

RECORD = ROOT / "ros2_ws" / "install" / "ballplate_bag" / "lib" / "ballplate_bag" / "record"


def run_once(rate: int, seconds: float, n_topics: int, compression: str, domain: int) -> dict:
    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rclpy.serialization import serialize_message

    from ballplate_bag.bag_io import open_bag
    from ballplate_common.cdr import read_stamp

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    topics = [f"/load/t{i}" for i in range(n_topics)]
    with tempfile.TemporaryDirectory(prefix="bench-rec-") as d:
        bag = Path(d) / "bag"
        log = open(Path(d) / "record.log", "w")  # closed below
        rec = subprocess.Popen([str(RECORD), "--all", "-o", str(bag), "--compression",
                                compression], env=env, stdout=log, stderr=subprocess.STDOUT)
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        node = Node("bench_publisher", context=ctx)
        qos = QoSProfile(depth=1000)
        pubs = [node.create_publisher(PointStamped, t, qos) for t in topics]
        end = time.monotonic() + 30
        while any(p.get_subscription_count() < 1 for p in pubs):
            if time.monotonic() > end:
                raise SystemExit("the recorder did not subscribe within 30 s")
            time.sleep(0.05)
        msg = PointStamped()
        per_tick = max(1, rate // 1000)  # a tick per millisecond at most
        ticks = round(rate * seconds / per_tick)
        period_ns = round(per_tick * 1e9 / rate)
        sent = 0
        late = 0
        t0 = time.monotonic_ns()
        for tick in range(ticks):
            due = t0 + tick * period_ns
            while (now := time.monotonic_ns()) < due:
                time.sleep(min((due - now) * 1e-9, 0.001))
            if now - due > 50_000_000:
                late += 1
            for _ in range(per_tick):
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(sent, 1_000_000_000)
                pubs[sent % n_topics].publish(serialize_message(msg))
                sent += 1
        pub_s = (time.monotonic_ns() - t0) * 1e-9
        time.sleep(2.0)  # let reliable delivery finish before the recorder stops
        rec.send_signal(signal.SIGINT)
        code = rec.wait(timeout=60)
        log.close()
        last = (Path(d) / "record.log").read_text().strip().splitlines()[-1]
        reported = int(last.split(" dropped")[0].rsplit(", ", 1)[-1])
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        b = open_bag(bag)
        got = {read_stamp(m.data) for m in b.messages(set(topics))}
        lost = sent - len(got & set(range(sent)))
        size = sum(f.stat().st_size for f in b.files)
        return {"rate": rate, "sent": sent, "lost": lost, "reported": reported,
                "publish_rate": sent / pub_s,
                "bytes_per_msg": size / max(len(got), 1), "exit": code, "late_ticks": late}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rates", type=int, nargs="+", default=[8000, 10000, 12000, 15000],
                   help="total messages per second to try (default 8000 10000 12000 15000)")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--topics", type=int, default=8)
    p.add_argument("--compression", nargs="+", default=["none", "zstd", "lz4"])
    args = p.parse_args()
    print(describe())
    print(f"- {args.topics} topics of geometry_msgs/PointStamped (52 B CDR), "
          f"{args.seconds:g} s per row, recorder = installed `record --all`")
    print()
    print("| compression | offered (msgs/s) | achieved publish rate | sent | lost | "
          "lost as the recorder reported | bytes/msg on disk |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    domain = 150 + os.getpid() % 50
    for comp in args.compression:
        for rate in args.rates:
            r = run_once(rate, args.seconds, args.topics, comp, domain)
            print(f"| {comp} | {rate} | {r['publish_rate']:.0f} | {r['sent']} | {r['lost']} | "
                  f"{r['reported']} | {r['bytes_per_msg']:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
