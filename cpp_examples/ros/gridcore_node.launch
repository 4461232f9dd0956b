<!-- The gridcore example node. After building cpp_examples (see the README):
       export ROS_PACKAGE_PATH=BUILD/ros:$ROS_PACKAGE_PATH
       roslaunch gridcore_ros gridcore_node.launch input_topic:=/velodyne_points mode:=polar -->
<launch>
  <arg name="input_topic" default="points" doc="sensor_msgs/PointCloud2 with float32 x, y, z, intensity"/>
  <arg name="output_prefix" default="grid" doc="publishes PREFIX/LAYER (OccupancyGrid) and PREFIX/layers (Float32MultiArray)"/>
  <arg name="mode" default="exact" doc="exact or polar"/>
  <arg name="height_offset" default="0.0" doc="added to every height [m], e.g. 1.73 for heights above the ground"/>
  <arg name="threads" default="1" doc="each cloud's layers in this many parts on as many threads (1-16; the same layers)"/>
  <arg name="model" default="" doc="a contract-v1 or v2 .onnx: publishes PREFIX/semantic and PREFIX/semantic_image (needs a gridcore package with GRIDCORE_FEATURES=infer)"/>
  <arg name="model_provider" default="auto" doc="auto, cpu, cuda or tensorrt"/>
  <arg name="model_threads" default="0" doc="ONNX Runtime threads (0: all cores)"/>
  <node name="gridcore" pkg="gridcore_ros" type="ros1_node" output="screen">
    <param name="input_topic" value="$(arg input_topic)"/>
    <param name="output_prefix" value="$(arg output_prefix)"/>
    <param name="mode" value="$(arg mode)"/>
    <param name="height_offset" value="$(arg height_offset)"/>
    <param name="threads" value="$(arg threads)"/>
    <param name="model" value="$(arg model)"/>
    <param name="model_provider" value="$(arg model_provider)"/>
    <param name="model_threads" value="$(arg model_threads)"/>
  </node>
</launch>
