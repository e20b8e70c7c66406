"""Real-time scheduling for the processes of the hardware loop (pure Python, no ROS).

Beside other work on the same cores, a loop process at normal priority waits behind
it for a core: beside the unit suite on both cores, the firmware on simavr saw a
third of its commands miss their servo frame (docs/benchmarks.md, "Real time beside
other work"). Under SCHED_FIFO a thread that wakes takes a core from every normal
thread at once.

``use_fifo`` puts every thread this process has at the time under SCHED_FIFO; the
threads it starts later inherit the policy from the thread that starts them. Call
it once the process's threads exist (rclpy's and DDS's are made with the node), so
that the thread which hears a sample and the one which answers it both have it.
Linux only; anywhere it is refused the process runs on at normal priority, and the
reason says what to configure.
"""

from __future__ import annotations

import os
import resource

#: The highest priority offered: 99 is left to the kernel's own threads.
MAX_PRIORITY = 98
#: The hardware graphs' loop nodes (driver, controller, reference) ...
HOST_PRIORITY = 20
#: ... and, above them, the emulated devices that stand in for the rig's Arduino.
DEVICE_PRIORITY = 30

GRANT_HINT = ("to allow it, run as root, or give the user a real-time limit: a line "
              "'<user> - rtprio 98' in /etc/security/limits.d/99-realtime.conf, then "
              "log in again (README, \"Real-time priority\")")


def thread_ids() -> list[int]:
    """The ids of this process's threads now (Linux: /proc/self/task)."""
    return sorted(int(tid) for tid in os.listdir("/proc/self/task"))


def use_fifo(priority: int) -> tuple[int, str | None]:
    """SCHED_FIFO at ``priority`` (1..MAX_PRIORITY) for every thread of this process.

    Returns (threads set, None), or (0, why not) when the system refuses: then no
    thread has changed. A thread that ends meanwhile is skipped.
    """
    if not 1 <= priority <= MAX_PRIORITY:
        raise ValueError(f"priority must be in 1..{MAX_PRIORITY} (got {priority})")
    if not hasattr(os, "sched_setscheduler") or not os.path.isdir("/proc/self/task"):
        return 0, "SCHED_FIFO is not available on this system"
    param = os.sched_param(priority)
    done = 0
    for tid in thread_ids():
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
        except ProcessLookupError:
            continue
        except PermissionError:
            # The first thread is refused as every other would be: nothing changed.
            soft, _hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
            return 0, (f"SCHED_FIFO priority {priority} refused (this user's rtprio "
                       f"limit is {soft}); {GRANT_HINT}")
        done += 1
    return done, None


def as_a_device() -> str:
    """What an emulated device (the emulator, the firmware on simavr) takes: SCHED_FIFO
    at DEVICE_PRIORITY, above the host's loop, since a real rig's Arduino never waits
    for the PC's other work; where that is refused, nice -10 if allowed. Returns the
    line to print."""
    threads, refusal = use_fifo(DEVICE_PRIORITY)
    if refusal is None:
        return f"SCHED_FIFO priority {DEVICE_PRIORITY} on {threads} thread" + "s" * (threads != 1)
    try:
        os.nice(-10)
    except PermissionError:
        return f"normal priority: {refusal}"
    return f"nice -10: {refusal}"


def policy_of(tid: int) -> tuple[int, int]:
    """(policy, priority) of thread ``tid``, e.g. (os.SCHED_FIFO, 20)."""
    return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority
