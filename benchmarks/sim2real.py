"""How does a trained policy degrade when the world is not the simulator's? (issue 17)

For each policy (a KLSAC checkpoint directory, or an SB3 model ``.zip`` of
``learning_success.py --algo sac|td3|ddpg --save-dir``), deterministic place success on
``--episodes`` layouts (reset seeds ``EVAL_SEED + i``: disjoint from every training stream)
under: the nominal simulator, each perturbation of ``randomization.preset("cell")`` alone,
and all of them together (``ur5_sim_bridge.envs.randomization``: the perturbation of an
episode is a function of its reset seed, so every policy meets the same perturbed worlds).
Writes ``OUT.json``, ``OUT.md`` and a bar plot ``OUT.png``.

Run::

    .venv/bin/python benchmarks/sim2real.py --policy NAME=PATH [--policy NAME=PATH ...] [--obstacles]
        [--episodes 100] [--out benchmarks/results/sim2real]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for sub in ("klsac_core", "ur5_sim_bridge", "klsac_ros"):
    sys.path.insert(0, str(ROOT / "src" / sub))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_io import git_commit, machine, write_results  # noqa: E402
from learning_success import EVAL_SEED, _env_config, evaluate_policy  # noqa: E402

from klsac_ros.model_env import model_env_config  # noqa: E402
from ur5_sim_bridge.envs.config import state_contract  # noqa: E402

#: First reset seed of the validation layouts (choosing a checkpoint); the tables' test
#: layouts start at ``EVAL_SEED`` (1,000,000), 100-1,000 of them: the ranges do not meet.
VALIDATION_SEED = 2_000_000


def conditions(leave_one_out: bool = False) -> list[tuple[str, Any]]:
    """``(name, RandomizationConfig)``: nominal, each perturbation alone (the camera pose error
    from ``preset("cell_camera")``, the rest from ``preset("cell")``), all together
    (``cell``), and all together with the camera pose error in place of the cube-position bias
    (``all_camera``: ``cell_camera``). ``leave_one_out``: then ``all_but_<name>``, all of
    ``cell`` but one perturbation (``RandomizationConfig.without``), for each perturbation
    ``cell`` has: which one the others fail without (``--only all,all_but_...``)."""
    from ur5_sim_bridge.envs.randomization import PERTURBATIONS, preset

    cell, camera = preset("cell"), preset("cell_camera")
    alone = [(name, (cell if cell.only(name).enabled else camera).only(name)) for name in PERTURBATIONS]
    out = [("nominal", preset("none")), *alone, ("all", cell), ("all_camera", camera)]
    if leave_one_out:
        out += [(f"all_but_{name}", cell.without(name)) for name in PERTURBATIONS if cell.only(name).enabled]
    return out


class _ExpertPolicy:
    """The scripted expert acting on the true state (``PrivilegedExpert``): how much of each
    perturbation any policy could survive (the ceiling of the table, not a learned policy).

    ``observed=True`` (policy path ``expert_observed``): the same expert acting on what a
    policy observes (the perturbed state; the gripper's grasped/released flags as on a cell):
    how much of each perturbation the sensors' error costs a controller that trusts them.
    Not a bound on a learned policy, which may learn to correct for the error."""

    privileged = True

    def __init__(self, obstacles: bool, observed: bool = False) -> None:
        from ur5_sim_bridge.envs import EnvConfig, ScriptedExpert
        from ur5_sim_bridge.envs.randomization import PrivilegedExpert

        expert = ScriptedExpert(EnvConfig(), obstacles=obstacles)
        self.expert = expert if observed else PrivilegedExpert(expert)

    def reset(self) -> None:
        self.expert.reset()

    def predict(self, obs: np.ndarray, deterministic: bool = True, info: dict[str, Any] | None = None) -> np.ndarray:
        return np.asarray(self.expert.act(obs, info))


class LatencyCompensated:
    """A policy acting on its state shifted forward by ``c`` of its previous increment
    (``--compensate C``): the joints ``theta + c * max_joint_step * a_prev``, the gripper by
    their forward kinematics, a held cube (within ``LOOKAHEAD_HELD_RADIUS``) with it. Under an
    actuation latency of ``k`` of the ``n`` physics substeps the state a command answers lags
    that command by about ``k / n`` of the previous increment; a cell knows its own last
    command, so this is the predictor a policy node could apply (a Smith predictor)."""

    stateful = True  # learning_success.evaluate_policy resets it at every episode

    def __init__(self, policy: Any, c: float, max_joint_step: float) -> None:
        from ur5_sim_bridge.envs.kinematics import gripper_centre
        from ur5_sim_bridge.envs.task import LOOKAHEAD_HELD_RADIUS

        self.policy, self.c, self.step = policy, float(c), float(max_joint_step)
        self._fk, self._held_radius = gripper_centre, LOOKAHEAD_HELD_RADIUS
        self.prev = np.zeros(6)

    def reset(self) -> None:
        self.prev = np.zeros(6)

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        o = np.array(obs, dtype=np.float64)
        q = o[:6] + self.c * self.step * self.prev
        g = self._fk(q)
        if np.linalg.norm(o[6:9] - o[9:12]) < self._held_radius:
            o[9:12] += g - o[6:9]
        o[:6], o[6:9] = q, g
        a = np.clip(np.asarray(self.policy.predict(o.astype(np.float32), deterministic=True), dtype=np.float64), -1, 1)
        self.prev = a
        return a


#: The policy paths that name the scripted expert rather than a file (:class:`_ExpertPolicy`).
EXPERTS = ("expert", "expert_observed")


#: Prefix of a policy path that averages several: ``mean:PATH1+PATH2+...``.
MEAN = "mean:"


class MeanPolicy:
    """The mean of several policies' deterministic actions (checkpoint averaging)."""

    def __init__(self, members: list[Any]) -> None:
        self.members = members

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        return np.mean([np.asarray(m.predict(obs, deterministic=True), dtype=np.float64) for m in self.members],
                       axis=0)


def _script_path() -> str:
    """The script of the recorded command: this one, or a diagnostic that runs this one with
    ``runpy.run_path(..., init_globals={"RECORDED_SCRIPT": ...})``."""
    return str(globals().get("RECORDED_SCRIPT") or "benchmarks/sim2real.py")


def _paths_exist(path: str) -> bool:
    if path.startswith(MEAN):
        parts = path[len(MEAN):].split("+")
        return len(parts) >= 2 and all(Path(x).exists() for x in parts)
    return path in EXPERTS or Path(path).exists()


def load_policy(path: str, obstacles: bool = False) -> Any:
    """``predict(obs, deterministic=True)`` of a KLSAC checkpoint, an exported model directory
    (``models/...``) or an SB3 ``.zip``; the
    path ``expert``: the scripted expert on the true state, ``expert_observed``: on the
    perturbed observation (:class:`_ExpertPolicy`); ``mean:P1+P2+...``: the mean action of
    those policies (:class:`MeanPolicy`)."""
    if path.startswith(MEAN):
        return MeanPolicy([load_policy(x, obstacles) for x in path[len(MEAN):].split("+")])
    if path in EXPERTS:
        return _ExpertPolicy(obstacles, observed=path == "expert_observed")
    p = Path(path)
    if p.suffix == ".zip":
        import stable_baselines3 as sb3
        from stable_baselines3.common.save_util import load_from_zip_file

        data, _, _ = load_from_zip_file(str(p), device="cpu", load_data=True)
        policy_class = getattr((data or {}).get("policy_class"), "__name__", "")
        # SAC's policy is SACPolicy; TD3's and DDPG's (SB3's DDPG is a TD3) are TD3Policy
        cls = sb3.SAC if policy_class.startswith("SAC") else sb3.TD3
        model = cls.load(str(p), device="cpu")

        class SB3:
            def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
                return np.asarray(model.predict(obs, deterministic=deterministic)[0])

        return SB3()
    if (p / "policy.safetensors").is_file() and not (p / "agent.json").exists():
        from klsac_core.policy import ActorPolicy

        return ActorPolicy.from_checkpoint(p)  # an exported model (models/ur5_grasp)
    from klsac_core.agent import KLSAC

    return KLSAC.load(p)


def evaluate(policy: Any, rnd: Any, obstacles: bool, episodes: int, env_cfg: Any = None,
             seed0: int = EVAL_SEED) -> dict[str, float]:
    """``learning_success.evaluate_policy`` in the world perturbed by ``rnd`` (the env built
    with ``env_cfg``, default ``EnvConfig()``) on reset seeds ``seed0 + i``."""
    from ur5_sim_bridge.envs import UR5GraspEnv
    from ur5_sim_bridge.envs.randomization import RandomizedEnv

    env = RandomizedEnv(UR5GraspEnv(env_cfg, obstacles=obstacles), rnd)
    try:
        res = evaluate_policy(env, policy, episodes, seed0)
    finally:
        env.close()
    return {k: res[k] for k in ("place_success", "grasp_rate", "contacts", "obstacle_contacts")}


def compensate_note(res: dict[str, Any]) -> str:
    c = res.get("compensate") or 0.0
    return (f" Every policy acts on its state shifted forward by {c:g} of its previous increment "
            "(`--compensate`, `LatencyCompensated`).") if c else ""


def env_note(res: dict[str, Any]) -> str:
    sets = res.get("env_set") or []
    return f" Environment overrides: {', '.join(f'`{x}`' for x in sets)}." if sets else ""


def loo_note(res: dict[str, Any]) -> str:
    return (" `all_but_<name>`: every perturbation of `all` but that one (leave-one-out)."
            if any(c.startswith("all_but_") for c in res["conditions"]) else "")


def _seed0(res: dict[str, Any]) -> int:
    return int(res.get("seed0", EVAL_SEED))


def _role(res: dict[str, Any]) -> str:
    return "" if _seed0(res) == EVAL_SEED else ": validation layouts, not the test layouts of the tables"


def render(res: dict[str, Any]) -> str:
    names = [p["name"] for p in res["policies"]]
    lines = [f"# Sim-to-real: place success under perturbations ({res['env']})", "",
             f"`{res['command']}` at commit `{res['commit'][:10]}`, {res['episodes']} deterministic episodes per cell "
             f"(reset seeds {_seed0(res)}-{_seed0(res) + res['episodes'] - 1}{_role(res)}, the same perturbed worlds for every "
             "policy). Perturbation ranges: `ur5_sim_bridge.envs.randomization.preset('cell')` "
             f"({json.dumps(res['preset'])}).{env_note(res)}{compensate_note(res)} Cells: place success (contacts). A 100-episode rate has a "
             f"standard error of about 2 points near 95 %.{loo_note(res)}", "",
             "| condition | " + " | ".join(names) + " |", "| --- |" + " --- |" * len(names)]
    for cond in res["conditions"]:
        cells = [f"{100 * p['results'][cond]['place_success']:.0f} % ({100 * p['results'][cond]['contacts']:.0f} %)"
                 for p in res["policies"]]
        lines.append(f"| {cond} | " + " | ".join(cells) + " |")
    lines += ["", "Policies:", ""] + [
        f"- **{p['name']}**: `{p['path']}`" + (f" (its provenance's env: {json.dumps(p['env_config'])})"
                                               if p.get("env_config") else "") for p in res["policies"]]
    return "\n".join(lines) + "\n"


def plot(res: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conds = res["conditions"]
    n = len(res["policies"])
    fig, ax = plt.subplots(figsize=(max(8, 1.1 * len(conds)), 4))
    width = 0.8 / max(n, 1)
    for k, p in enumerate(res["policies"]):
        ax.bar(np.arange(len(conds)) + k * width, [100 * p["results"][c]["place_success"] for c in conds], width,
               label=p["name"])
    ax.set_xticks(np.arange(len(conds)) + 0.4 - width / 2, conds, rotation=30, ha="right")
    ax.set_ylabel("place success [%]")
    ax.set_ylim(0, 105)
    ax.set_title(res["env"])
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", action="append", required=True, metavar="NAME=PATH",
                    help="a KLSAC checkpoint directory, an SB3 .zip, 'expert' (the scripted expert on the "
                         "true state: the ceiling) or 'expert_observed' (the expert on the perturbed observation: "
                         "what trusting the sensors costs) (repeatable)")
    ap.add_argument("--obstacles", action="store_true")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--only", default="", help="comma-separated conditions to run (default: all)")
    ap.add_argument("--leave-one-out", action="store_true",
                    help="also run all_but_<perturbation> (all of preset cell but one) for each perturbation, "
                         "on top of --only; one of them can also be named in --only alone")
    ap.add_argument("--env-set", action="append", default=[], metavar="KEY=VALUE",
                    help="override one EnvConfig value of the evaluation env, e.g. observe_held_object=true "
                         "(repeatable)")
    ap.add_argument("--compensate", type=float, default=0.0, metavar="C",
                    help="act on the state shifted forward by C of the previous increment (LatencyCompensated; "
                         "learned policies only; default 0: off)")
    ap.add_argument("--seed0", type=int, default=EVAL_SEED,
                    help=f"first reset seed (default {EVAL_SEED}, the test layouts of every table); another range, "
                         f"e.g. {VALIDATION_SEED}, to choose a checkpoint without looking at the test layouts")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "sim2real")
    args = ap.parse_args()
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    try:
        env_cfg = _env_config(args.env_set)
    except (TypeError, ValueError) as err:
        ap.error(f"--env-set: {err}")
    import torch

    torch.set_num_threads(1)
    pols = []
    for item in args.policy:
        name, sep, path = item.partition("=")
        if not sep or not _paths_exist(path):
            ap.error(f"--policy: expected NAME=PATH of an existing checkpoint (or NAME=expert, "
                     f"NAME=expert_observed, NAME=mean:PATH1+PATH2+...), got {item!r}")
        pols.append((name, path))
    conds = conditions(leave_one_out=args.leave_one_out or "all_but_" in args.only)
    if args.only:
        keep = set(args.only.split(","))
        unknown = keep - {c for c, _ in conds}
        if unknown:
            ap.error(f"--only: unknown conditions {sorted(unknown)}")
        conds = [c for c in conds if c[0] in keep or (args.leave_one_out and c[0].startswith("all_but_"))]
    from ur5_sim_bridge.envs.randomization import preset

    res: dict[str, Any] = {
        "env": "klsac/UR5GraspObstacles-v0" if args.obstacles else "klsac/UR5Grasp-v0", "episodes": args.episodes,
        "conditions": [c for c, _ in conds], "preset": preset("cell").to_dict(),
        "preset_camera": preset("cell_camera").to_dict(), "policies": [],
        "env_set": args.env_set, "seed0": args.seed0,
        "commit": git_commit(),
        "machine": machine(), "command": " ".join([".venv/bin/python", _script_path(), *sys.argv[1:]]),
    }
    if not -1.0 <= args.compensate <= 1.0:
        ap.error("--compensate must be in [-1, 1]")
    if args.compensate and any(path in EXPERTS for _, path in pols):
        ap.error("--compensate applies to learned policies, not the expert")
    res["compensate"] = args.compensate
    for name, path in pols:
        policy = load_policy(path, args.obstacles)
        if args.compensate:
            from ur5_sim_bridge.envs import EnvConfig

            policy = LatencyCompensated(policy, args.compensate, EnvConfig().max_joint_step)
        entry: dict[str, Any] = {"name": name, "path": path, "results": {}}
        try:  # an exported model runs in the world its provenance records (else: env_cfg)
            pol_cfg = model_env_config(path, env_cfg, given="--env-set")
        except ValueError as err:
            ap.error(str(err))
        if pol_cfg != env_cfg:
            entry["env_config"] = state_contract(pol_cfg)
        for cond, rnd in conds:
            t0 = time.perf_counter()
            entry["results"][cond] = evaluate(policy, rnd, args.obstacles, args.episodes, pol_cfg, args.seed0)
            print(f"{name} {cond}: {entry['results'][cond]} ({time.perf_counter() - t0:.0f} s)", flush=True)
        res["policies"].append(entry)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_results(args.out, res, render(res))
    plot(res, Path(f"{args.out}.png"))
    print(Path(f"{args.out}.md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
