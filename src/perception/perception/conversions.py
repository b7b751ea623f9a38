"""Pure conversions between ``sensor_msgs`` fields and numpy (no cv_bridge, no rclpy).

The functions take the *fields* of ``sensor_msgs/Image`` and ``sensor_msgs/CameraInfo``
(or any object with those attributes), so they are unit-tested without a ROS graph.

Supported image encodings (names as in ``sensor_msgs/image_encodings.hpp``):

==========  ========  ==========  ==========================================
encoding    channels  dtype       use
==========  ========  ==========  ==========================================
``rgb8``    3         uint8       colour (realsense-ros default)
``bgr8``    3         uint8       colour (OpenCV order)
``mono8``   1         uint8       grey
``16UC1``   1         uint16      depth in millimetres (realsense-ros default)
``32FC1``   1         float32     depth in metres
==========  ========  ==========  ==========================================

Multi-byte pixels honour ``is_bigendian``; rows may be padded (``step > width * bpp``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from perception.errors import CameraInfoError, ConversionError, UnsupportedEncodingError

__all__ = [
    "ENCODINGS",
    "CameraIntrinsics",
    "ImageFields",
    "camera_info_to_intrinsics",
    "depth_to_metres",
    "fill_image_msg",
    "image_msg_to_numpy",
    "image_to_numpy",
    "k_to_matrix",
    "numpy_to_image_fields",
    "to_bgr",
    "to_grey",
]

#: encoding -> (channels, little-endian base dtype)
ENCODINGS: dict[str, tuple[int, np.dtype]] = {
    "rgb8": (3, np.dtype(np.uint8)),
    "bgr8": (3, np.dtype(np.uint8)),
    "mono8": (1, np.dtype(np.uint8)),
    "16UC1": (1, np.dtype(np.uint16)),
    "32FC1": (1, np.dtype(np.float32)),
}


def _layout(encoding: str) -> tuple[int, np.dtype]:
    try:
        return ENCODINGS[encoding]
    except KeyError:
        raise UnsupportedEncodingError(
            f"unsupported image encoding {encoding!r} (supported: {', '.join(ENCODINGS)})"
        ) from None


def image_to_numpy(
    data: Any,
    encoding: str,
    height: int,
    width: int,
    step: int,
    is_bigendian: bool | int = False,
) -> np.ndarray:
    """Turn ``sensor_msgs/Image`` fields into a C-contiguous, native-endian array.

    Args:
        data: the ``data`` field (bytes, bytearray, ``array.array('B')``, memoryview).
        encoding: one of :data:`ENCODINGS`.
        height, width: image size in pixels.
        step: row length in bytes (``>= width * channels * itemsize``; extra bytes are padding).
        is_bigendian: byte order of multi-byte pixels.

    Returns:
        ``(height, width, 3)`` for colour, ``(height, width)`` otherwise; a copy that does not
        alias the message buffer.

    Raises:
        UnsupportedEncodingError: unknown encoding.
        ConversionError: non-positive size, ``step`` too small, or ``data`` too short.
    """
    channels, base = _layout(encoding)
    height, width, step = int(height), int(width), int(step)
    if height <= 0 or width <= 0:
        raise ConversionError(f"image size must be positive, got {width}x{height}")
    row_bytes = width * channels * base.itemsize
    if step < row_bytes:
        raise ConversionError(f"step {step} < width*channels*itemsize = {row_bytes}")
    buf = np.frombuffer(memoryview(data).cast("B"), dtype=np.uint8)
    # The last row need not carry its padding.
    needed = step * (height - 1) + row_bytes
    if buf.size < needed:
        raise ConversionError(f"data has {buf.size} bytes, {width}x{height} step {step} needs {needed}")
    if buf.size >= step * height:
        rows = buf[: step * height].reshape(height, step)
    else:
        rows = np.lib.stride_tricks.as_strided(buf, shape=(height, step), strides=(step, 1))
    pixels = rows[:, :row_bytes]
    dtype = base.newbyteorder(">" if is_bigendian else "<") if base.itemsize > 1 else base
    shape = (height, width, channels) if channels > 1 else (height, width)
    out = pixels.copy().view(dtype).reshape(shape)  # copy: never alias the message buffer
    # ``base`` is native-endian: this byte-swaps only when the message order differs.
    return out.astype(base, copy=False)


def image_msg_to_numpy(msg: Any) -> np.ndarray:
    """:func:`image_to_numpy` on an object with ``sensor_msgs/Image`` attributes."""
    return image_to_numpy(msg.data, msg.encoding, msg.height, msg.width, msg.step, msg.is_bigendian)


@dataclass(frozen=True)
class ImageFields:
    """The pixel-describing fields of ``sensor_msgs/Image`` (header excluded)."""

    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: bytes


def numpy_to_image_fields(
    image: np.ndarray,
    encoding: str,
    is_bigendian: bool = False,
    step: int | None = None,
) -> ImageFields:
    """Pack an array into ``sensor_msgs/Image`` fields.

    Args:
        image: ``(H, W, 3)`` for rgb8/bgr8, ``(H, W)`` (or ``(H, W, 1)``) otherwise.
        encoding: one of :data:`ENCODINGS`; the array is cast to its dtype (no scaling).
        is_bigendian: write multi-byte pixels big-endian.
        step: row length in bytes; larger than the packed row length pads each row with zeros.

    Raises:
        UnsupportedEncodingError, ConversionError: bad encoding, shape or step.
    """
    channels, base = _layout(encoding)
    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] == 1 and channels == 1:
        arr = arr[:, :, 0]
    expected_ndim = 3 if channels > 1 else 2
    if arr.ndim != expected_ndim or (channels > 1 and arr.shape[2] != channels):
        raise ConversionError(f"array of shape {arr.shape} does not fit encoding {encoding!r}")
    height, width = int(arr.shape[0]), int(arr.shape[1])
    dtype = base.newbyteorder(">" if is_bigendian else "<") if base.itemsize > 1 else base
    packed = np.ascontiguousarray(arr.astype(dtype, copy=False)).view(np.uint8).reshape(height, -1)
    row_bytes = packed.shape[1]
    step = row_bytes if step is None else int(step)
    if step < row_bytes:
        raise ConversionError(f"step {step} < packed row length {row_bytes}")
    if step > row_bytes:
        padded = np.zeros((height, step), dtype=np.uint8)
        padded[:, :row_bytes] = packed
        packed = padded
    return ImageFields(height, width, encoding, int(bool(is_bigendian)), step, packed.tobytes())


def fill_image_msg(msg: Any, image: np.ndarray, encoding: str, is_bigendian: bool = False) -> Any:
    """Write :func:`numpy_to_image_fields` into an ``Image``-like ``msg`` (header untouched)."""
    f = numpy_to_image_fields(image, encoding, is_bigendian)
    msg.height, msg.width, msg.encoding = f.height, f.width, f.encoding
    msg.is_bigendian, msg.step, msg.data = f.is_bigendian, f.step, f.data
    return msg


def to_bgr(image: np.ndarray, encoding: str) -> np.ndarray:
    """Colour/grey image in OpenCV order: bgr8 as is, rgb8 channel-swapped, mono8 as is."""
    if encoding in ("bgr8", "mono8"):
        return image
    if encoding == "rgb8":
        return cv2.cvtColor(image, cv2.COLOR_RGB2BGR)  # ~30x faster than a numpy [..., ::-1] copy
    raise UnsupportedEncodingError(f"{encoding!r} is not a colour encoding (rgb8, bgr8, mono8)")


def to_grey(image: np.ndarray, encoding: str) -> np.ndarray:
    """Grey uint8 image for marker detection from rgb8, bgr8 or mono8 (one OpenCV call)."""
    if encoding == "mono8":
        return image
    if encoding == "rgb8":
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    if encoding == "bgr8":
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    raise UnsupportedEncodingError(f"{encoding!r} is not a colour encoding (rgb8, bgr8, mono8)")


def depth_to_metres(depth: np.ndarray, encoding: str, depth_scale: float = 0.001) -> np.ndarray:
    """Depth image to float32 metres along the optical axis; invalid pixels become NaN.

    Args:
        depth: array from :func:`image_to_numpy`.
        encoding: ``16UC1`` (integer units of ``depth_scale`` metres, 0 = no data) or ``32FC1``
            (metres; 0, NaN and inf = no data).
        depth_scale: metres per unit of a ``16UC1`` image (realsense-ros: 0.001).

    Raises:
        UnsupportedEncodingError: any other encoding.
    """
    if encoding == "16UC1":
        out = depth.astype(np.float32) * np.float32(depth_scale)
        out[depth == 0] = np.nan
        return out
    if encoding == "32FC1":
        out = depth.astype(np.float32, copy=True)
        out[~np.isfinite(out) | (out <= 0.0)] = np.nan
        return out
    raise UnsupportedEncodingError(f"{encoding!r} is not a depth encoding (16UC1, 32FC1)")


@dataclass(frozen=True)
class CameraIntrinsics:
    """Validated pinhole intrinsics from ``sensor_msgs/CameraInfo``."""

    K: np.ndarray  #: 3x3 camera matrix, float64
    D: np.ndarray = field(default_factory=lambda: np.zeros(5))  #: distortion coefficients
    width: int = 0
    height: int = 0
    distortion_model: str = ""


def k_to_matrix(k: Sequence[float], width: int = 0, height: int = 0) -> np.ndarray:
    """Row-major ``CameraInfo.k`` (9 numbers) to a validated 3x3 matrix.

    Raises:
        CameraInfoError: wrong length, non-finite entries, all zeros (the "uncalibrated"
            CameraInfo), non-positive focal lengths, a last row other than (0, 0, 1), or a
            principal point outside the image (when ``width``/``height`` are given).
    """
    values = np.asarray(list(k), dtype=np.float64)
    if values.size != 9:
        raise CameraInfoError(f"K must have 9 entries, got {values.size}")
    if not np.all(np.isfinite(values)):
        raise CameraInfoError("K contains NaN or inf")
    K = values.reshape(3, 3)
    if not np.any(K):
        raise CameraInfoError("K is all zeros (camera not calibrated)")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if fx <= 0.0 or fy <= 0.0:
        raise CameraInfoError(f"focal lengths must be positive, got fx={fx}, fy={fy}")
    if not (K[1, 0] == 0.0 and K[2, 0] == 0.0 and K[2, 1] == 0.0 and math.isclose(K[2, 2], 1.0)):
        raise CameraInfoError(f"K must have last row (0, 0, 1) and K[1,0] = 0, got {K.tolist()}")
    if width > 0 and height > 0 and not (0.0 <= cx < width and 0.0 <= cy < height):
        raise CameraInfoError(f"principal point ({cx}, {cy}) outside the {width}x{height} image")
    return K


def camera_info_to_intrinsics(msg: Any) -> CameraIntrinsics:
    """Validated :class:`CameraIntrinsics` from a ``CameraInfo``-like object.

    Uses ``k``, ``d``, ``width``, ``height`` and ``distortion_model``. An empty ``d`` means no
    distortion.

    Raises:
        CameraInfoError: see :func:`k_to_matrix`; also non-finite distortion coefficients.
    """
    width, height = int(msg.width), int(msg.height)
    K = k_to_matrix(msg.k, width, height)
    D = np.asarray(list(msg.d), dtype=np.float64)
    if D.size and not np.all(np.isfinite(D)):
        raise CameraInfoError("distortion coefficients contain NaN or inf")
    if D.size == 0:
        D = np.zeros(5)
    return CameraIntrinsics(K, D, width, height, str(msg.distortion_model))
