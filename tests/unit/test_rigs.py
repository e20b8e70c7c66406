"""The graph swaps behind `rig:=hardware` and `make demo RIG=emulated`."""

from __future__ import annotations

import ast
from pathlib import Path

from ballplate_bringup.graph import load_graph
from ballplate_bringup.rigs import emulated_graph, hardware_graph, loop_environment

ROOT = Path(__file__).resolve().parents[2]
SIM = load_graph(ROOT / "config" / "sim_graph.yaml")


def test_hardware_graph_swaps_the_plant_for_the_driver_and_nothing_else():
    hw = hardware_graph(SIM, "/dev/ttyACM3")
    assert [n.executable for n in hw.nodes] == ["driver", "reference", "controller"]
    # The loop's nodes at real-time priority: on the wall clock, other work on the
    # machine must not hold them off a core.
    assert hw.node("driver").parameters == {"port": "/dev/ttyACM3", "realtime_priority": 20}
    # The sim graph's own parameters stay behind; everyone runs on the wall clock.
    assert all(n.parameters == {"use_sim_time": False, "realtime_priority": 20}
               for n in hw.nodes[1:])
    assert hw.params_file == SIM.params_file


def test_emulated_graph_keeps_the_demo_parameters_on_the_wall_clock():
    em = emulated_graph(SIM, Path("/tmp/x/tty"), seed=4)
    assert [n.executable for n in em.nodes] == ["emulator", "driver", "reference",
                                                "controller"]
    assert em.node("emulator").parameters == {"link": "/tmp/x/tty", "seed": 4}
    assert em.node("driver").parameters == {"port": "/tmp/x/tty", "realtime_priority": 20}
    for exe in ("controller", "reference"):
        assert em.node(exe).parameters == {**SIM.node(exe).parameters, "use_sim_time": False,
                                           "realtime_priority": 20}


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


def _launch_values(**changes):
    values = {"trajectory": "circle", "algorithm": "consecutive", "mode": "lockstep"}
    return {**values, **changes}


def test_the_launch_files_compose_the_simulated_rig_in_one_process_by_default():
    from ballplate_bringup.compose import parse_node_blocks
    from ballplate_bringup.rigs import launch_processes, launched_graph

    launch = ROOT / "src" / "ballplate_bringup" / "launch"
    arguments = _arguments(launch / "sim.launch.py")
    graph = launched_graph(SIM, _launch_values(trajectory="figure8"), arguments, "/plate2")
    (process,) = launch_processes(graph, composed=True)
    assert (process.package, process.executable) == ("ballplate_bringup", "compose")
    blocks = dict(parse_node_blocks(list(process.arguments)))
    # The clock owner last, each node with its own block: namespace, the graph's
    # parameters, the launch arguments, and sim time in lockstep.
    assert list(blocks)[-1] == "ballplate_sim/plant"
    for key, args in blocks.items():
        assert args[:3] == ["--ros-args", "--params-file", str(SIM.params_file)]
        assert "__ns:=/plate2" in args, key
    assert "trajectory:=figure8" in blocks["ballplate_control/reference"]
    assert "use_sim_time:=true" in blocks["ballplate_control/controller"]
    assert "mode:=lockstep" in blocks["ballplate_sim/plant"]


def test_launch_mode_realtime_puts_every_node_on_the_wall_clock_in_processes_of_their_own():
    from ballplate_bringup.rigs import launch_processes, launched_graph

    arguments = _arguments(ROOT / "src" / "ballplate_bringup" / "launch" / "sim.launch.py")
    graph = launched_graph(SIM, _launch_values(mode="realtime", algorithm="pid"), arguments)
    processes = launch_processes(graph, composed=False)
    assert [p.executable for p in processes] == ["plant", "reference", "controller"]
    by_exe = {p.executable: p.arguments for p in processes}
    assert "mode:=realtime" in by_exe["plant"]
    assert "use_sim_time:=false" in by_exe["reference"]
    assert "use_sim_time:=false" in by_exe["controller"]
    assert "algorithm:=pid" in by_exe["controller"]
    assert not any("__ns" in a for p in processes for a in p.arguments)


def test_the_hardware_launch_keeps_the_wall_clock_and_loads_the_calibration_after_the_defaults():
    from ballplate_bringup.rigs import launch_processes, launched_graph

    arguments = _arguments(ROOT / "src" / "ballplate_bringup" / "launch" / "rig.launch.py")
    graph = launched_graph(hardware_graph(SIM, "/dev/ttyACM0"), _launch_values(), arguments)
    processes = launch_processes(graph, composed=False,
                                 extra_params_files={"driver": ("/cal.yaml",)})
    driver = next(p for p in processes if p.executable == "driver")
    assert list(driver.arguments[:5]) == ["--ros-args", "--params-file", str(SIM.params_file),
                                          "--params-file", "/cal.yaml"]
    # No plant, nobody owns /clock: mode:=lockstep must not put anyone on sim time.
    assert all("use_sim_time:=false" in p.arguments for p in processes
               if p.executable != "driver")


def test_compose_takes_a_process_wide_ros_args_block_before_or_after_the_nodes():
    from ballplate_bringup.compose import parse_node_blocks, split_process_args

    nodes = ["ballplate_control/reference", "--ros-args", "-p", "h:=0.01", "--",
             "ballplate_sim/plant", "--"]
    # What `ros2 launch` may append for the process, and a leading block that ends.
    for argv in ([*nodes, "--ros-args", "-r", "__ns:=/rig2"],
                 ["--ros-args", "-r", "__ns:=/rig2", "--", *nodes]):
        process, rest = split_process_args(argv)
        assert process == ["--ros-args", "-r", "__ns:=/rig2"]
        assert parse_node_blocks(rest) == [
            ("ballplate_control/reference", ["--ros-args", "-p", "h:=0.01"]),
            ("ballplate_sim/plant", [])]
    assert split_process_args(nodes) == ([], nodes)


def test_the_loop_runs_on_udp_alone_unless_the_user_chose_a_transport():
    env = {"ROS_DOMAIN_ID": "7"}
    assert loop_environment(env) == {"ROS_DOMAIN_ID": "7", "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    assert env == {"ROS_DOMAIN_ID": "7"}  # the caller's own environment is left as it was
    chosen = {"FASTDDS_BUILTIN_TRANSPORTS": "SHM"}
    assert loop_environment(chosen) == chosen

