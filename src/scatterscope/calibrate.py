"""Rectification from a checkerboard: the homography from raw camera pixels onto the medium grid.

A board of ``cols x rows`` squares of ``square_mm`` lies flat at the light
sheet's height. OpenCV's ``findChessboardCornersSB`` finds its inner
corners to sub-pixel accuracy; a least-squares homography takes them to
their places on a grid of ``pixel_mm`` pixels covering the board's outline
(origin at its outer corner nearest the raw image's top left), widened by
``margin_mm`` on every side. Coordinates are continuous on both sides, pixel
``(x, y)`` covering ``[x, x + 1) x [y, y + 1)`` (OpenCV's corners are shifted
by half a pixel to it). The result is ``capture.toml``'s ``[camera.rectify]``,
and the board's outline on the grid, the tank's walls, its ``medium.region``.

The camera's pose comes from a pinhole fit of the same corners (OpenCV's
``calibrateCamera`` on the one view: the focal length and the pose, the
principal point at the image's centre, square pixels, no distortion):
its centre on the grid's axes, ``camera_mm`` (mm from the grid's origin,
and its height above the board). A board square to the camera does not
fix the focal length against the distance, and a board tilted 10 degrees
fixes it to about 12 % (the distance with it; the direction to about a
degree): the pose is left out where the focal length's sd passes 25 % or
the tilt is under 5 degrees, and is found from the pose alone with the
lens' focal length (``focal_px``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Calibration", "CalibrationError", "find_rectification", "camera_centre", "MAX_RMS_PX"]

MAX_RMS_PX = 0.5  # RMS, raw px: 3 to 5 times the detector's own error on a clean board; beyond it, lens distortion or a board not flat
MAX_FOCAL_SPREAD = 0.25  # the pinhole fit's sd of the focal length over it, above which the pose is not given
MIN_TILT_DEG = 5.0  # the fitted optical axis' tilt from the board's normal below which the focal length is not fitted


class CalibrationError(ValueError):
    """No board of the given size, or one the homography cannot fit; the message says which."""


@dataclass(frozen=True)
class Calibration:
    """The homography ``matrix`` (raw px to grid px), the grid ``size`` (width, height), the reprojection error, and
    ``region``: the grid pixels inside the board's outline, which lies on the tank's walls (``[x0, y0, x1, y1]``)."""

    matrix: np.ndarray
    size: tuple[int, int]
    pixel_mm: float
    corners: np.ndarray  # detected inner corners, raw px, (n, 2)
    rms_px: float
    worst_px: float
    region: tuple[int, int, int, int]
    camera_mm: tuple | None = None  # the camera's centre: mm on the grid's axes, and above the board; None: not found
    focal_spread: float = math.inf  # the pinhole fit's sd of the focal length over it

    def table(self):
        """``[camera]`` with its pixel size and the ``[camera.rectify]`` table (the camera's centre when the pinhole
        fit found it), and ``[medium]`` with the region, for ``capture.toml``."""
        from .capture._corrections import Rectify

        centre = None if self.camera_mm is None else tuple(round(v, 4) for v in self.camera_mm)
        rectify = Rectify(tuple(map(tuple, self.matrix.tolist())), tuple(self.size), centre).table()
        return {"camera": {"pixel_size_mm": self.pixel_mm, "rectify": rectify}, "medium": {"region": list(self.region)}}


def _eight_bit(image):
    """A grey uint8 view of an image for the detector, its range stretched."""
    grey = np.asarray(image, np.float64)
    if grey.ndim == 3:
        grey = grey.mean(axis=2)
    lo, hi = np.percentile(grey, [0.5, 99.5])
    return np.clip(np.rint(255 * (grey - lo) / max(hi - lo, 1e-12)), 0, 255).astype(np.uint8)


def _detect(grey, board):
    import cv2

    flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    found, corners = cv2.findChessboardCornersSB(grey, (board[0] - 1, board[1] - 1), flags=flags)
    return corners.reshape(board[1] - 1, board[0] - 1, 2) + 0.5 if found else None


def _other_board(grey, board):
    """A board of a size near the given one that the detector does find, or ``None``."""
    cols, rows = board
    for c, r in sorted({(c, r) for c in range(max(cols - 2, 3), cols + 3) for r in range(max(rows - 2, 3), rows + 3)}
                       - {board}, key=lambda cr: abs(cr[0] - cols) + abs(cr[1] - rows)):
        if _detect(grey, (c, r)) is not None:
            return c, r
    return None


def find_rectification(image, board, square_mm, pixel_mm, margin_mm=0.0, focal_px=None):
    """The ``Calibration`` of a checkerboard image.

    Parameters
    ----------
    image : ndarray
        The raw camera image of the board, grey or RGB, any sample type.
    board : (int, int)
        Squares across and down, as a person counts them (at least 3 x 3).
    square_mm, pixel_mm, margin_mm : float
        Side of a square, side of a grid pixel, and the margin around the board, mm.
    focal_px : float, optional
        The lens' focal length in raw pixels, if known; the pinhole fit finds it otherwise (``camera_centre``).

    Raises
    ------
    CalibrationError
    """
    grey = _eight_bit(image)
    corners = _detect(grey, board)
    if corners is None:
        other = _other_board(grey, board)
        if other is not None:
            raise CalibrationError(f"no {board[0]}x{board[1]} board found, but a {other[0]}x{other[1]} one is: "
                                   "count the squares again (--board)")
        raise CalibrationError(f"no {board[0]}x{board[1]} checkerboard found in the image")
    if corners[0, 0].sum() > corners[-1, -1].sum():  # the detector's order may run from either end: the top left first
        corners = corners[::-1, ::-1]
    j, i = np.mgrid[1:board[1], 1:board[0]]
    grid = np.stack([(i * square_mm + margin_mm) / pixel_mm, (j * square_mm + margin_mm) / pixel_mm], axis=-1).reshape(-1, 2)
    raw = corners.reshape(-1, 2)
    import cv2

    matrix, _ = cv2.findHomography(raw, grid, 0)
    if matrix is None:
        raise CalibrationError("the detected corners admit no homography (degenerate board)")
    matrix = matrix / matrix[2, 2]
    back = np.linalg.inv(matrix) @ np.vstack([grid.T, np.ones(len(grid))])
    error = np.hypot(*(back[:2] / back[2] - raw.T))
    rms, worst = float(np.sqrt(np.mean(error ** 2))), float(error.max())
    if rms > MAX_RMS_PX:
        raise CalibrationError(f"reprojection error {rms:.2f} px RMS (worst {worst:.2f} px) is beyond {MAX_RMS_PX:g} px: "
                               "the lens distorts or the board is not flat; a homography cannot rectify it")
    size = (math.ceil((board[0] * square_mm + 2 * margin_mm) / pixel_mm), math.ceil((board[1] * square_mm + 2 * margin_mm) / pixel_mm))
    start = math.ceil(margin_mm / pixel_mm - 1e-9)  # whole pixels inside the outline
    region = (start, start, math.floor((margin_mm + board[0] * square_mm) / pixel_mm + 1e-9),
              math.floor((margin_mm + board[1] * square_mm) / pixel_mm + 1e-9))
    centre, spread = camera_centre(raw, grid * pixel_mm, image.shape[:2], focal_px)
    return Calibration(matrix, size, float(pixel_mm), raw, rms, worst, region, centre if spread <= MAX_FOCAL_SPREAD else None,
                       spread)


def camera_centre(raw, board_mm, shape, focal_px=None):
    """The pinhole's centre from board points ``board_mm`` ``(n, 2)`` (mm, on the grid's axes, the board's plane)
    seen at ``raw`` ``(n, 2)`` (continuous raw px) in an image of ``shape`` (rows, cols): ``((x, y, height), the
    focal length's sd over it)``, the height above the board on the side it faces the camera, mm; ``(None, inf)``
    where the fit finds none. With ``focal_px`` (the lens' focal length in raw pixels) the pose alone is fitted
    (``solvePnP``, sd 0); without, the focal length with it (``calibrateCameraExtended``), which a board square to
    the camera leaves free (the fit then shrinks it toward 0 or runs it off: below a quarter of the image's size, or
    the optical axis within ``MIN_TILT_DEG`` of the board's normal, it is refused)."""
    import cv2

    rows, cols = shape
    size = max(rows, cols)
    points = np.hstack([board_mm, np.zeros((len(board_mm), 1))]).astype(np.float32)
    seen = (raw - 0.5).astype(np.float32)  # OpenCV's pixel centres are whole numbers
    lens = np.array([[focal_px or size, 0.0, cols / 2], [0.0, focal_px or size, rows / 2], [0.0, 0.0, 1.0]])
    try:
        if focal_px:
            _, rvec, tvec = cv2.solvePnP(points, seen, lens, None)
            spread = 0.0
        else:
            flags = (cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_PRINCIPAL_POINT | cv2.CALIB_FIX_ASPECT_RATIO
                     | cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3)
            _, lens, _, rvecs, tvecs, sd, _, _ = cv2.calibrateCameraExtended([points], [seen], (cols, rows), lens, None,
                                                                              flags=flags)
            rvec, tvec = rvecs[0], tvecs[0]
            spread = float(max(sd.ravel()[:2]) / lens[0, 0]) if lens[0, 0] >= size / 4 else math.inf
    except cv2.error:
        return None, math.inf
    turn = cv2.Rodrigues(rvec)[0]
    if not focal_px and math.degrees(math.acos(min(abs(turn[2, 2]), 1.0))) < MIN_TILT_DEG:
        spread = math.inf  # the sd of a fit that cannot tell the focal length is no guide there (1e-5 seen)
    centre = -turn.T @ np.asarray(tvec).ravel()  # in the board's frame: x, y on the grid's axes, z = x cross y
    height = -centre[2]  # the grid's y runs down the image: x cross y points away from the camera looking down
    if not (height > 0 and np.isfinite(centre).all() and np.isfinite(spread)):
        return None, math.inf
    return (float(centre[0]), float(centre[1]), float(height)), spread
