<!-- Runs the gridcore node: roslaunch cpp_examples/ros/gridcore_node.launch node:=/path/to/ros1_node -->
<launch>
  <arg name="node" doc="path of the built ros1_node executable"/>
  <arg name="input_topic" default="points"/>
  <arg name="output_prefix" default="grid"/>
  <arg name="mode" default="exact"/>
  <arg name="height_offset" default="0.0"/>
  <node name="gridcore" pkg="" type="" launch-prefix="$(arg node)" output="screen" args="">
    <param name="input_topic" value="$(arg input_topic)"/>
    <param name="output_prefix" value="$(arg output_prefix)"/>
    <param name="mode" value="$(arg mode)"/>
    <param name="height_offset" value="$(arg height_offset)"/>
  </node>
</launch>
