"""Exceptions raised by the perception library.

Every public function raises a subclass of :class:`PerceptionError`, so the node can catch
one type and keep running; the subclass tells which input condition failed.
"""

from __future__ import annotations

__all__ = [
    "CameraInfoError",
    "ConversionError",
    "DepthUnavailableError",
    "MarkerNotFoundError",
    "NotCalibratedError",
    "PerceptionError",
    "UnsupportedEncodingError",
]


class PerceptionError(Exception):
    """Base class of all perception errors."""


class ConversionError(PerceptionError):
    """An image message cannot be turned into an array (bad sizes, short data)."""


class UnsupportedEncodingError(ConversionError):
    """The image encoding is not one of the supported ones."""


class CameraInfoError(PerceptionError):
    """CameraInfo intrinsics are missing or invalid (NaN, zeros, non-positive focal length)."""


class DepthUnavailableError(PerceptionError):
    """Too few valid depth pixels at the marker to measure its range."""


class MarkerNotFoundError(PerceptionError):
    """The requested marker id is not in the image."""


class NotCalibratedError(PerceptionError):
    """No camera extrinsic is available yet."""
