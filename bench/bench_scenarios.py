"""Tracking metrics per scenario and controller (docs/benchmarks.md), on the simulated rig.

Run: ``python bench/bench_scenarios.py``.  Uses the ROS-free lockstep loop
(``ballplate_studies.closed_loop``), which reproduces a ``make demo`` run bit for bit,
with the demo's parameter files: full nonlinear plant, default screen noise, seed 1,
30 s per scenario, metrics after T = 5 s.  The compensator appears twice: with the
gains the demo uses (tuned on the simulated rig) and with the module defaults (the
robust set meant for the real rig); PID and LQR run their module defaults, tuned with
the same effort as the latter (docs/tuning.md).
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import machine

from ballplate_bringup.demo import demo_setup
from ballplate_control.compensator import CompensatorParams
from ballplate_studies import metrics
from ballplate_studies.closed_loop import simulate

SCENARIOS = ("circle", "setpoint", "point_to_point", "figure8", "square")


def cases(scenario: str):
    tuned = demo_setup(scenario, "consecutive")
    robust = CompensatorParams()
    yield "consecutive (demo gains)", tuned
    yield "consecutive (robust defaults)", replace(tuned, params_x=robust, params_y=robust)
    yield "pid", demo_setup(scenario, "pid")
    yield "lqr", demo_setup(scenario, "lqr")


def main() -> int:
    t0 = time.monotonic()
    rows = []
    for scenario in SCENARIOS:
        for name, setup in cases(scenario):
            m = metrics.compute(simulate(setup, 30.0), transient_s=5.0)
            rows.append((scenario, name, m))
            print(f"{scenario:15s} {name:30s} RMS {m.rms_error_mm:6.2f} mm", file=sys.stderr,
                  flush=True)
    print("### Tracking on the simulated rig (30 s, metrics after 5 s, seed 1)\n")
    print(machine.describe())
    print(f"- {len(rows)} runs of the ROS-free lockstep loop in {time.monotonic() - t0:.0f} s\n")
    print("| scenario | controller | RMS (mm) | max (mm) | settling (s) | effort RMS (rad) "
          "| saturated |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for scenario, name, m in rows:
        settle = "–" if m.settling_time_s is None else f"{m.settling_time_s:.2f}"
        print(f"| {scenario} | {name} | {m.rms_error_mm:.2f} | {m.max_error_mm:.2f} | {settle} "
              f"| {m.control_effort_rms_rad:.3f} | {m.saturation_share:.1%} |")
    print("\nSettling: first time after which |e| stays within 5 mm.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
