# A batch of transforms, each a parent frame -> child frame pose at a time: the message of
# /tf (dynamic, per state) and /tf_static (latched). Wire-compatible with tf2_msgs/TFMessage
# of ROS 2 Jazzy (README.md).
geometry_msgs/TransformStamped[] transforms
