"""ament_python build of klsac_core (colcon builds it into ros2_ws/install)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "klsac_core"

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
    description="KLSAC learning core: ALD kernel features, LS2BR critic, SAC actor (pure numpy/torch, no ROS).",
    license="BSD-3-Clause",
    entry_points={"console_scripts": ["klsac = klsac_core.cli:main"]},
)
