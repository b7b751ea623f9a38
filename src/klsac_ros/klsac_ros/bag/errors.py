"""Errors of the bag tools; each wraps a low-level error with the bag and what is wrong."""

from __future__ import annotations

__all__ = [
    "BagError",
    "BagNotFoundError",
    "BagCorruptError",
    "BagWriteError",
    "UnknownMessageTypeError",
    "MissingTopicError",
    "TaskMismatchError",
]


class BagError(Exception):
    """Base class of every error raised by ``klsac_ros.bag``."""


class BagNotFoundError(BagError):
    """The bag path does not exist or holds no rosbag2 storage file."""


class BagCorruptError(BagError):
    """The bag cannot be read completely (truncated, unfinalised or damaged).

    Attributes:
        readable: how many messages could still be read (``None`` if unknown).
        hint: what to do about it (e.g. run ``repair``).
    """

    def __init__(self, message: str, *, readable: int | None = None, hint: str = "") -> None:
        super().__init__(message + (f" ({hint})" if hint else ""))
        self.readable = readable
        self.hint = hint


class BagWriteError(BagError):
    """The bag cannot be created or written."""


class UnknownMessageTypeError(BagError):
    """A message type has no Python module here and no definition to decode it with."""


class MissingTopicError(BagError):
    """A topic a tool needs is not in the bag."""


class TaskMismatchError(BagError):
    """The bag was recorded for another task (state/action size or joint names differ)."""
