"""`hil calibrate board`: the printable image of a calibration board, at a stated scale.

`--board SPEC` (as `hil calibrate camera --board`) gives the ChArUco board or chessboard the camera
calibration looks for; `--hand-eye` the ArUco grid that `hil calibrate hand-eye` looks for on the table.
The image is written at `--dpi` (default 300) with a white margin of one square; the printed lines say
how large a square (or marker) must come out, to check with a ruler: the calibration takes the printed
size as the truth, so a printer that scales the page scales every distance the bench measures.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

MM_PER_INCH = 25.4


def add_parser(sub: Any) -> None:
    """Register `hil calibrate board`."""
    p = sub.add_parser("board", help="write a calibration board's printable image (PNG) at a stated scale")
    kind = p.add_mutually_exclusive_group()
    kind.add_argument("--board", metavar="SPEC",
                      help="the camera calibration's board, as `hil calibrate camera --board` (default "
                           "charuco:7x5:0.03:0.022)")
    kind.add_argument("--hand-eye", action="store_true", help="the hand-eye calibration's ArUco grid (4 x 3 "
                                                              "DICT_4X4_50 markers, ids 10-21, 30 mm, 6 mm apart)")
    p.add_argument("--out", type=Path, required=True, metavar="BOARD.png", help="the image to write")
    p.add_argument("--dpi", type=int, default=300, metavar="N", help="printer dots per inch (300)")
    p.set_defaults(func=_board)


def _fail(message: str) -> int:
    print(f"hil calibrate board: {message}", file=sys.stderr)
    return 2


def _board(args: Any) -> int:
    import cv2

    if not 72 <= args.dpi <= 2400:
        return _fail(f"--dpi {args.dpi}: between 72 and 2400")
    if not args.out.parent.is_dir():
        return _fail(f"--out {args.out}: no such directory {args.out.parent}")
    px_per_m = args.dpi / MM_PER_INCH * 1000.0
    if args.hand_eye:
        from hil.calibration.table_board import TableBoard

        board = TableBoard()
        width, height = board.extent
        margin = round(board.side * px_per_m)
        size = (round(width * px_per_m) + 2 * margin, round(height * px_per_m) + 2 * margin)
        image = board.board.generateImage(size, marginSize=margin, borderBits=1)
        what = (f"hand-eye board: {board.size[0]} x {board.size[1]} DICT_4X4_50 markers, ids {board.ids[0]}-"
                f"{board.ids[-1]}; each marker's black square must print {board.side * 1e3:g} mm wide")
    else:
        from hil.calibration.board import Board, BoardSpecError, parse_board
        from hil.cli.calibrate_camera import DEFAULT_BOARD

        try:
            board_ = Board(parse_board(args.board or DEFAULT_BOARD))
        except BoardSpecError as exc:
            return _fail(str(exc))
        square_px = round(board_.spec.square * px_per_m)
        image = board_.image(square_px, margin_px=square_px)
        what = f"board {board_.spec}: each square must print {board_.spec.square * 1e3:g} mm wide"
    if not cv2.imwrite(str(args.out), image):
        return _fail(f"--out {args.out}: cannot write the image")
    h, w = image.shape[:2]
    print(f"{args.out}: {w} x {h} px at {args.dpi} dpi = {w / px_per_m * 1e3:.0f} x {h / px_per_m * 1e3:.0f} mm; "
          f"{what} (print at 100 %, no fit-to-page, and check with a ruler)")
    return 0
