# The transforms of /tf and /tf_static (field list of ROS tf2_msgs/TFMessage).
geometry_msgs/TransformStamped[] transforms
