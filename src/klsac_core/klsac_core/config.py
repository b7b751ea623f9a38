"""Typed configuration for KLSAC, loaded from YAML (top-level key ``klsac``).

Every section is a frozen dataclass validated in ``__post_init__``; any bad value raises
:class:`ValueError` whose message starts with the dotted field name (``critic.gamma``).
Unknown keys are rejected the same way, so a typo in ``config/klsac.yaml`` cannot be
silently ignored.

Defaults follow Table 2 of Lan et al. (2023) where it is legible (gamma 0.99, batch 256,
actor update delay 10); the rest are documented choices (see ``src/klsac_core/README.md``).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

__all__ = [
    "ActorConfig",
    "AgentConfig",
    "BufferConfig",
    "CriticConfig",
    "KLSACConfig",
    "KernelConfig",
    "config_from_dict",
    "config_to_dict",
    "load_config",
]


def _fail(name: str, message: str) -> None:
    raise ValueError(f"{name}: {message}")


def _check_finite(name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        _fail(name, f"must be a finite number, got {value!r}")


def _check_positive(name: str, value: float) -> None:
    _check_finite(name, value)
    if value <= 0:
        _fail(name, f"must be > 0, got {value!r}")


def _check_int(name: str, value: int, minimum: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool):
        _fail(name, f"must be an integer, got {value!r}")
    if value < minimum:
        _fail(name, f"must be >= {minimum}, got {value!r}")


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        _fail(name, f"must be one of {choices}, got {value!r}")


@dataclass(frozen=True)
class KernelConfig:
    """ALD kernel dictionary (Algorithm 1, Eqs. 1-7).

    Attributes:
        sigma: Gaussian kernel width on the normalised ``[-1, 1]`` state-action vector.
        mu: ALD threshold in (0, 1); a candidate joins when ``psi > mu``.
        max_size: hard cap on the number of atoms (``None`` = unbounded).
        jitter: diagonal added to the kernel matrix for numerical safety.
        dictionary: ``"once"`` (paper: build after warm-up, then freeze) or ``"grow"``
            (keep running ALD on new transitions every ``grow_interval`` env steps).
        grow_interval: env steps between growth passes in ``"grow"`` mode.
        action_scale: the kernel sees ``concat(norm(s), action_scale * a)``: 1 is the paper's
            isotropic kernel on the concatenation; ``k > 1`` gives the action part the width
            ``sigma / k`` (a product of a state and an action Gaussian), so ``Q(s, .)`` can
            resolve how the action changes the return (measured in
            ``benchmarks/results/critic_ranking.md``).
        input_map: ``None`` (the paper) or ``"module:callable"``, a function
            ``f(obs, action) -> (B, k)`` on torch tensors (raw observations, actions in
            [-1, 1]; differentiable in the action) whose output, times ``map_scale``, is
            appended to the kernel input: features of what the action does (e.g. the
            gripper position it leads to, ``ur5_sim_bridge.envs.task:predicted_gripper_offsets``),
            so the kernel can tell actions apart by their effect rather than by raw joint
            increments. Resolved by import when the agent is built.
        map_scale: multiplier of the ``input_map`` output in the kernel input (units: the
            map's units per normalised unit; e.g. 20 makes 5 cm one unit).
    """

    sigma: float = 1.0
    mu: float = 0.1
    max_size: int | None = 1000
    jitter: float = 1e-8
    dictionary: Literal["once", "grow"] = "grow"
    grow_interval: int = 200
    action_scale: float = 1.0
    input_map: str | None = None
    map_scale: float = 1.0

    def __post_init__(self) -> None:
        _check_positive("kernel.sigma", self.sigma)
        _check_positive("kernel.map_scale", self.map_scale)
        if self.input_map is not None:
            mod, sep, attr = str(self.input_map).partition(":") if isinstance(self.input_map, str) else ("", "", "")
            if not sep or not mod or not attr:
                _fail("kernel.input_map", f"expected null or 'module:callable', got {self.input_map!r}")
        _check_positive("kernel.action_scale", self.action_scale)
        _check_finite("kernel.mu", self.mu)
        if not 0.0 < self.mu < 1.0:
            _fail("kernel.mu", f"must lie in the open interval (0, 1), got {self.mu!r}")
        if self.max_size is not None:
            _check_int("kernel.max_size", self.max_size, 1)
        _check_finite("kernel.jitter", self.jitter)
        if self.jitter < 0 or self.jitter >= 1e-2:
            _fail("kernel.jitter", f"must be in [0, 1e-2), got {self.jitter!r}")
        _check_choice("kernel.dictionary", self.dictionary, ("once", "grow"))
        _check_int("kernel.grow_interval", self.grow_interval, 1)


@dataclass(frozen=True)
class CriticConfig:
    """LS²BR critic (Eqs. 11-19).

    Attributes:
        gamma: discount factor (Table 2: 0.99).
        ridge: lambda added to ``A`` (``A + lambda I``).
        form: ``"fixed_point"`` solves the paper's Eq. (19) ``w* = A^-1 b`` (the TD fixed
            point, self-referential in ``w``); ``"target"`` regresses onto
            ``r + gamma V(s', w_bar)`` (Eqs. 13-14 with the EMA target ``w_bar``).
        data: ``"batch"`` solves on a fresh batch per update (Algorithm 2, line 11);
            ``"buffer"`` accumulates ``A`` and ``b`` over the whole replay buffer.
        batch_size: transitions per critic solve in ``"batch"`` mode (Table 2: 256).
        n_action_samples: K samples ``a' ~ pi(.|s')`` averaged per next state.
        tau: EMA rate of the target weights ``w_bar <- (1 - tau) w_bar + tau w*``.
        reward_scale: rewards are multiplied by this before entering ``b``.
        buffer_solve_interval: critic updates between full-buffer solves (``"buffer"``).
        chunk_size: rows per chunk when accumulating over the buffer.
        actor_weights: which weights the actor differentiates, ``"online"`` (``w*``) or
            ``"target"`` (``w_bar``).
        window: ``"buffer"`` mode solves on the demonstrations plus the most recent
            ``window`` transitions (``None``: every stored transition). Bounds the cost of a
            solve, ``O(window d^2)``, which otherwise grows with the buffer.
        terminal_weight: weight of the terminal transitions' rows in Eqs. (17)-(18)
            (weighted least squares: ``A = Phi^T W M``, ``b = Phi^T W y``, ``W`` = this value
            on terminal rows, 1 elsewhere). 1 = the paper. Terminal (contact) rows are a few
            percent of the data, and the unweighted solve leaves ``Q`` near its neighbours'
            there (``benchmarks/results/critic_collapse.md``).
        workers: threads of a ``"buffer"`` solve (the kernel and the ``Phi^T M``
            accumulation of the two twins run side by side; the actor's next-action samples
            are drawn first, in the sequential order, so the result is the same for any
            value). 1 on a machine that runs several trainings at once; 2 for one training
            on two cores.
        n_step: uncorrected n-step returns in place of the one-step target of Eqs.
            (17)-(18) (Hessel et al. 2018): the row of ``(s_t, a_t)`` uses
            ``sum_{k<m} gamma^k r_{t+k}`` and bootstraps with ``gamma^m`` at ``s_{t+m}``,
            ``m = min(n, steps to the end of the episode)`` (no bootstrap past a
            termination; a truncation bootstraps). The stored rewards follow the policy that
            collected them (the demonstrator, earlier actors), so ``Q`` moves towards their
            value: less bootstrapped extrapolation, more behaviour bias. 1 = the paper.
    """

    gamma: float = 0.99
    ridge: float = 1e-3
    form: Literal["fixed_point", "target"] = "fixed_point"
    data: Literal["batch", "buffer"] = "batch"
    batch_size: int = 256
    n_action_samples: int = 1
    tau: float = 0.05
    reward_scale: float = 1.0
    buffer_solve_interval: int = 10
    chunk_size: int = 4096
    actor_weights: Literal["online", "target"] = "target"
    window: int | None = None
    workers: int = 1
    terminal_weight: float = 1.0
    n_step: int = 1

    def __post_init__(self) -> None:
        _check_finite("critic.gamma", self.gamma)
        _check_int("critic.n_step", self.n_step, 1)
        _check_positive("critic.terminal_weight", self.terminal_weight)
        _check_int("critic.workers", self.workers, 1)
        if self.window is not None:
            _check_int("critic.window", self.window, 1)
        if not 0.0 <= self.gamma < 1.0:
            _fail("critic.gamma", f"must be in [0, 1), got {self.gamma!r}")
        _check_positive("critic.ridge", self.ridge)
        _check_choice("critic.form", self.form, ("fixed_point", "target"))
        _check_choice("critic.data", self.data, ("batch", "buffer"))
        _check_int("critic.batch_size", self.batch_size, 1)
        _check_int("critic.n_action_samples", self.n_action_samples, 1)
        _check_finite("critic.tau", self.tau)
        if not 0.0 < self.tau <= 1.0:
            _fail("critic.tau", f"must be in (0, 1], got {self.tau!r}")
        _check_positive("critic.reward_scale", self.reward_scale)
        _check_int("critic.buffer_solve_interval", self.buffer_solve_interval, 1)
        _check_int("critic.chunk_size", self.chunk_size, 1)
        _check_choice("critic.actor_weights", self.actor_weights, ("online", "target"))


@dataclass(frozen=True)
class ActorConfig:
    """Tanh-squashed Gaussian actor (Table 1, Eqs. 20-23).

    Attributes:
        hidden_sizes: ReLU layer widths (Table 1: 128-256-256).
        lr: Adam learning rate beta_pi (Eq. 22).
        batch_size: states per actor step.
        update_delay: actor update delay d (Table 2: 10).
        delay_unit: ``"updates"`` (one actor step per ``d`` critic updates, TD3-style) or
            ``"episodes"`` (Algorithm 2 read literally: actor steps during every ``d``-th
            episode).
        gradient_steps: actor gradient steps each time the actor is updated.
        alpha: initial / fixed entropy temperature.
        auto_alpha: tune alpha towards ``target_entropy`` (SAC automatic tuning).
        target_entropy: ``None`` means ``-|A|``.
        alpha_lr: Adam learning rate of ``log alpha``.
        grad_clip: max gradient norm for the actor (``None`` disables clipping).
        log_std_min / log_std_max: clamp of the Gaussian log standard deviation.
        q_weight: weight of the soft policy loss of Eq. (20) in each actor step (1 = the
            paper; 0 = behaviour cloning only, the "aid alone" ablation).
        q_normalize: divide the Eq. (20) term by ``mean |min(Q1, Q2)|`` of the batch
            (detached), as TD3+BC does (Fujimoto and Gu 2021), so ``bc_weight`` means the
            same at any reward scale.
        bc_weight: weight of the behaviour-cloning term ``mean ||tanh(mean(s)) - a_E||^2``
            on a batch of demonstration states (``KLSAC.add_demonstration``); 0 = off (paper).
        bc_pretrain_steps: gradient steps of behaviour cloning alone before the first
            critic solve (``KLSAC.pretrain``), on the demonstrations.
        bc_pretrain_lr: Adam learning rate of those steps (a separate optimiser).
        novelty_weight: weight of a pessimism term ``mean(1 - max_l phi_l(c)^2)`` at the
            actor's action, ``c = (s, pi(s))``: the residual of projecting ``phi`` on its
            nearest atom, an upper bound of the ALD residual ``psi`` of Eq. (4) (the span of
            all atoms projects at least as well). Gaussian features vanish away from the
            atoms, so ``Q -> 0`` there whatever the data say; this keeps the actor where the
            critic has data. 0 = off (the paper).
        q_action: where the Eq. (20) term evaluates ``Q``: ``"sample"`` (the paper, SAC: at
            the reparameterised sample ``tanh(mean + eps std)``, Eq. (23)) or ``"mean"``
            (TD3+BC: at the deterministic action ``tanh(mean)``, the one a deployed policy
            takes; the entropy term ``alpha log pi`` still acts on the sample, so it alone sets
            the exploration std).
        lookahead: ``None`` (the paper) or ``"module:callable"``, a known model
            ``f(obs, action) -> (next_obs, reward[, continuation])`` on torch tensors (raw observations,
            actions in [-1, 1]; differentiable in the action), e.g.
            ``ur5_sim_bridge.envs.task:lookahead_model`` (the arm's kinematics and Eq. (26)).
            The Eq. (20) term then ascends ``reward_scale r^ + gamma min Q(s^', tanh(mean(s^')))``
            instead of ``min Q(s, a)``: the action's immediate effect comes from the model,
            what follows from the critic, times the continuation probability when the model
            gives one (training only; the policy does not change shape).
            Resolved by import when the agent is built.
        entropy: which ``log pi`` the entropy term and the temperature use: ``"squashed"``
            (the paper, SAC: the density of the tanh-squashed action, Eq. (23)) or
            ``"gaussian"`` (the pre-tanh Gaussian's, without the tanh correction). A policy
            whose means saturate the tanh has a squashed entropy far below any target
            (measured: -59 against -6 with 35 % of components saturated,
            ``benchmarks/exploration_std.py``); the automatic temperature then rises while
            the bonus keeps widening the pre-tanh std (its gradient is about ``-1`` per
            dimension in ``log std`` there). The Gaussian entropy is ``sum log std`` plus a
            constant, so the target ``-|A|`` holds the std near ``exp(-1 - 0.5 log(2 pi e))``
            = 0.089 per dimension whatever the mean.
        init_std: ``None`` (PyTorch's default head initialisation: a pre-tanh std near 1 at
            every state) or the pre-tanh std every state starts with
            (:meth:`SquashedGaussianActor.set_initial_std`); e.g. 0.1, the demonstrations'
            noise (``agent.demo_noise``). Nothing else shrinks the std quickly: behaviour
            cloning fits the mean only, and the Eq. (20) term acts on the std only through
            the critic's curvature.
        lookahead_next: with ``lookahead``, the next action ``tanh(mean(s^'))`` is held fixed
            in the actor's gradient (``"fixed"``: the critic enters as a state value, through
            ``s^'`` only) or differentiated too (``"policy"``: the critic's action gradient at
            ``s^'`` acts on the actor as well).
    """

    hidden_sizes: tuple[int, ...] = (128, 256, 256)
    lr: float = 3e-4
    batch_size: int = 256
    update_delay: int = 10
    delay_unit: Literal["updates", "episodes"] = "updates"
    gradient_steps: int = 1
    alpha: float = 0.2
    auto_alpha: bool = True
    target_entropy: float | None = None
    alpha_lr: float = 3e-4
    grad_clip: float | None = None
    log_std_min: float = -5.0
    log_std_max: float = 2.0
    q_weight: float = 1.0
    q_normalize: bool = False
    bc_weight: float = 0.0
    bc_pretrain_steps: int = 0
    bc_pretrain_lr: float = 1e-3
    novelty_weight: float = 0.0
    q_action: Literal["sample", "mean"] = "sample"
    lookahead: str | None = None
    lookahead_next: Literal["fixed", "policy"] = "fixed"
    entropy: Literal["squashed", "gaussian"] = "squashed"
    init_std: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.hidden_sizes, list):
            object.__setattr__(self, "hidden_sizes", tuple(self.hidden_sizes))
        if not isinstance(self.hidden_sizes, tuple) or not self.hidden_sizes:
            _fail("actor.hidden_sizes", f"must be a non-empty list of ints, got {self.hidden_sizes!r}")
        for i, h in enumerate(self.hidden_sizes):
            _check_int(f"actor.hidden_sizes[{i}]", h, 1)
        _check_positive("actor.lr", self.lr)
        _check_int("actor.batch_size", self.batch_size, 1)
        _check_int("actor.update_delay", self.update_delay, 1)
        _check_choice("actor.delay_unit", self.delay_unit, ("updates", "episodes"))
        _check_int("actor.gradient_steps", self.gradient_steps, 1)
        _check_positive("actor.alpha", self.alpha)
        if not isinstance(self.auto_alpha, bool):
            _fail("actor.auto_alpha", f"must be a bool, got {self.auto_alpha!r}")
        if self.target_entropy is not None:
            _check_finite("actor.target_entropy", self.target_entropy)
        _check_positive("actor.alpha_lr", self.alpha_lr)
        if self.grad_clip is not None:
            _check_positive("actor.grad_clip", self.grad_clip)
        _check_finite("actor.log_std_min", self.log_std_min)
        _check_finite("actor.log_std_max", self.log_std_max)
        if self.log_std_min >= self.log_std_max:
            _fail("actor.log_std_min", f"must be < actor.log_std_max, got {self.log_std_min!r}")
        for name in ("q_weight", "bc_weight", "novelty_weight"):
            value = getattr(self, name)
            _check_finite(f"actor.{name}", value)
            if value < 0:
                _fail(f"actor.{name}", f"must be >= 0, got {value!r}")
        if self.q_weight == 0 and self.bc_weight == 0:
            _fail("actor.q_weight", "q_weight and bc_weight are both 0: the actor would not learn")
        if not isinstance(self.q_normalize, bool):
            _fail("actor.q_normalize", f"must be a bool, got {self.q_normalize!r}")
        _check_int("actor.bc_pretrain_steps", self.bc_pretrain_steps, 0)
        _check_positive("actor.bc_pretrain_lr", self.bc_pretrain_lr)
        _check_choice("actor.q_action", self.q_action, ("sample", "mean"))
        if self.lookahead is not None:
            mod, sep, attr = self.lookahead.partition(":") if isinstance(self.lookahead, str) else ("", "", "")
            if not sep or not mod or not attr:
                _fail("actor.lookahead", f"expected null or 'module:callable', got {self.lookahead!r}")
        _check_choice("actor.lookahead_next", self.lookahead_next, ("fixed", "policy"))
        _check_choice("actor.entropy", self.entropy, ("squashed", "gaussian"))
        if self.init_std is not None:
            _check_positive("actor.init_std", self.init_std)
            if not self.log_std_min <= math.log(self.init_std) <= self.log_std_max:
                _fail("actor.init_std", f"must be in [exp(log_std_min), exp(log_std_max)] = "
                      f"[{math.exp(self.log_std_min):.3g}, {math.exp(self.log_std_max):.3g}], got {self.init_std!r}")


@dataclass(frozen=True)
class BufferConfig:
    """Replay buffer.

    Attributes:
        capacity: maximum number of stored transitions (FIFO beyond that).
    """

    capacity: int = 200_000

    def __post_init__(self) -> None:
        _check_int("buffer.capacity", self.capacity, 1)


@dataclass(frozen=True)
class AgentConfig:
    """Schedule of Algorithm 2.

    Attributes:
        warmup_steps: env steps collected before the dictionary is built (line 1-2).
        warmup_policy: ``"initial"`` (the untrained actor, as in Algorithm 2) or
            ``"uniform"`` (uniform random actions).
        update_every: env steps between critic updates once warm-up is over.
        obs_bound_margin: relative margin added to data-fitted bounds.
        obs_min_span: data-fitted bounds are at least this wide (state units: m, rad),
            about the data's centre. 0 (the default) leaves a dimension that is constant in
            the data (the target's height on a fixed table) with a range of ~1e-6, so a
            1 mm change on a real table saturates it; ``benchmarks/results/sim2real*.md``.
        obs_bounds: how states are normalised to ``[-1, 1]`` before the kernel:
            ``"declared"`` uses the observation space's finite bounds (infinite ones are
            fitted from the warm-up data); ``"data"`` fits every dimension from the warm-up
            data (min/max widened by ``obs_bound_margin``), for spaces whose declared box is
            much wider than the region the task visits. Fitted bounds are frozen and stored
            in checkpoints and exported policies.
        demo_episodes: demonstration episodes collected before learning starts (0 = none,
            the paper). They need a demonstrator (``training.train(..., demonstrator=)``,
            e.g. the UR5 scripted expert); their transitions go into the replay buffer (the
            LS²BR data) and, with the demonstrator's own actions as labels, into the store
            the behaviour-cloning term reads. They count as environment steps and episodes.
        demo_noise: standard deviation of the Gaussian noise added to the demonstrator's
            action before it is executed, in normalised action units (DART, Laskey et al.
            2017): the recorded label stays the clean action, so the demonstrations show
            how to recover from the small errors a learned policy makes.
        self_imitation: a training episode that reports success (``info['success']`` at
            some step) joins the behaviour-cloning store with its executed actions as the
            labels (self-imitation of successes; Oh et al. 2018 weight by the return
            advantage, this is its success-filtered form). A training aid only: it needs
            ``actor.bc_weight > 0`` and leaves the deployed actor's shape unchanged.
        expert_relabel: every state of every training episode joins the behaviour-cloning
            store labelled with the demonstrator's action on it (``Demonstrator.act(obs,
            info)``, the info the state came with): DAgger (Ross, Gordon and Bagnell 2011),
            the teacher labelling the states the learner visits, not only its own. With a
            privileged demonstrator (``ur5_sim_bridge.envs.PrivilegedExpert``: the true
            state in a randomised world) it is the teacher-student scheme of sim-to-real
            (Chen et al. 2019, "Learning by Cheating"). A training aid like
            ``self_imitation``: it needs a demonstrator and ``actor.bc_weight > 0`` and
            leaves the deployed actor unchanged. Issue 17.
    """

    warmup_steps: int = 1000
    warmup_policy: Literal["initial", "uniform"] = "initial"
    update_every: int = 1
    obs_bound_margin: float = 0.1
    obs_min_span: float = 0.0
    obs_bounds: Literal["declared", "data"] = "declared"
    demo_episodes: int = 0
    demo_noise: float = 0.1
    self_imitation: bool = False
    expert_relabel: bool = False

    def __post_init__(self) -> None:
        _check_int("agent.warmup_steps", self.warmup_steps, 1)
        for name in ("self_imitation", "expert_relabel"):
            if not isinstance(getattr(self, name), bool):
                _fail(f"agent.{name}", f"must be a bool, got {getattr(self, name)!r}")
        _check_int("agent.demo_episodes", self.demo_episodes, 0)
        _check_finite("agent.demo_noise", self.demo_noise)
        if self.demo_noise < 0:
            _fail("agent.demo_noise", f"must be >= 0, got {self.demo_noise!r}")
        _check_choice("agent.warmup_policy", self.warmup_policy, ("initial", "uniform"))
        _check_int("agent.update_every", self.update_every, 1)
        _check_finite("agent.obs_bound_margin", self.obs_bound_margin)
        _check_choice("agent.obs_bounds", self.obs_bounds, ("declared", "data"))
        if self.obs_bound_margin < 0:
            _fail("agent.obs_bound_margin", f"must be >= 0, got {self.obs_bound_margin!r}")
        _check_finite("agent.obs_min_span", self.obs_min_span)
        if self.obs_min_span < 0:
            _fail("agent.obs_min_span", f"must be >= 0, got {self.obs_min_span!r}")


@dataclass(frozen=True)
class KLSACConfig:
    """All KLSAC hyper-parameters."""

    kernel: KernelConfig = field(default_factory=KernelConfig)
    critic: CriticConfig = field(default_factory=CriticConfig)
    actor: ActorConfig = field(default_factory=ActorConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)

    def __post_init__(self) -> None:
        for name, cls in (
            ("kernel", KernelConfig),
            ("critic", CriticConfig),
            ("actor", ActorConfig),
            ("buffer", BufferConfig),
            ("agent", AgentConfig),
        ):
            if not isinstance(getattr(self, name), cls):
                _fail(name, f"must be a {cls.__name__}, got {type(getattr(self, name)).__name__}")
        if self.critic.batch_size > self.buffer.capacity:
            _fail("critic.batch_size", "must not exceed buffer.capacity")
        if self.agent.warmup_steps > self.buffer.capacity:
            _fail("agent.warmup_steps", "must not exceed buffer.capacity")


_SECTIONS: dict[str, type] = {
    "kernel": KernelConfig,
    "critic": CriticConfig,
    "actor": ActorConfig,
    "buffer": BufferConfig,
    "agent": AgentConfig,
}


def _coerce(name: str, value: Any, annotation: Any) -> Any:
    """Light type coercion from YAML scalars (int -> float; list -> tuple)."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            if type(None) in args:
                return None
            _fail(name, "must not be null")
        non_none = [a for a in args if a is not type(None)]
        return _coerce(name, value, non_none[0])
    if value is None:
        _fail(name, "must not be null")
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(name, f"must be a number, got {value!r}")
        return float(value)
    if annotation is int:
        if isinstance(value, float) and value.is_integer():
            return int(value)
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            _fail(name, f"must be a list, got {value!r}")
        return tuple(value)
    return value


def _section_from_dict(section: str, cls: type, data: Any) -> Any:
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        _fail(section, f"must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in known:
            _fail(f"{section}.{key}", f"unknown key (known: {sorted(known)})")
    kwargs = {k: _coerce(f"{section}.{k}", v, hints[k]) for k, v in data.items()}
    return cls(**kwargs)


def config_from_dict(data: Mapping[str, Any]) -> KLSACConfig:
    """Build a validated :class:`KLSACConfig` from a plain mapping (the ``klsac`` section).

    Raises:
        ValueError: unknown key or bad value; the message names the dotted field.
    """
    if not isinstance(data, Mapping):
        _fail("klsac", f"must be a mapping, got {type(data).__name__}")
    for key in data:
        if key not in _SECTIONS:
            _fail(f"klsac.{key}", f"unknown section (known: {sorted(_SECTIONS)})")
    sections = {name: _section_from_dict(name, cls, data.get(name)) for name, cls in _SECTIONS.items()}
    return KLSACConfig(**sections)


def config_to_dict(config: KLSACConfig) -> dict[str, Any]:
    """Plain-JSON/YAML representation (inverse of :func:`config_from_dict`)."""
    out: dict[str, Any] = {}
    for name in _SECTIONS:
        section = dataclasses.asdict(getattr(config, name))
        out[name] = {k: list(v) if isinstance(v, tuple) else v for k, v in section.items()}
    return out


def merge_mappings(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Recursive merge of plain mappings: ``overrides`` wins, nested mappings merge key by
    key, anything else (lists too) is replaced. The one merge every config layer uses
    (trainer ``overrides``, bag ``klsac_overrides``, bench ``kwargs``)."""
    out = dict(base)
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge_mappings(out[key], value)
        else:
            out[key] = value
    return out


def with_overrides(config: KLSACConfig, overrides: Mapping[str, Any] | None) -> KLSACConfig:
    """A validated copy of ``config`` with ``{section: {field: value}}`` replaced.

    Raises:
        ValueError: ``overrides`` not a mapping, unknown section/field or bad value (the
            message names the dotted field).
    """
    if not overrides:
        return config
    if not isinstance(overrides, Mapping):
        _fail("klsac overrides", f"must be a mapping {{section: {{field: value}}}}, got {type(overrides).__name__}")
    return config_from_dict(merge_mappings(config_to_dict(config), overrides))


def load_config(path: str | Path) -> KLSACConfig:
    """Load ``path`` (YAML with top-level key ``klsac``) into a validated config.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: malformed YAML, missing ``klsac`` key, unknown key or bad value.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise FileNotFoundError(f"config file not found: {path}") from err
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ValueError(f"{path}: invalid YAML: {err}") from err
    if not isinstance(doc, Mapping) or "klsac" not in doc:
        raise ValueError(f"klsac: {path} must have a top-level 'klsac' mapping")
    # Other top-level keys belong to other components sharing the file; they are ignored.
    return config_from_dict(doc["klsac"] or {})
