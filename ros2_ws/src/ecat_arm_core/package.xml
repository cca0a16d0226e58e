<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ecat_arm_core</name>
  <version>0.1.0</version>
  <description>Pure-Python core of ecat_arm: flexible-joint actuator, friction, CiA 402 drives, PyBullet arm, joint torque controllers (PD-ADRC, ADRC, DLR, TDC, PID), impedance law and metrics. Imports no rclpy.</description>
  <maintainer email="maintainers@ecat-arm.invalid">ecat_arm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>pinocchio</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
