"""The object dictionary of one emulated CiA 402 drive, built in code (docs/can_arm_profile.md section 2).

`drive_object_dictionary(node_id)` is what the emulated drive serves and what a test's canopen
master (`RemoteNode` / `BaseNode402`) can be given, so both sides agree on types, access and
defaults. Every object is an `ODVariable` or an `ODRecord` (never an `ODArray`, which canopen lets
answer any sub-index), so an SDO to a sub-index that does not exist is aborted with 0x06090011.

Defaults a drive has before the master configures it (our choices, the profile leaves them open):
no heartbeat (0x1017 = 0), no host-heartbeat consumer (0x1016:1 = 0), no mode of operation
(0x6060 = 0: an enabled drive holds still), limits that do not limit (0x607F, 0x6081, 0x6085,
0x60C5 = 0xFFFFFFFF; 0x607D = the I32 range), following-error monitoring off (0x6065 =
0xFFFFFFFF), the interpolation period of the emulator's control period, and the PDO layout of
section 2 (valid, transmission type 1).
"""

from __future__ import annotations

from canopen import ObjectDictionary
from canopen.objectdictionary import ODRecord, ODVariable
from canopen.objectdictionary.datatypes import (
    INTEGER8,
    INTEGER16,
    INTEGER32,
    UNSIGNED8,
    UNSIGNED16,
    UNSIGNED32,
)

DEVICE_TYPE = 0x00020192
"""0x1000: profile 402 (0x0192) in bits 0-15, servo drive (0x0002) in bits 16-31."""
VENDOR_ID = 0x00000B1E
"""0x1018:1 of the emulated drives (a made-up vendor: the bench's own)."""
PRODUCT_JOINT = 0x04020001
"""0x1018:2 of a joint drive."""
PRODUCT_GRIPPER = 0x04020002
"""0x1018:2 of a gripper drive."""
REVISION = 0x00010000
"""0x1018:3: major 1, minor 0."""
SUPPORTED_MODES = 0x00000081
"""0x6502: bit 0 profile position, bit 7 cyclic synchronous position."""

HOST_NODE_ID = 127
"""The host's own node ID (its heartbeat is COB 0x77F); no drive may use it."""

# COB-ID bases of the CiA 301 predefined connection set (profile section 1)
COB_NMT = 0x000
COB_SYNC = 0x080
COB_EMCY = 0x080
COB_TPDO1 = 0x180
COB_RPDO1 = 0x200
COB_TPDO2 = 0x280
COB_SDO_TX = 0x580
COB_SDO_RX = 0x600
COB_HEARTBEAT = 0x700

PDO_INVALID = 1 << 31
"""Bit 31 of a PDO COB-ID: the PDO does not exist (is not sent / not received)."""
PDO_NO_RTR = 1 << 30
"""Bit 30 of a TPDO COB-ID: no RTR allowed (ignored: the drives answer no remote frames)."""
COB_EXTENDED = 1 << 29
"""Bit 29 of a COB-ID: a 29-bit identifier (refused: the drives use 11-bit identifiers)."""
SYNC_PRODUCER = 1 << 30
"""Bit 30 of 0x1005: this node produces SYNC (refused: the host does)."""

MAX_MAPPED = 8
"""Mapping entries per PDO (sub-indices 1..8 of 0x1600, 0x1A00, 0x1A01)."""

# SDO abort codes (CiA 301), the ones the profile names and those canopen's server uses
ABORT_TOGGLE = 0x05030000
ABORT_COMMAND = 0x05040001
ABORT_WRITE_ONLY = 0x06010001
ABORT_READ_ONLY = 0x06010002
ABORT_NOT_IN_OD = 0x06020000
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_LENGTH = 0x06070010
ABORT_NO_SUBINDEX = 0x06090011
ABORT_RANGE = 0x06090030
ABORT_GENERAL = 0x08000000
ABORT_STATE = 0x08000022

U32_MAX = 0xFFFFFFFF
I32_MIN = -(1 << 31)
I32_MAX = (1 << 31) - 1

_RANGES = {
    INTEGER8: (-(1 << 7), (1 << 7) - 1),
    INTEGER16: (-(1 << 15), (1 << 15) - 1),
    INTEGER32: (I32_MIN, I32_MAX),
    UNSIGNED8: (0, 0xFF),
    UNSIGNED16: (0, 0xFFFF),
    UNSIGNED32: (0, U32_MAX),
}


def _var(name: str, index: int, subindex: int, data_type: int, access: str, default: int, *,
         mappable: bool = False, lo: int | None = None, hi: int | None = None) -> ODVariable:
    var = ODVariable(name, index, subindex)
    var.data_type = data_type
    var.access_type = access
    var.default = default
    var.pdo_mappable = mappable
    type_lo, type_hi = _RANGES[data_type]
    var.min = type_lo if lo is None else lo
    var.max = type_hi if hi is None else hi
    return var


def _record(name: str, index: int, members: list[tuple[str, int, str, int]], *, sub0_access: str = "ro",
            sub0_hi: int | None = None, mappable: frozenset[int] = frozenset(),
            bounds: dict[int, tuple[int, int]] | None = None) -> ODRecord:
    """A record whose sub-index 0 holds the highest sub-index (or, for a mapping, the entry count)."""
    record = ODRecord(name, index)
    record.add_member(_var("Highest sub-index supported" if sub0_access == "ro" else "Number of mapped objects",
                           index, 0, UNSIGNED8, sub0_access, len(members), lo=0, hi=sub0_hi))
    for sub, (member, data_type, access, default) in enumerate(members, start=1):
        lo, hi = (bounds or {}).get(sub, (None, None))
        record.add_member(_var(member, index, sub, data_type, access, default, mappable=sub in mappable, lo=lo, hi=hi))
    return record


def interpolation_period(period_s: float) -> tuple[int, int]:
    """0x60C2 (value, index) for a period [s]: in milliseconds when that is an integer 1..255 (0.02 ->
    (20, -3)), else the first of index -4..-6, -2..0 that is; a period no index gives exactly is
    rounded at the finest index that fits (0.0166 -> (166, -4)). ValueError outside 1 us .. 255 s."""
    if not 1e-6 <= period_s <= 255:
        raise ValueError(f"an interpolation period must be 1 us .. 255 s, got {period_s} s")
    for index in (-3, -4, -5, -6, -2, -1, 0):
        value = period_s * 10.0 ** (-index)
        if abs(value - round(value)) < 1e-6 * max(1.0, value) and 1 <= round(value) <= 255:
            return round(value), index
    index = next(i for i in range(-6, 1) if round(period_s * 10.0 ** (-i)) <= 255)
    return max(1, round(period_s * 10.0 ** (-index))), index


def pdo_mapping(index: int, subindex: int, bits: int) -> int:
    """A PDO mapping entry: index << 16 | sub-index << 8 | length in bits."""
    return index << 16 | subindex << 8 | bits


RPDO1_MAPPING = (pdo_mapping(0x6040, 0, 16), pdo_mapping(0x607A, 0, 32))
TPDO1_MAPPING = (pdo_mapping(0x6041, 0, 16), pdo_mapping(0x6064, 0, 32))
TPDO2_MAPPING = (pdo_mapping(0x606C, 0, 32), pdo_mapping(0x60FD, 0, 32))


def _mapping(name: str, index: int, entries: tuple[int, ...]) -> ODRecord:
    members = [(f"Mapping entry {i}", UNSIGNED32, "rw", entries[i - 1] if i <= len(entries) else 0)
               for i in range(1, MAX_MAPPED + 1)]
    record = _record(name, index, members, sub0_access="rw", sub0_hi=MAX_MAPPED)
    record[0].default = len(entries)
    return record


def drive_object_dictionary(node_id: int, *, period_s: float = 0.02, gripper: bool = False,
                            serial: int | None = None) -> ObjectDictionary:
    """The object dictionary of the emulated drive with `node_id` (1..126), profile section 2.

    `period_s` gives 0x60C2's default; `gripper` the product code (0x1018:2) of a gripper drive;
    `serial` 0x1018:4 (default 0x00010000 + node ID).
    """
    if not 1 <= node_id <= 126:
        raise ValueError(f"a drive's node ID must be 1..126 (127 is the host), got {node_id}")
    value, exponent = interpolation_period(period_s)
    od = ObjectDictionary()
    od.node_id = node_id
    add = od.add_object
    add(_var("Device type", 0x1000, 0, UNSIGNED32, "ro", DEVICE_TYPE))
    add(_var("Error register", 0x1001, 0, UNSIGNED8, "ro", 0, mappable=True))
    add(_var("COB-ID SYNC", 0x1005, 0, UNSIGNED32, "rw", COB_SYNC))
    add(_record("Consumer heartbeat time", 0x1016, [("Consumer heartbeat time 1", UNSIGNED32, "rw", 0)]))
    add(_var("Producer heartbeat time", 0x1017, 0, UNSIGNED16, "rw", 0))
    add(_record("Identity object", 0x1018, [
        ("Vendor-ID", UNSIGNED32, "ro", VENDOR_ID),
        ("Product code", UNSIGNED32, "ro", PRODUCT_GRIPPER if gripper else PRODUCT_JOINT),
        ("Revision number", UNSIGNED32, "ro", REVISION),
        ("Serial number", UNSIGNED32, "ro", 0x00010000 + node_id if serial is None else serial),
    ]))
    add(_record("RPDO1 communication parameter", 0x1400, [
        ("COB-ID used by RPDO", UNSIGNED32, "rw", COB_RPDO1 + node_id),
        ("Transmission type", UNSIGNED8, "rw", 1),
    ]))
    add(_mapping("RPDO1 mapping parameter", 0x1600, RPDO1_MAPPING))
    add(_record("TPDO1 communication parameter", 0x1800, [
        ("COB-ID used by TPDO", UNSIGNED32, "rw", COB_TPDO1 + node_id),
        ("Transmission type", UNSIGNED8, "rw", 1),
    ]))
    add(_record("TPDO2 communication parameter", 0x1801, [
        ("COB-ID used by TPDO", UNSIGNED32, "rw", COB_TPDO2 + node_id),
        ("Transmission type", UNSIGNED8, "rw", 1),
    ]))
    add(_mapping("TPDO1 mapping parameter", 0x1A00, TPDO1_MAPPING))
    add(_mapping("TPDO2 mapping parameter", 0x1A01, TPDO2_MAPPING))
    add(_var("Error code", 0x603F, 0, UNSIGNED16, "ro", 0, mappable=True))
    add(_var("Controlword", 0x6040, 0, UNSIGNED16, "rw", 0, mappable=True))
    add(_var("Statusword", 0x6041, 0, UNSIGNED16, "ro", 0, mappable=True))
    add(_var("Quick stop option code", 0x605A, 0, INTEGER16, "rw", 2, lo=0, hi=8))
    add(_var("Modes of operation", 0x6060, 0, INTEGER8, "rw", 0, mappable=True))
    add(_var("Modes of operation display", 0x6061, 0, INTEGER8, "ro", 0, mappable=True))
    add(_var("Position actual value", 0x6064, 0, INTEGER32, "ro", 0, mappable=True))
    add(_var("Following error window", 0x6065, 0, UNSIGNED32, "rw", U32_MAX))
    add(_var("Velocity actual value", 0x606C, 0, INTEGER32, "ro", 0, mappable=True))
    add(_var("Target position", 0x607A, 0, INTEGER32, "rw", 0, mappable=True))
    add(_record("Software position limit", 0x607D, [
        ("Min position limit", INTEGER32, "rw", I32_MIN),
        ("Max position limit", INTEGER32, "rw", I32_MAX),
    ]))
    add(_var("Max profile velocity", 0x607F, 0, UNSIGNED32, "rw", U32_MAX))
    add(_var("Profile velocity", 0x6081, 0, UNSIGNED32, "rw", U32_MAX, mappable=True))
    add(_var("Quick stop deceleration", 0x6085, 0, UNSIGNED32, "rw", U32_MAX))
    add(_record("Interpolation time period", 0x60C2, [
        ("Interpolation time period value", UNSIGNED8, "rw", value),
        ("Interpolation time index", INTEGER8, "rw", exponent),
    ], bounds={1: (1, 0xFF), 2: (-6, 0)}))
    add(_var("Max acceleration", 0x60C5, 0, UNSIGNED32, "rw", U32_MAX))
    add(_var("Digital inputs", 0x60FD, 0, UNSIGNED32, "ro", 0, mappable=True))
    add(_record("Digital outputs", 0x60FE, [("Physical outputs", UNSIGNED32, "rw", 0)], mappable=frozenset({1})))
    add(_var("Supported drive modes", 0x6502, 0, UNSIGNED32, "ro", SUPPORTED_MODES))
    return od


def variables(od: ObjectDictionary) -> list[ODVariable]:
    """Every variable of `od` (records flattened), in index, sub-index order."""
    out: list[ODVariable] = []
    for index in od:
        obj = od[index]
        if isinstance(obj, ODVariable):
            out.append(obj)
        else:
            out.extend(obj[sub] for sub in obj)
    return out
