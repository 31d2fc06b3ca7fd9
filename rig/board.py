"""Calibration boards (chessboard and ChArUco): their geometry, their texture, and their detection.

Board frame (millimetres): the origin is the first inner corner, x runs along the board's columns
of corners, y along its rows, z = x cross y points into the board (away from a camera that sees its
printed side). ``object_points()[k]`` is the corner whose id is ``k``; ids run row by row, which is
the order OpenCV's chessboard detectors return and the ids ChArUco uses.

A plain chessboard has no marker to tell its orientation, so a detection is put in one canonical
order: the first corner is the one nearer the image's top-left (OpenCV may return either of the two
orders of a board that looks the same turned by 180 degrees). As long as a board is seen upright
within +-90 degrees, corner ids then mean the same physical corner in every view, which the turntable
calibration needs. ChArUco boards are identified by their markers and need no such rule.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from geometry.errors import InputError

BOARD_KINDS = ("chessboard", "charuco")


@dataclass(frozen=True)
class Board:
    """A planar calibration board.

    Parameters
    ----------
    kind : {"chessboard", "charuco"}
    corners : (int, int)
        Inner corners ``(cols, rows)``: a board of ``(cols + 1) x (rows + 1)`` squares.
    square : float
        Side of one square, millimetres.
    marker : float, optional
        ChArUco marker side, millimetres (default 0.75 of the square).
    dictionary : str
        ChArUco marker dictionary, a ``cv2.aruco.DICT_*`` name.
    margin : float, optional
        White border around the printed squares, millimetres (default one square). Only the
        turntable calibration uses it: a board standing on the turntable touches the table top
        with the outer edge of its border.
    """

    kind: str = "chessboard"
    corners: tuple = (9, 7)
    square: float = 15.0
    marker: float | None = None
    dictionary: str = "DICT_5X5_100"
    margin: float | None = None

    def __post_init__(self):
        if self.kind not in BOARD_KINDS:
            raise InputError(f"unknown board kind {self.kind!r}", hint=f"use one of {', '.join(BOARD_KINDS)}")
        cols, rows = (int(v) for v in self.corners)
        if cols < 2 or rows < 2:
            raise InputError(f"a board needs at least 2 x 2 inner corners, got {cols}x{rows}")
        object.__setattr__(self, "corners", (cols, rows))
        if not float(self.square) > 0:
            raise InputError(f"the square size must be positive, got {self.square}")
        object.__setattr__(self, "square", float(self.square))
        margin = self.square if self.margin is None else float(self.margin)
        if margin < 0:
            raise InputError(f"the board margin must not be negative, got {margin}")
        object.__setattr__(self, "margin", margin)
        if self.kind == "charuco":
            marker = 0.75 * self.square if self.marker is None else float(self.marker)
            if not 0 < marker < self.square:
                raise InputError(f"the ChArUco marker ({marker} mm) must be smaller than the square ({self.square} mm)")
            object.__setattr__(self, "marker", marker)
            if not hasattr(cv2.aruco, self.dictionary):
                raise InputError(f"unknown ArUco dictionary {self.dictionary!r}", hint="e.g. DICT_5X5_100")

    @property
    def n_corners(self) -> int:
        return self.corners[0] * self.corners[1]

    @property
    def squares(self) -> tuple:
        """Squares ``(across, down)``."""
        return self.corners[0] + 1, self.corners[1] + 1

    @property
    def extent(self) -> tuple:
        """The printed area in board coordinates: ``(x0, y0, x1, y1)`` millimetres."""
        cols, rows = self.corners
        s = self.square
        return (-s, -s, cols * s, rows * s)

    @property
    def plate(self) -> tuple:
        """The whole plate (printed area and margin): ``(x0, y0, x1, y1)`` millimetres."""
        x0, y0, x1, y1 = self.extent
        m = self.margin
        return (x0 - m, y0 - m, x1 + m, y1 + m)

    def object_points(self) -> np.ndarray:
        """Corner positions in the board frame, ``(n_corners, 3)`` float64 millimetres, by id."""
        cols, rows = self.corners
        jj, ii = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
        pts = np.zeros((self.n_corners, 3))
        pts[:, 0] = ii.ravel() * self.square
        pts[:, 1] = jj.ravel() * self.square
        return pts

    def charuco(self):
        """The ``cv2.aruco.CharucoBoard`` of a ChArUco board."""
        if self.kind != "charuco":
            raise ValueError("not a ChArUco board")
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(self.squares, self.square, self.marker, dictionary)

    def texture(self, px_per_mm: float) -> tuple[np.ndarray, float]:
        """The printed board as an image (black 0, white 255), first square black.

        Parameters
        ----------
        px_per_mm : float
            Texture resolution.

        Returns
        -------
        image : (H, W) uint8
            Texture pixel ``(i, j)`` covers board ``x in [x0 + j / px_per_mm, x0 + (j + 1) / px_per_mm]``
            (and likewise in y), with ``(x0, y0)`` from :attr:`extent`.
        px_per_mm : float
            The resolution actually used (whole pixels per square).
        """
        per_square = max(2, int(round(self.square * px_per_mm)))
        across, down = self.squares
        if self.kind == "charuco":
            image = self.charuco().generateImage((across * per_square, down * per_square), marginSize=0,
                                                 borderBits=1)
        else:
            ii, jj = np.meshgrid(np.arange(down * per_square) // per_square,
                                 np.arange(across * per_square) // per_square, indexing="ij")
            image = np.where((ii + jj) % 2 == 0, 0, 255).astype(np.uint8)
        return image, per_square / self.square

    def to_json(self) -> dict:
        out = {"kind": self.kind, "corners": list(self.corners), "square": self.square, "margin": self.margin}
        if self.kind == "charuco":
            out.update(marker=self.marker, dictionary=self.dictionary)
        return out

    @classmethod
    def from_json(cls, data: dict) -> "Board":
        return cls(data["kind"], tuple(data["corners"]), float(data["square"]), data.get("marker"),
                   data.get("dictionary", "DICT_5X5_100"), data.get("margin"))


def parse_corners(text: str) -> tuple:
    """``"9x7"`` -> ``(9, 7)``, with a clear error otherwise."""
    try:
        cols, rows = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise InputError(f"board corners must look like COLSxROWS (e.g. 9x7), got {text!r}") from None
    return cols, rows


@dataclass(frozen=True, eq=False)
class BoardDetection:
    """Corners of a board found in one image.

    Attributes
    ----------
    ids : (n,) int64
        Corner ids (rows of :meth:`Board.object_points`).
    corners : (n, 2) float64
        Sub-pixel image positions (OpenCV pixel convention).
    object_points : (n, 3) float64
        The same corners in the board frame, millimetres.
    spacing : float
        Median distance between neighbouring corners in the image, pixels.
    """

    ids: np.ndarray
    corners: np.ndarray
    object_points: np.ndarray
    spacing: float


def _to_uint8(image) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if image.dtype == np.uint8:
        return image
    image = image.astype(np.float64)
    lo, hi = np.percentile(image, [0.5, 99.5])
    return np.clip((image - lo) * (255.0 / max(hi - lo, 1e-9)), 0, 255).astype(np.uint8)


def _spacing(corners: np.ndarray, cols: int) -> float:
    grid = corners.reshape(-1, cols, 2)
    d = np.linalg.norm(np.diff(grid, axis=1), axis=2)
    return float(np.median(d))


def refine_corners(image, corners: np.ndarray, spacing: float, half: int | None = None) -> np.ndarray:
    """Sub-pixel refinement by ``cv2.cornerSubPix`` with a window scaled to the square size.

    Parameters
    ----------
    image : (h, w) uint8
    corners : (n, 2) float
    spacing : float
        Corner spacing in pixels: the window half-size is about a third of it (3 to 15 px), so that it
        covers the saddle without reaching the next corner.
    half : int, optional
        Window half-size in pixels instead of the one derived from ``spacing``.

    Returns
    -------
    corners : (n, 2) float64
    """
    if half is None:
        half = int(np.clip(round(spacing / 3.0), 3, 15))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 60, 1e-4)
    pts = np.ascontiguousarray(corners, dtype=np.float32).reshape(-1, 1, 2)
    pts = cv2.cornerSubPix(image, pts, (half, half), (-1, -1), criteria)
    return pts.reshape(-1, 2).astype(np.float64)


def detect_board(image, board: Board, *, refine: bool = True) -> BoardDetection | None:
    """Find the board's corners in an image.

    Parameters
    ----------
    image : (h, w) or (h, w, 3) array
        Any grey-level type (scaled to 8 bits for detection) or BGR colour.
    board : Board
    refine : bool
        Refine the corners to sub-pixel accuracy with :func:`refine_corners` (chessboard: after
        ``findChessboardCornersSB`` and after OpenCV's ChArUco interpolation).

    Returns
    -------
    BoardDetection or None
        None when the board is not found (every corner of a chessboard, at least six non-collinear
        corners of a ChArUco board).
    """
    gray = _to_uint8(image)
    if board.kind == "chessboard":
        return _detect_chessboard(gray, board, refine)
    return _detect_charuco(gray, board, refine)


def _detect_chessboard(gray, board: Board, refine: bool):
    cols, rows = board.corners
    # The sector-based detector; CALIB_CB_ACCURACY (upsampled refinement) is left out: it takes
    # four times as long and cornerSubPix below gives the same accuracy on rendered boards.
    found, corners = cv2.findChessboardCornersSB(gray, (cols, rows), flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        found, corners = cv2.findChessboardCornersSB(
            gray, (cols, rows), flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE)
    sb = bool(found)
    if not found:  # the classic detector copes with some blur and glare that SB does not
        found, corners = cv2.findChessboardCorners(
            gray, (cols, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    corners = corners.reshape(-1, 2).astype(np.float64)
    if corners.shape[0] != board.n_corners:
        return None
    # Canonical order: first corner nearer the image's top-left (see the module docstring).
    if (corners[-1] - corners[0]) @ np.array([1.0, 1.0]) < 0:
        corners = corners[::-1].copy()
    spacing = _spacing(corners, cols)
    if refine or not sb:
        corners = refine_corners(gray, corners, spacing)
    ids = np.arange(board.n_corners)
    return BoardDetection(ids=ids, corners=corners, object_points=board.object_points()[ids], spacing=spacing)


def _detect_charuco(gray, board: Board, refine: bool):
    cb = board.charuco()
    detector = cv2.aruco.CharucoDetector(cb)
    ch_corners, ch_ids, _, _ = detector.detectBoard(gray)
    if ch_ids is None or len(ch_ids) < 6:
        return None
    ids = ch_ids.ravel().astype(np.int64)
    corners = ch_corners.reshape(-1, 2).astype(np.float64)
    if cb.checkCharucoCornersCollinear(ch_ids):
        return None
    order = np.argsort(ids)
    ids, corners = ids[order], corners[order]
    obj = board.object_points()[ids]
    # Spacing from pairs of corners that are neighbours on the board.
    d_obj = np.linalg.norm(obj[:, None, :2] - obj[None, :, :2], axis=2)
    near = np.isclose(d_obj, board.square)
    d_img = np.linalg.norm(corners[:, None] - corners[None, :], axis=2)
    spacing = float(np.median(d_img[near])) if near.any() else float("nan")
    if refine and np.isfinite(spacing):
        # The markers come within an eighth of a square of each corner: keep the window inside that.
        corners = refine_corners(gray, corners, spacing, half=int(np.clip(round(0.1 * spacing), 2, 8)))
    return BoardDetection(ids=ids, corners=corners, object_points=obj, spacing=spacing)
