<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ballplate_bringup</name>
  <version>0.1.0</version>
  <description>Orchestration of the ball-and-plate graph: launch files, the graph description and its runner, compose (any set of nodes in one process), the rig variants, the demos and `identify` (the identification experiment on the running rig, and a rig's model from a recorded run).</description>
  <maintainer email="maintainers@ballplate.dev">ballplate maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ballplate_common</exec_depend>
  <exec_depend>ballplate_control</exec_depend>
  <exec_depend>ballplate_sim</exec_depend>
  <exec_depend>ballplate_driver</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>ballplate_bag</exec_depend>
  <exec_depend>ballplate_studies</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
