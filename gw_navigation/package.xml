<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gw_navigation</name>
  <version>0.1.0</version>
  <description>gw-pointing navigation and guidance: MEKF attitude estimation fused with the inertial sensors and baselines, pointing error, point-ahead angles, laser link acquisition.</description>
  <maintainer email="developers@gw-pointing.example.com">gw-pointing developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>gw_msgs</exec_depend>
  <exec_depend>gw_dynamics</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
