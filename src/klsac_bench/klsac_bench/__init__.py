"""Comparison benchmark of Section 4.2 (Tables 3-4, Figs. 2-5): KLSAC vs SB3 baselines.

In-process harness, no ROS. Entry point::

    python -m klsac_bench run --config config/bench.yaml --out benchmarks/results/comparison
    python -m klsac_bench report --config config/bench.yaml --out benchmarks/results/comparison

Modules: :mod:`~.config` (typed YAML config), :mod:`~.runner` (resumable parallel jobs),
:mod:`~.adapters` / :mod:`~.sb3_adapter` / :mod:`~.klsac_adapter` (algorithms),
:mod:`~.episode_log` + :mod:`~.context` (atomic logs and checkpoints), :mod:`~.metrics`
(window statistics), :mod:`~.report` (JSON, Markdown, plots), :mod:`~.transfer`
(perception-in-the-loop evaluation), :mod:`~.devenv` (Pendulum stand-in task).
Heavy dependencies (torch, SB3, matplotlib, the envs) are imported only where used.
"""

from klsac_bench.config import AlgoSpec, BenchConfig, TaskSpec, load_bench_config

__all__ = ["AlgoSpec", "BenchConfig", "TaskSpec", "load_bench_config"]
