"""The simulated rig on a native Jazzy install: `ros2 launch ballplate_bringup sim.launch.py`.

Reads the same graph description as `make demo` (config/sim_graph.yaml), so the
launch file and the demo runner start the same nodes with the same parameters.  By
default the three nodes run composed in one process (`ros2 run ballplate_bringup
compose`, as `make demo` does); `processes:=true` starts one process per node, as
`ros2 run` each would.  Arguments (`ros2 launch ballplate_bringup sim.launch.py
--show-args` lists them with their choices): `trajectory:=figure8`, `algorithm:=pid`,
`mode:=realtime`, `namespace:=/plate2`, `processes:=true`.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ballplate_bringup.graph import load_graph
from ballplate_bringup.rigs import argument_declarations, launch_processes, launched_graph

# Launch arguments → (executable, parameter) they override, and the default.
ARGUMENTS = {
    "trajectory": ("reference", "trajectory", "circle"),
    "algorithm": ("controller", "algorithm", "consecutive"),
    "mode": ("plant", "mode", "lockstep"),
}


def _processes(context):
    share = Path(get_package_share_directory("ballplate_bringup"))
    values = {arg: LaunchConfiguration(arg).perform(context) for arg in ARGUMENTS}
    graph = launched_graph(load_graph(share / "config" / "sim_graph.yaml"), values,
                           ARGUMENTS, LaunchConfiguration("namespace").perform(context))
    composed = LaunchConfiguration("processes").perform(context) == "false"
    return [Node(package=p.package, executable=p.executable, arguments=list(p.arguments),
                 output="screen", emulate_tty=True)
            for p in launch_processes(graph, composed)]


def generate_launch_description() -> LaunchDescription:
    actions = [
        DeclareLaunchArgument(
            "namespace", default_value="",
            description="namespace of every node and topic (e.g. /plate2 for a second "
                        "rig, which must then run mode:=realtime: one lockstep plant "
                        "per domain)"),
        DeclareLaunchArgument(
            "processes", default_value="false", choices=["false", "true"],
            description="false: the nodes composed in one process (compose); true: "
                        "one process per node"),
    ]
    actions += [DeclareLaunchArgument(arg, default_value=default, choices=choices,
                                      description=description)
                for arg, default, choices, description in argument_declarations(ARGUMENTS)]
    return LaunchDescription([*actions, OpaqueFunction(function=_processes)])
