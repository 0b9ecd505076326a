"""The operator's e-stop reaches the emulated CiA 402 drives, whatever the master sends."""

from __future__ import annotations

import os

import can
import pytest

from plant_emulator.drives.cia402 import EmulatedDrive
from plant_emulator.hardware.cia402_link import Cia402PlantHardware
from plant_emulator.hardware.faults import BusFaults
from uwarm_common.cia402 import DriveState as D
from uwarm_common.cia402_pdo import EDS_PATH, PDO_DBC_PATH
from uwarm_common.codec import load_codec
from uwarm_common.frames import make_operator_frame
from uwarm_common.plain_codec import load_plain_codec
from uwarm_common.protocol import OpCommand, OpTarget, Refusal
from uwarm_common.secoc import make_command

ENABLE_OPERATION, SHUTDOWN, SWITCH_ON = 0x000F, 0x0006, 0x0007


def _enabled_drive() -> EmulatedDrive:
    d = EmulatedDrive(20000, 3000, quick_stop_option=2)
    d.mode = 10
    for cw in (SHUTDOWN, SWITCH_ON, ENABLE_OPERATION):
        d.on_sync(True, cw, 250)
    assert d.state == D.OPERATION_ENABLED and d.torque_nm() == pytest.approx(5.0)
    return d


def test_estop_is_a_latched_quick_stop_the_master_cannot_undo() -> None:
    d = _enabled_drive()
    d.estop()
    assert d.state == D.QUICK_STOP_ACTIVE and d.torque_nm() == 0.0  # at once, not at a SYNC
    d.on_sync(True, ENABLE_OPERATION, 250)  # the master insists; this SYNC reports the stop
    assert d.state == D.QUICK_STOP_ACTIVE and d.torque_nm() == 0.0
    d.on_sync(True, ENABLE_OPERATION, 250)
    assert d.state == D.SWITCH_ON_DISABLED and d.torque_nm() == 0.0  # transition 12
    for cw in (SHUTDOWN, SWITCH_ON, ENABLE_OPERATION) * 2:
        d.on_sync(True, cw, 250)
        assert d.state == D.SWITCH_ON_DISABLED and d.torque_nm() == 0.0
    d.release()
    for cw in (SHUTDOWN, SWITCH_ON, ENABLE_OPERATION):
        d.on_sync(True, cw, 250)
    assert d.state == D.OPERATION_ENABLED and d.torque_nm() == pytest.approx(5.0)


def test_estop_of_a_switched_on_drive_and_a_quick_stop_that_stays() -> None:
    d = EmulatedDrive(20000, 3000)
    for cw in (SHUTDOWN, SWITCH_ON):
        d.on_sync(True, cw, 0)
    d.estop()
    assert d.state == D.SWITCH_ON_DISABLED  # transition 10
    stays = EmulatedDrive(20000, 3000, quick_stop_option=6)  # stays in QUICK_STOP_ACTIVE
    stays.mode = 10
    for cw in (SHUTDOWN, SWITCH_ON, ENABLE_OPERATION):
        stays.on_sync(True, cw, 100)
    stays.estop()
    stays.on_sync(True, ENABLE_OPERATION, 100)  # transition 16 is refused while latched
    assert stays.state == D.QUICK_STOP_ACTIVE and stays.torque_nm() == 0.0


def test_a_fault_during_the_estop_still_resets_to_switch_on_disabled() -> None:
    d = _enabled_drive()
    d.estop()
    assert d.fault(0x5000)
    d.on_sync(True, 0x0080, 0)  # FAULT_REACTION_ACTIVE -> FAULT, then the reset edge
    d.on_sync(True, 0x0000, 0)
    d.on_sync(True, 0x0080, 0)
    assert d.state == D.SWITCH_ON_DISABLED and d.fault_code == 0


class _Drives:
    def __init__(self, channel: str, key: bytes | None = None) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.hw = Cia402PlantHardware(self.bus, load_plain_codec(PDO_DBC_PATH), EDS_PATH,
                                      load_codec(), key, BusFaults())
        for d in self.hw.drives:
            d.mode = 10
            for cw in (SHUTDOWN, SWITCH_ON, ENABLE_OPERATION):
                d.on_sync(True, cw, 100)

    def frame(self, data: bytes) -> None:
        self.hw.handle(can.Message(arbitration_id=0x020, is_extended_id=False, data=data))

    def close(self) -> None:
        self.bus.shutdown()


def test_operator_frames_estop_and_reset_both_drives() -> None:
    drives = _Drives("estop-plain")
    try:
        codec = load_codec()
        drives.frame(make_operator_frame(codec, 1, OpCommand.ESTOP))
        hw = drives.hw
        assert hw.estopped and hw.estops == 1
        assert [d.state for d in hw.drives] == [D.QUICK_STOP_ACTIVE] * 2
        assert [d.torque_nm() for d in hw.drives] == [0.0, 0.0]
        drives.frame(make_operator_frame(codec, 2, OpCommand.RESET))
        assert not hw.estopped and not any(d.estopped for d in hw.drives)
        assert hw.frames_summary()["estops"] == 1
    finally:
        drives.close()


def test_with_a_key_reset_needs_the_plants_nonce_but_estop_never_does() -> None:
    key = os.urandom(16)
    drives = _Drives("estop-key", key)
    try:
        codec = load_codec()
        op = codec["OPERATOR_COMMAND"]
        hw = drives.hw
        drives.frame(make_command(op, 1, OpCommand.ESTOP))  # no MAC: stopping needs no key
        assert hw.estopped
        drives.frame(make_command(op, 2, OpCommand.RESET, target=OpTarget.PLANT))
        assert hw.estopped and hw.gate.last_refusal == Refusal.NOT_AUTHENTICATED
        nonce = hw.gate.nonces.current
        drives.frame(make_command(op, 3, OpCommand.RESET, target=OpTarget.CONTROLLER,
                                  nonce=nonce, key=key))  # the controller's: not ours
        assert hw.estopped
        drives.frame(make_command(op, 4, OpCommand.RESET, target=OpTarget.PLANT, nonce=nonce,
                                  key=key))
        assert not hw.estopped and hw.gate.last_refusal == Refusal.NONE
        assert hw.gate.nonces.current != nonce  # judged: the nonce rotated
    finally:
        drives.close()
