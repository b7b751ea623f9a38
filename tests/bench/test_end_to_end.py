"""End to end: the CI-sized configuration (every algorithm, both tasks) produces the
results JSON, the Markdown table with the right columns and the plots; the dev config
exercises the spawned worker pool and the JSON-only re-render."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from bench_helpers import ROOT, dev_config

from klsac_bench.cli import main
from klsac_bench.config import load_bench_config
from klsac_bench.report import build_report
from klsac_bench.runner import run_all

TABLE_ROWS = ("Distance (m)", "Reward", "Success rate", "Env steps", "Wall-clock (s)")


def _check_outputs(out: Path, labels: list[str], tasks: list[str], checkpoints: list[int]) -> dict:
    results = json.loads((out / "results.json").read_text())
    md = (out / "results.md").read_text()
    header = "| Metric | Episode | " + " | ".join(labels) + " |"
    assert md.count(header) == len(tasks)
    for row in TABLE_ROWS:
        for e in checkpoints:
            assert md.count(f"| {row} | {e} |") == len(tasks)
    for task in tasks:
        for metric in ("distance", "reward"):
            png = out / f"{metric}_{task}.png"
            assert png.stat().st_size > 5000 and png.read_bytes()[:4] == b"\x89PNG"
    return results


def test_tiny_ur5_config_all_algorithms(tmp_path: Path) -> None:
    pytest.importorskip("ur5_sim_bridge.envs")
    pytest.importorskip("perception.localization")
    cfg = load_bench_config(ROOT / "config" / "bench_tiny.yaml")
    cfg = dataclasses.replace(cfg, runs_dir=str(tmp_path / "runs"))
    results = run_all(cfg, show_progress=False)
    assert all(r.ok for r in results), [r.error for r in results if not r.ok]
    assert len(results) == 2 * 7  # placeholder BMPO is not run
    out = tmp_path / "out"
    build_report(cfg, out)
    res = _check_outputs(out, [a.label for a in cfg.algorithms], [t.name for t in cfg.tasks],
                         list(cfg.reached_checkpoints()))
    for task in res["tasks"].values():
        for name, algo in task["algorithms"].items():
            if name == "bmpo":
                assert algo["status"] == "placeholder"
                continue
            assert algo["status"] == "ok", name
            assert algo["totals"]["episodes"]["mean"] == cfg.budget(cfg.algo(name))
            assert algo["transfer"]["perceived_success"]["n"] == 1, name
        expert = task["algorithms"]["expert"]
        assert expert["totals"]["final_success"]["mean"] == 1.0  # the tasks are solvable
    # per-update scalars in TensorBoard event files: KLSAC's (klsac_core.eventlog), SB3's own logger
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    runs = tmp_path / "runs"
    for pattern, tag in (("**/tensorboard/events.out.tfevents.*", "update/q_mean"),
                         ("**/sb3_log/*/events.out.tfevents.*", "time/fps")):
        files = sorted(runs.glob(pattern))
        assert files, pattern
        for f in files:
            acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
            acc.Reload()
            if tag in acc.Tags()["scalars"]:
                break
        else:
            raise AssertionError(f"no {tag} in {files}")


def test_dev_config_parallel_and_rerender(tmp_path: Path) -> None:
    cfg = dev_config(tmp_path, workers=2, seeds=[0, 1])
    out = tmp_path / "out"
    conf = tmp_path / "dev.yaml"
    import yaml

    conf.write_text(yaml.safe_dump({"bench": {
        "name": "dev", "runs_dir": cfg.runs_dir, "env_imports": list(cfg.env_imports),
        "tasks": [{"name": t.name, "env_id": t.env_id} for t in cfg.tasks],
        "seeds": [0, 1], "episodes": 6, "reference_episodes": 3, "checkpoints": [3],
        "window": {"before": 1, "after": 2}, "checkpoint_every": 2, "workers": 2,
        "transfer": {"enabled": True, "episodes": 1, "source": "ground_truth"},
        "algorithms": {
            "sac": {"kind": "sb3", "sb3_class": "SAC", "label": "SAC",
                    "kwargs": {"learning_starts": 60, "batch_size": 32}},
            "bmpo": {"kind": "placeholder", "label": "BMPO", "note": "not in SB3"},
            "random": {"kind": "random", "label": "Random"},
        }}}, sort_keys=False))
    assert main(["run", "--config", str(conf), "--out", str(out), "--no-progress"]) == 0
    res = _check_outputs(out, ["SAC", "BMPO", "Random"], ["grasp", "grasp_obstacles"], [3])
    assert res["tasks"]["grasp"]["algorithms"]["sac"]["totals"]["episodes"]["per_seed"] == [6, 6]
    # a rerun skips everything; the report can be rebuilt from results.json alone
    assert main(["run", "--config", str(conf), "--out", str(out), "--no-progress"]) == 0
    (out / "results.md").unlink()
    assert main(["report", "--out", str(out)]) == 0
    assert (out / "results.md").exists()
