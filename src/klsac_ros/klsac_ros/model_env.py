"""The world a trained model runs in (issue 17): the EnvConfig state contract it records.

An exported model (``benchmarks/export_models.py``) records in its ``provenance.json``
(key ``env_config``) the :data:`ur5_sim_bridge.envs.config.STATE_CONTRACT` fields of its
training env: what its state holds (the measured joints or the set-point, the previous
increment) and what its action is added to. A node or a tool running it takes them from
there (:func:`model_env_config`), so ``policy_node checkpoint:=models/X`` needs no
``env_config`` for them, and refuses one that sets them otherwise. No ROS here.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from klsac_core.policy import read_provenance
from ur5_sim_bridge.envs.config import EnvConfig, with_state_contract

__all__ = ["model_env_config", "write_env_config"]


def model_env_config(checkpoint: str | Path, cfg: EnvConfig, given: str = "parameter 'env_config'") -> EnvConfig:
    """``cfg`` with the state contract of the model in ``checkpoint`` (unchanged for an
    agent checkpoint of a training run, which records none; a model exported before the
    contract was recorded was trained with the defaults').

    Raises:
        ValueError: ``cfg`` sets a contract field otherwise than the model was trained
            with (names the field, the model and ``given``).
        CheckpointError: the provenance does not match the model's manifest.
    """
    provenance = read_provenance(checkpoint)
    if provenance is None:
        return cfg
    contract = provenance.get("env_config")
    if contract is not None and not isinstance(contract, dict):
        raise ValueError(f"model {checkpoint}: provenance.json 'env_config' must be a mapping, got {contract!r}")
    return with_state_contract(cfg, contract, source=f"model {checkpoint}", given=given)


def write_env_config(cfg: EnvConfig, path: str | Path) -> Path:
    """Write ``cfg`` as an EnvConfig YAML (``load_env_config`` reads it back), atomically."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(yaml.safe_dump(cfg.to_dict(), sort_keys=True), encoding="utf-8")
    tmp.replace(out)
    return out
