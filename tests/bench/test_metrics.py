"""Metric code against hand-computed examples (window mean, std over seeds, ragged logs)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from bench_helpers import dev_config

from klsac_bench.config import WindowSpec
from klsac_bench.episode_log import EpisodeRecord, RunLog
from klsac_bench.metrics import (
    across_seeds,
    bin_means,
    curve_over_seeds,
    moving_average,
    window_mean,
)
from klsac_bench.report import aggregate, render_markdown
from klsac_bench.runner import run_dir_for


def test_window_bounds_and_size() -> None:
    w = WindowSpec(10, 10)
    assert w.bounds(2000) == (1990, 2009)
    assert w.size == 20
    assert WindowSpec(20, 20).bounds(2000) == (1980, 2019)


def test_window_mean_hand_example() -> None:
    values = np.arange(1, 11, dtype=float)  # episode k has value k
    w = WindowSpec(before=2, after=2)  # episodes E-2 .. E+1
    assert window_mean(values, 5, w) == pytest.approx((3 + 4 + 5 + 6) / 4)
    assert window_mean(values, 9, w) == pytest.approx((7 + 8 + 9 + 10) / 4)
    assert math.isnan(window_mean(values, 10, w))  # needs episode 11
    assert math.isnan(window_mean(values, 2, w))  # needs episode 0
    assert window_mean(values, 3, WindowSpec(0, 1)) == 3.0


def test_across_seeds_mean_std_and_missing() -> None:
    s = across_seeds([1.0, 3.0, math.nan], ddof=0)
    assert (s.mean, s.std, s.n) == (2.0, 1.0, 2)
    assert across_seeds([1.0, 3.0], ddof=1).std == pytest.approx(math.sqrt(2.0))
    one = across_seeds([4.0], ddof=1)
    assert one.mean == 4.0 and math.isnan(one.std)
    none = across_seeds([math.nan, math.nan])
    assert none.n == 0 and math.isnan(none.mean)
    assert none.to_dict()["mean"] is None


def test_moving_average_matches_naive_loop() -> None:
    x = np.random.default_rng(0).normal(size=37)
    for width in (1, 2, 5, 40):
        naive = np.array([x[max(0, i - width + 1) : i + 1].mean() for i in range(x.size)])
        np.testing.assert_allclose(moving_average(x, width), naive)
    with pytest.raises(ValueError):
        moving_average(x, 0)


def test_bin_means_last_bin_partial() -> None:
    np.testing.assert_allclose(bin_means([1, 2, 3, 4, 5], 2), [1.5, 3.5, 5.0])


def test_curve_over_seeds_ragged_matches_naive() -> None:
    curves = [np.array([1.0, 2.0, 3.0]), np.array([3.0, 4.0]), np.array([5.0])]
    mean, std, count = curve_over_seeds(curves, ddof=0)
    np.testing.assert_allclose(mean, [3.0, 3.0, 3.0])
    np.testing.assert_allclose(std, [float(np.std([1.0, 3.0, 5.0])), 1.0, 0.0])
    np.testing.assert_array_equal(count, [3, 2, 1])
    _, std1, _ = curve_over_seeds(curves, ddof=1)
    assert math.isnan(std1[2])


def _write_log(root: Path, task: str, algo: str, seed: int, dist: list[float],
               ret: list[float], success: list[int], meta: dict | None = None) -> None:
    log = RunLog(algo, task, seed, target_episodes=len(dist), checkpoint="ckpt_x",
                 meta=dict(meta or {}))
    for i, (d, r, s) in enumerate(zip(dist, ret, success)):
        log.episodes.append(EpisodeRecord(
            episode=i + 1, ret=r, length=20, dist_object_gripper=d, dist_object_target=0.5,
            success=bool(s), grasped=bool(s), collision=False, truncated=True, env_steps=20 * (i + 1),
            wall_time=0.5 * (i + 1)))
    log.save(run_dir_for(root, task, algo, seed) / "log.json")


def test_aggregate_hand_computed_ragged(tmp_path: Path) -> None:
    """Two seeds; seed 1 stopped early, so at E=6 only seed 0 covers the window."""
    cfg = dev_config(tmp_path, seeds=[0, 1], episodes=8, checkpoints=[3, 6],
                     window={"before": 1, "after": 2})  # window E-1 .. E+1
    root = Path(cfg.runs_dir)
    _write_log(root, "grasp", "sac", 0, dist=[0.8, 0.6, 0.4, 0.2, 0.1, 0.1, 0.1, 0.1],
               ret=[1.0, 2, 3, 4, 5, 6, 7, 8], success=[0, 0, 0, 1, 1, 1, 1, 1])
    _write_log(root, "grasp", "sac", 1, dist=[0.9, 0.7, 0.5, 0.3, 0.2],
               ret=[0.0, 1, 2, 3, 4], success=[0, 0, 1, 1, 1])
    res = aggregate(cfg)
    cell = res["tasks"]["grasp"]["algorithms"]["sac"]["table"]
    # E=3: seed 0 episodes 2..4 -> dist (0.6+0.4+0.2)/3 = 0.4, seed 1 -> (0.7+0.5+0.3)/3 = 0.5
    assert cell["3"]["distance"]["mean"] == pytest.approx(0.45)
    assert cell["3"]["distance"]["std"] == pytest.approx(0.05)  # ddof 0
    assert cell["3"]["reward"]["per_seed"] == pytest.approx([3.0, 2.0])
    assert cell["3"]["success"]["per_seed"] == pytest.approx([1 / 3, 2 / 3])
    assert cell["3"]["env_steps"]["mean"] == 60 and cell["3"]["wall_time"]["mean"] == 1.5
    # E=6: seed 1 has 5 episodes < 7 -> excluded, n=1
    assert cell["6"]["distance"]["n"] == 1
    assert cell["6"]["distance"]["mean"] == pytest.approx(0.1)
    assert cell["6"]["distance"]["per_seed"][1] is None
    totals = res["tasks"]["grasp"]["algorithms"]["sac"]["totals"]
    assert totals["episodes"]["per_seed"] == [8, 5]
    assert totals["steps_per_second"]["mean"] == pytest.approx(40.0)
    # the other algorithms have no logs; the placeholder is reported as such
    algos = res["tasks"]["grasp"]["algorithms"]
    assert algos["bmpo"]["status"] == "placeholder"
    assert algos["random"]["status"] == "missing"


def test_provenance_compute_and_hyperparameter_mismatch(tmp_path: Path) -> None:
    """Compute = sum of the runs' final wall-clock; a seed run with other hyper-parameters
    is named in the report (its mean over seeds would mix two configurations)."""
    cfg = dev_config(tmp_path, seeds=[0, 1, 2], episodes=4, checkpoints=[2],
                     window={"before": 1, "after": 2})
    root = Path(cfg.runs_dir)
    same = {"adapter": {"kind": "sb3", "hyperparameters": {"class": "SAC", "gradient_steps": 1}}}
    other = {"adapter": {"kind": "sb3", "hyperparameters": {"class": "SAC", "gradient_steps": 10}}}
    newer = {"adapter": {"kind": "sb3", "hyperparameters": {"class": "SAC", "gradient_steps": 1,
                                                            "new_field": "x"}}}
    for seed, meta in ((0, same), (1, other), (2, newer)):
        _write_log(root, "grasp", "sac", seed, dist=[0.5] * 4, ret=[1.0] * 4, success=[0] * 4,
                   meta=meta)
    res = aggregate(cfg, command="python -m klsac_bench report --config x.yaml")
    sac = res["tasks"]["grasp"]["algorithms"]["sac"]
    assert sac["seeds_with_other_hyperparameters"] == [1]  # seed 2 only recorded an extra key
    assert sac["hyperparameter_keys_not_in_every_seed"] == {"2": ["hyperparameters.new_field"]}
    assert sac["compute_seconds"] == pytest.approx(3 * 0.5 * 4)  # 3 runs x 4 episodes x 0.5 s
    assert res["compute_seconds"] == pytest.approx(6.0)
    md = render_markdown(res)
    assert "## Provenance" in md
    assert "python -m klsac_bench report --config x.yaml" in md
    assert "seeds 1 ran other hyper-parameters" in md
    assert "seeds 2 and the first seed did not record the same keys (hyperparameters.new_field" in md
    assert '"gradient_steps": 1' in md  # the first seed's hyper-parameters are listed
