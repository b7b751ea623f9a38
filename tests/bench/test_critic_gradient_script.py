"""benchmarks/critic_gradient.py runs end to end on a small data set and writes both files."""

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
    res = json.loads(out.with_suffix(".json").read_text())
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import critic_gradient

    assert len(res["rows"]) == len(critic_gradient.VARIANTS)
    for row in res["rows"]:
        assert -1.0 <= row["cos_mean"] <= 1.0 and 0.0 <= row["frac_positive"] <= 1.0
        assert row["heldout_states"] > 0 and row["atoms"] > 0
    assert res["data"]["episodes"] == 12 and list(tmp_path.glob("*.tmp")) == []
    assert "| config/klsac.yaml |" in out.with_suffix(".md").read_text()
    bad = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "critic_gradient.py"), "--episodes", "5",
                          "--train-episodes", "5", "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "--train-episodes" in bad.stderr
