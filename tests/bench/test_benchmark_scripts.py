"""The diagnostic benchmark scripts run end to end on small budgets and write both files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_critic_gradient_script_small_run(tmp_path: Path) -> None:
    out = tmp_path / "cg"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "critic_gradient.py"), "--episodes", "12",
                           "--train-episodes", "9", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads(Path(f"{out}.json").read_text())
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import critic_gradient

    assert len(res["rows"]) == len(critic_gradient.VARIANTS)
    for row in res["rows"]:
        assert -1.0 <= row["cos_mean"] <= 1.0 and 0.0 <= row["frac_positive"] <= 1.0
        assert row["heldout_states"] > 0 and row["atoms"] > 0
    assert res["data"]["episodes"] == 12 and list(tmp_path.glob("*.tmp")) == []
    assert "| config/klsac_paper.yaml |" in Path(f"{out}.md").read_text()
    bad = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "critic_gradient.py"), "--episodes", "5",
                          "--train-episodes", "5", "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "--train-episodes" in bad.stderr


def test_learning_recipe_script_small_run(tmp_path: Path) -> None:
    """50 episodes = the warm-up only: the script runs, writes atomically, reports the
    untrained window and rejects bad arguments by name."""
    out = tmp_path / "lr_gamma0.5"  # a dot in the name must not be taken for a suffix
    script = str(ROOT / "benchmarks" / "learning_recipe.py")
    proc = subprocess.run([sys.executable, script, "--episodes", "50", "--seeds", "0", "--workers", "1",
                           "--set", "agent.warmup_steps=900", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads(Path(f"{out}.json").read_text())
    (run,) = res["runs"]
    assert run["seed"] == 0 and run["episodes"] == 50 and res["set"] == ["agent.warmup_steps=900"]
    assert 0.0 < run["untrained_first50"]["distance"] < 1.5 and run["atoms"] > 0
    assert "agent.warmup_steps=900" in Path(f"{out}.md").read_text() and list(tmp_path.glob("*.tmp")) == []
    for bad, field in ((["--set", "critic.gama=1"], "critic.gama"), (["--episodes", "10"], "--episodes"),
                       (["--config", "config/nope.yaml"], "--config")):
        r = subprocess.run([sys.executable, script, *bad, "--out", str(out)], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode != 0 and field in r.stderr
