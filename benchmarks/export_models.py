"""Ship a trained policy: export one seed's checkpoint of a ``learning_success.py`` run as an
inference-only model directory (``policy.safetensors`` + ``provenance.json``, with a SHA-256
manifest), e.g. ``models/ur5_grasp``.

Run::

    bin/klsac-run --exec .venv/bin/python benchmarks/export_models.py --results benchmarks/results/learning_success.json \\
        --save-dir runs/ls_grasp --seed 0 --episode 500 --out models/ur5_grasp

The provenance records the training command (from the results file), the commit, the seed,
the checkpoint's full KLSAC config, the env id, the env's state contract (``env_config``:
``ur5_sim_bridge.envs.config.STATE_CONTRACT``, from the run's ``--env-set``), and that
checkpoint's deterministic evaluation row from the results file (place success on the
held-out layouts, ...).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for _sub in ("klsac_core", "ur5_sim_bridge"):
    sys.path.insert(0, str(ROOT / "src" / _sub))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_io import git_commit  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--results", required=True, type=Path, help="learning_success JSON of the run")
    p.add_argument("--save-dir", required=True, type=Path, help="the run's --save-dir")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episode", type=int, required=True, help="training episodes of the checkpoint")
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--commit", default=None, help="commit the run trained with (default: the results file's "
                   "'commit', else HEAD at export)")
    args = p.parse_args()

    from learning_success import _env_config

    from klsac_core.agent import KLSAC
    from klsac_core.config import config_to_dict
    from klsac_core.policy import export_policy
    from ur5_sim_bridge.envs.config import state_contract

    res = json.loads(args.results.read_text(encoding="utf-8"))
    rows = [r for r in res["rows"] if r["seed"] == args.seed and r["episode"] == args.episode]
    if not rows:
        p.error(f"--results: no row for seed {args.seed} at episode {args.episode}")
    ckpt = args.save_dir / f"seed{args.seed}" / f"episode{args.episode}"
    agent = KLSAC.load(ckpt)
    commit = args.commit or res.get("commit") or git_commit()
    row = rows[0]
    provenance = {
        "summary": (f"{res['env']}, seed {args.seed}, {row['demo_episodes']} demonstrations + {args.episode} "
                    f"KLSAC episodes; deterministic place success {row['place_success']:.2f} on "
                    f"{res['eval_episodes']} held-out layouts"),
        "env": res["env"], "command": res["command"], "commit": commit, "seed": args.seed,
        "training_episodes": args.episode, "demo_episodes": row["demo_episodes"],
        "env_steps": agent.env_steps, "evaluation": row,
        "evaluation_protocol": (f"deterministic tanh(mean) actions on {res['eval_episodes']} layouts reset with "
                                f"seeds {res['eval_seed']}..{res['eval_seed'] + res['eval_episodes'] - 1}"),
        "config": config_to_dict(agent.config), "machine": res["machine"],
        # the world it was trained in, as far as its state and actions depend on it (issue 17):
        # policy_node, the demo and sim2real.py run it with these (klsac_ros.model_env)
        "env_config": state_contract(_env_config(res.get("env_set") or [])),
    }
    print(export_policy(ckpt, args.out, provenance))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
