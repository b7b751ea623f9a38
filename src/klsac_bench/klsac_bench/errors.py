"""Errors of the benchmark harness."""

from __future__ import annotations

__all__ = ["BenchConfigError", "BenchError", "RunLogError"]


class BenchError(Exception):
    """Base class of every benchmark error."""


class BenchConfigError(BenchError, ValueError):
    """Invalid benchmark configuration; the message starts with the dotted key."""


class RunLogError(BenchError):
    """A run directory (episode log or checkpoint) is unreadable or inconsistent."""
