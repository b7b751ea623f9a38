"""Inference-only policy: the trained actor plus the observation normaliser.

Used by the ROS policy node: no critic, no buffer, no optimiser. Serialised as safetensors
bytes (actor parameters + observation bounds, JSON metadata), never pickled.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from .actor import SquashedGaussianActor, actor_shapes
from .checkpoint import read_checkpoint, write_checkpoint
from .errors import CheckpointError
from .normalization import BoxNormalizer

__all__ = ["POLICY_FILE", "PROVENANCE_FILE", "ActorPolicy", "export_policy", "policy_state_bytes", "read_provenance"]

POLICY_FILE = "policy.safetensors"
#: Provenance of an exported policy (command, commit, seed, config, evaluation), JSON.
PROVENANCE_FILE = "provenance.json"
_FORMAT = "klsac-policy-v1"


def policy_state_bytes(actor: SquashedGaussianActor, obs_low: np.ndarray, obs_high: np.ndarray,
                       version: int) -> bytes:
    """safetensors bytes of ``actor``'s parameters, the observation bounds and JSON metadata."""
    tensors = {f"actor.{k}": v.detach().clone().contiguous() for k, v in actor.state_dict().items()}
    tensors["obs_low"] = torch.as_tensor(np.asarray(obs_low, dtype=np.float64))
    tensors["obs_high"] = torch.as_tensor(np.asarray(obs_high, dtype=np.float64))
    meta = {"format": _FORMAT, "actor": json.dumps(actor.config_dict()), "version": str(int(version))}
    return st_save(tensors, metadata=meta)


class ActorPolicy:
    """``obs -> action in [-1, 1]`` from a tanh-squashed Gaussian actor.

    Args:
        actor: the actor network (put in eval mode, gradients disabled).
        obs_low / obs_high: finite observation bounds used for normalisation.
        version: monotonically increasing version (number of actor updates).
        seed: seed of the generator used for stochastic predictions.
    """

    def __init__(self, actor: SquashedGaussianActor, obs_low: np.ndarray, obs_high: np.ndarray,
                 version: int = 0, seed: int = 0) -> None:
        self.actor = actor.eval()
        for p in self.actor.parameters():
            p.requires_grad_(False)
        self.normalizer = BoxNormalizer(obs_low, obs_high, name="obs")
        if not self.normalizer.is_fitted:
            raise ValueError("obs_low/obs_high: policy needs finite observation bounds")
        self.version = int(version)
        self.obs_dim = actor.obs_dim
        self.act_dim = actor.act_dim
        self._generator = torch.Generator().manual_seed(int(seed))
        self._center = self.normalizer.center.astype(np.float32)
        self._inv_half = (1.0 / self.normalizer.half_range).astype(np.float32)

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Action(s) in ``[-1, 1]`` for ``obs`` of shape ``(obs_dim,)`` or ``(B, obs_dim)``.

        Raises:
            ValueError: wrong shape or NaN/inf in ``obs``.
        """
        x = np.asarray(obs, dtype=np.float32)
        if x.shape[-1:] != (self.obs_dim,) or x.ndim not in (1, 2):
            raise ValueError(f"obs: expected shape ({self.obs_dim},) or (B, {self.obs_dim}), got {x.shape}")
        if not np.isfinite(x).all():
            raise ValueError("obs: contains NaN or inf")
        xn = np.clip((x - self._center) * self._inv_half, -1.0, 1.0)
        with torch.inference_mode():
            t = torch.from_numpy(np.ascontiguousarray(xn))
            if x.ndim == 1:
                t = t.unsqueeze(0)
            a, _ = self.actor.sample(t, self._generator, deterministic=deterministic)
        out = a.numpy().astype(np.float64)
        return out[0] if x.ndim == 1 else out

    # ------------------------------------------------------------------ serialisation
    def state_bytes(self) -> bytes:
        """safetensors bytes of the actor parameters and observation bounds."""
        return policy_state_bytes(self.actor, self.normalizer.low, self.normalizer.high, self.version)

    @classmethod
    def from_state_bytes(cls, data: bytes, seed: int = 0) -> ActorPolicy:
        """Inverse of :meth:`state_bytes`.

        Raises:
            ValueError: the bytes are not a KLSAC policy.
        """
        try:
            tensors = st_load(bytes(data))
            header_len = int.from_bytes(bytes(data[:8]), "little")
            header = json.loads(bytes(data[8 : 8 + header_len]).decode("utf-8"))
            meta = header.get("__metadata__", {})
        except Exception as err:
            raise ValueError(f"policy bytes: not a safetensors blob ({err})") from err
        if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
            raise ValueError(f"policy bytes: unknown format {meta.get('format') if isinstance(meta, dict) else meta!r}")
        try:
            cfg = json.loads(meta["actor"])
            obs_dim, act_dim = int(cfg["obs_dim"]), int(cfg["act_dim"])
            hidden = [int(h) for h in cfg["hidden_sizes"]]
            std_lo, std_hi = float(cfg["log_std_min"]), float(cfg["log_std_max"])
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"policy bytes: actor metadata malformed ({err!r})") from err
        state = {k[len("actor."):]: v for k, v in tensors.items() if k.startswith("actor.")}
        # The shapes the metadata implies, without allocating them (meta device): a
        # metadata that disagrees with the stored tensors (e.g. a huge hidden size) is
        # refused before any memory is taken.
        try:
            shapes = actor_shapes(obs_dim, act_dim, hidden, std_lo, std_hi)
        except (RuntimeError, ValueError, TypeError) as err:
            raise ValueError(f"policy bytes: actor metadata invalid ({err})") from err
        stored = {k: tuple(v.shape) for k, v in state.items()}
        if shapes != stored:
            raise ValueError(f"policy bytes: the actor metadata {cfg} does not match the stored parameters {stored}")
        if "obs_low" not in tensors or "obs_high" not in tensors:
            raise ValueError("policy bytes: obs_low / obs_high missing")
        actor = SquashedGaussianActor(obs_dim, act_dim, hidden, std_lo, std_hi, generator=torch.Generator().manual_seed(0))
        try:
            actor.load_state_dict(state, strict=True)
        except RuntimeError as err:
            raise ValueError(f"policy bytes: actor parameters do not match ({err})") from err
        return cls(actor, tensors["obs_low"].numpy(), tensors["obs_high"].numpy(),
                   version=int(meta.get("version", 0)), seed=seed)

    @classmethod
    def from_checkpoint(cls, directory: str | Path, seed: int = 0, key: bytes | None = None) -> ActorPolicy:
        """Load the policy of an agent checkpoint written by ``KLSAC.save``.

        Args:
            key: signing key: refuse the checkpoint unless its manifest's HMAC verifies.

        Raises:
            CheckpointError: missing, corrupted or (with ``key``) unsigned / wrongly signed.
        """
        data = read_checkpoint(directory, [POLICY_FILE], key=key)[POLICY_FILE]
        try:
            return cls.from_state_bytes(data, seed=seed)
        except ValueError as err:
            raise CheckpointError(f"checkpoint {directory}: {POLICY_FILE}: {err}") from err


def export_policy(checkpoint: str | Path, directory: str | Path, provenance: dict[str, object]) -> Path:
    """Write an inference-only model directory: the policy of agent ``checkpoint`` (verified)
    plus ``provenance`` as JSON, atomically and with a SHA-256 manifest, so
    :meth:`ActorPolicy.from_checkpoint` (and ``policy_node checkpoint:=DIR``) load it.

    Raises:
        CheckpointError: ``checkpoint`` is missing or corrupted.
        ValueError: ``provenance`` is not JSON-serialisable.
    """
    data = read_checkpoint(checkpoint, [POLICY_FILE])[POLICY_FILE]
    ActorPolicy.from_state_bytes(data)  # refuse to ship bytes that do not load
    try:
        text = json.dumps(provenance, indent=1, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise ValueError(f"provenance: not JSON-serialisable ({err})") from err
    return write_checkpoint(directory, {POLICY_FILE: data, PROVENANCE_FILE: (text + "\n").encode("utf-8")})


def read_provenance(directory: str | Path) -> dict[str, object] | None:
    """The ``provenance.json`` of an exported model directory (hash-checked against its
    manifest), or None for a directory without one (an agent checkpoint of a training run).

    Raises:
        CheckpointError: the manifest is missing or corrupted, the file does not match it,
            or it is not a JSON object.
    """
    root = Path(directory)
    if not (root / PROVENANCE_FILE).is_file():
        return None
    data = read_checkpoint(root, [PROVENANCE_FILE])[PROVENANCE_FILE]
    try:
        value = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as err:
        raise CheckpointError(f"checkpoint {root}: {PROVENANCE_FILE} is not JSON ({err})") from err
    if not isinstance(value, dict):
        raise CheckpointError(f"checkpoint {root}: {PROVENANCE_FILE} must hold a JSON object")
    return value
