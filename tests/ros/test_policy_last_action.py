"""policy_node with ``EnvConfig.observe_last_action`` (issue 17): the state it acts on ends
with the increment of its previous command, as the in-process env's state ends with the
executed one, and a policy whose size disagrees with the env_config is refused by name.

The reference is the node's own command record (``JointIncrement.delta``: what it sent),
independent of how the node builds the state."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_helpers import logs_of, spin_until, write_random_checkpoint
from test_policy_node import start_policy

from ur5_sim_bridge.envs import EnvConfig
from ur5_sim_bridge.envs.kinematics import HOME_Q


@pytest.fixture(scope="module")
def env_yaml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("env") / "env.yaml"
    path.write_text("observe_last_action: true\n")
    return path


@pytest.fixture(scope="module")
def la_policy(ros, launch_module, env_yaml: Path, tmp_path_factory: pytest.TempPathFactory,  # type: ignore[no-untyped-def]
              workspace: Path) -> Any:
    ckpt = write_random_checkpoint(tmp_path_factory.mktemp("ckpt") / "random21", last_action=True)
    feeder, sup = start_policy(ros, launch_module, ckpt, [("policy_node", "env_config", str(env_yaml))])
    yield feeder, sup
    feeder.node.destroy_node()


@pytest.mark.ros
def test_the_state_ends_with_the_previous_commands_increment(la_policy: Any) -> None:
    feeder, sup = la_policy
    step = EnvConfig().max_joint_step
    q = np.array(HOME_Q, dtype=float)
    for _ in range(4):  # the arm follows each command (the next state is at its target)
        n = len(feeder.decisions)
        feeder.step(q=q)
        assert spin_until(feeder.node, lambda n=n: len(feeder.decisions) > n, 3.0), logs_of(sup)  # type: ignore[misc]
        q = np.asarray(feeder.decisions[-1].position, dtype=float)
    sent = [d for d in feeder.decisions if d.sent]
    assert len(sent) >= 4
    for prev, cur in zip(sent[-4:-1], sent[-3:]):
        obs = np.asarray(cur.observation)
        assert obs.shape == (21,)
        np.testing.assert_allclose(obs[15:], np.asarray(prev.delta) / step, atol=1e-6)
        assert np.any(np.abs(obs[15:]) > 1e-3)  # a random actor moves: the check is not of zeros


@pytest.mark.ros
def test_a_policy_of_the_wrong_size_is_refused_naming_env_config(ros: Any, env_yaml: Path, tmp_path: Path,
                                                                 workspace: Path) -> None:
    from rclpy.parameter import Parameter

    from klsac_ros.policy_node import PolicyNode

    ckpt = write_random_checkpoint(tmp_path / "random15")  # a 15-D policy, a 21-D state
    with pytest.raises(ValueError, match=r"15-D states.*'env_config'.*observe_last_action: true.*21-D or 27-D"):
        PolicyNode(parameter_overrides=[Parameter("checkpoint", value=str(ckpt)),
                                        Parameter("env_config", value=str(env_yaml))])
