"""The CiA 402 profile's process data: which objects each PDO maps, and its DBC.

One mapping, used three ways: the controller writes it to the drives over SDO at start-up,
the emulated drives check what they were given against it, and ``pdo_dbc_text`` turns it
into ``dbc/uwarm_cia402_pdo.dbc`` (written by ``tools/gen_cia402_pdo_dbc.py``, committed, so
``cantools decode`` reads a ``bus.log`` of the profile and the plain codec packs the
cyclic frames at 1 kHz).  COB-IDs are CANopen's predefined connection set.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from uwarm_common import cia402

PDO_DBC_PATH = Path(__file__).resolve().parent.parent / "dbc" / "uwarm_cia402_pdo.dbc"
EDS_PATH = Path(__file__).resolve().parent.parent / "eds" / "uwarm_cia402_joint.eds"
NODE_IDS = (1, 2)  # joint 1, joint 2
SYNC_ID = 0x080
SYNC_OVERFLOW = 240  # 0x1019: the SYNC carries a counter 1..240
EMCY_BASE = 0x080
HEARTBEAT_BASE = 0x700
SDO_TX_BASE, SDO_RX_BASE = 0x580, 0x600


@dataclass(frozen=True)
class Entry:
    index: int
    subindex: int
    bits: int
    signed: bool
    signal: str
    unit: str = ""


@dataclass(frozen=True)
class Pdo:
    name: str  # RPDO1, TPDO1, ...
    receive: bool  # True: master -> drive
    number: int  # 1..4
    cob_base: int  # + node ID
    transmission: int  # 1: every SYNC, n: every n-th SYNC (synchronous, cyclic)
    entries: tuple[Entry, ...]

    @property
    def comm_index(self) -> int:
        return (0x1400 if self.receive else 0x1800) + self.number - 1

    @property
    def map_index(self) -> int:
        return (0x1600 if self.receive else 0x1A00) + self.number - 1

    @property
    def length(self) -> int:
        return sum(e.bits for e in self.entries) // 8


RPDO1 = Pdo("RPDO1", True, 1, 0x200, 1, (
    Entry(cia402.CONTROLWORD, 0, 16, False, "Controlword"),
    Entry(cia402.TARGET_TORQUE, 0, 16, True, "TargetTorque", "permille"),
))
TPDO1 = Pdo("TPDO1", False, 1, 0x180, 1, (
    Entry(cia402.STATUSWORD, 0, 16, False, "Statusword"),
    Entry(cia402.POSITION_ACTUAL, 0, 32, True, "PositionActual", "counts"),
    Entry(cia402.TORQUE_ACTUAL, 0, 16, True, "TorqueActual", "permille"),
))
TPDO2 = Pdo("TPDO2", False, 2, 0x280, 10, (
    Entry(cia402.VELOCITY_ACTUAL, 0, 32, True, "VelocityActual", "counts/s"),
))
PDOS = (RPDO1, TPDO1, TPDO2)


def message_name(pdo: Pdo, joint: int) -> str:
    return f"{pdo.name}_J{joint}"


def signal_name(entry: Entry, joint: int) -> str:
    return f"J{joint}_{entry.signal}"


def mapping_value(entry: Entry) -> int:
    """The 0x16xx/0x1Axx sub-entry: index << 16 | subindex << 8 | bit length."""
    return entry.index << 16 | entry.subindex << 8 | entry.bits


def _range(bits: int, signed: bool) -> tuple[int, int]:
    return (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)


def pdo_dbc_text() -> str:
    """The DBC of the profile's frames (cyclic PDOs, SYNC, and for decoding: EMCY,
    heartbeat), from the mapping above."""
    import cantools.database
    from cantools.database.can import Message, Signal

    def sig(name: str, start: int, bits: int, signed: bool, unit: str = "",
            comment: str | None = None) -> Signal:
        lo, hi = _range(bits, signed)
        return Signal(name, start, bits, byte_order="little_endian", is_signed=signed,
                      minimum=lo, maximum=hi, unit=unit or None, comment=comment)

    msgs = [Message(SYNC_ID, "SYNC", 1, [sig("Sync_Counter", 0, 8, False, "",
                                             "1..240 (0x1019 overflow)")],
                    senders=["CONTROLLER"], cycle_time=1,
                    comment="CANopen SYNC from the controller, with counter")]
    for joint, node in enumerate(NODE_IDS, start=1):
        for pdo in PDOS:
            signals, start = [], 0
            for e in pdo.entries:
                signals.append(sig(signal_name(e, joint), start, e.bits, e.signed, e.unit,
                                   f"0x{e.index:04X}:{e.subindex}"))
                start += e.bits
            msgs.append(Message(pdo.cob_base + node, message_name(pdo, joint), pdo.length,
                                signals, senders=["CONTROLLER" if pdo.receive else f"DRIVE{joint}"],
                                cycle_time=pdo.transmission,
                                comment=f"{pdo.name} of drive node {node} (joint {joint})"))
        msgs.append(Message(EMCY_BASE + node, f"EMCY_J{joint}", 8, [
            sig(f"J{joint}_ErrorCode", 0, 16, False), sig(f"J{joint}_ErrorRegister", 16, 8, False),
            sig(f"J{joint}_Manufacturer", 24, 32, False)], senders=[f"DRIVE{joint}"],
            comment=f"Emergency of drive node {node}"))
        msgs.append(Message(HEARTBEAT_BASE + node, f"HEARTBEAT_J{joint}", 1, [
            sig(f"J{joint}_NmtState", 0, 8, False, "", "0 boot-up, 4 stopped, 5 operational, "
                "127 pre-operational")], senders=[f"DRIVE{joint}"], cycle_time=100,
            comment=f"Heartbeat of drive node {node}"))
    from cantools.database.can import Node

    nodes = [Node("CONTROLLER")] + [Node(f"DRIVE{j}") for j in range(1, len(NODE_IDS) + 1)]
    db = cantools.database.Database(messages=msgs, nodes=nodes, version="uwarm-hil cia402 1")
    return str(db.as_dbc_string()).replace("\r\n", "\n")
