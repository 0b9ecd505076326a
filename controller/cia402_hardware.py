"""The controller's hardware interface for the CiA 402 profile: a CANopen master of two drives.

Start-up (``start``) uses the ``canopen`` library for what it is good at: it waits for each
drive's heartbeat, checks the device type (0x1000: profile 402), configures the drive over SDO
(mode 10 = cyclic synchronous torque, quick-stop option, heartbeat time, SYNC counter, the PDO
mapping of ``cia402_pdo``), reads the scaling (rated torque 0x6076, max torque 0x6072, encoder
resolution 0x608F) and starts the drives (NMT OPERATIONAL).  From then on the 1 kHz path is
the project's own: per cycle ``drain`` decodes TPDO1 of both drives (statusword, position
actual, torque actual) with the plain codec compiled from ``dbc/uwarm_cia402_pdo.dbc``;
``write_torque`` sends an RPDO per drive (controlword, target torque in per-mille of the
rated torque) and then the SYNC, with its counter.  Heartbeats, EMCY and SDO frames go to the
library (``Network.notify``): it runs without a notifier thread of its own once started.

It implements the same contract as ``hardware.ControllerHardware`` (``controller.contract``,
through ``controller.cyclic_io``): a complete TPDO1 set is one ``Sample`` whose counter is
the SYNC it answered, so the node, the supervisor and the law do not know which profile
they drive.  Safety: a drive's EMCY or a lost heartbeat is a
verdict for the supervisor; the drive's fault bit is the plant fault; while the supervisor is
in FAULT/ESTOP (``Outputs.stop``) the drives get a quick stop, then disable voltage.

Operator commands pass the same ``OperatorGate`` as in the DBC profile (E2E check, MAC
against this node's nonce when a key is configured); CONTROLLER_STATUS goes out with
CONTROLLER_CHALLENGE (nonce, last refusal), so ``uwarm-hil operator`` gets its verdict.  PDOs
carry no CRC or counter of their own: a TPDO1 whose statusword is no CiA 402 state is
rejected (OUT_OF_RANGE) rather than acted on.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import canopen

from controller.cyclic_io import CyclicIO
from controller.operator_commands import OperatorCommands, OperatorQueue
from controller.sampling import SampleMaker, Sampling
from uwarm_common import cia402, cia402_pdo
from uwarm_common.cia402 import (
    EMCY_MEANING,
    DriveState,
    Target,
    controlword_towards,
    state_of,
)
from uwarm_common.cia402_pdo import (
    NODE_IDS,
    PDOS,
    RPDO1,
    SYNC_ID,
    SYNC_OVERFLOW,
    TPDO1,
    TPDO2,
    message_name,
)
from uwarm_common.codec import Codec, Status
from uwarm_common.frames import (
    Challenge,
    ChallengeFrames,
    ControllerStatus,
    ControllerStatusFrames,
    JointFeedback,
    OperatorFrames,
)
from uwarm_common.plain_codec import PlainCodec
from uwarm_common.port import BusPort, is_classic_data, message_for
from uwarm_common.protocol import FaultReason, OpTarget
from uwarm_common.secoc import OperatorGate
from uwarm_common.timing import now_ns
from uwarm_common.verdict import VerdictFrames

ENABLE_TIMEOUT_NS = 500_000_000  # a drive that is not enabled this long after ENABLE faults
NMT_OPERATIONAL = 5  # heartbeat state byte
DRIVE_FAULTS_KEPT = 20  # drive faults recorded (which drive, why) for the summary
FAULTED = frozenset({DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE})
SDO_TIMEOUT_S = 2.0  # the library default 0.3 s is short for a drive emulated on a busy host


class DriveSetupError(RuntimeError):
    """A drive is missing or cannot be configured for the profile."""


class Cia402ControllerHardware(CyclicIO, OperatorCommands):
    phase_lockable = False  # we produce the SYNC: there is nothing to lock to

    def __init__(self, bus: can.BusABC, codec: Codec, pdo_codec: PlainCodec,
                 object_dictionaries: list[str], period_ns: int, heartbeat_ms: int = 100,
                 heartbeat_timeout_ms: int = 300, quick_stop_option: int = 2,
                 boot_timeout_s: float = 30.0, clock: Callable[[], int] = now_ns,
                 key: bytes | None = None, stall_cap_ns: int = 0, *,
                 sampling: Sampling) -> None:
        """``stall_cap_ns`` (lockstep): one heartbeat check counts at most this much
        silence, so a machine that stood still (a loaded host, an emulator: every process
        frozen, then the clock jumps) does not read as drives gone; 0: wall-clock time.
        ``sampling``: lockstep or real time, and how samples are judged (``SampleMaker``)."""
        if len(object_dictionaries) != len(NODE_IDS):
            raise ValueError(f"one EDS/DCF per drive: {len(NODE_IDS)} needed")
        self.port = BusPort(bus, clock)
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
        self.counter_modulus = SYNC_OVERFLOW
        self.lockstep = sampling.lockstep
        self.sampler = SampleMaker(sampling, SYNC_OVERFLOW)
        self.operator_frames = OperatorFrames(codec)
        self.status_frames = ControllerStatusFrames(codec)
        self.gate = OperatorGate(self.operator_frames.message, key, OpTarget.CONTROLLER, clock())
        self.rx_operator = self.gate.rx
        self.operator_id = self.operator_frames.message.frame_id
        self.challenge_frames = ChallengeFrames(codec, "CONTROLLER_CHALLENGE")
        self.challenge = Challenge()
        self.rx_tpdo1 = [pdo_codec[message_name(TPDO1, j)] for j in (1, 2)]
        self.rx_tpdo2 = [pdo_codec[message_name(TPDO2, j)] for j in (1, 2)]
        self.tx_rpdo = [pdo_codec[message_name(RPDO1, j)] for j in (1, 2)]
        self.tx_sync = pdo_codec["SYNC"]
        self.tpdo1_ids = {c.frame_id: j for j, c in enumerate(self.rx_tpdo1)}
        self.tpdo2_ids = {c.frame_id: j for j, c in enumerate(self.rx_tpdo2)}
        self.library_ids = {base + nid for nid in NODE_IDS
                            for base in (cia402_pdo.EMCY_BASE, cia402_pdo.HEARTBEAT_BASE,
                                         cia402_pdo.SDO_TX_BASE)}
        self.own_ids = {SYNC_ID, 0, self.status_frames.status.codec.frame_id,
                        self.challenge_frames.message.frame_id,
                        codec["PLANT_CHALLENGE"].frame_id, codec["CONTROLLER_VERDICT"].frame_id,
                        codec["PLANT_VERDICT"].frame_id} | {
            c.frame_id for c in self.tx_rpdo} | {cia402_pdo.SDO_RX_BASE + n for n in NODE_IDS}
        self.feedback = JointFeedback()
        # the emulator's lagging bit, from drives whose EDS says they are the emulator
        self.trusts_lagging = [n.object_dictionary.device_information.vendor_name
                               == cia402.EMULATOR_VENDOR for n in self.nodes]
        self.lagging = [False, False]  # this set's TPDO1 said the emulator stalled
        self.lagging_sets = 0
        self._sync_answered = -1  # the SYNC counter the last feedback set answered
        self._not_simulated = 0  # SYNCs the emulator said it did not simulate (mod 240)
        self.fresh = False
        self.ready = False  # both drives one step from enabled (SWITCHED_ON or better)
        self.fault_stop = False  # the last Outputs' stop: the supervisor is in FAULT or ESTOP
        self.operator = OperatorQueue()  # stops latched, never queued
        self.verdict = FaultReason.NONE
        self.statusword = [0, 0]
        self.state: list[DriveState | None] = [None, None]
        # which drive faulted the pair and why, in order (the run's cause line names it)
        self.drive_faults: list[dict[str, Any]] = []
        self._in_fault = [False, False]
        self.position = [0, 0]
        self.torque_actual = [0, 0]
        self.velocity_actual = [0, 0]
        self.got = [False, False]
        self.arrival = [0, 0]
        self.controlword = [0, 0]
        self.sync_counter = 0  # of the last SYNC sent, 1..240
        self.sync_sent_ns = 0
        self.heartbeat_ns = [0, 0]
        self.heartbeat_state = [-1, -1]
        self.seen_operational = [False, False]  # a heartbeat said OPERATIONAL since start
        self.heartbeat_lost = [0, 0]
        self.emcy: list[dict[str, Any]] = []
        self.enable_since_ns = 0  # when enable was first asked of drives not yet enabled
        self.not_followed = 0
        self.syncs_sent = 0
        self.stalls_forgiven = 0  # feedback sets read late because of our own stall
        self.torque_sent = 0
        self.feedback_sets = 0
        self.partial_sets = 0
        self.rejected = [0] * len(Status)
        self.unknown_id = 0
        self.not_data = 0
        self.library_frames = 0
        self.started = False
        self.setup: dict[str, Any] = {}
        self._vals = [0.0, 0.0, 0.0]
        self._v2 = [0.0]
        self._tx = [0.0, 0.0]
        self._sync_v = [0.0]
        self._msg_rpdo = [message_for(c.frame_id, c.length) for c in self.tx_rpdo]
        self._msg_sync = message_for(SYNC_ID, 1)
        self._msg_status = message_for(self.status_frames.status.codec.frame_id, 8)
        self._msg_challenge = message_for(self.challenge_frames.message.frame_id, 8)
        # CONTROLLER_VERDICT (0x206: RPDO1 of a node 6 this profile does not have)
        self.verdict_frames = VerdictFrames(codec, "CONTROLLER_VERDICT", key)
        self._msg_verdict = message_for(self.verdict_frames.codec.frame_id, 8)
        # the 1 kHz frames: each sends its preallocated frame as it is at the call (a
        # template on udp_multicast instead of python-can's pack per frame)
        self._send_rpdo = [self.port.sender(m) for m in self._msg_rpdo]
        self._send_sync = self.port.sender(self._msg_sync)
        self.port.receive_only({*self.tpdo1_ids, *self.tpdo2_ids, *self.library_ids,
                                self.operator_id})  # what ``handle`` acts on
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
    def start(self, keep_alive: Callable[[], bool]) -> None:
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
        self.send_sync()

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

    # ------------------------------------------------------------------ read
    def drain(self, now: int) -> int:
        rejected = 0
        recv = self.port.recv
        sets = self.feedback_sets
        msg = recv(0.0)
        while msg is not None:
            rejected += self.handle(msg)
            msg = recv(0.0)
        if self.feedback_sets != sets and now - self.sync_sent_ns > 2 * self.period_ns:
            # We stalled after our SYNC, the drives answered it in time: they could not be
            # fresher (they answer only SYNCs), so the age is their reply time, not our stall
            # (the DBC profile's plant keeps sending while the controller stalls).
            fb = self.feedback
            fb.arrival_ns = now - max(0, fb.arrival_ns - self.sync_sent_ns)
            self.stalls_forgiven += 1
        self._check_heartbeats(now)
        return rejected

    def read_one(self, timeout: float) -> bool:
        """Lockstep: at most one frame; True when it completed a feedback set.  No frame:
        nothing is re-sent.  TPDOs carry no SYNC counter, so a reply to a re-sent SYNC could
        not be told from a late reply to the first one, and a cycle on a duplicate would
        break repeatability; lockstep needs a bus that neither loses nor reorders frames
        (loopback, vcan), and a stall faults after the node's timeout."""
        msg = self.port.recv(timeout)
        if msg is None:
            return False
        before = self.feedback_sets
        self.handle(msg)
        self._check_heartbeats(self.clock())
        return self.feedback_sets != before

    def handle(self, msg: can.Message) -> int:
        if not is_classic_data(msg):
            if msg.is_error_frame:
                self.port.error_frames += 1
            self.not_data += 1
            return 1
        fid = msg.arbitration_id
        joint = self.tpdo1_ids.get(fid)
        if joint is not None:
            v = self._vals
            status = self.rx_tpdo1[joint].decode(msg.data, v)
            if status != Status.OK:
                self.rejected[status] += 1
                return 1
            word = int(v[0])
            state = state_of(word)
            if state is None:
                self.rejected[Status.OUT_OF_RANGE] += 1  # not a CiA 402 state: corrupted
                return 1
            self.statusword[joint] = word
            self.lagging[joint] = bool(word & cia402.SW_EMULATOR_LAGGING) and \
                self.trusts_lagging[joint]
            self.state[joint] = state
            self.position[joint] = int(v[1])
            self.torque_actual[joint] = int(v[2])
            self.got[joint] = True
            self.arrival[joint] = self.port.arrival_ns(msg)
            if self.got[0] and self.got[1]:
                self._feedback_complete()
            return 0
        joint = self.tpdo2_ids.get(fid)
        if joint is not None:
            if self.rx_tpdo2[joint].decode(msg.data, self._v2) != Status.OK:
                self.rejected[Status.BAD_DLC] += 1
                return 1
            self.velocity_actual[joint] = int(self._v2[0])
            return 0
        if fid in self.library_ids:
            self.library_frames += 1
            self.network.notify(fid, msg.data, msg.timestamp)
            return 0
        if fid == self.operator_id:
            nonce = self.gate.nonces.current
            rejected = self._operator(msg.data)
            if self.gate.nonces.current != nonce:
                self.verdict_frames.answered = self.gate.answered  # the nonce it answered
            return rejected
        if fid in self.own_ids:
            return 0
        self.unknown_id += 1
        return 1

    def _feedback_complete(self) -> None:
        fb = self.feedback
        answered = (self.sync_counter - 1) % SYNC_OVERFLOW  # 0..239, the SYNC answered
        fb.lagging = self.lagging[0] or self.lagging[1]
        if fb.lagging and self._sync_answered >= 0:
            # The emulator stalled and did not simulate the SYNCs it missed (it says so in
            # the statusword, the DBC profile in its feedback frame): its arm moved one period,
            # not one per SYNC, so the counter counts the periods it simulated
            self.lagging_sets += 1
            missed = (answered - self._sync_answered) % SYNC_OVERFLOW - 1
            self._not_simulated = (self._not_simulated + max(0, missed)) % SYNC_OVERFLOW
        self._sync_answered = answered
        self.lagging[0] = self.lagging[1] = False
        fb.counter = (answered - self._not_simulated) % SYNC_OVERFLOW
        fb.counts1, fb.counts2 = self.position[0], self.position[1]
        s1, s2 = self.state
        f1, f2 = s1 in FAULTED, s2 in FAULTED
        if f1 != self._in_fault[0] or f2 != self._in_fault[1]:  # rare: only on a change
            self._fault_edges(f1, f2)
        fb.plant_fault = f1 or f2
        fb.watchdog_tripped = False
        fb.arrival_ns = max(self.arrival)
        up = (DriveState.SWITCHED_ON, DriveState.OPERATION_ENABLED)
        self.ready = s1 in up and s2 in up
        self.got[0] = self.got[1] = False
        self.fresh = True
        self.feedback_sets += 1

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

    # ------------------------------------------------------------------ write
    def write_torque(self, tau1: float, tau2: float, enable: bool) -> None:
        """RPDO to each drive, then the SYNC that makes them act on it."""
        if not self.started:
            return  # never PDOs to drives we did not configure
        target = Target.ENABLED if enable else (
            Target.QUICK_STOP if self.fault_stop else Target.SWITCHED_ON)
        if enable and not (self.state[0] == self.state[1] == DriveState.OPERATION_ENABLED):
            now = self.clock()
            if not self.enable_since_ns:
                self.enable_since_ns = now
            elif now - self.enable_since_ns > ENABLE_TIMEOUT_NS:
                self.verdict = FaultReason.PLANT_FAULT  # a drive does not follow enable
                self.not_followed += 1
                self.enable_since_ns = 0
        else:
            self.enable_since_ns = 0
        tx = self._tx
        for j, tau in enumerate((tau1, tau2)):
            cw = controlword_towards(self.state[j], target, self.controlword[j])
            self.controlword[j] = cw
            tx[0] = cw
            tx[1] = cia402.torque_to_permille(tau, self.rated_mnm[j], self.max_permille[j]) \
                if enable else 0
            self.tx_rpdo[j].encode(tx, self._msg_rpdo[j].data)
            self._send_rpdo[j]()
        self.torque_sent += 1
        self.send_sync()

    def send_sync(self) -> None:
        if self.got[0] != self.got[1]:
            self.partial_sets += 1  # one drive answered the last SYNC, the other did not
        self.got[0] = self.got[1] = False
        self.sync_counter = self.sync_counter % SYNC_OVERFLOW + 1
        self._sync_v[0] = self.sync_counter
        self.tx_sync.encode(self._sync_v, self._msg_sync.data)
        self._send_sync()
        self.sync_sent_ns = self.clock()
        self.syncs_sent += 1

    def write_challenge(self, refusal: int) -> None:
        """Lockstep, every cycle in the DBC profile (its torque stream's epoch must reach a
        plant that lost it): no bound stream here, so the challenge goes with the status."""

    def write_status(self, st: ControllerStatus, refusal: int = 0) -> None:
        st.rejected = self.rejected_total()  # our own count, as of now
        # CONTROLLER_STATUS and CONTROLLER_CHALLENGE (0x204, RPDO1 of a node 4 this profile
        # does not have); SURFACE/TRACKING/PLANT_STATUS would sit on RPDO1 of nodes 1..3
        ch = self.challenge
        ch.nonce = self.gate.nonces.tick(self.clock())
        ch.refusal = refusal
        self._msg_challenge.data[:] = self.challenge_frames.pack(ch)
        self.port.send(self._msg_challenge)
        self._msg_status.data[:] = self.status_frames.pack_status(st)
        self.port.send(self._msg_status)
        vf = self.verdict_frames
        for field, value in (("State", st.state), ("FaultReason", st.fault),
                             ("LastRefusal", refusal)):
            vf.values[vf.index(field)] = value
        self._msg_verdict.data[:] = vf.pack()
        self.port.send(self._msg_verdict)

    def close(self) -> None:
        """Leaving: quick stop / disable voltage to both drives, then NMT pre-operational."""
        if not self.started:
            return
        for cw in (cia402.CW_QUICK_STOP, cia402.CW_DISABLE_VOLTAGE):
            for j in range(len(NODE_IDS)):
                msg = self._msg_rpdo[j]
                self.tx_rpdo[j].encode((cw, 0), msg.data)
                self.port.send(msg)
            self.send_sync()
        for node in self.nodes:
            with contextlib.suppress(can.CanError, OSError):
                node.nmt.state = "PRE-OPERATIONAL"

    # ------------------------------------------------------------------ accounting
    def rejected_total(self) -> int:
        return (sum(self.rejected) + sum(self.rx_operator.rejected) + self.unknown_id
                + self.not_data + self.port.receive_errors + self.gate.over_budget)

    def frames_summary(self) -> dict[str, Any]:
        rejected = {Status(i).name: n + self.rx_operator.rejected[i]
                    for i, n in enumerate(self.rejected) if i}
        rejected["UNKNOWN_ID"] += self.unknown_id
        rejected["NOT_DATA"] += self.not_data
        rejected["RECEIVE_ERROR"] = self.port.receive_errors
        rejected["MAC_BUDGET"] = self.gate.over_budget
        return {
            "profile": "cia402",
            "encoder_accepted": self.feedback_sets,
            "encoder_lost": max(0, self.syncs_sent - self.feedback_sets - 1),
            "partial_feedback": self.partial_sets,
            "operator_accepted": self.rx_operator.accepted,
            "operator_displaced": self.operator.displaced,
            "operator_stops": self.operator.stops,
            "operator_authenticated": self.gate.authenticated,
            "rejected": rejected,
            "torque_sent": self.torque_sent,
            "syncs_sent": self.syncs_sent,
            "master_stalls": self.stalls_forgiven,
            "emulator_lagging_sets": self.lagging_sets,
            "lagging_bit_trusted": self.trusts_lagging,
            "library_frames": self.library_frames,
            "heartbeat_lost": dict(zip((f"node{n}" for n in NODE_IDS), self.heartbeat_lost,
                                       strict=True)),
            "emcy": self.emcy,
            "drive_faults": self.drive_faults,
            "enable_not_followed": self.not_followed,
            "drive_states": [s.name if s is not None else None for s in self.state],
            "drives": self.setup,
            "send_errors": self.port.send_errors,
            "error_frames": self.port.error_frames,
            "last_bus_error": self.port.last_error,
            "kernel_filters": self.port.kernel_filters,
        }


def _default(node: canopen.RemoteNode, index: int, sub: int | None = None) -> int:
    """An object's default in the EDS/DCF (1 when it has none)."""
    obj: Any = node.object_dictionary[index]
    if sub is not None:
        obj = obj[sub]
    return int(obj.default or 1)


def default_object_dictionaries(paths: list[str] | None) -> list[str]:
    """One EDS/DCF per drive: none given -> the project's EDS; one -> for both."""
    if not paths:
        return [str(cia402_pdo.EDS_PATH)] * len(NODE_IDS)
    if len(paths) == 1:
        return paths * len(NODE_IDS)
    return [str(Path(p)) for p in paths]
