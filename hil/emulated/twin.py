"""`hil emulate bench`: the emulated twin of a physical bench, reachable only through real transports.

The arm is the bench file's emulated arm (chosen by its driver name: the pulse card or the
Dynamixel bus on a pty) in real-time mode; the two cameras are MJPEG
streams over HTTP (sim_backends/mjpeg_camera.py) rendering the simulated world; the world steps
on the wall clock from the arm's TRUE motor positions and jaw closure. A physical
bench file pointing at them (`physical_bench_text`) makes `hil run` take the physical code path
end to end: pyserial on a device path, `cv2.VideoCapture` on stream URLs, the grabber threads,
the real-time clock. Only the physics is simulated; the twin is also the judge of where each
object really went (`placements`).
"""

from __future__ import annotations

import contextlib
import json
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from control.controllers import UnknownController, controller_class
from control.kinematics import forward, yaw_of
from hil.calibration.board import Board
from hil.emulated.board_view import BoardView
from hil.emulated.exported import export_device
from hil.emulated.serve import until_signal
from hil.run.cameras import DEFAULT_OBJECT_TOP, pinhole_model, twin_gripper_mount
from hil.run.config import BenchConfig, ScenarioConfig
from hil.run.config_files import BenchConfigError, set_toml_values
from hil.run.cpu_wakeup import cpu_wakeup_held
from hil.run.fault_plan import CAMERA_FAULTS, UNPLUG, WIRE_FAULTS, FaultPlan
from hil.run.realtime_priority import realtime_priority
from hil.run.tasks import make_workcell
from sim_backends.emulated_arm import EmulatedArmError, EmulatorOptions, WireFaults, make_emulated_arm
from sim_backends.mjpeg_camera import MjpegCameraServer
from sim_backends.workcell import WorkCell
from sim_backends.workcell.layout import DEFAULT_MARKERS
from sim_backends.workcell.render import overhead_camera_pose, render


class BenchTwin:
    """Card, cameras and world of an emulated bench, served until `stop()` (or the `with` block ends)."""

    def __init__(self, bench: BenchConfig, scenario: ScenarioConfig, *, seed: int | None = None,
                 fps: float = 30.0, world_hz: float = 200.0, port: int = 0, faults: WireFaults | None = None,
                 plan: FaultPlan | None = None, board: Board | None = None, board_camera: str = "gripper",
                 board_motion: str = "sweep", cell: WorkCell | None = None) -> None:
        """`plan`'s faults at periods are applied on the twin's clock (period x the bench's period after
        start); its camera faults are refused (the MJPEG streams have none). With a calibration `board`, a
        person moves it in front of `board_camera` (`board_motion`, looping on the wall clock from start) for
        rehearsing `hil calibrate camera`. `cell`: the world's table instead of the scenario's work cell (a
        calibration's: hil/calibration/)."""
        self.bench, self.scenario = bench, scenario
        self.pending = [] if plan is None else list(plan.at)
        for f in self.pending:
            if f.fault in CAMERA_FAULTS:
                raise BenchConfigError(f"hil emulate bench: fault {f.fault!r}: the twin's MJPEG cameras take no "
                                       "injected faults (hil run applies them on an emulated bench)")
        self.seed = scenario.seed if seed is None else seed
        try:
            self.emulator = make_emulated_arm(bench.driver, EmulatorOptions(mode="realtime", period_s=bench.period_s,
                                                                            faults=faults, seed=self.seed))
        except EmulatedArmError as exc:
            raise BenchConfigError(f"{bench.path}: {exc}") from None
        if plan is not None:
            plan.check(self.emulator.FAULTS, self.emulator.joint_names)
        self.cell = cell if cell is not None else make_workcell(scenario, self.seed)
        self.world = self.cell.to_point_world()
        self.lock = threading.Lock()
        self.arm = bench.arm.dh
        top = max((o.visible_height for o in self.cell.objects), default=DEFAULT_OBJECT_TOP)
        try:  # the gripper camera is mounted for the scenario's controller's travel height, as in `hil run`
            travel = controller_class(scenario.controller).travel_height
        except UnknownController as exc:
            raise BenchConfigError(f"{scenario.path}: scenario.controller: {exc}") from None
        self.mount = twin_gripper_mount(bench, travel, top)
        self.overhead_pose = overhead_camera_pose(bench.overhead_height, bench.overhead_above)
        rng_over, rng_grip = np.random.default_rng(self.seed), np.random.default_rng(self.seed + 1)
        over_cam, grip_cam = pinhole_model(bench.overhead), pinhole_model(bench.gripper)
        self._tool = forward(self.arm, np.zeros(len(self.arm.links)))
        renderers: dict[str, Callable[[], np.ndarray]] = {
            "overhead": lambda: render(self._scene(), self.overhead_pose, over_cam, rng=rng_over),
            "gripper": lambda: render(self._scene(), self.mount.camera_pose(self._tool_pose()), grip_cam,
                                      rng=rng_grip)}
        self._started = time.monotonic()
        self.board_note = "" if board is None else (f"calibration board {board.spec} moving in front of the "
                                                    f"{board_camera} camera ({board_motion})")
        if board is not None:
            view = BoardView(bench, board_camera, board, board_motion, seed=self.seed, loop=True)
            scene = renderers[board_camera]
            renderers[board_camera] = lambda: view.frame(time.monotonic() - self._started, scene())
        self.cameras = MjpegCameraServer(renderers, fps=fps, port=port)
        self.world_period = 1.0 / world_hz
        self._stop = threading.Event()
        self._world_thread = threading.Thread(target=self._world_loop, name="twin world", daemon=True)
        self.world_steps = 0
        self._device = ""
        self._unexport: Callable[[], None] = lambda: None

    # --- what the outside sees -----------------------------------------------------------------
    @property
    def device_path(self) -> str:
        """The emulated arm's device string as another process opens it (a pty; socketcand for a CAN bus)."""
        return self._device or self.emulator.device

    def camera_url(self, name: str) -> str:
        """A camera's MJPEG stream URL."""
        return self.cameras.url(name)

    def placements(self) -> list[dict[str, Any]]:
        """Every release so far, judged by the simulated world (the ground truth)."""
        with self.lock:
            return [{"object": p.object, "hole": p.hole, "correct": p.correct, "reason": p.reason}
                    for p in self.world.placements]

    def physical_bench_text(self) -> str:
        """The bench file, made physical: kind, device, real-time clock and the two stream URLs."""
        cameras = {f"bench.cameras.{name}": {"source": self.camera_url(name)} for name in ("overhead", "gripper")}
        return set_toml_values(self.bench.path.read_text(), {
            "bench": {"kind": "physical", "device": self.device_path, "clock": "realtime"}, **cameras})

    # --- lifecycle -----------------------------------------------------------------------------
    def start(self) -> BenchTwin:
        """Start the card, the world and the camera streams."""
        self._started = time.monotonic()
        self.emulator.start()
        self._device, self._unexport = export_device(self.emulator)
        self._step_world()
        self._world_thread.start()
        self.cameras.start()
        return self

    def stop(self) -> None:
        """Stop everything (idempotent)."""
        self._stop.set()
        self.cameras.stop()
        if self._world_thread.is_alive():
            self._world_thread.join(timeout=2.0)
        self._unexport()
        self.emulator.stop()

    def __enter__(self) -> BenchTwin:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    # --- the world -----------------------------------------------------------------------------
    def _scene(self) -> WorkCell:
        with self.lock:
            return self.cell.with_point_world(self.world)

    def _tool_pose(self) -> np.ndarray:
        with self.lock:
            return self._tool.copy()

    def _step_world(self) -> None:
        while self.pending and self.pending[0].period * self.bench.period_s <= self.world_steps * self.world_period:
            f = self.pending.pop(0)
            if f.fault == UNPLUG:
                self.emulator.unplug()
            elif f.fault in WIRE_FAULTS:
                self.emulator.wire_fault(f.fault, f.count)
            else:
                self.emulator.inject(f.fault, f.joint)
        q = self.emulator.true_joint_angles()
        closure = self.emulator.true_gripper_closure()
        tool = forward(self.arm, q)
        with self.lock:
            self._tool = tool
            self.world.step(tool[:3, 3], yaw_of(tool), 0.0 if closure is None else closure)
            self.world_steps += 1

    def _world_loop(self) -> None:
        while not self._stop.wait(self.world_period):
            self._step_world()


def serve_bench(bench: BenchConfig, scenario: ScenarioConfig, *, seed: int | None, fps: float,
                write_bench: Path | None, placements: Path | None, corrupt: float = 0.0, drop: float = 0.0,
                plan: FaultPlan | None = None, board: Board | None = None, board_camera: str = "gripper",
                board_motion: str = "sweep", cell: WorkCell | None = None) -> int:
    """`hil emulate bench`: print the device and camera URLs, serve until SIGINT/SIGTERM, report placements.
    `plan` (`--faults PLAN.toml`) adds its wire faults to `corrupt`/`drop` (the larger of each) and its
    faults at periods on the twin's clock; `board` (`--calibration camera --board`) is moved in front of
    `board_camera`."""
    wire = plan.wire(seed or 0) if plan is not None else None
    faults = WireFaults(corrupt=max(corrupt, wire.corrupt if wire else 0.0), drop=max(drop, wire.drop if wire else 0.0),
                        seed=wire.seed if wire else seed or 0, delay=wire.delay if wire else 0.0,
                        delay_s=wire.delay_s if wire else 0.0)
    with contextlib.ExitStack() as stack:
        # the stand-in for hardware answers like hardware: on the real-time scheduler where allowed
        print(f"emulated bench: {stack.enter_context(realtime_priority())}", file=sys.stderr, flush=True)
        if bench.hold_cpu_wakeup:  # as `hil run` does: every pty hop and camera frame wakes a CPU
            print(f"emulated bench: {stack.enter_context(cpu_wakeup_held())}", file=sys.stderr, flush=True)
        twin = BenchTwin(bench, scenario, seed=seed, fps=fps, faults=faults, plan=plan, board=board,
                         board_camera=board_camera, board_motion=board_motion, cell=cell)
        return _serve(twin, fps, write_bench, placements)


def _serve(twin: BenchTwin, fps: float, write_bench: Path | None, placements: Path | None) -> int:
    """Serve `twin` until SIGINT/SIGTERM; print its placements (and write them to `placements`)."""
    with twin, until_signal() as stopped:
        # The first line is the same contract as `hil emulate pulse-card`: "device: PATH".
        print(f"device: {twin.device_path}")
        print(f"camera overhead: {twin.camera_url('overhead')}")
        print(f"camera gripper: {twin.camera_url('gripper')}")
        if write_bench is not None:
            write_bench.write_text(twin.physical_bench_text())
            print(f"bench file: {write_bench}")
        if twin.board_note:
            print(twin.board_note)
        targets = f", {len(twin.cell.targets)} targets" if twin.cell.targets else ""
        markers = len(twin.cell.markers) - len(DEFAULT_MARKERS)
        targets += f", {markers} board markers" if markers > 0 else ""
        print(f"emulated bench: {len(twin.cell.objects)} objects{targets}, seed {twin.seed}, cameras at {fps:g} fps; "
              "Ctrl-C stops it", flush=True)
        stopped.wait()
    done = twin.placements()
    for p in done:
        print(f"placement: {p['object']} -> {p['hole'] or 'nowhere'}: {'correct' if p['correct'] else 'wrong'} "
              f"({p['reason']})")
    if placements is not None:
        placements.write_text(json.dumps({"placements": done, "camera_errors": twin.cameras.errors}, indent=2) + "\n")
    print(f"emulated bench stopped: {sum(p['correct'] for p in done)}/{len(twin.cell.objects)} objects placed "
          "correctly", flush=True)
    return 0
