<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mavts_bringup</name>
  <version>0.1.0</version>
  <description>The whole MAVTS HIL system brought up: graph table, launch file, operator and recorder nodes, real-time scheduling, HIL metrics and plots.</description>
  <maintainer email="mavts@example.com">MAVTS developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>mavts_msgs</exec_depend>
  <exec_depend>mavts_controller</exec_depend>
  <exec_depend>mavts_plant</exec_depend>
  <exec_depend>mavts_swarmlink</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
