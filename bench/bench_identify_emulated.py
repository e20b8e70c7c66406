"""Rig identification through the real driver and pty, on hidden emulated rigs of Ξ.

For each rig the emulator hides a plant of Ξ (``--hidden-rig-seed``: plant, screen,
level error, friction, extra delay, dropouts, none of them revealed). As on a new
rig, `calibrate --auto` maps its screen first; then the driver (on that map), a
setpoint reference and the controller with the demo's gains hold the ball, and the
installed `identify` runs the experiment for --duration s, records its bag, fits it
and writes the rig file, with the ball's type and mass stated. The bench compares
the rig file with the hidden rig's own numbers. The rigs are the first --rigs draws
(from a fixed generator, --seed) whose ROS-free experiment under the shipped set
keeps the ball on the plate, the rule of the integration test, which runs the first.

    python bench/bench_identify_emulated.py [--rigs 6] [--duration 60] [--seed S]
                                            [--no-write]

Writes the "Identification through the driver" section of docs/benchmarks.md and the
``identification_emulated.*`` keys of bench/results.json. `bench_identify.py` is the
same comparison on simulated rigs, with the tuning.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine
import yaml

from ballplate_bringup.demo import demo_setup, graph_domain_id, graph_env
from ballplate_bringup.graph import NodeSpec, Processes, command, find_executable, load_graph
from ballplate_bringup.rigs import device_graph, loop_environment
from ballplate_sim.plant import nominal_linear_gain
from ballplate_studies import identify
from ballplate_studies.robustness import ControllerSet

ROOT = Path(__file__).resolve().parents[1]
SIM_GRAPH = ROOT / "config" / "sim_graph.yaml"
DRAW_SEED = 20261224


def hidden_rigs(count: int, seed: int = DRAW_SEED) -> list[tuple[int, object]]:
    """The integration test's rule (``identify.held_hidden_rigs`` under the shipped set)."""
    setup = demo_setup("circle", "consecutive")
    shipped = ControllerSet("shipped", "consecutive", setup.params_x, setup.params_y)
    return identify.held_hidden_rigs(shipped, count, seed)


def _control(path: Path, **request) -> dict:
    """One request to the emulator's control socket, its reply."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.connect(str(path))
        s.sendall(json.dumps(request).encode() + b"\n")
        return json.loads(s.makefile().readline())


def _wait(ready, what: str, procs: Processes, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while not ready():
        if procs.dead() or time.monotonic() > end:
            raise RuntimeError(f"{what} did not come up ({procs.dead() or 'timeout'})")
        time.sleep(0.05)


def _start_rig(folder: Path, rig_seed: int, env: dict, procs: Processes, log) -> None:
    """Emulator, `calibrate --auto`, driver, reference and controller; the ball held
    at the centre until the controller commands, then let go."""
    link, ctl = folder / "tty", folder / "ctl"
    emulator = NodeSpec("ballplate_sim", "emulator", parameters={
        "link": str(link), "control": str(ctl), "hidden_rig_seed": rig_seed})
    procs.start("emulator", command(emulator, None), env, log)
    _wait(lambda: link.exists() and ctl.exists(), "the emulator", procs)
    calibration = folder / "calibration.yaml"
    done = subprocess.run([str(find_executable("ballplate_driver", "calibrate")), "--port",
                           str(link), "--auto", "--control", str(ctl), "--points", "6",
                           "--out", str(calibration)], env=env, stdout=log,
                          stderr=subprocess.STDOUT, timeout=180)
    if done.returncode != 0:
        raise RuntimeError(f"calibrate --auto exited {done.returncode}")
    # The nodes of `make demo RIG=emulated` (rigs.device_graph), the reference on a
    # setpoint and the driver on the screen map just fitted.
    graph = device_graph(load_graph(SIM_GRAPH), link)
    _control(ctl, op="place", position_m=[0.0, 0.0], hold=True)
    for name, overrides, extra in (("driver", {}, (calibration,)),
                                   ("reference", {"trajectory": "setpoint"}, ()),
                                   ("controller", {}, ())):
        procs.start(name, command(graph.node(name), graph.params_file, overrides, extra),
                    env, log)
    _wait(lambda: _control(ctl, op="status")["commands"] > 50, "the loop", procs)
    _control(ctl, op="place", position_m=[0.0, 0.0])


def _identify(folder: Path, truth, duration_s: float, env: dict, log) -> tuple[dict, str]:
    """The installed `identify` on the running rig: its rig file, and what it said."""
    out = folder / "rig.yaml"
    done = subprocess.run([str(find_executable("ballplate_bringup", "identify")),
                           "--duration", repr(duration_s), "--bag", str(folder / "bag"),
                           "--out", str(out), "--wait-timeout", "60", "--ball",
                           truth.plant.ball, "--ball-mass-kg", repr(truth.plant.ball_mass_kg)],
                          env=env, capture_output=True, text=True, timeout=duration_s + 300)
    log.write((done.stdout + done.stderr).encode())
    if done.returncode != 0:
        raise RuntimeError(f"identify exited {done.returncode}: {done.stderr.strip()[-300:]}")
    return yaml.safe_load(out.read_text()), done.stdout


def compare(rig: dict, said: str, truth) -> dict:
    """The rig file's numbers against the hidden rig's."""
    plant = rig["/**/plant"]["ros__parameters"]
    record = rig["/**/identification"]["ros__parameters"]
    b_true = nominal_linear_gain(truth.plant)
    level_error = [plant["level_error_rad"][a] - truth.level_error_rad[a] for a in (0, 1)]
    return {
        "b_err": rig["/**/controller"]["ros__parameters"]["b_hat"] / b_true - 1,
        "b_axes_err": [record[f"{k}.b_m_s2_per_rad"][0] / b_true - 1 for k in "xy"],
        "level_err_deg": [math.degrees(e) for e in level_error],
        "dead_time_whole": record["dead_time_samples"],
        "dead_time_true": truth.extra_delay_samples,
        "dead_time_fitted": [record[f"{k}.dead_time_samples"][0] for k in "xy"],
        "bandwidth_err": plant["servo_bandwidth_rad_s"] / truth.plant.servo_bandwidth_rad_s - 1,
        "slew_err": truth.plant.servo_speed_s_per_60deg / plant["servo_speed_s_per_60deg"] - 1,
        "noise_err": plant["screen.noise_std_m"] / truth.screen.noise_std_m - 1,
        "from_servo_state": "servo/state reports in force" in said,
    }


def one_rig(k: int, rig_seed: int, truth, duration_s: float, domain: int) -> dict:
    env = loop_environment(graph_env(domain))
    procs = Processes()
    with tempfile.TemporaryDirectory(prefix="ballplate-identify-") as name:
        folder = Path(name)
        with open(folder / "log", "wb") as log:
            try:
                _start_rig(folder, rig_seed, env, procs, log)
                rig, said = _identify(folder, truth, duration_s, env, log)
            except (RuntimeError, subprocess.TimeoutExpired) as exc:
                procs.stop()
                log.flush()
                tail = (folder / "log").read_text(errors="replace")[-2000:]
                raise RuntimeError(f"rig {k} (seed {rig_seed}): {exc}\n{tail}") from None
            finally:
                procs.stop()
    return {"rig": k, "seed": rig_seed, "describe": truth.describe(),
            **compare(rig, said, truth)}


def table(rows: list[dict], args, wall_s: float) -> str:
    lines = [
        f"`python bench/bench_identify_emulated.py --rigs {args.rigs} --duration "
        f"{args.duration:g} --seed {args.seed}`, {time.strftime('%Y-%m-%d')}, "
        f"{wall_s / 60:.0f} min; {machine.describe()}",
        "",
        "Each rig: the emulator hides a plant of Ξ behind the pty; `calibrate --auto`, "
        "then the driver, a setpoint reference and the controller (the demo's gains); "
        f"the installed `identify --duration {args.duration:g}` with the ball stated; the "
        "rig file against the hidden rig.",
        "",
        "| rig (seed) | b̂ err (x / y fits) | level err x / y (°) | dead time whole: file / true "
        "(fitted x / y) | bandwidth err | slew err | noise err | input fitted |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['rig']} ({r['seed']}) | {r['b_err']:+.1%} ({r['b_axes_err'][0]:+.1%} / "
            f"{r['b_axes_err'][1]:+.1%}) | {r['level_err_deg'][0]:+.3f} / "
            f"{r['level_err_deg'][1]:+.3f} | {r['dead_time_whole']} / {r['dead_time_true']} "
            f"({r['dead_time_fitted'][0]:.2f} / {r['dead_time_fitted'][1]:.2f}) | "
            f"{r['bandwidth_err']:+.0%} | {r['slew_err']:+.0%} | {r['noise_err']:+.0%} | "
            f"{'servo/state' if r['from_servo_state'] else 'servo/command'} |")
    lines += ["", "Rigs: " + "; ".join(f"{r['rig']}: {r['describe']}" for r in rows) + "."]
    return "\n".join(lines)


def summary(rows: list[dict]) -> dict:
    n = len(rows)

    def entry(value, unit, goal, met):
        return {"value": value, "unit": unit, "goal": goal, "met": bool(met)}

    exact = sum(r["dead_time_whole"] == r["dead_time_true"] for r in rows)
    b_within = sum(abs(r["b_err"]) <= 0.05 for r in rows)
    level = max(abs(e) for r in rows for e in r["level_err_deg"])
    servo = sum(abs(r["bandwidth_err"]) <= 0.2 and abs(r["slew_err"]) <= 0.2 for r in rows)
    noise = max(abs(r["noise_err"]) for r in rows)
    return {
        "identification_emulated.dead_time_whole_exact": entry(
            f"{exact} of {n}", "rigs", "every rig", exact == n),
        "identification_emulated.b_within_5pct": entry(
            f"{b_within} of {n}", "rigs", "every rig", b_within == n),
        "identification_emulated.level_error_worst": entry(
            round(level, 3), "deg", "≤ 0.2", level <= 0.2),
        "identification_emulated.servo_within_20pct": entry(
            f"{servo} of {n}", "rigs (bandwidth and slew)", "every rig", servo == n),
        "identification_emulated.noise_worst": entry(
            round(100 * noise, 1), "%", "≤ 20", noise <= 0.2),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rigs", type=int, default=6)
    ap.add_argument("--seed", type=int, default=DRAW_SEED, help="the draws' generator")
    ap.add_argument("--duration", type=float, default=60.0, help="experiment length (s)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
    if args.rigs < 1 or not args.duration > 10:
        ap.error("--rigs must be ≥ 1 and --duration > 10 s")
    t0 = time.perf_counter()
    rows = []
    try:
        domain = graph_domain_id(None)
        for k, (rig_seed, truth) in enumerate(hidden_rigs(args.rigs, args.seed)):
            print(f"bench_identify_emulated: rig {k + 1}/{args.rigs} (seed {rig_seed}) "
                  f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
            rows.append(one_rig(k, rig_seed, truth, args.duration, domain))
    except KeyboardInterrupt:
        print("bench_identify_emulated: interrupted; nothing written", file=sys.stderr)
        return 130
    except RuntimeError as exc:
        print(f"bench_identify_emulated: {exc}", file=sys.stderr)
        return 1
    text = table(rows, args, time.perf_counter() - t0)
    machine.publish_goals("identification_emulated", "Identification through the driver",
                          text, summary(rows), not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
