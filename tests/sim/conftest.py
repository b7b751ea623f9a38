"""Shared simulator fixtures (one pybullet client per task for the whole session)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from ur5_sim_bridge.envs import UR5GraspEnv


@pytest.fixture(scope="session")
def grasp_env() -> Iterator[UR5GraspEnv]:
    env = UR5GraspEnv(obstacles=False)
    yield env
    env.close()


@pytest.fixture(scope="session")
def obstacle_env() -> Iterator[UR5GraspEnv]:
    env = UR5GraspEnv(obstacles=True)
    yield env
    env.close()
