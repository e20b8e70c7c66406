"""The whole graph on a native Jazzy install, simulated or on the real rig.

    ros2 launch ballplate_bringup rig.launch.py                       # rig:=sim
    ros2 launch ballplate_bringup rig.launch.py rig:=hardware port:=/dev/ttyACM0 \
        calibration:=config/calibration.yaml

``rig:=sim`` starts config/sim_graph.yaml as sim.launch.py does (composed in one
process unless ``processes:=true``); ``rig:=hardware``
swaps its plant for the driver on ``port`` (``ballplate_bringup.rigs.hardware_graph``),
everything on the wall clock, with the calibration file written by ``calibrate``.
Arguments (``--show-args`` lists them with their choices): ``trajectory:=…``,
``algorithm:=…``, ``mode:=realtime`` (the simulated plant's; realtime also puts the
reference and controller on the wall clock; the hardware rig is always realtime),
``namespace:=/plate2``, ``processes:=true``.
"""

import os
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ballplate_bringup.graph import load_graph
from ballplate_bringup.rigs import (
    argument_declarations,
    hardware_graph,
    launch_processes,
    launched_graph,
    loop_environment,
)

RIGS = ("sim", "hardware")
# Launch arguments → (executable, parameter) they override.
ARGUMENTS = {
    "trajectory": ("reference", "trajectory", "circle"),
    "algorithm": ("controller", "algorithm", "consecutive"),
    "mode": ("plant", "mode", "lockstep"),
}


def _processes(context):
    rig = LaunchConfiguration("rig").perform(context)
    if rig not in RIGS:
        raise ValueError(f"rig:={rig!r}: must be one of {', '.join(RIGS)}")
    share = Path(get_package_share_directory("ballplate_bringup"))
    graph = load_graph(share / "config" / "sim_graph.yaml")
    extra = {}
    if rig == "hardware":
        graph = hardware_graph(graph, LaunchConfiguration("port").perform(context))
        calibration = LaunchConfiguration("calibration").perform(context)
        if calibration:
            extra["driver"] = (str(Path(calibration).resolve()),)
    values = {arg: LaunchConfiguration(arg).perform(context) for arg in ARGUMENTS}
    graph = launched_graph(graph, values, ARGUMENTS,
                           LaunchConfiguration("namespace").perform(context))
    # The simulated rig composed in one process unless processes:=true; the real rig
    # one process per node (its driver has a serial reader thread of its own).
    composed = rig == "sim" and LaunchConfiguration("processes").perform(context) == "false"
    # The real rig's loop on Fast DDS's UDP transport only (rigs.loop_environment).
    env = loop_environment(dict(os.environ)) if rig == "hardware" else None  # None: inherit
    return [Node(package=p.package, executable=p.executable, arguments=list(p.arguments),
                 output="screen", emulate_tty=True, env=env)
            for p in launch_processes(graph, composed, extra)]


def generate_launch_description() -> LaunchDescription:
    args = [DeclareLaunchArgument("rig", default_value="sim", choices=list(RIGS),
                                  description="sim: the simulated plant; hardware: the "
                                              "driver on port, the real rig"),
            DeclareLaunchArgument("port", default_value="/dev/ttyACM0",
                                  description="rig:=hardware: the Arduino's serial port"),
            DeclareLaunchArgument("calibration", default_value="",
                                  description="driver parameters file from calibrate"),
            DeclareLaunchArgument("processes", default_value="false",
                                  choices=["false", "true"],
                                  description="rig:=sim: false composes the nodes in one "
                                              "process (compose), true starts one process "
                                              "per node; the hardware rig is always one "
                                              "process per node"),
            DeclareLaunchArgument("namespace", default_value="",
                                  description="namespace of every node and topic (a "
                                              "second rig: /plate2, with mode:=realtime)")]
    args += [DeclareLaunchArgument(arg, default_value=default, choices=choices,
                                    description=description)
             for arg, default, choices, description in argument_declarations(ARGUMENTS)]
    return LaunchDescription([*args, OpaqueFunction(function=_processes)])
