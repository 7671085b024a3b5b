<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gw_dynamics</name>
  <version>0.1.0</version>
  <description>gw-pointing physical world: spacecraft plant, orbits and ephemeris, sensors, link delay; plus the shared simulation runtime (time, seeds, lockstep, bag writing, launcher).</description>
  <maintainer email="developers@gw-pointing.example.com">gw-pointing developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>gw_msgs</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
