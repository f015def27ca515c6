"""The campaign's directory: its layout, its manifest, and each run's result written atomically.

    DIR/campaign.json                    the manifest: what campaign this is (scenario, bench, fault plans,
                                         runner: each file's path and SHA-256) and the last seeds asked for
    DIR/runs/<fault>/seed-0007.mcap      the run's recording
    DIR/runs/<fault>/seed-0007.json      its summary JSON (what `hil run --summary` writes)
    DIR/runs/<fault>/seed-0007.row.json  its table row: the run's result is recorded when this file exists
    DIR/logs/worker-N.log                a worker process's stdout and stderr (and a crash's traceback)
    DIR/campaign.csv, campaign.parquet   the table (hil/tools/campaign_table.py), rebuilt from the rows
    DIR/aggregate.json, campaign.png     the aggregate and the plot

Every file is written to a temporary name beside it and renamed into place (`write_atomic`), so a
campaign killed at any moment leaves each file whole or absent. The row is written last, so a run is
either recorded (its row exists, with its summary and recording beside it) or not (it is run again on
resume, over whatever it left). The identity of a campaign is the content of its files, not their
paths: the same scenario moved elsewhere resumes; an edited one is another campaign.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.tools.campaign_run import CampaignError, Run
from hil.tools.campaign_table import Row, replay_command, row_from_record, row_to_record

MANIFEST = "campaign.json"
FORMAT = "visual-servo-hil/campaign"
VERSION = 1
TMP_SUFFIX = ".tmp"


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write `data` to `path` through a temporary file beside it, flushed to disk, then renamed."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}{TMP_SUFFIX}")
    raw = data.encode() if isinstance(data, str) else data
    try:
        with tmp.open("wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def file_digest(path: Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@dataclass(frozen=True)
class Identity:
    """What makes a campaign: its scenario, bench and fault plans (name -> file) and its runner."""

    scenario: Path
    bench: Path
    faults: tuple[tuple[str, Path | None], ...]
    runner: str

    def manifest(self, seeds: str) -> dict[str, Any]:
        """The manifest JSON of this campaign."""
        return {"format": FORMAT, "version": VERSION,
                "scenario": {"path": str(self.scenario.resolve()), "sha256": file_digest(self.scenario)},
                "bench": {"path": str(self.bench.resolve()), "sha256": file_digest(self.bench)},
                "faults": [{"name": name, "path": None if p is None else str(p.resolve()),
                            "sha256": None if p is None else file_digest(p)} for name, p in self.faults],
                "runner": self.runner, "seeds": seeds}


def _plans(manifest: dict[str, Any]) -> dict[str, str | None]:
    return {str(f.get("name")): f.get("sha256") for f in manifest.get("faults") or []}


def _differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """What differs between two manifests' identities, each as 'what: old vs new'."""
    out = []
    for key in ("scenario", "bench"):
        before, now = old.get(key) or {}, new[key]
        if before.get("sha256") != now["sha256"]:
            out.append(f"{key} {before.get('path')} vs {now['path']}"
                       + (" (same path, other content)" if before.get("path") == now["path"] else ""))
    before, now = _plans(old), _plans(new)
    if before != now:
        out.append(f"fault plans {', '.join(sorted(map(str, before)))} vs {', '.join(sorted(now))}"
                   + (" (same names, other content)" if set(before) == set(now) else ""))
    if old.get("runner") != new["runner"]:
        out.append(f"runner {old.get('runner')} vs {new['runner']}")
    return out


class CampaignStore:
    """The campaign directory `root` (see the module docstring)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    @property
    def manifest_path(self) -> Path:
        return self.root / MANIFEST

    def open(self, identity: Identity, seeds: str) -> bool:
        """Create the directory for this campaign, or check that it holds this campaign (CampaignError
        if it holds another one, or other files); True when it held results already."""
        new = identity.manifest(seeds)
        if self.manifest_path.exists():
            try:
                old = json.loads(self.manifest_path.read_text())
            except (OSError, ValueError) as exc:
                raise CampaignError(f"--out {self.root}: unreadable {MANIFEST} ({exc})") from None
            if not isinstance(old, dict) or old.get("format") != FORMAT:
                raise CampaignError(f"--out {self.root}: {MANIFEST} is not a campaign manifest")
            diff = _differences(old, new)
            if diff:
                raise CampaignError(f"--out {self.root} holds a different campaign ({'; '.join(diff)}): "
                                    "use another --out directory")
            resumed = True
        else:
            if self.root.exists() and (not self.root.is_dir() or any(self.root.iterdir())):
                raise CampaignError(f"--out {self.root}: not empty and not a campaign directory (no {MANIFEST})")
            resumed = False
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            write_atomic(self.manifest_path, json.dumps(new, indent=1) + "\n")
        except OSError as exc:
            raise CampaignError(f"--out {self.root}: cannot write ({exc.strerror or exc})") from None
        return resumed

    def run_dir(self, fault: str) -> Path:
        """Where the runs of one fault plan keep their files."""
        return self.root / "runs" / fault

    def stem(self, fault: str, seed: int) -> Path:
        """The runs' files without their suffix: runs/<fault>/seed-0007."""
        return self.run_dir(fault) / f"seed-{seed:04d}"

    def recording_path(self, fault: str, seed: int) -> Path:
        """The run's MCAP."""
        return self.stem(fault, seed).with_suffix(".mcap")

    def summary_path(self, fault: str, seed: int) -> Path:
        """The run's summary JSON."""
        return self.stem(fault, seed).with_suffix(".json")

    def row_path(self, fault: str, seed: int) -> Path:
        """The run's row (its result is recorded when this file exists)."""
        return self.stem(fault, seed).with_suffix(".row.json")

    def log_dir(self) -> Path:
        """Where worker processes write their output."""
        path = self.root / "logs"
        path.mkdir(parents=True, exist_ok=True)
        return path

    def prepare(self, runs: Sequence[Run]) -> None:
        """Create the run directories and remove the temporary files a killed campaign left."""
        for fault in dict.fromkeys(r.fault for r in runs):
            directory = self.run_dir(fault)
            directory.mkdir(parents=True, exist_ok=True)
            for leftover in directory.glob(f".*{TMP_SUFFIX}"):
                leftover.unlink(missing_ok=True)

    def record(self, run: Run, row: Row, summary: dict[str, Any] | None, recording: bytes | None = None) -> None:
        """Record one run's result: its recording (when it comes as bytes), its summary, then its row."""
        if recording is not None:
            write_atomic(self.recording_path(run.fault, run.seed), recording)
        if summary is not None:
            write_atomic(self.summary_path(run.fault, run.seed), json.dumps(summary, indent=2) + "\n")
        record = row_to_record(row)
        if row.recording:  # stored relative to DIR, so that the directory can be moved
            record["recording"] = os.path.relpath(row.recording, self.root.resolve())
        record["replay"] = ""
        write_atomic(self.row_path(run.fault, run.seed), json.dumps(record, indent=1) + "\n")

    def read_row(self, run: Run) -> Row | None:
        """The run's recorded row, its recording as an absolute path with its replay command; None if not
        recorded (or unreadable: then it is run again)."""
        try:
            row = row_from_record(json.loads(self.row_path(run.fault, run.seed).read_text()))
        except (OSError, ValueError, TypeError):
            return None
        if row.recording:
            row.recording = str((self.root.resolve() / row.recording).resolve())
        row.replay = replay_command(row)
        return row
