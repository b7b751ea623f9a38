"""benchmarks/comparison_learning.py: the per-seed summary, the confidence intervals and the
report of a partial grid (references computed here by hand / by numerical integration)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import comparison_learning as cl  # noqa: E402


def _t_coverage(q: float, df: int) -> float:
    """P(|T| <= q) for Student's t with ``df`` degrees of freedom (trapezoid on its pdf)."""
    x = np.linspace(-q, q, 200_001)
    c = math.gamma((df + 1) / 2) / (math.sqrt(df * math.pi) * math.gamma(df / 2))
    y = c * (1 + x**2 / df) ** (-(df + 1) / 2)
    return float(np.sum((y[1:] + y[:-1]) * np.diff(x)) / 2)


@pytest.mark.parametrize("n", [2, 3, 5, 10])
def test_t_quantiles_cover_95_percent(n: int) -> None:
    assert _t_coverage(cl._t95(n), n - 1) == pytest.approx(0.95, abs=2e-4)


def test_mean_ci_by_hand() -> None:
    m, h = cl.mean_ci([0.9, 1.0, 0.95, 0.97, 0.93])
    sd = math.sqrt(sum((v - 0.95) ** 2 for v in [0.9, 1.0, 0.95, 0.97, 0.93]) / 4)
    assert m == pytest.approx(0.95) and h == pytest.approx(2.776 * sd / math.sqrt(5))
    assert math.isnan(cl.mean_ci([0.5])[1]) and math.isnan(cl.mean_ci([])[0])


def _cell(seed: int, successes: list[float], algo: str = "td3") -> dict:
    rows = []
    for k, ps in enumerate(successes):
        ep = 200 * k
        curve = [[float(10 * (ep + i)), 0.01 * i, float(i % 2)] for i in range(200)] if k else []
        rows.append({"seed": seed, "algo": algo, "episode": ep, "demo_episodes": 400, "total_episodes": 400 + ep,
                     "env_steps": 20 * (400 + ep), "train_wall_s": 10.0 * ep, "place_success": ps,
                     "grasp_rate": 1.0, "contacts": 0.1, "obstacle_contacts": 0.0, "final_d_gripper_cube": 0.07,
                     "final_d_cube_target": 0.01 * (seed + 1), "train_curve": curve})
    # the keys of a learning_success.py --json-only file that the report reads
    return {"rows": rows, "algo": algo, "config": "config/klsac.yaml", "set": ["critic.workers=1"],
            "env": "klsac/UR5Grasp-v0", "eval_episodes": 100, "threads": 1,
            "machine": {"cpu": "test", "cores": 2, "python": "3", "torch": "2", "numpy": "2", "date": "today"}}


def test_seed_summary_by_hand() -> None:
    s = cl.seed_summary(_cell(3, [0.5, 0.94, 0.96, 0.99]), threshold=0.95)
    assert s["episodes_to_threshold"] == 800  # the first checkpoint >= 95 %: training episode 400 + 400 demos
    # the last 20 training episodes: i = 180..199 of the third block (ep = 600)
    assert s["final_distance"] == pytest.approx(np.mean([0.01 * i for i in range(180, 200)]))
    assert s["final_reward"] == pytest.approx(np.mean([10.0 * (600 + i) for i in range(180, 200)]))
    assert s["final_train_success"] == pytest.approx(0.5) and s["wall_s"] == 6000.0
    assert cl.seed_summary(_cell(3, [0.5, 0.6]), threshold=0.95)["episodes_to_threshold"] is None


def test_report_of_a_partial_grid(tmp_path: Path) -> None:
    for seed in (0, 1):
        (tmp_path / f"grasp_td3_s{seed}.json").write_text(json.dumps(_cell(seed, [0.8, 0.9, 0.97])))
    (tmp_path / "grasp_klsac_s0.json").write_text(json.dumps(_cell(0, [0.99, 0.99, 0.98], "klsac")))
    args = type("A", (), {"out": str(tmp_path), "paper": str(tmp_path / "none.json")})()
    assert cl.report(args) == 0
    md = (tmp_path / "results.md").read_text()
    assert "| TD3 (learning config) | 0,1 (3 missing) |" in md
    assert "| DDPG (learning config) | missing |" in md and "| SAC (learning config) | missing |" in md
    assert "| 800 / 800 |" in md  # TD3 reaches 95 % at checkpoint 800 on both seeds
    assert "Ranking by final place success" in md and "KLSAC ~ TD3" in md  # 98 % (1 seed) vs 97 +- 0 % (2)
    assert "no difference is established" in md
    res = json.loads((tmp_path / "results.json").read_text())
    td3 = res["tasks"]["grasp"]["algorithms"]["td3"]
    assert td3["episodes_to_threshold"] == [800, 800] and td3["core_hours"] == pytest.approx(2 * 4000 / 3600)
    assert {"distance_grasp.png", "reward_grasp.png", "success_grasp.png"} <= set(res["figures"])
    # every checkpoint over the seeds, one table per algorithm: TD3's two seeds at episode 200
    # both place 90 %; their final cube-target distances are 0.01 and 0.02 m
    assert res["checkpoint_tables"] == ["grasp_klsac.md", "grasp_td3.md"] and "`grasp_td3.md`" in md
    td3_md = (tmp_path / "grasp_td3.md").read_text()
    assert "--algos td3 --tasks grasp --seeds 0,1" in td3_md
    assert "| 200 | 600 | 12000 | 0.90 ± 0.00 | 0.90 | 1.00 ± 0.00 | 0.10 ± 0.00 | 0.00 ± 0.00 | 0.070 | 0.015 | 2000 |" in td3_md
    assert "- seed 1: 0: 0.80, 200: 0.90, 400: 0.97" in td3_md and (tmp_path / "grasp_td3.png").stat().st_size > 0


def test_ranking_needs_separated_intervals() -> None:
    def algo(label: str, values: list[float]) -> dict:
        return {"label": label, "seeds": list(range(len(values))), "final_place_success": cl.mean_ci(values)}

    task = {"algorithms": {"klsac": algo("KLSAC", [0.99, 0.98, 0.99]), "sac": algo("SAC", [0.80, 0.84, 0.82]),
                           "td3": algo("TD3", [0.83, 0.79, 0.85])}}
    assert [r[0] for r in cl.ranking(task)] == ["KLSAC", "TD3", "SAC"]
    sentence = cl.ranking_sentence(task)
    assert "KLSAC > TD3, TD3 ~ SAC" in sentence and "KLSAC first, as the paper claims" in sentence
    assert "established" not in sentence


def test_cell_command_is_a_learning_success_run_and_keeps_checkpoints_only_when_asked(tmp_path: Path) -> None:
    import argparse
    import subprocess

    args = argparse.Namespace(episodes=1600, eval_every=200, eval_episodes=100, save_dir=None)
    dest = cl.cell_path(tmp_path, "obstacles", "klsac", 3)
    cmd = cl.cell_command(args, "obstacles", "klsac", 3, dest)
    assert cmd[1].endswith("learning_success.py") and "--save-dir" not in cmd
    assert cmd[cmd.index("--seeds") + 1] == "3" and "--obstacles" in cmd
    assert cmd[cmd.index("--out") + 1] == str(tmp_path / "obstacles_klsac_s3")
    args.save_dir = str(tmp_path / "ck")
    cmd = cl.cell_command(args, "grasp", "sac", 0, cl.cell_path(tmp_path, "grasp", "sac", 0))
    assert cmd[cmd.index("--save-dir") + 1] == str(tmp_path / "ck" / "grasp_sac_s0") and "--obstacles" not in cmd
    # learning_success itself accepts every option the harness passes
    helptext = subprocess.run([sys.executable, cmd[1], "--help"], capture_output=True, text=True, check=True).stdout
    for opt in [c for c in cmd[2:] if c.startswith("--")]:
        assert opt in helptext, opt


def test_paper_rows_carry_the_deterministic_evaluation_and_core_hours(tmp_path: Path) -> None:
    """The paper-settings rows: place success from the earlier comparison's deterministic
    transfer check (mean ± t-interval over seeds, by hand), core-hours from its per-seed wall."""
    row = {"distance": {"mean": 0.4, "std": 0.1, "n": 3}, "reward": {"mean": 1e3, "std": 10.0, "n": 3},
           "success": {"mean": 0.0}, "env_steps": {}, "wall_time": {}}
    res = {"tasks": {"grasp": {"env_id": "klsac/UR5Grasp-v0", "algorithms": {"sac": {
        "status": "ok", "table": {"2000": row},
        "totals": {"wall_time": {"mean": 1200.0, "per_seed": [1000.0, 1200.0, 1400.0]}},
        "transfer": {"episodes": 20, "gt_success": {"per_seed": [0.1, 0.2, 0.3]}}}}}}}
    path = tmp_path / "paper.json"
    path.write_text(json.dumps(res))
    got = cl.paper_rows(path)["grasp"]["sac"]
    half = 4.302652729911275 * 0.1 / math.sqrt(3)  # t(0.975, 2) * sd / sqrt(n)
    assert got["eval_success"] == pytest.approx((0.2, half), rel=1e-3)  # _t95: a 4-digit quantile
    assert got["core_hours"] == pytest.approx(3600.0 / 3600.0) and got["eval_episodes"] == 20
