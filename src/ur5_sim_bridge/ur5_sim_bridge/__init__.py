"""Simulated UR5 + RG2 + D435i in pybullet: gymnasium tasks and a ROS 2 bridge speaking the UR driver's topics."""
