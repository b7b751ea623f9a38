"""Node parameters: one :class:`ParamSpec` per parameter, declared with descriptors.

Every node keeps its parameter table next to its code (a tuple of ``ParamSpec``) and
declares it with :func:`declare_parameters`; tests compare ``config/*.yaml`` against the
tables without spinning a graph.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["ParamSpec", "check_choices", "declare_parameters", "parameter_descriptor"]


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter: default, description, optional (min, max) range and choices,
    read-only flag (read at start; ``False``: the node takes changes at runtime)."""

    name: str
    default: Any
    description: str
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = True


def check_choices(specs: Iterable[ParamSpec], values: Mapping[str, Any]) -> None:
    """Raise ValueError naming the parameter for a value outside its ``choices``."""
    for spec in specs:
        if spec.choices and values[spec.name] not in spec.choices:
            raise ValueError(f"parameter {spec.name}={values[spec.name]!r} not in {spec.choices}")


def parameter_descriptor(spec: ParamSpec) -> Any:
    """``rcl_interfaces/ParameterDescriptor`` of ``spec`` (range as integer or float range)."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    d = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    if spec.range is not None:
        lo, hi = spec.range
        if isinstance(spec.default, int) and not isinstance(spec.default, bool):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    return d


def declare_parameters(node: Any, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare ``specs`` on an rclpy node and return their values (choices checked)."""
    specs = tuple(specs)
    values = {spec.name: node.declare_parameter(spec.name, spec.default, parameter_descriptor(spec)).value
              for spec in specs}
    check_choices(specs, values)
    return values
