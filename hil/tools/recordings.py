"""`hil inspect` and `hil recover`: what a recording holds, and a truncated one made whole."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, TextIO

from recordings import Recording, RecordingError, read_recording, recover_recording


def inspection(recording: Recording) -> dict[str, Any]:
    """The facts `hil inspect` prints, as one JSON-able dict."""
    return {
        "path": str(recording.path),
        "duration_s": recording.duration_s,
        "messages": recording.message_count,
        "channels": [
            {"topic": info.topic, "schema": info.schema_name, "schema_encoding": info.schema_encoding,
             "message_encoding": info.message_encoding, "count": info.count, "rate_hz": info.rate_hz}
            for info in recording.channels.values()
        ],
        "run": recording.run,
        "summary": recording.summary,
        "metadata": {name: record for name, record in recording.metadata.items() if name not in ("run", "summary")},
        "attachments": {name: len(data) for name, data in recording.attachments.items()},
        "salvage": recording.salvage,
    }


def _print_text(facts: dict[str, Any], out: TextIO) -> None:
    print(f"{facts['path']}: {facts['duration_s']:.3f} s, {facts['messages']} messages, "
          f"{len(facts['channels'])} channels", file=out)
    if facts["salvage"]:
        print(f"salvage: {facts['salvage']}", file=out)
    if facts["channels"]:
        width = max(len(c["topic"]) for c in facts["channels"])
        schema_width = max(len(c["schema"]) for c in facts["channels"])
        print("channels:", file=out)
        for c in facts["channels"]:
            encoding = f"{c['schema_encoding']}/{c['message_encoding']}"
            print(f"  {c['topic']:<{width}}  {c['schema']:<{schema_width}}  {encoding:<17} "
                  f"{c['count']:>8}  {c['rate_hz']:8.2f} Hz", file=out)
    sections = [("run", facts["run"]), ("summary", facts["summary"]), *facts["metadata"].items()]
    for name, record in sections:
        if record is None:
            print(f"{name}: none (the recorder did not close the file)", file=out)
            continue
        print(f"{name}:", file=out)
        for key, value in record.items():
            print(f"  {key}: {value}", file=out)
    if facts["attachments"]:
        listed = ", ".join(f"{name} ({size} B)" for name, size in facts["attachments"].items())
        print(f"attachments: {listed}", file=out)


def run_inspect(path: Path, as_json: bool, out: TextIO = sys.stdout) -> int:
    """`hil inspect RUN.mcap [--json]`; a truncated file is salvaged and says so."""
    try:
        recording = read_recording(path, recover=True, topics=())
    except RecordingError as exc:
        print(f"hil inspect: {exc}", file=sys.stderr)
        return 2
    facts = inspection(recording)
    if as_json:
        print(json.dumps(facts), file=out)
    else:
        _print_text(facts, out)
    return 0


def run_recover(src: Path, dst: Path, out: TextIO = sys.stdout) -> int:
    """`hil recover RUN.mcap -o FIXED.mcap`: rewrite what can be read as a complete file."""
    try:
        report = recover_recording(src, dst)
    except RecordingError as exc:
        print(f"hil recover: {exc}", file=sys.stderr)
        return 2
    print(report, file=out)
    return 0
