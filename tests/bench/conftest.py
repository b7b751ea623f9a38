"""Fixtures of the benchmark tests."""

from __future__ import annotations

from pathlib import Path

import pytest
from bench_helpers import dev_config

from klsac_bench.config import BenchConfig


@pytest.fixture
def dev_cfg(tmp_path: Path) -> BenchConfig:
    return dev_config(tmp_path)
