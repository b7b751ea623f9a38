"""Asset files: the UR5 + RG2 URDF, the marker-cube OBJ and ArUco textures.

The URDF in ``ur5_sim_bridge/assets`` references the UR5 meshes of the
``example-robot-data`` wheel with ``package://example-robot-data/...`` URIs. pybullet only
resolves those relative to the URDF's own folder, so ``write_robot_urdf`` writes a copy with
absolute mesh paths into a scratch directory. ArUco textures are generated with OpenCV at
run time (marker ids and sizes are configurable).
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ASSET_DIR",
    "MARKER_CUBE_OBJ",
    "ROBOT_URDF",
    "aruco_dictionary",
    "example_robot_data_share",
    "marker_texture",
    "write_png",
    "write_robot_urdf",
]

ASSET_DIR = Path(__file__).resolve().parent.parent / "assets"
ROBOT_URDF = ASSET_DIR / "ur5_rg2.urdf"
MARKER_CUBE_OBJ = ASSET_DIR / "marker_cube.obj"
_PACKAGE_URI = "package://example-robot-data/"
#: Environment variable overriding where ``example-robot-data`` lives (its ``share`` dir).
SHARE_ENV = "EXAMPLE_ROBOT_DATA_SHARE"


def example_robot_data_share() -> Path:
    """The ``share`` folder holding ``example-robot-data/robots/ur_description``.

    Looks at ``$EXAMPLE_ROBOT_DATA_SHARE`` first, then ``<entry>/cmeel.prefix/share`` for
    every ``sys.path`` entry (where the cmeel wheel installs it).

    Raises:
        FileNotFoundError: the UR5 meshes were not found (``pip install example-robot-data``).
    """
    candidates: list[Path] = []
    if os.environ.get(SHARE_ENV):
        candidates.append(Path(os.environ[SHARE_ENV]))
    for entry in sys.path:
        if not entry:
            continue
        p = Path(entry)
        candidates += [p / "cmeel.prefix" / "share", p.parent.parent.parent / "share"]
    for c in candidates:
        if (c / "example-robot-data" / "robots" / "ur_description" / "meshes" / "ur5").is_dir():
            return c
    raise FileNotFoundError(
        "UR5 meshes of example-robot-data not found (pip install example-robot-data, or set "
        f"{SHARE_ENV} to the folder containing example-robot-data/)"
    )


def write_robot_urdf(out_dir: Path, arm_limit_constraints: bool = True) -> Path:
    """Write the robot URDF with absolute mesh paths into ``out_dir`` and return its path.

    Args:
        out_dir: where to write ``ur5_rg2.urdf``.
        arm_limit_constraints: keep the arm's position limits. ``False`` writes
            ``lower > upper`` for the six revolute joints, which makes pybullet skip its
            joint-limit constraints (~10 % of a physics step); the environment enforces the
            limits itself by clamping every joint target.
    """
    share = example_robot_data_share()
    text = ROBOT_URDF.read_text().replace(_PACKAGE_URI, str(share / "example-robot-data") + "/")
    if not arm_limit_constraints:
        text, n = re.subn(r'<limit lower="[-0-9.e]+" upper="[-0-9.e]+" (effort="[0-9.]+" velocity="3\.14)',
                          r'<limit lower="1" upper="-1" \1', text)
        if n != 6:
            raise RuntimeError(f"expected 6 arm joint limits in {ROBOT_URDF}, found {n}")
    path = Path(out_dir) / ROBOT_URDF.name
    path.write_text(text)
    return path


def aruco_dictionary(name: str):  # type: ignore[no-untyped-def]
    """``cv2.aruco`` predefined dictionary by name (e.g. ``"DICT_4X4_50"``)."""
    import cv2

    try:
        code = getattr(cv2.aruco, name)
    except AttributeError as err:
        raise ValueError(f"unknown ArUco dictionary {name!r}") from err
    return cv2.aruco.getPredefinedDictionary(code)


def marker_texture(
    dictionary: str,
    marker_id: int,
    marker_fraction: float,
    side_colour: tuple[int, int, int],
    cell_px: int = 24,
) -> NDArray[np.uint8]:
    """RGB texture atlas for ``assets/marker_cube.obj``.

    Left half: the face with the marker (black square = ``marker_fraction`` of the face,
    centred on a white margin); right half: ``side_colour`` for the other faces. Image rows
    run top to bottom, so the marker's top edge (OpenCV marker y axis) faces +y of the body.

    Raises:
        ValueError: bad dictionary name or a marker id outside the dictionary.
    """
    import cv2

    aruco = aruco_dictionary(dictionary)
    n_markers = aruco.bytesList.shape[0]
    if not 0 <= marker_id < n_markers:
        raise ValueError(f"marker id {marker_id} outside {dictionary} (0..{n_markers - 1})")
    cells = aruco.markerSize + 2
    marker_px = cells * cell_px
    face_px = int(round(marker_px / marker_fraction))
    face_px += (face_px - marker_px) % 2  # equal margins
    marker = cv2.aruco.generateImageMarker(aruco, marker_id, marker_px)
    face = np.full((face_px, face_px), 255, dtype=np.uint8)
    m0 = (face_px - marker_px) // 2
    face[m0 : m0 + marker_px, m0 : m0 + marker_px] = marker
    atlas = np.empty((face_px, 2 * face_px, 3), dtype=np.uint8)
    atlas[:, :face_px] = face[:, :, None]
    atlas[:, face_px:] = np.asarray(side_colour, dtype=np.uint8)
    return atlas


def write_png(path: Path, rgb: NDArray[np.uint8]) -> Path:
    """Write an RGB image as PNG (OpenCV wants BGR)."""
    import cv2

    if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[:, :, ::-1])):
        raise OSError(f"could not write {path}")
    return path
