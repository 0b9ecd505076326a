"""What the console shows, decoded from frames as a passive node: no bus, no server here.

Every frame goes through ``LiveModel.feed`` (the reader thread); ``LiveModel.tick`` (the
server, ~30 Hz) turns what came since the last tick into one bucket per signal, its minimum
and maximum (so no spike between two updates is hidden), and the rig's status.  The 1 kHz
streams are decoded by ``StreamObserver`` (freshness-bound E2E, synchronised on the nodes'
challenge frames, as the replay and the launcher's monitor do); the 100 Hz frames by the
DBC codec (CRC, DLC and ranges checked).  The reference is not on the bus: it is the
controller's error added to the angle the plant reported (e = ref - q, controller/laws).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from typing import Any

import can

from uwarm_common import cia402
from uwarm_common.cia402_pdo import EMCY_BASE, HEARTBEAT_BASE, NODE_IDS, RPDO1, SYNC_ID, TPDO1
from uwarm_common.codec import Codec, Status
from uwarm_common.law_ids import law_name
from uwarm_common.observer import StreamObserver
from uwarm_common.protocol import FaultReason, Refusal
from uwarm_hil.bus.busload import frame_bits_worst_case
from uwarm_hil.bus.monitor import state_name

# signal name on the page -> (unit, what it is)
SERIES: dict[str, str] = {
    "q1": "rad", "q2": "rad", "ref1": "rad", "ref2": "rad", "e1": "mrad", "e2": "mrad",
    "tau1": "N.m", "tau2": "N.m", "s1": "rad/s", "s2": "rad/s", "k1": "", "k2": "",
    "state": "", "missed": "cycles", "period_ms": "ms", "late_ms": "ms", "lost": "frames",
}
PERIOD_S = 1e-3  # the controller's 1 kHz: the grid the torque frames' lateness is taken on
GRID_WINDOW = 1000  # torque frames: the grid is anchored on the earliest of the last second
HIST_EDGES_MS = tuple(0.1 * k for k in range(0, 21))  # lateness 0..2 ms, and over
HIST_TICKS = 300  # the rolling histogram: the last 10 s of 30 Hz ticks
RATE_WINDOW_S = 1.0
NMT = {0x00: "BOOT", 0x04: "STOPPED", 0x05: "OPERATIONAL", 0x7F: "PRE-OPERATIONAL"}
TPDO1_IDS = {TPDO1.cob_base + n: j for j, n in enumerate(NODE_IDS)}
RPDO1_IDS = frozenset(RPDO1.cob_base + n for n in NODE_IDS)
HEARTBEAT_IDS = {HEARTBEAT_BASE + n: j for j, n in enumerate(NODE_IDS)}
EMCY_IDS = {EMCY_BASE + n: j for j, n in enumerate(NODE_IDS)}
# a secured stream's verdicts: what its receiver rejected for authentication
AUTH_STATUSES = (Status.BAD_MAC, Status.STALE, Status.REPLAYED, Status.UNAUTHENTICATED)


class Bucket:
    """Minimum and maximum of one signal since the last tick."""

    __slots__ = ("lo", "hi")

    def __init__(self) -> None:
        self.lo, self.hi = math.inf, -math.inf

    def add(self, v: float) -> None:
        if v < self.lo:
            self.lo = v
        if v > self.hi:
            self.hi = v

    def take(self) -> list[float] | None:
        if self.lo > self.hi:
            return None
        out = [self.lo, self.hi]
        self.lo, self.hi = math.inf, -math.inf
        return out


def _enum_name(enum: Any, value: float) -> str:
    try:
        return str(enum(int(value)).name)
    except ValueError:
        return f"UNKNOWN({int(value)})"


class Lateness:
    """Each torque frame's delay behind the 1 kHz grid anchored on the earliest frame of the
    last second (on the bus: the controller's wake lateness plus its exec jitter), a rolling
    histogram of it, and torque frames missing on the bus (a gap of k periods: k - 1).  A
    frame's place on the grid is the one its alive counter says, nearest its time: a frame
    0.7 ms late is late, not the next period's."""

    def __init__(self) -> None:
        self.index = 0
        self.last_t: float | None = None
        self.last_counter = 0
        self._mins: deque[tuple[int, float]] = deque()  # a sliding minimum of t - i*T
        self.tick_counts = [0] * len(HIST_EDGES_MS)
        self._ticks: deque[list[int]] = deque()
        self.rolling = [0] * len(HIST_EDGES_MS)
        self.lost = 0

    def add(self, t: float, counter: int, modulus: int) -> float:
        if self.last_t is not None:
            periods = (t - self.last_t) / PERIOD_S
            dc = (counter - self.last_counter) % modulus
            steps = max(1, dc + modulus * max(0, round((periods - dc) / modulus)))
            self.index += steps
            self.lost += steps - 1
        self.last_t, self.last_counter = t, counter
        x = t - self.index * PERIOD_S
        mins = self._mins
        while mins and mins[-1][1] >= x:
            mins.pop()
        mins.append((self.index, x))
        while mins[0][0] <= self.index - GRID_WINDOW:
            mins.popleft()
        late_ms = (x - mins[0][1]) * 1e3
        self.tick_counts[min(int(late_ms / 0.1), len(HIST_EDGES_MS) - 1)] += 1
        return late_ms

    def tick(self) -> list[int]:
        """This tick's counts into the rolling window; the window's histogram."""
        counts, self.tick_counts = self.tick_counts, [0] * len(HIST_EDGES_MS)
        self._ticks.append(counts)
        self.rolling = [a + b for a, b in zip(self.rolling, counts, strict=True)]
        if len(self._ticks) > HIST_TICKS:
            old = self._ticks.popleft()
            self.rolling = [a - b for a, b in zip(self.rolling, old, strict=True)]
        return list(self.rolling)


def drive_frame(drives: list[dict[str, Any]], msg: can.Message, fid: int) -> bool:
    """A CiA 402 profile frame into ``drives``: the drives' statusword (TPDO1), NMT heartbeat,
    EMCY; the controller's RPDO1s (its IDs are DBC messages of the other profile).  True if
    handled here."""
    data = msg.data
    joint = TPDO1_IDS.get(fid)
    if joint is not None and len(data) == 8:
        word = int.from_bytes(data[0:2], "little")
        state = cia402.state_of(word)
        drives[joint].update(statusword=f"0x{word:04X}",
                             state=state.name if state is not None else "UNDEFINED",
                             torque_permille=int.from_bytes(data[6:8], "little", signed=True))
        return True
    joint = HEARTBEAT_IDS.get(fid)
    if joint is not None and data:
        drives[joint]["nmt"] = NMT.get(data[0] & 0x7F, f"0x{data[0]:02X}")
        return True
    joint = EMCY_IDS.get(fid)
    if joint is not None and len(data) >= 2:
        drives[joint]["emcy"] = f"0x{int.from_bytes(data[0:2], 'little'):04X}"
        return True
    return fid == SYNC_ID or fid in RPDO1_IDS


def _streams(obs: StreamObserver) -> tuple[tuple[str, Any], ...]:
    return ("ENCODER_FEEDBACK", obs.rx_feedback), ("TORQUE_COMMAND", obs.rx_torque)


def rejections(obs: StreamObserver, rejected: dict[str, int]) -> dict[str, int]:
    """Frames rejected per "MESSAGE:REASON": the plain messages' and the two streams' (their
    frames before the first sync not counted)."""
    out = dict(rejected)
    for name, rx in _streams(obs):
        for i, n in enumerate(rx.rejected):
            if n and Status(i) != Status.NOT_SYNCED:
                out[f"{name}:{Status(i).name}"] = n
    return out


def auth_verdicts(obs: StreamObserver, key: bytes | None) -> dict[str, Any]:
    """The secured profile's verdicts on its two 1 kHz streams, and whether MACs were
    verified (a key) or only CRCs."""
    out: dict[str, Any] = {"verified": key is not None}
    for name, rx in _streams(obs):
        row = {"accepted": int(getattr(rx, "accepted", 0) or 0)}
        row.update({st.name: rx.rejected[st] for st in AUTH_STATUSES})
        out[name] = row
    return out


Mark = tuple[float, dict[int, int], dict[int, int]]  # time, frames and bits per ID so far


def rates_since(before: Mark, now: Mark, bitrate: int) -> tuple[dict[int, float], float]:
    """Frames per second per ID between two marks, and the share of the bus their worst-case
    bits took."""
    (t0, counts0, bits0), (t1, counts, bits) = before, now
    dt = t1 - t0
    rates = {fid: (n - counts0.get(fid, 0)) / dt for fid, n in counts.items()}
    return rates, sum(b - bits0.get(fid, 0) for fid, b in bits.items()) / dt / bitrate


class LiveModel:
    def __init__(self, codec: Codec, key: bytes | None = None, bitrate: int = 1_000_000) -> None:
        """``key``: the secured profile's frame key, to verify its 1 kHz frames (without it a
        secured stream is checked by its CRC only, see observer).  A CAN FD frame on the bus
        switches the model to the secured profile's DBC; a SYNC or a drive's TPDO1 to the
        CiA 402 profile (its drives' states shown, its RPDO IDs not read as DBC messages)."""
        self.key, self.bitrate = key, bitrate
        self.lock = threading.Lock()
        self.profile = "dbc"
        self.buckets = {name: Bucket() for name in SERIES}
        self.frames = 0
        self.counts: dict[int, int] = {}
        self.bits: dict[int, int] = {}  # worst-case bits on the wire per ID, summed
        self._rate_mark: Mark | None = None
        self.rates: dict[int, float] = {}
        self.bus_load = 0.0
        self.rejected: dict[str, int] = {}  # "MESSAGE:REASON" -> frames this node rejected
        self._last_torque_t: float | None = None
        self.q = (0.0, 0.0)
        self.status: dict[str, Any] = {"state": "-", "fault": "-", "law": "-"}
        self.plant: dict[str, Any] = {}
        self.refusals: dict[str, str] = {}
        self.zero_torque_since: float | None = None  # first frame of the current zero run
        self.last_torque: tuple[float, float, bool] | None = None
        self.lateness = Lateness()
        self.drives: list[dict[str, Any]] = [{} for _ in NODE_IDS]
        self._use(codec)

    def _use(self, codec: Codec) -> None:
        """Decode with ``codec`` from now on (at start, and on the first CAN FD frame)."""
        self.codec = codec
        self.obs = StreamObserver(codec, self.key)
        self._torque_modulus = codec["TORQUE_COMMAND"].counter_modulus or 16
        self.rad = 2.0 * math.pi / codec.encoder_counts_per_rev("ENCODER_FEEDBACK",
                                                                "Encoder_Joint1")
        self._plain = {codec[n].frame_id: codec[n] for n in (
            "CONTROLLER_STATUS", "CONTROLLER_SURFACE", "CONTROLLER_TRACKING", "PLANT_STATUS",
            "CONTROLLER_CHALLENGE", "PLANT_CHALLENGE", "PLANT_VERDICT", "CONTROLLER_VERDICT",
            "OPERATOR_COMMAND") if n in codec.messages}
        self._out = {fid: [0.0] * len(m.signal_names) for fid, m in self._plain.items()}
        self._ix = {m.name: {s: i for i, s in enumerate(m.signal_names)}
                    for m in self._plain.values()}

    # ------------------------------------------------------------------ the reader thread
    def feed(self, msg: can.Message) -> None:
        with self.lock:
            self._feed(msg)

    def _feed(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        self.frames += 1
        self.counts[fid] = self.counts.get(fid, 0) + 1
        self.bits[fid] = self.bits.get(fid, 0) + frame_bits_worst_case(len(msg.data),
                                                                        msg.is_extended_id)
        if msg.is_error_frame or msg.is_remote_frame:
            return
        if msg.is_fd and self.profile == "dbc":
            from uwarm_hil.replay.fd import secured_codec

            self.profile = "secured FD"
            self._use(secured_codec())
        if (self.profile == "cia402" or fid == SYNC_ID or fid in TPDO1_IDS) and \
                self._cia402(msg, fid):
            return
        kind = self.obs.accept(msg)
        if kind == "feedback":
            fb = self.obs.feedback
            self.q = (fb.counts1 * self.rad, fb.counts2 * self.rad)
            self.buckets["q1"].add(self.q[0])
            self.buckets["q2"].add(self.q[1])
            return
        if kind == "torque":
            self._on_torque(msg.timestamp)
            return
        if fid in (self.obs.feedback_id, self.obs.torque_id):
            return  # rejected by the observer: counted there (rejected_by_reason)
        codec = self._plain.get(fid)
        if codec is None:
            return
        out = self._out[fid]
        status = codec.decode(msg.data, out)
        if status != Status.OK:
            key = f"{codec.name}:{Status(status).name}"
            self.rejected[key] = self.rejected.get(key, 0) + 1
            return
        getattr(self, "_on_" + codec.name.lower(), _ignore)(self._ix[codec.name], out)

    def _on_torque(self, t: float) -> None:
        tq = self.obs.torque
        self.buckets["tau1"].add(tq.tau1)
        self.buckets["tau2"].add(tq.tau2)
        zero = not tq.enable and tq.tau1 == 0.0 and tq.tau2 == 0.0
        if zero and self.zero_torque_since is None:
            self.zero_torque_since = t
        elif not zero:
            self.zero_torque_since = None
        self.last_torque = (tq.tau1, tq.tau2, tq.enable)
        if self._last_torque_t is not None:
            self.buckets["period_ms"].add((t - self._last_torque_t) * 1e3)
        self._last_torque_t = t
        if self.plant.get("lockstep"):
            return  # paced by the exchange, not the clock: no 1 kHz grid to be late on
        self.buckets["late_ms"].add(self.lateness.add(t, tq.counter, self._torque_modulus))
        self.buckets["lost"].add(self.lateness.lost)

    def _cia402(self, msg: can.Message, fid: int) -> bool:
        """A CiA 402 profile frame (see ``drive_frame``): True if handled here."""
        self.profile = "cia402"
        return drive_frame(self.drives, msg, fid)

    def auth(self) -> dict[str, Any] | None:
        """The secured profile's verdicts on its 1 kHz frames; None in another profile."""
        return auth_verdicts(self.obs, self.key) if self.profile == "secured FD" else None

    def _on_controller_status(self, ix: dict[str, int], v: list[float]) -> None:
        state = state_name(v[ix["CtrlStatus_State"]])
        self.status.update(
            state=state, fault=_enum_name(FaultReason, v[ix["CtrlStatus_FaultReason"]]),
            law=law_name(int(v[ix["CtrlStatus_Law"]])) or "?",
            missed=int(v[ix["CtrlStatus_Overruns"]]), rejected=int(v[ix["CtrlStatus_Rejected"]]))
        self.buckets["state"].add(v[ix["CtrlStatus_State"]])
        self.buckets["missed"].add(v[ix["CtrlStatus_Overruns"]])

    def _on_controller_surface(self, ix: dict[str, int], v: list[float]) -> None:
        for name, sig in (("s1", "CtrlSurface_S1"), ("s2", "CtrlSurface_S2"),
                          ("k1", "CtrlSurface_Kfuzz1"), ("k2", "CtrlSurface_Kfuzz2")):
            self.buckets[name].add(v[ix[sig]])

    def _on_controller_tracking(self, ix: dict[str, int], v: list[float]) -> None:
        e1, e2 = v[ix["CtrlTracking_E1"]], v[ix["CtrlTracking_E2"]]
        self.buckets["e1"].add(e1 * 1e3)
        self.buckets["e2"].add(e2 * 1e3)
        self.buckets["ref1"].add(self.q[0] + e1)
        self.buckets["ref2"].add(self.q[1] + e2)
        self.status["trajectory_running"] = bool(v[ix["CtrlTracking_TrajectoryRunning"]])
        self.status["ref_time"] = v[ix["CtrlTracking_Time"]]

    def _on_plant_status(self, ix: dict[str, int], v: list[float]) -> None:
        if v[ix["PlantStatus_Lockstep"]] and not self.plant.get("lockstep"):
            # what came before the plant said lockstep is on no grid either
            self.lateness = Lateness()
            self.buckets["late_ms"], self.buckets["lost"] = Bucket(), Bucket()
        self.plant.update(
            watchdog=bool(v[ix["PlantStatus_WatchdogTripped"]]),
            watchdog_latched=bool(v[ix["PlantStatus_WatchdogLatched"]]),
            lagging=bool(v[ix["PlantStatus_Lagging"]]),
            lockstep=bool(v[ix["PlantStatus_Lockstep"]]),
            faults_active=int(v[ix["PlantStatus_FaultsActive"]]),
            sim_time=v[ix["PlantStatus_SimTime"]], rejected=int(v[ix["PlantStatus_Rejected"]]))

    def _on_plant_verdict(self, ix: dict[str, int], v: list[float]) -> None:
        # E2E only here: verified verdicts are the panel's (operator code, with the key)
        self.plant["estopped"] = bool(v[ix["PlantVerdict_Estopped"]])

    def _on_controller_challenge(self, ix: dict[str, int], v: list[float]) -> None:
        self.refusals["controller"] = _enum_name(Refusal, v[ix["CtrlChallenge_LastRefusal"]])

    def _on_plant_challenge(self, ix: dict[str, int], v: list[float]) -> None:
        self.refusals["plant"] = _enum_name(Refusal, v[ix["PlantChallenge_LastRefusal"]])

    # ------------------------------------------------------------------ the server's tick
    def rejected_by_reason(self) -> dict[str, int]:
        return rejections(self.obs, self.rejected)

    def _update_rates(self, now: float) -> None:
        """Frames per second per ID and the bus load, over at least RATE_WINDOW_S."""
        if self._rate_mark is None or now - self._rate_mark[0] >= RATE_WINDOW_S:
            mark = (now, dict(self.counts), dict(self.bits))
            if self._rate_mark is not None:
                self.rates, self.bus_load = rates_since(self._rate_mark, mark, self.bitrate)
            self._rate_mark = mark

    def tick(self, now: float) -> dict[str, Any]:
        """One update for the page: every signal's [min, max] since the last tick (None when
        nothing came), the status, rates per ID over the last second."""
        with self.lock:
            self._update_rates(now)
            series = {name: b.take() for name, b in self.buckets.items()}
            names = {fid: (self.codec.by_id[fid].name if fid in self.codec.by_id
                           else f"0x{fid:03X}") for fid in self.counts}
            return {
                "series": series,
                "status": dict(self.status), "plant": dict(self.plant),
                "refusals": dict(self.refusals),
                "frames": self.frames,
                "rates": {f"0x{fid:03X} {names[fid]}": round(r, 1)
                          for fid, r in sorted(self.rates.items())},
                "bus_load": self.bus_load, "bitrate": self.bitrate,
                "rejected": self.rejected_by_reason(),
                "hist": {"edges_ms": HIST_EDGES_MS, "counts": self.lateness.tick(),
                         "window_s": HIST_TICKS / 30.0, "lost": self.lateness.lost,
                         "lockstep": bool(self.plant.get("lockstep"))},
                "profile": self.profile,
                "drives": [dict(d) for d in self.drives] if self.profile == "cia402" else None,
                "auth": self.auth(),
            }


def _ignore(_ix: dict[str, int], _v: list[float]) -> None:
    """A frame the console decodes for its checks only (counted, E2E-checked)."""
