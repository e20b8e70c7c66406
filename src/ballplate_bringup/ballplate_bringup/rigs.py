"""The simulated graph with its plant swapped for the serial path (pure Python).

"Swapping the sim for the hardware means stopping the plant and starting the
driver: nothing else changes" — these functions do exactly that to a graph
description, for the launch file (``rig:=hardware``) and ``make demo RIG=emulated`` /
``RIG=simavr``.
Everything then runs on the wall clock: the device sets the pace, nobody owns /clock.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ballplate_bringup.graph import GraphSpec, NodeSpec


def _wall_clock(sim: GraphSpec, keep_parameters: bool) -> list[NodeSpec]:
    nodes = []
    for n in sim.nodes:
        if n.executable == "plant":
            continue
        params = {**n.parameters} if keep_parameters else {}
        nodes.append(dataclasses.replace(n, parameters={**params, "use_sim_time": False}))
    return nodes


def hardware_graph(sim: GraphSpec, port: str) -> GraphSpec:
    """The real rig: the driver on ``port``; the other nodes with config/ballplate.yaml's
    parameters (the sim graph's gains are tuned for the simulated plant, so they stay
    behind)."""
    driver = NodeSpec("ballplate_driver", "driver", parameters={"port": port})
    return GraphSpec((driver, *_wall_clock(sim, keep_parameters=False)), sim.params_file)


def device_graph(sim: GraphSpec, link: Path) -> GraphSpec:
    """The driver on the pty at ``link``; the other nodes keep the sim graph's
    parameters, so the loop is the simulated demo's, through the serial path. Whatever
    serves the pty (the emulator, the firmware on simavr) is started beside it."""
    driver = NodeSpec("ballplate_driver", "driver", parameters={"port": str(link)})
    return GraphSpec((driver, *_wall_clock(sim, keep_parameters=True)), sim.params_file)


def emulated_graph(sim: GraphSpec, link: Path, seed: int) -> GraphSpec:
    """The device emulator on a pty at ``link`` and the driver on it (``device_graph``)."""
    emulator = NodeSpec("ballplate_sim", "emulator",
                        parameters={"link": str(link), "seed": seed})
    driven = device_graph(sim, link)
    return GraphSpec((emulator, *driven.nodes), sim.params_file)


def parameter_spec(executable: str, name: str):
    """The simulated graph's node ``executable``'s own ParamSpec of ``name``: its
    description and choices, which the launch files offer as their arguments'."""
    from ballplate_control import algorithms, reference_node
    from ballplate_sim import plant_node

    specs = {"reference": reference_node.SPECS, "controller": algorithms.SPECS,
             "plant": plant_node.SPECS}[executable]
    (spec,) = [s for s in specs if s.name == name]
    return spec


def argument_declarations(arguments: dict) -> list[tuple[str, str, list[str], str]]:
    """A launch file's ``ARGUMENTS`` ({argument: (executable, parameter, default)}) as
    (name, default, choices, description), from each parameter's own spec."""
    out = []
    for arg, (exe, name, default) in arguments.items():
        spec = parameter_spec(exe, name)
        out.append((arg, default, list(spec.choices),
                    f"{exe} parameter {name}: {spec.description}"))
    return out
