"""policy_node with ``action_reference: setpoint`` and ``observe_setpoint: true`` in its
``env_config`` (issue 17): each target is the previous target plus the increment (bounded to
two steps around the measured arm), the state's joints are the previous target and its
gripper centre their forward kinematics, whatever the measured arm lags; a measured arm
further than two steps from the last target (a jog) restarts the set-point from it.

The references are the node's own command record (``JointIncrement``: the target it sent,
the increment, the state it saw) and the forward kinematics, with an arm that moves only
half of each command (a lagging controller)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_helpers import logs_of, spin_until, write_random_checkpoint
from test_policy_node import start_policy

from ur5_sim_bridge.envs import EnvConfig
from ur5_sim_bridge.envs.kinematics import HOME_Q, gripper_centre


@pytest.fixture(scope="module")
def sp_policy(ros, launch_module, tmp_path_factory: pytest.TempPathFactory,  # type: ignore[no-untyped-def]
              workspace: Path) -> Any:
    env_yaml = tmp_path_factory.mktemp("env") / "env.yaml"
    env_yaml.write_text("action_reference: setpoint\nobserve_setpoint: true\n")
    ckpt = write_random_checkpoint(tmp_path_factory.mktemp("ckpt") / "random15", seed=2)
    feeder, sup = start_policy(ros, launch_module, ckpt, [("policy_node", "env_config", str(env_yaml))])
    yield feeder, sup
    feeder.node.destroy_node()


def _decide(feeder: Any, sup: Any, q: np.ndarray) -> Any:
    """The decision on the joint state ``q`` (its stamp: a late one of an earlier state is not it)."""
    from ur5_sim_bridge.conversions import stamp_to_ns

    feeder.step(q=q)
    stamp = feeder.stamp_ns

    def mine() -> list[Any]:
        return [d for d in feeder.decisions if stamp_to_ns(d.header.stamp) == stamp]

    assert spin_until(feeder.node, lambda: bool(mine()), 3.0), logs_of(sup)
    d = mine()[0]
    assert d.sent, d.blocked_reason
    return d


@pytest.mark.ros
def test_targets_integrate_on_the_setpoint_and_the_state_shows_it(sp_policy: Any) -> None:
    feeder, sup = sp_policy
    step = EnvConfig().max_joint_step
    q = np.array(HOME_Q, dtype=float)
    prev = _decide(feeder, sup, q)
    lags = []
    for _ in range(6):  # the arm moves half-way to each target: it lags the set-point
        q = q + 0.5 * (np.asarray(prev.position) - q)
        cur = _decide(feeder, sup, q)
        target, prev_target = np.asarray(cur.position), np.asarray(prev.position)
        obs = np.asarray(cur.observation)
        np.testing.assert_allclose(obs[:6], prev_target, atol=1e-6)  # float32 state
        np.testing.assert_allclose(obs[6:9], gripper_centre(prev_target), atol=1e-5)
        np.testing.assert_allclose(target - prev_target, np.asarray(cur.delta), atol=1e-12)
        assert np.all(np.abs(cur.delta) <= step + 1e-12)
        assert np.all(np.abs(target - q) <= 2 * step + 1e-12)  # no wind-up past the measured arm
        np.testing.assert_allclose(np.asarray(cur.delta), np.clip(
            prev_target + np.asarray(cur.action) * step, q - 2 * step, q + 2 * step) - prev_target, atol=1e-9)
        lags.append(float(np.max(np.abs(prev_target - q))))
        prev = cur
    assert max(lags) > 0.1 * step  # the state is not the measured arm


@pytest.mark.ros
def test_a_jog_beyond_two_steps_restarts_the_setpoint_from_the_measured_arm(sp_policy: Any) -> None:
    feeder, sup = sp_policy
    step = EnvConfig().max_joint_step
    q = np.array(HOME_Q, dtype=float)
    _decide(feeder, sup, q)
    jogged = q + np.array([3 * step, 0, 0, 0, 0, 0])
    d = _decide(feeder, sup, jogged)
    np.testing.assert_allclose(np.asarray(d.observation)[:6], jogged, atol=1e-6)
    np.testing.assert_allclose(np.asarray(d.position) - jogged, np.asarray(d.delta), atol=1e-12)


@pytest.mark.ros
def test_the_model_brings_its_state_contract_and_refuses_another(ros: Any, tmp_path: Path, workspace: Path) -> None:
    """An exported model's ``provenance.json`` ``env_config`` sets the node's set-point
    reference and state without any ``env_config`` parameter; an ``env_config`` that sets a
    contract field otherwise is refused naming the field; a model without the record was
    trained with the defaults."""
    from rclpy.parameter import Parameter

    from klsac_ros.policy_node import PolicyNode

    contract = {"action_reference": "setpoint", "observe_setpoint": True, "observe_measured_gripper": True,
                "observe_last_action": False}
    model = write_random_checkpoint(tmp_path / "sp_model", provenance={"summary": "test", "env_config": contract})
    node = PolicyNode(parameter_overrides=[Parameter("checkpoint", value=str(model))])
    try:
        assert node.cfg.action_reference == "setpoint" and node.cfg.observe_setpoint
        assert node.cfg.observe_measured_gripper and node._setpoint_reference
    finally:
        node.destroy_node()
    old = write_random_checkpoint(tmp_path / "old_model", provenance={"summary": "before the contract"})
    env_yaml = tmp_path / "env.yaml"
    env_yaml.write_text("action_reference: setpoint\nobserve_setpoint: true\n")
    with pytest.raises(ValueError, match=r"observe_setpoint: False \(trained\) vs True \(parameter 'env_config'\)"):
        PolicyNode(parameter_overrides=[Parameter("checkpoint", value=str(old)),
                                        Parameter("env_config", value=str(env_yaml))])


@pytest.mark.ros
def test_a_decision_that_sent_nothing_restarts_the_setpoint_from_the_measured_arm(sp_policy: Any) -> None:
    """The robot program stops (the driver's robot_program_running false): the decision on the
    next state sends nothing; once it runs again the set-point starts from the measured joints
    (the state's joints are the measured ones, the target is they plus the increment), not from
    the last target sent, which the arm never reached."""
    from ros_helpers import spin_for
    from std_msgs.msg import Bool

    from ur5_sim_bridge.conversions import stamp_to_ns

    feeder, sup = sp_policy
    q = np.array(HOME_Q, dtype=float)
    prev = _decide(feeder, sup, q)
    q_lag = q + 0.5 * (np.asarray(prev.position) - q)  # half-way to the target sent
    feeder.running.publish(Bool(data=False))
    spin_for(feeder.node, 0.3)
    try:
        feeder.step(q=q_lag)
        stamp = feeder.stamp_ns
        assert spin_until(feeder.node, lambda: any(stamp_to_ns(d.header.stamp) == stamp for d in feeder.decisions),
                          3.0), logs_of(sup)
        assert not next(d for d in feeder.decisions if stamp_to_ns(d.header.stamp) == stamp).sent
    finally:
        feeder.running.publish(Bool(data=True))
        spin_for(feeder.node, 0.3)
    d = _decide(feeder, sup, q_lag)
    assert np.max(np.abs(np.asarray(prev.position) - q_lag)) > 1e-3  # the last target is not the arm
    np.testing.assert_allclose(np.asarray(d.observation)[:6], q_lag, atol=1e-6)
    np.testing.assert_allclose(np.asarray(d.position) - q_lag, np.asarray(d.delta), atol=1e-12)
