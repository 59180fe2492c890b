"""Finding each board type in a grey image: chessboards (in regions), circle grids, ChArUco, ArUco grids.

Each ``detect_*`` function returns ``(found, ids, uv, refined)`` in the corner ids of
:mod:`rwhe.vision.board_geometry`; :func:`rwhe.vision.detection.detect` picks the one for the board.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from rwhe.vision.board_geometry import opencv_board
from rwhe.vision.symmetry import canonical_grid

# Chessboards: OpenCV's sector-based detector with CALIB_CB_ACCURACY gives the best corners on real
# images (docs/benchmarks.md: a cornerSubPix polish makes real fits worse), but it costs ~160 ms on a
# 640x480 image, most of it searching the whole (up-sampled) image.  "region" accuracy finds the board
# first with a cheap locator (the classic detector on the image at half resolution, see
# locate_chessboard), then runs the accurate detector on the board's region only (the board's
# bounding box grown by REGION_MARGIN_SQUARES squares, at least REGION_MARGIN_MIN_PX pixels).  Its
# corners differ from the whole-image run by about 0.02 px, as much as the whole-image run moves when
# the image is shifted by one pixel (bench/detection.py accuracy).  "full" is the whole-image search alone.
ACCURACY_MODES = ("region", "full")
REGION_MARGIN_SQUARES = 2.5
REGION_MARGIN_MIN_PX = 24


def locate_chessboard(img, size):
    """Rough corners of the board (any order), or None.  On the image at half resolution: first the
    classic detector (2-50 ms; 8 ms on a Tabb image against 35 ms for the sector detector), then the
    sector detector without the accuracy flag; at full resolution the sector detector alone.  The
    classic detector only ever sees the half-resolution image: at full resolution on noisy images it
    can take seconds and still fail (about 4 s a 1280x960 render with noise sigma 65), while the
    half-resolution image has a quarter of the noise (pyrDown's Gaussian) and took at most 38 ms there
    (docs/benchmarks.md, "Detection, fourth part")."""
    if min(img.shape) >= 240:
        half = cv2.pyrDown(img)
        ok, pts = cv2.findChessboardCorners(half, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                            | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not ok:
            ok, pts = cv2.findChessboardCornersSB(half, size, flags=0)
        if ok:
            return np.asarray(pts, dtype=float).reshape(-1, 2) * 2.0 + 0.5   # pyrDown pixel centres
    ok, pts = cv2.findChessboardCornersSB(img, size, flags=0)
    return np.asarray(pts, dtype=float).reshape(-1, 2) if ok else None


def chessboard_in_region(img, size, rough):
    """CALIB_CB_ACCURACY corners on the region around ``rough`` corners, in full-image pixels, or None."""
    d2 = np.sum((rough[:, None, :] - rough[None, :, :]) ** 2, axis=2)
    np.fill_diagonal(d2, np.inf)
    spacing = float(np.sqrt(np.median(d2.min(axis=1))))       # nearest-neighbour corner distance
    margin = max(REGION_MARGIN_MIN_PX, REGION_MARGIN_SQUARES * spacing)
    h, w = img.shape
    lo = np.maximum(np.floor(rough.min(axis=0) - margin), 0).astype(int)
    hi = np.minimum(np.ceil(rough.max(axis=0) + margin) + 1, (w, h)).astype(int)
    (x0, y0), (x1, y1) = lo, hi
    if x1 - x0 >= 0.8 * w and y1 - y0 >= 0.8 * h:       # the region is nearly the image: search it all
        return None
    ok, pts = cv2.findChessboardCornersSB(np.ascontiguousarray(img[y0:y1, x0:x1]), size,
                                          flags=cv2.CALIB_CB_ACCURACY)
    return np.asarray(pts, dtype=float).reshape(-1, 2) + (x0, y0) if ok else None


def detect_chessboard(img, board, accuracy="region"):
    """Chessboard corners in ``img`` (8-bit grey) as ``(found, ids, uv, refined)``, in the canonical
    order of :func:`rwhe.vision.symmetry.canonical_grid`; ``accuracy``: see ``ACCURACY_MODES``."""
    size = (board.cols, board.rows)
    pts = None
    if accuracy == "region":
        rough = locate_chessboard(img, size)
        if rough is not None:
            pts = chessboard_in_region(img, size, rough)
    if pts is None:
        ok, pts = cv2.findChessboardCornersSB(img, size, flags=cv2.CALIB_CB_ACCURACY)
        if not ok:
            ok, pts = cv2.findChessboardCornersSB(img, size, flags=cv2.CALIB_CB_ACCURACY
                                                  | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE)
        if not ok:
            ok, pts = cv2.findChessboardCorners(img, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                                | cv2.CALIB_CB_NORMALIZE_IMAGE)
            if not ok:
                return False, None, None, False
            pts = cv2.cornerSubPix(img, pts.astype(np.float32), (5, 5), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3))
    uv = canonical_grid(np.asarray(pts, dtype=float).reshape(-1, 2), board.cols, board.rows)
    return True, np.arange(board.cols * board.rows), uv, True


def detect_circles(img, board):
    """Circle-grid centres in ``img`` as ``(found, ids, uv, refined)``; symmetric grids in the
    canonical order of :func:`rwhe.vision.symmetry.canonical_grid`."""
    size = (board.cols, board.rows)
    flags = cv2.CALIB_CB_ASYMMETRIC_GRID if board.asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
    # OpenCV looks for dark dots on a light ground; a mostly dark image is tried inverted first.
    pair = (255 - img, img) if np.median(img) < 128 else (img, 255 - img)
    for extra in (0, cv2.CALIB_CB_CLUSTERING):
        for candidate in pair:
            ok, pts = cv2.findCirclesGrid(candidate, size, flags=flags | extra)
            if ok:
                uv = np.asarray(pts, dtype=float).reshape(-1, 2)
                if not board.asymmetric:
                    uv = canonical_grid(uv, board.cols, board.rows)
                return True, np.arange(len(uv)), uv, True
    return False, None, None, False


def detect_charuco(img, board, camera):
    """ChArUco corners in ``img`` as ``(found, ids, uv, refined)``, re-refined per corner;
    ``camera`` (optional) helps OpenCV's corner interpolation."""
    params = cv2.aruco.CharucoParameters()
    if camera is not None:
        params.cameraMatrix = camera.K
        params.distCoeffs = camera.dist.reshape(1, -1)
    det_params = cv2.aruco.DetectorParameters()
    det = cv2.aruco.CharucoDetector(opencv_board(board), params, det_params)
    ch_corners, ch_ids, m_corners, _ = det.detectBoard(img)
    if ch_ids is None or len(ch_ids) == 0:
        return False, None, None, False
    # OpenCV's ChArUco corners are off by up to ~0.5 px on clean renderings; refine them again with
    # a window that stays inside the white gap between each corner and its nearest marker corner
    # (per corner: foreshortened or distant parts of the board have narrower gaps).
    uv0 = np.asarray(ch_corners, dtype=np.float32).reshape(-1, 2)
    mk = np.asarray(m_corners, dtype=np.float32).reshape(-1, 2)
    d = np.sqrt(np.min(np.sum((uv0[:, None, :] - mk[None, :, :]) ** 2, axis=2), axis=1))
    win = np.clip((0.7 / math.sqrt(2.0)) * d, 2, 10).astype(int)
    uv = uv0.copy()
    for w in np.unique(win):
        sel = win == w
        uv[sel] = cv2.cornerSubPix(img, uv0[sel].reshape(-1, 1, 2).copy(), (int(w), int(w)), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)).reshape(-1, 2)
    return True, np.asarray(ch_ids).reshape(-1), uv.astype(float), True


def detect_aruco_grid(img, board):
    """The corners of the board's ArUco markers in ``img`` as ``(found, ids, uv, refined)``,
    id = 4 * marker id + k."""
    cv_board = opencv_board(board)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv_board.getDictionary(), params)
    m_corners, m_ids, _ = det.detectMarkers(img)
    if m_ids is None or len(m_ids) == 0:
        return False, None, None, False
    m_ids = np.asarray(m_ids).reshape(-1)
    keep = np.isin(m_ids, np.asarray(cv_board.getIds()).reshape(-1))
    if not np.any(keep):
        return False, None, None, False
    uv = np.asarray(m_corners, dtype=float).reshape(-1, 4, 2)[keep].reshape(-1, 2)
    ids = (4 * m_ids[keep][:, None] + np.arange(4)[None, :]).reshape(-1)
    return True, ids, uv, True
