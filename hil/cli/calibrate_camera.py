"""`hil calibrate camera`: a camera's intrinsics and distortion from a board moved through its view, written into
the bench file.

Frames come from the bench's camera: on a physical bench its configured `source` (a device, a video file, or
the twin's MJPEG stream: `hil emulate bench --calibration camera --board ... --write-bench`), on an emulated bench the
rendered camera with a scripted person moving the board (`--motion`), through the bench file's intrinsics,
distortion and mount. Only frames that add coverage are kept (a text map on stderr shows it growing); the
calibration is refused, naming the missing view, when it would be poorly conditioned. The result goes to a copy
of the bench file (`--out`, default `<bench>.calibrated.toml`) or, with `--write`, into the file itself; comments
and every other key are kept.

Exit codes: 0 written, 1 refused, 2 bad input (board spec, bench file, a camera that does not open or a board
never seen), 130 interrupted.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hil.calibration.coverage import Coverage

#: the default board: a 7 x 5 squares ChArUco board, 30 mm squares, 22 mm DICT_5X5_100 markers
DEFAULT_BOARD = "charuco:7x5:0.03:0.022"


def add_parser(sub: Any) -> None:
    """Register `hil calibrate camera`."""
    p = sub.add_parser("camera", help="a camera's intrinsics and distortion from a ChArUco board or chessboard moved "
                                      "through its view, written into the bench file")
    p.add_argument("--bench", type=Path, metavar="BENCH",
                   help="bench TOML (default: the built-in emulated 5-DOF pulse-card bench)")
    p.add_argument("--camera", required=True, choices=["overhead", "gripper"], help="which of the bench's cameras")
    p.add_argument("--board", default=DEFAULT_BOARD, metavar="SPEC",
                   help="charuco:COLSxROWS:SQUARE:MARKER[:DICT] (squares; metres) or chessboard:COLSxROWS:SQUARE "
                        f"(inner corners; metres), e.g. chessboard:9x6:0.025 (default {DEFAULT_BOARD})")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--out", type=Path, metavar="OUT.toml",
                       help="write the calibrated bench file here (default: BENCH's stem + .calibrated.toml next to "
                            "it; in the current directory for a built-in bench)")
    where.add_argument("--write", action="store_true", help="write the result into BENCH itself")
    p.add_argument("--min-views", type=int, default=10, metavar="N",
                   help="fewest kept views a calibration may use (10)")
    p.add_argument("--views", type=int, default=30, metavar="N",
                   help="stop once the coverage is complete and N views are kept (30)")
    p.add_argument("--max-rms", type=float, default=1.0, metavar="PX",
                   help="refuse an RMS reprojection error above this [px] (1.0)")
    p.add_argument("--max-frames", type=int, default=0, metavar="N",
                   help="stop after N frames (0: no limit; an emulated bench stops at the motion's end)")
    p.add_argument("--timeout", type=float, default=120.0, metavar="S",
                   help="physical bench: stop after S seconds of frames (120)")
    p.add_argument("--motion", choices=["sweep", "flat", "corner"], default="sweep",
                   help="emulated bench: the scripted board motion (sweep; flat and corner rehearse a refusal)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="emulated bench: seed of the motion and noise (0)")
    p.add_argument("--twin", type=Path, metavar="TRUTH.toml",
                   help="emulated bench only: rehearse against a twin built from this bench file (the board is "
                        "rendered through its camera, the truth the result is compared with)")
    p.set_defaults(func=_calibrate_camera)


def _fail(message: str) -> int:
    print(f"hil calibrate camera: {message}", file=sys.stderr)
    return 2


@contextlib.contextmanager
def _quiet_native_logs() -> Iterator[None]:
    """OpenCV's and FFmpeg's own warnings off while a physical camera is read (a camera that does not open is
    then our one line, not three native ones)."""
    import os

    import cv2

    level = cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    env = os.environ.get("OPENCV_FFMPEG_LOGLEVEL")
    os.environ["OPENCV_FFMPEG_LOGLEVEL"] = "-8"  # AV_LOG_QUIET, read when FFmpeg's backend starts
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(level)
        if env is None:
            os.environ.pop("OPENCV_FFMPEG_LOGLEVEL", None)
        else:
            os.environ["OPENCV_FFMPEG_LOGLEVEL"] = env


def _physical_frames(source: int | str, where: str, size: tuple[int, int], stack: contextlib.ExitStack,
                     timeout_s: float) -> Iterator[Any]:
    """New frames of a physical camera until `timeout_s`; a camera that fails before its first frame is a
    BenchConfigError (exit 2), one that ends later (a video file's end) ends the frames."""
    from drivers.cameras import CameraError, LatestFrameCamera
    from hil.run.config_files import BenchConfigError

    try:
        camera = stack.enter_context(LatestFrameCamera.open(source))
        first = camera.read()
    except CameraError as exc:
        raise BenchConfigError(f"{where}: {exc}") from None
    h, w = first.image.shape[:2]
    if (w, h) != size:
        raise BenchConfigError(f"{where}: camera {source} delivers {w}x{h} frames, the bench file says "
                               f"{size[0]}x{size[1]} (the intrinsics belong to that size)")

    def frames() -> Iterator[Any]:
        deadline, last = time.monotonic() + timeout_s, first.index
        yield first.image
        while time.monotonic() < deadline:
            try:
                frame = camera.read()
            except CameraError as exc:
                print(f"hil calibrate camera: {exc}: calibrating with the frames so far", file=sys.stderr)
                return
            if frame.index == last:
                time.sleep(0.002)
                continue
            last = frame.index
            yield frame.image

    return frames()


def _progress(coverage: Coverage, frame: int, what: str) -> None:
    print(f"view {coverage.views} (frame {frame}): {what}", file=sys.stderr)
    if coverage.views % 5 == 0:
        print(coverage.text_map(), file=sys.stderr, flush=True)


def _calibrate_camera(args: Any) -> int:
    from hil.run.config_files import BenchConfigError

    try:
        return _calibrate(args)
    except BenchConfigError as exc:  # one line naming this command, exit 2
        return _fail(str(exc))


def _calibrate(args: Any) -> int:
    import itertools

    from hil.calibration.bench_file import load_twin, output_path, write_values
    from hil.calibration.board import Board, BoardSpecError, parse_board
    from hil.calibration.camera_intrinsics import calibrate, refusal
    from hil.calibration.camera_views import collect_views
    from hil.run.config import load_bench
    from hil.run.config_files import BenchConfigError

    try:
        board = Board(parse_board(args.board))
    except BoardSpecError as exc:
        return _fail(str(exc))
    for name, value in (("--min-views", args.min_views), ("--views", args.views)):
        if value < 3:
            return _fail(f"{name} {value}: at least 3 views")
    if not args.max_rms > 0 or args.max_frames < 0 or not args.timeout > 0:
        return _fail("--max-rms and --timeout must be > 0, --max-frames >= 0")
    bench = load_bench(args.bench)
    twin = load_twin(bench, args.twin)
    out = output_path(bench.path, args.out, args.write)
    cfg = bench.overhead if args.camera == "overhead" else bench.gripper
    size = (cfg.width, cfg.height)
    truth = None if twin is None else twin.overhead if args.camera == "overhead" else twin.gripper
    if truth is not None and (truth.width, truth.height) != size:
        return _fail(f"--twin {args.twin}: its {args.camera} camera is {truth.width}x{truth.height}, the bench's "
                     f"{size[0]}x{size[1]}")
    with contextlib.ExitStack() as stack:
        if bench.emulated:
            from hil.emulated.board_view import emulated_frames

            frames: Iterator[Any] = emulated_frames(twin or bench, args.camera, board, args.motion, seed=args.seed)
            source = f"emulated {args.camera} camera, {args.motion} motion"
        else:
            where = f"{bench.path}: bench.cameras.{args.camera}.source"
            stack.enter_context(_quiet_native_logs())
            frames = _physical_frames(cfg.source, where, size, stack, args.timeout)
            source = f"camera {cfg.source}"
        if args.max_frames:
            frames = itertools.islice(frames, args.max_frames)
        print(f"hil calibrate camera: {args.camera} ({source}), board {board.spec}: move the board through the "
              "whole view, tilted", file=sys.stderr, flush=True)
        got = collect_views(frames, board, size, cfg.matrix, cfg.dist_coeffs, min_views=args.min_views,
                            enough_views=args.views, progress=_progress)
    if got.seen == 0:
        return _fail(f"the board {board.spec} was never seen in {got.frames} frames of the {args.camera} camera "
                     f"({source}): is it the board printed, and in view?")
    print(got.coverage.text_map(), file=sys.stderr)
    print(f"{got.coverage.views} views kept of {got.seen} frames showing the board ({got.frames} read)")
    missing = got.coverage.missing(args.min_views)
    if missing is not None:
        print(f"hil calibrate camera: refused: {missing}", file=sys.stderr)
        return 1
    result = calibrate(got.views, size)
    for line in result.lines():
        print(line)
    if truth is not None:
        k1, k2 = truth.distortion[:2]
        errors = [abs(result.fx / truth.fx - 1), abs(result.fy / truth.fy - 1), abs(result.cx / truth.cx - 1),
                  abs(result.cy / truth.cy - 1)]
        print(f"twin truth: fx {truth.fx:g}, fy {truth.fy:g}, cx {truth.cx:g}, cy {truth.cy:g}, k1 {k1:g}, k2 {k2:g}: "
              f"error at most {max(errors):.3%} in fx, fy, cx, cy; {abs(result.distortion[0] - k1):.4f} in k1, "
              f"{abs(result.distortion[1] - k2):.4f} in k2")
    why = refusal(result, max_rms=args.max_rms)
    if why is not None:
        print(f"hil calibrate camera: refused: {why}", file=sys.stderr)
        return 1
    values = {"fx": round(result.fx, 3), "fy": round(result.fy, 3), "cx": round(result.cx, 3),
              "cy": round(result.cy, 3), "distortion": [round(float(k), 6) for k in result.distortion]}
    try:  # only a bench file the bench accepts replaces anything
        write_values(bench.path, out, {f"bench.cameras.{args.camera}": values})
    except BenchConfigError as exc:
        print(f"hil calibrate camera: refused: the bench does not accept the result: {exc}", file=sys.stderr)
        return 1
    print(f"bench file written: {out} ([bench.cameras.{args.camera}] fx, fy, cx, cy, distortion)")
    return 0
