"""Latency compensation: a gripper-camera measurement re-expressed at another camera pose.

A frame shows the object where it was relative to the camera when the frame was exposed; by the
time the controller acts on it the arm has moved on (camera transport, the device's queued
motion). Servoing on the stale pixel with a law that never goes slower than s_min (the
hardware-aware S-function) overshoots and can limit-cycle around X_ref. Knowing both camera
poses (forward kinematics at the exposure time and at the pose the next command starts from)
and the height of the object's top face, the pixel is moved to where the same point appears now.
"""

from __future__ import annotations

import math

import cv2
import numpy as np


def reproject_on_plane(pixel: np.ndarray, camera_matrix: np.ndarray, dist_coeffs: np.ndarray,
                       world_from_camera_then: np.ndarray, world_from_camera_now: np.ndarray,
                       plane_z: float) -> np.ndarray | None:
    """Where a point seen at `pixel` from the first pose appears from the second [px].

    The point is taken to lie on the horizontal plane z = `plane_z` [m] (an object's top face
    on the table). None when the pixel's ray does not meet that plane in front of the first
    camera or the point lies behind the second one.
    """
    pts = np.asarray(pixel, dtype=np.float64).reshape(1, 1, 2)
    x, y = cv2.undistortPoints(pts, camera_matrix, dist_coeffs).reshape(2)
    rotation, origin = world_from_camera_then[:3, :3], world_from_camera_then[:3, 3]
    ray = rotation @ np.array([x, y, 1.0])
    if abs(ray[2]) < 1e-12:
        return None
    s = (plane_z - origin[2]) / ray[2]
    if not s > 0.0:
        return None
    point = origin + s * ray
    now_r, now_t = world_from_camera_now[:3, :3], world_from_camera_now[:3, 3]
    in_now = now_r.T @ (point - now_t)
    if not in_now[2] > 1e-9:
        return None
    rvec, _jac = cv2.Rodrigues(now_r.T)
    tvec = -now_r.T @ now_t
    out, _j = cv2.projectPoints(point.reshape(1, 1, 3), rvec, tvec, camera_matrix, dist_coeffs)
    return out.reshape(2)


def rotate_image_angle(angle: float, yaw_then: float, yaw_now: float, period: float = math.pi / 2) -> float:
    """An object's image angle (in the sense of the tool yaw) after the tool turned from `yaw_then`
    to `yaw_now` [rad], wrapped to [-period/2, period/2)."""
    turned = angle - (yaw_now - yaw_then)
    return (turned + period / 2) % period - period / 2
