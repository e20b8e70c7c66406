<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ballplate_bag</name>
  <version>0.1.0</version>
  <description>rosbag2-format MCAP bags of the ball-and-plate topics: the MCAP storage, the bag writer with splitting, its reader, metadata and repair, schemas and QoS, the recorder, player and tap, and the record, inspect and play commands.</description>
  <maintainer email="maintainers@ballplate.dev">ballplate maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ballplate_common</exec_depend>
  <!-- inspect computes a recorded run's metrics and plot with the studies' code. -->
  <exec_depend>ballplate_studies</exec_depend>
  <!-- The message packages of the topic contract, whose .msg files become the bags'
       schemas, and the chunk codecs of the MCAP writer (ballplate_bag.mcap_file). -->
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-lz4</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
