"""The graph swaps behind `rig:=hardware` and `make demo RIG=emulated`."""

from __future__ import annotations

import ast
from pathlib import Path

from ballplate_bringup.graph import load_graph
from ballplate_bringup.rigs import emulated_graph, hardware_graph

ROOT = Path(__file__).resolve().parents[2]
SIM = load_graph(ROOT / "config" / "sim_graph.yaml")


def test_hardware_graph_swaps_the_plant_for_the_driver_and_nothing_else():
    hw = hardware_graph(SIM, "/dev/ttyACM3")
    assert [n.executable for n in hw.nodes] == ["driver", "reference", "controller"]
    assert hw.node("driver").parameters == {"port": "/dev/ttyACM3"}
    # The simulated rig's stiff demo gains stay behind; everyone runs on the wall clock.
    assert all(n.parameters == {"use_sim_time": False} for n in hw.nodes[1:])
    assert hw.params_file == SIM.params_file


def test_emulated_graph_keeps_the_demo_parameters_on_the_wall_clock():
    em = emulated_graph(SIM, Path("/tmp/x/tty"), seed=4)
    assert [n.executable for n in em.nodes] == ["emulator", "driver", "reference",
                                                "controller"]
    assert em.node("emulator").parameters == {"link": "/tmp/x/tty", "seed": 4}
    assert em.node("driver").parameters == {"port": "/tmp/x/tty"}
    sim_ctrl = SIM.node("controller").parameters
    assert em.node("controller").parameters == {**sim_ctrl, "use_sim_time": False}


def _arguments(launch_file: Path) -> dict:
    tree = ast.parse(launch_file.read_text())
    (value,) = [ast.literal_eval(n.value) for n in ast.walk(tree) if isinstance(n, ast.Assign)
                and [getattr(t, "id", None) for t in n.targets] == ["ARGUMENTS"]]
    return value


def test_rig_launch_file_offers_the_arguments_of_the_checked_sim_launch_file():
    # launch is not installable here; sim.launch.py's ARGUMENTS are validated against
    # the nodes' parameters by the workspace test, and rig.launch.py must offer the same.
    launch = ROOT / "src" / "ballplate_bringup" / "launch"
    assert _arguments(launch / "rig.launch.py") == _arguments(launch / "sim.launch.py")


def test_launch_arguments_offer_their_parameters_own_choices():
    from ballplate_bringup.rigs import argument_declarations, parameter_spec

    launch = ROOT / "src" / "ballplate_bringup" / "launch"
    for exe, name, default in _arguments(launch / "rig.launch.py").values():
        spec = parameter_spec(exe, name)
        assert spec.name == name and default in spec.choices, (exe, name, spec.choices)
    assert parameter_spec("plant", "mode").choices == ("lockstep", "realtime")
    for arg, default, choices, description in argument_declarations(
            _arguments(launch / "sim.launch.py")):
        assert default in choices and description, arg
