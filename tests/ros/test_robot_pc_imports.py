"""The nodes that run on a robot PC load no simulator: importing them (as ``ros2 run``
does, from the colcon install) leaves ``pybullet`` and the SB3 baselines out of
``sys.modules``. Only ``sim_node`` may load the physics engine."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROBOT_PC_MODULES = [
    "klsac_ros.policy_node",
    "klsac_ros.trainer_node",
    "klsac_ros.target_node",
    "klsac_ros.gripper_node",
    "perception.object_localizer_node",
    "klsac_ros.bag",
    "klsac_ros.bag.offline",
    "klsac_ros.bag.player",
    "klsac_ros.bag.recorder",
    "klsac_ros.bag.repair",
    "klsac_ros.bag.info",
]
BANNED = ("pybullet", "pybullet_data", "stable_baselines3")

_SCRIPT = (
    "import importlib, sys\n"
    "importlib.import_module(sys.argv[1])\n"
    f"print(','.join(sorted(n for n in sys.modules if n.split('.')[0] in {BANNED!r})))\n"
)


@pytest.mark.ros
@pytest.mark.parametrize("module", ROBOT_PC_MODULES)
def test_robot_pc_node_imports_no_simulator(workspace: Path, module: str) -> None:
    out = subprocess.run([sys.executable, "-c", _SCRIPT, module], capture_output=True, text=True,
                         env=dict(os.environ), timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "", f"importing {module} loaded {out.stdout.strip()}"


@pytest.mark.ros
def test_the_check_sees_the_simulator_when_it_is_imported(workspace: Path) -> None:
    """The same check reports pybullet for sim_node (the one node that needs it)."""
    out = subprocess.run([sys.executable, "-c", _SCRIPT, "ur5_sim_bridge.sim_node"], capture_output=True, text=True,
                         env=dict(os.environ), timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "pybullet" in out.stdout.strip().split(",")
