<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fel_mj_msgs</name>
  <version>0.1.0</version>
  <description>Message definitions of fel_mj's logs (ROS 2 bags in MCAP): the full-rate
    signals of a segment of an arm run (Segment), the learner's state per step (ControllerState),
    and a sample of a paper reproduction's simulation (LtiSample). Build it to play a fel_mj log
    with ros2 bag play.</description>
  <maintainer email="fel_mj@example.org">fel_mj</maintainer>
  <license>MIT</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
