"""KLSAC ROS 2 nodes: policy node, trainer node, bring-up."""
