"""The master's start-up against emulated drives in one process (python-can virtual bus)."""

from __future__ import annotations

import subprocess
import sys
import threading

import can
import pytest

from controller.cia402_hardware import Cia402ControllerHardware, DriveSetupError
from controller.contract import Sampling
from plant_emulator.hardware.cia402_link import Cia402PlantHardware
from uwarm_common.cia402_pdo import EDS_PATH, PDO_DBC_PATH
from uwarm_common.codec import load_codec
from uwarm_common.plain_codec import load_plain_codec


class Drives:
    """The emulated drives served by a thread until stopped."""

    def __init__(self, channel: str, device_type: int | None = None) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.hw = Cia402PlantHardware(self.bus, load_plain_codec(PDO_DBC_PATH), EDS_PATH)
        if device_type is not None:
            for node in self.hw.bringup.nodes:
                node.data_store.setdefault(0x1000, {})[0] = device_type.to_bytes(4, "little")
        self.running = True
        self.thread = threading.Thread(target=self._serve, daemon=True)

    def _serve(self) -> None:
        self.hw.bringup.boot()
        while self.running:
            self.hw.read_one(0.005)

    def __enter__(self) -> Drives:
        self.thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.running = False
        self.thread.join()
        self.hw.bringup.shutdown()
        self.bus.shutdown()


def _master(channel: str) -> tuple[can.BusABC, Cia402ControllerHardware]:
    bus = can.Bus(interface="virtual", channel=channel)
    hw = Cia402ControllerHardware(bus, load_codec(), load_plain_codec(PDO_DBC_PATH),
                                  [str(EDS_PATH)] * 2, 1_000_000, boot_timeout_s=10.0,
                                  sampling=Sampling())
    return bus, hw


def test_master_configures_the_drives_and_they_accept_the_mapping() -> None:
    with Drives("cia402-ok") as drives:
        bus, hw = _master("cia402-ok")
        try:
            hw.start(lambda: True)
        finally:
            bus.shutdown()
        assert hw.setup["node1"]["mode"] == 10 and hw.setup["node2"]["rated_torque_mNm"] == 20000
        assert hw.counts_per_rev == 1048576
    assert drives.hw.bringup.refused == ["", ""]  # the layout the master wrote is served
    assert [d.mode for d in drives.hw.drives] == [10, 10]


def test_a_drive_that_is_not_cia402_is_refused_in_one_line() -> None:
    with Drives("cia402-bad", device_type=0x00000191):  # CiA 401 I/O module
        bus, hw = _master("cia402-bad")
        try:
            with pytest.raises(DriveSetupError, match=r"drive node 1: device type 0x00000191 "
                                                      r"is not a CiA 402 drive"):
                hw.start(lambda: True)
        finally:
            bus.shutdown()


def test_missing_drives_time_out_and_the_cli_refuses_a_missing_eds() -> None:
    bus = can.Bus(interface="virtual", channel="cia402-none")
    hw = Cia402ControllerHardware(bus, load_codec(), load_plain_codec(PDO_DBC_PATH),
                                  [str(EDS_PATH)] * 2, 1_000_000, boot_timeout_s=0.2,
                                  sampling=Sampling())
    try:
        with pytest.raises(DriveSetupError, match=r"no heartbeat from drive node\(s\) \[1, 2\]"):
            hw.start(lambda: True)
    finally:
        bus.shutdown()
    r = subprocess.run([sys.executable, "-m", "controller.cli", "-i", "virtual", "--profile",
                        "cia402", "--eds", "/nonexistent.dcf"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip() == "error: EDS/DCF not found: /nonexistent.dcf"


def _started_master(stall_cap_ns: int, clock: list[int]) -> Cia402ControllerHardware:
    """A master past start-up (its drives' heartbeats as the callbacks see them), on an
    injected clock: heartbeat timeout 2 s, as in lockstep."""
    bus = can.Bus(interface="virtual", channel="cia402-heartbeat")
    hw = Cia402ControllerHardware(bus, load_codec(), load_plain_codec(PDO_DBC_PATH),
                                  [str(EDS_PATH)] * 2, 1_000_000, heartbeat_timeout_ms=2000,
                                  clock=lambda: clock[0], stall_cap_ns=stall_cap_ns,
                                  sampling=Sampling(lockstep=True))
    bus.shutdown()
    hw.started = True
    hw.heartbeat_ns = [clock[0], clock[0]]
    hw._checked_ns = clock[0]  # noqa: SLF001 - what start() sets
    return hw


def test_lockstep_heartbeats_count_only_the_silence_waited_not_a_frozen_machine() -> None:
    clock = [10**9]
    beat = 0x700  # NMT heartbeat of node 0x700 + id, state OPERATIONAL (0x05)
    for cap, beats_after, verdict in ((150_000_000, False, False), (0, False, True),
                                      (150_000_000, True, False), (0, True, False)):
        hw = _started_master(cap, clock)
        clock[0] += 13 * 10**9  # every process stood still 13 s (seen under emulation)
        if beats_after:  # both drives' beats are the first frames read after it
            for nid in (1, 2):
                hw.network.notify(beat + nid, b"\x05", 0.0)
        hw._check_heartbeats(clock[0])  # noqa: SLF001
        # lockstep: the freeze counts as one check's worth; real time: 13 s of silence,
        # unless the beats were waiting when we woke
        assert (hw.verdict != 0) is verdict, (cap, beats_after)
        assert hw.heartbeat_lost == ([1, 1] if verdict else [0, 0])
    hw = _started_master(150_000_000, clock)
    polls = 0
    while not hw.verdict:  # drives really gone: the master polls 50 ms at a time
        clock[0] += 50_000_000
        hw._check_heartbeats(clock[0])  # noqa: SLF001
        polls += 1
    assert polls == 41 and hw.heartbeat_lost == [1, 1]  # > 2 s of silence waited
