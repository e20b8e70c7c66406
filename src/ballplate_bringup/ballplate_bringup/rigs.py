"""The simulated graph with its plant swapped for the serial path, and what the
launch files start (pure Python).

"Swapping the sim for the hardware means stopping the plant and starting the
driver: nothing else changes" — these functions do exactly that to a graph
description, for the launch file (``rig:=hardware``) and ``make demo RIG=emulated`` /
``RIG=simavr``.
Everything then runs on the wall clock: the device sets the pace, nobody owns /clock.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ballplate_bringup.compose import block_argv, graph_blocks
from ballplate_bringup.graph import GraphSpec, NodeSpec, ros_args
from ballplate_common import realtime

# On the wall clock the loop's nodes must not queue for a core behind other work:
# they take real-time priority (ballplate_common.realtime; a refusal is a warning).
LOOP_EXECUTABLES = ("driver", "controller", "reference")
LOOP_PRIORITY = {"realtime_priority": realtime.HOST_PRIORITY}
# Beside short-lived participants (`ros2` commands) joining and leaving the domain,
# the emulated rig's loop on Fast DDS's shared-memory transport had ~80–100 commands
# a minute miss their servo frame, p99 ~150 ms; on UDP alone none in five runs of six,
# p99 under 5 ms (docs/benchmarks.md, "Real time beside other work"). The loop's
# messages are small: loopback UDP costs its p50 nothing measurable. A transport the
# user chose is kept.
FASTDDS_TRANSPORTS = "FASTDDS_BUILTIN_TRANSPORTS"
LOOP_TRANSPORTS = "UDPv4"


def loop_environment(env: dict[str, str]) -> dict[str, str]:
    """``env`` for the wall-clock loop's processes: Fast DDS on UDP only, unless
    ``env`` already says which built-in transports to use."""
    return {FASTDDS_TRANSPORTS: LOOP_TRANSPORTS, **env}


def _wall_clock(sim: GraphSpec, keep_parameters: bool) -> list[NodeSpec]:
    nodes = []
    for n in sim.nodes:
        if n.executable == "plant":
            continue
        params = {**n.parameters} if keep_parameters else {}
        if n.executable in LOOP_EXECUTABLES:
            params.update(LOOP_PRIORITY)
        nodes.append(dataclasses.replace(n, parameters={**params, "use_sim_time": False}))
    return nodes


def _driver(port: str) -> NodeSpec:
    return NodeSpec("ballplate_driver", "driver", parameters={"port": port, **LOOP_PRIORITY})


def hardware_graph(sim: GraphSpec, port: str) -> GraphSpec:
    """The real rig: the driver on ``port``; the other nodes with config/ballplate.yaml's
    parameters only (whatever the sim graph sets for the simulation stays behind; the
    gains are the same shipped set for both). The loop's nodes at real-time priority."""
    driver = _driver(port)
    return GraphSpec((driver, *_wall_clock(sim, keep_parameters=False)), sim.params_file)


def device_graph(sim: GraphSpec, link: Path) -> GraphSpec:
    """The driver on the pty at ``link``; the other nodes keep the sim graph's
    parameters, so the loop is the simulated demo's, through the serial path. Whatever
    serves the pty (the emulator, the firmware on simavr) is started beside it."""
    driver = _driver(str(link))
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


@dataclasses.dataclass(frozen=True)
class LaunchedProcess:
    """One process a launch file starts: ``ros2 run <package> <executable> <arguments>``."""

    package: str
    executable: str
    arguments: tuple[str, ...]


def launched_graph(graph: GraphSpec, values: dict[str, str], arguments: dict,
                   namespace: str = "") -> GraphSpec:
    """``graph`` with a launch file's argument ``values`` applied (``arguments`` as in
    ``argument_declarations``) and every node in ``namespace``.  With a plant in the
    graph, ``mode`` decides the clock: in lockstep the plant owns /clock and the
    others follow it (use_sim_time); in realtime everyone runs on the wall clock."""
    lockstep = values.get("mode", "lockstep") == "lockstep"
    has_plant = any(n.executable == "plant" for n in graph.nodes)
    nodes = []
    for n in graph.nodes:
        params = dict(n.parameters)
        for arg, (exe, name, _) in arguments.items():
            if exe == n.executable:
                params[name] = values[arg]
        if has_plant and n.executable != "plant" and "use_sim_time" in params:
            params["use_sim_time"] = lockstep
        nodes.append(dataclasses.replace(n, namespace=namespace or n.namespace,
                                         parameters=params))
    return GraphSpec(tuple(nodes), graph.params_file)


def launch_processes(graph: GraphSpec, composed: bool,
                     extra_params_files: dict[str, tuple[str, ...]] | None = None
                     ) -> list[LaunchedProcess]:
    """The processes that run ``graph``: one ``compose`` process holding every node
    (``composed``), or one process per node as ``ros2 run`` starts them.
    ``extra_params_files`` maps an executable to parameter files loaded on top of
    the graph's (the driver's calibration)."""
    extra = extra_params_files or {}
    if composed:
        if extra:
            raise ValueError("extra parameter files are for separate processes only")
        return [LaunchedProcess("ballplate_bringup", "compose",
                                tuple(block_argv(graph_blocks(graph))))]
    return [LaunchedProcess(n.package, n.executable,
                            tuple(ros_args(graph.params_file, n.namespace, n.parameters,
                                           extra.get(n.executable, ()))))
            for n in graph.nodes]
