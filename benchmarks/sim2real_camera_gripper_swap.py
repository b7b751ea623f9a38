"""Issue 17, finding 10 (docs/sim2real.md): a policy trained on the kinematic gripper centre
run, without retraining, on the gripper centre the camera sees.

``benchmarks/sim2real.py`` with one change: ``RandomizedEnv``'s state gets, in every step, the
true gripper centre through the episode's camera error, bias and a jitter draw of its own (the
marker always seen), in place of the forward kinematics of the offset joints. The policy's own
state contract is kept (a model with ``observe_camera_gripper: false``), so this is not a world
it was trained in: a diagnostic of how much of the joint offset's cost the state carries, not
an evaluation of a deployable combination.

Run::

    .venv/bin/python benchmarks/sim2real_camera_gripper_swap.py [--obstacles] --policy NAME=PATH
        [sim2real.py's other arguments]
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for sub in ("klsac_core", "ur5_sim_bridge"):
    sys.path.insert(0, str(ROOT / "src" / sub))
sys.path.insert(0, str(ROOT / "benchmarks"))

from ur5_sim_bridge.envs import randomization  # noqa: E402
from ur5_sim_bridge.envs.kinematics import gripper_centre  # noqa: E402

_observe = randomization.RandomizedEnv._observe


def _observe_camera_gripper(self: Any, obs: np.ndarray) -> np.ndarray:
    out = np.array(_observe(self, obs), copy=True)
    out[6:9] = self.seen_by_camera(gripper_centre(self.base.joint_positions()))
    return out


if __name__ == "__main__":
    randomization.RandomizedEnv._observe = _observe_camera_gripper  # type: ignore[method-assign]
    runpy.run_path(str(ROOT / "benchmarks" / "sim2real.py"), run_name="__main__",
                   init_globals={"RECORDED_SCRIPT": "benchmarks/sim2real_camera_gripper_swap.py"})
