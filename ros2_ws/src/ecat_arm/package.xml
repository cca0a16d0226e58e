<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ecat_arm</name>
  <version>0.1.0</version>
  <description>ROS 2 nodes of ecat_arm: EtherCAT arm hardware emulation, joint torque servos, impedance and reference nodes, MCAP recorder, the graph launcher and the ecat-arm command line.</description>
  <maintainer email="maintainers@ecat-arm.invalid">ecat_arm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ecat_arm_core</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
