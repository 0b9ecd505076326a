"""The isolated bus's kernel ID filter in the kernel (tests/unit/test_udp_filters.py checks
the program itself): a filtered socket is given its IDs and nothing else."""

from __future__ import annotations

import json
import sys

import pytest

pytestmark = pytest.mark.netns
PY = sys.executable

SCRIPT = """
import json, socket
import can
from uwarm_common.bus import ISOLATED_GROUP, ISOLATED_PORT, open_bus
from uwarm_common.udp_filters import filter_ids
rx, plain, tx = (open_bus(interface="udp_multicast") for _ in range(3))
filtered = filter_ids(rx, [0x7E1, 0x300])
def send(fid, ext=False):
    tx.send(can.Message(arbitration_id=fid, data=bytes([fid & 0xFF]), is_extended_id=ext))
for fid, ext in [(0x7E0, False), (0x7E1, False), (0x10, False), (0x1FFFF7E1, True)]:
    send(fid, ext)
raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
raw.sendto(b"not a frame", (ISOLATED_GROUP, ISOLATED_PORT))
send(0x300)
send(0x7FF)
def ids(bus, until):
    got = []
    while (m := bus.recv(5.0)) is not None:
        got.append(m.arbitration_id)
        if m.arbitration_id == until:
            break
    return got
print(json.dumps({"filtered": filtered, "rx": ids(rx, 0x300), "rx_undecodable": rx.undecodable,
                  "plain": ids(plain, 0x7FF), "plain_undecodable": plain.undecodable}))
for b in (rx, plain, tx):
    b.shutdown()
"""


def test_a_filtered_socket_gets_its_ids_and_datagrams_it_cannot_read(isolated) -> None:
    r = isolated([PY, "-c", SCRIPT], timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["filtered"]
    assert res["plain"] == [0x7E0, 0x7E1, 0x10, 0x1FFFF7E1, 0x300, 0x7FF]  # all sent
    assert res["plain_undecodable"] == 1
    assert res["rx"] == [0x7E1, 0x300]  # 0x300 was sent after the datagram that is no frame
    assert res["rx_undecodable"] == 1  # what the filter cannot read reaches python-can
