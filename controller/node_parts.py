"""The controller node's parts, and what is done with them outside the cycle.

Built from the config before the first frame is sent: the checks of the codec against this
build (protocol version, law tables, torque range, profile), the logs (controller.records),
the I/O (the DBC profile's unless another is given), the guards, the core, the supervisor
and the runner.  Outside the cycle (controller.node has the cycle): the status frames, the
shutdown, the summary (controller.node_summary).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can

from controller.config import ControllerConfig
from controller.contract import ControllerIO, Inputs, Sample, Sampling
from controller.core import ControllerCore
from controller.hardware import ControllerHardware
from controller.laws import registry, wire_id
from controller.node_life import IdleStatus
from controller.node_summary import controller_summary
from controller.records import ControllerRecords
from controller.rehearsal import Rehearsal
from controller.supervisor import LagMeter, MotionGuard, StallLog, Supervisor
from uwarm_common.codec import Codec
from uwarm_common.frames import check_torque_limits
from uwarm_common.protocol import FaultReason, State, check_law_tables, check_protocol
from uwarm_common.runlog import CHUNK_ROWS
from uwarm_common.runner import Runner
from uwarm_common.secoc import operator_key
from uwarm_common.secured import check_profile_choice
from uwarm_common.streams import ControllerStatus
from uwarm_common.timing import CpuMeter, now_ns, sleep_until

if TYPE_CHECKING:
    from controller.xcp import CycleHook

REHEARSAL_NS = 80_000  # time allowed for the cache-warming rehearsal before the spin tail
NOTHING = Inputs(None, (), FaultReason.NONE, False, 0)  # before the first read


class NodeParts:
    def __init__(self, cfg: ControllerConfig, bus: can.BusABC, codec: Codec,
                 clock: Callable[[], int] = now_ns,
                 sleep: Callable[[int, int], None] = sleep_until,
                 run_dir: str | Path | None = None,
                 hardware: Callable[[], ControllerIO] | None = None,
                 frame_key: bytes | None = None) -> None:
        """``hardware``: builds another profile's I/O (default: the DBC profile's);
        ``frame_key``: the secured CAN FD profile's key (its DBC's cyclic frames are FD)."""
        check_protocol(codec)
        if hardware is None:
            check_profile_choice(codec, frame_key is not None)
            check_torque_limits(codec, cfg.law.tau_max)
        check_law_tables(codec)
        self.cfg, self.clock, self.bus, self.period = cfg, clock, bus, cfg.period
        self.max_cycles = round(cfg.duration_s * cfg.rate_hz) if cfg.duration_s > 0 else -1
        # room for the run's rows before the loop (plus the wait for ACTIVE): no log growth
        # inside a run that says how long it is
        self.records = rec = ControllerRecords(
            run_dir, self.max_cycles + CHUNK_ROWS if self.max_cycles > 0 else 0)
        self.timing, self.trace, self.cycle_row = rec.timing, rec.trace, rec.cycle_row
        self.hw: ControllerIO = hardware() if hardware else ControllerHardware(
            bus, codec, cfg.counter_max_delta, cfg.crc_error_limit, clock,
            key=operator_key(cfg.key_file), frame_key=frame_key, sampling=Sampling.of(cfg),
            torque_log=rec.torque_tx)
        period_ns = round(1e9 / cfg.rate_hz)
        self.stalls = StallLog(period_ns, round(cfg.stall_limit_ms * 1e6))  # ours (OVERRUN)
        self.motion = MotionGuard(cfg.max_tracking_error_rad,
                                  round(cfg.max_saturation_ms * 1e-3 * cfg.rate_hz),
                                  cfg.law.tau_max, round(cfg.max_approach_s * cfg.rate_hz))
        self.lag = LagMeter(cfg.rate_hz, cfg.plant_lag_limit_ms_per_s)  # the plant's
        self.core = ControllerCore.of(cfg, self.hw.counts_per_rev)
        self.rehearsal = Rehearsal(self.core)  # cache warming's copies, built once
        self.laws = {e.wire_id: e.name for e in registry().values()}
        self.sup = Supervisor(cfg.enable_on_start, frozenset(self.laws), wire_id(cfg.law.law),
                              realtime=not cfg.lockstep,
                              stale_after=cfg.feedback_timeout_periods, lag=self.lag,
                              lockstep_timeout_ns=round(cfg.lockstep_feedback_timeout_s * 1e9))
        rt = cfg.realtime
        self.runner = Runner(period_ns, clock=clock, sleep=sleep,
                             spin_ns=rt.spin_us * 1000 if rt.enabled else 0,
                             rehearse=self._rehearse if rt.warm_cache else None,
                             rehearsal_ns=REHEARSAL_NS)
        self.status = ControllerStatus()
        self.status_every = max(1, round(cfg.status_period_ms * 1e-3 * cfg.rate_hz))
        self._published = State.INIT  # the state the last status frame carried
        self.idle_status = IdleStatus(self.send_status)
        self.phase_lock = cfg.phase_lock and self.hw.phase_lockable
        self.phase_ns, self.phase_target_ns = 0, int(cfg.phase_target_us * 1000)
        self.torque1 = self.torque2 = 0.0
        self.inputs = NOTHING  # this cycle's, as the I/O read them
        self.last_sample: Sample | None = None  # the newest sample ever read
        self.stalled = self.stepped = False  # before this cycle / the law ran in it
        self.origin_ns = 0  # the run's start (times in the summary are relative to it)
        self.cpu = CpuMeter()
        self.realtime_report: dict[str, str] = {}
        self.setup_error = self.stop_reason = ""
        self.xcp: CycleHook | None = None  # --xcp: attached by the CLI (controller.xcp.link)

    def _rehearse(self) -> None:
        """Before a deadline: the core's hot path (the estimate, the bias, the reference, the
        law: on copies) and the I/O's, once (cache warming)."""
        self.rehearsal.run()
        self.hw.rehearse()

    def send_status(self) -> None:
        """The status frames alone (not in a cycle's ``write``)."""
        self.hw.publish(self._status(), int(self.sup.last_refusal))

    def _status(self) -> ControllerStatus:
        self._published = self.sup.state
        st, sup, ws = self.status, self.sup, self.core.ws
        st.state, st.law, st.fault = int(sup.state), sup.law, int(sup.fault)
        st.overruns = self.runner.missed  # ``rejected``: the I/O's count, filled in there
        st.s1, st.s2, st.kfuzz1, st.kfuzz2 = ws.s[0], ws.s[1], ws.kfuzz[0], ws.kfuzz[1]
        st.e1, st.e2 = ws.e[0], ws.e[1]
        st.ref_time = max(0, self.core.ref_cycles - 1) * self.period
        st.trajectory_running = sup.trajectory_running
        return st

    def shutdown_output(self) -> None:
        """Zero torque with enable off, whatever brought us here."""
        self.sup.shutdown(self.clock())
        self.torque1 = self.torque2 = 0.0
        self.hw.deactivate()
        self.hw.close()
        self.send_status()

    def summary(self) -> dict[str, Any]:  # controller_summary.json
        return controller_summary(self)

    def save(self, run_dir: str | Path) -> None:
        """The CSVs, then the summary; never raises (a full disk: see runlog.save_outputs)."""
        if self.xcp is not None:
            self.xcp.close()
        self.records.save(run_dir, self.summary)
