"""ament_python build of perception (colcon builds it into ros2_ws/install)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "perception"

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
    description="ArUco + aligned-depth object localisation for a RealSense D435i (library + ROS 2 node).",
    license="BSD-3-Clause",
    entry_points={"console_scripts": ["object_localizer = perception.object_localizer_node:main"]},
)
