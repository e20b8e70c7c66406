<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ballplate_studies</name>
  <version>0.1.0</version>
  <description>ROS-free studies of the ball-and-plate laws: the lockstep loop without ROS, run metrics and the run plot, the robustness study over the uncertainty set, the gain tuner (on Ξ or around an identified rig), the rig identification fit, the identification experiment's state machine and the tracking bound (21) of the linearised closed loop.</description>
  <maintainer email="maintainers@ballplate.dev">ballplate maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ballplate_common</exec_depend>
  <exec_depend>ballplate_control</exec_depend>
  <exec_depend>ballplate_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
