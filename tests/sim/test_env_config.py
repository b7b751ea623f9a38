"""EnvConfig validation and the shipped YAML file."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from ur5_sim_bridge.envs import EnvConfig, load_env_config

YAML = Path(__file__).resolve().parents[2] / "src" / "ur5_sim_bridge" / "config" / "ur5_env.yaml"


def test_shipped_yaml_equals_defaults() -> None:
    assert load_env_config(YAML) == EnvConfig()


def test_yaml_round_trip_and_nesting(tmp_path: Path) -> None:
    cfg = EnvConfig().replace(max_joint_step=0.1, object_region=((0.4, 0.5), (0.0, 0.1)))
    flat = tmp_path / "flat.yaml"
    flat.write_text(yaml.safe_dump(cfg.to_dict()))
    assert load_env_config(flat) == cfg
    nested = tmp_path / "nested.yaml"
    nested.write_text(yaml.safe_dump({"ur5_env": {"e3": 10.0}}))
    assert load_env_config(nested).e3 == 10.0
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_env_config(empty) == EnvConfig()


def test_unknown_key_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("max_joint_stepp: 0.1\n")
    with pytest.raises(ValueError, match="max_joint_stepp"):
        load_env_config(path)


@pytest.mark.parametrize(
    "field, value",
    [
        ("max_episode_steps", 0),
        ("max_joint_step", -0.1),
        ("max_joint_step", 0.2),  # faster than pi rad/s with 10 substeps at 240 Hz
        ("substeps", 2.5),
        ("grasp_radius", float("nan")),
        ("success_tolerance", 0.0),
        ("home_q", (0.0, 0.0, 4.0, 0.0, 0.0, 0.0)),  # elbow beyond +-pi
        ("home_q", (0.0, 0.0)),
        ("object_region", ((0.5, 0.4), (0.0, 0.1))),
        ("target_region", ((0.4, 2.0), (0.0, 0.1))),
        ("camera_far", 0.05),
        ("camera_target", (0.86, 0.11, 0.55)),  # = camera_eye
        ("camera_up", (0.34, 0.0, 0.55)),  # parallel to the viewing direction
        ("object_marker_size", 0.05),
        ("calibration_marker_id", 1),
        ("aruco_dictionary", "4X4"),
        ("terminate_on_collision", 1),
        ("e3", -1.0),
    ],
)
def test_invalid_values_name_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        EnvConfig().replace(**{field: value})


def test_velocity_limit_message() -> None:
    with pytest.raises(ValueError, match="velocity limit"):
        EnvConfig(max_joint_step=0.14)
    EnvConfig(max_joint_step=0.2, substeps=16)  # 0.2 rad in 1/15 s is fine


def test_state_contract_is_adopted_where_left_default_and_refused_where_set_otherwise() -> None:
    """``with_state_contract``: a model's contract fills the fields the config leaves at
    their defaults, a field the config sets otherwise is refused by name, a model without
    a record counts as trained with the defaults."""
    from ur5_sim_bridge.envs.config import STATE_CONTRACT, state_contract, with_state_contract

    sp = {"action_reference": "setpoint", "observe_setpoint": True, "observe_measured_gripper": False,
          "observe_last_action": False}
    cfg = with_state_contract(EnvConfig(grasp_radius=0.03), sp)
    # a record written before observe_camera_gripper existed: that field is the default's
    assert state_contract(cfg) == {**sp, "observe_camera_gripper": False} and cfg.grasp_radius == 0.03
    with pytest.raises(ValueError, match=r"observe_camera_gripper: False \(trained\) vs True"):
        with_state_contract(EnvConfig(observe_camera_gripper=True), sp)
    assert with_state_contract(cfg, sp) == cfg  # the same values set: agreed
    with pytest.raises(ValueError, match=r"observe_last_action: False \(trained\) vs True \(the env config\)"):
        with_state_contract(EnvConfig(observe_last_action=True), sp)
    with pytest.raises(ValueError, match="observe_setpoint: False"):  # no record: the defaults
        with_state_contract(cfg, None)
    assert with_state_contract(EnvConfig(), None) == EnvConfig()
    with pytest.raises(ValueError, match="unknown state-contract field.*grasp_radius"):
        with_state_contract(EnvConfig(), {"grasp_radius": 0.01})
    assert set(sp) | {"observe_camera_gripper"} == set(STATE_CONTRACT)
