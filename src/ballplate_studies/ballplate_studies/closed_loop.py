"""The lockstep loop without ROS: rig, reference and controller in one process.

It follows exactly the protocol the lockstep graph follows over DDS (docs/interfaces.md):
at t_k = k·h the rig is measured, the reference gives y_m(t_k), the controller
answers with the command stamped t_k, the rig integrates to t_{k+1} holding it.
Given the same parameters and seed it therefore reproduces a ``make demo`` run bit
for bit (a test checks this), in a fraction of the time, which is what the
benchmarks and tuning studies need.  Pure Python: no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ballplate_control.algorithms import ALGORITHMS
from ballplate_control.trajectories import ReferenceConfig, ReferenceGenerator
from ballplate_sim.plant import PlantParams
from ballplate_sim.rig import SimulatedRig
from ballplate_sim.touchscreen import TouchScreenParams
from ballplate_studies.metrics import RunSeries


@dataclass(frozen=True)
class LoopSetup:
    reference: ReferenceConfig
    algorithm: str
    params_x: object
    params_y: object
    plant: PlantParams = field(default_factory=PlantParams)
    screen: TouchScreenParams = field(default_factory=TouchScreenParams)
    seed: int = 1
    initial_position: tuple[float, float] = (0.0, 0.0)
    h_ns: int = 20_000_000
    level_error_rad: tuple[float, float] = (0.0, 0.0)  # the plant's imperfections
    rolling_resistance: float = 0.0


def simulate(setup: LoopSetup, duration_s: float) -> RunSeries:
    """Run the loop for ``duration_s`` of sim time; the series a recorder would see."""
    controller = ALGORITHMS[setup.algorithm][1](setup.params_x, setup.params_y)
    reference = ReferenceGenerator(setup.reference, time_origin=0.0)
    rig = SimulatedRig(setup.plant, setup.screen, seed=setup.seed,
                       level_error_rad=setup.level_error_rad,
                       rolling_resistance=setup.rolling_resistance)
    rig.reset(setup.initial_position)
    sample = rig.measure_now()
    steps = round(duration_s * 1e9 / setup.h_ns)
    t_meas, ys, t_ref, yms, t_cmd, us, trues = [], [], [], [], [], [], []
    command = (0.0, 0.0)
    for k in range(steps + 1):
        t = k * setup.h_ns * 1e-9
        ref = reference.sample(t)
        t_ref.append(t)
        yms.append(ref.position)
        trues.append(sample.true_position_m)
        if sample.contact:
            t_meas.append(t)
            ys.append(sample.position_m)
            command = controller.step(t, sample.position_m, ref.position, ref.acceleration)
            t_cmd.append(t)
            us.append(command)
        if k < steps:
            sample = rig.advance(command, setup.h_ns * 1e-9)
    limit = setup.params_x.u_limit_rad

    def arr(rows, width):
        return np.array(rows, dtype=float).reshape(-1, width)

    return RunSeries(
        np.array(t_meas), arr(ys, 2), np.array(t_ref), arr(yms, 2), np.array(t_cmd),
        arr(us, 2), setup.h_ns * 1e-9, steps * setup.h_ns * 1e-9, limit,
        np.array(t_ref), arr(trues, 2),
    )
