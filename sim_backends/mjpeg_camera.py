"""Emulated network cameras: rendered frames served as MJPEG over HTTP, like an IP camera.

A bench that reads its cameras through `cv2.VideoCapture("http://host:port/<name>.mjpg")` cannot
tell these from real ones: the frames arrive as JPEG parts of a `multipart/x-mixed-replace`
stream, at the camera's frame rate, over a real TCP socket. Each camera renders on its own
thread at `fps` and every client gets the newest frame once per frame period; a slow client
skips frames instead of queueing them (as a real camera's network stack does).
"""

from __future__ import annotations

import http.server
import socketserver
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import TracebackType

import cv2
import numpy as np

_BOUNDARY = b"frame"


@dataclass
class _Stream:
    """One camera: its renderer and the newest JPEG (with a counter clients wait on)."""

    render: Callable[[], np.ndarray]
    fps: float
    quality: int
    cond: threading.Condition = field(default_factory=threading.Condition)
    jpeg: bytes = b""
    count: int = 0
    error: str = ""


class MjpegCameraServer:
    """Serve `renderers` (name -> BGR image callable) at http://127.0.0.1:PORT/<name>.mjpg.

    Use as a context manager (or `start()`/`stop()`). `port` 0 picks a free one; `url(name)`
    gives each camera's address. A renderer that raises stops its stream (clients see the
    connection end, as with a camera that fails) and `errors` says why.
    """

    def __init__(self, renderers: Mapping[str, Callable[[], np.ndarray]], *, fps: float = 30.0,
                 host: str = "127.0.0.1", port: int = 0, quality: int = 90) -> None:
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.fps = fps
        self.streams = {name: _Stream(render, fps, quality) for name, render in renderers.items()}
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        server = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                name = self.path.lstrip("/").removesuffix(".mjpg")
                stream = server.streams.get(name)
                if stream is None:
                    self.send_error(404, f"no camera {name!r} (cameras: {', '.join(server.streams)})")
                    return
                self.send_response(200)
                self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={_BOUNDARY.decode()}")
                self.send_header("Cache-Control", "no-cache")
                self.end_headers()
                server._serve_client(stream, self.wfile)

            def log_message(self, format: str, *args: object) -> None:
                pass

        self._http = socketserver.ThreadingTCPServer((host, port), Handler, bind_and_activate=False)
        self._http.daemon_threads = True
        self._http.allow_reuse_address = True
        self._http.server_bind()
        self._http.server_activate()
        self.host, self.port = self._http.server_address[0], int(self._http.server_address[1])

    def url(self, name: str) -> str:
        """The camera's stream address (what a bench file's `source` names)."""
        return f"http://{self.host}:{self.port}/{name}.mjpg"

    @property
    def errors(self) -> dict[str, str]:
        """Cameras whose renderer failed, with the error."""
        return {name: s.error for name, s in self.streams.items() if s.error}

    def frames_rendered(self, name: str) -> int:
        """Frames `name` has rendered so far."""
        return self.streams[name].count

    def start(self) -> MjpegCameraServer:
        """Start the renderers and the HTTP server threads."""
        for name, stream in self.streams.items():
            t = threading.Thread(target=self._render_loop, args=(stream,), name=f"mjpeg {name}", daemon=True)
            t.start()
            self._threads.append(t)
        t = threading.Thread(target=self._http.serve_forever, kwargs={"poll_interval": 0.05}, name="mjpeg http",
                             daemon=True)
        t.start()
        self._threads.append(t)
        return self

    def stop(self) -> None:
        """Stop rendering and serving; connected clients see their stream end (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        for stream in self.streams.values():
            with stream.cond:
                stream.cond.notify_all()
        self._http.shutdown()
        self._http.server_close()
        for t in self._threads:
            t.join(timeout=2.0)

    def __enter__(self) -> MjpegCameraServer:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def _render_loop(self, stream: _Stream) -> None:
        period = 1.0 / stream.fps
        due = time.monotonic()
        params = [cv2.IMWRITE_JPEG_QUALITY, stream.quality]
        while not self._stop.is_set():
            try:
                ok, jpeg = cv2.imencode(".jpg", stream.render(), params)
                if not ok:
                    raise RuntimeError("JPEG encoding failed")
            except Exception as exc:  # a failing renderer ends this camera's stream, not the server
                with stream.cond:
                    stream.error = f"{type(exc).__name__}: {exc}"
                    stream.cond.notify_all()
                return
            with stream.cond:
                stream.jpeg = jpeg.tobytes()
                stream.count += 1
                stream.cond.notify_all()
            due += period
            self._stop.wait(max(0.0, due - time.monotonic()))

    def _serve_client(self, stream: _Stream, out: object) -> None:
        seen = 0
        write = out.write  # type: ignore[attr-defined]
        try:
            while not self._stop.is_set():
                with stream.cond:
                    stream.cond.wait_for(lambda last=seen: stream.count > last or bool(stream.error)  # type: ignore[misc]
                                         or self._stop.is_set(), timeout=1.0)
                    if stream.error or self._stop.is_set():
                        return
                    if stream.count == seen:
                        continue
                    seen, jpeg = stream.count, stream.jpeg
                write(b"--" + _BOUNDARY + b"\r\nContent-Type: image/jpeg\r\nContent-Length: "
                      + str(len(jpeg)).encode() + b"\r\n\r\n" + jpeg + b"\r\n")
        except (BrokenPipeError, ConnectionResetError):
            return
