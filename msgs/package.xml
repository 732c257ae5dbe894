<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rsu_msgs</name>
  <version>0.1.0</version>
  <description>
    Interface messages of rsu-autolabel (auto-labeling of vehicles in road-side-unit LiDAR):
    DiscoveredObject and DiscoveredObjectArray. The Rust crate in this directory (Cargo.toml, src/)
    defines the same messages as serde structs; colcon builds only the interface package.
  </description>
  <maintainer email="maintainers@example.invalid">rsu-autolabel maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>geometry_msgs</depend>
  <depend>std_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>vision_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
