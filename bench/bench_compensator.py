"""Step time of the controllers: one sample of BOTH axes, pure Python.

Run: ``python bench/bench_compensator.py [--repeats N] [--number N]``. Prints a markdown
table (median, p90 and min over repeats of the per-call time, µs) and the machine it ran
on. The goal for the consecutive compensator with ρ = 2 is ≤ 20 µs per step; the node
calls step at 50–500 Hz, i.e. every 20–2 ms.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "ballplate_control"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine

from ballplate_control.baselines import (
    LQRController,
    LQRParams,
    PIDController,
    PIDParams,
)
from ballplate_control.compensator import ConsecutiveCompensator, default_params

OVERHEAD_US: list[float] = []


def time_step(ctrl, repeats: int, number: int) -> list[float]:
    """Per-call times (s) of ctrl.step on a moving measurement, one value per repeat."""
    samples = [
        ((0.01 * math.sin(0.1 * k), 0.01 * math.cos(0.1 * k)), (0.0, 0.0), (-0.05, 0.02))
        for k in range(64)
    ]
    state = {"k": 0, "t": 0.0}
    step = ctrl.step

    def one() -> None:
        k = state["k"] = (state["k"] + 1) & 63
        y, ym, ydd = samples[k]
        state["t"] += 0.02
        step(state["t"], y, ym, ydd)

    def overhead() -> None:
        k = state["k"] = (state["k"] + 1) & 63
        _y, _ym, _ydd = samples[k]
        state["t"] += 0.02

    for _ in range(200):
        one()  # warm up and acquire the ball
    base = min(timeit.repeat(overhead, repeat=max(5, repeats // 10), number=number)) / number
    times = timeit.repeat(one, repeat=repeats, number=number)
    OVERHEAD_US.append(base * 1e6)
    return [max(0.0, t / number - base) for t in times]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=200, help="timeit repeats (default 200)")
    ap.add_argument("--number", type=int, default=2000, help="calls per repeat (default 2000)")
    args = ap.parse_args(argv)

    cases = []
    for rho in (2, 3, 4):
        for disc in ("euler", "zoh"):
            p = default_params(rho, discretization=disc)
            cases.append((f"consecutive compensator ρ={rho}", disc,
                          ConsecutiveCompensator(p, p)))
    p_ff = default_params(2, feedforward=True)
    cases.append(("consecutive compensator ρ=2 + feed-forward", "euler",
                  ConsecutiveCompensator(p_ff, p_ff)))
    cases.append(("PID (filtered D, conditional anti-windup)", "backward Euler",
                  PIDController(PIDParams())))
    cases.append(("LQR + Kalman, servo state (3 states/axis)", "zoh model",
                  LQRController(LQRParams())))
    cases.append(("LQR + Kalman, no servo state (2 states/axis)", "zoh model",
                  LQRController(LQRParams(servo_tau_s=0.0))))

    rows = []
    for name, disc, ctrl in cases:
        us = sorted(v * 1e6 for v in time_step(ctrl, args.repeats, args.number))
        p90 = us[min(len(us) - 1, math.ceil(0.9 * len(us)) - 1)]
        rows.append((name, disc, statistics.median(us), p90, us[0]))

    print("### Controller step time (both axes, one sample)\n")
    print(machine.describe())
    print(f"- timeit: {args.repeats} repeats × {args.number} calls; the harness overhead "
          f"(closure call + argument fetch, ≈ {statistics.median(OVERHEAD_US):.2f} µs) is "
          "measured separately and subtracted\n")
    print("| controller | discretization | median (µs) | p90 (µs) | min (µs) |")
    print("|---|---|---:|---:|---:|")
    for name, disc, med, p90, lo in rows:
        print(f"| {name} | {disc} | {med:.2f} | {p90:.2f} | {lo:.2f} |")
    goal = rows[0][2]
    print(f"\nGoal ρ = 2 (euler) ≤ 20 µs: {'met' if goal <= 20.0 else 'NOT met'} "
          f"(median {goal:.2f} µs).")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
