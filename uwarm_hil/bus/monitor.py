"""What the launcher reads from the bus while a run goes: the controller's state (confirmed
by two status frames in a row, so one odd or spoofed frame changes nothing), its missed
cycles, the tracking error while ACTIVE, the plant's time, and the zero-torque frames the
controller sends when it stops.

In the CiA 402 profile 0x201..0x203 are the drives' RPDO1s, not the DBC's surface, plant
status and tracking frames (the controller does not send those there): the line counts the
SYNCs and shows each drive's state and torque from its TPDO1 instead."""

from __future__ import annotations

import threading

import can

from uwarm_common.cia402 import DriveState, state_of
from uwarm_common.cia402_pdo import NODE_IDS, SYNC_ID, TPDO1
from uwarm_common.codec import Codec
from uwarm_common.observer import StreamObserver
from uwarm_common.protocol import State

CONFIRMATIONS = 2  # identical status frames in a row before the state is believed
# a drive's state in a few letters, for the live line
DRIVE_SHORT = {DriveState.OPERATION_ENABLED: "on", DriveState.SWITCHED_ON: "ready",
               DriveState.QUICK_STOP_ACTIVE: "qstop", DriveState.FAULT: "FAULT",
               DriveState.FAULT_REACTION_ACTIVE: "FAULT", DriveState.SWITCH_ON_DISABLED: "off",
               DriveState.READY_TO_SWITCH_ON: "off", DriveState.NOT_READY_TO_SWITCH_ON: "off"}


def state_name(value: float) -> str:
    try:
        return State(int(value)).name
    except ValueError:
        return f"UNKNOWN({int(value)})"


class LiveMonitor:
    """Called by the recorder thread with each frame; read by the launcher's main loop."""

    def __init__(self, codec: Codec, key: bytes | None = None, profile: str = "dbc") -> None:
        """``key``: the secured CAN FD profile's, so its torque frames are verified."""
        self.codec = codec
        self.cia402 = profile == "cia402"
        # CiA 402: each drive's TPDO1 (statusword, position, torque actual in per mille)
        self._tpdo1 = {TPDO1.cob_base + n: j for j, n in enumerate(NODE_IDS)}
        self.drive_word: list[int | None] = [None] * len(NODE_IDS)
        self.drive_torque = [0] * len(NODE_IDS)
        self.counts: dict[int, int] = {}
        self._status = codec["CONTROLLER_STATUS"]
        self._tracking = codec["CONTROLLER_TRACKING"]
        self._plant = codec["PLANT_STATUS"]
        self._torque = codec["TORQUE_COMMAND"]
        # (CiA 402: the tracking and plant status IDs are RPDO1s; only the status is ours)
        self._scratch = {c.frame_id: [0.0] * len(c.signal_names) for c in (
            (self._status,) if self.cia402 else (self._status, self._tracking, self._plant))}
        self.streams = StreamObserver(codec, key)  # the torque stream (bound or secured)
        self._i_state = self._status.index("CtrlStatus_State")
        self._i_overruns = self._status.index("CtrlStatus_Overruns")
        self._i_e = self._tracking.indices("CtrlTracking_E1", "CtrlTracking_E2")
        self._i_sim = self._plant.index("PlantStatus_SimTime")
        self.state = "-"
        self._candidate = ("-", 0)
        self.states_seen: set[str] = set()
        self.overruns: int | None = None
        self.e_sq = 0.0
        self.e_n = 0
        self.sim_time: float | None = None
        self.zero_torque_frames = 0  # enable off, both torques zero
        self.lock = threading.Lock()

    def __call__(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        with self.lock:
            self.counts[fid] = self.counts.get(fid, 0) + 1
            if self.streams.accept(msg) == "torque":
                tq = self.streams.torque
                if not tq.enable and tq.tau1 == 0.0 and tq.tau2 == 0.0:
                    self.zero_torque_frames += 1
                return
            out = self._scratch.get(fid)
            if out is None or msg.is_error_frame or msg.is_remote_frame:
                joint = self._tpdo1.get(fid) if self.cia402 else None
                if joint is not None and len(msg.data) == 8 and not msg.is_error_frame:
                    self.drive_word[joint] = int.from_bytes(msg.data[0:2], "little")
                    self.drive_torque[joint] = int.from_bytes(msg.data[6:8], "little",
                                                              signed=True)
                return
            if fid == self._status.frame_id:
                if self._status.decode(msg.data, out) == 0:
                    self._on_status(state_name(out[self._i_state]), int(out[self._i_overruns]))
            elif fid == self._tracking.frame_id:
                if self.state == "ACTIVE" and self._tracking.decode(msg.data, out) == 0:
                    e1, e2 = out[self._i_e[0]], out[self._i_e[1]]
                    self.e_sq += e1 * e1 + e2 * e2
                    self.e_n += 1
            elif fid == self._plant.frame_id and self._plant.decode(msg.data, out) == 0:
                self.sim_time = out[self._i_sim]

    def _on_status(self, name: str, overruns: int) -> None:
        seen, n = self._candidate
        self._candidate = (name, n + 1 if name == seen else 1)
        if self._candidate[1] >= CONFIRMATIONS:
            self.state = name
            self.states_seen.add(name)
            self.overruns = overruns

    def line(self, elapsed: float) -> str:
        if self.cia402:
            return self._cia402_line(elapsed)
        with self.lock:
            cycles = self.counts.get(self._torque.frame_id, 0)
            rms = f"{(self.e_sq / self.e_n) ** 0.5 * 1e3:7.3f}" if self.e_n else "      -"
            sim = f"{self.sim_time:6.2f}" if self.sim_time is not None else "     -"
            missed = f"{self.overruns:4d}" if self.overruns is not None else "   -"
            return (f"\r  {elapsed:6.1f} s  plant t {sim} s  torque frames {cycles:7d}  "
                    f"missed {missed}  {self.state:6s}  e_rms {rms} mrad ")

    def _cia402_line(self, elapsed: float) -> str:
        with self.lock:
            syncs = self.counts.get(SYNC_ID, 0)
            missed = f"{self.overruns:4d}" if self.overruns is not None else "   -"
            drives = "  ".join(
                f"drive {n} {_drive_short(w):5s} {t:5d} permille" if w is not None
                else f"drive {n}     -" for n, w, t in zip(NODE_IDS, self.drive_word,
                                                           self.drive_torque, strict=True))
            return (f"\r  {elapsed:6.1f} s  SYNC {syncs:7d}  missed {missed}  {self.state:6s}  "
                    f"{drives} ")


def _drive_short(word: int) -> str:
    state = state_of(word)
    return DRIVE_SHORT.get(state, "?") if state is not None else "?"
