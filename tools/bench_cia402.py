"""One 1 kHz cycle of the CiA 402 profile, two ways, measured in one run.

Per cycle the master decodes TPDO1 of two drives, encodes RPDO1 for each and sends them and a
SYNC.  "library": the ``canopen`` library's own PDO path (``Network.notify`` -> the TPDO map's
callback -> ``PdoVariable.raw``; ``PdoVariable.raw = ``, ``PdoMap.transmit``,
``SyncProducer.transmit``).  "own codec": the plain codec compiled from the PDO DBC, as
``controller/cia402_hardware.py`` does it.  Both send on a python-can virtual bus with no
reader; decoded values and RPDO bytes are compared.  Prints the medians and their ratio.
"""

from __future__ import annotations

import statistics
import sys
import time

import can
import canopen

from uwarm_common.cia402_pdo import EDS_PATH, PDO_DBC_PATH, RPDO1, TPDO1, message_name
from uwarm_common.plain_codec import load_plain_codec

CYCLES = 20000


def library_cycle_factory(bus: can.BusABC):  # type: ignore[no-untyped-def]
    net = canopen.Network(bus)
    nodes = [net.add_node(n, str(EDS_PATH)) for n in (1, 2)]
    for node in nodes:
        node.tpdo.read(from_od=True)
        node.rpdo.read(from_od=True)
        node.tpdo[1].subscribe()
    tx = [n.rpdo[1] for n in nodes]
    rx = [n.tpdo[1] for n in nodes]
    frames = [bytes.fromhex("3702E8030000C800"), bytes.fromhex("3702F0FFFFFF9CFF")]
    out = []

    def cycle(k: int) -> None:
        for j in range(2):
            net.notify(0x181 + j, frames[j], 0.0)
            m = rx[j]
            out.append((m["Statusword"].raw, m["Position actual value"].raw,
                        m["Torque actual value"].raw))
            t = tx[j]
            t["Controlword"].raw = 0x0F
            t["Target torque"].raw = 50 - k % 100
            t.transmit()
            out.append(bytes(t.data))
        net.sync.transmit(k % 240 + 1)
    return cycle, out


def own_cycle_factory(bus: can.BusABC):  # type: ignore[no-untyped-def]
    codec = load_plain_codec(PDO_DBC_PATH)
    rx = [codec[message_name(TPDO1, j)] for j in (1, 2)]
    tx = [codec[message_name(RPDO1, j)] for j in (1, 2)]
    sync = codec["SYNC"]
    msgs = [can.Message(arbitration_id=c.frame_id, is_extended_id=False,
                        data=bytearray(c.length)) for c in tx]
    msg_sync = can.Message(arbitration_id=0x80, is_extended_id=False, data=bytearray(1))
    frames = [bytes.fromhex("3702E8030000C800"), bytes.fromhex("3702F0FFFFFF9CFF")]
    vals, txv, sv = [0.0, 0.0, 0.0], [0.0, 0.0], [0.0]
    out = []

    def cycle(k: int) -> None:
        for j in range(2):
            rx[j].decode(frames[j], vals)
            out.append((int(vals[0]), int(vals[1]), int(vals[2])))
            txv[0], txv[1] = 0x0F, 50 - k % 100
            tx[j].encode(txv, msgs[j].data)
            bus.send(msgs[j])
            out.append(bytes(msgs[j].data))
        sv[0] = k % 240 + 1
        sync.encode(sv, msg_sync.data)
        bus.send(msg_sync)
    return cycle, out


def main() -> int:
    """Both paths interleaved cycle by cycle, so machine load hits them alike."""
    with can.Bus(interface="virtual", channel="bench-cia402") as bus:
        lib_cycle, lib_out = library_cycle_factory(bus)
        own_cycle, own_out = own_cycle_factory(bus)
        lib, own = [], []
        clock = time.perf_counter_ns
        for k in range(CYCLES):
            t0 = clock()
            lib_cycle(k)
            t1 = clock()
            own_cycle(k)
            t2 = clock()
            lib.append(t1 - t0)
            own.append(t2 - t1)
    if lib_out != own_out:
        print("error: the two paths decoded or encoded different values", file=sys.stderr)
        return 1
    lib_us, own_us = statistics.median(lib) / 1000.0, statistics.median(own) / 1000.0
    print(f"per cycle (2 TPDO in, 2 RPDO + SYNC out), median of {CYCLES}, interleaved: "
          f"canopen library {lib_us:.1f} us, own codec {own_us:.1f} us, "
          f"ratio {lib_us / own_us:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
