<!-- The gridcore example node. After building cpp_examples (see the README):
       export ROS_PACKAGE_PATH=BUILD/ros:$ROS_PACKAGE_PATH
       roslaunch gridcore_ros gridcore_node.launch input_topic:=/velodyne_points mode:=polar -->
<launch>
  <arg name="input_topic" default="points" doc="sensor_msgs/PointCloud2 with float32 x, y, z, intensity"/>
  <arg name="output_prefix" default="grid" doc="publishes PREFIX/LAYER (OccupancyGrid) and PREFIX/layers (Float32MultiArray)"/>
  <arg name="mode" default="exact" doc="exact or polar"/>
  <arg name="height_offset" default="0.0" doc="added to every height [m], e.g. 1.73 for heights above the ground"/>
  <node name="gridcore" pkg="gridcore_ros" type="ros1_node" output="screen">
    <param name="input_topic" value="$(arg input_topic)"/>
    <param name="output_prefix" value="$(arg output_prefix)"/>
    <param name="mode" value="$(arg mode)"/>
    <param name="height_offset" value="$(arg height_offset)"/>
  </node>
</launch>
