"""Fuzz target: the FCMAC-T-S / CMAC model-file loader (control/learning/model_file.py) on damaged files.

One small model of each kind is saved once with `save_model`; each input is one of the two files
with its bytes mutated (bit flips, truncation, insertion, ... of the compressed .npz), or rewritten
as a valid .npz whose JSON header has one value replaced (another type, out of range, NaN, a huge
memory or a tiny element width) or whose parameters have another shape, dtype or NaN, written over
one file in a memory-backed directory (the loader takes paths). Documented: ModelFileError. Oracle:
a byte-mutated file that loads is one of the saved models (the zip's CRCs cover both entries; a
splice may be the other file whole); a rewritten one that loads has a layout, outputs, memory and
finite parameters that predict finite outputs.
"""

from __future__ import annotations

import copy
import io
import json
import random
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.fuzzing.mutate import Mutator
from benchmarks.fuzzing.tally import GarbageAccepted, Tally, Watchdog
from benchmarks.fuzzing.toml_mutate import TomlMutator, at_path, value_paths
from control.learning import Cmac, FcmacTs, InputLayout, ModelFileError, load_model, save_model

LAYOUT = InputLayout(("e_u", "e_v"), -320.0, 320.0, element_width=40.0, layers=4, block_elements=4)
OUTPUTS = ("j1", "j2", "j3")


def trained_model(kind: type[FcmacTs] | type[Cmac]) -> FcmacTs | Cmac:
    """A small model of `kind` (2 inputs, 3 outputs, 4 layers of 32 rows) fitted for one epoch."""
    model = kind(LAYOUT, OUTPUTS, memory=32, seed=3)
    rng = np.random.default_rng(0)
    errors = rng.uniform(-300, 300, (40, 2))
    model.fit(errors, errors @ rng.normal(size=(2, 3)) * 1e-3, epochs=1)
    return model


def npz_bytes(header: Any, parameters: Any) -> bytes:
    """An .npz of a header (JSON of it, or the bytes given) and parameters, as save_model lays it out."""
    text = json.dumps(header).encode() if not isinstance(header, bytes) else header
    out = io.BytesIO()
    np.savez(out, header=np.frombuffer(text, dtype=np.uint8), parameters=parameters)
    return out.getvalue()


class SavedModel:
    """A saved model: its file's bytes, header and parameters."""

    def __init__(self, model: FcmacTs | Cmac, path: Path) -> None:
        save_model(path, model)
        self.data = path.read_bytes()
        with np.load(path) as archive:
            self.header = json.loads(archive["header"].tobytes().decode())
            self.parameters = archive["parameters"]
        self.kind = model.kind


def _rewrite(rng: random.Random, values: TomlMutator, source: SavedModel) -> bytes:
    header, parameters = copy.deepcopy(source.header), source.parameters
    roll = rng.random()
    if roll < 0.6:
        paths = value_paths(header)
        path = rng.choice(paths)
        parent, key = at_path(header, path[:-1]), path[-1]
        if rng.random() < 0.2:
            del parent[key]
        else:
            parent[key] = rng.choice((values.value(parent[key]), 2**40, 10**12, 1e-300, -4, 0))
    elif roll < 0.9:
        parameters = rng.choice((parameters[..., :1], parameters.astype(np.float32), parameters.astype(np.int8),
                                 np.full_like(parameters, np.nan), parameters.reshape(-1), np.zeros(0),
                                 parameters.astype(complex), np.array(3.0)))
    else:
        header = rng.choice((b"not json", b"[1, 2]", b"\xff\xfe", b'{"format": 1}', json.dumps(header).encode()[:-3]))
    return npz_bytes(header, parameters)


def _check(model: FcmacTs | Cmac, sources: list[SavedModel], byte_level: bool) -> None:
    if byte_level and not any(np.array_equal(model.parameters, s.parameters) and model.kind == s.kind
                              and model.memory == s.header["memory"] and model.layout == LAYOUT for s in sources):
        raise GarbageAccepted("a byte-mutated model file loaded as a model that was not saved")
    prediction = model.predict(np.zeros(model.layout.n_inputs))
    if not (np.all(np.isfinite(model.parameters)) and np.all(np.isfinite(prediction))
            and model.memory >= 1 and model.outputs):
        raise GarbageAccepted(f"a model file loaded with parameters or predictions that are not finite: {prediction}")


def fuzz(count: int, seed: int = 0, watchdog: Watchdog | None = None) -> Tally:
    """`count` damaged model files through load_model; see the module docstring."""
    rng = random.Random(seed)
    mutator, values = Mutator(rng), TomlMutator(rng)
    tally = Tally("model_file", watchdog)
    shm = Path("/dev/shm")
    with tempfile.TemporaryDirectory(prefix="fuzz-model-", dir=shm if shm.is_dir() else None) as tmp:
        sources = [SavedModel(trained_model(kind), Path(tmp) / f"{kind.kind}.npz") for kind in (FcmacTs, Cmac)]
        path = Path(tmp) / "input.npz"
        for _ in range(count):
            source = rng.choice(sources)
            byte_level = rng.random() < 0.6
            data = mutator.mutate(source.data, [s.data for s in sources]) if byte_level else \
                _rewrite(rng, values, source)

            def load(data: bytes = data, byte_level: bool = byte_level) -> bool:
                path.write_bytes(data)
                _check(load_model(path), sources, byte_level)
                return True

            tally.feed(load, (ModelFileError,), f"{len(data)} bytes, {'bytes mutated' if byte_level else 'rewritten'}")
    return tally
