<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ballplate_live</name>
  <version>0.1.0</version>
  <description>A live view of the ball-and-plate graph in Foxglove: the live node serves the contract's topics and the controller's and reference's parameters over the Foxglove WebSocket protocol, and a layout shows the plate and ball in 3D, the errors, the servo commands, the diagnostics and the parameters.</description>
  <maintainer email="maintainers@ballplate.dev">ballplate maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ballplate_common</exec_depend>
  <!-- The schemas it serves are built from the installed .msg files as the bags'. -->
  <exec_depend>ballplate_bag</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- foxglove-sdk (the WebSocket server) has no rosdep key: it is pinned in
       requirements.txt, which `make setup` installs on both installs. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
