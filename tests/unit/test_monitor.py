"""The launcher's live line (issue 26: in the CiA 402 profile it stayed blank the whole run,
and it read the drives' RPDO1s at 0x201/0x202 as the DBC's surface and plant status)."""

from __future__ import annotations

import can

from uwarm_common.codec import load_codec
from uwarm_common.protocol import State
from uwarm_common.streams import ControllerStatus, ControllerStatusFrames
from uwarm_hil.bus.monitor import LiveMonitor

CODEC = load_codec()


def _feed(monitor: LiveMonitor, fid: int, data: bytes) -> None:
    monitor(can.Message(arbitration_id=fid, data=data, is_extended_id=False))


def _status(frames: ControllerStatusFrames, state: State) -> bytes:
    st = ControllerStatus()
    st.state = int(state)
    return bytes(frames.pack_status(st))


def test_the_cia402_line_counts_syncs_and_shows_each_drive() -> None:
    m = LiveMonitor(CODEC, profile="cia402")
    frames = ControllerStatusFrames(CODEC)
    for _ in range(2):
        _feed(m, 0x200, _status(frames, State.ACTIVE))
    for _ in range(5):
        _feed(m, 0x080, bytes([1]))
        # RPDO1 of drive 2 at 0x202: controlword 0x000F, torque 500 per mille; never the plant
        _feed(m, 0x202, (0x000F).to_bytes(2, "little") + (500).to_bytes(2, "little"))
    # TPDO1: statusword (operation enabled 0x0027, fault 0x0008), position, torque actual
    _feed(m, 0x181, (0x0027).to_bytes(2, "little") + bytes(4) + (123).to_bytes(2, "little"))
    _feed(m, 0x182, (0x0008).to_bytes(2, "little") + bytes(4)
          + (-45).to_bytes(2, "little", signed=True))
    line = m.line(3.0)
    assert "SYNC       5" in line and "ACTIVE" in line, line
    assert "drive 1 on      123 permille" in line and "drive 2 FAULT   -45 permille" in line
    assert m.sim_time is None  # 0x202 is not PLANT_STATUS in this profile


def test_the_dbc_line_is_unchanged() -> None:
    m = LiveMonitor(CODEC)
    assert "torque frames" in m.line(1.0) and "e_rms" in m.line(1.0)
