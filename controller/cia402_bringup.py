"""CiA 402 bring-up: the drives booted, configured over SDO and started, then watched.

Uses the ``canopen`` library for what it is good at: ``boot`` waits for each drive's
heartbeat, checks the device type (0x1000: profile 402), configures the drive over SDO
(mode 10 = cyclic synchronous torque, quick-stop option, heartbeat time, SYNC counter, the
PDO mapping of ``cia402_pdo``), reads the scaling (rated torque 0x6076, max torque 0x6072,
encoder resolution 0x608F) and starts the drives (NMT OPERATIONAL).  From then on the
heartbeats and EMCYs the cyclic path hands to the library (``Network.notify``) are watched
here: a drive's EMCY, a lost heartbeat or a drive that leaves OPERATIONAL is a verdict for
the supervisor, and which drive faulted and why is kept for the summary.  The cyclic
PDO + SYNC path is ``controller.cia402_hardware``.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from typing import Any

import can
import canopen

from uwarm_common import cia402
from uwarm_common.cia402 import EMCY_MEANING, DriveState
from uwarm_common.cia402_pdo import NODE_IDS, PDOS, SYNC_OVERFLOW
from uwarm_common.port import BusPort
from uwarm_common.protocol import FaultReason

NMT_OPERATIONAL = 5  # heartbeat state byte
DRIVE_FAULTS_KEPT = 20  # drive faults recorded (which drive, why) for the summary
SDO_TIMEOUT_S = 2.0  # the library default 0.3 s is short for a drive emulated on a busy host


class DriveSetupError(RuntimeError):
    """A drive is missing or cannot be configured for the profile."""


class DriveBringUp:
    port: BusPort
    verdict: FaultReason  # for the supervisor (the I/O's contract, controller.contract)
    state: list[DriveState | None]  # the drives' states, from their statuswords
    statusword: list[int]
    _in_fault: list[bool]

    def __init__(self, bus: can.BusABC, object_dictionaries: list[str], period_ns: int,
                 heartbeat_ms: int, heartbeat_timeout_ms: int, quick_stop_option: int,
                 boot_timeout_s: float, clock: Callable[[], int], stall_cap_ns: int) -> None:
        """``stall_cap_ns`` (lockstep): one heartbeat check counts at most this much
        silence, so a machine that stood still (a loaded host, an emulator: every process
        frozen, then the clock jumps) does not read as drives gone; 0: wall-clock time."""
        if len(object_dictionaries) != len(NODE_IDS):
            raise ValueError(f"one EDS/DCF per drive: {len(NODE_IDS)} needed")
        self.clock = clock
        self.period_ns = period_ns
        self.heartbeat_ms = heartbeat_ms
        self.heartbeat_timeout_ns = heartbeat_timeout_ms * 1_000_000
        self.stall_cap_ns = stall_cap_ns
        self.silent_ns = [0, 0]  # per drive: silence counted since its last heartbeat
        self._checked_ns = 0
        self.quick_stop_option = quick_stop_option
        self.boot_timeout_s = boot_timeout_s
        self.network = canopen.Network(bus)
        self.nodes = [self.network.add_node(nid, od) for nid, od in
                      zip(NODE_IDS, object_dictionaries, strict=True)]
        # scaling: the object dictionary's defaults until the drives tell us theirs
        self.rated_mnm = [_default(n, cia402.RATED_TORQUE) for n in self.nodes]
        self.max_permille = [_default(n, cia402.MAX_TORQUE) for n in self.nodes]
        first = self.nodes[0]
        self.counts_per_rev = _default(first, cia402.ENCODER_RESOLUTION, 1) // max(
            1, _default(first, cia402.ENCODER_RESOLUTION, 2))
        # which drive faulted the pair and why, in order (the run's cause line names it)
        self.drive_faults: list[dict[str, Any]] = []
        self.heartbeat_ns = [0, 0]
        self.heartbeat_state = [-1, -1]
        self.seen_operational = [False, False]  # a heartbeat said OPERATIONAL since start
        self.heartbeat_lost = [0, 0]
        self.emcy: list[dict[str, Any]] = []
        self.started = False
        self.setup: dict[str, Any] = {}
        for j, node in enumerate(self.nodes):
            node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
            node.nmt.add_heartbeat_callback(self._make_on_heartbeat(j))
            node.emcy.add_callback(self._make_on_emcy(j))

    def _make_on_heartbeat(self, joint: int) -> Callable[[int], None]:
        def on_heartbeat(state: int) -> None:
            self.heartbeat_ns[joint] = self.clock()
            self.silent_ns[joint] = 0
            self.heartbeat_state[joint] = state
            if state == NMT_OPERATIONAL:
                self.seen_operational[joint] = True
        return on_heartbeat

    def _make_on_emcy(self, joint: int) -> Callable[[Any], None]:
        def on_emcy(err: Any) -> None:
            if err.code == 0:
                return  # error reset / no error
            if len(self.emcy) < 100:
                self.emcy.append({"t_ns": self.clock(), "node": NODE_IDS[joint],
                                  "code": f"0x{err.code:04X}", "register": err.register})
            self._drive_fault(joint, f"EMCY 0x{err.code:04X} "
                                     f"({EMCY_MEANING.get(err.code, 'see the drive manual')})")
            self.verdict = FaultReason.PLANT_FAULT
        return on_emcy

    def _fault_edges(self, *faulted: bool) -> None:
        """A drive's statusword went to (or left) a fault state: the first is recorded."""
        for j, now_faulted in enumerate(faulted):
            state = self.state[j]
            if now_faulted and not self._in_fault[j] and state is not None:
                self._drive_fault(j, f"statusword 0x{self.statusword[j]:04X}: {state.name}")
            self._in_fault[j] = now_faulted

    def _drive_fault(self, joint: int, why: str) -> None:
        if len(self.drive_faults) < DRIVE_FAULTS_KEPT:
            self.drive_faults.append({"t_ns": self.clock(), "node": NODE_IDS[joint],
                                      "joint": joint + 1, "why": why})

    # ------------------------------------------------------------------ start-up
    def boot(self, keep_alive: Callable[[], bool]) -> None:
        """Boot, configure and start the drives; ``keep_alive`` is called every 10 ms while
        waiting (the idle status frame; False: give up).  Raises DriveSetupError with one
        clear line."""
        notifier = can.Notifier(self.port.bus, list(self.network.listeners), 0.01)
        self.network.notifier = notifier
        try:
            deadline = time.monotonic() + self.boot_timeout_s
            while not all(self.heartbeat_ns):
                if time.monotonic() > deadline:
                    missing = [NODE_IDS[j] for j, t in enumerate(self.heartbeat_ns) if not t]
                    raise DriveSetupError(f"no heartbeat from drive node(s) {missing} within "
                                          f"{self.boot_timeout_s:g} s")
                if not keep_alive():
                    raise DriveSetupError("stopped while waiting for the drives")
                time.sleep(0.01)
            for j, node in enumerate(self.nodes):
                try:
                    self._configure(j, node)
                except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
                    raise DriveSetupError(f"drive node {node.id}: SDO: {exc}") from None
                keep_alive()
            for node in self.nodes:
                node.nmt.state = "OPERATIONAL"
        finally:
            notifier.stop()
            self.network.notifier = None
        self.started = True
        now = self.clock()
        self.heartbeat_ns = [now, now]
        self.silent_ns = [0, 0]
        self._checked_ns = now
        self.seen_operational = [False, False]  # a pre-operational beat may still be queued

    def discard_backlog(self) -> None:
        """Nothing to drop: the SDO set-up consumed the start-up traffic, and what follows
        answers our own first SYNC."""

    def _configure(self, joint: int, node: canopen.RemoteNode) -> None:
        sdo = node.sdo
        device = int(sdo[0x1000].raw)
        if device & 0xFFFF != 402:
            raise DriveSetupError(f"drive node {node.id}: device type 0x{device:08X} is not "
                                  "a CiA 402 drive")
        node.nmt.state = "PRE-OPERATIONAL"
        sdo[cia402.MODES_OF_OPERATION].raw = cia402.MODE_CST
        sdo[cia402.QUICK_STOP_OPTION].raw = self.quick_stop_option
        sdo[0x1017].raw = self.heartbeat_ms
        sdo[0x1019].raw = SYNC_OVERFLOW
        sdo[0x1006].raw = self.period_ns // 1000
        for pdo in PDOS:
            maps = node.rpdo if pdo.receive else node.tpdo
            m = maps[pdo.number]
            m.clear()
            for e in pdo.entries:
                m.add_variable(e.index, e.subindex, e.bits)
            m.cob_id = pdo.cob_base + NODE_IDS[joint]
            m.trans_type = pdo.transmission
            m.enabled = True
            m.save()
        self.rated_mnm[joint] = int(sdo[cia402.RATED_TORQUE].raw)
        self.max_permille[joint] = int(sdo[cia402.MAX_TORQUE].raw)
        increments = int(sdo[cia402.ENCODER_RESOLUTION][1].raw)
        revolutions = int(sdo[cia402.ENCODER_RESOLUTION][2].raw)
        if revolutions <= 0 or increments <= 0 or self.rated_mnm[joint] <= 0:
            raise DriveSetupError(f"drive node {node.id}: scaling 0x608F = {increments}/"
                                  f"{revolutions}, 0x6076 = {self.rated_mnm[joint]}")
        cpr = increments // revolutions
        if joint == 0:
            self.counts_per_rev = cpr
        elif cpr != self.counts_per_rev:
            raise DriveSetupError(f"drive node {node.id}: {cpr} counts/rev, drive node "
                                  f"{NODE_IDS[0]} has {self.counts_per_rev}")
        mode = int(sdo[cia402.MODES_OF_OPERATION_DISPLAY].raw)
        if mode != cia402.MODE_CST:
            raise DriveSetupError(f"drive node {node.id}: mode display {mode} after "
                                  f"writing {cia402.MODE_CST} (CST)")
        self.setup[f"node{node.id}"] = {
            "rated_torque_mNm": self.rated_mnm[joint], "max_torque_permille":
            self.max_permille[joint], "counts_per_rev": cpr, "mode": mode,
            "torque_quantum_Nm": self.rated_mnm[joint] * 1e-6}

    def _check_heartbeats(self, now: int) -> None:
        if not self.started:
            return
        for j in range(len(NODE_IDS)):
            # the silence since the last check or the drive's beat, whichever came later
            elapsed = now - max(self._checked_ns, self.heartbeat_ns[j])
            self.silent_ns[j] += min(elapsed, self.stall_cap_ns) if self.stall_cap_ns \
                else elapsed
            if self.silent_ns[j] > self.heartbeat_timeout_ns:
                self._drive_fault(j, f"heartbeat silent for more than "
                                     f"{self.heartbeat_timeout_ns * 1e-6:g} ms")
                self.heartbeat_lost[j] += 1
                self.silent_ns[j] = 0  # one verdict per timeout, not one per cycle
                self.verdict = FaultReason.FEEDBACK_STALE
            elif self.seen_operational[j] and self.heartbeat_state[j] != NMT_OPERATIONAL:
                self.seen_operational[j] = False  # it left OPERATIONAL (rebooted, stopped)
                self._drive_fault(j, f"left NMT OPERATIONAL (heartbeat state "
                                     f"0x{self.heartbeat_state[j]:02X})")
                self.verdict = FaultReason.PLANT_FAULT
        self._checked_ns = now

    def pre_operational(self) -> None:
        """Leaving: the drives back to NMT pre-operational (after the cyclic path's stop)."""
        for node in self.nodes:
            with contextlib.suppress(can.CanError, OSError):
                node.nmt.state = "PRE-OPERATIONAL"


def _default(node: canopen.RemoteNode, index: int, sub: int | None = None) -> int:
    """An object's default in the EDS/DCF (1 when it has none)."""
    obj: Any = node.object_dictionary[index]
    if sub is not None:
        obj = obj[sub]
    return int(obj.default or 1)


