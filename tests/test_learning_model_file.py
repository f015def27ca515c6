"""control.learning.model_file: round trips of both kinds, and one ModelFileError line per bad file."""

from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest

from control.learning import Cmac, FcmacTs, InputLayout, ModelFileError, load_model, save_model
from tests.test_fcmac_ts import FEATURES, JOINTS, feature_errors, joint_steps, servo_lines

LAYOUT = InputLayout(FEATURES, -320.0, 320.0)


def _trained(kind: type[FcmacTs] | type[Cmac]) -> FcmacTs | Cmac:
    model = kind(LAYOUT, JOINTS, memory=128, seed=9)
    errors = servo_lines(np.random.default_rng(0), 3, steps=20)
    model.fit(errors, joint_steps(errors), epochs=2)
    return model


@pytest.fixture(params=[FcmacTs, Cmac], ids=["fcmac_ts", "cmac"])
def model(request: pytest.FixtureRequest) -> FcmacTs | Cmac:
    return _trained(request.param)


def _rewrite(source: Path, target: Path, header: dict | None = None, parameters: np.ndarray | None = None) -> None:
    """Copy a saved model file with its header and/or parameters replaced."""
    with np.load(source) as archive:
        old_header = json.loads(archive["header"].tobytes().decode())
        old_parameters = archive["parameters"]
    text = json.dumps(old_header if header is None else header).encode()
    np.savez(target, header=np.frombuffer(text, dtype=np.uint8),
             parameters=old_parameters if parameters is None else parameters)


def _error(path: Path, **kwargs: object) -> str:
    with pytest.raises(ModelFileError) as error:
        load_model(path, **kwargs)  # type: ignore[arg-type]
    message = str(error.value)
    assert "\n" not in message and message.startswith(f"model file {path}: ")
    return message


def test_round_trip_predicts_identically(model: FcmacTs | Cmac, tmp_path: Path) -> None:
    path = tmp_path / "servo.npz"
    save_model(path, model)
    loaded = load_model(path, expected_inputs=FEATURES, expected_outputs=JOINTS, kind=model.kind)
    assert type(loaded) is type(model)
    assert loaded.layout == model.layout and loaded.outputs == model.outputs
    assert (loaded.memory, loaded.seed, loaded.learning_rate) == (128, 9, model.learning_rate)
    assert loaded.training == model.training and loaded.training["samples"] == 60
    np.testing.assert_array_equal(loaded.parameters, model.parameters)
    errors = feature_errors(np.random.default_rng(1), 50)
    np.testing.assert_array_equal(loaded.predict_batch(errors), model.predict_batch(errors))
    for e in errors[:5]:
        np.testing.assert_array_equal(loaded.predict(e), model.predict(e))
    assert not list(tmp_path.glob("*.tmp"))


def test_missing_file(tmp_path: Path) -> None:
    assert "not found" in _error(tmp_path / "absent.npz")


def test_truncated_file(model: FcmacTs | Cmac, tmp_path: Path) -> None:
    path = tmp_path / "servo.npz"
    save_model(path, model)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    assert "unreadable" in _error(path)


@pytest.mark.parametrize("content", [bytes(np.random.default_rng(2).integers(0, 256, 4096, dtype=np.uint8)), b""],
                         ids=["random", "empty"])
def test_random_bytes(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "servo.npz"
    path.write_bytes(content)
    assert "unreadable" in _error(path)


def test_zip_without_header(tmp_path: Path) -> None:
    path = tmp_path / "servo.npz"
    np.savez(path, parameters=np.zeros(3))
    assert "no header" in _error(path)
    other = tmp_path / "notes.npz"
    with zipfile.ZipFile(other, "w") as archive:
        archive.writestr("readme.txt", "hello")
    assert "no header" in _error(other)


def test_corrupted_member(model: FcmacTs | Cmac, tmp_path: Path) -> None:
    path = tmp_path / "servo.npz"
    save_model(path, model)
    data = bytearray(path.read_bytes())
    start = data.find(b"parameters.npy") + 200  # inside the compressed parameters: the CRC check fails
    data[start:start + 64] = bytes(64)
    path.write_bytes(bytes(data))
    assert "corrupted" in _error(path) or "unreadable" in _error(path)


def test_header_not_json(tmp_path: Path) -> None:
    path = tmp_path / "servo.npz"
    np.savez(path, header=np.frombuffer(b"{not json", dtype=np.uint8), parameters=np.zeros(3))
    assert "corrupted" in _error(path)


def test_wrong_kind(model: FcmacTs | Cmac, tmp_path: Path) -> None:
    path = tmp_path / "servo.npz"
    save_model(path, model)
    other = "cmac" if model.kind == "fcmac_ts" else "fcmac_ts"
    assert f"holds a {model.kind} model, expected {other}" in _error(path, kind=other)


def test_wrong_version(model: FcmacTs | Cmac, tmp_path: Path) -> None:
    path, bad = tmp_path / "servo.npz", tmp_path / "v2.npz"
    save_model(path, model)
    with np.load(path) as archive:
        header = json.loads(archive["header"].tobytes().decode())
    _rewrite(path, bad, header={**header, "version": 2})
    assert "format version 2, this code reads 1" in _error(bad)


def test_mismatched_feature_layout(model: FcmacTs | Cmac, tmp_path: Path) -> None:
    path = tmp_path / "servo.npz"
    save_model(path, model)
    bench = ("e_u_circle", "e_v_circle", *FEATURES[2:])
    message = _error(path, expected_inputs=bench)
    assert f"model inputs ({', '.join(FEATURES)}) do not match the bench's ({', '.join(bench)})" in message


def test_wrong_outputs(model: FcmacTs | Cmac, tmp_path: Path) -> None:
    path = tmp_path / "servo.npz"
    save_model(path, model)
    message = _error(path, expected_outputs=JOINTS[:5])
    assert f"model outputs ({', '.join(JOINTS)}) do not match the bench's ({', '.join(JOINTS[:5])})" in message


def test_parameters_of_the_wrong_shape(model: FcmacTs | Cmac, tmp_path: Path) -> None:
    path, bad = tmp_path / "servo.npz", tmp_path / "shape.npz"
    save_model(path, model)
    _rewrite(path, bad, parameters=np.zeros((8, 64, 3)))
    message = _error(bad)
    assert "parameters have shape (8, 64, 3)" in message and str(model.parameters.shape) in message


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_parameters(model: FcmacTs | Cmac, tmp_path: Path, value: float) -> None:
    path, bad = tmp_path / "servo.npz", tmp_path / "nan.npz"
    save_model(path, model)
    parameters = np.array(model.parameters)
    parameters.flat[[3, 99]] = value
    _rewrite(path, bad, parameters=parameters)
    assert "parameters contain 2 NaN or inf values" in _error(bad)


def test_corrupted_layout(model: FcmacTs | Cmac, tmp_path: Path) -> None:
    path, bad = tmp_path / "servo.npz", tmp_path / "layout.npz"
    save_model(path, model)
    with np.load(path) as archive:
        header = json.loads(archive["header"].tobytes().decode())
    header["inputs"]["element_width"] = [-1.0] * 8
    _rewrite(path, bad, header=header)
    assert "corrupted input layout (InputLayout.element_width: must be > 0" in _error(bad)


def test_save_refuses_non_finite_parameters(tmp_path: Path) -> None:
    model = _trained(FcmacTs)
    model.parameters[0, 0, 0, 0] = np.nan
    with pytest.raises(ModelFileError, match="not saved, the parameters contain NaN or inf"):
        save_model(tmp_path / "servo.npz", model)
    assert not (tmp_path / "servo.npz").exists()


@pytest.mark.parametrize("entry", ["header", "parameters"])
def test_an_object_array_is_refused_without_unpickling(model: FcmacTs | Cmac, tmp_path: Path, entry: str,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "servo.npz"
    save_model(path, model)
    with np.load(path) as archive:
        entries = {name: archive[name] for name in archive.files}
    entries[entry] = np.array([{"run": "code"}], dtype=object)
    np.savez(path, **entries)  # saving an object array pickles it; loading must not

    def refuse(*_args: object, **_kwargs: object) -> None:
        raise AssertionError("pickle was called")
    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    assert "allow_pickle=False" in _error(path)
