"""`make bench QUICK=1`: the robustness table on 100 plants, from a fresh clone."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_make_bench_quick_prints_the_robustness_table():
    proc = subprocess.run(["make", "--no-print-directory", "bench", "QUICK=1"], cwd=ROOT,
                          capture_output=True, text=True, timeout=600,
                          env={**os.environ, "MAKEFLAGS": ""})
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = proc.stdout
    assert "Traceback" not in out + proc.stderr
    assert "100 plants of Ξ" in out
    rows = [line for line in out.splitlines() if line.startswith("| consecutive ρ = 4, shipped")
            or line.startswith("| PID, tuned") or line.startswith("| LQR + Kalman, tuned")]
    assert len(rows) == 3, out
    for key in ("nominal_circle_rms_mm", "xi_stable_share_consecutive",
                "tilt_2deg_setpoint_settle_s"):
        assert f"| {key} |" in out
