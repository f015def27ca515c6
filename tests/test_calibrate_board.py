"""`hil calibrate board`: the printable boards are the ones the calibrations detect, at the stated scale."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from hil.calibration.board import Board, parse_board
from hil.calibration.table_board import TableBoard
from hil.cli import main

DPI = 100
PX_PER_M = DPI / 25.4 * 1000.0


def _read(path: Path, shrink: int = 1) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert image is not None
    return cv2.resize(image, None, fx=1 / shrink, fy=1 / shrink, interpolation=cv2.INTER_AREA) if shrink > 1 else image


@pytest.mark.parametrize("spec", ["charuco:7x5:0.03:0.022", "chessboard:9x6:0.025"])
def test_the_camera_board_prints_at_scale_and_is_detected_whole(tmp_path: Path, spec: str,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "board.png"
    assert main(["calibrate", "board", "--board", spec, "--out", str(out), "--dpi", str(DPI)]) == 0
    board = Board(parse_board(spec))
    found = board.detect(_read(out))
    assert found is not None and len(found.ids) == len(board.corners)  # every inner corner
    # neighbouring corners are one square apart on paper: the stated scale
    pitch = np.median(np.linalg.norm(np.diff(found.image_points[:board.spec.cols - 1], axis=0), axis=1))
    assert pitch == pytest.approx(board.spec.square * PX_PER_M, rel=0.01)
    assert f"each square must print {board.spec.square * 1e3:g} mm wide" in capsys.readouterr().out


def test_the_hand_eye_board_prints_every_marker_at_scale(tmp_path: Path) -> None:
    out = tmp_path / "hand_eye.png"
    assert main(["calibrate", "board", "--hand-eye", "--out", str(out), "--dpi", str(DPI)]) == 0
    board = TableBoard()
    image = _read(out)
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    corners, ids, _ = detector.detectMarkers(image)
    assert ids is not None and sorted(ids.ravel().tolist()) == list(board.ids)
    sides = [np.linalg.norm(c.reshape(4, 2)[1] - c.reshape(4, 2)[0]) for c in corners]
    assert np.median(sides) == pytest.approx(board.side * PX_PER_M, rel=0.02)


@pytest.mark.parametrize(("argv", "message"), [
    (["--out", "/no/such/dir/b.png"], "--out /no/such/dir/b.png: no such directory /no/such/dir"),
    (["--out", "b.png", "--dpi", "10"], "--dpi 10: between 72 and 2400"),
    (["--out", "b.png", "--board", "charuco:7x5:0.03"], "--board charuco:7x5:0.03"),
])
def test_bad_input_is_one_line_and_exit_2(argv: list[str], message: str, capsys: pytest.CaptureFixture[str],
                                          tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["calibrate", "board", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hil calibrate board: ") and message in err[0]
    assert not (tmp_path / "b.png").exists()
