"""The diagnostic benchmark scripts run end to end on small budgets and write both files."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _rejected(script: str, argv: list[str], work: str, monkeypatch: pytest.MonkeyPatch,
              capsys: pytest.CaptureFixture[str]) -> tuple[int | str | None, str]:
    """Exit code and stderr of ``benchmarks/SCRIPT.py ARGV`` for arguments it must reject:
    its ``main()`` run in this process (the script's ``__main__`` is ``raise
    SystemExit(main())``), so that each bad-argument case costs no interpreter start and
    torch import of its own; the good runs stay real subprocesses. ``work`` names the
    module attribute where the real work starts: replaced by a failure, so arguments that
    are wrongly accepted fail the test at once instead of starting a full-size run."""
    if str(ROOT / "benchmarks") not in sys.path:
        sys.path.insert(0, str(ROOT / "benchmarks"))
    module = importlib.import_module(script)

    def accepted(*_args: object, **_kwargs: object) -> None:
        raise AssertionError(f"{script}.py accepted {argv}")

    monkeypatch.setattr(module, work, accepted)
    monkeypatch.setattr(sys, "argv", [str(ROOT / "benchmarks" / f"{script}.py"), *argv])
    capsys.readouterr()
    try:
        code: int | str | None = module.main()
    except SystemExit as err:
        code = err.code
    return code, capsys.readouterr().err


def test_critic_gradient_script_small_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cg"
    # three of the variants (the paper's config, the comparison's defaults, the recipe): each
    # of the others differs from one of these by a config value only
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "critic_gradient.py"), "--episodes", "12",
                           "--train-episodes", "9", "--variants", "0,2,4", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads(Path(f"{out}.json").read_text())
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import critic_gradient

    assert [r["label"] for r in res["rows"]] == [critic_gradient.VARIANTS[i][0] for i in (0, 2, 4)]
    for row in res["rows"]:
        assert -1.0 <= row["cos_mean"] <= 1.0 and 0.0 <= row["frac_positive"] <= 1.0
        assert row["heldout_states"] > 0 and row["atoms"] > 0
    assert res["data"]["episodes"] == 12 and list(tmp_path.glob("*.tmp")) == []
    assert "| config/klsac_paper.yaml |" in Path(f"{out}.md").read_text()
    code, err = _rejected("critic_gradient", ["--episodes", "5", "--train-episodes", "5", "--out", str(out)],
                          "collect", monkeypatch, capsys)
    assert code not in (0, None) and "--train-episodes" in err
    code, err = _rejected("critic_gradient", ["--variants", "0,99", "--out", str(out)], "collect", monkeypatch, capsys)
    assert code not in (0, None) and "--variants" in err


def test_learning_recipe_script_small_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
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
        code, err = _rejected("learning_recipe", [*bad, "--out", str(out)], "ProcessPoolExecutor", monkeypatch,
                              capsys)
        assert code not in (0, None) and field in err, (bad, code, err)


def test_learning_success_and_critic_ranking_small_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """learning_success: demonstrations + pre-training + 2 KLSAC episodes, evaluated on 2
    held-out layouts at episodes 0 and 2, resumable rows, both files and a plot; then
    critic_ranking on the saved checkpoint (replays reproduce the recorded states)."""
    out, save = tmp_path / "ls", tmp_path / "ck"
    script = str(ROOT / "benchmarks" / "learning_success.py")
    sets = ["--set", "agent.demo_episodes=4", "--set", "agent.warmup_steps=40", "--set", "actor.bc_pretrain_steps=20",
            "--set", "kernel.max_size=60"]
    proc = subprocess.run([sys.executable, script, "--seeds", "0", "--episodes", "2", "--eval-every", "2",
                           "--eval-episodes", "2", "--workers", "1", *sets, "--save-dir", str(save), "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads(Path(f"{out}.json").read_text())
    assert [r["episode"] for r in res["rows"]] == [0, 2]
    assert all(r["demo_episodes"] == 4 and r["total_episodes"] == 4 + r["episode"] for r in res["rows"])
    assert all(0.0 <= r["place_success"] <= r["grasp_rate"] + 1e-9 <= 1.0 + 1e-9 for r in res["rows"])
    assert [len(r["train_curve"]) for r in res["rows"]] == [0, 2]  # the training episodes since the last one
    assert all(c[1] >= 0.0 and c[2] in (0.0, 1.0) for c in res["rows"][1]["train_curve"])
    assert Path(f"{out}.png").stat().st_size > 0 and "| 2 | 6 |" in Path(f"{out}.md").read_text()
    assert len(Path(f"{out}.partial.jsonl").read_text().splitlines()) == 2
    rank = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "critic_ranking.py"), "--checkpoint",
                           str(save / "seed0" / "episode2"), "--layouts", "1", "--variant", "", "--out",
                           str(tmp_path / "rank")], capture_output=True, text=True, timeout=300)
    assert rank.returncode == 0, rank.stderr[-2000:]
    r = json.loads(Path(f"{tmp_path / 'rank'}.json").read_text())["runs"][0]
    assert r["replay_max_state_deviation"] <= 1e-6 and r["candidates"] == 9 and r["states"] >= 1
    assert -1.0 <= r["critic"]["spearman"] <= 1.0 and "refit (same config)" in r["variants"]
    # critic_features on the same checkpoint, in this process; the second run reads the cached
    # candidate sets and gives the same numbers (same seed, same result)
    if str(ROOT / "benchmarks") not in sys.path:
        sys.path.insert(0, str(ROOT / "benchmarks"))
    feats = importlib.import_module("critic_features")
    argv = ["--checkpoint", str(save / "seed0" / "episode2"), "--layouts", "1", "--cache", str(tmp_path / "cache"),
            "--features", "gauss:1", "--features", "sxpoly:1:2:10", "--features", "after:1", "--features", "lookahead:1",
            "--features", "lookahead_critic"]
    runs = []
    for k in range(2):
        monkeypatch.setattr(sys, "argv", ["critic_features.py", *argv, "--out", str(tmp_path / f"feat{k}")])
        assert feats.main() == 0
        runs.append(json.loads(Path(f"{tmp_path / f'feat{k}'}.json").read_text())["runs"][0])
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1
    assert runs[0]["candidates"] == 9 and runs[0]["states"] >= 1 and set(runs[0]["features"]) == {
        "gauss:1", "sxpoly:1:2:10", "after:1", "lookahead:1", "lookahead_critic"}
    assert runs[0]["features"]["sxpoly:1:2:10"]["features"] == runs[0]["features"]["sxpoly:1:2:10"]["atoms"] * 13
    assert runs[0]["random"] == runs[1]["random"] and runs[0]["predicted_reward"] == runs[1]["predicted_reward"]
    for name, v in runs[0]["features"].items():
        assert -1.0 <= v["spearman"] <= 1.0
        assert {k: x for k, x in v.items() if k != "seconds"} == {
            k: x for k, x in runs[1]["features"][name].items() if k != "seconds"}, name
    assert "| `gauss:1` |" in Path(f"{tmp_path / 'feat0'}.md").read_text()
    code, err = _rejected("learning_success", ["--eval-every", "0", "--out", str(out)], "ProcessPoolExecutor",
                          monkeypatch, capsys)
    assert code not in (0, None) and "--eval-every" in err


def _safetensors(path: Path) -> tuple[dict[str, str] | None, dict[str, np.ndarray]]:
    """A safetensors file's metadata and arrays (the header's key order is not part of it)."""
    from safetensors import safe_open

    with safe_open(str(path), framework="numpy") as f:
        return f.metadata(), {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118


def test_learning_success_resumes_an_interrupted_seed_as_if_never_stopped(tmp_path: Path) -> None:
    """A KLSAC seed stopped after its episode-2 checkpoint and run again to episode 4
    writes the rows and the checkpoint the uninterrupted run writes, both from the saved
    run state and, for a checkpoint without one, by replaying the env's resets; a resume
    under another config is refused naming the field and keeps the rows written so far."""
    import shutil

    script = str(ROOT / "benchmarks" / "learning_success.py")
    sets = ["--set", "agent.demo_episodes=3", "--set", "agent.warmup_steps=40", "--set", "actor.bc_pretrain_steps=10",
            "--set", "kernel.max_size=40", "--set", "kernel.grow_interval=20", "--set", "critic.buffer_solve_interval=5"]

    def run(name: str, episodes: int, *extra: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, script, "--seeds", "1", "--episodes", str(episodes), "--eval-every", "2",
                               "--eval-episodes", "1", "--workers", "1", "--json-only", *sets, *extra,
                               "--save-dir", str(tmp_path / f"{name}_ck"), "--out", str(tmp_path / name)],
                              capture_output=True, text=True, timeout=300)

    def rows(name: str) -> list[dict[str, object]]:
        res = json.loads((tmp_path / f"{name}.json").read_text())
        return [{k: v for k, v in r.items() if k != "train_wall_s"} for r in res["rows"]]

    whole = run("whole", 4)
    assert whole.returncode == 0, whole.stderr[-2000:]
    first = run("a", 2)
    assert first.returncode == 0, first.stderr[-2000:]
    for copy in ("b", "m"):  # the same interrupted seed, twice more
        shutil.copy(tmp_path / "a.partial.jsonl", tmp_path / f"{copy}.partial.jsonl")
        shutil.copytree(tmp_path / "a_ck", tmp_path / f"{copy}_ck")
    run_state = tmp_path / "b_ck" / "seed1" / "episode2.run.json"
    assert run_state.is_file()
    run_state.unlink()  # a checkpoint written before the run state existed
    for name in ("a", "b"):
        proc = run(name, 4)
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert "seed 1: resumed at episode 2" in proc.stdout
        assert [r["episode"] for r in rows(name)] == [0, 2, 4] and rows(name) == rows("whole"), name
        for f in ("policy.safetensors", "arrays.safetensors", "buffer.safetensors"):
            got, want = (_safetensors(tmp_path / d / "seed1" / "episode4" / f) for d in (f"{name}_ck", "whole_ck"))
            assert got[0] == want[0] and got[1].keys() == want[1].keys(), (name, f)  # metadata, names
            for k, v in want[1].items():
                assert got[1][k].dtype == v.dtype and np.array_equal(got[1][k], v), (name, f, k)
    other = run("m", 4, "--set", "actor.lr=0.0001")
    assert other.returncode != 0 and "actor.lr" in other.stderr and "another config" in other.stderr
    assert [json.loads(x)["episode"] for x in (tmp_path / "m.partial.jsonl").read_text().splitlines()] == [0, 2]


def test_sim2real_script_small_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    """sim2real: the expert on the true state (the ceiling row) under two conditions, 2
    episodes each; both files and the plot; a bad --only names the option."""
    out = tmp_path / "s2r"
    script = str(ROOT / "benchmarks" / "sim2real.py")
    proc = subprocess.run([sys.executable, script, "--policy", "expert=expert", "--policy", "observed=expert_observed",
                           "--episodes", "2", "--only",
                           "nominal,object_size_scale,all_but_joint_offset", "--env-set", "observe_held_object=true", "--seed0", "2000000",
                           "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads(Path(f"{out}.json").read_text())
    assert res["conditions"] == ["nominal", "object_size_scale", "all_but_joint_offset"]
    assert res["env_set"] == ["observe_held_object=true"] and "(leave-one-out)" in Path(f"{out}.md").read_text()
    assert res["seed0"] == 2000000 and "seeds 2000000-2000001: validation layouts" in Path(f"{out}.md").read_text()
    assert "`observe_held_object=true`" in Path(f"{out}.md").read_text()
    assert res["policies"][0]["results"]["nominal"]["place_success"] == 1.0  # the expert places every layout
    assert res["policies"][1]["results"]["nominal"] == res["policies"][0]["results"]["nominal"]  # obs = truth
    assert Path(f"{out}.png").stat().st_size > 0 and "| nominal | 100 % (0 %) |" in Path(f"{out}.md").read_text()
    code, err = _rejected("sim2real", ["--policy", "expert=expert", "--only", "gravity", "--out", str(out)],
                          "load_policy", monkeypatch, capsys)
    assert code not in (0, None) and "--only" in err
    code, err = _rejected("sim2real", ["--policy", "expert=expert", "--env-set", "no_such_field=1", "--out", str(out)],
                          "load_policy", monkeypatch, capsys)
    assert code not in (0, None) and "--env-set" in err and "no_such_field" in err


def test_sim2real_leave_one_out_conditions_drop_exactly_one_perturbation() -> None:
    """all_but_<name>: the cell preset's values everywhere but <name>, which is at the
    nominal (RandomizationConfig()) value; one condition per perturbation cell has (the
    camera pose error is not in cell, so it has none); the default list has none."""
    import dataclasses

    if str(ROOT / "benchmarks") not in sys.path:
        sys.path.insert(0, str(ROOT / "benchmarks"))
    sim2real = importlib.import_module("sim2real")
    from ur5_sim_bridge.envs.randomization import RandomizationConfig, preset

    cell, nominal = dataclasses.asdict(preset("cell")), dataclasses.asdict(RandomizationConfig())
    loo = {n: c for n, c in sim2real.conditions(leave_one_out=True) if n.startswith("all_but_")}
    assert sorted(loo) == sorted(f"all_but_{k}" for k in cell if cell[k] != nominal[k])
    assert "all_but_camera_pose_error" not in loo and len(loo) == 8
    for name, cfg in loo.items():
        dropped = name.removeprefix("all_but_")
        got = dataclasses.asdict(cfg)
        assert got == {k: (nominal[k] if k == dropped else cell[k]) for k in cell}, name
    assert not any(n.startswith("all_but_") for n, _ in sim2real.conditions())
    with pytest.raises(ValueError, match="gravity"):
        preset("cell").without("gravity")


def test_sim2real_observed_expert_acts_on_the_perturbed_state() -> None:
    """``expert_observed`` is the scripted expert fed the perturbed observation, ``expert``
    the same expert fed the true state; under a cube-position bias the two act differently."""
    if str(ROOT / "benchmarks") not in sys.path:
        sys.path.insert(0, str(ROOT / "benchmarks"))
    sim2real = importlib.import_module("sim2real")
    from ur5_sim_bridge.envs import EnvConfig, ScriptedExpert, UR5GraspEnv
    from ur5_sim_bridge.envs.randomization import RandomizationConfig, RandomizedEnv

    env = RandomizedEnv(UR5GraspEnv(EnvConfig()), RandomizationConfig(object_position_bias=0.01))
    try:
        obs, info = env.reset(seed=5)
        assert not np.allclose(obs, info["true_obs"])
        observed, privileged = (sim2real.load_policy(p) for p in ("expert_observed", "expert"))
        for pol in (observed, privileged):
            pol.reset()
        got_obs, got_true = observed.predict(obs, True, info), privileged.predict(obs, True, info)
        want_obs = ScriptedExpert(EnvConfig()).act(obs, info)
        want_true = ScriptedExpert(EnvConfig()).act(info["true_obs"], info)
    finally:
        env.close()
    assert np.array_equal(got_obs, want_obs) and np.array_equal(got_true, want_true)
    assert not np.allclose(got_obs, got_true)


def test_exploration_per_joint_reads_each_joints_std(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """exploration_per_joint on a checkpoint whose actor has a known std per action component
    (zero log-std weights, bias log std): the closed forms of the mean/median std, the share
    above --wide, the summed log std and the Gaussian target's sum."""
    import math

    import torch

    if str(ROOT / "benchmarks") not in sys.path:
        sys.path.insert(0, str(ROOT / "benchmarks"))
    sys.path.insert(0, str(ROOT / "tests" / "core"))
    from point_env import PointReachEnv

    from klsac_core.agent import KLSAC
    from klsac_core.config import config_from_dict

    env = PointReachEnv()
    agent = KLSAC(env.observation_space, env.action_space, config_from_dict(
        {"kernel": {"max_size": 50}, "actor": {"hidden_sizes": [16, 16]}, "agent": {"warmup_steps": 1000}}), seed=0)
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        a = env.action_space.sample()
        obs2, r, te, tr, _ = env.step(a)
        agent.observe(obs, a, float(r), obs2, te, tr)
        obs = obs2
    stds = [0.1, 0.8]
    with torch.no_grad():
        agent.actor.head.weight[2:].zero_()
        agent.actor.head.bias[2:] = torch.log(torch.tensor(stds))
    agent.save(tmp_path / "ck")
    monkeypatch.setattr(sys, "argv", ["exploration_per_joint.py", "--checkpoint", str(tmp_path / "ck"), "--states", "20",
                                      "--wide", "0.5", "--out", str(tmp_path / "e")])
    assert importlib.import_module("exploration_per_joint").main() == 0
    r = json.loads((tmp_path / "e.json").read_text())["runs"][0]
    assert r["states"] == 20
    assert np.allclose(r["mean_std"], stds, rtol=1e-6) and np.allclose(r["median_std"], stds, rtol=1e-6)
    assert r["share_wide"] == [0.0, 1.0]
    assert math.isclose(r["sum_log_std"], math.log(0.1) + math.log(0.8), rel_tol=1e-6)
    assert math.isclose(r["target_sum_log_std"], -2.0 - (1.0 + math.log(2.0 * math.pi)), rel_tol=1e-12)
    assert "| 0.10, 0.80 |" in (tmp_path / "e.md").read_text()


def test_critic_features_helpers_against_brute_force() -> None:
    """critic_features: the action polynomial's columns are the products they name, and the
    by-layout cross-validated fit of returns that are linear in the features ranks every
    held-out state's candidates exactly (Spearman 1)."""
    if str(ROOT / "benchmarks") not in sys.path:
        sys.path.insert(0, str(ROOT / "benchmarks"))
    import numpy as np

    feats = importlib.import_module("critic_features")
    from klsac_core.diagnostics import ranking_agreement

    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, size=(5, 6))
    p3 = feats.poly_action(a, 3)
    cross = [a[:, i] * a[:, j] for i in range(6) for j in range(i, 6)]
    np.testing.assert_allclose(p3, np.column_stack([np.ones(5), a, *cross]))
    np.testing.assert_allclose(feats.poly_action(a, 2), np.column_stack([np.ones(5), a, a * a]))
    n, k, d = 40, 9, 12
    phi = rng.normal(size=(n * k, d))
    g = (phi @ rng.normal(size=d)).reshape(n, k)
    layout = np.repeat(np.arange(10), 4)
    q = feats.supervised_cv(phi, g, layout, 1e-9)
    assert ranking_agreement(q, g)["spearman"] == pytest.approx(1.0)
    assert ranking_agreement(feats.supervised_advantage_cv(phi, g, layout, 1e-9), g)["spearman"] == pytest.approx(1.0)


def test_sim2real_topics_rates_and_intervals() -> None:
    """sim2real_topics: Wilson intervals against published values (9/10: 0.596-0.982; 0/10:
    0-0.278) and the demo summary read episode by episode."""
    if str(ROOT / "benchmarks") not in sys.path:
        sys.path.insert(0, str(ROOT / "benchmarks"))
    mod = importlib.import_module("sim2real_topics")
    np.testing.assert_allclose(mod.wilson(9, 10), (0.596, 0.982), atol=5e-4)
    np.testing.assert_allclose(mod.wilson(0, 10), (0.0, 0.278), atol=5e-4)
    eps = [{"seed": i, "final_success": s, "grasped": True, "collision": c, "collision_step": cs, "terminated": te,
            "stalled": False, "length": 19, "perception_errors_mm": e, "perception_missing": m}
           for i, (s, c, cs, te, e, m) in enumerate(((True, False, -1, False, [1.0, 3.0], 18),
                                                      (False, True, 7, True, [2.0], 19),
                                                      (True, True, 12, False, [], 20)))]
    ref = [{"final_success": s, "terminated": False, "length": 20} for s in (True, True, False)]
    out = mod.summarize_topics({"episodes": eps, "in_process": ref, "summary": {"latency_ms_p50": 2.0},
                                "evaluation_seconds": 9.0})
    assert (out["topics"]["k"], out["topics"]["n"], out["topics"]["contacts"]) == (2, 3, 2 / 3)
    assert out["same_worlds_true_cube"]["k"] == 2 and out["agreeing_episodes"] == 1
    assert out["ended_early"] == {"topics": 1, "in_process": 0}
    assert [p["topics_collision_step"] for p in out["per_episode"]] == [-1, 7, 12]
    res = {**out, "all_synthetic": {**out["topics"], "grasp": 1.0, "contacts": 0.0}, "episodes": 3, "env": "e",
           "policy": "p", "command": "c", "commit": "0" * 10, "machine": {"cpu": "x"}}
    text = mod.render(res)
    # the table lists the two flagged episodes (seed 1 ended early, seed 2 went on after its flag), not seed 0
    assert "| 1 | no / 19 (terminated) / 7 | yes / 20 |" in text and "| 2 | yes / 19 / 12 | no / 20 |" in text
    assert "| 0 |" not in text
    e = out["perception_error_mm"]
    assert (e["steps"], e["missing_steps"], e["states"], e["median"], e["max"]) == (3, 57, 60, 2.0, 3.0)


def test_sim2real_failures_terciles_and_a_real_episode() -> None:
    """sim2real_failures: terciles split the sorted episodes in thirds (a quantity with at
    most four values by value); one real episode under the joint offset alone carries a
    gripper error and no cube error."""
    if str(ROOT / "benchmarks") not in sys.path:
        sys.path.insert(0, str(ROOT / "benchmarks"))
    mod = importlib.import_module("sim2real_failures")
    eps = [{"x": float(v), "k": v % 2, "placed": v < 4} for v in (5, 0, 3, 8, 1, 7, 2, 6, 4)]
    t = mod.terciles(eps, "x")
    assert [x["n"] for x in t] == [3, 3, 3] and [x["placed"] for x in t] == [1.0, 1 / 3, 0.0]
    assert [x["range"] for x in t] == ["0-2", "3-5", "6-8"]
    by_value = mod.terciles(eps, "k")
    assert [x["range"] for x in by_value] == ["= 0", "= 1"] and [x["n"] for x in by_value] == [5, 4]
    from sim2real import load_policy

    from ur5_sim_bridge.envs import UR5GraspEnv
    from ur5_sim_bridge.envs.randomization import RandomizedEnv, preset

    env = RandomizedEnv(UR5GraspEnv(), preset("cell").only("joint_offset"))
    try:
        e = mod.run_episode(env, load_policy("expert"), 1_000_000)
    finally:
        env.close()
    assert e["gripper_error_mm"] > 0.5 and e["cube_error_mm"] == 0.0 and e["latency_substeps"] == 0
    assert e["rel_error_mm"] == pytest.approx(e["gripper_error_mm"])
    # placed within the steps: not out of time, the arm closed within the grasp radius, its
    # set-point (no latency) as close to the cube as the arm to the tracking error
    assert e["placed"] and not e["timed_out"] and e["min_arm_cube_mm"] <= 20.0
    assert abs(e["min_setpoint_cube_mm"] - e["min_arm_cube_mm"]) < 5.0


def test_sim2real_latency_compensation_shifts_the_state_it_passes_on() -> None:
    """--compensate: the wrapped policy sees the joints moved by c * step * (its previous
    action), the gripper at their forward kinematics, a held cube carried along; reset
    forgets the previous action."""
    if str(ROOT / "benchmarks") not in sys.path:
        sys.path.insert(0, str(ROOT / "benchmarks"))
    mod = importlib.import_module("sim2real")
    from ur5_sim_bridge.envs.kinematics import gripper_centre

    seen: list[np.ndarray] = []

    class Rec:
        def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
            seen.append(np.asarray(obs, dtype=np.float64))
            return np.full(6, 0.5)

    q = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])
    g = gripper_centre(q)
    obs = np.concatenate([q, g, g + [0.0, 0.0, 0.005], [0.5, 0.2, 0.02]]).astype(np.float32)  # cube held
    pol = mod.LatencyCompensated(Rec(), 0.3, 0.12)
    pol.predict(obs)
    np.testing.assert_allclose(seen[-1], obs, atol=1e-6)  # no previous action yet
    pol.predict(obs)
    q2 = q + 0.3 * 0.12 * 0.5
    np.testing.assert_allclose(seen[-1][:6], q2, atol=1e-6)
    np.testing.assert_allclose(seen[-1][6:9], gripper_centre(q2), atol=1e-6)
    np.testing.assert_allclose(seen[-1][9:12] - seen[-1][6:9], [0.0, 0.0, 0.005], atol=1e-6)
    pol.reset()
    pol.predict(obs)
    np.testing.assert_allclose(seen[-1], obs, atol=1e-6)


def test_bench_io_writes_atomically_and_names_the_commit(tmp_path: Path) -> None:
    """bench_io: both results files land whole (no temporary left beside them), an existing
    file is replaced, and the commit is this checkout's HEAD as git itself prints it."""
    if str(ROOT / "benchmarks") not in sys.path:
        sys.path.insert(0, str(ROOT / "benchmarks"))
    mod = importlib.import_module("bench_io")
    stem = tmp_path / "sub" / "res"
    mod.write_results(stem, {"a": [1, 2.5]}, "# old\n")
    mod.write_results(stem, {"a": [3]}, "# new\n")
    assert json.loads(Path(f"{stem}.json").read_text()) == {"a": [3]}
    assert Path(f"{stem}.md").read_text() == "# new\n"
    assert sorted(p.name for p in stem.parent.iterdir()) == ["res.json", "res.md"]
    head = subprocess.run(["git", "-C", str(ROOT), "log", "-1", "--format=%H"], capture_output=True, text=True,
                          check=False).stdout.strip()
    assert mod.git_commit() == head


def test_sim2real_mean_policy_averages_its_members(tmp_path: Path) -> None:
    """``mean:P1+P2``: the action is the arithmetic mean of the members' deterministic
    actions (each loaded on its own as the reference); a path list with a missing member is
    not accepted."""
    if str(ROOT / "benchmarks") not in sys.path:
        sys.path.insert(0, str(ROOT / "benchmarks"))
    if str(ROOT / "tests" / "ros") not in sys.path:
        sys.path.insert(0, str(ROOT / "tests" / "ros"))
    from ros_helpers import write_random_checkpoint
    from sim2real import _paths_exist, load_policy

    a, b = (write_random_checkpoint(tmp_path / name, seed=s) for name, s in (("a", 1), ("b", 2)))
    mean = load_policy(f"mean:{a}+{b}")
    obs = np.random.default_rng(0).uniform(-0.5, 0.5, size=15).astype(np.float32)
    pa, pb = (np.asarray(load_policy(str(p)).predict(obs, deterministic=True), dtype=np.float64) for p in (a, b))
    assert not np.allclose(pa, pb)
    np.testing.assert_allclose(mean.predict(obs), (pa + pb) / 2, atol=1e-6)
    assert _paths_exist(f"mean:{a}+{b}") and not _paths_exist(f"mean:{a}+{tmp_path / 'nope'}")
    assert not _paths_exist(f"mean:{a}")  # one member is not an average
