"""ament_python build of ur5_sim_bridge (colcon builds it into ros2_ws/install)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ur5_sim_bridge"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    include_package_data=True,
    package_data={PACKAGE: ["assets/*", "assets/**/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
        ("share/" + PACKAGE + "/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="KLSAC developers",
    maintainer_email="dev@klsac.invalid",
    description="Simulated UR5 + RG2 + D435i in pybullet: gymnasium tasks and a ROS 2 bridge speaking the UR driver's topics.",
    license="BSD-3-Clause",
    entry_points={"console_scripts": ["sim_node = ur5_sim_bridge.sim_node:main"]},
)
