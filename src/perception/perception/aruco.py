"""ArUco marker detection that works with both OpenCV ArUco APIs.

* OpenCV >= 4.7 (the PyPI 4.8+/5.x wheels): ``cv2.aruco.ArucoDetector(dictionary, params)``
  and ``detector.detectMarkers(image)``; the legacy free functions are gone in 5.x.
* OpenCV <= 4.6 (Ubuntu 24.04's ``python3-opencv``, used by apt ROS Jazzy installs):
  ``cv2.aruco.Dictionary_get``, ``cv2.aruco.DetectorParameters_create`` and
  ``cv2.aruco.detectMarkers(image, dictionary, parameters=...)``.

The API is chosen by feature detection (:func:`select_aruco_api`), never by version string,
so builds that backport or drop either API are handled.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

__all__ = [
    "CORNER_REFINEMENTS",
    "ArucoMarkerDetector",
    "MarkerDetection",
    "resolve_dictionary_id",
    "select_aruco_api",
]

#: corner-refinement names accepted by :class:`ArucoMarkerDetector`
CORNER_REFINEMENTS = ("none", "subpix", "contour", "apriltag")


def select_aruco_api(aruco: Any) -> str:
    """``"detector"`` if ``aruco`` has the ArucoDetector class, ``"legacy"`` if it has the free
    ``detectMarkers`` function.

    Raises:
        RuntimeError: neither API is present (OpenCV built without the aruco module).
    """
    if hasattr(aruco, "ArucoDetector"):
        return "detector"
    if hasattr(aruco, "detectMarkers"):
        return "legacy"
    raise RuntimeError("cv2.aruco has neither ArucoDetector nor detectMarkers")


def resolve_dictionary_id(aruco: Any, dictionary: str | int) -> int:
    """Predefined dictionary constant from a name such as ``"DICT_4X4_50"`` (or an int).

    Raises:
        ValueError: unknown name.
    """
    if isinstance(dictionary, int):
        return dictionary
    name = dictionary.strip().upper()
    if not name.startswith("DICT_"):
        name = "DICT_" + name
    value = getattr(aruco, name, None)
    if not isinstance(value, int):
        raise ValueError(f"unknown ArUco dictionary {dictionary!r}")
    return value


@dataclass(frozen=True)
class MarkerDetection:
    """One detected marker: id and the 4 corners in pixels.

    ``corners`` is ``(4, 2)`` float64, in ArUco order: top-left, top-right, bottom-right,
    bottom-left of the marker as printed (clockwise in the image), pixel centres at integers.
    """

    marker_id: int
    corners: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        """Image of the marker centre: the intersection of the diagonals.

        Exact under perspective projection (the centroid of the corners is not).
        """
        p0, p1, p2, p3 = self.corners
        d1, d2 = p2 - p0, p3 - p1
        A = np.array([[d1[0], -d2[0]], [d1[1], -d2[1]]])
        if abs(np.linalg.det(A)) < 1e-9:
            return self.corners.mean(axis=0)
        s, _ = np.linalg.solve(A, p1 - p0)
        return p0 + s * d1

    @property
    def side_px(self) -> float:
        """Mean side length in pixels."""
        c = self.corners
        return float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))


class ArucoMarkerDetector:
    """Detect markers of one predefined dictionary with either OpenCV ArUco API.

    Args:
        dictionary: predefined dictionary name (``"DICT_4X4_50"``) or constant.
        corner_refinement: one of :data:`CORNER_REFINEMENTS`; ``"contour"`` (default) fits lines
            to the marker edges, which is the most accurate here for pose estimation.
        aruco: the ``cv2.aruco``-like module to use (tests pass a legacy-API shim); defaults to
            ``cv2.aruco``.

    Attributes:
        api: ``"detector"`` or ``"legacy"`` (see :func:`select_aruco_api`).
    """

    def __init__(
        self,
        dictionary: str | int = "DICT_4X4_50",
        corner_refinement: str = "contour",
        aruco: Any | None = None,
    ) -> None:
        self._aruco = cv2.aruco if aruco is None else aruco
        self.api = select_aruco_api(self._aruco)
        if corner_refinement not in CORNER_REFINEMENTS:
            raise ValueError(f"corner_refinement must be one of {CORNER_REFINEMENTS}")
        dict_id = resolve_dictionary_id(self._aruco, dictionary)
        a = self._aruco
        if hasattr(a, "getPredefinedDictionary"):
            self._dictionary = a.getPredefinedDictionary(dict_id)
        else:
            self._dictionary = a.Dictionary_get(dict_id)
        if hasattr(a, "DetectorParameters_create"):
            self._params = a.DetectorParameters_create()
        else:
            self._params = a.DetectorParameters()
        self._params.cornerRefinementMethod = getattr(a, "CORNER_REFINE_" + corner_refinement.upper())
        self._detector = a.ArucoDetector(self._dictionary, self._params) if self.api == "detector" else None

    def detect(self, image: np.ndarray) -> dict[int, MarkerDetection]:
        """Markers in a grey (H, W) or BGR (H, W, 3) uint8 image, keyed by id.

        If an id is seen more than once the largest instance is kept.
        """
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        if self._detector is not None:
            corners, ids, _ = self._detector.detectMarkers(grey)
        else:
            corners, ids, _ = self._aruco.detectMarkers(grey, self._dictionary, parameters=self._params)
        found: dict[int, MarkerDetection] = {}
        if ids is None:
            return found
        for c, i in zip(corners, np.asarray(ids).reshape(-1)):
            det = MarkerDetection(int(i), np.asarray(c, dtype=np.float64).reshape(4, 2))
            old = found.get(det.marker_id)
            if old is None or det.side_px > old.side_px:
                found[det.marker_id] = det
        return found
