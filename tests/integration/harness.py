"""What the integration tests import by name: the repository's paths, the harness's
stop timeout and `make demo`'s runner. (A conftest cannot be imported by name when
the unit and integration tests run in one session: each folder has its own.)"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
INSTALL = ROOT / "ros2_ws" / "install"
CONFIG = ROOT / "config" / "ballplate.yaml"
STOP_TIMEOUT_S = 5.0


# The composed demo's run that several tests read (its figures, its bag, its replay):
# a demo run costs the suite about five seconds of process start-up, so it runs once.
SHARED_DEMO_ARGS = ("--duration", "10", "--transient", "1", "--seed", "7")


def run_demo(tmp_path: Path, domain: int, *extra: str) -> tuple[dict, Path]:
    """`make demo`'s runner as a process; returns its report and results folder."""
    out = tmp_path / f"runs-{domain}"
    proc = subprocess.run(
        [sys.executable, "-m", "ballplate_bringup.demo", "--out", str(out),
         "--domain-id", str(domain), *extra],
        capture_output=True, text=True, timeout=300,
        env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"),
    )
    print(proc.stdout, proc.stderr)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    (folder,) = list(out.iterdir())
    assert str(folder) in proc.stdout.splitlines()[-1]  # the summary ends with the path
    return json.loads((folder / "report.json").read_text()), folder
