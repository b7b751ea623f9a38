"""ArUco + aligned-depth object localisation for a RealSense D435i (library + ROS 2 node)."""
