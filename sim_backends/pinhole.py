"""Pinhole projection of world points, and the gripper camera's mount on the tool.

The simple camera model of the emulated bench: no rendering, just where a world point
lands in a 640x480 image. Camera frame convention (OpenCV): x right, y down, z forward
along the optical axis. The gripper camera looks straight down the tool axis (Assumption
A1 of Tsai et al.) with its image x axis along the tool's -y axis and its image y axis along
the tool's +x axis; with the tool pointing down at yaw th this gives, in the world,
x_c = (-sin th, cos th, 0), y_c = (cos th, sin th, 0), z_c = (0, 0, -1), which is the frame
in which eq. 8's matrix M(th) turns an image error into the world velocity that removes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Camera axes expressed in the tool frame (columns x_c, y_c, z_c): x_c = -y_tool, y_c = x_tool.
_TOOL_TO_CAMERA_ROTATION = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics of a pinhole camera [px], with optional radial distortion k1, k2 (OpenCV model).

    A normalised point (x, y) = (X/Z, Y/Z) lands at u = cx + fx * x * f, v = cy + fy * y * f with
    f = 1 + k1 r^2 + k2 r^4, r^2 = x^2 + y^2 (OpenCV's distCoeffs (k1, k2, 0, 0)).
    """

    fx: float = 600.0
    fy: float = 600.0
    cx: float = 320.0
    cy: float = 240.0
    width: int = 640
    height: int = 480
    k1: float = 0.0
    k2: float = 0.0

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """OpenCV distortion coefficients (k1, k2, p1, p2, k3)."""
        return np.array([self.k1, self.k2, 0.0, 0.0, 0.0])

    @property
    def distorted(self) -> bool:
        """True when k1 or k2 is non-zero."""
        return self.k1 != 0.0 or self.k2 != 0.0

    def normalised_to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of normalised image points (N, 2), distortion applied."""
        xy = np.asarray(xy, dtype=float)
        if self.distorted:
            r2 = np.sum(xy * xy, axis=-1, keepdims=True)
            xy = xy * (1.0 + self.k1 * r2 + self.k2 * r2 * r2)
        return np.stack([self.cx + self.fx * xy[..., 0], self.cy + self.fy * xy[..., 1]], axis=-1)

    def project_points(self, world_from_camera: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of world points (N, 3), no image bounds check; NaN where behind the camera."""
        rotation, origin = world_from_camera[:3, :3], world_from_camera[:3, 3]
        p = (np.asarray(points, dtype=float).reshape(-1, 3) - origin) @ rotation
        z = p[:, 2:3]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = np.where(z > 1e-9, p[:, :2] / z, np.nan)
        return self.normalised_to_pixels(xy)

    def project(self, world_from_camera: np.ndarray, point: np.ndarray) -> np.ndarray | None:
        """Pixel (u, v) of a world point, or None when it is behind the camera or off the image."""
        u, v = self.project_points(world_from_camera, point)[0]
        if not (0.0 <= u < self.width and 0.0 <= v < self.height):  # also False for NaN (behind)
            return None
        return np.array([u, v])


@dataclass(frozen=True)
class GripperCameraMount:
    """Where the gripper camera sits on the tool: `behind` [m] along -x_tool, `above` [m] along -z_tool.

    Mounted behind the tool axis, the camera sees the point under the gripper jaws below its
    image centre: at `standoff` [m] below the tool point that pixel is v = cy + fy*behind/(above+standoff).
    `tilt` (a rotation vector [rad] in the camera's own frame) turns the camera away from looking
    straight down the tool axis: a real mount's error, which an emulated twin renders (0: none).
    """

    behind: float
    above: float
    tilt: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def for_reference_pixel(cls, camera: PinholeCamera, v_ref: float, above: float,
                            standoff: float) -> GripperCameraMount:
        """The mount that puts a point `standoff` below the tool point at image row `v_ref`."""
        return cls(behind=(v_ref - camera.cy) * (above + standoff) / camera.fy, above=above)

    def camera_pose(self, world_from_tool: np.ndarray) -> np.ndarray:
        """World pose (4x4) of the camera for a tool pose."""
        pose = np.eye(4)
        pose[:3, :3] = world_from_tool[:3, :3] @ _TOOL_TO_CAMERA_ROTATION
        if any(self.tilt):
            pose[:3, :3] = pose[:3, :3] @ _rotation(np.asarray(self.tilt, dtype=float))
        pose[:3, 3] = world_from_tool[:3, :3] @ np.array([-self.behind, 0.0, -self.above]) + world_from_tool[:3, 3]
        return pose


def _rotation(vector: np.ndarray) -> np.ndarray:
    """The rotation matrix of a rotation vector [rad] (Rodrigues' formula)."""
    angle = float(np.linalg.norm(vector))
    if angle == 0.0:
        return np.eye(3)
    k = vector / angle
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * cross + (1.0 - math.cos(angle)) * cross @ cross


def image_angle_of_square(object_yaw: float, camera_pose: np.ndarray) -> float:
    """Orientation in the image [rad] of a square whose edge points along world yaw `object_yaw`.

    Measured counter-clockwise with the image y axis pointing up (Tsai Fig. 5), wrapped to
    [-pi/4, pi/4) by the square's 90-degree symmetry.
    """
    edge = np.array([math.cos(object_yaw), math.sin(object_yaw), 0.0])
    x_c, y_c = camera_pose[:3, 0], camera_pose[:3, 1]
    angle = math.atan2(-float(edge @ y_c), float(edge @ x_c))
    return (angle + math.pi / 4) % (math.pi / 2) - math.pi / 4
