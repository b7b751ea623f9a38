"""The adapter registry: which :class:`~klsac_bench.adapters.Adapter` runs an algorithm
spec. Its own module so that the base classes (``adapters``) and the implementations
(``klsac_adapter``, ``sb3_adapter``) import in one direction only: implementations ->
``adapters``, this module -> all of them."""

from __future__ import annotations

from klsac_bench.adapters import Adapter, EnvFactory, ReferenceAdapter
from klsac_bench.config import AlgoSpec

__all__ = ["make_adapter"]


def make_adapter(spec: AlgoSpec, make_env: EnvFactory, seed: int, max_steps: int) -> Adapter:
    """Instantiate the adapter for ``spec``.

    Raises:
        ValueError: for ``placeholder`` specs (they are never run).
    """
    if spec.kind == "sb3":
        from klsac_bench.sb3_adapter import SB3Adapter  # SB3 and torch load only when needed

        return SB3Adapter(spec, make_env, seed, max_steps)
    if spec.kind == "klsac":
        from klsac_bench.klsac_adapter import KLSACAdapter

        return KLSACAdapter(spec, make_env, seed, max_steps)
    if spec.kind in ("random", "expert"):
        return ReferenceAdapter(spec, make_env, seed, max_steps)
    raise ValueError(f"algorithm {spec.name!r} is a placeholder ({spec.note or 'not implemented'})")
