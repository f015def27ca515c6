"""The CiA 402 state machine on the drive's side, from the same tables the master uses.

The states and their statusword values are `canopen.profiles.p402.State402.SW_MASK`; the
controlword-driven transitions are `State402.TRANSITIONTABLE` ((from, to) -> controlword), each
controlword decoded by the command masks of docs/can_arm_profile.md section 4, plus the CiA 402
transitions that table leaves out: quick stop in Ready to Switch On and Switched On (7, 10: to
Switch On Disabled) and "switch on + enable operation" 0x0F in Ready to Switch On (3 then 4).
The automatic transitions (0, 1, 14) are the drive's own business, and fault reset (15) is the
rising edge of bit 7, not a controlword value. Transition 16 (Quick Stop Active -> Operation
Enabled by 0x0F) is only allowed with a quick stop option code 5..8 (stay in Quick Stop Active),
as CiA 402 says; with the profile's 2 the drive leaves Quick Stop Active by itself.
"""

from __future__ import annotations

from canopen.profiles.p402 import State402

NOT_READY = "NOT READY TO SWITCH ON"
SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
READY_TO_SWITCH_ON = "READY TO SWITCH ON"
SWITCHED_ON = "SWITCHED ON"
OPERATION_ENABLED = "OPERATION ENABLED"
QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
FAULT = "FAULT"
STATES = tuple(State402.SW_MASK)

SHUTDOWN = "shutdown"
SWITCH_ON = "switch on"
"""Also "disable operation": the same controlword (mask 0x8F, value 0x07)."""
ENABLE_OPERATION = "enable operation"
DISABLE_VOLTAGE = "disable voltage"
QUICK_STOP = "quick stop"

COMMANDS: dict[str, tuple[int, int]] = {
    SHUTDOWN: (0x87, 0x06),
    SWITCH_ON: (0x8F, 0x07),
    ENABLE_OPERATION: (0x8F, 0x0F),
    DISABLE_VOLTAGE: (0x82, 0x00),
    QUICK_STOP: (0x86, 0x02),
}
"""Controlword command -> (mask, value), profile section 4. At most one matches any controlword."""
FAULT_RESET_BIT = 0x80
NEW_SET_POINT_BIT = 0x10
"""Profile position mode: a new target on the rising edge of controlword bit 4."""

# statusword bits besides the state bits of SW_MASK (profile section 4)
SW_QUICK_STOP = 1 << 5
SW_VOLTAGE_ENABLED = 1 << 4
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_OPERATION_MODE = 1 << 12
"""CSP: the drive follows the command value; profile position: set-point acknowledge."""
SW_FOLLOWING_ERROR = 1 << 13

_AUTOMATIC = {("START", NOT_READY), (NOT_READY, SWITCH_ON_DISABLED), (FAULT_REACTION_ACTIVE, FAULT)}
_FAULT_RESET = (FAULT, SWITCH_ON_DISABLED)


def decode_command(controlword: int) -> str | None:
    """The device-control command a controlword gives (bit 7 set: none; that is fault reset's edge)."""
    for name, (mask, value) in COMMANDS.items():
        if controlword & mask == value:
            return name
    return None


def _transitions() -> dict[tuple[str, str], str]:
    table: dict[tuple[str, str], str] = {}
    for (source, target), controlword in State402.TRANSITIONTABLE.items():
        if (source, target) in _AUTOMATIC or (source, target) == _FAULT_RESET:
            continue
        command = decode_command(controlword)
        if command is None:
            raise RuntimeError(f"State402.TRANSITIONTABLE: controlword 0x{controlword:02X} is no command")
        table[source, command] = target
    table[READY_TO_SWITCH_ON, QUICK_STOP] = SWITCH_ON_DISABLED  # transition 7
    table[SWITCHED_ON, QUICK_STOP] = SWITCH_ON_DISABLED  # transition 10
    table[READY_TO_SWITCH_ON, ENABLE_OPERATION] = OPERATION_ENABLED  # transitions 3 + 4
    return table


TRANSITIONS: dict[tuple[str, str], str] = _transitions()
"""(state, command) -> next state: every controlword transition of the drive."""

ENERGISED = frozenset({SWITCHED_ON, OPERATION_ENABLED, QUICK_STOP_ACTIVE})
"""States with the power stage on (statusword bit 4, voltage enabled)."""
MOVING = frozenset({OPERATION_ENABLED, QUICK_STOP_ACTIVE, FAULT_REACTION_ACTIVE})
"""States in which the drive controls the motor (otherwise the shaft is left where it is)."""


def state_bits(state: str) -> int:
    """The statusword state bits (0-3, 5, 6) of `state`: SW_MASK's value, and bit 5 (quick stop not
    active) in the states whose mask leaves it free."""
    mask, value = State402.SW_MASK[state]
    return value | (0 if mask & SW_QUICK_STOP else SW_QUICK_STOP)


def state_of(statusword: int) -> str | None:
    """The state a statusword reports (the master's reading, for tests)."""
    for name, (mask, value) in State402.SW_MASK.items():
        if statusword & mask == value:
            return name
    return None


def next_state(state: str, controlword: int, quick_stop_option: int) -> str | None:
    """The state a controlword written in `state` leads to (None: no transition). Fault reset is not
    handled here (it is an edge)."""
    if state in (FAULT, FAULT_REACTION_ACTIVE, NOT_READY):
        return None
    command = decode_command(controlword)
    if command is None:
        return None
    target = TRANSITIONS.get((state, command))
    if state == QUICK_STOP_ACTIVE and target == OPERATION_ENABLED and not 5 <= quick_stop_option <= 8:
        return None
    return target
