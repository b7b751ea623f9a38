"""ament_python build of klsac_ros (colcon builds it into ros2_ws/install)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "klsac_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    include_package_data=True,
    package_data={PACKAGE: ["assets/*", "assets/**/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        # the node graph (nodes.yaml), this package's node parameter files and the RViz view
        ("share/" + PACKAGE + "/config", glob("config/*.yaml") + glob("config/*.rviz")),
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
