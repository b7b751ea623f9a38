"""Does KLSAC pick the cube up and place it? Training from scratch with a config file, several
seeds, deterministic evaluation on held-out layouts at fixed checkpoints.

Writes ``OUT.json``, ``OUT.md`` and ``OUT.png`` (default ``benchmarks/results/learning_success``;
``--json-only``: the JSON alone) and, while running, one resumable JSON line per finished (seed, checkpoint) to ``OUT.partial.jsonl``.
Run again with the same arguments, it keeps the seeds that are done; an interrupted KLSAC seed whose
checkpoints ``--save-dir`` kept continues from its last one exactly as if never stopped (the agent
checkpoint plus the env's generators in ``episodeN.run.json``); any other interrupted seed restarts.

Run::

    .venv/bin/python benchmarks/learning_success.py [--config config/klsac.yaml] [--seeds 0,1,2,3,4]
        [--episodes 1800] [--eval-every 250] [--eval-episodes 100] [--obstacles]
        [--set actor.bc_weight=0 ...] [--workers 2] [--out benchmarks/results/learning_success]

Each seed trains ``klsac_core.training.train`` (agent seed = first reset seed = the seed) on
the default env; with ``agent.demo_episodes > 0`` the UR5 scripted expert demonstrates first
(``training.demonstrate``, DART noise ``agent.demo_noise``), and those episodes count in the
reported budget (``total episodes`` = demonstrations + training episodes). At episode 0 (after
the demonstrations and behaviour-cloning pre-training) and every ``--eval-every`` training
episodes the current actor is evaluated **deterministically** (``tanh(mean)``) on
``--eval-episodes`` layouts reset with seeds ``EVAL_SEED + i``: the training stream starts at
the seed (0..4) and continues the env's own generator, so no evaluation layout is a training
seed. Reported per checkpoint: place success (cube on the target at the end), grasp rate
(the gripper held the cube at some step), contacts (episode ended by a table/obstacle
contact), final gripper-cube and cube-target distances, env steps, wall-clock; and every
training episode since the previous checkpoint (``train_curve``: return, final gripper-cube
distance, placed), the curves of the paper's Tables 3-4 and Figs. 2-5. ``--algo sac|td3|ddpg``
runs SB3's algorithm with the same aids (``benchmarks/sb3_aids.py``) under the same protocol.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for sub in ("klsac_core", "ur5_sim_bridge"):
    sys.path.insert(0, str(ROOT / "src" / sub))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_io import atomic_write, git_commit, machine, write_results  # noqa: E402
from learning_recipe import _config  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
#: Evaluation layouts are reset with EVAL_SEED + i; training streams start at seeds 0..4.
EVAL_SEED = 1_000_000


def discounted_returns_to_go(rewards: list[float], gamma: float) -> list[float]:
    """``G_t = sum_k gamma^k r_{t+k}`` for every step ``t`` of one episode (no bootstrap past
    its end): the quantity a critic with discount ``gamma`` estimates at the visited states."""
    out = [0.0] * len(rewards)
    g = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        g = rewards[t] + gamma * g
        out[t] = g
    return out


def evaluate_policy(env: Any, agent: Any, episodes: int, seed0: int = EVAL_SEED,
                    gamma: float | None = None, more_gammas: tuple[float, ...] = ()) -> dict[str, float]:
    """Deterministic rollouts of ``agent``'s actor on layouts ``seed0 + i``.

    Besides the task metrics it reports the objective the learner maximises: ``return`` (the
    mean undiscounted episode return in the env's reward units) and, with ``gamma``,
    ``value_gamma``: the discounted return-to-go :func:`discounted_returns_to_go` averaged
    over every visited step of every episode (what ``Q(s, pi(s))`` estimates on the policy's
    own states, before ``critic.reward_scale``). A learner that raises ``value_gamma`` while
    place success falls optimises its objective correctly: the objective is what is wrong.

    An agent with ``privileged = True`` (``benchmarks/sim2real.py``'s expert) is reset at every
    episode and acts on ``predict(obs, True, info)`` (the env's info: the true state); one
    with ``stateful = True`` is reset at every episode too.
    ``more_gammas``: also ``value_<g>`` for each, from the same episodes' rewards."""
    placed = grasped = contacts = obstacle_contacts = 0
    d_bg, d_by, returns, values = [], [], [], []
    more: dict[float, list[float]] = {g: [] for g in more_gammas}
    privileged = getattr(agent, "privileged", False)
    stateful = privileged or getattr(agent, "stateful", False)  # reset at every episode
    for i in range(episodes):
        obs, info = env.reset(seed=seed0 + i)
        if stateful:
            agent.reset()
        done = held = False
        rewards: list[float] = []
        while not done:
            act = agent.predict(obs, True, info) if privileged else agent.predict(obs, deterministic=True)
            obs, r, te, tr, info = env.step(act)
            rewards.append(float(r))
            held = held or bool(info["grasped"])
            done = te or tr
        placed += bool(info["success"])
        grasped += held
        contacts += bool(info["collision"])
        obstacle_contacts += bool(info.get("obstacle_collision", False))
        d_bg.append(info["dist_object_gripper"])
        d_by.append(info["dist_object_target"])
        returns.append(sum(rewards))
        if gamma is not None:
            values += discounted_returns_to_go(rewards, gamma)
        for g, acc in more.items():
            acc += discounted_returns_to_go(rewards, g)
    out = {"place_success": placed / episodes, "grasp_rate": grasped / episodes,
           "contacts": contacts / episodes, "obstacle_contacts": obstacle_contacts / episodes,
           "final_d_gripper_cube": float(np.mean(d_bg)),
           "final_d_cube_target": float(np.mean(d_by)), "return": float(np.mean(returns))}
    if gamma is not None:
        out["value_gamma"] = float(np.mean(values))
    out |= {f"value_{g:g}": float(np.mean(acc)) for g, acc in more.items()}
    return out


def _env_config(env_sets: list[str]) -> Any:
    """``EnvConfig`` with ``KEY=VALUE`` overrides (values parsed as YAML), e.g. reward_mode=progress."""
    import dataclasses

    import yaml

    from ur5_sim_bridge.envs import EnvConfig

    over = {}
    for item in env_sets:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--env-set: expected KEY=VALUE, got {item!r}")
        over[key] = yaml.safe_load(value)
    return dataclasses.replace(EnvConfig(), **over)


def randomization(spec: str) -> Any:
    """``--randomize``: a preset name of ``ur5_sim_bridge.envs.randomization`` (none, cell) or a
    YAML file (relative to the repo) with a ``randomization:`` mapping."""
    from ur5_sim_bridge.envs.randomization import load_randomization

    return load_randomization(spec, ROOT)


def _training_env(env_cfg: Any, obstacles: bool, randomize: str, seed: int) -> Any:
    """The training (and demonstration) env, domain-randomised with ``--randomize``."""
    from ur5_sim_bridge.envs import UR5GraspEnv
    from ur5_sim_bridge.envs.randomization import RandomizedEnv

    env = UR5GraspEnv(env_cfg, obstacles=obstacles)
    rnd = randomization(randomize)
    return RandomizedEnv(env, rnd, seed=seed + 7_000_000) if rnd.enabled else env


def _demonstrator(env_cfg: Any, obstacles: bool, randomize: str) -> Any:
    """The scripted expert; under ``--randomize`` it acts on the true state while the
    demonstrations record the perturbed observations (``PrivilegedExpert``)."""
    from ur5_sim_bridge.envs import ScriptedExpert
    from ur5_sim_bridge.envs.randomization import PrivilegedExpert

    expert = ScriptedExpert(env_cfg, obstacles=obstacles)
    return PrivilegedExpert(expert) if randomization(randomize).enabled else expert


def _env_rng_state(env: Any) -> dict[str, Any]:
    """The training env's random state between two episodes: the layout generator
    (``np_random`` of the base env) and, under ``--randomize``, the perturbation generator."""
    from ur5_sim_bridge.envs.randomization import RandomizedEnv

    state: dict[str, Any] = {"layout": env.unwrapped.np_random.bit_generator.state}
    if isinstance(env, RandomizedEnv):
        state["randomization"] = env.perturbation_rng.bit_generator.state
    return state


def _set_env_rng_state(env: Any, state: dict[str, Any]) -> None:
    from ur5_sim_bridge.envs.randomization import RandomizedEnv

    env.unwrapped.np_random.bit_generator.state = state["layout"]
    if isinstance(env, RandomizedEnv):
        env.perturbation_rng.bit_generator.state = state["randomization"]


def _run_state_path(save_dir: str | Path, seed: int, episode: int) -> Path:
    """What a KLSAC checkpoint of ``--save-dir`` does not hold and a resumed seed needs."""
    return Path(save_dir) / f"seed{seed}" / f"episode{episode}.run.json"


def _comparable(config: dict[str, Any]) -> dict[str, Any]:
    """A config as flat ``section.key`` items, without the fields that do not change a
    result (``critic.workers``: the solve's threads, bit-identical)."""
    flat = {f"{sec}.{k}": v for sec, body in config.items() if isinstance(body, dict) for k, v in body.items()}
    flat.pop("critic.workers", None)
    return flat


def resumable(save_dir: str | None, seed: int, rows: list[dict[str, Any]], randomize: str) -> bool:
    """Can an interrupted seed continue from its last checkpoint rather than restart? It can
    when ``--save-dir`` holds the agent checkpoint of its last written row and either that
    checkpoint's run state (the env's generators, written since 2026-12-24) or, for older
    checkpoints of nominal training, nothing more: the nominal env draws from its generator
    only at reset, so replaying the resets restores it (:func:`run_seed`)."""
    if not save_dir or not rows:
        return False
    last = max(r["episode"] for r in rows)
    ckpt = Path(save_dir) / f"seed{seed}" / f"episode{last}"
    return (ckpt / "manifest.json").is_file() and (
        _run_state_path(save_dir, seed, last).is_file() or not randomization(randomize).enabled)


def run_seed(config: str, sets: list[str], seed: int, episodes: int, eval_every: int, eval_episodes: int,
             obstacles: bool, partial: str, save_dir: str | None = None, threads: int = 1,
             env_sets: list[str] | None = None, randomize: str = "", critic: str = "kernel",
             resume: list[dict[str, Any]] | None = None) -> list[dict[str, Any]]:
    """One KLSAC seed; ``critic="mlp"``: the diagnostic arm of ``benchmarks/neural_critic.py``
    (KLSAC's loop with a neural critic in place of the kernel solve).

    ``resume``: the rows this seed already wrote (:func:`resumable`); training continues from
    the checkpoint of the last one, with the env's generators restored, so the rows that
    follow are the ones the uninterrupted run writes (tested). The checkpoint must hold the
    same config (``critic.workers`` aside: it does not change a result)."""
    import torch

    from klsac_core.agent import KLSAC
    from klsac_core.config import config_to_dict
    from klsac_core.training import train
    from ur5_sim_bridge.envs import UR5GraspEnv

    torch.set_num_threads(threads)
    cfg = _config(config, sets)
    env_cfg = _env_config(env_sets or [])
    env = _training_env(env_cfg, obstacles, randomize, seed)
    eval_env = UR5GraspEnv(env_cfg, obstacles=obstacles)  # success does not depend on the reward mode
    if critic == "mlp":
        from neural_critic import NeuralCriticKLSAC

        agent = NeuralCriticKLSAC(env.observation_space, env.action_space, cfg, seed=seed)
    else:
        agent = KLSAC(env.observation_space, env.action_space, cfg, seed=seed)
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    train_stats: list[Any] = []
    demonstrator = _demonstrator(env_cfg, obstacles, randomize)
    prev = [0]  # training episodes at the previous checkpoint

    def checkpoint(done: int) -> None:
        wall = time.perf_counter() - t0
        row = {"seed": seed, "episode": done, "demo_episodes": agent.demo_episodes,
               "total_episodes": agent.demo_episodes + done, "env_steps": agent.env_steps,
               "train_wall_s": wall, **evaluate_policy(eval_env, agent, eval_episodes, gamma=cfg.critic.gamma),
               "gamma": cfg.critic.gamma,
               "atoms": len(agent.dictionary), "alpha": agent.alpha}
        recent = train_stats[-eval_every:]
        row["train_place_recent"] = float(np.mean([bool(s.success) for s in recent])) if recent else float("nan")
        row["train_curve"] = [_curve_entry(s.episode_return, s.final_distances.get("dist_object_gripper", np.nan),
                                           bool(s.success)) for s in train_stats[len(train_stats) - (done - prev[0]):]]
        prev[0] = done
        rows.append(row)
        if save_dir:
            agent.save(Path(save_dir) / f"seed{seed}" / f"episode{done}")
            atomic_write(_run_state_path(save_dir, seed, done), json.dumps(_env_rng_state(env)))
        with open(partial, "a", encoding="utf-8") as f:
            f.write(json.dumps(row) + "\n")
        print(json.dumps(row), flush=True)

    if resume:
        rows += sorted(resume, key=lambda r: r["episode"])
        done = rows[-1]["episode"]
        assert save_dir is not None
        agent = KLSAC.load(Path(save_dir) / f"seed{seed}" / f"episode{done}")
        want, have = (_comparable(config_to_dict(c)) for c in (cfg, agent.config))
        if want != have:
            diff = sorted(k for k in set(want) | set(have) if want.get(k) != have.get(k))
            raise ValueError(f"seed {seed}: the checkpoint at episode {done} was trained with another config "
                             f"({', '.join(diff)}); remove its rows from {partial} to restart the seed")
        state_file = _run_state_path(save_dir, seed, done)
        if state_file.is_file():
            _set_env_rng_state(env, json.loads(state_file.read_text(encoding="utf-8")))
        else:  # an older checkpoint of nominal training: replay the resets (resumable())
            env.reset(seed=seed)
            for _ in range(agent.demo_episodes + done - 1):
                env.reset()
        prev[0] = done
        t0 -= rows[-1]["train_wall_s"]
        print(f"seed {seed}: resumed at episode {done}", flush=True)
    else:
        # demonstrations + pre-training (train with 0 episodes), then the checkpoint at episode 0
        train(env, agent, 0, seed=seed, demonstrator=demonstrator)
        t_pre = time.perf_counter()
        checkpoint(0)
        t0 += time.perf_counter() - t_pre  # evaluation time is not training time
        done = 0
    while done < episodes:
        n = min(eval_every, episodes - done)
        train_stats += train(env, agent, n, seed=seed if done == 0 and agent.demo_episodes == 0 else None,
                             demonstrator=demonstrator)  # the teacher of agent.expert_relabel
        done += n
        t_eval = time.perf_counter()
        checkpoint(done)
        t0 += time.perf_counter() - t_eval
    env.close()
    eval_env.close()
    return rows


def _curve_entry(episode_return: float, dist_object_gripper: float, success: bool) -> list[float]:
    """One training episode of ``row["train_curve"]``: ``[return, final gripper-cube distance
    [m], placed (0/1)]`` (the paper's Tables 3-4 and Figs. 2-5 use the first two)."""
    return [float(episode_return), float(dist_object_gripper), float(success)]


class _SB3Predictor:
    """``predict(obs, deterministic)`` -> action, for an SB3 model."""

    def __init__(self, model: Any) -> None:
        self.model = model

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        return np.asarray(self.model.predict(obs, deterministic=deterministic)[0])


def run_seed_sb3(algo: str, config: str, sets: list[str], seed: int, episodes: int, eval_every: int,
                 eval_episodes: int, obstacles: bool, partial: str, save_dir: str | None = None, threads: int = 1,
                 env_sets: list[str] | None = None, randomize: str = "") -> list[dict[str, Any]]:
    """SB3 ``algo`` (sac, td3, ddpg) with the config's training aids (``benchmarks/sb3_aids.py``),
    same protocol."""
    import torch
    from sb3_aids import DemoSink, make_aided
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    from klsac_core.training import demonstrate
    from ur5_sim_bridge.envs import UR5GraspEnv

    torch.set_num_threads(threads)
    cfg = _config(config, sets)
    env_cfg = _env_config(env_sets or [])  # the same world as KLSAC's (e.g. the state contract)
    demo_env = _training_env(env_cfg, obstacles, randomize, seed)
    eval_env = UR5GraspEnv(env_cfg, obstacles=obstacles)
    venv = DummyVecEnv([lambda: _training_env(env_cfg, obstacles, randomize, seed + 1)])
    model = make_aided(algo, venv, seed + 500_000)  # its own training stream, disjoint from the evaluation
    sink = DemoSink(model, seed)
    t0 = time.perf_counter()
    n_demo = cfg.agent.demo_episodes
    demonstrate(demo_env, sink, _demonstrator(env_cfg, obstacles, randomize), n_demo,  # type: ignore[arg-type]
                cfg.agent.demo_noise, seed=seed)
    if n_demo:
        model.set_aids(np.stack(sink.obs), np.stack(sink.labels), q_weight=cfg.actor.q_weight,
                       q_normalize=cfg.actor.q_normalize, bc_weight=cfg.actor.bc_weight, seed=seed)
        model.pretrain(cfg.actor.bc_pretrain_steps, cfg.actor.bc_pretrain_lr, cfg.actor.batch_size)
    else:
        model.set_aids(np.zeros((1, demo_env.observation_space.shape[0])), np.zeros((1, 6)), q_weight=1.0,
                       q_normalize=False, bc_weight=0.0, seed=seed)
    pred = _SB3Predictor(model)
    rows: list[dict[str, Any]] = []
    state: dict[str, Any] = {"t0": t0, "done": 0, "placed": [], "curve": [], "ret": 0.0}

    def checkpoint() -> None:
        t_eval = time.perf_counter()
        done = int(state["done"])
        recent = state["placed"][-eval_every:]
        row = {"seed": seed, "algo": algo, "episode": done, "demo_episodes": n_demo,
               "total_episodes": n_demo + done, "env_steps": sink.env_steps + int(model.num_timesteps),
               "train_wall_s": t_eval - state["t0"], **evaluate_policy(eval_env, pred, eval_episodes),
               "train_place_recent": float(np.mean(recent)) if recent else float("nan"),
               "train_curve": state["curve"]}
        state["curve"] = []
        rows.append(row)
        if save_dir:
            model.save(Path(save_dir) / f"seed{seed}" / f"episode{done}.zip")
        with open(partial, "a", encoding="utf-8") as f:
            f.write(json.dumps(row) + "\n")
        print(json.dumps(row), flush=True)
        state["t0"] += time.perf_counter() - t_eval

    class Episodes(BaseCallback):
        def _on_step(self) -> bool:
            for done, info, reward in zip(self.locals["dones"], self.locals["infos"], self.locals["rewards"]):
                state["ret"] += float(reward)
                if done:
                    state["done"] += 1
                    state["placed"].append(bool(info.get("success")))
                    state["curve"].append(_curve_entry(state["ret"], info.get("dist_object_gripper", np.nan),
                                                       bool(info.get("success"))))
                    state["ret"] = 0.0
                    if state["done"] % eval_every == 0 or state["done"] == episodes:
                        checkpoint()
            return int(state["done"]) < episodes

    checkpoint()
    if episodes:
        model.learn(total_timesteps=episodes * env_cfg.max_episode_steps + 1, callback=Episodes())
    for e in (demo_env, eval_env):
        e.close()
    venv.close()
    return rows


_ALGO_TITLE = {"sac": "SB3 SAC + the training aids of", "td3": "SB3 TD3 + the training aids of",
               "ddpg": "SB3 DDPG + the training aids of",
               "klsac_mlp": "KLSAC with a neural critic in place of the kernel solve (benchmarks/neural_critic.py) on"}


def _mean_std(values: list[float]) -> str:
    return f"{np.mean(values):.2f} ± {np.std(values):.2f}"


def render(res: dict[str, Any]) -> str:
    m = res["machine"]
    rows = res["rows"]
    lines = [
        f"# Place success of {_ALGO_TITLE.get(res.get('algo', 'klsac'), 'KLSAC on')} "
        f"{res['env']} with `{res['config']}`"
        + (f" and {', '.join(f'`{x}`' for x in res['set'])}" if res["set"] else ""),
        "",
        f"Command: `{res['command']}`  ",
        f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, torch {m['torch']}, "
        f"numpy {m['numpy']}; {m['date']}.",
        "",
        f"Deterministic evaluation (`tanh(mean)`) on {res['eval_episodes']} layouts reset with seeds "
        f"{EVAL_SEED}..{EVAL_SEED + res['eval_episodes'] - 1} (disjoint from the training streams, which start "
        "at the seeds below). Episode = training episodes after the demonstrations; total = demonstrations + "
        "training episodes (the budget). Place: cube on the target at the end; grasp: the gripper held the cube; "
        f"contacts: episodes ended by a table/obstacle contact. Wall: training time of one process "
        f"({res.get('threads', 1)} torch thread(s), the solve on critic.workers threads; several seeds may have "
        "run at once), evaluation excluded.",
        "",
        "| episode | total episodes | env steps | place success (mean ± std over seeds) | worst seed | grasp | "
        "contacts (all) | obstacle contacts | final d(gripper, cube) m | final d(cube, target) m | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for ep in sorted({r["episode"] for r in rows}):
        sel = [r for r in rows if r["episode"] == ep]
        lines.append(
            f"| {ep} | {int(np.mean([r['total_episodes'] for r in sel]))} | {int(np.mean([r['env_steps'] for r in sel]))} "
            f"| {_mean_std([r['place_success'] for r in sel])} | {min(r['place_success'] for r in sel):.2f} "
            f"| {_mean_std([r['grasp_rate'] for r in sel])} | {_mean_std([r['contacts'] for r in sel])} "
            f"| {_mean_std([r['obstacle_contacts'] for r in sel]) if all('obstacle_contacts' in r for r in sel) else 'n/a'} "
            f"| {np.mean([r['final_d_gripper_cube'] for r in sel]):.3f} "
            f"| {np.mean([r['final_d_cube_target'] for r in sel]):.3f} "
            f"| {np.mean([r['train_wall_s'] for r in sel]):.0f} |")
    lines += ["", "Per seed (place success at each checkpoint):", ""]
    for seed in sorted({r["seed"] for r in rows}):
        sel = sorted((r for r in rows if r["seed"] == seed), key=lambda r: r["episode"])
        lines.append(f"- seed {seed}: " + ", ".join(f"{r['episode']}: {r['place_success']:.2f}" for r in sel))
    return "\n".join(lines) + "\n"


def plot(res: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for seed in sorted({r["seed"] for r in res["rows"]}):
        sel = sorted((r for r in res["rows"] if r["seed"] == seed), key=lambda r: r["episode"])
        x = [r["total_episodes"] for r in sel]
        ax[0].plot(x, [r["place_success"] for r in sel], marker="o", label=f"seed {seed}")
        ax[1].plot(x, [r["contacts"] for r in sel], marker="o", label=f"seed {seed}")
    ax[0].axhline(0.95 if "Obstacles" not in res["env"] else 0.90, color="k", ls="--", lw=0.8)
    ax[0].set(xlabel="episodes (demonstrations + training)", ylabel="place success (deterministic)",
              ylim=(-0.02, 1.02), title=res["env"])
    ax[1].set(xlabel="episodes (demonstrations + training)", ylabel="contact share", ylim=(-0.02, 1.02))
    ax[0].legend(fontsize=7)
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)


def _reevaluate(args: argparse.Namespace) -> int:
    """``--reevaluate``: the evaluation of every saved checkpoint again, rows updated in place."""
    import torch

    from klsac_core.agent import KLSAC
    from ur5_sim_bridge.envs import UR5GraspEnv

    if not args.save_dir:
        raise SystemExit("--reevaluate needs --save-dir")
    torch.set_num_threads(1)
    res = json.loads(Path(f"{args.out}.json").read_text(encoding="utf-8"))
    env = UR5GraspEnv(obstacles="Obstacles" in res["env"])
    gamma = _config(res["config"], res["set"]).critic.gamma
    for row in res["rows"]:
        agent = KLSAC.load(Path(args.save_dir) / f"seed{row['seed']}" / f"episode{row['episode']}")
        new = {**evaluate_policy(env, agent, res["eval_episodes"], res["eval_seed"], gamma=gamma), "gamma": gamma}
        changed = {k for k in new if k in row and abs(new[k] - row[k]) > 1e-12}
        if changed:
            raise SystemExit(f"seed {row['seed']} episode {row['episode']}: re-evaluation differs in {sorted(changed)}")
        row.update(new)
    env.close()
    res["reevaluated"] = " ".join([".venv/bin/python benchmarks/learning_success.py", *sys.argv[1:]])
    write_results(args.out, res, render(res))
    print(Path(f"{args.out}.md"))
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="config/klsac.yaml", help="YAML with a 'klsac' key, relative to the repo")
    p.add_argument("--seeds", default="0,1,2,3,4")
    p.add_argument("--episodes", type=int, default=1800, help="training episodes after the demonstrations")
    p.add_argument("--eval-every", type=int, default=250)
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--workers", type=int, default=2, help="training processes at once (one seed each)")
    p.add_argument("--threads", type=int, default=1, help="torch threads per training process (the actor's "
                   "gradient steps; critic.workers sets the solve's threads)")
    p.add_argument("--algo", choices=("klsac", "klsac_mlp", "sac", "td3", "ddpg"), default="klsac",
                   help="sac, td3, ddpg: SB3's algorithm with the config's training aids (benchmarks/sb3_aids.py); "
                        "klsac_mlp: KLSAC's loop with a neural critic (benchmarks/neural_critic.py, a diagnostic)")
    p.add_argument("--obstacles", action="store_true", help="klsac/UR5GraspObstacles-v0 (21-D, Eq. (27))")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one config value, e.g. actor.bc_weight=0 (repeatable)")
    p.add_argument("--env-set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one EnvConfig value of the training and evaluation envs (KLSAC and SB3), e.g. "
                        "reward_mode=progress (repeatable)")
    p.add_argument("--out", type=Path, default=RESULTS / "learning_success")
    p.add_argument("--save-dir", default=None, help="write the agent checkpoint at every evaluation to "
                   "SAVE_DIR/seedS/episodeN (e.g. under runs/)")
    p.add_argument("--randomize", default="", metavar="PRESET|FILE",
                   help="domain randomisation of the training and demonstration envs (evaluation stays nominal): "
                        "'cell' (ur5_sim_bridge.envs.randomization.preset) or a YAML file with a randomization: "
                        "mapping; benchmarks/sim2real.py evaluates under the perturbations")
    p.add_argument("--json-only", action="store_true",
                   help="write OUT.json only (one cell of a grid; benchmarks/comparison_learning.py reports the grid)")
    p.add_argument("--reevaluate", action="store_true",
                   help="no training: evaluate again every checkpoint of --save-dir listed in OUT.json (the "
                        "evaluation is deterministic; adds metrics the run did not record) and rewrite the files")
    args = p.parse_args()
    if args.reevaluate:
        return _reevaluate(args)
    if args.algo == "klsac_mlp" and args.save_dir:
        p.error("--save-dir: the klsac_mlp arm writes no checkpoints")
    if args.episodes < 0 or args.eval_every < 1 or args.eval_episodes < 1:
        p.error("--episodes must be >= 0, --eval-every and --eval-episodes >= 1")
    if not (ROOT / args.config).is_file():
        p.error(f"--config: no such file {ROOT / args.config}")
    try:
        _config(args.config, args.set)
        randomization(args.randomize)
    except (ValueError, OSError) as err:
        p.error(str(err))
    seeds = [int(s) for s in args.seeds.split(",")]
    if min(args.workers, len(seeds)) > 1 and not any(s.startswith("critic.workers=") for s in args.set):
        args.set.append("critic.workers=1")  # one core per training process (same result, critic.workers)
        print("note: several trainings at once, so --set critic.workers=1", flush=True)

    commit = git_commit()
    partial = Path(f"{args.out}.partial.jsonl")
    partial.parent.mkdir(parents=True, exist_ok=True)
    done: dict[int, list[dict[str, Any]]] = {}
    if partial.exists():  # resume: seeds whose last checkpoint is written are kept
        for line in partial.read_text(encoding="utf-8").splitlines():
            r = json.loads(line)
            done.setdefault(r["seed"], []).append(r)
    complete = {s for s, rs in done.items() if max(r["episode"] for r in rs) >= args.episodes}
    todo = [s for s in seeds if s not in complete]
    # an interrupted KLSAC seed continues from its last checkpoint when --save-dir kept it
    # (resumable()); any other restarts from scratch: drop its rows
    resume = {s: done[s] for s in todo if args.algo == "klsac" and s in done
              and resumable(args.save_dir, s, done[s], args.randomize)}
    if todo:
        keep = [r for s in complete for r in done[s]] + [r for s in todo if s in resume for r in resume[s]]
        atomic_write(partial, "".join(json.dumps(r) + "\n" for r in keep))
    n = len(todo)
    with ProcessPoolExecutor(max_workers=max(1, min(args.workers, n or 1))) as pool:
        fn = (run_seed if args.algo == "klsac" else functools.partial(run_seed, critic="mlp")
              if args.algo == "klsac_mlp" else functools.partial(run_seed_sb3, args.algo))
        new = list(pool.map(fn, [args.config] * n, [args.set] * n, todo, [args.episodes] * n,
                            [args.eval_every] * n, [args.eval_episodes] * n, [args.obstacles] * n,
                            [str(partial)] * n, [args.save_dir] * n, [args.threads] * n,
                            [args.env_set] * n, [args.randomize] * n,
                            *([["kernel"] * n, [resume.get(s) for s in todo]] if args.algo == "klsac" else [])))
    rows = [r for s in seeds if s in complete for r in done[s]] + [r for rs in new for r in rs]
    env_id = "klsac/UR5GraspObstacles-v0" if args.obstacles else "klsac/UR5Grasp-v0"
    res = {"config": args.config, "set": args.set, "env": env_id, "algo": args.algo, "commit": commit,
           "randomize": args.randomize,
           "threads": args.threads, "workers": args.workers, "env_set": args.env_set,
           "eval_episodes": args.eval_episodes,
           "eval_seed": EVAL_SEED, "rows": rows, "machine": machine(),
           "command": " ".join([".venv/bin/python benchmarks/learning_success.py", *sys.argv[1:]])}
    atomic_write(Path(f"{args.out}.json"), json.dumps(res, indent=1, allow_nan=True))
    if args.json_only:
        print(Path(f"{args.out}.json"))
        return 0
    atomic_write(Path(f"{args.out}.md"), render(res))
    plot(res, Path(f"{args.out}.png"))
    print(Path(f"{args.out}.md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
