<?xml version="1.0"?>
<package format="3">
  <name>bodyschema_msgs</name>
  <version>0.2.0</version>
  <description>Messages of the bodyschema ROS 2 node: the answer to each goal.</description>
  <maintainer email="bodyschema@invalid">bodyschema</maintainer>
  <license>MIT OR Apache-2.0</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>std_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
