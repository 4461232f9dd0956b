<?xml version="1.0"?>
<!-- Lets roslaunch find the example node: CMake copies this file and the launch file next to
     the built ros1_node in BUILD/ros/gridcore_ros/. -->
<package format="2">
  <name>gridcore_ros</name>
  <version>0.2.0</version>
  <description>Example ROS 1 node of the gridcore C ABI: PointCloud2 in, grid-map layers out.</description>
  <maintainer email="noreply@example.invalid">semgrid developers</maintainer>
  <license>MIT OR Apache-2.0</license>
  <buildtool_depend>catkin</buildtool_depend>
  <depend>roscpp</depend>
  <depend>sensor_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>std_msgs</depend>
</package>
