"""ament_python build of klsac_common (colcon builds it into ros2_ws/install)."""

from setuptools import find_packages, setup

PACKAGE = "klsac_common"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="KLSAC developers",
    maintainer_email="dev@klsac.invalid",
    description="Shared node helpers: ParamSpec/declare_parameters and rigid-transform/quaternion conversions.",
    license="BSD-3-Clause",
)
