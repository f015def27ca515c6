"""The overhead camera's image-to-table mapping from ArUco markers at known table positions.

`calibrate_table(image, marker_corners, camera_matrix, dist_coeffs)` detects the markers
(DICT_4X4_50, sub-pixel corners), fits a homography from (undistorted) corner pixels to their
table coordinates and estimates the camera pose with solvePnP. The homography is right only for
points ON the table (z = 0): hole centres lie above it (box tops at 0.35 m, inclined faces at
0.27 m), where it is wrong under perspective; for those use `pixel_to_world(uv, z)`, which
intersects the pixel's ray with the plane at height z. Pure: arrays in, arrays out.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np


class CalibrationError(ValueError):
    """Too few markers or points, or a degenerate fit."""


def detect_markers(image: np.ndarray) -> dict[int, np.ndarray]:
    """ArUco DICT_4X4_50 markers in a BGR or grey image: id -> corner pixels (4, 2) (TL, TR, BR, BL)."""
    arr = np.asarray(image)
    if arr.dtype != np.uint8 or arr.size == 0 or not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
        raise ValueError(f"expected a non-empty uint8 BGR (HxWx3) or grey (HxW) image, got {arr.dtype} {arr.shape}")
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params)
    corners, ids, _ = detector.detectMarkers(arr)
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2).astype(float) for i, c in zip(ids.ravel(), corners, strict=True)}


@dataclass(frozen=True)
class TableCalibration:
    """Table homography (undistorted pixels -> table x, y [m]), camera model and pose.

    `world_from_camera` is the 4x4 camera pose in the table's frame (z = 0 on the table);
    `rms_px` is the corners' reprojection error of the pose.
    """

    homography: np.ndarray
    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    world_from_camera: np.ndarray
    marker_ids: tuple[int, ...]
    rms_px: float

    def _undistort(self, uv: np.ndarray) -> np.ndarray:
        pts = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
        if not np.any(self.dist_coeffs):
            return pts.reshape(-1, 2)
        return cv2.undistortPoints(pts, self.camera_matrix, self.dist_coeffs, P=self.camera_matrix).reshape(-1, 2)

    def pixel_to_table(self, uv: np.ndarray) -> np.ndarray:
        """Table point(s) (x, y) [m] on z = 0 of pixel(s) (u, v): shape (2,) or (N, 2) like the input."""
        uv = np.asarray(uv, dtype=float)
        out = cv2.perspectiveTransform(self._undistort(uv).reshape(-1, 1, 2), self.homography).reshape(-1, 2)
        return out.reshape(uv.shape)

    def table_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """Pixel(s) (u, v) of table point(s) (x, y) [m] on z = 0 (distortion applied)."""
        xy = np.asarray(xy, dtype=float)
        pts = np.column_stack([xy.reshape(-1, 2), np.zeros(xy.size // 2)])
        return self.world_to_pixel(pts).reshape(xy.shape)

    def pixel_to_world(self, uv: np.ndarray, z: float) -> np.ndarray:
        """World point(s) (x, y, z) [m] where pixel(s) (u, v)'s ray meets the plane at height z."""
        uv = np.asarray(uv, dtype=float)
        pix = self._undistort(uv)
        k_inv = np.linalg.inv(self.camera_matrix)
        rays = np.column_stack([pix, np.ones(len(pix))]) @ k_inv.T @ self.world_from_camera[:3, :3].T
        origin = self.world_from_camera[:3, 3]
        if np.any(np.abs(rays[:, 2]) < 1e-12):
            raise CalibrationError(f"pixel ray parallel to the plane z = {z}")
        t = (z - origin[2]) / rays[:, 2]
        out = origin + t[:, None] * rays
        return out.reshape((3,) if uv.ndim == 1 else (-1, 3))

    def world_to_pixel(self, xyz: np.ndarray) -> np.ndarray:
        """Pixel(s) (u, v) of world point(s) (x, y, z) [m] through the estimated camera."""
        xyz = np.asarray(xyz, dtype=float)
        camera_from_world = np.linalg.inv(self.world_from_camera)
        rvec, _ = cv2.Rodrigues(camera_from_world[:3, :3])
        pix, _ = cv2.projectPoints(xyz.reshape(-1, 3), rvec, camera_from_world[:3, 3], self.camera_matrix,
                                   self.dist_coeffs)
        return pix.reshape((2,) if xyz.ndim == 1 else (-1, 2))


def fit_table_calibration(pixel_corners: Mapping[int, np.ndarray], table_corners: Mapping[int, np.ndarray],
                          camera_matrix: np.ndarray, dist_coeffs: np.ndarray | None = None,
                          min_markers: int = 4) -> TableCalibration:
    """Fit from detected marker corners (id -> (4, 2) pixels) and known ones (id -> (4, 2) table [m])."""
    ids = tuple(sorted(set(pixel_corners) & set(table_corners)))
    if len(ids) < min_markers:
        raise CalibrationError(f"found {len(ids)} of the calibration markers {sorted(table_corners)} "
                               f"(ids seen: {sorted(pixel_corners)}); need at least {min_markers}")
    if not ids:
        raise CalibrationError("0 calibration points; need at least 4 (one marker)")
    pix = np.concatenate([np.asarray(pixel_corners[i], dtype=float).reshape(4, 2) for i in ids])
    table = np.concatenate([np.asarray(table_corners[i], dtype=float).reshape(4, 2) for i in ids])
    k = np.asarray(camera_matrix, dtype=float)
    dist = np.zeros(5) if dist_coeffs is None else np.asarray(dist_coeffs, dtype=float).ravel()
    undistorted = pix if not np.any(dist) else cv2.undistortPoints(pix.reshape(-1, 1, 2), k, dist, P=k).reshape(-1, 2)
    homography, _ = cv2.findHomography(undistorted, table, 0)
    if homography is None:
        raise CalibrationError("homography fit failed (degenerate marker layout)")
    object_points = np.column_stack([table, np.zeros(len(table))])
    ok, rvec, tvec = cv2.solvePnP(object_points, pix, k, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise CalibrationError("camera pose fit (solvePnP) failed")
    rvec, tvec = cv2.solvePnPRefineLM(object_points, pix, k, dist, rvec, tvec)
    reproj, _ = cv2.projectPoints(object_points, rvec, tvec, k, dist)
    rms = float(np.sqrt(np.mean(np.sum((reproj.reshape(-1, 2) - pix) ** 2, axis=1))))
    rotation, _ = cv2.Rodrigues(rvec)
    pose = np.eye(4)
    pose[:3, :3] = rotation.T
    pose[:3, 3] = -rotation.T @ tvec.ravel()
    return TableCalibration(homography, k, dist, pose, ids, rms)


def calibrate_table(image: np.ndarray, table_corners: Mapping[int, np.ndarray], camera_matrix: np.ndarray,
                    dist_coeffs: np.ndarray | None = None, min_markers: int = 4) -> TableCalibration:
    """Detect the markers in `image` and fit the calibration (see `fit_table_calibration`)."""
    return fit_table_calibration(detect_markers(image), table_corners, camera_matrix, dist_coeffs, min_markers)
