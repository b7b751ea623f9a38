"""sensor_msgs/Image and CameraInfo fields <-> numpy (no cv_bridge, no ROS graph)."""

from __future__ import annotations

import array
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from perception.conversions import (
    ENCODINGS,
    camera_info_to_intrinsics,
    depth_to_metres,
    fill_image_msg,
    image_msg_to_numpy,
    image_to_numpy,
    k_to_matrix,
    numpy_to_image_fields,
    to_bgr,
    to_grey,
)
from perception.errors import CameraInfoError, ConversionError, UnsupportedEncodingError

K_OK = [615.0, 0.0, 319.5, 0.0, 615.0, 239.5, 0.0, 0.0, 1.0]


def _sample(encoding: str, h: int = 5, w: int = 7) -> np.ndarray:
    channels, dtype = ENCODINGS[encoding]
    rng = np.random.default_rng(3)
    shape = (h, w, channels) if channels > 1 else (h, w)
    if dtype == np.float32:
        return rng.uniform(0.1, 10.0, shape).astype(np.float32)
    return rng.integers(0, np.iinfo(dtype).max, shape, endpoint=True).astype(dtype)


@pytest.mark.parametrize("encoding", sorted(ENCODINGS))
@pytest.mark.parametrize("big", [False, True])
@pytest.mark.parametrize("pad", [0, 3, 16])
def test_round_trip_all_encodings_endianness_and_padding(encoding: str, big: bool, pad: int) -> None:
    img = _sample(encoding)
    row = img.shape[1] * ENCODINGS[encoding][0] * img.dtype.itemsize
    f = numpy_to_image_fields(img, encoding, is_bigendian=big, step=row + pad)
    assert f.step == row + pad and len(f.data) == f.step * f.height
    out = image_to_numpy(f.data, f.encoding, f.height, f.width, f.step, f.is_bigendian)
    assert out.dtype == img.dtype and out.dtype.isnative
    assert out.flags.c_contiguous
    np.testing.assert_array_equal(out, img)


@pytest.mark.parametrize("big", [False, True])
def test_16uc1_hand_packed_bytes_with_padding(big: bool) -> None:
    # 2x2 image, values 1, 258, 513, 65535, each row padded with 2 junk bytes
    fmt = ">H" if big else "<H"
    rows = [struct.pack(fmt, 1) + struct.pack(fmt, 258) + b"\xaa\xbb",
            struct.pack(fmt, 513) + struct.pack(fmt, 65535) + b"\xcc\xdd"]
    data = array.array("B", b"".join(rows))  # rclpy's type for uint8[]
    out = image_to_numpy(data, "16UC1", 2, 2, 6, int(big))
    np.testing.assert_array_equal(out, [[1, 258], [513, 65535]])


@pytest.mark.parametrize("big", [False, True])
def test_32fc1_hand_packed_bytes(big: bool) -> None:
    fmt = ">f" if big else "<f"
    data = b"".join(struct.pack(fmt, v) for v in (0.5, float("nan"), 2.25, 0.0))
    out = image_to_numpy(data, "32FC1", 2, 2, 8, big)
    assert out[0, 0] == 0.5 and np.isnan(out[0, 1]) and out[1, 0] == 2.25 and out[1, 1] == 0.0


def test_last_row_without_padding_is_accepted() -> None:
    img = _sample("rgb8", 3, 4)
    f = numpy_to_image_fields(img, "rgb8", step=16)
    out = image_to_numpy(f.data[: 16 * 2 + 12], "rgb8", 3, 4, 16)
    np.testing.assert_array_equal(out, img)


def test_result_does_not_alias_message_buffer() -> None:
    buf = bytearray(numpy_to_image_fields(_sample("mono8"), "mono8").data)
    out = image_to_numpy(buf, "mono8", 5, 7, 7)
    before = out.copy()
    buf[:] = b"\x00" * len(buf)
    np.testing.assert_array_equal(out, before)


def test_msg_helpers_round_trip() -> None:
    msg = SimpleNamespace()
    img = _sample("bgr8")
    fill_image_msg(msg, img, "bgr8")
    np.testing.assert_array_equal(image_msg_to_numpy(msg), img)


@pytest.mark.parametrize("encoding", ["rgba8", "yuv422", "8UC3", "", "16UC3"])
def test_unsupported_encoding(encoding: str) -> None:
    with pytest.raises(UnsupportedEncodingError):
        image_to_numpy(b"\x00" * 100, encoding, 2, 2, 8)


@pytest.mark.parametrize(
    ("h", "w", "step", "n"),
    [(0, 2, 6, 0), (2, 0, 6, 12), (2, 2, 5, 12), (2, 2, 6, 11), (-1, 2, 6, 12)],
)
def test_malformed_sizes(h: int, w: int, step: int, n: int) -> None:
    with pytest.raises(ConversionError):
        image_to_numpy(b"\x00" * n, "rgb8", h, w, step)


def test_pack_rejects_bad_shape_and_step() -> None:
    with pytest.raises(ConversionError):
        numpy_to_image_fields(np.zeros((4, 4)), "rgb8")
    with pytest.raises(ConversionError):
        numpy_to_image_fields(np.zeros((4, 4), np.uint8), "mono8", step=3)


def test_to_bgr() -> None:
    rgb = _sample("rgb8")
    np.testing.assert_array_equal(to_bgr(rgb, "rgb8"), rgb[:, :, ::-1])
    np.testing.assert_array_equal(to_bgr(rgb, "bgr8"), rgb)
    with pytest.raises(UnsupportedEncodingError):
        to_bgr(np.zeros((2, 2), np.uint16), "16UC1")


def test_to_grey() -> None:
    rgb = _sample("rgb8")
    g = to_grey(rgb, "rgb8")
    assert g.shape == rgb.shape[:2] and g.dtype == np.uint8
    np.testing.assert_array_equal(g, to_grey(np.ascontiguousarray(rgb[:, :, ::-1]), "bgr8"))
    ref = np.round(rgb @ np.array([0.299, 0.587, 0.114]))
    assert np.abs(g.astype(float) - ref).max() <= 1.0
    mono = _sample("mono8")
    assert to_grey(mono, "mono8") is mono
    with pytest.raises(UnsupportedEncodingError):
        to_grey(np.zeros((2, 2), np.float32), "32FC1")


def test_depth_to_metres() -> None:
    mm = np.array([[0, 1000], [523, 65535]], np.uint16)
    m = depth_to_metres(mm, "16UC1")
    assert np.isnan(m[0, 0]) and m[0, 1] == pytest.approx(1.0) and m[1, 0] == pytest.approx(0.523)
    f = np.array([[0.0, np.nan], [np.inf, 0.75]], np.float32)
    m = depth_to_metres(f, "32FC1")
    assert np.isnan(m[:1]).all() and np.isnan(m[1, 0]) and m[1, 1] == pytest.approx(0.75)
    with pytest.raises(UnsupportedEncodingError):
        depth_to_metres(mm, "mono8")


def _info(k: list[float], d: list[float] | None = None, w: int = 640, h: int = 480) -> SimpleNamespace:
    return SimpleNamespace(k=k, d=[0.0] * 5 if d is None else d, width=w, height=h, distortion_model="plumb_bob")


def test_camera_info_ok() -> None:
    intr = camera_info_to_intrinsics(_info(K_OK, d=[]))
    np.testing.assert_array_equal(intr.K, np.array(K_OK).reshape(3, 3))
    assert intr.D.shape == (5,) and not intr.D.any() and (intr.width, intr.height) == (640, 480)


@pytest.mark.parametrize(
    "k",
    [
        [0.0] * 9,  # the "uncalibrated" CameraInfo
        [float("nan")] + K_OK[1:],
        K_OK[:4] + [float("inf")] + K_OK[5:],
        [-615.0] + K_OK[1:],
        K_OK[:4] + [0.0] + K_OK[5:],
        K_OK[:8] + [0.0],
        K_OK[:8],
        K_OK[:2] + [700.0] + K_OK[3:],  # cx outside the image
    ],
    ids=["zeros", "nan", "inf", "neg_fx", "zero_fy", "bad_last_row", "short", "cx_outside"],
)
def test_camera_info_invalid(k: list[float]) -> None:
    with pytest.raises(CameraInfoError):
        camera_info_to_intrinsics(_info(k))


def test_camera_info_nan_distortion() -> None:
    with pytest.raises(CameraInfoError):
        camera_info_to_intrinsics(_info(K_OK, d=[0.0, float("nan"), 0.0, 0.0, 0.0]))


def test_k_to_matrix_without_size_skips_principal_point_check() -> None:
    assert k_to_matrix(K_OK[:2] + [700.0] + K_OK[3:])[0, 2] == 700.0
