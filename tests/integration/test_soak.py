"""The soak's short version: the simulated graph on the wall clock through 40 s of
random live changes, every rate, report and process checked
(`bench/bench_soak.py`; its hour-long run is in docs/benchmarks.md, "Soak")."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ballplate_bringup import rigs
from ballplate_common import realtime

ROOT = Path(__file__).resolve().parents[2]


# The whole graph keeps the wall clock's pace at real-time priority, each rate checked
# to 10 %: make test runs it alone, after the other real-time tests (docs/testing.md).
pytestmark = [pytest.mark.realtime, pytest.mark.alone]


def test_a_short_soak_keeps_every_rate_and_report_through_live_changes(tmp_path):
    out, picture = tmp_path / "soak.json", tmp_path / "soak.png"
    # Seed 7 draws every kind of change in the first 13 of the run's ~19 (the draws
    # depend on the seed alone), the controller's restart 16 s in.
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "bench_soak.py"), "--duration", "40",
         "--change-every", "2", "--seed", "7", "--json", str(out), "--plot", str(picture),
         "--no-docs"],
        capture_output=True, text=True, timeout=240,
        env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    print(proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stdout + proc.stderr
    r = json.loads(out.read_text())
    assert proc.returncode == 0 and r["passed"], {k: r[k] for k in (
        "rates_off", "stale_unexcused", "memory_leaking", "changes_unanswered", "bad_exits",
        "failure")}
    # The processes ran at the real-time priorities the soak asks for (root here):
    # the plant at the device's, above the controller and the reference.
    assert r["priorities"] == r["priorities_asked"] == {
        "plant": realtime.DEVICE_PRIORITY, "reference": rigs.LOOP_PRIORITY[
            "realtime_priority"], "controller": rigs.LOOP_PRIORITY["realtime_priority"]}, r
    # The hypervisor's freezes were measured on every CPU: below its rate, a topic is
    # checked over the time the machine ran (bench/soak_checks.py).
    assert r["freeze_probe"] == "measured on CPUs " + ", ".join(
        str(cpu) for cpu in sorted(os.sched_getaffinity(0))), r["freeze_probe"]
    # Every kind of change happened, and most windows were checked, not excused.
    kinds = r["changes_by_kind"]
    assert all(kinds[k] >= 1 for k in ("gains", "law", "trajectory", "reset", "restart")), kinds
    assert r["windows"] >= 10 and r["windows_excused"] <= r["windows"] // 2, r
    # Each restart is a new controller process, and each was measured.
    assert {p for p in r["memory_growth_mb"]} >= {"plant#1", "reference#1"}
    assert all(c == 0 for n, c in r["exit_codes"].items() if not n.startswith("controller#")
               ), r["exit_codes"]
    assert picture.stat().st_size > 10_000
