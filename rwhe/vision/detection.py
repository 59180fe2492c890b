"""The image front end: detection of one image and of a dataset's captures, on OpenCV.

Only the ``rwhe.vision`` modules import cv2; ``rwhe/__init__.py`` never imports them.  The
front end's parts live in modules of their own, and every name they had here is re-exported:
:mod:`rwhe.vision.board_geometry` (boards, OpenCV board objects, the corner ids of each board type),
:mod:`rwhe.vision.images` (reading images), :mod:`rwhe.vision.detectors` (each board type's
detector), :mod:`rwhe.vision.symmetry` (the corner order of symmetric grids) and
:mod:`rwhe.vision.pnp` (board poses).

Pixels follow OpenCV: origin at the centre of the top-left pixel, u right,
v down.  Board points are metres in the board frame; a pose ``T_camera_board``
maps board points into the optical frame of the camera (z forward).
"""

from __future__ import annotations

import os
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from rwhe.errors import InputError
from rwhe.problem import Board, Camera, Capture, Corners, Dataset
from rwhe.progress import track
from rwhe.vision.board_geometry import make_board, opencv_board

# The names of the modules split out of this one stay importable from here (their old path): the
# unused ones carry F401 marks.
from rwhe.vision.detectors import (
    ACCURACY_MODES,
    REGION_MARGIN_MIN_PX,  # noqa: F401
    REGION_MARGIN_SQUARES,  # noqa: F401
    detect_aruco_grid,
    detect_charuco,
    detect_chessboard,
    detect_circles,
)
from rwhe.vision.images import (
    MAX_IMAGE_BYTES,  # noqa: F401
    MAX_IMAGE_PIXELS,  # noqa: F401
    check_image_file,  # noqa: F401
    grey_image,
    image_header_size,  # noqa: F401
    read_image,
)
from rwhe.vision.pnp import PnPError, pnp_poses, solve_pnp
from rwhe.vision.symmetry import (
    SymmetryResolution,
    SymmetryWarning,
    canonical_grid,
    grid_perms,  # noqa: F401
    grid_symmetric,
    resolve_symmetry,
)

try:  # OpenCV's own log lines on stderr would break the one-message error contract
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
except AttributeError:  # pragma: no cover - older builds
    pass


class DetectionWarning(UserWarning):
    """A capture's image gave no usable detection and was dropped."""


@dataclass(frozen=True, eq=False)
class DetectionReport:
    """What detection found in one image.

    ``corners`` holds ids and pixels (u, v) when ``found``; ``refined`` says
    whether the pixels are sub-pixel refined; ``reason`` says why detection
    failed (empty when found); ``image`` is the path, when one was given.
    """

    found: bool
    corners: Corners | None
    n_corners: int
    refined: bool
    reason: str
    image: str | None = None
    readable: bool = True          # False: the file could not be read or decoded at all


def detect(image: "str | os.PathLike | np.ndarray", board: Board, *, camera: Camera | None = None,
           min_corners: int = 6, accuracy: str = "region") -> DetectionReport:
    """Find the board in one image (a path, or a grey / BGR array).

    Never raises for a bad image: the report says ``found=False`` and why.
    ``camera`` (optional) checks the image size and helps ChArUco corner
    interpolation.  Chessboards and symmetric circle grids come out in the
    canonical order of :func:`canonical_grid`; :func:`resolve_symmetry`
    decides the true order over several views.  ``accuracy`` (chessboards):
    ``"region"`` (default) runs OpenCV's accurate detector on the board's
    region found by a fast detector, ``"full"`` on the whole image (about 5x
    slower on the demo's 640x480 images, corners the same within ~0.02 px).
    """
    if accuracy not in ACCURACY_MODES:
        raise ValueError(f"accuracy must be one of {', '.join(ACCURACY_MODES)}, got {accuracy!r}")
    name = None if isinstance(image, np.ndarray) else os.fspath(image)

    def fail(reason: str, n: int = 0, readable: bool = True) -> DetectionReport:
        return DetectionReport(False, None, n, False, reason, name, readable)

    try:
        img = read_image(name) if name is not None else grey_image(image)
    except InputError as e:
        return fail(e.reason, readable=False)
    except ValueError as e:
        return fail(str(e))
    if camera is not None and camera.image_size is not None and camera.image_size != (img.shape[1], img.shape[0]):
        return fail(f"image is {img.shape[1]}x{img.shape[0]} but the camera's image_size is "
                    f"{camera.image_size[0]}x{camera.image_size[1]}")
    if board.type == "chessboard":
        found, ids, uv, refined = detect_chessboard(img, board, accuracy)
    elif board.type == "charuco":
        found, ids, uv, refined = detect_charuco(img, board, camera)
    elif board.type == "aruco_grid":
        found, ids, uv, refined = detect_aruco_grid(img, board)
    elif board.type == "circles":
        found, ids, uv, refined = detect_circles(img, board)
    else:
        return fail(f"board type {board.type!r} cannot be detected in images")
    if not found:
        return fail("board not found")
    if len(ids) < min_corners:
        return fail(f"only {len(ids)} corners, need >= {min_corners}", len(ids))
    order = np.argsort(ids, kind="stable")
    corners = Corners(ids[order], uv[order])
    return DetectionReport(True, corners, len(corners), refined, "", name)



def image_path(capture: Capture, dataset: Dataset) -> str:
    """The file of a capture's image: as written, or relative to the dataset file's folder."""
    path = os.fspath(capture.image)
    if not os.path.isabs(path) and dataset.source and not os.path.exists(path):
        path = os.path.join(os.path.dirname(os.fspath(dataset.source)), path)
    return path


def _detect_cached(path: str, board: Board, camera: Camera | None, min_corners: int, accuracy: str,
                   folder, settings: str | None) -> tuple[DetectionReport, bool]:
    """``detect`` of one image file through the cache; returns ``(report, from_cache)``."""
    from rwhe.vision import cache

    key = None
    if folder is not None:
        try:
            with open(path, "rb") as f:
                key = cache.entry_key(f.read(), settings)
        except OSError:
            key = None                                   # detect() says why it cannot be read
        hit = cache.load(folder, key) if key is not None else None
        if hit is not None:
            corners = Corners(hit["ids"], hit["uv"]) if hit["found"] else None
            return DetectionReport(hit["found"], corners, hit["n_corners"], hit["refined"], hit["reason"],
                                   path), True
    rep = detect(path, board, camera=camera, min_corners=min_corners, accuracy=accuracy)
    if key is not None and rep.readable:
        cache.store(folder, key, rep.found, None if rep.corners is None else rep.corners.ids,
                    None if rep.corners is None else rep.corners.uv, rep.n_corners, rep.refined, rep.reason)
    return rep, False


def detect_captures(dataset: Dataset, *, min_corners: int = 6, resolve: bool = True,
                    workers: int | None = None, bad_images: str = "error", accuracy: str = "region",
                    cache: "bool | str | os.PathLike" = True, log=None
                    ) -> tuple[Dataset, tuple[DetectionReport | None, ...]]:
    """Detect the board in every capture that has an ``image`` and no corners.

    An image file that cannot be read or decoded is bad input: an
    InputError naming the dataset file, the capture and the image (with
    ``bad_images="skip"`` it is dropped with a warning like a failed detection,
    as a capture folder that must survive one corrupt file wants).
    Captures whose detection fails are dropped, each with one
    :class:`DetectionWarning` (``warnings.warn``) naming the image and the
    reason; route them with the ``warnings`` module.  Symmetric grid boards
    are then put in their true order by :func:`resolve_symmetry` (when
    ``resolve``).  Detection runs in a thread pool; output order is the
    input order.  ``accuracy``: see :func:`detect`.

    ``cache``: True keeps detections in ``.rwhe-cache/`` in the dataset's
    folder (:mod:`rwhe.vision.cache`: keyed by image content and detector
    settings; silently off where the folder is read-only); a path uses that
    folder instead; False detects every time.  ``log`` (a callable taking
    one line), if given, receives a summary such as ``detections: 88 from
    cache``.

    Returns ``(dataset, reports)``: the dataset with the kept captures, and
    one report per *input* capture (None where nothing was detected because
    the capture already had corners or a board pose, or had no image).
    """
    import time

    from rwhe.vision import cache as detection_cache

    board = dataset.board
    if board is None:
        raise InputError("a board is needed to detect images", file=dataset.source, field="board")
    if accuracy not in ACCURACY_MODES:
        raise ValueError(f"accuracy must be one of {', '.join(ACCURACY_MODES)}, got {accuracy!r}")
    todo = [i for i, c in enumerate(dataset.captures) if c.image is not None and c.corners is None
            and c.board_pose is None]
    paths = [image_path(dataset.captures[i], dataset) for i in todo]
    folder = settings = None
    if todo and cache is not False:
        if cache is True:
            folder = detection_cache.cache_folder(dataset.source)
        else:
            folder = Path(cache)
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except OSError:
                folder = None
        if folder is not None:
            settings = detection_cache.settings_digest(board, dataset.camera, min_corners, accuracy,
                                                       cv2.__version__)
    t0 = time.perf_counter()
    one = lambda p: _detect_cached(p, board, dataset.camera, min_corners, accuracy, folder, settings)  # noqa: E731
    n_workers = max(1, min(len(todo), workers or min(8, os.cpu_count() or 1)))
    if n_workers == 1:
        done = list(track((one(p) for p in paths), len(paths), "detecting the board"))
    else:
        pool = ThreadPoolExecutor(max_workers=n_workers)
        try:
            done = list(track(pool.map(one, paths), len(paths), "detecting the board"))
        finally:     # Ctrl-C: do not wait for the images not started yet
            pool.shutdown(wait=True, cancel_futures=True)
    found = [rep for rep, _ in done]
    reports: list[DetectionReport | None] = [None] * len(dataset.captures)
    for i, rep in zip(todo, found):
        reports[i] = rep
    captures = []
    for i, cap in enumerate(dataset.captures):
        rep = reports[i]
        if rep is None:
            captures.append(cap)
        elif rep.found:
            captures.append(replace(cap, corners=rep.corners))
        elif not rep.readable and bad_images == "error":
            raise InputError(f"{rep.reason}: {rep.image}", file=dataset.source, capture=i, field="image")
        else:
            warnings.warn(f"{rep.image}: capture {i}: dropped: {rep.reason}", DetectionWarning, stacklevel=2)
    if log is not None and todo:      # after the bad-input check: an error stays one line
        hits = sum(hit for _, hit in done)
        if hits == len(todo):
            log(f"detections: {hits} from cache")
        else:
            where = f"cached in {folder}" if folder is not None else "no cache (folder not writable)"
            log(f"detections: {len(todo) - hits} detected in {time.perf_counter() - t0:.1f} s"
                + (f", {hits} from cache" if hits else "") + f"; {where}")
    out = dataset.replace(captures=tuple(captures))
    if resolve and todo and grid_symmetric(board):
        out, _ = resolve_symmetry(out)
    return out, tuple(reports)


__all__ = [
    "DetectionReport", "DetectionWarning", "SymmetryWarning", "SymmetryResolution", "PnPError",
    "make_board", "opencv_board", "read_image", "detect", "canonical_grid", "detect_captures",
    "resolve_symmetry", "solve_pnp", "pnp_poses",
]
