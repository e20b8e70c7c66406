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


# In this process too, so that mutation testing (which follows only this process's
# calls) reaches the module; the policy is put back before the test ends.

@pytest.fixture
def normal_again():
    yield
    for tid in os.listdir("/proc/self/task"):  # not thread_ids: a test may replace it
        os.sched_setscheduler(int(tid), os.SCHED_OTHER, os.sched_param(0))


def test_in_this_process_every_thread_runs_fifo_and_a_later_one_inherits_it(normal_again):
    import threading

    hold = threading.Event()
    early = threading.Thread(target=hold.wait)
    early.start()
    before = realtime.thread_ids()
    threads, refusal = realtime.use_fifo(7)
    late = threading.Thread(target=hold.wait)
    late.start()
    try:
        assert (threads, refusal) == (len(before), None)
        assert {realtime.policy_of(t) for t in realtime.thread_ids()} == {(os.SCHED_FIFO, 7)}
    finally:
        hold.set()
        early.join()
        late.join()


def _refused(*_args):
    raise PermissionError(1, "Operation not permitted")


def test_a_refusal_names_the_limit_and_changes_nothing(monkeypatch):
    monkeypatch.setattr(os, "sched_setscheduler", _refused)
    monkeypatch.setattr(realtime.resource, "getrlimit", lambda _which: (3, 3))
    threads, refusal = realtime.use_fifo(20)
    assert threads == 0
    assert refusal.startswith("SCHED_FIFO priority 20 refused (this user's rtprio limit is 3); "
                              "to allow it, run as root, or give the user a real-time limit")
    assert realtime.policy_of(realtime.thread_ids()[0]) == (os.SCHED_OTHER, 0)


def test_a_thread_that_ends_meanwhile_is_skipped(monkeypatch, normal_again):
    gone = 2**22 + 1  # no such thread: pid_max is at most 2**22
    monkeypatch.setattr(realtime, "thread_ids", lambda: [gone, os.getpid()])
    assert realtime.use_fifo(5) == (1, None)
    assert os.sched_getscheduler(0) == os.SCHED_FIFO


def test_in_this_process_a_device_takes_fifo_above_the_host(normal_again):
    line = realtime.as_a_device()
    assert line.startswith(f"SCHED_FIFO priority {realtime.DEVICE_PRIORITY} on ")
    assert realtime.policy_of(os.getpid()) == (os.SCHED_FIFO, realtime.DEVICE_PRIORITY)


@pytest.mark.parametrize("nice_allowed", [True, False])
def test_a_device_refused_fifo_falls_back_to_nice_where_allowed(monkeypatch, nice_allowed):
    monkeypatch.setattr(os, "sched_setscheduler", _refused)
    niced = []
    monkeypatch.setattr(os, "nice", niced.append if nice_allowed else _refused)
    line = realtime.as_a_device()
    first = "nice -10: " if nice_allowed else "normal priority: "
    assert line.startswith(first + f"SCHED_FIFO priority {realtime.DEVICE_PRIORITY} refused")
    assert niced == ([-10] if nice_allowed else [])


@pytest.mark.parametrize("priority", [1, realtime.MAX_PRIORITY])
def test_the_ends_of_the_offered_range_are_taken(priority, normal_again):
    assert realtime.use_fifo(priority)[1] is None
    assert realtime.policy_of(os.getpid()) == (os.SCHED_FIFO, priority)


@pytest.mark.parametrize(("copies", "words"), [(1, "on 1 thread"), (2, "on 2 threads")])
def test_a_device_says_how_many_threads_it_set(monkeypatch, normal_again, copies, words):
    monkeypatch.setattr(realtime, "thread_ids", lambda: [os.getpid()] * copies)
    assert realtime.as_a_device() == f"SCHED_FIFO priority {realtime.DEVICE_PRIORITY} {words}"
