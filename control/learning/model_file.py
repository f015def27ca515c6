"""Trained FCMAC-T-S and CMAC models on disk: one .npz holding a JSON header and the parameter array.

Entries: `header`, the UTF-8 bytes of a JSON object (as uint8) -
    {"format": "control.learning model", "version": 1, "kind": "fcmac_ts" | "cmac",
     "inputs": {"names", "lower", "upper", "element_width", "layers", "block_elements"},
     "outputs": [...], "memory": rows per layer, "hash_seed": ..., "learning_rate": ...,
     "training": {free: samples, epochs, final_rms, ...}}
- and `parameters`, float64: (K, memory, N + 1, M) for FCMAC-T-S (p_l, eq. 18), (K, memory, M) for
CMAC. The hash seed rebuilds the hypercube hash, so the rows mean the same after loading. Read
with allow_pickle=False. Every problem with a file is one `ModelFileError` line, never a traceback.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from control.learning.cmac import Cmac
from control.learning.fcmac_ts import FcmacTs
from control.learning.quantisation import InputLayout

FORMAT = "control.learning model"
VERSION = 1
KINDS: dict[str, type[FcmacTs] | type[Cmac]] = {FcmacTs.kind: FcmacTs, Cmac.kind: Cmac}

#: what reading a damaged or foreign file raises is open-ended: zipfile.BadZipFile (directory, CRC),
#: zlib.error, EOFError, ValueError (pickles refused, JSON), UnicodeDecodeError, and from numpy's .npy
#: header parser SyntaxError or tokenize.TokenError, or MemoryError for a garbled shape; all mean "unusable"
_READ_ERRORS = (Exception,)


_MAX_TABLE_CELLS = 2**22
"""Input-table cells (inputs x (elements + 1) x layers) a model file may ask for: a servo model needs about
10^4; a damaged element width or range asks for billions, which would exhaust memory before any check."""


class ModelFileError(ValueError):
    """A model file that cannot be used, with one line saying why."""


def _one_line(error: BaseException) -> str:
    """An exception's message on one line (numpy's and zipfile's may span several)."""
    return " ".join(str(error).split()) or type(error).__name__


def save_model(path: str | os.PathLike[str], model: FcmacTs | Cmac) -> None:
    """Write `model` to `path` (.npz, compressed), replacing it atomically; refuses NaN/inf parameters."""
    path = Path(path)
    parameters = np.ascontiguousarray(model.parameters)
    if not np.all(np.isfinite(parameters)):
        raise ModelFileError(f"model file {path}: not saved, the parameters contain NaN or inf")
    layout = model.layout
    header = {
        "format": FORMAT, "version": VERSION, "kind": model.kind,
        "inputs": {"names": list(layout.names), "lower": list(layout.lower), "upper": list(layout.upper),
                   "element_width": list(layout.element_width), "layers": layout.layers,
                   "block_elements": layout.block_elements},
        "outputs": list(model.outputs), "memory": model.memory, "hash_seed": model.seed,
        "learning_rate": model.learning_rate, "training": model.training,
    }
    try:
        text = json.dumps(header, allow_nan=False)
    except (TypeError, ValueError) as error:
        message = f"model file {path}: not saved, the training info is not plain JSON ({_one_line(error)})"
        raise ModelFileError(message) from None
    temporary = path.with_name(path.name + ".tmp")
    with open(temporary, "wb") as file:
        np.savez_compressed(file, header=np.frombuffer(text.encode(), dtype=np.uint8), parameters=parameters)
    os.replace(temporary, path)


def _read(path: Path) -> tuple[dict[str, Any], np.ndarray]:
    """The header and parameter array of a model file, or a ModelFileError saying what is unreadable."""
    if not path.is_file():
        raise ModelFileError(f"model file {path}: not found")
    try:
        archive = np.load(path, allow_pickle=False)
    except _READ_ERRORS as error:
        raise ModelFileError(f"model file {path}: unreadable, not an .npz archive ({_one_line(error)})") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise ModelFileError(f"model file {path}: not a model file (a bare .npy array, no header)")
    with archive:
        if "header" not in archive.files:
            raise ModelFileError(f"model file {path}: not a model file (the archive has no header entry)")
        if "parameters" not in archive.files:
            raise ModelFileError(f"model file {path}: corrupted, the archive has no parameters entry")
        try:
            # numpy reads an entry only as far as its array goes, so the zip's CRC of it may never be checked
            damaged = archive.zip.testzip()
            raw = archive["header"]
            header = json.loads(raw.tobytes().decode()) if raw.dtype == np.uint8 and raw.ndim == 1 else None
            parameters = archive["parameters"]
        except _READ_ERRORS as error:
            raise ModelFileError(f"model file {path}: corrupted ({_one_line(error)})") from None
        if damaged is not None:
            raise ModelFileError(f"model file {path}: corrupted (the CRC of its {damaged} entry fails)")
    if not isinstance(header, dict):
        raise ModelFileError(f"model file {path}: corrupted header (not a JSON object)")
    return header, parameters


def _layout(path: Path, header: dict[str, Any]) -> InputLayout:
    """The header's input layout, or a ModelFileError naming the bad field."""
    inputs = header.get("inputs")
    try:
        layout = InputLayout(names=tuple(inputs["names"]), lower=tuple(inputs["lower"]),
                             upper=tuple(inputs["upper"]), element_width=tuple(inputs["element_width"]),
                             layers=inputs["layers"], block_elements=inputs["block_elements"])
    except (TypeError, KeyError, ValueError) as error:
        raise ModelFileError(f"model file {path}: corrupted input layout ({_one_line(error)})") from None
    elements = np.ceil((layout.upper_bounds - layout.lower_bounds) / layout.widths)
    cells = layout.n_inputs * layout.layers * (float(elements.max()) + 1.0)
    if not cells <= _MAX_TABLE_CELLS:
        raise ModelFileError(f"model file {path}: corrupted input layout (its tables would take {cells:.3g} cells, "
                             f"more than {_MAX_TABLE_CELLS})")
    return layout


def load_model(path: str | os.PathLike[str], expected_inputs: tuple[str, ...] | None = None,
               expected_outputs: tuple[str, ...] | None = None, kind: str | None = None) -> FcmacTs | Cmac:
    """The model saved at `path`, checked against what the caller runs it on.

    `expected_inputs` / `expected_outputs` are the bench's feature and joint names (in order);
    `kind` ("fcmac_ts" or "cmac") the model the caller wants; None accepts any.
    """
    if kind is not None and kind not in KINDS:
        raise ValueError(f"kind: expected one of {', '.join(KINDS)} or None, got {kind!r}")
    path = Path(path)
    header, parameters = _read(path)
    if header.get("format") != FORMAT:
        raise ModelFileError(f"model file {path}: not a model file (format {header.get('format')!r})")
    if header.get("version") != VERSION:
        raise ModelFileError(f"model file {path}: format version {header.get('version')!r}, this code reads {VERSION}")
    file_kind = header.get("kind")
    if not isinstance(file_kind, str) or file_kind not in KINDS:  # a list or table is no kind (nor hashable)
        raise ModelFileError(f"model file {path}: unknown model kind {file_kind!r} (expected {', '.join(KINDS)})")
    if kind is not None and file_kind != kind:
        raise ModelFileError(f"model file {path}: holds a {file_kind} model, expected {kind}")
    layout = _layout(path, header)
    if expected_inputs is not None and layout.names != tuple(expected_inputs):
        raise ModelFileError(f"model file {path}: model inputs ({', '.join(layout.names)}) do not match "
                             f"the bench's ({', '.join(expected_inputs)})")
    outputs = header.get("outputs")
    if not isinstance(outputs, list) or not all(isinstance(o, str) for o in outputs):
        raise ModelFileError(f"model file {path}: corrupted header (outputs {outputs!r})")
    if expected_outputs is not None and tuple(outputs) != tuple(expected_outputs):
        raise ModelFileError(f"model file {path}: model outputs ({', '.join(outputs)}) do not match "
                             f"the bench's ({', '.join(expected_outputs)})")
    training = header.get("training", {})
    memory = header.get("memory")
    if isinstance(memory, int) and layout.layers * memory > parameters.size:  # before tables that size are made
        raise ModelFileError(f"model file {path}: parameters have shape {parameters.shape}, the header's layout "
                             f"needs {layout.layers} x {memory} rows")
    try:
        model = KINDS[file_kind](layout, tuple(outputs), memory=memory,
                                 learning_rate=header["learning_rate"], seed=header["hash_seed"])
    except (TypeError, KeyError, ValueError, MemoryError, OverflowError) as error:
        raise ModelFileError(f"model file {path}: corrupted header ({_one_line(error)})") from None
    if parameters.shape != model.parameters.shape:
        raise ModelFileError(f"model file {path}: parameters have shape {parameters.shape}, the header's layout "
                             f"needs {model.parameters.shape}")
    if parameters.dtype.kind not in "fiu":
        raise ModelFileError(f"model file {path}: parameters are {parameters.dtype}, not numbers")
    bad = int(np.sum(~np.isfinite(parameters)))
    if bad:
        raise ModelFileError(f"model file {path}: parameters contain {bad} NaN or inf values")
    model.set_parameters(parameters)
    model.training = training if isinstance(training, dict) else {}
    return model
