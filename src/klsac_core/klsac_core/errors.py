"""Exceptions of the KLSAC core."""

from __future__ import annotations

__all__ = ["CheckpointError"]


class CheckpointError(RuntimeError):
    """A checkpoint is missing, incomplete, corrupted or incompatible.

    The message names the checkpoint directory or file and what is wrong with it.
    """
