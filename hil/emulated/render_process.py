"""The emulated cameras' renderer in a process of its own, so that a real-time run's control thread never waits for it.

On the wall clock each emulated camera renders in a grabber thread at `REALTIME_FPS`. In the control process
those renders hold the interpreter lock in stretches of a millisecond or more, and the control thread's
device exchange waits behind them: at 100 Hz, one period in 20 took 3-5 ms instead of about 1 (the driver
stage; with rendering stubbed out, one in 150). `RenderProcess` renders in a child process instead. For each
frame the parent sends what the frame depends on (the camera's name, the work cell with the objects where the
world has them, the camera's pose), the child renders and sends the image back on that camera's socket (the
parent reads it without the interpreter lock). The child keeps each camera's `RenderCache` and noise generator, so a
sequence of requests gives the same frames as rendering in process. It runs at normal priority: rendering
is not real-time work, and the kernel's own workers (the pty's) must not starve behind it.

Failures are the camera's: a child that died, or did not answer within `ANSWER_TIMEOUT_S`, is a `CameraError`
naming the camera, which the loop stops on like any camera fault. The lockstep clock renders in the period
(`SyntheticCamera.of_workcell`): no process, the same run for a seed.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

import numpy as np

from drivers.cameras import CameraError
from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.layout import WorkCell
from sim_backends.workcell.render import RenderCache, RenderParams, render

ANSWER_TIMEOUT_S = 2.0
"""How long [s] a frame may take in the child before the camera fails (a render takes a few ms)."""
START_TIMEOUT_S = 30.0
"""How long [s] the child may take to start (a fresh interpreter importing numpy and OpenCV)."""


@dataclass(frozen=True)
class CameraSpec:
    """What the child renders one camera with: its intrinsics, image effects and noise seed."""

    camera: PinholeCamera
    params: RenderParams | None = None
    seed: int = 0


def _normal_priority() -> None:
    """Leave the real-time scheduler a real-time parent handed down (Linux): rendering is not real-time work."""
    if hasattr(os, "sched_setscheduler") and os.sched_getscheduler(0) != os.SCHED_OTHER:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def serve(conns: Sequence[Connection]) -> None:
    """The child: each connection first names its camera's `CameraSpec`, then asks for frames, (cell, pose)
    each, answered with ("ok", nbytes) and the image's bytes, or ("error", text); None or a closed connection
    ends it. Returns when every connection has ended."""
    _normal_priority()
    specs: dict[int, CameraSpec] = {}
    caches: dict[int, RenderCache] = {}
    rngs: dict[int, np.random.Generator] = {}
    for conn in conns:
        spec = conn.recv()
        specs[id(conn)], caches[id(conn)], rngs[id(conn)] = spec, RenderCache(), np.random.default_rng(spec.seed)
        conn.send("ready")
    live = list(conns)
    while live:
        for conn in wait(live):
            assert isinstance(conn, Connection)
            try:
                request = conn.recv()
            except EOFError:
                request = None
            if request is None:
                live.remove(conn)
                continue
            cell, pose = request
            spec = specs[id(conn)]
            try:
                image = np.ascontiguousarray(render(cell, pose, spec.camera, params=spec.params,
                                                    rng=rngs[id(conn)], cache=caches[id(conn)]))
            except Exception as exc:  # handed to the parent: that camera's fault, not the child's end
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
                continue
            conn.send(("ok", image.nbytes))
            conn.send_bytes(memoryview(image).cast("B"))


class RenderProcess:
    """A child process rendering the named cameras; `renderer(name, ...)` is a `SyntheticCamera` renderer."""

    def __init__(self, specs: Mapping[str, CameraSpec]) -> None:
        self.specs = dict(specs)
        self._conns: dict[str, Connection] = {}
        self._locks = {name: threading.Lock() for name in self.specs}
        self._process: subprocess.Popen[bytes] | None = None
        self.frames = dict.fromkeys(self.specs, 0)
        """Frames rendered per camera."""

    def start(self) -> RenderProcess:
        """Start the child (`python -m hil.emulated.render_process`, the parent's import path) and wait until it
        is ready; returns self. A child that does not start is a `CameraError` of the first camera."""
        first = next(iter(self.specs), "render")
        ends = {name: socket.socketpair() for name in self.specs}
        child_fds = [child.fileno() for _parent, child in ends.values()]
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
        self._process = subprocess.Popen([sys.executable, "-m", __name__, *map(str, child_fds)],
                                         pass_fds=child_fds, env=env, stdin=subprocess.DEVNULL)
        for name, (parent, child) in ends.items():
            child.close()
            self._conns[name] = Connection(parent.detach())
        try:
            for name, conn in self._conns.items():
                conn.send(self.specs[name])
                if not conn.poll(START_TIMEOUT_S):
                    raise CameraError(first, f"render process not ready in {START_TIMEOUT_S:g} s")
                conn.recv()
        except (EOFError, OSError) as exc:
            self.close()
            raise CameraError(first, f"render process exited (code {self._exit_code()})") from exc
        except CameraError:
            self.close()
            raise
        return self

    @property
    def pid(self) -> int | None:
        """The child's process id (None before `start`)."""
        return None if self._process is None else self._process.pid

    def _exit_code(self) -> int | None:
        return None if self._process is None else self._process.poll()

    def render(self, name: str, cell: WorkCell, pose: np.ndarray) -> np.ndarray:
        """Camera `name`'s image of `cell` from `pose` (world_from_camera, 4x4): a fresh array the caller owns.
        The wait for the child's answer and its bytes is without the interpreter lock."""
        spec = self.specs[name]
        with self._locks[name]:
            conn = self._conns.get(name)
            if conn is None:
                raise CameraError(name, "render process closed")
            try:
                conn.send((cell, np.asarray(pose, dtype=float)))
                if not conn.poll(ANSWER_TIMEOUT_S):
                    raise CameraError(name, f"render process did not answer within {ANSWER_TIMEOUT_S:g} s")
                status, detail = conn.recv()
                if status != "ok":
                    raise CameraError(name, f"render failed in the render process: {detail}")
                buffer = bytearray(int(detail))
                conn.recv_bytes_into(buffer)
            except (EOFError, OSError) as exc:
                raise CameraError(name, f"render process exited (code {self._exit_code()})") from exc
            self.frames[name] += 1
            return np.frombuffer(buffer, np.uint8).reshape(spec.camera.height, spec.camera.width, 3)

    def renderer(self, name: str, scene: Callable[[], WorkCell], pose: Callable[[], np.ndarray]
                 ) -> Callable[[], np.ndarray]:
        """A `SyntheticCamera` renderer: camera `name`'s image of `scene()` from `pose()`, rendered in the child."""
        return lambda: self.render(name, scene(), pose())

    def close(self) -> None:
        """Stop the child (killed if it does not stop by itself within 2 s) and close its sockets."""
        for name in list(self._conns):
            with self._locks[name]:
                conn = self._conns.pop(name)
                with contextlib.suppress(OSError, ValueError):
                    conn.send(None)
                conn.close()
        if self._process is not None and self._process.poll() is None:
            try:
                self._process.wait(2.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait(2.0)

    def __enter__(self) -> RenderProcess:
        return self.start() if self._process is None else self

    def __exit__(self, *exc: Any) -> None:
        self.close()


if __name__ == "__main__":
    serve([Connection(int(fd)) for fd in sys.argv[1:]])
