"""The bench's two cameras from the bench file: rendered on an emulated bench, opened on a physical one.

Both kinds hand the loop the same `drivers.cameras.Camera` interface. A physical camera is read
by a grabber thread (`LatestFrameCamera`) so that a 30 fps device never blocks a 50 Hz loop;
its frames carry `time.monotonic()` stamps, which is the clock the stale-camera check compares
them with (`camera_clock`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable

from drivers.cameras import Camera, CameraError, Frame, LatestFrameCamera
from hil.run.config import BenchConfig, CameraConfig
from hil.run.config_files import BenchConfigError
from sim_backends.pinhole import GripperCameraMount, PinholeCamera

#: the clock physical cameras stamp their frames with (and the stale check reads)
camera_clock: Callable[[], float] = time.monotonic


def pinhole_model(camera: CameraConfig) -> PinholeCamera:
    """The renderer's camera model for a configured camera (k1, k2 only: the config refuses the rest)."""
    k1, k2 = camera.distortion[:2]
    return PinholeCamera(fx=camera.fx, fy=camera.fy, cx=camera.cx, cy=camera.cy, width=camera.width,
                         height=camera.height, k1=k1, k2=k2)


#: the top of an object under the jaws [m] when the scenario has none (the default work cell's 35 mm objects)
DEFAULT_OBJECT_TOP = 0.035


def gripper_mount(bench: BenchConfig, z_move: float, object_top: float = DEFAULT_OBJECT_TOP) -> GripperCameraMount:
    """The gripper camera's place on the tool: `mount_behind` if given, else the offset that puts a
    point under the jaws (its top at `object_top`) at the travel height on the reference pixel's
    image row. A scenario without objects (a servo job) uses the default top, as its twin does."""
    if bench.gripper_behind is not None:
        return GripperCameraMount(behind=bench.gripper_behind, above=bench.gripper_above)
    return GripperCameraMount.for_reference_pixel(pinhole_model(bench.gripper), bench.reference_pixel[1],
                                                  bench.gripper_above, z_move - object_top)


def twin_gripper_mount(twin: BenchConfig, z_move: float, object_top: float = DEFAULT_OBJECT_TOP) -> GripperCameraMount:
    """Where a twin's gripper camera really is: `gripper_mount`, turned by its `emulated_tilt_deg`."""
    return dataclasses.replace(gripper_mount(twin, z_move, object_top), tilt=twin.gripper_twin_tilt)


def _exposure_clock(latency_s: float) -> Callable[[], float]:
    """`camera_clock` moved back by the camera's latency: the frame's exposure time."""
    return lambda: camera_clock() - latency_s


class NamedCamera:
    """A camera whose failures carry the bench's name for it: the fault's device is `camera/<name>`."""

    def __init__(self, camera: Camera, name: str) -> None:
        self.camera, self.name = camera, name

    def read(self) -> Frame:
        """The camera's next frame; a `CameraError` is re-raised naming this camera."""
        try:
            return self.camera.read()
        except CameraError as exc:
            if exc.name is not None:
                raise
            raise CameraError(exc.source, exc.reason, name=self.name) from exc


def open_physical_cameras(bench: BenchConfig, stack: contextlib.ExitStack) -> dict[str, Camera]:
    """Open the overhead and gripper cameras (released by `stack`); one line naming the key if one fails.

    Each must deliver a first frame of the configured size, so a wrong device or resolution is
    caught before the arm moves.
    """
    cameras: dict[str, Camera] = {}
    for cfg in (bench.overhead, bench.gripper):
        where = f"{bench.path}: bench.cameras.{cfg.name}.source"
        try:
            cam = stack.enter_context(LatestFrameCamera.open(cfg.source, clock=_exposure_clock(cfg.latency_s)))
            first = cam.read()
        except CameraError as exc:
            raise BenchConfigError(f"{where}: {exc}") from None
        h, w = first.image.shape[:2]
        if (w, h) != (cfg.width, cfg.height):
            raise BenchConfigError(f"{where}: camera {cfg.source} delivers {w}x{h} frames, the bench file says "
                                   f"{cfg.width}x{cfg.height} (the intrinsics belong to that size)")
        cameras[cfg.name] = NamedCamera(cam, cfg.name)
    return cameras
