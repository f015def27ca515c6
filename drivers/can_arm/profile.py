"""docs/can_arm_profile.md as constants: the drive's object dictionary (the host's view of it), the
CiA 402 states (canopen's `State402` tables), the EMCY codes and the COB-IDs.

The host needs an `ObjectDictionary` per drive so that canopen's SDO client encodes each object
with its type and its PDO maps know each mapped object's length; `drive_object_dictionary()` builds
the one section 2 describes (no EDS file: the profile is the contract).
"""

from __future__ import annotations

from canopen.emcy import EmcyError
from canopen.objectdictionary import ObjectDictionary, ODRecord, ODVariable
from canopen.objectdictionary import datatypes as dt
from canopen.profiles.p402 import OperationMode, State402

# --- section 1: the bus ---------------------------------------------------------------------------
HOST_NODE_ID = 127
"""The host's own node ID: it produces its heartbeat as this node (COB 0x77F); no drive may take it."""
NMT_OPERATIONAL_STATE = 0x05
"""The state byte of the host's heartbeat."""
COB_NMT = 0x000
COB_SYNC = 0x080
COB_EMCY = 0x080
COB_TPDO1 = 0x180
COB_RPDO1 = 0x200
COB_TPDO2 = 0x280
COB_SDO_TX = 0x580
COB_SDO_RX = 0x600
COB_HEARTBEAT = 0x700
CAN_ERR_BUSOFF = 0x40
"""The bus-off bit in the id of a SocketCAN error frame (linux/can/error.h)."""
CAN_BITRATES = (10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000, 1_000_000)
"""The CiA 301 bit rates."""

# --- NMT commands (CiA 301) -----------------------------------------------------------------------
NMT_START = 0x01
NMT_STOP = 0x02
NMT_PRE_OPERATIONAL = 0x80
NMT_RESET_COMMUNICATION = 0x82

# --- section 2: objects ---------------------------------------------------------------------------
DEVICE_TYPE = 0x1000
ERROR_REGISTER = 0x1001
COB_ID_SYNC = 0x1005
CONSUMER_HEARTBEAT = 0x1016
PRODUCER_HEARTBEAT = 0x1017
IDENTITY = 0x1018
RPDO1_COMM, RPDO1_MAP = 0x1400, 0x1600
TPDO1_COMM, TPDO1_MAP = 0x1800, 0x1A00
TPDO2_COMM, TPDO2_MAP = 0x1801, 0x1A01
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
QUICK_STOP_OPTION = 0x605A
MODES_OF_OPERATION = 0x6060
MODES_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
FOLLOWING_ERROR_WINDOW = 0x6065
VELOCITY_ACTUAL = 0x606C
TARGET_POSITION = 0x607A
SOFTWARE_LIMIT = 0x607D
MAX_PROFILE_VELOCITY = 0x607F
PROFILE_VELOCITY = 0x6081
QUICK_STOP_DECELERATION = 0x6085
INTERPOLATION_PERIOD = 0x60C2
MAX_ACCELERATION = 0x60C5
DIGITAL_INPUTS = 0x60FD
DIGITAL_OUTPUTS = 0x60FE
SUPPORTED_MODES = 0x6502

PROFILE_402 = 0x0192
"""The low 16 bits of 0x1000 of a CiA 402 drive."""
DEVICE_TYPE_SERVO = 0x00020192
CSP = OperationMode.CYCLIC_SYNCHRONOUS_POSITION
PP = OperationMode.PROFILED_POSITION
QUICK_STOP_TO_SWITCH_ON_DISABLED = 2
"""0x605A: decelerate at 0x6085, then Switch On Disabled."""
TRANSMISSION_SYNC = 1
"""PDO transmission type 1: synchronous, every SYNC."""
GRIPPER_OUTPUT_BIT = 1 << 16
"""0x60FE:1 bit 16: the digital-output gripper's jaw closed."""
JAW_CLOSED_SENSOR = 1 << 16
JAW_OPEN_SENSOR = 1 << 17
"""0x60FD bits 16 and 17: the digital-output gripper's jaw sensors."""

RPDO1_LAYOUT = ((CONTROLWORD, 0), (TARGET_POSITION, 0))
TPDO1_LAYOUT = ((STATUSWORD, 0), (POSITION_ACTUAL, 0))
TPDO2_LAYOUT = ((VELOCITY_ACTUAL, 0), (DIGITAL_INPUTS, 0))
TPDO1_BYTES, TPDO2_BYTES = 6, 8
"""The data length of a valid TPDO1 (U16 + I32) and TPDO2 (I32 + U32)."""

# --- section 4: the state machine -----------------------------------------------------------------
NOT_READY = "NOT READY TO SWITCH ON"
SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
READY_TO_SWITCH_ON = "READY TO SWITCH ON"
SWITCHED_ON = "SWITCHED ON"
OPERATION_ENABLED = "OPERATION ENABLED"
QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
FAULT = "FAULT"
FAULT_STATES = frozenset({FAULT, FAULT_REACTION_ACTIVE})

CW_DISABLE_VOLTAGE = State402.CW_DISABLE_VOLTAGE  # 0x00
CW_QUICK_STOP = State402.CW_QUICK_STOP  # 0x02
CW_SHUTDOWN = State402.CW_SHUTDOWN  # 0x06
CW_SWITCH_ON = State402.CW_SWITCH_ON  # 0x07 (also "disable operation" from Operation Enabled)
CW_ENABLE_OPERATION = State402.CW_OPERATION_ENABLED  # 0x0F
CW_FAULT_RESET = State402.CW_SWITCH_ON_DISABLED  # 0x80: bit 7, acted on at its rising edge
CW_NEW_SET_POINT = 1 << 4
"""Controlword bit 4 in profile position mode: a rising edge starts the move to the target."""

SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_FOLLOWING_ERROR = 1 << 13


def state_of(statusword: int) -> str:
    """The CiA 402 state a statusword reports (canopen's `State402.SW_MASK`), or "UNKNOWN 0x...."."""
    for state, (mask, value) in State402.SW_MASK.items():
        if statusword & mask == value:
            return state
    return f"UNKNOWN 0x{statusword:04X}"


def transition(state: str, target: str) -> int:
    """The controlword of the direct transition `state` -> `target` (canopen's `State402.TRANSITIONTABLE`)."""
    return State402.TRANSITIONTABLE[(state, target)]


def toward_operation_enabled(state: str) -> str | None:
    """The next state on the way to Operation Enabled (canopen's `State402.next_state_indirect`)."""
    return State402.next_state_indirect(state)


# --- section 6: EMCY --------------------------------------------------------------------------------
FOLLOWING_ERROR = 0x8611
OVER_CURRENT = 0x2310
OVER_VOLTAGE = 0x3210
OVER_TEMPERATURE = 0x4310
HOST_HEARTBEAT_LOST = 0x8130

EMCY_NAMES: dict[int, str] = {
    FOLLOWING_ERROR: "following error",
    OVER_CURRENT: "over-current",
    OVER_VOLTAGE: "over-voltage",
    OVER_TEMPERATURE: "over-temperature",
    HOST_HEARTBEAT_LOST: "host heartbeat lost",
    0x2320: "short circuit",
    0x3220: "under-voltage",
    0x5530: "EEPROM error",
    0x7305: "encoder error",
    0x8110: "CAN overrun",
    0x8120: "CAN error passive",
    0x8140: "recovered from bus-off",
    0x8210: "PDO length error",
    0x8612: "reference limit",
}
"""The EMCY codes the driver names; any other is named by its CiA 301 class."""


def emcy_name(code: int) -> str:
    """The name of an EMCY error code: section 6's (and a few more of CiA 301/402), else its CiA 301
    class with the code, e.g. "monitoring error 0x8100"."""
    if code in EMCY_NAMES:
        return EMCY_NAMES[code]
    description = EmcyError(code, 0, b"", 0.0).get_desc() or "unknown"
    return f"{description.lower()} error 0x{code:04X}"


def fault_text(code: int, joint: str, node_id: int) -> str:
    """How the driver reports a drive's fault `code` (0x603F / EMCY): section 6's wording."""
    if code == HOST_HEARTBEAT_LOST:
        return f"node {node_id} ({joint}) lost the host's heartbeat"
    return f"{emcy_name(code)} on {joint} (node {node_id})"


def is_error_reset(code: int) -> bool:
    """True for the EMCY "error reset / no error" (0x00xx) a drive sends after a fault reset."""
    return code & 0xFF00 == 0


# --- the interpolation period (0x60C2) -----------------------------------------------------------------
def interpolation_period(period: float) -> tuple[int, int]:
    """0x60C2:1,2 (value U8, index I8: value x 10^index s) of `period` [s]: milliseconds when exact
    (20, -3), else the finest power of ten that fits a U8, else the nearest representable."""
    best: tuple[float, int, int] | None = None
    for index in (-3, -4, -5, -6, -2, -1, 0):
        value = round(period / 10.0 ** index)
        if not 1 <= value <= 255:
            continue
        error = abs(value * 10.0 ** index - period)
        if error <= 1e-12 + 1e-9 * period:
            return value, index
        if best is None or error < best[0]:
            best = (error, value, index)
    if best is None:
        raise ValueError(f"a period of {period} s has no 0x60C2 representation (1..255 x 10^-6..10^0 s)")
    return best[1], best[2]


# --- the object dictionary --------------------------------------------------------------------------
def _var(name: str, index: int, data_type: int, access: str = "rw", subindex: int = 0) -> ODVariable:
    var = ODVariable(name, index, subindex)
    var.data_type = data_type
    var.access_type = access
    var.pdo_mappable = index >= 0x6000
    return var


def _record(name: str, index: int, members: list[tuple[str, int, str]]) -> ODRecord:
    """A record with sub-index 0 (the highest sub-index, U8) and `members` (name, type, access) from 1."""
    record = ODRecord(name, index)
    record.add_member(_var("Highest sub-index supported", index, dt.UNSIGNED8, "rw" if index in (
        RPDO1_MAP, TPDO1_MAP, TPDO2_MAP) else "ro"))
    for sub, (member, data_type, access) in enumerate(members, start=1):
        record.add_member(_var(member, index, data_type, access, sub))
    return record


def _pdo_comm(name: str, index: int) -> ODRecord:
    return _record(name, index, [("COB-ID", dt.UNSIGNED32, "rw"), ("Transmission type", dt.UNSIGNED8, "rw")])


def _pdo_map(name: str, index: int) -> ODRecord:
    return _record(name, index, [("Mapped object 1", dt.UNSIGNED32, "rw"), ("Mapped object 2", dt.UNSIGNED32, "rw")])


def drive_object_dictionary() -> ObjectDictionary:
    """A drive's object dictionary, as section 2 of the profile lists it."""
    od = ObjectDictionary()
    for var in (
        _var("Device type", DEVICE_TYPE, dt.UNSIGNED32, "ro"),
        _var("Error register", ERROR_REGISTER, dt.UNSIGNED8, "ro"),
        _var("COB-ID SYNC", COB_ID_SYNC, dt.UNSIGNED32),
        _var("Producer heartbeat time", PRODUCER_HEARTBEAT, dt.UNSIGNED16),
        _var("Error code", ERROR_CODE, dt.UNSIGNED16, "ro"),
        _var("Controlword", CONTROLWORD, dt.UNSIGNED16),
        _var("Statusword", STATUSWORD, dt.UNSIGNED16, "ro"),
        _var("Quick stop option code", QUICK_STOP_OPTION, dt.INTEGER16),
        _var("Modes of operation", MODES_OF_OPERATION, dt.INTEGER8),
        _var("Modes of operation display", MODES_DISPLAY, dt.INTEGER8, "ro"),
        _var("Position actual value", POSITION_ACTUAL, dt.INTEGER32, "ro"),
        _var("Following error window", FOLLOWING_ERROR_WINDOW, dt.UNSIGNED32),
        _var("Velocity actual value", VELOCITY_ACTUAL, dt.INTEGER32, "ro"),
        _var("Target position", TARGET_POSITION, dt.INTEGER32),
        _var("Max profile velocity", MAX_PROFILE_VELOCITY, dt.UNSIGNED32),
        _var("Profile velocity", PROFILE_VELOCITY, dt.UNSIGNED32),
        _var("Quick stop deceleration", QUICK_STOP_DECELERATION, dt.UNSIGNED32),
        _var("Max acceleration", MAX_ACCELERATION, dt.UNSIGNED32),
        _var("Digital inputs", DIGITAL_INPUTS, dt.UNSIGNED32, "ro"),
        _var("Supported drive modes", SUPPORTED_MODES, dt.UNSIGNED32, "ro"),
    ):
        od.add_object(var)
    od.add_object(_record("Consumer heartbeat time", CONSUMER_HEARTBEAT, [("Consumer 1", dt.UNSIGNED32, "rw")]))
    od.add_object(_record("Identity", IDENTITY, [("Vendor-ID", dt.UNSIGNED32, "ro"),
                                                  ("Product code", dt.UNSIGNED32, "ro"),
                                                  ("Revision number", dt.UNSIGNED32, "ro"),
                                                  ("Serial number", dt.UNSIGNED32, "ro")]))
    od.add_object(_pdo_comm("RPDO1 communication", RPDO1_COMM))
    od.add_object(_pdo_map("RPDO1 mapping", RPDO1_MAP))
    od.add_object(_pdo_comm("TPDO1 communication", TPDO1_COMM))
    od.add_object(_pdo_map("TPDO1 mapping", TPDO1_MAP))
    od.add_object(_pdo_comm("TPDO2 communication", TPDO2_COMM))
    od.add_object(_pdo_map("TPDO2 mapping", TPDO2_MAP))
    od.add_object(_record("Software position limit", SOFTWARE_LIMIT, [("Min position limit", dt.INTEGER32, "rw"),
                                                                      ("Max position limit", dt.INTEGER32, "rw")]))
    od.add_object(_record("Interpolation time period", INTERPOLATION_PERIOD, [("Value", dt.UNSIGNED8, "rw"),
                                                                              ("Index", dt.INTEGER8, "rw")]))
    od.add_object(_record("Digital outputs", DIGITAL_OUTPUTS, [("Physical outputs", dt.UNSIGNED32, "rw")]))
    return od
