"""The controller's hardware interface for the CiA 402 profile: the cyclic PDO + SYNC path.

A CANopen master of two drives.  Bring-up (heartbeat, SDO set-up, NMT start) and the
drives' supervision (heartbeats, EMCY) are ``controller.cia402_bringup``'s; this class is
the 1 kHz path, the project's own: per cycle ``drain`` decodes TPDO1 of both drives
(statusword, position actual, torque actual) with the plain codec compiled from
``dbc/uwarm_cia402_pdo.dbc``; ``write_torque`` sends an RPDO per drive (controlword, target
torque in per-mille of the rated torque) and then the SYNC, with its counter.  Heartbeats,
EMCY and SDO frames go to the library (``Network.notify``): it runs without a notifier
thread of its own once started.

It implements the same contract as ``hardware.ControllerHardware`` (``controller.contract``,
through ``controller.contract``): a complete TPDO1 set is one ``Sample`` whose counter is
the SYNC it answered, so the node, the supervisor and the law do not know which profile
they drive.  Safety: the drive's fault bit is the plant fault; while the supervisor is in
FAULT/ESTOP (``Outputs.stop``) the drives get a quick stop, then disable voltage.

Operator commands pass the same ``OperatorGate`` as in the DBC profile (E2E check, MAC
against this node's nonce when a key is configured); CONTROLLER_STATUS goes out with
CONTROLLER_CHALLENGE (nonce, last refusal), so ``uwarm-hil operator`` gets its verdict.  PDOs
carry no CRC or counter of their own: a TPDO1 whose statusword is no CiA 402 state is
rejected (OUT_OF_RANGE) rather than acted on.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import can

from controller.cia402_bringup import DriveBringUp, DriveSetupError
from controller.cia402_link import Cia402Link
from controller.contract import CyclicIO, OperatorQueue, SampleMaker, Sampling
from uwarm_common import cia402, cia402_pdo
from uwarm_common.cia402 import DriveState, Target, controlword_towards, state_of
from uwarm_common.cia402_pdo import (
    NODE_IDS,
    SYNC_OVERFLOW,
)
from uwarm_common.codec import Codec, Status
from uwarm_common.plain_codec import PlainCodec
from uwarm_common.port import BusPort, is_classic_data
from uwarm_common.protocol import FaultReason
from uwarm_common.streams import JointFeedback
from uwarm_common.timing import now_ns

__all__ = ["Cia402ControllerHardware", "DriveSetupError", "default_object_dictionaries"]
ENABLE_TIMEOUT_NS = 500_000_000  # a drive that is not enabled this long after ENABLE faults
FAULTED = frozenset({DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE})


class Cia402ControllerHardware(Cia402Link, DriveBringUp, CyclicIO):
    phase_lockable = False  # we produce the SYNC: there is nothing to lock to

    def __init__(self, bus: can.BusABC, codec: Codec, pdo_codec: PlainCodec,
                 object_dictionaries: list[str], period_ns: int, heartbeat_ms: int = 100,
                 heartbeat_timeout_ms: int = 300, quick_stop_option: int = 2,
                 boot_timeout_s: float = 30.0, clock: Callable[[], int] = now_ns,
                 key: bytes | None = None, stall_cap_ns: int = 0, *,
                 sampling: Sampling) -> None:
        """``stall_cap_ns``: see DriveBringUp; ``sampling``: lockstep or real time, and how
        samples are judged (``SampleMaker``)."""
        self.port = BusPort(bus, clock)
        DriveBringUp.__init__(self, bus, object_dictionaries, period_ns, heartbeat_ms,
                              heartbeat_timeout_ms, quick_stop_option, boot_timeout_s, clock,
                              stall_cap_ns)
        self.counter_modulus = SYNC_OVERFLOW
        self.lockstep = sampling.lockstep
        self.sampler = SampleMaker(sampling, SYNC_OVERFLOW)
        Cia402Link.__init__(self, codec, pdo_codec, key)
        self.feedback = JointFeedback()
        # the emulator's lagging bit, from drives whose EDS says they are the emulator
        self.trusts_lagging = [n.object_dictionary.device_information.vendor_name
                               == cia402.EMULATOR_VENDOR for n in self.nodes]
        self.lagging = [False, False]  # this set's TPDO1 said the emulator stalled
        self._sync_answered = -1  # the SYNC counter the last feedback set answered
        self._not_simulated = 0  # SYNCs the emulator said it did not simulate (mod 240)
        self.fresh = False
        self.ready = False  # both drives one step from enabled (SWITCHED_ON or better)
        self.fault_stop = False  # the last Outputs' stop: the supervisor is in FAULT or ESTOP
        self.operator = OperatorQueue()  # stops latched, never queued
        self.verdict = FaultReason.NONE
        self.statusword = [0, 0]
        self.state: list[DriveState | None] = [None, None]
        self._in_fault = [False, False]
        self.position = [0, 0]
        self.torque_actual = [0, 0]
        self.got = [False, False]
        self.arrival = [0, 0]
        self.controlword = [0, 0]
        self.sync_counter = 0  # of the last SYNC sent, 1..240
        self.sync_sent_ns = 0
        self.enable_since_ns = 0  # when enable was first asked of drives not yet enabled
        self._vals = [0.0, 0.0, 0.0]
        self._tx = [0.0, 0.0]
        self._sync_v = [0.0]

    def start(self, keep_alive: Callable[[], bool]) -> None:
        """Boot, configure and start the drives (DriveBringUp.boot), then the first SYNC."""
        self.boot(keep_alive)
        self.send_sync()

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
        """Lockstep: at most one frame; True when it completed a feedback set.  Nothing is
        re-sent (TPDOs carry no SYNC counter: a reply to a re-sent SYNC would pass for the
        first's); lockstep needs a bus that neither loses nor reorders frames."""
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
        return self._handle_other(msg, fid)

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
        self.pre_operational()




def default_object_dictionaries(paths: list[str] | None) -> list[str]:
    """One EDS/DCF per drive: none given -> the project's EDS; one -> for both."""
    if not paths:
        return [str(cia402_pdo.EDS_PATH)] * len(NODE_IDS)
    if len(paths) == 1:
        return paths * len(NODE_IDS)
    return [str(Path(p)) for p in paths]
