"""A calibration board held in front of a pinhole camera, rendered with the camera's exact distortion.

The board is a textured plane: for every output pixel the renderer takes the pixel's undistorted
ray (`cv2.undistortPointsIter` over the pixel grid, cached per camera), intersects it with the
board's plane and looks the texture up there (`cv2.remap`). Distortion is therefore honoured at
every pixel, not only at polygon vertices, and a corner of the board lands exactly where
`PinholeCamera.project_points` puts it. Each pixel is the mean of `supersample`^2 samples, from a
texture whose squares are about as large as the samples' grid sees them (a power-of-two level of
the texture), so edges are anti-aliased and corner detection is sub-pixel accurate.

Poses are `camera_from_board` (4x4): board points [m] (x along its columns, y along its rows, z = 0
on the board) into the camera frame (OpenCV: x right, y down, z forward).
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from sim_backends.pinhole import PinholeCamera

#: grey levels of the printed board's black and white under the bench lights
INK, PAPER = 35.0, 215.0


class BoardTexture:
    """The printed board at any resolution: `make(square_px, margin_px)` draws it (grey uint8, black 0, white
    255) with `square_px` pixels a square and a white margin; `square` [m]; `margin` [squares] round the pattern."""

    def __init__(self, make: Callable[[int, int], np.ndarray], square: float, margin: float = 0.5) -> None:
        self.make, self.square, self.margin = make, square, margin
        self._levels: dict[int, tuple[np.ndarray, int]] = {}

    def level(self, square_px: int) -> tuple[np.ndarray, int]:
        """The texture (float32, INK..PAPER) at `square_px` pixels a square, and its margin [px]."""
        if square_px not in self._levels:
            margin_px = round(self.margin * square_px)
            image = self.make(square_px, margin_px).astype(np.float32)
            self._levels[square_px] = (INK + (PAPER - INK) / 255.0 * image, margin_px)
        return self._levels[square_px]


class BoardRenderer:
    """Renders a `BoardTexture` in front of one camera, over a background frame."""

    def __init__(self, camera: PinholeCamera, texture: BoardTexture, supersample: int = 2) -> None:
        if supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {supersample}")
        self.camera, self.texture, self.supersample = camera, texture, supersample
        self._rays = _pixel_rays(camera, supersample)

    def render(self, camera_from_board: np.ndarray, background: np.ndarray | None = None, *,
               noise_sigma: float = 0.0, rng: np.random.Generator | None = None) -> np.ndarray:
        """The BGR frame (H, W, 3) uint8: `background` (None: a plain grey wall) with the board at the pose over it,
        plus Gaussian noise of `noise_sigma` grey levels drawn from `rng`."""
        cam, ss = self.camera, self.supersample
        pose = np.asarray(camera_from_board, dtype=float)
        rotation, origin = pose[:3, :3], pose[:3, 3]
        depth = max(float(origin[2]), 1e-3)  # the board's corner: near enough to choose a texture level
        seen_px = ss * cam.fx * self.texture.square / depth
        square_px = int(min(512, max(8, 2 ** np.ceil(np.log2(max(seen_px, 1.0))))))
        image, margin_px = self.texture.level(square_px)
        scale = square_px / self.texture.square
        board = np.zeros((cam.height, cam.width), np.float32)
        alpha = np.zeros((cam.height, cam.width), np.float32)
        roi = self._roi(pose, image.shape, margin_px / scale, scale)
        if roi is not None:
            x0, y0, x1, y1 = roi
            x, y = (r[y0 * ss:y1 * ss, x0 * ss:x1 * ss] for r in self._rays)
            normal = rotation[:, 2].astype(np.float32)
            back = (rotation.T @ origin).astype(np.float32)
            rt = rotation.astype(np.float32)
            with np.errstate(divide="ignore", invalid="ignore"):
                s = np.float32(normal @ origin) / (normal[0] * x + normal[1] * y + normal[2])
            map_x = s * (rt[0, 0] * x + rt[1, 0] * y + rt[2, 0]) - back[0]
            map_x *= scale
            map_x += margin_px - 0.5
            map_y = s * (rt[0, 1] * x + rt[1, 1] * y + rt[2, 1]) - back[1]
            map_y *= scale
            map_y += margin_px - 0.5
            map_x[~(s > 0)] = -1e6
            tex = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
            cover = cv2.remap(np.ones_like(image), map_x, map_y, cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
            if ss > 1:
                tex = cv2.resize(tex, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
                cover = cv2.resize(cover, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
            board[y0:y1, x0:x1], alpha[y0:y1, x0:x1] = tex, cover
        if background is None:
            background = np.full((cam.height, cam.width, 3), 128, np.uint8)
        out = background.astype(np.float32) * (1.0 - alpha)[..., None] + board[..., None]
        if noise_sigma > 0.0:
            gen = rng if rng is not None else np.random.default_rng(0)
            out += (noise_sigma * gen.standard_normal(out.shape[:2], dtype=np.float32))[..., None]
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)

    def _roi(self, pose: np.ndarray, shape: tuple[int, ...], margin: float,
             scale: float) -> tuple[int, int, int, int] | None:
        """The pixel box (x0, y0, x1, y1) the board's printed sheet can cover (the whole image when part of it is
        behind the camera); None when it is off the image."""
        cam = self.camera
        xs = np.linspace(-margin, shape[1] / scale - margin, 9)
        ys = np.linspace(-margin, shape[0] / scale - margin, 9)
        edge = np.array([(x, y) for x in xs for y in (ys[0], ys[-1])] + [(x, y) for y in ys for x in (xs[0], xs[-1])])
        points = np.column_stack([edge, np.zeros(len(edge))]) @ pose[:3, :3].T + pose[:3, 3]
        if (points[:, 2] <= 1e-6).any():
            return 0, 0, cam.width, cam.height
        px = cam.project_points(np.eye(4), points)
        x0, y0 = np.floor(px.min(axis=0)).astype(int) - 3
        x1, y1 = np.ceil(px.max(axis=0)).astype(int) + 4
        x0, y0, x1, y1 = max(int(x0), 0), max(int(y0), 0), min(int(x1), cam.width), min(int(y1), cam.height)
        return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


_RAYS: dict[tuple[PinholeCamera, int], tuple[np.ndarray, np.ndarray]] = {}


def _pixel_rays(camera: PinholeCamera, supersample: int) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted normalised rays (x, y) of the supersampled pixel grid (H*ss, W*ss), cached per camera."""
    key = (camera, supersample)
    if key not in _RAYS:
        ss = supersample
        offsets = (np.arange(ss) + 0.5) / ss - 0.5
        us = (np.arange(camera.width)[:, None] + offsets).ravel()
        vs = (np.arange(camera.height)[:, None] + offsets).ravel()
        grid = np.stack(np.meshgrid(us, vs), axis=-1).reshape(-1, 1, 2)
        if camera.distorted:
            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
            xy = cv2.undistortPoints(grid, camera.matrix, camera.dist_coeffs, criteria=criteria)
        else:
            xy = (grid - (camera.cx, camera.cy)) / (camera.fx, camera.fy)
        xy = xy.reshape(len(vs), len(us), 2)
        if len(_RAYS) > 8:
            _RAYS.clear()
        _RAYS[key] = (np.ascontiguousarray(xy[..., 0], np.float32), np.ascontiguousarray(xy[..., 1], np.float32))
    return _RAYS[key]
