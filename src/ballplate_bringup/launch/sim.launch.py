"""The simulated rig on a native Jazzy install: `ros2 launch ballplate_bringup sim.launch.py`.

Reads the same graph description as `make demo` (config/sim_graph.yaml), so the
launch file and the demo runner start the same nodes with the same parameters.
Arguments (`ros2 launch ballplate_bringup sim.launch.py --show-args` lists them with
their choices): `trajectory:=figure8`, `algorithm:=pid`, `mode:=realtime`,
`namespace:=/plate2`.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

from ballplate_bringup.graph import load_graph
from ballplate_bringup.rigs import argument_declarations

# Launch arguments → (executable, parameter) they override, and the default.
ARGUMENTS = {
    "trajectory": ("reference", "trajectory", "circle"),
    "algorithm": ("controller", "algorithm", "consecutive"),
    "mode": ("plant", "mode", "lockstep"),
}


def generate_launch_description() -> LaunchDescription:
    share = Path(get_package_share_directory("ballplate_bringup"))
    graph = load_graph(share / "config" / "sim_graph.yaml")
    actions = [DeclareLaunchArgument(
        "namespace", default_value="",
        description="namespace of every node and topic (e.g. /plate2 for a second rig, "
                    "which must then run mode:=realtime: one lockstep plant per domain)")]
    actions += [DeclareLaunchArgument(arg, default_value=default, choices=choices,
                                    description=description)
             for arg, default, choices, description in argument_declarations(ARGUMENTS)]
    # In lockstep the plant owns /clock and the others follow it; in realtime every
    # node runs on the wall clock.
    lockstep = PythonExpression(["'", LaunchConfiguration("mode"), "' == 'lockstep'"])
    for spec in graph.nodes:
        params = [str(graph.params_file), dict(spec.parameters)]
        for arg, (exe, name, _) in ARGUMENTS.items():
            if exe == spec.executable:
                params[1][name] = LaunchConfiguration(arg)
        if spec.executable != "plant" and "use_sim_time" in spec.parameters:
            params[1]["use_sim_time"] = lockstep
        actions.append(
            Node(
                package=spec.package,
                executable=spec.executable,
                namespace=LaunchConfiguration("namespace"),
                parameters=params,
                output="screen",
                emulate_tty=True,
            )
        )
    return LaunchDescription(actions)
