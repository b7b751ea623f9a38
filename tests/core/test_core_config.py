"""Config: Table 2 defaults, YAML loading, validation errors naming the field."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from klsac_core.config import KLSACConfig, config_from_dict, config_to_dict, load_config

REPO = Path(__file__).resolve().parents[2]


def test_defaults_follow_table2() -> None:
    cfg = KLSACConfig()
    assert cfg.critic.gamma == 0.99
    assert cfg.critic.batch_size == 256
    assert cfg.actor.batch_size == 256
    assert cfg.actor.update_delay == 10
    assert cfg.actor.lr == 3e-4
    assert cfg.actor.hidden_sizes == (128, 256, 256)  # Table 1


def test_repository_configs_load() -> None:
    cfg = load_config(REPO / "config" / "klsac.yaml")
    assert isinstance(cfg, KLSACConfig)
    paper = load_config(REPO / "config" / "klsac_paper.yaml")
    # the paper file keeps Table 2: gamma 0.99, batch 256, actor delay 10, one batch per solve
    assert (paper.critic.gamma, paper.critic.batch_size, paper.actor.update_delay) == (0.99, 256, 10)
    assert paper.critic.data == "batch" and paper.actor.hidden_sizes == (128, 256, 256)


def test_round_trip_through_dict(tmp_path: Path) -> None:
    cfg = config_from_dict({"kernel": {"sigma": 2, "max_size": None}, "actor": {"hidden_sizes": [32, 32]}})
    assert cfg.kernel.sigma == 2.0 and isinstance(cfg.kernel.sigma, float)
    assert cfg.kernel.max_size is None
    assert cfg.actor.hidden_sizes == (32, 32)
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump({"klsac": config_to_dict(cfg)}))
    assert load_config(path) == cfg


def _write(tmp_path: Path, doc: object) -> Path:
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ({"kernel": {"sigmaa": 1.0}}, "kernel.sigmaa"),
        ({"critik": {}}, "klsac.critik"),
        ({"kernel": {"sigma": 0.0}}, "kernel.sigma"),
        ({"kernel": {"sigma": -1.0}}, "kernel.sigma"),
        ({"kernel": {"mu": 1.0}}, "kernel.mu"),
        ({"kernel": {"mu": 0.0}}, "kernel.mu"),
        ({"kernel": {"max_size": 0}}, "kernel.max_size"),
        ({"kernel": {"dictionary": "sometimes"}}, "kernel.dictionary"),
        ({"critic": {"gamma": 1.0}}, "critic.gamma"),
        ({"critic": {"gamma": "high"}}, "critic.gamma"),
        ({"critic": {"ridge": 0.0}}, "critic.ridge"),
        ({"critic": {"form": "magic"}}, "critic.form"),
        ({"critic": {"data": "all"}}, "critic.data"),
        ({"critic": {"tau": 0.0}}, "critic.tau"),
        ({"critic": {"batch_size": 2.5}}, "critic.batch_size"),
        ({"actor": {"lr": -1e-3}}, "actor.lr"),
        ({"actor": {"hidden_sizes": [128, 0]}}, "actor.hidden_sizes[1]"),
        ({"actor": {"update_delay": 0}}, "actor.update_delay"),
        ({"actor": {"auto_alpha": "yes"}}, "actor.auto_alpha"),
        ({"actor": {"log_std_min": 3.0}}, "actor.log_std_min"),
        ({"buffer": {"capacity": 0}}, "buffer.capacity"),
        ({"agent": {"warmup_steps": 0}}, "agent.warmup_steps"),
        ({"agent": {"warmup_policy": "expert"}}, "agent.warmup_policy"),
        ({"kernel": [1, 2]}, "kernel"),
    ],
)
def test_bad_yaml_names_the_field(tmp_path: Path, doc: dict, field: str) -> None:
    with pytest.raises(ValueError) as err:
        load_config(_write(tmp_path, {"klsac": doc}))
    assert str(err.value).startswith(field), str(err.value)


def test_missing_top_level_key(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="klsac"):
        load_config(_write(tmp_path, {"kernel": {}}))


def test_invalid_yaml_and_missing_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("klsac: {kernel: [")
    with pytest.raises(ValueError, match="invalid YAML"):
        load_config(bad)
    with pytest.raises(FileNotFoundError):
        load_config(tmp_path / "nope.yaml")


def test_merge_mappings_merges_nested_and_replaces_leaves() -> None:
    from klsac_core.config import merge_mappings

    base = {"a": {"x": 1, "y": [1, 2], "z": {"k": 1}}, "b": 2}
    got = merge_mappings(base, {"a": {"y": [3], "z": {"j": 2}}, "c": 3})
    assert got == {"a": {"x": 1, "y": [3], "z": {"k": 1, "j": 2}}, "b": 2, "c": 3}
    assert base == {"a": {"x": 1, "y": [1, 2], "z": {"k": 1}}, "b": 2}  # inputs untouched


def test_with_overrides_replaces_named_fields_only_and_validates() -> None:
    from klsac_core.config import KLSACConfig, with_overrides

    cfg = with_overrides(KLSACConfig(), {"critic": {"gamma": 0.5}, "actor": {"hidden_sizes": [8, 8]}})
    assert cfg.critic.gamma == 0.5 and tuple(cfg.actor.hidden_sizes) == (8, 8)
    assert cfg.critic.ridge == KLSACConfig().critic.ridge and cfg.kernel == KLSACConfig().kernel
    assert with_overrides(cfg, None) is cfg
    with pytest.raises(ValueError, match="critic.gama"):
        with_overrides(cfg, {"critic": {"gama": 0.5}})
    with pytest.raises(ValueError, match="klsac.critics"):
        with_overrides(cfg, {"critics": {}})
    with pytest.raises(ValueError, match="critic.gamma"):
        with_overrides(cfg, {"critic": {"gamma": 2.0}})
