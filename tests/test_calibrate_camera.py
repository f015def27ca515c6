"""`hil calibrate camera`: on the emulated bench and on the twin (through its MJPEG stream) the calibration
recovers the configured camera; poorly conditioned views are refused naming the missing view; bad input is
one line and exit 2; the bench file written keeps every other byte."""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import math
import re
import socket
from pathlib import Path

import numpy as np
import pytest

from hil.calibration.board import Board, BoardSpecError, Detection, parse_board
from hil.calibration.camera_intrinsics import Intrinsics, refusal
from hil.calibration.coverage import Coverage, Gain
from hil.cli import main
from hil.emulated.twin import BenchTwin
from hil.run.config import load_bench, load_scenario
from hil.run.config_files import builtin_config, set_toml_values
from sim_backends.mjpeg_camera import MjpegCameraServer
from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.board_motion import scripted_motion
from sim_backends.workcell.board_render import BoardRenderer, BoardTexture

#: the gripper camera the test bench renders: fx != fy, the principal point off-centre, barrel distortion
TRUTH = {"fx": 610.0, "fy": 598.0, "cx": 331.0, "cy": 236.0, "k1": -0.12, "k2": 0.05}
CAMERA_KEYS = ("fx", "fy", "cx", "cy", "distortion")


def _truth_bench(tmp_path: Path) -> Path:
    """The built-in bench with the TRUTH gripper camera, and a trailing comment on fx that must survive."""
    text = builtin_config("pulse_card_5dof.toml").read_text()
    text = set_toml_values(text, {"bench.cameras.gripper": {
        "fx": TRUTH["fx"], "fy": TRUTH["fy"], "cx": TRUTH["cx"], "cy": TRUTH["cy"],
        "distortion": [TRUTH["k1"], TRUTH["k2"], 0.0, 0.0, 0.0]}})
    text = text.replace("fx = 610.0\n", "fx = 610.0             # from the lens data sheet\n", 1)
    path = tmp_path / "bench.toml"
    path.write_text(text)
    return path


def _physical(text: str, sources: dict[str, str], device: str = "/dev/null") -> str:
    return set_toml_values(text, {"bench": {"kind": "physical", "device": device, "clock": "realtime"},
                                  **{f"bench.cameras.{n}": {"source": s} for n, s in sources.items()}})


def _assert_recovers_truth(gripper: object) -> None:
    for name in ("fx", "fy", "cx", "cy"):
        assert getattr(gripper, name) == pytest.approx(TRUTH[name], rel=0.005), name
    k1, k2, p1, p2, k3 = gripper.distortion  # type: ignore[attr-defined]
    assert abs(k1 - TRUTH["k1"]) < 0.01 and abs(k2 - TRUTH["k2"]) < 0.01
    assert (p1, p2, k3) == (0.0, 0.0, 0.0)


# --- the parts --------------------------------------------------------------------------------------------

def test_board_specs_parse_and_bad_ones_say_what_is_wrong() -> None:
    charuco = parse_board("charuco:7x5:0.03:0.022")
    assert (charuco.kind, charuco.squares, charuco.square, charuco.marker, charuco.dictionary) == \
        ("charuco", (7, 5), 0.03, 0.022, "DICT_5X5_100")
    chess = parse_board("chessboard:9x6:0.025")
    assert chess.squares == (10, 7) and chess.size == pytest.approx((0.25, 0.175))
    assert len(Board(charuco).corners) == 6 * 4 and len(Board(chess).corners) == 9 * 6
    for spec, why in [("charuco:7x5", "expected charuco:COLSxROWS"), ("hexboard:7x5:0.03", "unknown board kind"),
                      ("charuco:7by5:0.03:0.02", "is not COLSxROWS"), ("charuco:7x5:0.03:0.04", "smaller than"),
                      ("charuco:7x5:3cm:0.02", "is not a number"), ("charuco:7x5:0.03:0.02:DICT_9X9", "dictionary"),
                      ("charuco:12x10:0.03:0.02:DICT_4X4_50", "more than DICT_4X4_50's 50"),
                      ("chessboard:6x6:0.025", "no orientation")]:
        with pytest.raises(BoardSpecError, match=why):
            parse_board(spec)


@pytest.mark.parametrize("spec", ["charuco:7x5:0.03:0.022", "chessboard:9x6:0.025"])
def test_rendered_board_corners_are_found_where_the_distorted_camera_projects_them(spec: str) -> None:
    camera = PinholeCamera(fx=TRUTH["fx"], fy=TRUTH["fy"], cx=TRUTH["cx"], cy=TRUTH["cy"], k1=TRUTH["k1"],
                           k2=TRUTH["k2"])
    board = Board(parse_board(spec))
    renderer = BoardRenderer(camera, BoardTexture(board.image, board.spec.square))
    motion = scripted_motion(camera, board.spec.size, seed=3)
    errors = []
    for pose in motion.keys:  # tilted up to 40 deg, in the corners, where the distortion is strongest
        found = board.detect(renderer.render(pose, noise_sigma=1.5, rng=np.random.default_rng(0)))
        assert found is not None
        truth = camera.project_points(np.eye(4), found.object_points @ pose[:3, :3].T + pose[:3, 3])
        if board.spec.kind == "chessboard" and np.abs(found.image_points - truth).mean() > 5:
            # the symmetric pattern may be found turned by 180 deg
            truth = camera.project_points(np.eye(4), found.object_points[::-1] @ pose[:3, :3].T + pose[:3, 3])
        errors.append(found.image_points - truth)
    error = np.concatenate(errors)
    distance = np.linalg.norm(error, axis=1)
    assert np.linalg.norm(error.mean(axis=0)) < 0.05  # px: no bias (a half-pixel slip of the texture would show)
    assert np.sqrt(np.mean(distance ** 2)) < 0.2 and np.percentile(distance, 95) < 0.4  # px
    # (the largest errors, up to ~1 px, are the detector's on far boards tilted 40 deg: squares ~15 px across)


def test_the_scripted_person_moves_the_board_continuously_and_reproducibly() -> None:
    camera = PinholeCamera(k1=TRUTH["k1"], k2=TRUTH["k2"])
    size = parse_board("charuco:7x5:0.03:0.022").size
    motion = scripted_motion(camera, size, seed=1)
    poses = motion.frames(30.0)
    assert len(poses) == math.floor(motion.duration * 30.0) + 1 > 200
    steps = [np.linalg.norm(b[:3, 3] - a[:3, 3]) for a, b in itertools.pairwise(poses)]
    turns = [math.degrees(math.acos(np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2, -1, 1)))
             for a, b in itertools.pairwise(poses)]
    assert max(steps) < 0.03 and max(turns) < 10.0  # a hand at 30 fps (< 0.9 m/s, < 300 deg/s): no jumps
    np.testing.assert_allclose(motion.pose_at(motion.move_s * 3), motion.keys[3], atol=1e-12)
    again = scripted_motion(camera, size, seed=1)
    assert all(np.array_equal(a, b) for a, b in zip(motion.keys, again.keys, strict=True))
    looped = scripted_motion(camera, size, seed=1, loop=True)
    np.testing.assert_allclose(looped.pose_at(looped.move_s * len(looped.keys)), looped.keys[0], atol=1e-12)
    flat = scripted_motion(camera, size, "flat", seed=1)
    assert all(abs(k[2, 2] - 1.0) < 1e-12 for k in flat.keys)  # the board's normal along the optical axis


def test_a_view_is_kept_only_when_it_adds_image_cells_or_a_tilt() -> None:
    def view(u0: float, v0: float) -> Detection:
        uv = np.array([[u0, v0], [u0 + 30, v0], [u0, v0 + 30], [u0 + 30, v0 + 30]])
        return Detection(np.arange(4), np.zeros((4, 3)), uv)

    coverage = Coverage((640, 480))
    centre, tilted = view(300, 220), (math.radians(30), 0.0)
    assert coverage.gain(centre, (0.0, 0.0)) == Gain(cells=4, new_tilt=True)
    coverage.add(centre, (0.0, 0.0))
    assert not coverage.gain(centre, (0.0, 0.0))  # the same view again adds nothing
    assert coverage.gain(centre, tilted) == Gain(cells=0, new_tilt=True)
    assert coverage.gain(view(5, 5), (0.0, 0.0)) == Gain(cells=1, new_tilt=False)
    coverage.add(centre, tilted)
    rows = coverage.text_map().splitlines()
    assert rows[3] == "       |...22...|" and rows[4] == "       |...22...|"  # both views over 4 cells
    assert rows[8] == "tilt x -60 ......|1..1.. +60 deg" and rows[9] == "tilt y -60 ......|2..... +60 deg"
    assert coverage.missing(3) == ("only 2 views added coverage, at least 3 are needed: keep moving the board "
                                   "through the whole view")
    assert coverage.missing(2) == ("no view covers the image's left edge: hold the board so that it reaches the "
                                   "left edge")


def test_a_result_with_a_large_rms_or_an_uncertain_focal_length_is_refused() -> None:
    std = {"fx": 0.3, "fy": 0.3, "cx": 0.2, "cy": 0.2, "k1": 0.001, "k2": 0.003}
    good = Intrinsics(610.0, 598.0, 331.0, 236.0, (-0.12, 0.05, 0.0, 0.0, 0.0), std, 0.08, 40, 960)
    assert refusal(good) is None
    assert good.lines()[0] == "fx 610.00 ± 0.30 px" and good.lines()[4] == "k1 -0.1200 ± 0.0010"
    blurred = dataclasses.replace(good, rms=1.7)
    assert refusal(blurred) == ("the RMS reprojection error is 1.70 px, above 1 px: the corners do not fit one camera "
                                "model (a blurred or bent board, or frames from a moving board)")
    assert refusal(blurred, max_rms=2.0) is None
    vague = dataclasses.replace(good, std={**std, "fy": 9.0})
    assert refusal(vague) == ("fy is 598.0 ± 9.0 px, more than 1 % uncertain: add views with the board tilted more "
                              "steeply and nearer the image's edges")


# --- on the emulated bench ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, int, str]:
    """The built-in bench as shipped (a nominal 600 px camera without distortion; a comment on fx that must survive)
    calibrated once on the emulated bench against a twin with the TRUTH camera: (bench, written copy, exit code,
    stdout)."""
    import contextlib
    import io

    tmp = tmp_path_factory.mktemp("calibrated")
    truth = _truth_bench(tmp).rename(tmp / "truth.toml")
    bench = tmp / "bench.toml"
    bench.write_text(builtin_config("pulse_card_5dof.toml").read_text().replace(
        "fx = 600.0\n", "fx = 600.0             # from the lens data sheet\n"))
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["calibrate", "camera", "--bench", str(bench), "--camera", "gripper", "--twin", str(truth)])
    return bench, tmp / "bench.calibrated.toml", code, out.getvalue()


def test_on_the_emulated_bench_the_calibration_recovers_the_twins_camera_from_a_nominal_one(
        calibrated: tuple[Path, Path, int, str]) -> None:
    bench, written, code, stdout = calibrated
    assert code == 0
    assert f"bench file written: {written}" in stdout
    for name in ("fx", "fy", "cx", "cy"):
        assert re.search(rf"^{name} \d+\.\d\d ± 0\.\d\d px$", stdout, re.M), name
    rms = float(re.search(r"RMS reprojection error (\d+\.\d+) px \((\d+) views", stdout)[1])  # type: ignore[index]
    assert rms < 0.3
    _assert_recovers_truth(load_bench(written).gripper)
    assert re.search(r"^twin truth: fx 610, fy 598, cx 331, cy 236, k1 -0.12, k2 0.05: error at most 0\.\d+% ", stdout,
                     re.M), stdout
    assert load_bench(bench).gripper.fx == 600.0  # the original is untouched


def test_a_twin_whose_camera_has_another_size_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    truth = tmp_path / "truth.toml"
    small = {"width": 320, "height": 240, "cx": 160.0, "cy": 120.0, "reference_pixel": [160.0, 160.0]}
    text = builtin_config("pulse_card_5dof.toml").read_text()
    truth.write_text(set_toml_values(text, {"bench.cameras.gripper": small}))
    assert main(["calibrate", "camera", "--camera", "gripper", "--twin", str(truth), "--out",
                 str(tmp_path / "out.toml")]) == 2
    assert capsys.readouterr().err.strip() == (f"hil calibrate camera: --twin {truth}: its gripper camera is 320x240, "
                                               "the bench's 640x480")


def test_the_bench_file_written_keeps_its_comments_and_every_other_key(
        calibrated: tuple[Path, Path, int, str]) -> None:
    bench, written, _, _ = calibrated
    before, after = bench.read_text().splitlines(), written.read_text().splitlines()
    changed = [line for line in difflib.ndiff(before, after) if line[:2] in ("- ", "+ ")]
    assert len(changed) == 2 * len(CAMERA_KEYS)
    gripper_table = before.index("[bench.cameras.gripper]")
    for line in changed:
        key = line[2:].split("=")[0].strip()
        assert key in CAMERA_KEYS, line
    for i, (old, new) in enumerate(zip(before, after, strict=True)):  # same lines, in the same places
        if old != new:
            assert i > gripper_table and old.split("=")[0] == new.split("=")[0]
    assert "# from the lens data sheet" in after[before.index(next(x for x in before if x.startswith("fx = 600.0")))]
    assert load_bench(written).overhead == load_bench(bench).overhead
    assert sorted(p.name for p in written.parent.iterdir()) == ["bench.calibrated.toml", "bench.toml", "truth.toml"]


def test_with_write_the_bench_file_is_calibrated_in_place(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bench = _truth_bench(tmp_path)
    original = bench.read_text()
    code = main(["calibrate", "camera", "--bench", str(bench), "--camera", "gripper", "--write",
                 "--board", "chessboard:9x6:0.025", "--seed", "2"])
    assert code == 0 and f"bench file written: {bench}" in capsys.readouterr().out
    assert bench.read_text() != original and not (tmp_path / "bench.calibrated.toml").exists()
    _assert_recovers_truth(load_bench(bench).gripper)


@pytest.mark.parametrize(("motion", "missing"), [
    ("flat", "no view tilts the board about its x axis by more than 20 deg"),
    ("corner", "no view covers the image's right edge"),
])
def test_degenerate_views_are_refused_naming_the_missing_view(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                              motion: str, missing: str) -> None:
    bench = _truth_bench(tmp_path)
    code = main(["calibrate", "camera", "--bench", str(bench), "--camera", "gripper", "--motion", motion])
    err = capsys.readouterr().err
    assert code == 1
    assert f"hil calibrate camera: refused: {missing}" in err
    assert not (tmp_path / "bench.calibrated.toml").exists()


def test_too_few_views_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["calibrate", "camera", "--bench", str(_truth_bench(tmp_path)), "--camera", "gripper",
                 "--max-frames", "6"])
    assert code == 1
    assert re.search(r"refused: only [1-6] views? added coverage, at least 10 are needed", capsys.readouterr().err)


# --- bad input: one line, exit 2 -----------------------------------------------------------------------------

def test_bad_board_spec_unknown_camera_and_unreadable_bench_are_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["calibrate", "camera", "--camera", "gripper", "--board", "charuco:7x5:0.03"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "hil calibrate camera: --board charuco:7x5:0.03: expected charuco:COLSxROWS:SQUARE:MARKER[:DICT] or "
        "chessboard:COLSxROWS:SQUARE (sizes in metres)"]
    with pytest.raises(SystemExit) as exit_:
        main(["calibrate", "camera", "--camera", "side"])
    assert exit_.value.code == 2
    assert "invalid choice: 'side'" in capsys.readouterr().err
    broken = tmp_path / "broken.toml"
    broken.write_text("[bench\n")
    assert main(["calibrate", "camera", "--bench", str(broken), "--camera", "overhead"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert main(["calibrate", "camera", "--camera", "overhead", "--write"]) == 2  # the built-in file stays as shipped
    assert "built-in bench file; write a copy with --out" in capsys.readouterr().err


def test_a_camera_that_cannot_be_opened_is_one_line_and_exit_2(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    bench = tmp_path / "physical.toml"
    missing = tmp_path / "no_such_camera.mjpg"
    bench.write_text(_physical(builtin_config("pulse_card_5dof.toml").read_text(),
                               {"overhead": "0", "gripper": str(missing)}))
    assert main(["calibrate", "camera", "--bench", str(bench), "--camera", "gripper"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"hil calibrate camera: {bench}: bench.cameras.gripper.source: camera {missing}: cannot open (no such file)"]
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        url = f"http://127.0.0.1:{s.getsockname()[1]}/gripper.mjpg"
    bench.write_text(_physical(builtin_config("pulse_card_5dof.toml").read_text(), {"overhead": "0", "gripper": url}))
    assert main(["calibrate", "camera", "--bench", str(bench), "--camera", "gripper"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"hil calibrate camera: {bench}: bench.cameras.gripper.source: camera {url}: cannot open (cannot decode or "
        "connect)"]


def test_a_board_never_seen_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    wall = np.full((480, 640, 3), 120, np.uint8)
    with MjpegCameraServer({"gripper": lambda: wall}, fps=60.0) as server:
        bench = tmp_path / "physical.toml"
        bench.write_text(_physical(builtin_config("pulse_card_5dof.toml").read_text(),
                                   {"overhead": "0", "gripper": server.url("gripper")}))
        code = main(["calibrate", "camera", "--bench", str(bench), "--camera", "gripper", "--max-frames", "12"])
    err = capsys.readouterr().err
    assert code == 2
    banner, error = err.strip().splitlines()  # what the command does, then why it stopped
    assert banner.startswith("hil calibrate camera: gripper (camera http://127.0.0.1:")
    assert error == (
        "hil calibrate camera: the board charuco:7x5:0.03:0.022:DICT_5X5_100 was never seen in 12 frames of the "
        f"gripper camera (camera {server.url('gripper')}): is it the board printed, and in view?")


def test_a_bad_calibration_board_for_the_twin_is_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["emulate", "bench", "--calibration", "camera", "--board", "charuco:7x5:0.03:0.05"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "hil emulate: --board charuco:7x5:0.03:0.05: the marker (0.05 m) must be smaller than the "
        "square (0.03 m)"]


# --- on the twin, through its MJPEG stream -------------------------------------------------------------------

def test_on_the_twin_a_nominal_bench_file_is_calibrated_to_the_twins_camera(tmp_path: Path,
                                                                          capsys: pytest.CaptureFixture[str]) -> None:
    truth = load_bench(_truth_bench(tmp_path))
    nominal = {"fx": 600.0, "fy": 600.0, "cx": 320.0, "cy": 240.0, "distortion": [0.0] * 5}
    board = Board(parse_board("charuco:7x5:0.03:0.022"))
    with BenchTwin(truth, load_scenario(), board=board, board_camera="gripper") as twin:
        physical = tmp_path / "twin.toml"
        physical.write_text(set_toml_values(twin.physical_bench_text(), {"bench.cameras.gripper": nominal}))
        assert load_bench(physical).gripper.fx == 600.0 and not load_bench(physical).emulated
        code = main(["calibrate", "camera", "--bench", str(physical), "--camera", "gripper", "--timeout", "40"])
    out = capsys.readouterr().out
    assert code == 0, out
    _assert_recovers_truth(load_bench(tmp_path / "twin.calibrated.toml").gripper)
