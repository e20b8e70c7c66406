"""The colcon workspace, the installed executables and their parameter interface."""

from __future__ import annotations

import os
import subprocess
import time

from harness import INSTALL, ROOT
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters

EXECUTABLES = {"ballplate_control": ("reference", "controller"), "ballplate_sim": ("plant",),
               "ballplate_live": ("live",)}


def test_colcon_lists_every_package_as_ament_python():
    out = subprocess.run(["colcon", "list"], cwd=ROOT / "ros2_ws", capture_output=True,
                         text=True, check=True).stdout
    rows = sorted(line.split()[0] for line in out.splitlines() if "(ros.ament_python)" in line)
    packages = sorted(p.name for p in (ROOT / "src").iterdir() if (p / "package.xml").exists())
    assert len(packages) >= 5 and "ballplate_common" in packages
    assert rows == packages
    for pkg, exes in EXECUTABLES.items():
        for exe in exes:
            path = INSTALL / pkg / "lib" / pkg / exe
            assert path.is_file() and os.access(path, os.X_OK), path
    share = INSTALL / "ballplate_bringup" / "share" / "ballplate_bringup"
    assert (share / "config" / "ballplate.yaml").is_file()
    assert (share / "config" / "sim_graph.yaml").is_file()
    assert (share / "launch" / "sim.launch.py").is_file()
    # The installed layout is the shipped one (tests/unit/test_live_parameters_and_layout.py).
    installed = INSTALL / "ballplate_live" / "share" / "ballplate_live" / "layouts"
    assert (installed / "ballplate.json").read_bytes() == \
        (ROOT / "config" / "foxglove" / "ballplate.json").read_bytes()


def test_invalid_start_up_parameters_exit_2_with_the_reason(graph):
    cases = [
        ("ballplate_control", "reference", {"radius": 0.5}, "leaves the plate"),
        ("ballplate_control", "controller", {"consecutive.x.rho": 2, "consecutive.x.c": [1.0],
                                             "consecutive.x.d": [1.0, -1.0]}, "D(λ)"),
        ("ballplate_sim", "plant", {"ball_mass_kg": -1.0}, "ball_mass_kg"),
        # h = 20 ms held for more than 1 s a step
        ("ballplate_sim", "plant", {"lockstep_pace": 0.01}, "lockstep_pace = 0.01"),
    ]
    procs = [(graph.start(pkg, exe, params=p), words) for pkg, exe, p, words in cases]
    for p, words in procs:
        end = time.monotonic() + 20
        while p.running() and time.monotonic() < end:
            time.sleep(0.05)
        assert p.proc.returncode == 2, p.output()
        out = p.output()
        assert "invalid parameters" in out and words in out, out
        assert "Traceback" not in out


def test_help_lists_the_parameters_and_starts_nothing(graph):
    """`ros2 run <pkg> <node> --help`: usage and every parameter with its default and
    range, exit 0; the driver opens no port, no node joins the graph."""
    cases = [("ballplate_sim", "plant", "stop_at_s = 0.0 in [0, 1e+09] (read-only)"),
             ("ballplate_driver", "driver", "port = '/dev/ttyACM0' (read-only)"),
             ("ballplate_control", "controller", "algorithm = 'consecutive' one of "),
             ("ballplate_control", "reference", "trajectory = "),
             ("ballplate_live", "live", "port = 8765 in [0, 65535] (read-only)")]
    procs = [(graph.start(pkg, exe, arguments=["--help"]), pkg, exe, line)
             for pkg, exe, line in cases]
    for p, pkg, exe, line in procs:
        assert p.proc.wait(timeout=30) == 0, p.output()
        out = p.output()
        assert out.startswith(f"usage: ros2 run {pkg} {exe} [--ros-args"), out
        assert f"\n  {line}" in out and "Traceback" not in out, out
        assert "ttyACM0: " not in out and "could not open" not in out.lower()


def test_parameters_have_descriptors_with_ranges(graph, probe):
    graph.start("ballplate_control", "controller")
    client = probe.node.create_client(DescribeParameters, "controller/describe_parameters")
    names = ["consecutive.x.sigma", "consecutive.y.rho", "algorithm", "direction"]
    reply = probe.call(client, DescribeParameters.Request(names=names))
    d = {x.name: x for x in reply.descriptors}
    sigma = d["consecutive.x.sigma"]
    assert sigma.type == ParameterType.PARAMETER_DOUBLE and "σ" in sigma.description
    assert sigma.floating_point_range[0].from_value > 0
    assert d["consecutive.y.rho"].integer_range[0].to_value == 4
    assert "consecutive" in d["algorithm"].additional_constraints
    assert d["direction"].type == ParameterType.PARAMETER_INTEGER_ARRAY


def test_every_numeric_parameter_of_every_node_has_a_range(graph, probe):
    """What `ros2 param describe` shows: a range on each integer and double parameter
    of the five nodes; on the plant, the model's own (the dataclass validates the
    same range, ballplate_common.params.ranged)."""
    from ballplate_control import algorithms, reference_node
    from ballplate_driver import driver_node
    from ballplate_live import live_node
    from ballplate_sim import plant_node

    for specs in (algorithms.SPECS, reference_node.SPECS, driver_node.SPECS, plant_node.SPECS,
                  live_node.SPECS):
        bare = [s.name for s in specs if type(s.default) in (int, float)
                and (s.min_value is None or s.max_value is None)]
        assert bare == [], bare
    graph.start("ballplate_sim", "plant", params={"mode": "realtime"})
    client = probe.node.create_client(DescribeParameters, "plant/describe_parameters")
    numeric = [s.name for s in plant_node.SPECS if type(s.default) in (int, float)]
    reply = probe.call(client, DescribeParameters.Request(names=numeric))
    for x in reply.descriptors:
        ranges = x.floating_point_range or x.integer_range
        assert len(ranges) == 1, x.name
    d = {x.name: x for x in reply.descriptors}
    mass = d["ball_mass_kg"].floating_point_range[0]
    assert (mass.from_value, mass.to_value) == (1e-3, 10.0)
    bits = d["screen.adc_bits"].integer_range[0]
    assert (bits.from_value, bits.to_value) == (1, 24)


def test_launch_file_arguments_and_graph_parameters_are_real():
    """launch and launch_ros are not installable from PyPI, so sim.launch.py cannot be
    run here; what it reads is checked instead: every launch argument overrides a
    parameter its node declares, with a valid default, and the graph description's
    parameters pass each node's own validation on top of config/ballplate.yaml."""
    import ast

    from ballplate_bringup.graph import load_graph
    from ballplate_common.params import values_from_file
    from ballplate_control import algorithms, reference_node
    from ballplate_sim import plant_node

    specs = {"controller": algorithms.SPECS, "reference": reference_node.SPECS,
             "plant": plant_node.SPECS}
    build = {"controller": algorithms.build_config, "reference": reference_node.build_config,
             "plant": lambda v: plant_node.build_live_settings(v, (0.152, 0.114))}
    share = INSTALL / "ballplate_bringup" / "share" / "ballplate_bringup"
    tree = ast.parse((share / "launch" / "sim.launch.py").read_text())
    (arguments,) = [ast.literal_eval(node.value) for node in ast.walk(tree)
                    if isinstance(node, ast.Assign)
                    and [getattr(t, "id", None) for t in node.targets] == ["ARGUMENTS"]]
    graph = load_graph(share / "config" / "sim_graph.yaml")
    assert {n.executable for n in graph.nodes} == set(specs)
    for node in graph.nodes:
        overrides = {k: v for k, v in node.parameters.items() if k != "use_sim_time"}
        values = values_from_file(specs[node.executable], graph.params_file,
                                  node.executable, overrides)
        build[node.executable](values)
        for exe, name, default in arguments.values():
            if exe == node.executable:
                assert name in values, (exe, name)
                # The launch file offers the parameter's own choices: each is valid.
                (spec,) = [s for s in specs[exe] if s.name == name]
                assert default in spec.choices, (exe, name, spec.choices)
                for choice in spec.choices:
                    build[exe](values_from_file(specs[exe], graph.params_file, exe,
                                                {**overrides, name: choice}))
    assert arguments["mode"] == ("plant", "mode", "lockstep")
    # Every launch argument is declared with a description (and ARGUMENTS' with their
    # choices), as `ros2 launch … --show-args` shows them.
    declared = [c for c in ast.walk(tree) if isinstance(c, ast.Call)
                and getattr(c.func, "id", None) == "DeclareLaunchArgument"]
    assert declared and all({"description", "default_value"} <= {k.arg for k in c.keywords}
                            for c in declared)
    assert any("choices" in {k.arg for k in c.keywords} for c in declared)
