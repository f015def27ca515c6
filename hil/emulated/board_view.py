"""A person holding a calibration board in front of one of the emulated bench's cameras, for rehearsing
`hil calibrate camera` against known truth.

The board moves by a scripted, seeded motion (sim_backends/workcell/board_motion.py) and is rendered
through the bench file's intrinsics and distortion (sim_backends/workcell/board_render.py) over what the
camera sees of the work cell from where the bench mounts it. In process (an emulated bench) the frames
follow the motion at the camera's frame rate on simulated time; in the twin (`hil emulate bench
--calibration camera`) the motion loops on the wall clock in the camera's MJPEG stream.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from control.controllers import controller_class
from hil.calibration.board import Board
from hil.run.cameras import gripper_mount, pinhole_model
from hil.run.config import BenchConfig, load_scenario
from hil.run.tasks import make_workcell
from sim_backends.workcell.board_motion import BoardMotion, scripted_motion
from sim_backends.workcell.board_render import BoardRenderer, BoardTexture
from sim_backends.workcell.render import overhead_camera_pose, render

#: the grey-level noise of the emulated camera's sensor
NOISE_SIGMA = 1.5


def tool_down(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """World pose (4x4) of the tool at (x, y, z) [m] pointing straight down at `yaw` [rad]."""
    c, s = np.cos(yaw), np.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    pose[:3, 3] = (x, y, z)
    return pose


class BoardView:
    """The board in front of camera `name` of `bench`: `frame(t, background)` is the image at `t` seconds."""

    def __init__(self, bench: BenchConfig, name: str, board: Board, motion: str = "sweep", *, seed: int = 0,
                 loop: bool = False, noise_sigma: float = NOISE_SIGMA) -> None:
        cfg = bench.overhead if name == "overhead" else bench.gripper
        self.camera = pinhole_model(cfg)
        self.renderer = BoardRenderer(self.camera, BoardTexture(board.image, board.spec.square))
        self.motion: BoardMotion = scripted_motion(self.camera, board.spec.size, motion, seed=seed, loop=loop)
        self.noise_sigma = noise_sigma
        self.rng = np.random.default_rng(seed)

    def frame(self, t: float, background: np.ndarray | None = None) -> np.ndarray:
        """The camera's image at `t` [s]: the board at its pose then, over `background` (None: a plain wall)."""
        return self.renderer.render(self.motion.pose_at(t), background, noise_sigma=self.noise_sigma, rng=self.rng)


def emulated_frames(bench: BenchConfig, name: str, board: Board, motion: str = "sweep", *, seed: int = 0,
                    fps: float = 30.0) -> Iterator[np.ndarray]:
    """One pass of the board's motion as camera `name` of an emulated bench sees it, frame by frame at `fps` on
    simulated time, over the work cell of the built-in scenario seen from the camera's place (the overhead
    camera where the bench puts it, the gripper camera with the arm at its ready pose)."""
    view = BoardView(bench, name, board, motion, seed=seed)
    scenario = load_scenario()
    cell = make_workcell(scenario, scenario.seed)
    if name == "overhead":
        pose = overhead_camera_pose(bench.overhead_height, bench.overhead_above)
    else:
        ready = bench.arm.ready
        mount = gripper_mount(bench, controller_class(scenario.controller).travel_height)
        pose = mount.camera_pose(tool_down(ready.x, ready.y, ready.z, ready.yaw))
    background = render(cell, pose, view.camera)
    n = int(view.motion.duration * fps) + 1
    for k in range(n):
        yield view.frame(k / fps, background)
