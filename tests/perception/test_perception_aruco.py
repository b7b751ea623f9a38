"""Marker detection with both OpenCV ArUco APIs.

The legacy (OpenCV <= 4.6, Ubuntu 24.04) path is exercised through ``LegacyArucoShim``, an
object exposing only the legacy free-function API implemented on top of the installed
4.7+/5.x one: the code under test cannot tell it from the old module, so its legacy branch
runs. It is *not* a run against a real OpenCV 4.6 build.
"""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from perception_testutils import LegacyArucoShim

from perception.aruco import (
    ArucoMarkerDetector,
    MarkerDetection,
    resolve_dictionary_id,
    select_aruco_api,
)
from perception.synthetic import SyntheticScene, render


@pytest.fixture(scope="module")
def frame() -> tuple[SyntheticScene, np.ndarray]:
    scene = SyntheticScene()
    bgr, _ = render(scene)
    return scene, bgr


def test_feature_detection_selects_api() -> None:
    assert select_aruco_api(cv2.aruco) == "detector"
    assert select_aruco_api(LegacyArucoShim()) == "legacy"
    with pytest.raises(RuntimeError):
        select_aruco_api(SimpleNamespace())


def test_dictionary_names() -> None:
    assert resolve_dictionary_id(cv2.aruco, "DICT_4X4_50") == cv2.aruco.DICT_4X4_50
    assert resolve_dictionary_id(cv2.aruco, "6x6_250") == cv2.aruco.DICT_6X6_250
    assert resolve_dictionary_id(cv2.aruco, 3) == 3
    with pytest.raises(ValueError):
        resolve_dictionary_id(cv2.aruco, "DICT_9X9_1")


@pytest.mark.parametrize("api", ["detector", "legacy"])
@pytest.mark.parametrize("refine", ["contour", "subpix", "none"])
def test_both_apis_detect_same_markers(api: str, refine: str, frame: tuple[SyntheticScene, np.ndarray]) -> None:
    scene, bgr = frame
    shim = LegacyArucoShim() if api == "legacy" else None
    det = ArucoMarkerDetector("DICT_4X4_50", refine, aruco=shim)
    assert det.api == api
    found = det.detect(bgr)
    assert set(found) == {scene.object_marker_id, scene.calibration_marker_id}
    if shim is not None:
        assert shim.calls.count("detectMarkers") == 1 and "Dictionary_get" in shim.calls
        ref = ArucoMarkerDetector("DICT_4X4_50", refine).detect(bgr)
        for k in found:
            np.testing.assert_allclose(found[k].corners, ref[k].corners, atol=1e-6)


def test_corners_match_projection_and_order(frame: tuple[SyntheticScene, np.ndarray]) -> None:
    scene, bgr = frame
    found = ArucoMarkerDetector().detect(bgr)
    T_cb = np.linalg.inv(scene.T_base_camera)
    h = scene.calibration_marker_size / 2
    local = np.array([[-h, h, 0, 1], [h, h, 0, 1], [h, -h, 0, 1], [-h, -h, 0, 1]])
    pc = (T_cb @ scene.T_base_calibration_marker @ local.T)[:3]
    uv = (scene.K @ pc)[:2] / (scene.K @ pc)[2]
    det = found[scene.calibration_marker_id]
    err = np.linalg.norm(det.corners - uv.T, axis=1)
    # same order (TL, TR, BR, BL); contour refinement pulls corners ~0.5 px inwards, symmetrically
    assert err.max() < 1.2, err
    true_centre = MarkerDetection(0, uv.T).centre
    # edges parallel to the pixel grid are snapped to whole rows by the contour fit: <= 0.5 px
    assert np.linalg.norm(det.centre - true_centre) < 0.5


def test_grey_input_and_other_dictionary() -> None:
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)
    img = np.full((300, 300), 255, np.uint8)
    img[50:250, 50:250] = cv2.aruco.generateImageMarker(d, 42, 200)
    assert set(ArucoMarkerDetector("DICT_6X6_250").detect(img)) == {42}
    assert ArucoMarkerDetector("DICT_4X4_50").detect(img) == {}


def test_no_marker_returns_empty() -> None:
    assert ArucoMarkerDetector().detect(np.full((48, 64, 3), 128, np.uint8)) == {}


def test_centre_is_diagonal_intersection() -> None:
    corners = np.array([[0.0, 0.0], [10.0, 0.0], [8.0, 6.0], [2.0, 6.0]])  # trapezoid
    c = MarkerDetection(0, corners).centre
    assert c == pytest.approx([5.0, 3.75])  # intersection of diagonals, not the centroid (5, 3)
    assert MarkerDetection(0, corners).side_px == pytest.approx((10 + np.hypot(2, 6) * 2 + 6) / 4)


def test_bad_corner_refinement_name() -> None:
    with pytest.raises(ValueError):
        ArucoMarkerDetector(corner_refinement="magic")
