"""The simulated rig on a native Jazzy install: `ros2 launch ballplate_bringup sim.launch.py`.

Reads the same graph description as `make demo` (config/sim_graph.yaml), so the
launch file and the demo runner start the same nodes with the same parameters.
Arguments: `trajectory:=figure8`, `algorithm:=pid`, `namespace:=/plate2`.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ballplate_bringup.graph import load_graph

# Launch arguments → (executable, parameter) they override.
ARGUMENTS = {
    "trajectory": ("reference", "trajectory", "circle"),
    "algorithm": ("controller", "algorithm", "consecutive"),
}


def generate_launch_description() -> LaunchDescription:
    share = Path(get_package_share_directory("ballplate_bringup"))
    graph = load_graph(share / "config" / "sim_graph.yaml")
    actions = [DeclareLaunchArgument("namespace", default_value="")]
    actions += [DeclareLaunchArgument(a, default_value=d) for a, (_, _, d) in ARGUMENTS.items()]
    for spec in graph.nodes:
        params = [str(graph.params_file), dict(spec.parameters)]
        for arg, (exe, name, _) in ARGUMENTS.items():
            if exe == spec.executable:
                params[1][name] = LaunchConfiguration(arg)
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
