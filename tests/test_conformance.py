"""`hil conformance pulse-card`: the checker against the emulator, against broken cards, and as a CLI."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable, Iterator

import pytest
from scripted_card import ScriptedCard

from drivers.pulse_card.wire import AxisConfig, Command, encode_frame
from hil.tools.pulse_card_conformance import CHECK_NAMES, CheckResult, print_results, run_conformance
from sim_backends.pulse_card import PulseCard, PulseCardEmulator
from sim_backends.pulse_card.card import Reply

HIL = [sys.executable, "-m", "hil"]
TIMEOUT = 0.05


@pytest.fixture
def emulator() -> Iterator[PulseCardEmulator]:
    with PulseCardEmulator(n_axes=5, mode="lockstep") as emu:
        yield emu


def _by_name(results: list[CheckResult]) -> dict[str, CheckResult]:
    assert [r.name for r in results] == list(CHECK_NAMES)
    return {r.name: r for r in results}


def _failed(results: list[CheckResult]) -> dict[str, str]:
    return {r.name: r.detail for r in results if not r.passed}


def _assert_untouched(card: PulseCard) -> None:
    assert card.enabled is False
    assert all(ax.position == 0 and ax.planned == 0 and ax.motor == 0 for ax in card.axes)
    assert not card.queue


# --- (a) the emulator conforms, and nothing moved ------------------------------------------


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_emulator_passes_every_check_and_nothing_moves(mode: str) -> None:
    with PulseCardEmulator(n_axes=5, mode=mode) as emu:
        results = run_conformance(emu.device_path, TIMEOUT)
        checks = _by_name(results)
        assert _failed(results) == {}
        assert checks["identify"].detail.startswith("protocol 1, 5 axes, queue 16")
        assert checks["status_layout"].detail == "94 bytes = 14 + 16 x 5"
        assert checks["crc_rejected"].detail == "not answered within 50 ms; crc_errors 0 -> 1"
        assert checks["duplicate_detection"].detail == "retransmit answered byte for byte; duplicates 0 -> 1"
        assert "0x7E, 0xFF" in checks["seq_echo"].detail
        assert checks["nak_move_while_disabled"].detail.endswith("NAK [0x10, NOT_CONFIGURED]")
        with emu.lock:
            _assert_untouched(emu.card)
            assert emu.card.faults == 0
        assert emu.error is None


def _configure_all(emu: PulseCardEmulator) -> None:
    with emu.lock:
        for axis in range(emu.card.n_axes):
            cfg = AxisConfig(axis, False, 200, 8, 10, 1, 20_000, 100_000, 100, 0, 0, 0)
            reply = emu.card.handle(0x40 + axis, Command.CONFIG_AXIS, cfg.encode(), time.monotonic())
            assert reply.code == Command.CONFIG_AXIS | 0x80


@pytest.mark.parametrize(
    ("prepare", "reason"),
    [(_configure_all, "NOT_ENABLED"), (lambda emu: emu.driver_fault(), "FAULTED")],
    ids=["configured", "faulted"],
)
def test_move_while_disabled_reports_which_refusal(
    emulator: PulseCardEmulator, prepare: Callable[[PulseCardEmulator], None], reason: str
) -> None:
    prepare(emulator)
    checks = _by_name(run_conformance(emulator.device_path, TIMEOUT))
    assert checks["nak_move_while_disabled"].passed
    assert checks["nak_move_while_disabled"].detail.endswith(f"NAK [0x10, {reason}]")
    assert all(c.passed for c in checks.values())
    with emulator.lock:
        _assert_untouched(emulator.card)


# --- (b) broken cards fail the right checks -------------------------------------------------


def test_card_without_duplicate_detection_fails_that_check(emulator: PulseCardEmulator) -> None:
    card = emulator.card
    handle = card.handle

    def forgetful(seq: int, cmd: int, payload: bytes, now: float) -> Reply:
        card._last_request = None  # forget the last request: every retransmit is executed again
        return handle(seq, cmd, payload, now)

    with emulator.lock:
        card.handle = forgetful  # type: ignore[method-assign]
    results = run_conformance(emulator.device_path, TIMEOUT)
    assert _failed(results) == {
        "duplicate_detection": "replies identical, but duplicates went 0 -> 0, expected +1",
    }


def test_card_that_acks_everything_empty_fails_and_reports_the_rest() -> None:
    scripted = ScriptedCard(lambda seq, cmd, payload: encode_frame(seq, cmd | 0x80, b""))
    try:
        results = run_conformance(scripted.port.device_path, TIMEOUT)
    finally:
        scripted.close()
    checks = _by_name(results)
    assert checks["seq_echo"].passed  # it does echo SEQ, even 0x7E and 0xFF
    assert _failed(results) == {
        "identify": "IDENTITY payload is 0 bytes, expected 26",
        "status_layout": "skipped: no valid IDENTITY (n_axes unknown)",
        "crc_rejected": "malformed STATUS reply: STATUS payload of 0 bytes is not 14 + 16 x n_axes",
        "resync_after_garbage": "malformed STATUS reply: STATUS payload of 0 bytes is not 14 + 16 x n_axes",
        "duplicate_detection": "malformed STATUS reply: STATUS payload of 0 bytes is not 14 + 16 x n_axes",
        "nak_unknown_command": "got code 0xD5 (0 payload bytes), expected NAK [0x55, UNKNOWN_COMMAND]",
        "nak_bad_length": "got code 0xA0 (0 payload bytes), expected NAK [0x20, BAD_LENGTH]",
        "nak_move_while_disabled": "skipped: no valid IDENTITY (n_axes unknown)",
        "inter_byte_timeout": "the complete STATUS (seq 0x07) after half a frame and a 20 ms pause was not "
                              "answered (no 5 ms inter-byte timeout?)",
    }


def test_card_without_inter_byte_timeout_fails_only_that_check() -> None:
    card = PulseCard(3, mode="lockstep", epoch=time.monotonic())

    def execute(seq: int, cmd: int, payload: bytes) -> bytes:
        reply = card.handle(seq, cmd, payload, time.monotonic())
        return encode_frame(reply.seq, reply.code, reply.payload)

    scripted = ScriptedCard(execute, card.count_link_errors)
    try:
        results = run_conformance(scripted.port.device_path, TIMEOUT)
    finally:
        scripted.close()
    failed = _failed(results)
    assert list(failed) == ["inter_byte_timeout"]
    assert "was not answered (no 5 ms inter-byte timeout?)" in failed["inter_byte_timeout"]
    _assert_untouched(card)


def test_silent_card_fails_identify_and_skips_the_rest(emulator: PulseCardEmulator) -> None:
    emulator.set_silent(True)
    results = run_conformance(emulator.device_path, 0.02)
    assert results[0] == CheckResult("identify", False, "no reply to IDENTIFY in 4 tries of 20 ms")
    assert [r.detail for r in results[1:]] == ["skipped: no IDENTIFY reply"] * (len(CHECK_NAMES) - 1)
    assert not any(r.passed for r in results)


def test_printer_formats_text_and_json(capsys: pytest.CaptureFixture[str]) -> None:
    results = [CheckResult("identify", True, "ok"), CheckResult("seq_echo", False, "no reply")]
    print_results(results)
    assert capsys.readouterr().out == "PASS identify: ok\nFAIL seq_echo: no reply\n1 passed, 1 failed\n"
    print_results(results, as_json=True)
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert lines == [
        {"check": "identify", "passed": True, "detail": "ok"},
        {"check": "seq_echo", "passed": False, "detail": "no reply"},
        {"passed": 1, "failed": 1},
    ]


# --- (c) the CLI, in a second process ---------------------------------------------------------


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, "conformance", *args], capture_output=True, text=True, timeout=30)


def test_cli_passes_against_the_emulator(emulator: PulseCardEmulator) -> None:
    result = _run("pulse-card", emulator.device_path)
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    assert [line.split(":")[0] for line in lines[:-1]] == [f"PASS {name}" for name in CHECK_NAMES]
    assert lines[-1] == "10 passed, 0 failed"
    with emulator.lock:
        _assert_untouched(emulator.card)


def test_cli_json_output_parses(emulator: PulseCardEmulator) -> None:
    result = _run("pulse-card", emulator.device_path, "--json", "--reply-timeout", "0.1")
    assert result.returncode == 0, result.stderr
    objects = [json.loads(line) for line in result.stdout.splitlines()]
    assert [o["check"] for o in objects[:-1]] == list(CHECK_NAMES)
    assert all(o["passed"] is True and o["detail"] for o in objects[:-1])
    assert objects[-1] == {"passed": 10, "failed": 0}


def test_cli_exits_1_when_a_check_fails(emulator: PulseCardEmulator) -> None:
    emulator.set_silent(True)
    result = _run("pulse-card", emulator.device_path, "--reply-timeout", "0.01")
    assert result.returncode == 1
    assert result.stdout.splitlines()[-1] == "0 passed, 10 failed"


def test_cli_missing_device_gives_one_line_and_exit_1() -> None:
    result = _run("pulse-card", "/dev/ttyNOPE")
    assert result.returncode == 1 and result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hil conformance: /dev/ttyNOPE: cannot open serial port: "), lines


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["dynamo", "/dev/ttyUSB0"], "argument device_kind: invalid choice"),
        (["pulse-card", "/dev/ttyUSB0", "--reply-timeout", "0"], "is not a reply timeout in (0, 10] s"),
        (["pulse-card", "/dev/ttyUSB0", "--reply-timeout", "soon"], "'soon' is not a number"),
        (["pulse-card"], "the following arguments are required: device"),
    ],
)
def test_cli_bad_input_exits_2(args: list[str], message: str) -> None:
    result = _run(*args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
