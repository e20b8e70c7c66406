"""Real-time priority for a process's threads (``ballplate_common.realtime``), in child
processes: the threads they have when it is taken, the ones they start later, and the
refusal of a user who may not have it."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from ballplate_common import realtime

# A child with two threads started before use_fifo and one after; it prints what
# use_fifo returned and the policy of every thread it then has.
CHILD = """
import json, os, sys, threading
from ballplate_common import realtime
hold = threading.Event()
early = [threading.Thread(target=hold.wait) for _ in range(2)]
for t in early: t.start()
threads, refusal = realtime.use_fifo(int(sys.argv[1]))
late = threading.Thread(target=hold.wait); late.start()
seen = {tid: realtime.policy_of(tid) for tid in realtime.thread_ids()}
hold.set()
print(json.dumps({"threads": threads, "refusal": refusal,
                  "policies": sorted(set(map(tuple, seen.values()))), "count": len(seen)}))
"""

# Root without CAP_SYS_NICE and with an rtprio limit of 0: what a user gets by default.
UNPRIVILEGED = ["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice",
                "prlimit", "--rtprio=0", "--"]


def _child(priority: int, prefix: tuple[str, ...] = ()) -> dict:
    out = subprocess.run([*prefix, sys.executable, "-c", CHILD, str(priority)],
                         capture_output=True, text=True, timeout=60, env=dict(os.environ))
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_every_thread_present_and_later_runs_fifo_at_the_priority():
    assert os.geteuid() == 0, "the suite runs as root (CI does); SCHED_FIFO needs it here"
    r = _child(20)
    assert r["refusal"] is None
    assert r["threads"] == 3  # the main thread and the two started before
    assert r["count"] == 4
    assert r["policies"] == [[os.SCHED_FIFO, 20]]


def test_a_user_without_the_rtprio_limit_is_told_how_to_grant_it_and_nothing_changes():
    r = _child(20, tuple(UNPRIVILEGED))
    assert r["threads"] == 0
    assert "SCHED_FIFO priority 20 refused (this user's rtprio limit is 0)" in r["refusal"]
    assert "/etc/security/limits.d/" in r["refusal"] and "rtprio" in r["refusal"]
    assert r["policies"] == [[os.SCHED_OTHER, 0]]


@pytest.mark.parametrize("priority", [0, -1, realtime.MAX_PRIORITY + 1])
def test_a_priority_outside_the_offered_range_is_refused(priority):
    with pytest.raises(ValueError, match=r"priority must be in 1\.\.98"):
        realtime.use_fifo(priority)


DEVICE = ("from ballplate_common import realtime; print(realtime.as_a_device()); "
          "print(*realtime.policy_of(realtime.thread_ids()[0]))")


def test_an_emulated_device_runs_above_the_host_loop():
    assert realtime.DEVICE_PRIORITY > realtime.HOST_PRIORITY
    out = subprocess.run([sys.executable, "-c", DEVICE], capture_output=True, text=True,
                         timeout=60, check=True)
    prio = realtime.DEVICE_PRIORITY
    assert out.stdout.splitlines() == [f"SCHED_FIFO priority {prio} on 1 thread",
                                       f"{os.SCHED_FIFO} {prio}"]


def test_an_emulated_device_that_may_not_have_it_runs_on_and_says_so():
    out = subprocess.run([*UNPRIVILEGED, sys.executable, "-c", DEVICE], capture_output=True,
                         text=True, timeout=60, check=True)
    line, policy = out.stdout.splitlines()
    assert line.startswith(f"normal priority: SCHED_FIFO priority {realtime.DEVICE_PRIORITY} "
                           "refused")
    assert policy == f"{os.SCHED_OTHER} 0"
