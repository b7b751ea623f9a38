"""tests/ros_domains.py: concurrent pytest-xdist workers never draw the same ROS domain."""

from __future__ import annotations

import pytest
import ros_domains


def _draws(monkeypatch: pytest.MonkeyPatch, worker: str | None, count: str | None, n: int = 400) -> set[int]:
    for key, value in (("PYTEST_XDIST_WORKER", worker), ("PYTEST_XDIST_WORKER_COUNT", count)):
        if value is None:
            monkeypatch.delenv(key, raising=False)
        else:
            monkeypatch.setenv(key, value)
    return {ros_domains.domain_id(110, 200) for _ in range(n)}


def test_workers_draw_disjoint_domains_and_one_process_draws_the_whole_range(monkeypatch: pytest.MonkeyPatch) -> None:
    gw0, gw1 = _draws(monkeypatch, "gw0", "2"), _draws(monkeypatch, "gw1", "2")
    assert not gw0 & gw1 and gw0 | gw1 <= set(range(110, 201))
    assert len(gw0) > 30 and len(gw1) > 30  # still random within the worker's share
    three = [_draws(monkeypatch, f"gw{k}", "3") for k in range(3)]
    assert not (three[0] & three[1] or three[0] & three[2] or three[1] & three[2])
    alone = _draws(monkeypatch, None, None, 2000)
    assert alone == set(range(110, 201))  # no xdist: any id of the range (91 ids, 2,000 draws)
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw1")
    monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", "2")
    with pytest.raises(ValueError, match="worker 1 of 2"):
        ros_domains.domain_id(110, 110)  # the only id is the other worker's
