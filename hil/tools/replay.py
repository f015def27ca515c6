"""`hil replay RUN.mcap [--save RUN.rrd] [--recover]`: a recorded session in the Rerun viewer or an .rrd."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TextIO

from recordings.errors import RecordingError


def run_replay(path: Path, save: Path | None, recover: bool, out: TextIO = sys.stdout) -> int:
    """Replay `path` into `save` (an .rrd) or a spawned viewer; 2 for bad input, 1 if no viewer can start."""
    from recordings.replay import ViewerUnavailable, load_recording, replay_to_rerun

    try:
        if save is not None and not save.parent.is_dir():
            raise RecordingError(f"{save}: the folder {save.parent} does not exist")
        recording = load_recording(path, recover=recover)
        stats = replay_to_rerun(recording, save=save, spawn=save is None)
    except ViewerUnavailable as exc:
        print(f"hil replay: {exc}", file=sys.stderr)
        return 1
    except RecordingError as exc:
        print(f"hil replay: {exc}", file=sys.stderr)
        return 2
    if stats.salvage:
        print(f"salvaged truncated {path}: {stats.salvage}", file=out)
    if save is not None:
        print(f"wrote {save} ({stats.messages} messages, {stats.duration_s:.1f} s)", file=out)
    else:
        print(f"sent {path} to the Rerun viewer ({stats.messages} messages, {stats.duration_s:.1f} s)", file=out)
    return 0
