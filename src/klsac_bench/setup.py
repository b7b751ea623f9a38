"""ament_python build of klsac_bench (colcon builds it into ros2_ws/install)."""

from setuptools import find_packages, setup

PACKAGE = "klsac_bench"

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
    description="Comparison harness (paper Tables 3-4, Figs. 2-5): KLSAC vs SB3 SAC/TD3/DDPG on the UR5 tasks.",
    license="BSD-3-Clause",
    entry_points={"console_scripts": ["klsac-bench = klsac_bench.cli:main"]},
)
