"""What fuzzing the parsers found (benchmarks/fuzzing/), one regression test each, with the input that showed it.

Each test feeds the parser the kind of input the fuzzer found and requires the documented outcome: a
clean rejection with the parser's own error, garbage not taken as valid, a valid input not lost.
"""

from __future__ import annotations

import random

import pytest

from benchmarks.fuzzing.protocol_fuzz import unregister
from benchmarks.fuzzing.pulse_card_driver import FuzzedCard, fuzzed_driver
from drivers import DeviceTimeout

# --- pulse-card driver -----------------------------------------------------------------------------------------


def test_pulse_card_a_reply_whose_len_lies_does_not_blind_the_next_requests() -> None:
    """Without resends, a reply cut after SOF LEN=255 held every later reply inside that partial frame (259
    bytes: about two STATUS replies): the parser is now dropped when a reply times out."""
    card = FuzzedCard(random.Random(1))
    driver = fuzzed_driver(card, "finding-len-lie")  # retries = 0, reply deadline 1 ms
    try:
        card.mutate = 1.0
        card._damage = lambda wire: b"\x7e\xff"  # type: ignore[method-assign]
        with pytest.raises(DeviceTimeout):
            driver.read()
        card.mutate = 0.0
        driver.recover()  # CLEAR_FAULT and STATUS: answered at once
        driver.enable()
        assert driver.read().faults == ()
    finally:
        driver.close()
        unregister("finding-len-lie")
