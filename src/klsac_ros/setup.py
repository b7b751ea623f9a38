"""ament_python build of klsac_ros (colcon builds it into ros2_ws/install)."""

import os
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "klsac_ros"

# The node graph and node parameter files live in the repository's top-level config/
# (shared with bin/klsac-run and the tests); install them with the package so the launch
# files find them in share/klsac_ros/config on a real ROS install.
_REPO_CONFIG = Path(__file__).resolve().parent.parent.parent / "config"
_NODE_CONFIGS = ("nodes.yaml", "sim_node.yaml", "policy_node.yaml", "gripper_node.yaml", "perception.yaml",
                 "klsac.rviz")
_SHARED = [os.path.relpath(_REPO_CONFIG / n) for n in _NODE_CONFIGS if (_REPO_CONFIG / n).is_file()]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    include_package_data=True,
    package_data={PACKAGE: ["assets/*", "assets/**/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml") + _SHARED),  # + klsac.rviz
        ("share/" + PACKAGE + "/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="KLSAC developers",
    maintainer_email="dev@klsac.invalid",
    description="KLSAC ROS 2 nodes: policy node, trainer node, bring-up.",
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "policy_node = klsac_ros.policy_node:main",
            "target_node = klsac_ros.target_node:main",
            "gripper_node = klsac_ros.gripper_node:main",
            "trainer_node = klsac_ros.trainer_node:main",
            "bringup = klsac_ros.bringup:main",
            "demo = klsac_ros.demo:main",
            "bag = klsac_ros.bag.__main__:main",
        ]
    },
)
