"""Publishes N messages of every type of the topic contract, as an ordinary node would.

Run as its own process by test_bags.py: readers in other processes then all get the
very bytes this writer put on the wire (in-process delivery may serialize anew).
Usage: contract_publisher.py N SUBSCRIBERS [LINGER_S]; starts publishing on a line on stdin.
"""

from __future__ import annotations

import sys
import time

import rclpy
from bag_messages import QOS, messages
from rclpy.node import Node


def main() -> int:
    n, subscribers = int(sys.argv[1]), int(sys.argv[2])
    rclpy.init()
    node = Node("contract_publisher")
    first = messages(0)
    pubs = {t: node.create_publisher(type(m), t, QOS.get(t, 10)) for t, m in first.items()}
    # Latched: published before anyone listens, and still recorded.
    pubs["plate/markers"].publish(first["plate/markers"])
    end = time.monotonic() + 60
    while any(p.get_subscription_count() < subscribers for p in pubs.values()):
        if time.monotonic() > end:
            print("contract_publisher: subscribers did not appear", file=sys.stderr)
            return 1
        rclpy.spin_once(node, timeout_sec=0.05)
    # Matched on this side is not yet matched on the readers' side: the test says
    # when every reader has matched this writer.
    print("matched", flush=True)
    sys.stdin.readline()
    for k in range(1, n + 1):
        for t, m in messages(k).items():
            pubs[t].publish(m)
        rclpy.spin_once(node, timeout_sec=0.01)
    # Stay until the readers have everything (reliable delivery needs the writer).
    rclpy.spin_once(node, timeout_sec=float(sys.argv[3]) if len(sys.argv) > 3 else 3.0)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
